"""The closed loop with the real pair: the MuJoCo plant and the MPCC (issue 5's acceptance).

The double lane change with ``tv-ca`` is the acceptance test (a few seconds once the controller
is compiled); the rest are short straight runs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from acceptance import acceptance_failures

from scenarios.loop.closed_loop import run_closed_loop
from scenarios.loop.summary import build_summary, without_timings
from scenarios.report.outputs import write_run_outputs
from scenarios.scenario import load_scenario, parse_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
ENTITIES = {
    "world/road/centre", "world/road/left", "world/road/right", "world/obstacles", "world/car",
    "world/car/body", "world/prediction", "signals/state/vx_mps", "signals/state/yaw_rate_degps",
    "signals/state/sideslip_deg", "signals/state/ay_mps2", "signals/wheels/fx_N/fl",
    "signals/wheels/fy_N/fr", "signals/wheels/fz_N/rl", "signals/wheels/slip_angle_deg/rr",
    "signals/wheels/slip_ratio/fl", "signals/command/steer_deg", "signals/command/fx_N/rr",
    "signals/yaw_moment/tv_Nm", "signals/yaw_moment/total_Nm", "signals/solver/solve_time_ms",
    "signals/solver/iterations",
}  # fmt: skip


def short_straight():
    return load_scenario(SCENARIOS / "straight.toml").with_changes(duration_s=2.0)


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("straight")
    log = run_closed_loop(short_straight())
    return log, write_run_outputs(log, out, figure=False), out


def test_short_straight_run_completes_and_holds_its_speed(straight_run) -> None:
    log, summary, out = straight_run
    assert summary["completed"] is True, summary["abort_message"]
    assert summary["collision"] is False and summary["left_road"] is False
    assert log.steps == 40
    # on a straight road at the target speed the car neither swerves nor loses speed
    # (by symmetry to rounding: measured 6e-15 m; a left/right asymmetry of the plant or the
    # controller, e.g. one wheel's force or load misplaced, moves it by mm)
    assert np.max(np.abs(log.y_m)) < 1e-6
    # measured 2026-12-16: the speed dips 0.012 m/s below the target, sideslip 3e-15 deg (zero
    # by symmetry), one-step position error 5.2e-6 m RMS; bounds 10x that (the sideslip's is a
    # symmetry bound). A loop pairing a prediction with the wrong instant is off by 1 m.
    assert summary["min_speed_mps"] > 20.0 - 0.12
    assert summary["peak_sideslip_deg"] < 1e-6
    assert summary["prediction_error"]["position_m"] < 5e-5
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["provenance"]["controller_param_hash"]


def test_the_recording_reads_back_with_its_entities(straight_run) -> None:
    from rerun.chunk import RrdReader

    _, _, out = straight_run
    chunks = RrdReader(out / "recording.rrd").stream().to_chunks()
    entities = {c.entity_path.lstrip("/") for c in chunks}
    assert ENTITIES <= entities, sorted(ENTITIES - entities)


def test_same_scenario_twice_gives_the_same_summary_and_logged_data(tmp_path) -> None:
    from scenarios.report.recording import compare_recordings

    sc = load_scenario(SCENARIOS / "straight.toml").with_changes(duration_s=1.0)
    a = write_run_outputs(run_closed_loop(sc), tmp_path / "a", figure=False)
    b = write_run_outputs(run_closed_loop(sc), tmp_path / "b", figure=False)
    assert a["completed"] is True and a["controller_steps"] == 20  # an identical crash is not
    assert without_timings(a) == without_timings(b)
    assert (
        compare_recordings(tmp_path / "a" / "recording.rrd", tmp_path / "b" / "recording.rrd") == []
    )


@pytest.fixture(scope="module")
def double_lane_change(tmp_path_factory):
    # the car as built (roll and compliance steer, models/README.md): the controller's model
    # carries the suspension steer identified from it (mpcc/params.toml, fit-understeer)
    scenario = load_scenario(SCENARIOS / "double_lane_change.toml")
    log = run_closed_loop(scenario)
    return scenario, log, write_run_outputs(log, tmp_path_factory.mktemp("dlc"), figure=False)


@pytest.mark.slow
def test_acceptance_tv_ca_clears_the_double_lane_change(double_lane_change) -> None:
    scenario, log, summary = double_lane_change
    assert scenario.controller.variant == "tv-ca"
    # completed, no collision, on the road, past the last obstacle, never below the paper's
    # 16 m/s nor beyond its 7.5 deg sideslip, each obstacle cleared by 0.2 m
    # (the reasons are in acceptance.py)
    assert acceptance_failures(log, summary, scenario) == []


@pytest.mark.slow
def test_against_the_mujoco_car_the_controller_predicts_its_yaw_rate(double_lane_change) -> None:
    """The MuJoCo car is a plant the controller's model did not come from: a model bug (a
    flipped torque-vectoring sign, left and right wheel forces swapped on the way out) shows
    as a one-step prediction error the mismatch alone does not give. Measured 2026-12-16 on
    the fixture's rigid-toe plant: RMS 0.008 rad/s, 0.46 mm; with a flipped TV sign
    0.089 rad/s, with swapped outputs 0.066 rad/s. Bound 0.025 rad/s: an error e each 50 ms
    step grows to ~e x 0.4 s = 0.01 rad of heading over the horizon, 9 cm off the plan at
    22 m/s, the scale of the clearance margins themselves. (The car as built, with its roll
    and compliance steer, gives 0.031 rad/s: that mismatch is measured in test_mismatch.py.)"""
    _, log, summary = double_lane_change
    pe = summary["prediction_error"]
    assert pe["steps"] == log.steps == 200  # the whole run, every step compared
    assert pe["yaw_rate_radps"] < 0.025
    # 10x the measured 0.46 mm: a step paired with the wrong instant is off by 1.1 m
    assert pe["position_m"] < 5e-3
    assert summary["peak_tv_yaw_moment_Nm"] > 1000.0  # torque vectoring was used: sharp


def test_with_its_own_model_as_the_plant_the_controller_predicts_the_next_state() -> None:
    """No plant-model mismatch: the one-step prediction error is integration error only."""
    from scenarios.loop.model_plant import ModelPlant

    # start 0.5 m left of the reference: the controller steers back (yaw rate peaks ~0.2 rad/s)
    data = load_scenario(SCENARIOS / "straight.toml").to_dict()
    data["start"]["lateral_offset_m"] = 0.5
    data.pop("source")
    sc = parse_scenario(data)
    log = run_closed_loop(sc, plant_factory=ModelPlant)
    summary = build_summary(log)
    assert summary["completed"] is True
    assert max(abs(r) for r in log.yaw_rate_radps) > 0.03  # it did manoeuvre
    pe = summary["prediction_error"]
    assert pe["steps"] == 60
    # What is left is the controller's RK2 at 50 ms against the plant's RK2 at 10 ms (measured
    # 0.4 mm and 0.004 rad/s RMS here). A loop that paired a prediction with the wrong instant
    # would be off by a step's motion: 1 m in position.
    assert pe["position_m"] < 5e-3
    assert pe["yaw_rate_radps"] < 0.01


def test_the_plant_table_reaches_the_plant() -> None:
    from scenarios.loop.closed_loop import make_plant

    data = load_scenario(SCENARIOS / "straight.toml").to_dict()
    data.pop("source")
    base = make_plant(parse_scenario(data))
    data["plant"].update(friction=[0.9, 0.8, 0.7, 0.6], payload_kg=200.0)
    data["plant"]["payload_position_m"] = [-1.0, 0.0, 0.2]
    loaded = make_plant(parse_scenario(data))
    assert list(loaded.friction) == pytest.approx([0.9, 0.8, 0.7, 0.6])
    assert loaded.geometry.mass_kg == pytest.approx(base.geometry.mass_kg + 200.0, abs=1e-6)
    assert loaded.geometry.lf_m > base.geometry.lf_m  # payload behind the CoG moves it back
