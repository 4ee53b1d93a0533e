"""The closed loop with and without the identified suspension steer in the controller's model.

For each controller belief (mpcc/params.toml as shipped, with the suspension steer identified
by fit-understeer; ``--params`` overlays such as scenarios/mismatch/paper_model.toml, the
paper's model without it, or a new fit's understeer.toml) and
each plant (as built; rigid toe), runs the paper's double lane change on
roads 9/10/12 m wide (7 s, until obstacle 1 is passed, as tests/test_gaps_closed_loop.py) and
the slalom, with tv-ca and notv-ca, and prints one row per run: outcome, clearances, edge
margin and the one-step yaw-rate prediction error. Outcomes, not speed: deterministic.

    PYTHONPATH=$PWD python benchmarks/understeer_belief.py \
        --params scenarios/mismatch/paper_model.toml
"""

from __future__ import annotations

import argparse
from pathlib import Path

from scenarios.loop.closed_loop import run_closed_loop
from scenarios.loop.summary import build_summary
from scenarios.scenario import load_scenario, parse_scenario
from scenarios.studies.params_overlay import apply_overlay, load_overlay

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def _dlc(width_m: float):
    data = load_scenario(SCENARIOS / "double_lane_change.toml").with_changes(duration_s=7.0)
    data = data.to_dict()
    data["road"]["width_m"] = width_m
    source = data.pop("source")
    return parse_scenario(data, source=source)


def _row(name: str, belief: str, plant: str, variant: str, summary: dict) -> str:
    clear = ",".join(f"{c:.2f}" for c in summary["min_clearance_m"])
    outcome = "ok" if summary["completed"] else "aborted"
    if summary["collided_obstacles"]:
        outcome = f"hit {summary['collided_obstacles']}"
    if summary["left_road"]:
        outcome += " left-road"
    yaw = summary.get("prediction_error", {}).get("yaw_rate_radps", float("nan"))
    edge = summary.get("min_edge_margin_m", float("nan"))
    v_min = summary.get("min_speed_mps", float("nan"))
    return (
        f"{name:10s} {belief:12s} {plant:10s} {variant:8s} {outcome:18s} clear [{clear}] m "
        f"edge {edge:.2f} m v min {v_min:.1f} m/s yaw-rate pred RMS {yaw:.4f} rad/s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, action="append", default=[], help="belief overlays")
    ap.add_argument("--widths", default="9,10,12", help="road widths in m")
    ap.add_argument("--variants", default="tv-ca,notv-ca")
    ap.add_argument("--plants", default="as-built,rigid-toe")
    ap.add_argument("--no-shipped", action="store_true", help="skip mpcc/params.toml as it is")
    args = ap.parse_args()
    beliefs = ([] if args.no_shipped else [("shipped", None)]) + [
        (p.stem, load_overlay(p)) for p in args.params
    ]
    cases = [(f"dlc {w:g} m", _dlc(w)) for w in map(float, args.widths.split(","))]
    cases.append(("slalom", load_scenario(SCENARIOS / "slalom.toml")))
    for plant in args.plants.split(","):
        rigid = {"plant.suspension_steer": False} if plant == "rigid-toe" else {}
        for belief, overlay in beliefs:
            for name, base in cases:
                for variant in args.variants.split(","):
                    sc = base.with_changes(rigid, variant=variant)
                    if overlay:
                        sc = apply_overlay(sc, overlay)
                    summary = build_summary(run_closed_loop(sc))
                    print(_row(name, belief, plant, variant, summary), flush=True)


if __name__ == "__main__":
    main()
