"""Gaps, rows of obstacles and the road width in the MuJoCo closed loop (issue 13).

The shipped scenarios ``gate.toml`` (two posts 2.25 m apart edge to edge on the reference: the
car, 1.846 m wide, has 0.2 m on each side) and ``slalom.toml`` (five posts 18 m apart,
alternately 1 m left and right), run with the CA variants; and the paper's double lane change
on roads 8, 10, 12 and 20 m wide, whose outcome must not depend on the width (the wide roads
once drove into obstacle 0 without reacting: the swerve guess sat where the priority weight
vanishes, mpcc.controller.Controller._swerve_guess; then the 10 m road let the car swing out
too far while its steering lagged the plan: mpcc.controller.steer_command), with the MuJoCo
car and with the controller's own model as the plant. The runner's footprint judge decides, as
in `mpcc-testbed run`. Each run is 2-3 s of CPU (the controller is compiled once per session).

The plant is the MuJoCo car as built: it understeers (roll and compliance steer, 2.3 deg/g),
and the controller's model carries the suspension steer identified from it
(``vehicle.lateral_accel_steer_*``, `mpcc-testbed fit-understeer`). With the paper's model
(0.09 deg/g, ``scenarios/mismatch/paper_model.toml``) the double lane change on 9-10 m roads
hit obstacle 1: the car turned less than planned on the way back (docs/results.md).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from scenarios.loop.closed_loop import run_closed_loop
from scenarios.loop.summary import build_summary
from scenarios.scenario import load_scenario, parse_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
CA_VARIANTS = ("tv-ca", "notv-ca")


def _run(name: str, variant: str, speed_mps: float | None = None, **changes) -> dict:
    sc = load_scenario(SCENARIOS / name).with_changes(
        variant=variant, start_speed_mps=speed_mps, target_speed_mps=speed_mps, **changes
    )
    return build_summary(run_closed_loop(sc))


@pytest.mark.parametrize("variant", CA_VARIANTS)
@pytest.mark.parametrize("kmh", [30.0, 50.0, 70.0])
def test_the_gate_is_driven_through_without_touching(variant: str, kmh: float) -> None:
    v = kmh / 3.6
    # until the car's rear is 10 m past the posts (x = 80 m), at the entry speed
    summary = _run("gate.toml", variant, v, duration_s=(80.0 + 2.55 + 10.0) / v)
    assert summary["completed"], summary["abort_message"]
    assert not summary["collision"] and not summary["left_road"]
    left, right = summary["min_clearance_m"]
    assert left > 0.0 and right > 0.0  # the footprint clears both posts
    # through the gate, not stopped in front of it nor around a post (the posts are 0.2 m
    # from a car on the axis: clearing both means passing between them)
    assert summary["min_speed_mps"] > 0.5 * v
    assert max(left, right) < 0.4


@pytest.mark.parametrize("variant", CA_VARIANTS)
def test_the_slalom_is_driven_without_touching(variant: str) -> None:
    summary = _run("slalom.toml", variant)
    assert summary["completed"], summary["abort_message"]
    assert not summary["collision"]
    assert min(summary["min_clearance_m"]) > 0.0  # all five posts
    assert summary["min_speed_mps"] > 5.0  # weaved, not crept through


def _double_lane_change(variant: str, width_m: float, plant_factory=None) -> dict:
    """The paper's double lane change on a road ``width_m`` wide, until obstacle 1 is
    passed (7 s)."""
    base = load_scenario(SCENARIOS / "double_lane_change.toml")
    data = base.with_changes(variant=variant, duration_s=7.0).to_dict()
    data["road"]["width_m"] = width_m
    source = data.pop("source")
    scenario = parse_scenario(data, source=source)
    return build_summary(run_closed_loop(scenario, plant_factory=plant_factory))


@pytest.mark.parametrize("variant", CA_VARIANTS)
def test_double_lane_change_outcome_does_not_depend_on_road_width(variant: str) -> None:
    """Both obstacles are cleared on 8, 9, 10, 12 and 20 m roads alike. On 10, 12 and 20 m
    both CA variants once drove into obstacle 0 with zero lateral acceleration (the swerve
    guess); then, on 9-10 m, tv-ca hit obstacle 1 and notv-ca left the road: without the 8 m
    road's edge to stop it the car swung out further past obstacle 0 than planned, its
    steering ~85 ms behind the plan's (limits.steer_lag_s, mpcc.controller.steer_command), and
    came back too late; then, with the lead, 9-10 m still hit obstacle 1 on the car as built
    while the controller believed the paper's nearly neutral model (it turned back less than
    planned): the identified suspension steer closed that. (From 12 m on, obstacle 1 can be
    passed on its left as well.)"""
    for width in (8.0, 9.0, 10.0, 12.0, 20.0):
        summary = _double_lane_change(variant, width)
        assert summary["completed"], (width, summary["abort_message"])
        assert summary["collided_obstacles"] == [], (width, summary["min_clearance_m"])
        assert min(summary["min_clearance_m"]) > 0.0, (width, summary["min_clearance_m"])
        assert not summary["left_road"], (width, summary["min_edge_margin_m"])
        assert summary["max_lateral_acc_mps2"] > 5.0  # a swerve, not a drive into it


@pytest.mark.parametrize("variant", CA_VARIANTS)
def test_with_its_own_model_as_the_plant_the_road_width_changes_nothing(variant: str) -> None:
    """No plant-model mismatch (--plant model): the controller alone clears both obstacles on
    8, 10 and 20 m roads (issue 13: on 10-20 m it once drove into obstacle 0, with the model as
    the plant too). On 8 and 10 m obstacle 1 has no room on its left (the car needs 1.85 m;
    10 m leaves 1.6 m to the edge clearance), so the manoeuvre is the same one: measured
    2026-12-17, 0.24-0.34 m on each obstacle, at most 0.06 m from the 8 m road's; a margin
    below 0.1 m, or 0.15 m away from the 8 m road's, is another manoeuvre. On 20 m the car,
    already left of obstacle 1 after the first swerve, passes it on its left, where the
    reference pulls the car towards it: the margin is what the contouring cost leaves inside
    D_Sft,O, and it is sensitive (0.22-0.25 m; notv-ca 0.06 m with the 85 ms steering-lag
    belief before fit-steer-lag's 101 ms): cleared, not held to the same margin."""
    from scenarios.loop.model_plant import ModelPlant

    clearances = {}
    for width in (8.0, 10.0, 20.0):
        summary = _double_lane_change(variant, width, ModelPlant)
        assert summary["collided_obstacles"] == [] and not summary["left_road"], width
        assert min(summary["min_clearance_m"]) > 0.0, (width, summary["min_clearance_m"])
        clearances[width] = summary["min_clearance_m"]
    for width in (8.0, 10.0):  # the same manoeuvre: obstacle 1 passed on its right
        clear = clearances[width]
        assert min(clear) > 0.1, (width, clearances)
        assert max(abs(a - b) for a, b in zip(clear, clearances[8.0], strict=True)) < 0.15, (
            width, clearances,
        )  # fmt: skip
