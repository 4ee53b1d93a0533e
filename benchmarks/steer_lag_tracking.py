"""The closed loop's steering and lateral prediction errors with each steering-lag belief.

For each ``limits.steer_lag_s`` given (default: 0.085 s, the loop's 2 zeta / omega_n copied from
models/plant.toml before; 0.101 s, the fit-steer-lag fit), each plant (rigid toe; as built)
and each CA variant, runs the paper's double lane change (MuJoCo) and prints the controller's
one-step steering prediction error (the plan's road-wheel angle at T_s against the angle the
plant reached then) and its position error 0.5 s ahead (the plan's 10th stage against the
plant), RMS and max, with the outcome. Deterministic; ~3 s of CPU per run.

    PYTHONPATH=$PWD python benchmarks/steer_lag_tracking.py [--lags 0.085,0.101]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from scenarios.loop.closed_loop import run_closed_loop
from scenarios.loop.summary import build_summary
from scenarios.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "double_lane_change.toml"
STEER = 7  # the road-wheel angle's index in the controller's state (mpcc.model)
AHEAD = 10  # stages: 0.5 s at T_s = 50 ms


def errors(log) -> dict[str, float]:
    """One-step steering (deg) and 0.5 s position (m) prediction errors of a run."""
    plans = log.predicted_states
    steer, x, y = (np.asarray(v, dtype=float) for v in (log.steer_rad, log.x_m, log.y_m))
    k = min(len(plans), len(steer) - 1)
    e1 = np.array([plans[i][1, STEER] - steer[i + 1] for i in range(k)])
    far = range(k - AHEAD + 1)
    e10 = np.array(
        [
            math.hypot(plans[i][AHEAD, 0] - x[i + AHEAD], plans[i][AHEAD, 1] - y[i + AHEAD])
            for i in far
        ]
    )
    return {
        "steer_rms_deg": math.degrees(float(np.sqrt(np.mean(e1**2)))),
        "steer_max_deg": math.degrees(float(np.max(np.abs(e1)))),
        "position_rms_m": float(np.sqrt(np.mean(e10**2))),
        "position_max_m": float(np.max(e10)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--lags", default="0.085,0.101", help="steer_lag_s values, s")
    args = parser.parse_args()
    lags = [float(v) for v in args.lags.split(",")]
    print("variant  plant     lag s  steer RMS/max deg  pos 0.5 s RMS/max m  outcome")
    for variant in ("tv-ca", "notv-ca"):
        for rigid in (True, False):
            for lag in lags:
                sc = load_scenario(SCENARIO).with_changes(
                    {"plant.suspension_steer": not rigid, "controller.limits.steer_lag_s": lag},
                    variant=variant,
                )
                log = run_closed_loop(sc)
                s, e = build_summary(log), errors(log)
                ok = s["completed"] and not s["collision"] and not s["left_road"]
                clear = ",".join(f"{c:.2f}" for c in s["min_clearance_m"])
                print(
                    f"{variant:<8} {'rigid' if rigid else 'as built':<9} {lag:.3f}  "
                    f"{e['steer_rms_deg']:.3f} / {e['steer_max_deg']:.3f}      "
                    f"{e['position_rms_m']:.3f} / {e['position_max_m']:.3f}        "
                    f"{'clear' if ok else 'FAIL'} ({clear} m)",
                    flush=True,
                )


if __name__ == "__main__":
    main()
