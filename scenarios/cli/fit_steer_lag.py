"""``mpcc-testbed fit-steer-lag``: identify the controller's steering-lag belief
(``limits.steer_lag_s``) from the plant's steering: ramps and a chirp of the road-wheel angle
command at a constant speed (scenarios.mismatch.steer_lag_fit)."""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

from scenarios.mismatch.steer_lag_fit import (
    FIT_NAME,
    OVERLAY_NAME,
    SteerLagSpec,
    fit_steer_lag,
    overlay_text,
    plant_vehicle_factory,
    table,
)
from scenarios.mismatch.vehicles import ValidationError


def _amplitudes(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of numbers") from None
    if not values or any(not (0.0 < v <= 10.0) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: amplitudes must be in (0, 10] deg")
    return values


def add_arguments(parser) -> None:
    d = SteerLagSpec()
    parser.add_argument("--out", default="out/steer_lag_fit", help="output directory")
    parser.add_argument(
        "--speed", type=float, default=d.speed_mps,
        help="the constant speed of the manoeuvres in m/s (default %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--amplitudes", type=_amplitudes, default=d.amplitudes_deg, metavar="DEG[,DEG...]",
        help="road-wheel angle amplitudes of the ramps and chirps in deg (default 1,3: the "
        "tyres linear, and larger)",
    )  # fmt: skip
    parser.add_argument(
        "--fit-max-frequency", type=float, default=d.fit_max_frequency_hz, metavar="HZ",
        help="the chirp's part below this enters the lag fit (default %(default)s Hz; the "
        "sweep runs 0.2-3 Hz)",
    )  # fmt: skip
    parser.add_argument(
        "--rigid-toe",
        action="store_true",
        help="the plant without its roll and compliance steer",
    )


def main(args) -> int:
    def fail(msg: str) -> int:
        print(f"mpcc-testbed: error: {msg}", file=sys.stderr)
        return 2

    spec = SteerLagSpec(
        speed_mps=args.speed,
        amplitudes_deg=tuple(args.amplitudes),
        fit_max_frequency_hz=args.fit_max_frequency,
    )
    try:
        spec.check()
    except ValueError as exc:
        return fail(str(exc).replace("speed_mps", "--speed", 1).replace(
            "fit_max_frequency_hz", "--fit-max-frequency", 1
        ))  # fmt: skip
    from scenarios.loop.summary import replaced_atomically
    from scenarios.report.outputs import OutputDirError, claimed_output_dir, interrupts_deferred

    amps = ",".join(f"{a:g}" for a in spec.amplitudes_deg)
    command = (
        f"mpcc-testbed fit-steer-lag --speed {spec.speed_mps:g} --amplitudes {amps} "
        f"--fit-max-frequency {spec.fit_max_frequency_hz:g}"
        + (" --rigid-toe" if args.rigid_toe else "")
    )
    date = datetime.datetime.now(datetime.UTC).date().isoformat()
    try:
        with claimed_output_dir(Path(args.out)) as out:  # before the fit: a bad --out costs none
            try:
                fit = fit_steer_lag(
                    plant_vehicle_factory(suspension_steer=not args.rigid_toe),
                    spec,
                    log=lambda m: print(m, flush=True),
                )
            except ValidationError as exc:
                print(f"mpcc-testbed: error: {exc}", file=sys.stderr)
                return 1
            fit["command"] = command
            fit["date"] = date
            text = overlay_text(fit, command, date)
            with interrupts_deferred():
                with replaced_atomically(out / FIT_NAME) as tmp:
                    tmp.write_text(json.dumps(fit, indent=2) + "\n", encoding="utf-8")
                with replaced_atomically(out / OVERLAY_NAME) as tmp:
                    tmp.write_text(text, encoding="utf-8")
    except OutputDirError as exc:
        return fail(f"--out {exc}")
    print(table(fit))
    print("put in mpcc/params.toml (or pass as --params):")
    print(text, end="")
    print(f"wrote {out / FIT_NAME} and {out / OVERLAY_NAME}")
    return 0
