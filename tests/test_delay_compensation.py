"""Measurement-delay compensation (mpcc.delay): the measured state predicted forward over its
age, from time stamps, with the commands sent.

(a) no delay: the plans are bit-identical to those with the compensation switched off;
(b) with the controller's own model as the plant and a 50 ms sensing delay the compensated
    car drives the undelayed car's path and predicts the next state as well, the uncompensated
    one does neither;
(c) the forward prediction agrees with an independent fine RK4 of the same dynamics;
(d) a bad age (negative, too old, NaN) plans from the measurement as it is, flagged, no crash.
"""

from __future__ import annotations

import logging
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from mpcc import Controller, Reference, VehicleState
from mpcc import model as vehicle_model
from mpcc.delay import DelayCompensator
from mpcc.ocp import prediction_params
from mpcc.params import load_params
from scenarios.controllers.mpcc_adapter import MpccAdapter
from scenarios.controllers.protocol import Measurement
from scenarios.loop.closed_loop import run_closed_loop
from scenarios.loop.model_plant import ModelPlant
from scenarios.loop.summary import build_summary
from scenarios.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
OFF = {"controller.solver.delay_compensation": False}


def _dlc(variant: str, **changes):
    sc = load_scenario(SCENARIOS / "double_lane_change.toml")
    return sc.with_changes(changes, variant=variant, duration_s=8.0)


@cache
def _model_run(variant: str, delay_s: float, compensation: bool):
    changes = {"sensing.delay_s": delay_s}
    if not compensation:
        changes |= OFF
    log = run_closed_loop(_dlc(variant, **changes), plant_factory=ModelPlant)
    return log, build_summary(log)


def test_no_delay_leaves_every_command_bit_identical() -> None:
    """Age 0 (the plant's clock and the controller's agree to ~1e-13 s) takes the path of the
    switched-off controller: the commands of a lane change with the model as the plant are the
    same to the last bit."""
    on, _ = _model_run("tv-ca", 0.0, True)
    off, _ = _model_run("tv-ca", 0.0, False)
    assert on.steps == off.steps == 160
    assert np.array_equal(np.asarray(on.cmd_steer_rad), np.asarray(off.cmd_steer_rad))
    assert np.array_equal(np.asarray(on.cmd_wheel_forces_N), np.asarray(off.cmd_wheel_forces_N))
    # the time stamps did reach the controller: it saw an age, and that age was 0
    ages = np.array([d["measurement_age_s"] for d in on.controller_info])
    assert ages.size == on.steps and np.all(np.abs(ages) < 1e-9)
    assert all(d["delay_compensated_s"] == 0.0 for d in on.controller_info)


@pytest.mark.parametrize("variant", ["tv-ca", "notv-ca"])
def test_a_50_ms_delay_is_compensated_with_the_model_as_the_plant(variant: str) -> None:
    """The lane change with a 50 ms sensing delay: the path's lateral deviation from the
    undelayed run's (at the same x) and the loop's one-step prediction error.

    Measured (2026-12-17): compensated, lateral RMS 7 mm (tv-ca) / 0.2 mm (notv-ca) and one-step
    error 0.3-0.4 mm (undelayed: 0.2 mm); uncompensated, 129 / 174 mm and 1.09 m (the plan
    starts where the car was 50 ms ago: a step's motion). What is left compensated is the
    steering inside an interval (the model plant reaches the lag's end value at a constant
    rate, the prediction follows the exponential) and the RK4/RK2 difference. Bounds: 30 mm
    and 5 mm, 4-10x the compensated figures, a quarter and 1/200 of the uncompensated ones."""
    ref, _ = _model_run(variant, 0.0, True)
    x_ref, y_ref = np.asarray(ref.x_m), np.asarray(ref.y_m)
    figures = {}
    for comp in (True, False):
        log, summary = _model_run(variant, 0.05, comp)
        assert summary["completed"], summary["abort_message"]
        y = np.interp(x_ref, np.asarray(log.x_m), np.asarray(log.y_m))
        figures[comp] = (
            float(np.sqrt(np.mean((y - y_ref) ** 2))),
            summary["prediction_error"]["position_m"],
        )
        compensated = [d["delay_compensated_s"] for d in log.controller_info]
        # from the second step on the held start measurement is 50 ms old (the first is 0)
        assert np.allclose(compensated[1:], 0.05 if comp else 0.0, atol=1e-9)
    (lat_on, pe_on), (lat_off, pe_off) = figures[True], figures[False]
    assert lat_on < 0.03 < lat_off, figures
    assert pe_on < 5e-3 < pe_off, figures


def _fine_rk4(x, schedule, t0, t1, lag_s, ts_s, params, h=1e-4):
    """An independent integration: classic RK4 at ``h`` of mpcc.model.dynamics (numpy) with
    the steering lag dδ/dt = (δ_cmd − δ)/τ and the force ramps evaluated in continuous time."""
    times = [c[0] for c in schedule]

    def command(t):
        return schedule[max(i for i, tc in enumerate(times) if tc <= t + 1e-12)]

    def f(z, t_mid):
        tc, steer, forces, before = command(t_mid)
        u = np.zeros(5)
        u[0] = (steer - z[7]) / lag_s
        if t_mid < tc + ts_s:
            u[1:] = (forces - before) / ts_s
        return vehicle_model.dynamics(z, u, params)

    z = np.array(x, dtype=float)
    n = round((t1 - t0) / h)
    for i in range(n):
        t = t0 + i * h
        tm = t + 0.5 * h  # the input of this step: the segment at its middle
        k1 = f(z, tm)
        k2 = f(z + 0.5 * h * k1, tm)
        k3 = f(z + 0.5 * h * k2, tm)
        k4 = f(z + h * k3, tm)
        z = z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return z


def test_the_forward_prediction_matches_a_fine_independent_integration() -> None:
    """From a measurement 130 ms old (taken mid-interval) over three commands, the prediction
    at ≤ 10 ms RK4 steps against RK4 at 0.1 ms: within 1e-6 (m, rad, m/s, rad/s)."""
    params = load_params()
    comp = DelayCompensator(params)
    lag = params.limits.steer_lag_s
    f0 = np.zeros(4)
    f1 = np.array([400.0, 900.0, 300.0, 1100.0])
    f2 = np.array([-300.0, 200.0, -600.0, 100.0])
    schedule = [
        (0.00, 0.02, np.array([100.0, 100.0, 200.0, 200.0]), f0),
        (0.05, 0.05, f1, np.array([100.0, 100.0, 200.0, 200.0])),
        (0.10, -0.03, f2, f1),
    ]
    for t, steer, forces, before in schedule:
        comp.record(t, steer, forces, before)
    x = np.array([5.0, 0.3, 0.05, 20.0, 0.2, 0.1, 5.0, 0.01, 0, 0, 0, 0], dtype=float)
    t_meas, t_now = 0.02, 0.15
    # the forces at the measurement: the first command's ramp, 40 % up
    x_start = x.copy()
    x_start[8:12] = schedule[0][3] + 0.4 * (schedule[0][2] - schedule[0][3])
    got = comp.predict(x, t_meas, t_now)
    ref = _fine_rk4(
        x_start, schedule, t_meas, t_now, lag, params.solver.sampling_time_s,
        prediction_params(params),
    )  # fmt: skip
    assert np.max(np.abs(got[:8] - ref[:8])) < 1e-6, got[:8] - ref[:8]
    assert np.allclose(got[8:], f2, atol=1e-6)  # the last ramp has just ended
    # it did move: 130 ms at 20 m/s
    assert got[0] - x[0] > 2.5 and abs(got[7] - x[7]) > 1e-3


def test_without_a_steering_lag_the_command_is_reached_by_the_intervals_end() -> None:
    params = load_params(overrides={"limits": {"steer_lag_s": 0.0}})
    comp = DelayCompensator(params)
    comp.record(0.0, 0.04, np.zeros(4), np.zeros(4))
    x = np.array([0, 0, 0, 20.0, 0, 0, 0, 0.0, 0, 0, 0, 0])
    mid = comp.predict(x, 0.0, 0.02)
    end = comp.predict(x, 0.0, 0.05)
    assert mid[7] == pytest.approx(0.4 * 0.04, abs=1e-12)  # a ramp ...
    assert end[7] == pytest.approx(0.04, abs=1e-12)  # ... reaching the command


STRAIGHT = Reference.from_curvature([0.0, 400.0], [0.0, 0.0])


def _state(time_s: float | None, y: float = 0.3) -> VehicleState:
    return VehicleState(0.0, y, 0.0, 20.0, 0.0, 0.0, 0.0, (0.0,) * 4, time_s=time_s)


@pytest.mark.parametrize(
    ("age_s", "reason"),
    [(-0.02, "negative age"), (0.6, "max_age"), (math.nan, "not finite")],
)
def test_a_bad_age_plans_from_the_measurement_with_a_flag(age_s, reason, caplog) -> None:
    """Negative (a measurement from the future), older than delay_compensation_max_age_s, or
    NaN: the plan is the one from the measurement as it is (as without time stamps), the step's
    stats and the adapter's info say so, and a warning is logged."""
    plain = Controller("tv-ca", STRAIGHT, [], 8.0, 20.0)
    ctrl = Controller("tv-ca", STRAIGHT, [], 8.0, 20.0)
    expected = plain.step(_state(None))
    with caplog.at_level(logging.WARNING, logger="mpcc.controller"):
        plan = ctrl.step(_state(1.0 - age_s if math.isfinite(age_s) else math.nan), now_s=1.0)
    assert plan.stats.delay_compensation.startswith("rejected") and reason in (
        plan.stats.delay_compensation
    )
    assert plan.stats.delay_compensated_s == 0.0
    assert np.array_equal(plan.states, expected.states)
    assert plan.steer_rad == expected.steer_rad
    assert any("delay compensation" in r.getMessage() for r in caplog.records)


def test_the_adapter_clock_counts_intervals_from_the_start() -> None:
    """now_s = t_0 + k·T_s: the MPCC sees the age of each measurement from its time stamp, not
    from any delay setting; here the same measurement (taken at t_0 = 2 s) ages by T_s a step
    and is predicted forward that far."""
    ctrl = Controller("tv-ca", STRAIGHT, [], 8.0, 20.0)
    adapter = MpccAdapter(ctrl)
    m = Measurement(2.0, 0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    adapter.reset(m)
    ages = []
    for _ in range(3):
        adapter.step(m)
        ages.append((adapter.info()["measurement_age_s"], adapter.info()["delay_compensated_s"]))
    ts = ctrl.ts_s
    assert np.allclose(ages, [(0.0, 0.0), (ts, ts), (2 * ts, 2 * ts)], atol=1e-12)
    # the plan starts where the car is now: 2 T_s at 20 m/s ahead of the measurement
    assert adapter.info()["predicted_states"][0, 0] == pytest.approx(20.0 * 2 * ts, abs=0.02)
    ctrl.delay_compensation = False  # the switch at run time
    adapter.step(m)
    assert adapter.info()["delay_compensated_s"] == 0.0
    assert adapter.info()["predicted_states"][0, 0] == pytest.approx(0.0, abs=1e-6)
