"""Plant-model mismatch (issue 6): the matched model agrees with the plant within stated
tolerances, and the same tolerances catch a 20 % heavier plant and a plant at mu = 0.7.

The tolerances are :data:`scenarios.validation.TOLERANCES` (their docstring comment gives the
measured matched values and margins): yaw rate and a_y as the RMS difference relative to the
plant's peak |signal| (4 % and 9 %), the understeer gradients within 0.15 deg/g of each other.

Manoeuvres (short versions of the ``validate`` command's, to keep the runtime ~30 s):

- *accelerating skidpad, linear range*: the plant driven round R = 40 m from 5 m/s at
  0.5 m/s^2 until a_y = 4 m/s^2, the model fed open-loop with the plant's steer and wheel force
  commands. The speed ramp is what makes mass observable: the same drive force accelerates a
  20 % heavier car 20 % less, so the model (1997 kg) runs ahead and its r = v/R-like yaw rate and
  v^2-like a_y grow away from the plant's. At constant speed a uniformly heavier car with tyres
  whose stiffness grows with load hardly differs laterally (measured: yaw rate 0.7 % vs 0.6 % in
  a 70 km/h lane change), and the understeer gradient is mass-invariant to first order
  (K = m/L (l_r/C_f - l_f/C_r) with C proportional to the load); that is asserted as physics.
- *lane change beyond 0.7 g*: 80 km/h, 3.5 m offset, 20 m transitions (plant peak 7.0 m/s^2),
  the plant path-following, the model open-loop. Friction does not show in the linear range
  (asserted too: the mu = 0.7 plant meets the tolerances on the linear skidpad); beyond 0.7 g
  the mu = 0.7 plant saturates while the model believes mu = 0.95.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from mpcc.params import default_params
from scenarios.mismatch import manoeuvres, metrics, validation, vehicles
from scenarios.studies.params_overlay import load_overlay

# The *matched* pair is the plant with rigid toe (``suspension_steer=False``) and the paper's
# model (PAPER: no suspension steer). The plant as built adds roll steer and lateral-force
# compliance steer (models/README.md, "Handling balance"), which the paper's model has not
# (test_as_built_plant_understeers_beyond_the_model); with the axle steer fit-understeer
# identified (mpcc/params.toml since 2026-12-17; scenarios/mismatch/paper_model.toml removes it)
# the model meets the tolerances on the car as built
# (test_the_fitted_model_matches_the_plant_as_built).
PAPER = default_params().with_overrides(
    load_overlay(Path(validation.__file__).with_name("paper_model.toml"))
)
FITTED = default_params()

HEAVY_PAYLOAD_KG = 0.2 * 1997.0  # 20 % of the plant's mass (plant.geometry.mass_kg = 1997 kg)
REPLAY_SPEC = manoeuvres.SkidpadSpec(start_speed_mps=5.0, ramp_mps2=0.5)
LIMIT_LANE_CHANGE = manoeuvres.LaneChangeSpec(
    speed_mps=80.0 / 3.6, offset_m=3.5, transition_in_m=20.0, transition_out_m=20.0
)
TOL = metrics.TOLERANCES


def _replay(params=PAPER, **plant_kwargs):
    plant_kwargs.setdefault("suspension_steer", False)
    plant, model = manoeuvres.run_skidpad_replay(
        vehicles.PlantVehicle(validation.make_plant(**plant_kwargs)),
        vehicles.ModelVehicle(params),
        REPLAY_SPEC,
    )
    return plant, model, metrics.time_errors(plant, model, t_from=REPLAY_SPEC.hold_s)


def _lane_change(**plant_kwargs):
    plant_kwargs.setdefault("suspension_steer", False)
    plant, model = manoeuvres.run_lane_change(
        vehicles.PlantVehicle(validation.make_plant(**plant_kwargs)),
        vehicles.ModelVehicle(PAPER),
        LIMIT_LANE_CHANGE,
    )
    return plant, model, metrics.time_errors(plant, model)


@pytest.fixture(scope="module")
def replay_matched():
    return _replay()


@pytest.fixture(scope="module")
def replay_heavy():
    return _replay(payload_kg=HEAVY_PAYLOAD_KG)


@pytest.fixture(scope="module")
def model_skidpad():
    trace = manoeuvres.run_skidpad(vehicles.ModelVehicle(PAPER), REPLAY_SPEC)
    return trace, metrics.steady_curve(trace, REPLAY_SPEC)


def _gradient(trace):
    return metrics.steady_curve(trace, REPLAY_SPEC).understeer_gradient_deg_per_g


def test_linear_range_yaw_rate_and_ay_agree(replay_matched):
    """Matched plant and model in the linear range (|a_y| <= 4 m/s^2, accelerating skidpad):
    yaw rate and a_y within the tolerances (measured 0.7 % and 1.3 %)."""
    plant, _, err = replay_matched
    assert max(abs(a) for a in plant.columns["ay"]) < 4.5  # the manoeuvre stays linear
    assert err["yaw_rate_rms_relative"] <= TOL["yaw_rate_rms_relative"]
    assert err["ay_rms_relative"] <= TOL["ay_rms_relative"]


def test_linear_range_lane_change_agrees():
    """The paper's 70 km/h lane change (ISO-3888-like, peak ~5 m/s^2), its linear part
    |a_y,plant| < 4 m/s^2: yaw rate and a_y within the tolerances (measured 0.8 % and 3.4 %)."""
    plant, model = manoeuvres.run_lane_change(
        vehicles.PlantVehicle(validation.make_plant(suspension_steer=False)),
        vehicles.ModelVehicle(PAPER),
    )
    err = metrics.time_errors(plant, model, ay_max=manoeuvres.LINEAR_AY_MPS2)
    assert err["yaw_rate_rms_relative"] <= TOL["yaw_rate_rms_relative"]
    assert err["ay_rms_relative"] <= TOL["ay_rms_relative"]


def test_understeer_gradients_agree(replay_matched, model_skidpad):
    """Each model driven round the skidpad by the same path follower and ramp: understeer
    gradients (deg/g, linear range) within 0.15 deg/g (measured 0.125 vs 0.167)."""
    plant, _, _ = replay_matched
    _, curve = model_skidpad
    diff = curve.understeer_gradient_deg_per_g - _gradient(plant)
    assert abs(diff) <= TOL["understeer_gradient_deg_per_g"]


def test_heavier_plant_violates_the_tolerances(replay_matched, replay_heavy):
    """A 20 % heavier plant (payload at the CoG) on the same accelerating skidpad: the model fed
    its drive forces accelerates 20 % more, and yaw rate and a_y leave their tolerances
    (measured 7.0 % and 13 %, against 0.7 % and 1.3 % matched)."""
    _, _, err = replay_heavy
    assert err["yaw_rate_rms_relative"] > TOL["yaw_rate_rms_relative"]
    assert err["ay_rms_relative"] > TOL["ay_rms_relative"]
    assert replay_heavy[1].columns["vx"][-1] > replay_matched[1].columns["vx"][-1] + 0.5


def test_heavier_plant_keeps_its_understeer_gradient(replay_matched, replay_heavy):
    """Physics, and why the gradient is not the mass detector: with cornering stiffness about
    proportional to load, K = m/L (l_r/C_f - l_f/C_r) does not change with a payload at the CoG
    (measured 0.134 vs 0.125 deg/g): the two gradients are within a third of the tolerance."""
    diff = _gradient(replay_heavy[0]) - _gradient(replay_matched[0])
    assert abs(diff) < TOL["understeer_gradient_deg_per_g"] / 3.0


def test_low_friction_does_not_show_in_the_linear_range():
    """A plant at mu = 0.7 on the linear accelerating skidpad (a_y <= 4 m/s^2, 0.41 g) still
    meets the tolerances (measured 0.8 % and 1.4 %): friction needs a manoeuvre beyond it."""
    _, _, err = _replay(friction=0.7)
    assert err["yaw_rate_rms_relative"] <= TOL["yaw_rate_rms_relative"]
    assert err["ay_rms_relative"] <= TOL["ay_rms_relative"]


def test_low_friction_plant_violates_the_tolerances_beyond_its_limit():
    """The lane change beyond 0.7 g: the matched plant (peak a_y > 0.7 g) meets the tolerances
    (measured 2.3 %, 6.7 %); the plant at mu = 0.7 saturates, the model (mu = 0.95) does not,
    and both tolerances are violated (measured 9.0 %, 17 %)."""
    plant, _, err = _lane_change()
    assert max(abs(a) for a in plant.columns["ay"]) > 0.7 * manoeuvres.G_MPS2
    assert err["yaw_rate_rms_relative"] <= TOL["yaw_rate_rms_relative"]
    assert err["ay_rms_relative"] <= TOL["ay_rms_relative"]
    _, model_low, err_low = _lane_change(friction=0.7)
    assert max(abs(a) for a in model_low.columns["ay"]) > 0.7 * manoeuvres.G_MPS2
    assert err_low["yaw_rate_rms_relative"] > TOL["yaw_rate_rms_relative"]
    assert err_low["ay_rms_relative"] > TOL["ay_rms_relative"]


@pytest.mark.parametrize(("front_share", "sign"), [(0.9, 1.0), (0.1, -1.0)])
def test_understeer_tolerance_catches_a_wrong_roll_stiffness_split(
    replay_matched, front_share, sign
):
    """The gradient tolerance can fail: a model that puts 90 % (10 %) of the roll stiffness on
    the front axle moves more of the lateral load transfer there, and since the tyres' stiffness
    grows less than proportionally with load that axle weakens: more understeer (oversteer).
    Measured 0.384 (-0.126) deg/g against the plant's 0.125: outside the 0.15 deg/g tolerance.
    (A CoG shift would not do: with near load-proportional tyres K hardly depends on it.)"""
    params = PAPER.with_overrides({"vehicle": {"roll_stiffness_front_share": front_share}})
    trace = manoeuvres.run_skidpad(vehicles.ModelVehicle(params), REPLAY_SPEC)
    diff = _gradient(trace) - _gradient(replay_matched[0])
    assert sign * diff > TOL["understeer_gradient_deg_per_g"]


@pytest.fixture(scope="module")
def replay_as_built():
    return _replay(suspension_steer=True)


def test_as_built_plant_understeers_beyond_the_model(replay_matched, replay_as_built):
    """The plant as built (roll and compliance steer) against the rigid-toe one on the same
    accelerating skidpad: measured 2.414 vs 0.125 deg/g, ~15x the 0.15 deg/g tolerance the
    model is held to, which the model (no suspension steer) misses; the yaw-rate tolerance is
    violated too (measured 11.1 % against 4 %: the model turns harder for the same steer)."""
    diff = _gradient(replay_as_built[0]) - _gradient(replay_matched[0])
    assert diff > 10.0 * TOL["understeer_gradient_deg_per_g"]
    assert replay_as_built[2]["yaw_rate_rms_relative"] > TOL["yaw_rate_rms_relative"]


def test_the_fitted_model_matches_the_plant_as_built(replay_as_built):
    """The model with the suspension steer fit-understeer identified against the plant as built
    on the same accelerating skidpad: within the tolerances the paper's model meets on the
    rigid-toe car, where the paper's model misses them (yaw rate 11 % against 4 %)."""
    plant, _, err = _replay(FITTED, suspension_steer=True)
    assert err["yaw_rate_rms_relative"] <= TOL["yaw_rate_rms_relative"]
    assert err["ay_rms_relative"] <= TOL["ay_rms_relative"]
    trace = manoeuvres.run_skidpad(vehicles.ModelVehicle(FITTED), REPLAY_SPEC)
    diff = _gradient(trace) - _gradient(plant)
    assert abs(diff) <= TOL["understeer_gradient_deg_per_g"]
    assert replay_as_built[2]["yaw_rate_rms_relative"] > 2.0 * err["yaw_rate_rms_relative"]
