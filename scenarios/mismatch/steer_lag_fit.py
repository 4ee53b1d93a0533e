"""Identify the controller's steering-lag belief from the plant, as fit-tyre identifies its tyre.

The controller leads its steering command by ``limits.steer_lag_s`` (τ): the command held over
the next interval is the plan's road-wheel angle at max(T_s, T_s/2 + τ)
(:func:`mpcc.controller.steer_command`). Its model of the actuator is a pure delay,

    reached(t) = command(t - τ),

with a held command acting as a sample at its interval's middle. This module fits exactly that
τ to the plant: the MuJoCo car (:func:`scenarios.mismatch.validation.make_plant`, the steering
of models/plant.toml ``[steering]`` driving the knuckles' position servos) is driven at a
constant speed (a speed PI, :class:`scenarios.mismatch.paths.PathFollower`) with open-loop
road-wheel angle commands, and the angle it reaches (``Measurement.steer``, the mean of the
front knuckles) is recorded against the command:

- **ramps** (:func:`ramps_command`): 0 → +A → −A → 0, each move a ramp, each level held, the
  standard test of a position loop's ramp lag (for a 2nd-order loop 2ζ/ω_n, the ramp's
  steady-state error over its rate);
- **a chirp** (:func:`chirp_command`): a logarithmic sine sweep of amplitude A from 0.2 to
  3 Hz (ISO 7401-like frequency response of the steering), of which the part below
  ``fit_max_frequency_hz`` (the double lane change's steering is 0.3-1 Hz) enters the lag fit,

each at a small amplitude (1°: a_y ≈ 1.5 m/s² at 20 m/s, the tyres linear) and a larger one
(3°). τ minimises the mean squared difference between the reached angle and the delayed command
over the ramps and the chirps' low-frequency parts (:func:`fit_delay`: a 1 ms grid, then a
parabola through the best three points). The plant is also fitted with a 2nd-order lag
ω_n² / (s² + 2ζω_n s + ω_n²) over the whole records (:func:`fit_second_order`: nested grids,
exact zero-order-hold discretisation), whose ramp lag 2ζ/ω_n, gain and phase delay by
frequency say what the pure delay leaves out (the angle is short at the peak: the delay
model has unit gain).

numpy only; the plant runs once per record (~2 s of CPU for the four records and both fits).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from scenarios.mismatch.paths import PathFollower
from scenarios.mismatch.vehicles import PlantVehicle, ValidationError

FIT_NAME = "steer_lag_fit.json"
OVERLAY_NAME = "steer_lag.toml"
LAG_GRID_STEP_S = 0.001  # the delay grid, refined by a parabola (ms resolution and better)
MAX_LAG_S = 0.3  # delays searched in [0, 0.3] s: a steering loop slower than that is broken
REPORT_FREQUENCIES_HZ = (0.5, 1.0, 1.5, 2.0, 3.0)


@dataclass(frozen=True)
class SteerLagSpec:
    """The manoeuvres of the fit (SI; amplitudes in degrees at the user's edge)."""

    speed_mps: float = 20.0
    amplitudes_deg: tuple[float, ...] = (1.0, 3.0)  # road-wheel angle: linear tyres, larger
    control_dt_s: float = 0.01  # each command held this long (the plant's step call)
    settle_s: float = 0.5  # zero command before every manoeuvre (the plant's start)
    ramp_s: float = 0.5  # each move of the ramps, 0 -> A, A -> -A (twice as long), -A -> 0
    hold_s: float = 1.0  # each level of the ramps held this long
    chirp_f0_hz: float = 0.2
    chirp_f1_hz: float = 3.0
    chirp_duration_s: float = 20.0
    tail_s: float = 0.5  # zero command after every manoeuvre (the last move settles)
    fit_max_frequency_hz: float = 1.5  # the chirp's part below this enters the lag fit

    def check(self) -> None:
        """Raise ValueError naming the first value out of range."""
        rules = (
            ("speed_mps", 1.0 <= self.speed_mps <= 50.0, "in [1, 50] m/s"),
            ("control_dt_s", 0.001 <= self.control_dt_s <= 0.05, "in [0.001, 0.05] s"),
            ("settle_s", self.settle_s >= 0.0, ">= 0"),
            ("ramp_s", self.ramp_s > 0.0, "> 0"),
            ("hold_s", self.hold_s >= 0.0, ">= 0"),
            (
                "chirp_f0_hz",
                0.0 < self.chirp_f0_hz < self.chirp_f1_hz,
                f"in (0, chirp_f1_hz = {self.chirp_f1_hz:g}) Hz",
            ),
            ("chirp_f1_hz", self.chirp_f1_hz <= 10.0, "<= 10 Hz"),
            ("chirp_duration_s", self.chirp_duration_s > 0.0, "> 0"),
            ("tail_s", self.tail_s >= 0.0, ">= 0"),
            (
                "fit_max_frequency_hz",
                self.chirp_f0_hz < self.fit_max_frequency_hz <= self.chirp_f1_hz,
                f"in (chirp_f0_hz, chirp_f1_hz] = ({self.chirp_f0_hz:g}, {self.chirp_f1_hz:g}] Hz",
            ),
        )
        for name, ok, what in rules:
            if not ok:
                raise ValueError(f"{name} = {getattr(self, name)!r} must be {what}")
        amps = self.amplitudes_deg
        if not amps or any(not (0.0 < a <= 10.0) for a in amps):
            raise ValueError(f"amplitudes_deg = {amps!r} must be non-empty, each in (0, 10] deg")


@dataclass
class SteerRecord:
    """One manoeuvre: command ``command_rad[k]`` held over [t_k, t_k+1), the angle reached
    ``reached_rad[j]`` measured at ``time_s[j]`` = j dt (one sample more than commands);
    ``fit_mask[j]``: the sample enters the lag fit."""

    name: str
    dt_s: float
    command_rad: np.ndarray
    reached_rad: np.ndarray
    fit_mask: np.ndarray
    speed_mps: np.ndarray | None = None
    ay_mps2: np.ndarray | None = None

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(len(self.reached_rad)) * self.dt_s

    def command_at(self, t_s: np.ndarray) -> np.ndarray:
        """The command as a signal: each held value a sample at its interval's middle, linear
        in between (the controller's convention, mpcc.controller.steer_command), 0 before."""
        mid = (np.arange(len(self.command_rad)) + 0.5) * self.dt_s
        return np.interp(t_s, mid, self.command_rad, left=0.0, right=self.command_rad[-1])


# ---- the manoeuvres -------------------------------------------------------------------------


def ramps_command(amplitude_rad: float, spec: SteerLagSpec) -> np.ndarray:
    """The ramps' commands, one per control interval, each the design signal at the interval's
    middle: settle, ramp to +A, hold, ramp to -A (2 ramp_s), hold, ramp to 0, hold, tail."""
    a, r, h = amplitude_rad, spec.ramp_s, spec.hold_s
    knots_t = np.cumsum([0.0, spec.settle_s, r, h, 2.0 * r, h, r, h + spec.tail_s])
    knots_v = np.array([0.0, 0.0, a, a, -a, -a, 0.0, 0.0])
    n = round(knots_t[-1] / spec.control_dt_s)
    return np.interp((np.arange(n) + 0.5) * spec.control_dt_s, knots_t, knots_v)


def chirp_frequency_hz(t_s: np.ndarray, spec: SteerLagSpec) -> np.ndarray:
    """The chirp's instantaneous frequency at time ``t_s`` after its start (log sweep)."""
    k = spec.chirp_f1_hz / spec.chirp_f0_hz
    return spec.chirp_f0_hz * k ** (np.asarray(t_s) / spec.chirp_duration_s)


def chirp_command(amplitude_rad: float, spec: SteerLagSpec) -> tuple[np.ndarray, float]:
    """The chirp's commands (settle, sweep from chirp_f0_hz to chirp_f1_hz, tail) and the time
    (s, from the record's start) at which the sweep passes ``fit_max_frequency_hz``."""
    dt, T = spec.control_dt_s, spec.chirp_duration_s
    k = spec.chirp_f1_hz / spec.chirp_f0_hz
    n = round((spec.settle_s + T + spec.tail_s) / dt)
    tau = (np.arange(n) + 0.5) * dt - spec.settle_s
    phase = 2.0 * math.pi * spec.chirp_f0_hz * T / math.log(k) * (k ** (tau / T) - 1.0)
    cmd = np.where((tau >= 0.0) & (tau <= T), amplitude_rad * np.sin(phase), 0.0)
    t_fit = spec.settle_s + T * math.log(spec.fit_max_frequency_hz / spec.chirp_f0_hz) / math.log(k)
    return cmd, t_fit


def manoeuvres(spec: SteerLagSpec) -> list[tuple[str, np.ndarray, float]]:
    """(name, commands, the end of the lag fit's window in s) of every record of the fit."""
    out = []
    for amp in spec.amplitudes_deg:
        a = math.radians(amp)
        ramps = ramps_command(a, spec)
        out.append((f"ramps {amp:g} deg", ramps, len(ramps) * spec.control_dt_s))
        chirp, t_fit = chirp_command(a, spec)
        out.append((f"chirp {amp:g} deg", chirp, t_fit))
    return out


def drive(vehicle: Any, name: str, command_rad: np.ndarray, fit_end_s: float, spec: SteerLagSpec):
    """One record: ``vehicle`` (``reset(speed)``, ``step(steer, forces, dt)`` returning a
    sample with ``steer``, ``vx``, ``vy``, ``ay``) held at ``spec.speed_mps`` by the speed PI
    while the road-wheel angle is commanded open loop."""
    dt = spec.control_dt_s
    follower = PathFollower()
    s = vehicle.reset(spec.speed_mps)
    reached, speed, ay = [s.steer], [math.hypot(s.vx, s.vy)], [s.ay]
    for c in command_rad:
        forces = follower.wheel_forces(s, spec.speed_mps, 0.0, dt)
        try:
            s = vehicle.step(float(c), forces, dt)
        except Exception as exc:  # PlantDiverged: say which manoeuvre
            if type(exc).__name__ != "PlantDiverged":
                raise
            raise ValidationError(f"the plant diverged in the {name}: {exc}") from None
        reached.append(s.steer)
        speed.append(math.hypot(s.vx, s.vy))
        ay.append(s.ay)
    y = np.asarray(reached, dtype=float)
    mask = np.arange(len(y)) * dt <= fit_end_s + 1e-9
    return SteerRecord(
        name, dt, np.asarray(command_rad, float), y, mask, np.asarray(speed), np.asarray(ay)
    )


# ---- the fits -------------------------------------------------------------------------------


def delay_cost(records: Sequence[SteerRecord], lags_s: np.ndarray) -> np.ndarray:
    """Mean squared difference (rad²) between the reached angle and the command delayed by
    each of ``lags_s``, over every record's fit samples."""
    lags = np.asarray(lags_s, dtype=float)
    total = np.zeros(len(lags))
    count = 0
    for r in records:
        t = r.time_s[r.fit_mask]
        y = r.reached_rad[r.fit_mask]
        u = r.command_at(t[None, :] - lags[:, None])
        total += np.sum((y[None, :] - u) ** 2, axis=1)
        count += len(t)
    if count == 0:
        raise ValidationError("no samples to fit the steering lag on")
    return total / count


def fit_delay(records: Sequence[SteerRecord], max_lag_s: float = MAX_LAG_S) -> dict[str, float]:
    """The pure delay τ (s) that best aligns the reached angle with the command in least
    squares (the controller's model, module doc): a grid of :data:`LAG_GRID_STEP_S` on
    [0, max_lag_s], then the vertex of the parabola through the best point and its two
    neighbours. Returns τ and the RMS residual (deg) there and without a delay."""
    grid = np.arange(0.0, max_lag_s + 0.5 * LAG_GRID_STEP_S, LAG_GRID_STEP_S)
    cost = delay_cost(records, grid)
    i = int(np.argmin(cost))
    if i == 0 or i == len(grid) - 1:
        raise ValidationError(
            f"the best steering delay is at the end of the searched [0, {max_lag_s:g}] s "
            f"({grid[i]:.3f} s): the reached angle does not follow the command"
        )
    c0, c1, c2 = cost[i - 1 : i + 2]
    curvature = c0 - 2.0 * c1 + c2
    shift = 0.5 * (c0 - c2) / curvature if curvature > 0.0 else 0.0
    lag = float(grid[i] + shift * LAG_GRID_STEP_S)
    best = float(delay_cost(records, np.array([lag]))[0])
    return {
        "lag_s": lag,
        "rms_deg": math.degrees(math.sqrt(best)),
        "rms_without_lag_deg": math.degrees(math.sqrt(float(cost[0]))),
    }


def _expm(a: np.ndarray, squarings: int = 10, terms: int = 10) -> np.ndarray:
    """exp of a stack of small matrices (..., n, n): Taylor series of a / 2^s, squared s times
    (scaling and squaring; ||a|| here is < 1, so 10 squarings and terms are exact to ~1e-15)."""
    x = a / 2.0**squarings
    eye = np.broadcast_to(np.eye(a.shape[-1]), a.shape)
    out, term = eye.copy(), eye.copy()
    for k in range(1, terms + 1):
        term = term @ x / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def second_order_response(
    command_rad: np.ndarray, dt_s: float, omega_rad_s: np.ndarray, zeta: np.ndarray
) -> np.ndarray:
    """The angle of ω² / (s² + 2ζω s + ω²) from rest, driven by ``command_rad`` held over each
    ``dt_s`` (zero-order hold, exact discretisation), at t = 0, dt, ..., N dt; one row per
    (ω, ζ) pair (broadcast arrays)."""
    w, z = np.broadcast_arrays(np.atleast_1d(omega_rad_s), np.atleast_1d(zeta))
    w, z = w.ravel(), z.ravel()
    f = np.zeros((len(w), 3, 3))
    f[:, 0, 1] = 1.0
    f[:, 1, 0] = -(w**2)
    f[:, 1, 1] = -2.0 * z * w
    f[:, 1, 2] = w**2
    phi = _expm(f * dt_s)
    a, b = phi[:, :2, :2], phi[:, :2, 2]
    x = np.zeros((len(w), 2))
    out = np.empty((len(w), len(command_rad) + 1))
    out[:, 0] = 0.0
    for k, c in enumerate(command_rad):
        x = np.einsum("gij,gj->gi", a, x) + b * c
        out[:, k + 1] = x[:, 0]
    return out


def _second_order_cost(records: Sequence[SteerRecord], w: np.ndarray, z: np.ndarray):
    total = np.zeros(w.size)
    count = 0
    for r in records:
        y = second_order_response(r.command_rad, r.dt_s, w, z)
        total += np.sum((y - r.reached_rad[None, :]) ** 2, axis=1)
        count += len(r.reached_rad)
    return total / count


def fit_second_order(
    records: Sequence[SteerRecord],
    omega_range_rad_s: tuple[float, float] = (4.0, 80.0),
    zeta_range: tuple[float, float] = (0.2, 2.0),
    points: int = 25,
    refinements: int = 4,
) -> dict[str, float]:
    """ω_n (rad/s) and ζ of the 2nd-order lag that best reproduces the reached angle from the
    commands in least squares over the whole records: a ``points`` × ``points`` grid (ω_n
    geometric), then ``refinements`` grids around the best point, each spanning two cells of
    the one before. Returns ω_n, ζ, its ramp lag 2ζ/ω_n and the RMS residual (deg)."""
    lw, hw = math.log(omega_range_rad_s[0]), math.log(omega_range_rad_s[1])
    lz, hz = zeta_range
    best_w, best_z, best = math.nan, math.nan, math.inf
    for level in range(refinements + 1):
        ws = np.exp(np.linspace(lw, hw, points))
        zs = np.linspace(lz, hz, points)
        w, z = np.meshgrid(ws, zs, indexing="ij")
        cost = _second_order_cost(records, w.ravel(), z.ravel())
        i = int(np.argmin(cost))
        iw, iz = divmod(i, points)
        best_w, best_z, best = float(ws[iw]), float(zs[iz]), float(cost[i])
        if level == 0 and (iw in (0, points - 1) or iz in (0, points - 1)):
            raise ValidationError(
                f"the 2nd-order steering fit hit the edge of its grid (omega_n {best_w:.2f} "
                f"rad/s, zeta {best_z:.3f}): not a 2nd-order lag in the searched range"
            )
        dlw, dz = (hw - lw) / (points - 1), (hz - lz) / (points - 1)
        lw, hw = math.log(best_w) - dlw, math.log(best_w) + dlw
        lz, hz = max(1e-3, best_z - dz), best_z + dz
    return {
        "omega_n_rad_s": best_w,
        "natural_frequency_hz": best_w / (2.0 * math.pi),
        "damping_ratio": best_z,
        "ramp_lag_s": 2.0 * best_z / best_w,
        "rms_deg": math.degrees(math.sqrt(best)),
    }


def frequency_response(omega_n_rad_s: float, zeta: float, f_hz: float) -> dict[str, float]:
    """Gain and phase delay (s) of the 2nd-order lag at ``f_hz``."""
    s = 2j * math.pi * f_hz
    g = omega_n_rad_s**2 / (s * s + 2.0 * zeta * omega_n_rad_s * s + omega_n_rad_s**2)
    phase = -math.atan2(g.imag, g.real)
    return {"frequency_hz": f_hz, "gain": abs(g), "phase_delay_s": phase / (2 * math.pi * f_hz)}


def record_summary(r: SteerRecord, lag: dict[str, float]) -> dict[str, Any]:
    """Per record: its own best delay, the peak gain (max |reached| / max |command|), the
    speed range and the largest |a_y| (the tyres' range)."""
    out: dict[str, Any] = {"name": r.name, "samples": len(r.reached_rad)}
    out["fit_samples"] = int(np.count_nonzero(r.fit_mask))
    out["lag_s"] = fit_delay([r])["lag_s"]
    out["peak_gain"] = float(np.max(np.abs(r.reached_rad)) / np.max(np.abs(r.command_rad)))
    if r.speed_mps is not None and r.ay_mps2 is not None:
        out["speed_range_mps"] = [float(np.min(r.speed_mps)), float(np.max(r.speed_mps))]
        out["max_abs_ay_mps2"] = float(np.max(np.abs(r.ay_mps2)))
    t = r.time_s[r.fit_mask]
    res = r.reached_rad[r.fit_mask] - r.command_at(t - lag["lag_s"])
    out["rms_at_fit_deg"] = math.degrees(float(np.sqrt(np.mean(res**2))))
    return out


def chirp_peak_gains(
    record: SteerRecord, amplitude_rad: float, spec: SteerLagSpec, lag_s: float
) -> list[dict[str, float]]:
    """The chirp's measured gain at the peak by frequency: the largest |reached| over the
    cycle around the time the sweep passes each of :data:`REPORT_FREQUENCIES_HZ` (delayed by
    ``lag_s``), over the command's amplitude."""
    k = spec.chirp_f1_hz / spec.chirp_f0_hz
    t = record.time_s
    out = []
    for f in REPORT_FREQUENCIES_HZ:
        if not (spec.chirp_f0_hz <= f <= spec.chirp_f1_hz):
            continue
        t_f = spec.settle_s + spec.chirp_duration_s * math.log(f / spec.chirp_f0_hz) / math.log(k)
        t_f = min(t_f, spec.settle_s + spec.chirp_duration_s - 0.5 / f) + lag_s
        window = np.abs(t - t_f) <= 0.5 / f
        gain = float(np.max(np.abs(record.reached_rad[window])) / amplitude_rad)
        out.append({"frequency_hz": f, "gain": gain})
    return out


def fit_records(records: Sequence[SteerRecord]) -> dict[str, Any]:
    """The delay fit, the 2nd-order fit and the per-record figures of ``records``."""
    lag = fit_delay(records)
    second = fit_second_order(records)
    return {
        "lag": lag,
        "second_order": second,
        "frequency_response": [
            frequency_response(second["omega_n_rad_s"], second["damping_ratio"], f)
            for f in REPORT_FREQUENCIES_HZ
        ],
        "records": [record_summary(r, lag) for r in records],
        "params": {"limits": {"steer_lag_s": round(lag["lag_s"], 3)}},
    }


def fit_steer_lag(
    plant_factory: Callable[[], Any],
    spec: SteerLagSpec = SteerLagSpec(),
    log: Callable[[str], None] = lambda _m: None,
) -> dict[str, Any]:
    """Drive a fresh vehicle from ``plant_factory`` through every manoeuvre of ``spec`` and
    fit the steering lag (module doc); returns the steer_lag_fit.json content.

    ``plant_factory`` returns a vehicle with ``reset``/``step`` (:class:`PlantVehicle` of a
    ``models.Plant``; a known steering in the tests)."""
    spec.check()
    records = []
    for name, command, fit_end in manoeuvres(spec):
        log(f"plant: {name} at {spec.speed_mps:g} m/s ...")
        records.append(drive(plant_factory(), name, command, fit_end, spec))
    fit = fit_records(records)
    lag = fit["lag"]["lag_s"]
    fit["chirp_peak_gain"] = {
        r.name: chirp_peak_gains(r, math.radians(amp), spec, lag)
        # manoeuvres(): per amplitude the ramps, then the chirp
        for r, amp in zip(records[1::2], spec.amplitudes_deg, strict=True)
    }
    fit["spec"] = dataclasses.asdict(spec)
    return fit


def plant_vehicle_factory(suspension_steer: bool = True) -> Callable[[], PlantVehicle]:
    """A factory of fresh plant vehicles (``models.Plant`` at friction 0.95)."""
    from scenarios.mismatch.validation import make_plant

    return lambda: PlantVehicle(make_plant(suspension_steer=suspension_steer))


def table(fit: dict[str, Any]) -> str:
    """The fit as a short text table (ms, deg, Hz)."""
    lag, so = fit["lag"], fit["second_order"]
    lines = [
        f"steering lag (pure delay, least squares): {1e3 * lag['lag_s']:.1f} ms "
        f"(RMS {lag['rms_deg']:.4f} deg; without the delay {lag['rms_without_lag_deg']:.4f})",
        f"2nd-order fit: omega_n {so['omega_n_rad_s']:.2f} rad/s ({so['natural_frequency_hz']:.3f}"
        f" Hz), zeta {so['damping_ratio']:.3f}, ramp lag 2 zeta/omega_n "
        f"{1e3 * so['ramp_lag_s']:.1f} ms (RMS {so['rms_deg']:.4f} deg)",
        f"{'record':<14} {'lag ms':>7} {'peak gain':>9} {'RMS deg':>8} {'max|a_y|':>9}",
    ]
    for r in fit["records"]:
        ay = r.get("max_abs_ay_mps2", math.nan)
        lines.append(
            f"{r['name']:<14} {1e3 * r['lag_s']:7.1f} {r['peak_gain']:9.3f} "
            f"{r['rms_at_fit_deg']:8.4f} {ay:9.2f}"
        )
    for name, gains in fit.get("chirp_peak_gain", {}).items():
        lines.append(f"{name} measured peak gain: " + ", ".join(
            f"{g['frequency_hz']:g} Hz {g['gain']:.3f}" for g in gains
        ))  # fmt: skip
    lines.append("2nd-order fit by frequency: " + ", ".join(
        f"{f['frequency_hz']:g} Hz gain {f['gain']:.3f} delay {1e3 * f['phase_delay_s']:.0f} ms"
        for f in fit["frequency_response"]
    ))  # fmt: skip
    return "\n".join(lines)


def overlay_text(fit: dict[str, Any], command: str, date: str) -> str:
    """The ``--params`` overlay (TOML) of the fitted lag, with where it came from."""
    lag, so = fit["lag"], fit["second_order"]
    return (
        f"# {command} ({date}):\n"
        "# the steering lag identified from the plant, least squares of\n"
        f"# reached(t) = command(t - tau) over ramps and a chirp's part below "
        f"{fit['spec']['fit_max_frequency_hz']:g} Hz at {fit['spec']['speed_mps']:g} m/s: "
        f"{1e3 * lag['lag_s']:.1f} ms;\n"
        f"# 2nd-order fit omega_n {so['omega_n_rad_s']:.2f} rad/s, zeta "
        f"{so['damping_ratio']:.3f} (2 zeta/omega_n = {1e3 * so['ramp_lag_s']:.1f} ms)\n"
        "[limits]\n"
        f"steer_lag_s = {fit['params']['limits']['steer_lag_s']:.3f}\n"
    )
