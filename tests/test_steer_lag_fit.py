"""The steering-lag identification (scenarios.mismatch.steer_lag_fit, `mpcc-testbed
fit-steer-lag`): the controller's belief ``limits.steer_lag_s`` is the pure delay that best
aligns the plant's reached road-wheel angle with the command (mpcc.controller.steer_command's
model of the actuator), fitted from ramps and a chirp at 20 m/s.

On known steerings (a vehicle whose only dynamics is the lag, integrated finely here,
independently of the fit's own exact discretisation) the fit recovers a pure delay exactly, a
first-order lag's time constant and a 2nd-order loop's ramp lag 2 zeta / omega_n within 2 ms,
and the 2nd-order fit its omega_n and zeta. On the MuJoCo plant as built the lag is the
[steering] loop's 2 zeta / omega_n (84.9 ms) plus the knuckle servo's ramp error
(kv + kingpin damping) / kp (14.25 ms, models/car.xml), plus what the tyres add with speed:
measured 2026-12-17 at 20 m/s 100.7 ms (98.6 ms at 5 m/s, 103.8 ms at 35 m/s). mpcc/params.toml
ships that fit, rounded to the ms.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass

import numpy as np
import pytest

from mpcc.params import default_params
from scenarios.cli import main as cli_main
from scenarios.mismatch import steer_lag_fit as slf
from scenarios.mismatch.vehicles import ValidationError

SPEC = slf.SteerLagSpec()
LONG_RAMPS = dataclasses.replace(SPEC, ramp_s=2.0)  # ramps long beside every transient here


@dataclass(frozen=True)
class _Sample:
    steer: float
    vx: float
    vy: float = 0.0
    ay: float = 0.0
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0
    time: float = 0.0


class LagVehicle:
    """A vehicle whose road-wheel angle follows the held command through a known linear lag,
    integrated by RK4 in ``substeps`` per call (speed constant): 2nd-order ``omega``, ``zeta``
    or, with ``zeta=None``, first order with time constant 1 / ``omega``."""

    def __init__(self, omega: float, zeta: float | None, substeps: int = 10) -> None:
        self.omega, self.zeta, self.substeps = omega, zeta, substeps
        self.x = np.zeros(2)
        self.speed = 0.0

    def reset(self, speed_mps: float) -> _Sample:
        self.x, self.speed = np.zeros(2), speed_mps
        return _Sample(0.0, speed_mps)

    def _f(self, x: np.ndarray, u: float) -> np.ndarray:
        w, z = self.omega, self.zeta
        if z is None:
            return np.array([w * (u - x[0]), 0.0])
        return np.array([x[1], w * w * (u - x[0]) - 2.0 * z * w * x[1]])

    def step(self, steer_rad: float, wheel_forces_N, dt: float) -> _Sample:
        h = dt / self.substeps
        for _ in range(self.substeps):
            k1 = self._f(self.x, steer_rad)
            k2 = self._f(self.x + 0.5 * h * k1, steer_rad)
            k3 = self._f(self.x + 0.5 * h * k2, steer_rad)
            k4 = self._f(self.x + h * k3, steer_rad)
            self.x = self.x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return _Sample(float(self.x[0]), self.speed)


def _records(reached, spec=SPEC):
    """The spec's manoeuvres with the reached angle given by ``reached(record)``."""
    out = []
    for name, cmd, fit_end in slf.manoeuvres(spec):
        r = slf.SteerRecord(name, spec.control_dt_s, cmd, np.zeros(len(cmd) + 1), None)
        r.fit_mask = r.time_s <= fit_end
        r.reached_rad = reached(r)
        out.append(r)
    return out


def test_a_pure_delay_is_recovered_exactly() -> None:
    records = _records(lambda r: r.command_at(r.time_s - 0.0734))
    lag = slf.fit_delay(records)
    assert lag["lag_s"] == pytest.approx(0.0734, abs=2e-5)
    assert lag["rms_deg"] < 1e-6 < lag["rms_without_lag_deg"]


def test_a_first_order_lag_is_its_time_constant() -> None:
    """A first-order lag T lags a ramp by exactly T, once its transient has died out (the 2 s
    ramps' delay within 1 ms; the shipped 0.5 s ramps' corners weigh more: 58.9 ms); a sine of
    angular frequency w by its phase delay atan(w T) / w, less: the fit over the ramps and the
    chirp below 1.5 Hz lies between that at 1.5 Hz (54.6 ms) and T."""
    T = 0.06
    fit = slf.fit_steer_lag(lambda: LagVehicle(1.0 / T, None), LONG_RAMPS)
    ramps = [r for r in fit["records"] if r["name"].startswith("ramps")]
    assert ramps and all(r["lag_s"] == pytest.approx(T, abs=0.001) for r in ramps)
    fit = slf.fit_steer_lag(lambda: LagVehicle(1.0 / T, None), SPEC)
    w = 2.0 * math.pi * SPEC.fit_max_frequency_hz
    assert math.atan(w * T) / w < fit["lag"]["lag_s"] < T


@pytest.mark.parametrize(("omega", "zeta"), [(18.85, 0.8), (30.0, 0.6), (12.0, 1.0)])
def test_a_second_order_loop_lags_by_two_zeta_over_omega(omega: float, zeta: float) -> None:
    """The ramp lag of w^2 / (s^2 + 2 z w s + w^2) is 2 z / w (the ramp's steady-state error
    over its rate): the 2 s ramps' fitted delay within 2 ms (the slowest, 167 ms, is 0.8 ms
    short: its transient lasts ~0.5 s); the 2nd-order fit finds w and z."""
    fit = slf.fit_steer_lag(lambda: LagVehicle(omega, zeta), LONG_RAMPS)
    for r in fit["records"]:
        if r["name"].startswith("ramps"):
            assert r["lag_s"] == pytest.approx(2.0 * zeta / omega, abs=0.002), r
    so = fit["second_order"]
    assert so["omega_n_rad_s"] == pytest.approx(omega, rel=0.005)
    assert so["damping_ratio"] == pytest.approx(zeta, rel=0.005)
    assert so["rms_deg"] < 1e-3
    if zeta == 0.8:  # the plant's [steering]: near-constant phase delay, all records agree
        fit = slf.fit_steer_lag(lambda: LagVehicle(omega, zeta), SPEC)
        assert fit["lag"]["lag_s"] == pytest.approx(2.0 * zeta / omega, abs=0.002)
        assert all(
            r["lag_s"] == pytest.approx(2.0 * zeta / omega, abs=0.002) for r in fit["records"]
        )


def test_the_second_order_response_is_the_exact_zero_order_hold_step() -> None:
    w, z, dt = 20.0, 0.7, 0.01
    y = slf.second_order_response(np.ones(50), dt, np.array([w]), np.array([z]))[0]
    t = np.arange(51) * dt
    wd = w * math.sqrt(1 - z * z)
    exact = 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t))
    assert np.max(np.abs(y - exact)) < 1e-12


def test_a_steering_that_does_not_follow_is_refused() -> None:
    records = _records(lambda r: np.zeros_like(r.time_s))
    with pytest.raises(ValidationError, match="does not follow"):
        slf.fit_delay(records)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"speed_mps": 0.0}, "speed_mps"),
        ({"amplitudes_deg": ()}, "amplitudes_deg"),
        ({"amplitudes_deg": (1.0, 20.0)}, "amplitudes_deg"),
        ({"fit_max_frequency_hz": 5.0}, "fit_max_frequency_hz"),
        ({"control_dt_s": 0.0}, "control_dt_s"),
    ],
)
def test_a_bad_spec_names_its_value(change, message) -> None:
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(SPEC, **change).check()


# ---- the MuJoCo plant -------------------------------------------------------------------


@pytest.fixture(scope="module")
def plant_fit() -> dict:
    return slf.fit_steer_lag(slf.plant_vehicle_factory())


def _plant_lag_from_its_files() -> float:
    """2 zeta / omega_n of models/plant.toml [steering] plus the knuckle servo's ramp error
    (kv + the kingpin's damping) / kp of models/car.xml: the plant's ramp lag at rest."""
    import mujoco

    from scenarios.mismatch.validation import make_plant

    p = make_plant()
    st = p.params["steering"]
    m = p.model
    act = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "fl_steer_servo")
    jnt = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "fl_steer")
    kp, kv = float(m.actuator_gainprm[act, 0]), -float(m.actuator_biasprm[act, 2])
    damping = float(m.dof_damping[m.jnt_dofadr[jnt]])
    loop = 2.0 * st["damping_ratio"] / st["natural_frequency_rad_s"]
    return loop + (kv + damping) / kp


def test_the_plant_lags_by_its_steering_loop_and_its_knuckle_servo(plant_fit) -> None:
    """As built, 20 m/s: 100.7 ms (2026-12-17), the files' 99.1 ms at rest plus 1.6 ms the
    tyres add at speed; the old belief, [steering]'s 2 zeta / omega_n = 85 ms alone, misses
    the servo. The same within 1 ms at 1 and 3 deg (linear); the delay explains the reached
    angle to < 0.1 deg RMS, ten times better than none; the chirp's gain at 1.5 Hz is ~12 %
    short, which a pure delay does not model."""
    expected = _plant_lag_from_its_files()
    lag = plant_fit["lag"]["lag_s"]
    assert expected - 0.001 <= lag <= expected + 0.004
    lags = [r["lag_s"] for r in plant_fit["records"]]
    assert max(lags) - min(lags) < 0.002
    assert plant_fit["lag"]["rms_deg"] < 0.1 * plant_fit["lag"]["rms_without_lag_deg"]
    assert plant_fit["lag"]["rms_deg"] < 0.1
    for r in plant_fit["records"]:
        assert r["max_abs_ay_mps2"] < 6.0  # below the limit (7.7 m/s^2): the tyres' range
        lo, hi = r["speed_range_mps"]
        assert 19.0 < lo <= hi < 21.0  # the constant speed held
    so = plant_fit["second_order"]
    assert abs(so["ramp_lag_s"] - lag) < 0.006
    for gains in plant_fit["chirp_peak_gain"].values():
        at = {g["frequency_hz"]: g["gain"] for g in gains}
        assert 0.97 < at[0.5] < 1.01 and 0.82 < at[1.5] < 0.92


def test_the_shipped_steer_lag_is_the_fit(plant_fit) -> None:
    """mpcc/params.toml limits.steer_lag_s is the plant's fit rounded to the ms: a change of
    the plant's steering (or servo) fails here; rerun ``mpcc-testbed fit-steer-lag`` and
    update the value and its comment."""
    shipped = default_params().limits.steer_lag_s
    assert shipped == pytest.approx(round(plant_fit["lag"]["lag_s"], 3), abs=1e-9)
    assert plant_fit["params"] == {"limits": {"steer_lag_s": shipped}}


# ---- the command line -------------------------------------------------------------------


def test_cli_writes_the_fit_and_an_overlay_the_controller_accepts(tmp_path, capsys) -> None:
    from scenarios.studies.params_overlay import load_overlay

    out = tmp_path / "fit"
    assert cli_main(["fit-steer-lag", "--amplitudes", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "steering lag (pure delay, least squares)" in printed and "ramps 1 deg" in printed
    data = json.loads((out / slf.FIT_NAME).read_text(encoding="utf-8"))
    assert [r["name"] for r in data["records"]] == ["ramps 1 deg", "chirp 1 deg"]
    assert data["command"].startswith("mpcc-testbed fit-steer-lag --speed 20 --amplitudes 1 ")
    overlay = load_overlay(out / slf.OVERLAY_NAME)
    assert overlay == {"limits": {"steer_lag_s": round(data["lag"]["lag_s"], 3)}}
    text = (out / slf.OVERLAY_NAME).read_text(encoding="utf-8")
    assert tomllib.loads(text) == overlay and text.startswith("# mpcc-testbed fit-steer-lag")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--speed", "-1"], "--speed = -1.0 must be in [1, 50] m/s"),
        (["--fit-max-frequency", "9"], "--fit-max-frequency = 9.0 must be in"),
    ],
)
def test_cli_bad_input_exits_2_before_any_run(args, message, tmp_path, capsys) -> None:
    assert cli_main(["fit-steer-lag", *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("amplitudes", ["a", "0", "1,20"])
def test_cli_bad_amplitudes_exit_2(amplitudes, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        cli_main(["fit-steer-lag", "--amplitudes", amplitudes, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert "--amplitudes" in capsys.readouterr().err


def test_cli_an_out_that_is_a_file_exits_2(tmp_path, capsys) -> None:
    taken = tmp_path / "file"
    taken.write_text("precious", encoding="utf-8")
    assert cli_main(["fit-steer-lag", "--out", str(taken)]) == 2
    assert f"--out {taken}: " in capsys.readouterr().err
    assert taken.read_text(encoding="utf-8") == "precious"
