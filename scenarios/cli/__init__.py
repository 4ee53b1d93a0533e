"""The ``mpcc-testbed`` command line: argument parsing and exit codes, one thin module per
subcommand; the work lives in the rooms beside this one (``loop``, ``report``, ``mismatch``,
``studies``), importable without argparse. Nothing outside ``cli`` imports it.

Each subcommand lives in its own module, imported only when that subcommand runs, so
``mpcc-testbed --help`` stays fast and a broken optional part never breaks the others.
A subcommand module provides ``add_arguments(parser)`` and ``main(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help). Order is the order shown by --help.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "run": ("scenarios.cli.run", "run one scenario file in the closed loop"),
    "reproduce": (
        "scenarios.cli.reproduce",
        "the paper's double lane change, all three controllers",
    ),
    "sweep": ("scenarios.cli.sweep", "envelope: entry speeds x obstacle placements x controllers"),
    "study": (
        "scenarios.cli.study",
        "Monte-Carlo study: sampled scenarios x controllers, success rates with intervals",
    ),
    "tune": (
        "scenarios.cli.tune",
        "Bayesian tuning (optuna) of the controller's weights on a training study",
    ),
    "check": ("scenarios.cli.check", "validate scenario files without running them"),
    "fit-tyre": (
        "scenarios.cli.fit_tyre",
        "fit the controller's extended Fiala tyre to the plant's",
    ),
    "fit-understeer": (
        "scenarios.cli.fit_understeer",
        "fit the controller model's suspension steer to the plant's understeer",
    ),
    "fit-steer-lag": (
        "scenarios.cli.fit_steer_lag",
        "fit the controller's steering-lag belief (limits.steer_lag_s) to the plant's steering",
    ),
    "validate": ("scenarios.cli.validate", "plant vs prediction model: skidpad and lane change"),
}

EXIT_OK = 0
EXIT_BAD_INPUT = 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mpcc-testbed",
        description=(
            "Physics-in-the-loop testbed: a MuJoCo car (the plant) driven by a nonlinear "
            "MPCC with torque vectoring (the controller)."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        sp.set_defaults(_module=module_name)
        _module(module_name).add_arguments(sp)
    return parser


def _module(module_name: str):
    return importlib.import_module(module_name)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_module", None) is None:
        parser.print_help()
        return EXIT_OK
    return int(_module(args._module).main(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
