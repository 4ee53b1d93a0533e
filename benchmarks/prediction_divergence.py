"""Which predicted states leave the plant's first: the plan against what the car then did.

Issue 13, item 3: the MuJoCo car passes wider than the controller predicts; which states
diverge first? Each controller step logs its whole predicted trajectory
(``RunLog.predicted_states``, N + 1 states T_s apart). This script runs the paper's double lane
change (tv-ca, rti) for each controller belief (mpcc/params.toml as shipped; ``--params``
overlays, by default scenarios/mismatch/paper_model.toml, the paper's model without the
identified suspension steer) against each plant (as built; rigid toe), and prints, for
look-aheads of 1, 5, 10 and 20 steps (0.05-1 s at the shipped T_s), the RMS and the largest
error of the steering angle, yaw rate, lateral velocity, heading and lateral position, each also
as a fraction of the signal's own peak in the run (so the states compare on one scale). Outcomes,
not speed: deterministic, ~3 s of CPU per run.

    PYTHONPATH=$PWD python benchmarks/prediction_divergence.py
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from scenarios.loop.closed_loop import run_closed_loop
from scenarios.scenario import load_scenario
from scenarios.studies.params_overlay import apply_overlay, load_overlay

ROOT = Path(__file__).resolve().parents[1]
# (name, index in the prediction's state, RunLog truth field, printed unit, factor to it)
STATES = (
    ("steer", 7, "steer_rad", "deg", math.degrees(1.0)),
    ("yaw rate", 5, "yaw_rate_radps", "deg/s", math.degrees(1.0)),
    ("v_y", 4, "vy_mps", "m/s", 1.0),
    ("heading", 2, "yaw_rad", "deg", math.degrees(1.0)),
    ("y", 1, "y_m", "m", 1.0),
)
LOOK_AHEADS = (1, 5, 10, 20)


def divergence(log) -> dict[str, dict[int, tuple[float, float, float]]]:
    """Per state and look-ahead i (steps): (RMS, max |error|, RMS / the signal's peak)."""
    plans = log.predicted_states
    out: dict[str, dict[int, tuple[float, float, float]]] = {}
    for name, idx, field, _, _ in STATES:
        truth = np.asarray(getattr(log, field), dtype=float)
        peak = float(np.max(np.abs(truth))) or 1.0
        out[name] = {}
        for i in LOOK_AHEADS:
            err = [
                plan[i, idx] - truth[k + i]
                for k, plan in enumerate(plans)
                if plan is not None and k + i < len(truth) and i < len(plan)
            ]
            e = np.asarray(err, dtype=float)
            rms = float(np.sqrt(np.mean(e**2))) if e.size else math.nan
            out[name][i] = (rms, float(np.max(np.abs(e))) if e.size else math.nan, rms / peak)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--params",
        type=Path,
        action="append",
        default=None,
        help="belief overlays (default: scenarios/mismatch/paper_model.toml)",
    )
    ap.add_argument("--variant", default="tv-ca")
    args = ap.parse_args()
    overlays = args.params or [ROOT / "scenarios" / "mismatch" / "paper_model.toml"]
    beliefs = [("shipped", None)] + [(p.stem, load_overlay(p)) for p in overlays]
    base = load_scenario(ROOT / "scenarios" / "double_lane_change.toml")
    for plant, changes in (("as built", {}), ("rigid toe", {"plant.suspension_steer": False})):
        for belief, overlay in beliefs:
            sc = base.with_changes(changes, variant=args.variant)
            if overlay:
                sc = apply_overlay(sc, overlay)
            log = run_closed_loop(sc)
            print(f"\n{args.variant}, belief {belief}, plant {plant}: RMS / max (RMS / peak)")
            print(f"{'state':10s}" + "".join(f"{f'{i * 50} ms ahead':>28s}" for i in LOOK_AHEADS))
            for (name, _, _, unit, k), row in zip(STATES, divergence(log).values(), strict=True):
                cells = "".join(
                    f"{f'{rms * k:.3f} / {mx * k:.3f} {unit} ({rel:.1%})':>28s}"
                    for rms, mx, rel in row.values()
                )
                print(f"{name:10s}{cells}", flush=True)


if __name__ == "__main__":
    main()
