"""The controller model's suspension steer (mpcc.model, vehicle.lateral_accel_steer_*) and its
identification from a plant (scenarios.mismatch.understeer_fit, `mpcc-testbed fit-understeer`)."""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mpcc.model import axle_steer_angles, dynamics, slip_angles
from mpcc.params import default_params
from mpcc.tyre import cornering_stiffness
from scenarios.mismatch import understeer_fit
from scenarios.mismatch.manoeuvres import LaneChangeSpec, SkidpadSpec
from scenarios.mismatch.understeer_fit import FRONT_KEY, REAR_KEY, fit_understeer, with_axle_steer
from scenarios.mismatch.vehicles import ModelVehicle
from scenarios.studies.params_overlay import load_overlay

SPEED_MPS = 20.0


def _steady_steer(params, ay_mps2: float) -> float:
    """delta - L/R (rad) of the model in steady cornering at SPEED_MPS and lateral acceleration
    ay (v_x r): v_y, delta and an equal drive force per wheel solved so dv_x = dv_y = dr = 0."""
    r = ay_mps2 / SPEED_MPS
    z = ca.SX.sym("z", 3)  # v_y, delta, F_x per wheel
    x = ca.vertcat(0, 0, 0, SPEED_MPS, z[0], r, 0, z[1], z[2], z[2], z[2], z[2])
    residual = ca.Function("steady", [z], [dynamics(x, ca.SX.zeros(5), params)[3:6]])
    sol = np.asarray(ca.rootfinder("rf", "newton", residual)([0.0, 0.01, 50.0])).ravel()
    assert np.all(np.abs(np.asarray(residual(sol)).ravel()) < 1e-8)
    speed = math.hypot(SPEED_MPS, sol[0])
    return float(sol[1] - params.vehicle.wheelbase_m * r / speed)


def _gradient(params) -> float:
    """Understeer gradient K (rad per m/s^2) at small a_y: d(delta - L/R)/d(a_y)."""
    return (_steady_steer(params, 0.5) - _steady_steer(params, 0.25)) / 0.25


def test_suspension_steer_adds_its_closed_form_understeer_gradient() -> None:
    """Steady state, linear range: K = m/L (l_r/C_f - l_f/C_r) + e_r - e_f (Gillespie ch. 6),
    C the axle cornering stiffness of the tyre model at the static loads."""
    p = with_axle_steer(default_params(), 0.0, 0.0)
    v = p.vehicle
    wheel_f, wheel_r = (0.5 * load for load in v.static_axle_loads_N)
    c_f = 2.0 * cornering_stiffness(wheel_f, p)
    c_r = 2.0 * cornering_stiffness(wheel_r, p)
    k_tyres = v.mass_kg / v.wheelbase_m * (v.lr_m / c_f - v.lf_m / c_r)
    e_f, e_r = -0.003, 0.001  # 1.7 deg/g from the front, 0.56 from the rear
    k = _gradient(with_axle_steer(p, e_f, e_r))
    # 2e-5 rad/(m/s^2) = 0.01 deg/g (the tyre's |s| smoothing lowers C by 0.5 %)
    assert k == pytest.approx(k_tyres + e_r - e_f, abs=2e-5)
    assert k - _gradient(p) == pytest.approx(e_r - e_f, rel=1e-3)
    assert math.degrees(k) * 9.81 > 2.0  # the parameter moves the model, not a rounding


def test_neutral_suspension_steer_is_the_papers_model() -> None:
    """Both 0 (scenarios/mismatch/paper_model.toml): the slip angles are the paper's (ERRATA 8),
    atan(v_y,ij / v_x,ij) - delta at the front and atan(v_y,ij / v_x,ij) at the rear; else the
    angles are delta + e_f v_x r and e_r v_x r."""
    p = default_params()
    paper = p.with_overrides(
        load_overlay(Path(understeer_fit.__file__).with_name("paper_model.toml"))
    )
    assert paper.vehicle.lateral_accel_steer_front_rad_per_mps2 == 0.0
    assert paper.vehicle.lateral_accel_steer_rear_rad_per_mps2 == 0.0
    x = np.array([0, 0, 0.1, 20.0, 0.2, 0.3, 0, 0.05, 300, 300, 400, 400])
    zero = with_axle_steer(p, 0.0, 0.0)
    v = p.vehicle
    expected = [
        math.atan((0.2 + 0.3 * v.lf_m) / (20.0 - 0.3 * 0.5 * v.track_front_m)) - 0.05,
        math.atan((0.2 + 0.3 * v.lf_m) / (20.0 + 0.3 * 0.5 * v.track_front_m)) - 0.05,
        math.atan((0.2 - 0.3 * v.lr_m) / (20.0 - 0.3 * 0.5 * v.track_rear_m)),
        math.atan((0.2 - 0.3 * v.lr_m) / (20.0 + 0.3 * 0.5 * v.track_rear_m)),
    ]
    # to the smooth wheel-speed floor (model.wheel_speed_smoothing_mps): < 0.01 % at 20 m/s
    assert slip_angles(x, zero) == pytest.approx(expected, rel=1e-4)
    q = with_axle_steer(p, -0.004, 0.002)
    assert axle_steer_angles(x, q) == pytest.approx([0.05 - 0.004 * 6.0, 0.002 * 6.0])
    assert slip_angles(x, q)[3] == pytest.approx(expected[3] - 0.002 * 6.0, abs=1e-6)
    assert not np.allclose(dynamics(x, np.zeros(5), q), dynamics(x, np.zeros(5), zero))


def test_the_fit_recovers_a_known_suspension_steer_from_a_model_as_plant() -> None:
    """The model with a known split (-0.003 front, +0.001 rear: front share 0.75) as the plant:
    the fit finds that share on the grid and the total to the gradient tolerance."""
    p = default_params()
    known = with_axle_steer(p, -0.003, 0.001)
    fit = fit_understeer(
        lambda: ModelVehicle(known),
        params=p,
        skidpad_spec=SkidpadSpec(ramp_mps2=0.5),
        lane_spec=LaneChangeSpec(),
        front_shares=(1.0, 0.75, 0.5),
    )
    best = fit["best"]
    assert best["front_share"] == 0.75
    assert fit["params"]["vehicle"][FRONT_KEY] == pytest.approx(-0.003, rel=0.02)
    assert fit["params"]["vehicle"][REAR_KEY] == pytest.approx(0.001, rel=0.02)
    assert best["gradient_model_deg_per_g"] == pytest.approx(
        fit["plant_gradient_deg_per_g"], abs=0.011
    )
    # the same model: only the replay's hold (the mean of consecutive steer samples, made for
    # the plant's moving wheels) is left, ~0.08 deg/s, against ~3 deg/s without suspension steer
    assert best["yaw_rate_rms_degps"] < 0.15
    assert fit["lane_change_without"]["yaw_rate_rms_degps"] > 1.0


def test_the_fitted_suspension_steer_needs_the_higher_prediction_floor() -> None:
    """The shipped suspension steer (front steers out, rear in) and why it raises the
    prediction floor: e v_x r in the slip angles stiffens the yaw mode, and one 50 ms RK2
    step with the 9 m/s floor grows 7 % per step at 9 m/s (measured 1.071); with its 10 m/s,
    1 % (1.009), the < 3.5 % tests/test_model.py holds the shipped prediction to."""
    from test_model import _spurious_amplification

    from mpcc.ocp import prediction_params

    fitted = default_params()
    assert fitted.vehicle.lateral_accel_steer_front_rad_per_mps2 < 0.0  # out of the turn
    assert fitted.vehicle.lateral_accel_steer_rear_rad_per_mps2 > 0.0  # into the turn
    assert fitted.solver.prediction_min_wheel_speed_mps == 10.0
    worst, _ = _spurious_amplification(prediction_params(fitted), 1)
    assert worst < 1.035
    at_nine = fitted.with_overrides({"solver": {"prediction_min_wheel_speed_mps": 9.0}})
    worst_nine, at = _spurious_amplification(prediction_params(at_nine), 1)
    assert worst_nine > 1.035 and at < 10.0


def test_validate_refuses_a_bad_params_overlay_with_exit_2(tmp_path, capsys) -> None:
    """Before any manoeuvre runs: an out-of-range axle steer names its key."""
    from scenarios.cli import main as cli_main

    bad = tmp_path / "bad.toml"
    bad.write_text(f"[vehicle]\n{FRONT_KEY} = 0.5\n", encoding="utf-8")
    assert cli_main(["validate", "--params", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"vehicle.{FRONT_KEY} = 0.5 is out of range" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as exc:  # argparse: a share outside [0, 1]
        cli_main(["fit-understeer", "--front-shares", "1.5", "--out", str(tmp_path / "f")])
    assert exc.value.code == 2
