"""Mutation testing by hand-picked mutants: does the suite catch the bugs that matter?

Each mutant is a bug we fear in the physics, the judge or the controller, written as exact text
patches (file, old text, new text). For each, the tool copies the working tree to a temporary
directory, applies the patches there (the repository is never touched), runs the tests that
should catch it and reports caught (a test failed) or SURVIVED (all passed). It stops with exit
status 2 before running anything if an old text is missing or not unique: a mutant that no
longer applies must be rewritten, not silently skipped.

Why a curated list rather than a mutation library (mutmut, cosmic-ray): the bugs that matter
here are physical (a sign, a swapped index, a wrong load), few and known; a library's thousands
of operator mutants of every line would take hours on this suite (the controller is compiled
C, ~30 s per changed model) and bury these few in noise.

Not part of CI (minutes, not seconds). Run it before closing an issue that touches physics,
the judge or the controller, and put the table in the closing note::

    nice -n 5 python tools/mutate.py               # every mutant, baseline first
    python tools/mutate.py --list                  # names and where they apply
    python tools/mutate.py --only judge_ignores_yaw road_departure_late

Compiled controllers of mutated models go to their own cache (``--cache``, default
``~/.cache/mpcc-testbed-mutants``), so the shared one is not filled with mutants' libraries.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IGNORE = shutil.ignore_patterns(
    ".git", ".venv", "__pycache__", "*.egg-info", ".pytest_cache", ".ruff_cache", "build"
)


@dataclass(frozen=True)
class Mutant:
    name: str
    why: str  # the bug in words
    patches: tuple[tuple[str, str, str], ...]  # (file, exact old text, new text)
    tests: tuple[str, ...]  # pytest arguments: the tests that should catch it


JUDGE = "scenarios/loop/judge.py"
MODEL = "mpcc/model.py"
JUDGE_TESTS = ("tests/test_judge.py", "tests/test_closed_loop.py")
MODEL_TESTS = ("tests/test_model.py", "tests/test_controller.py", "tests/test_closed_loop_real.py")

MUTANTS = (
    Mutant(
        "judge_ignores_yaw",
        "the judge's footprint always axis-aligned",
        (
            (JUDGE, "fp.circle_clearance_m(x, y, yaw, o.x_m",
             "fp.circle_clearance_m(x, y, 0.0, o.x_m"),
            (JUDGE, "fp.outline(x, y, yaw)", "fp.outline(x, y, 0.0)"),
        ),
        JUDGE_TESTS,
    ),
    Mutant(
        "road_departure_late",
        "road departure judged 0.3 m beyond the edge",
        ((JUDGE, "if margin < 0.0 and not self.left_road:",
          "if margin < -0.3 and not self.left_road:"),),
        JUDGE_TESTS,
    ),
    Mutant(
        "edge_margin_generous",
        "the road's edge margin 0.3 m too large (every margin, not only the event)",
        (("scenarios/road.py", "return float(0.5 * self.width_m - np.max(np.abs(lateral)))",
          "return float(0.5 * self.width_m - np.max(np.abs(lateral)) + 0.3)"),),
        ("tests/test_scenario_road.py", *JUDGE_TESTS),
    ),
    Mutant(
        "collision_late",
        "a collision counted only 0.1 m deep",
        ((JUDGE, "if c < 0.0 and i not in self.collided:",
          "if c < -0.1 and i not in self.collided:"),),
        JUDGE_TESTS,
    ),
    Mutant(
        "footprint_offset_flipped",
        "the footprint's centre ahead of the CoG instead of behind it (sign)",
        ((JUDGE, "return float(front) - 0.5 * float(geometry.length_m)",
          "return 0.5 * float(geometry.length_m) - float(front)"),),
        JUDGE_TESTS,
    ),
    Mutant(
        "friction_row_other_axle",
        "each friction-circle row bounded with the other axle's load",
        (("mpcc/ocp.py",
          "soft += [fx_kn[i] - cap * fz[i] / 1000.0, -fx_kn[i] - cap * fz[i] / 1000.0]",
          "soft += [fx_kn[i] - cap * fz[(i + 2) % 4] / 1000.0, "
          "-fx_kn[i] - cap * fz[(i + 2) % 4] / 1000.0]"),),
        ("tests/test_controller.py",),
    ),
    Mutant(
        "tv_sign_flipped",
        "the yaw moment of a left/right force difference with the wrong sign",
        ((MODEL, "+ 0.5 * v.track_front_m * ((fx[1] - fx[0]) * c + (fy[0] - fy[1]) * sn)",
          "+ 0.5 * v.track_front_m * ((fx[0] - fx[1]) * c + (fy[0] - fy[1]) * sn)"),
         (MODEL, "rear_diff = fx[3] - fx[2]\n", "rear_diff = fx[2] - fx[3]\n"),
         (MODEL, "rear_diff = (fx[3] - fx[2]) * cr", "rear_diff = (fx[2] - fx[3]) * cr")),
        MODEL_TESTS,
    ),
    Mutant(
        "roll_split_swapped",
        "front and rear roll-stiffness shares swapped",
        ((MODEL, "shift_f = v.roll_stiffness_front_share * mass",
          "shift_f = (1.0 - v.roll_stiffness_front_share) * mass"),
         (MODEL, "shift_r = (1.0 - v.roll_stiffness_front_share) * mass",
          "shift_r = v.roll_stiffness_front_share * mass")),
        MODEL_TESTS,
    ),
    Mutant(
        "lateral_transfer_halved",
        "half the lateral load transfer",
        ((MODEL, "return [front - shift_f, front + shift_f, rear - shift_r, rear + shift_r]",
          "return [front - 0.5 * shift_f, front + 0.5 * shift_f, rear - 0.5 * shift_r, "
          "rear + 0.5 * shift_r]"),),
        MODEL_TESTS,
    ),
    Mutant(
        "longitudinal_transfer_flipped",
        "braking moves load to the rear",
        ((MODEL, "front = 0.5 * mass * (v.gravity_mps2 * v.lr_m - ax * h) / wb",
          "front = 0.5 * mass * (v.gravity_mps2 * v.lr_m + ax * h) / wb"),
         (MODEL, "rear = 0.5 * mass * (v.gravity_mps2 * v.lf_m + ax * h) / wb",
          "rear = 0.5 * mass * (v.gravity_mps2 * v.lf_m - ax * h) / wb")),
        MODEL_TESTS,
    ),
    Mutant(
        "drag_halved",
        "half the aerodynamic drag",
        ((MODEL, "drag = 0.5 * v.air_density_kgpm3", "drag = 0.25 * v.air_density_kgpm3"),),
        ("tests/test_model.py",),
    ),
    Mutant(
        "friction_circle_30pc",
        "the tyre's friction circle 30 % too large",
        (("mpcc/tyre.py", "return smooth_max(peak**2 - fx**2, floor_sq, floor_sq, ops)",
          "return smooth_max((1.3 * peak) ** 2 - fx**2, floor_sq, floor_sq, ops)"),),
        ("tests/test_tyre.py", "tests/test_model.py"),
    ),
    Mutant(
        "coupling_exponent_printed",
        "the combined-slip exponent c3 instead of 1/c3 (ERRATA 5 undone)",
        (("mpcc/tyre.py", "** (1.0 / tp.c3)  # ERRATA 5", "** (tp.c3)  # ERRATA 5"),),
        ("tests/test_tyre.py",),
    ),
    Mutant(
        "controller_targets_standstill",
        "the controller's speed reference zero: it brakes to a stop before obstacle 1",
        (("mpcc/controller.py", "p[:, ocp.P_VDES] = self.target_speed_mps",
          "p[:, ocp.P_VDES] = 0.0 * self.target_speed_mps"),),
        ("tests/test_closed_loop_real.py::test_acceptance_tv_ca_clears_the_double_lane_change",),
    ),
    Mutant(
        "wheel_outputs_swapped",
        "the controller's commanded wheel forces sent left/right swapped",
        (("mpcc/controller.py", "forces = states[1, 8:12].copy()",
          "forces = states[1, [9, 8, 11, 10]].copy()"),),
        ("tests/test_closed_loop_real.py",),
    ),
)  # fmt: skip


def check_patches(mutants: tuple[Mutant, ...], root: Path) -> list[str]:
    """Every problem with the list, as messages: missing or repeated old texts, missing tests."""
    problems = []
    for m in mutants:
        for path, old, _new in m.patches:
            f = root / path
            if not f.is_file():
                problems.append(f"{m.name}: file {path} not found")
                continue
            n = f.read_text(encoding="utf-8").count(old)
            if n != 1:
                problems.append(f"{m.name}: old text found {n} times in {path} (need 1): {old!r}")
        for t in m.tests:
            if not (root / t.split("::")[0]).exists():
                problems.append(f"{m.name}: test path {t} not found")
    return problems


def copy_tree(dest: Path) -> Path:
    shutil.copytree(ROOT, dest, ignore=IGNORE)
    return dest


def apply(m: Mutant, root: Path) -> None:
    for path, old, new in m.patches:
        f = root / path
        text = f.read_text(encoding="utf-8")
        f.write_text(text.replace(old, new, 1), encoding="utf-8")


def run_tests(
    root: Path, tests: tuple[str, ...], timeout_s: float, cache: Path, every: bool = False
) -> tuple[str, str]:
    """(outcome, detail): caught | SURVIVED | timeout | error; ``every``: do not stop at the
    first failure, name every failing test."""
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PYTHONPATH"] = str(root)
    env["MPCC_TESTBED_CACHE"] = str(cache)
    stop = [] if every else ["-x"]
    cmd = [sys.executable, "-m", "pytest", *stop, "-q", "-rf", "-p", "no:cacheprovider", *tests]
    try:
        res = subprocess.run(
            cmd, cwd=root, env=env, capture_output=True, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        return "timeout", f"no result within {timeout_s:g} s"
    if res.returncode == 0:
        return "SURVIVED", ""
    if res.returncode == 1:
        failed = [f.split("::", 1)[-1] for f in re.findall(r"^FAILED (\S+)", res.stdout, re.M)]
        if every:
            return "caught", f"{len(failed)} failed: " + ", ".join(failed)
        return "caught", failed[0] if failed else "(a test failed)"
    tail = (res.stdout + res.stderr).strip().splitlines()[-3:]
    return "error", f"pytest exit {res.returncode}: " + " | ".join(tail)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these mutants")
    ap.add_argument("--timeout", type=float, default=400.0, help="per mutant, s (default 400)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    ap.add_argument(
        "--every-failure",
        action="store_true",
        help="run each subset to the end, name every failure",
    )
    ap.add_argument(
        "--cache",
        type=Path,
        default=Path.home() / ".cache" / "mpcc-testbed-mutants",
        help="compiled-controller cache for the runs",
    )
    args = ap.parse_args(argv)

    mutants = MUTANTS
    if args.only:
        unknown = set(args.only) - {m.name for m in MUTANTS}
        if unknown:
            print(f"unknown mutant(s): {', '.join(sorted(unknown))}", file=sys.stderr)
            return 2
        mutants = tuple(m for m in MUTANTS if m.name in args.only)
    problems = check_patches(mutants, ROOT)
    if problems:
        print("mutants that no longer apply (rewrite them):", file=sys.stderr)
        for p in problems:
            print(f"  {p}", file=sys.stderr)
        return 2
    if args.list:
        for m in mutants:
            files = sorted({p for p, _, _ in m.patches})
            print(f"{m.name:30s} {', '.join(files):28s} {m.why}")
        return 0

    args.cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="mutate-") as tmp:
        if not args.no_baseline:
            tests = tuple(dict.fromkeys(t for m in mutants for t in m.tests))
            t0 = time.perf_counter()
            outcome, detail = run_tests(
                copy_tree(Path(tmp) / "baseline"), tests, 2 * args.timeout, args.cache
            )
            print(
                f"baseline ({len(tests)} test files): {time.perf_counter() - t0:.0f} s", flush=True
            )
            if outcome != "SURVIVED":  # the unmutated tree must pass
                print(f"baseline does not pass ({outcome}): {detail}", file=sys.stderr)
                return 2
        rows = []
        for m in mutants:
            root = copy_tree(Path(tmp) / m.name)
            apply(m, root)
            t0 = time.perf_counter()
            outcome, detail = run_tests(root, m.tests, args.timeout, args.cache, args.every_failure)
            rows.append((m, outcome, detail, time.perf_counter() - t0))
            print(f"{m.name}: {outcome} ({rows[-1][3]:.0f} s) {detail}", flush=True)
            shutil.rmtree(root, ignore_errors=True)

    print()
    print("| mutant | bug | result | first failing test | s |")
    print("|---|---|---|---|---|")
    for m, outcome, detail, dt in rows:
        print(f"| {m.name} | {m.why} | {outcome} | {detail} | {dt:.0f} |")
    caught = sum(1 for _, o, _, _ in rows if o in ("caught", "timeout"))
    print(f"\n{caught}/{len(rows)} caught")
    if any(o == "error" for _, o, _, _ in rows):
        return 2
    return 0 if caught == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
