"""Measurement-delay compensation: the measured state predicted forward over its age.

A measurement taken at t_m reaches the controller at t_now ≥ t_m (sensing, estimation and
transport latency). Planning from it as if it were the state at t_now starts every plan where
the car was, not where it is. Instead the controller integrates its own prediction model
(:func:`mpcc.model.dynamics` with :func:`mpcc.ocp.prediction_params`, the OCP's) from the
measured state over the age t_now − t_m, with the commands it sent in that window
(Findeisen & Allgöwer, "Computational delay in nonlinear model predictive control",
IFAC ADCHEM 2004; the Smith predictor's idea). The age comes from time stamps only: the
measurement's and the controller's own clock.

What the plant followed in the window, as the controller believes it (the same actuators the
OCP and ``scenarios.loop.model_plant`` assume):

- **wheel forces**: each command's forces are reached from the forces the controller's state
  had when it was sent (the previous command) at a constant rate over one interval T_s (the
  OCP's rate inputs), then held;
- **steering**: the road-wheel angle follows the *commanded* angle (which leads the plan by the
  lag, :func:`mpcc.controller.steer_command`), not the planned one, through the first-order
  lag ``limits.steer_lag_s``: dδ/dt = (δ_cmd − δ)/τ from the measured angle. With τ = 0 the
  commanded angle is reached at a constant rate by the interval's end.

Before the first command recorded (or once the history no longer covers the window) the
actuators are held at the measured values. The integration is classic RK4 (two substeps per
step) in steps of at most ``solver.delay_compensation_step_s``: one CasADi Function built once
per controller (:func:`rk4_step`), called once per step, 5 calls for a 50 ms age.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mpcc import fastcall, ocp
from mpcc import model as vehicle_model
from mpcc.params import Params

# two clocks summed in floats (the controller's k·T_s, the plant's 1 ms steps) differ by
# ~1e-12 s: an age this small is no delay (and leaves the plan bit-identical)
AGE_TOLERANCE_S = 1e-6


def rk4_step(params: Params, substeps: int = 2) -> ca.Function:
    """``rk4_step(x[12], u[5], steer_target, lag_gain, h) -> x_next``: ``substeps`` classic RK4
    steps of h / substeps (h in s) of dx/dt = f(x, u) + e_δ · lag_gain · (steer_target − δ)
    (f: :func:`mpcc.model.dynamics` with ``params``; e_δ the steering state's unit vector).
    ``lag_gain`` = 1/τ (1/s) makes the steering a first-order lag of ``steer_target``; 0 leaves
    it to u[0]. Two substeps of a 10 ms step: within 3e-7 of a 0.1 ms RK4 over 130 ms of a
    manoeuvre (one: 4e-6 m/s in v_y; tests/test_delay_compensation.py), at the price of more
    arithmetic in one call, not of more calls (a call's overhead, ~20 us, is most of it)."""
    x = ca.SX.sym("x", vehicle_model.NX)
    u = ca.SX.sym("u", vehicle_model.NU)
    target = ca.SX.sym("steer_target")
    gain = ca.SX.sym("lag_gain")
    h = ca.SX.sym("h")
    e_delta = np.zeros(vehicle_model.NX)
    e_delta[vehicle_model.STATE_NAMES.index("delta")] = 1.0

    def f(z: ca.SX) -> ca.SX:
        return vehicle_model.dynamics(z, u, params) + e_delta * (gain * (target - z[7]))

    hs = h / substeps
    z = x
    for _ in range(substeps):
        k1 = f(z)
        k2 = f(z + 0.5 * hs * k1)
        k3 = f(z + 0.5 * hs * k2)
        k4 = f(z + hs * k3)
        z = z + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return ca.Function(
        "delay_rk4_step",
        [x, u, target, gain, h],
        [z],
        ["x", "u", "steer_target", "lag_gain", "h"],
        ["x_next"],
    )


@dataclass(frozen=True)
class SentCommand:
    """A command as sent: the start of the interval it is held over (s, the controller's clock),
    the road-wheel angle commanded (rad), the four wheel forces commanded and those the
    controller's state had when it was sent (N, fl fr rl rr)."""

    time_s: float
    steer_rad: float
    wheel_forces_N: np.ndarray
    forces_before_N: np.ndarray


@dataclass(frozen=True)
class Compensation:
    """What one step's compensation did: the measurement's age (s; NaN without time stamps),
    how far the state was predicted (s; 0 when not) and why (``status``: ``applied``,
    ``zero_age``, ``off``, ``no_timestamp`` or ``rejected: ...``)."""

    age_s: float
    predicted_s: float
    status: str


class DelayCompensator:
    """The history of commands sent and the forward prediction over a measurement's age."""

    def __init__(self, params: Params) -> None:
        sp = params.solver
        self.ts_s = float(sp.sampling_time_s)
        self.max_step_s = float(sp.delay_compensation_step_s)
        self.max_age_s = float(sp.delay_compensation_max_age_s)
        self.steer_lag_s = float(params.limits.steer_lag_s)
        self._step = fastcall.BufferedFunction(rk4_step(ocp.prediction_params(params)))
        # enough intervals to cover the oldest age accepted, and one more
        self._sent: deque[SentCommand] = deque(maxlen=math.ceil(self.max_age_s / self.ts_s) + 2)
        self._u = np.zeros(vehicle_model.NU)

    def reset(self) -> None:
        """Forget the commands sent."""
        self._sent.clear()

    def record(
        self, time_s: float, steer_rad: float, wheel_forces_N: np.ndarray, forces_before_N
    ) -> None:
        """A command sent at ``time_s`` (held from then on); times must not decrease (a clock
        that runs back, e.g. a new run without ``reset``, clears the history)."""
        if self._sent and time_s < self._sent[-1].time_s:
            self._sent.clear()
        forces = np.array(wheel_forces_N, dtype=float).reshape(4)
        before = np.array(forces_before_N, dtype=float).reshape(4)
        self._sent.append(SentCommand(float(time_s), float(steer_rad), forces, before))

    def check_age(self, age_s: float) -> str:
        """``applied``, ``zero_age`` or ``rejected: <why>`` for a measurement ``age_s`` old."""
        if not math.isfinite(age_s):
            return f"rejected: age {age_s} s is not finite"
        if abs(age_s) <= AGE_TOLERANCE_S:
            return "zero_age"
        if age_s < 0.0:
            return f"rejected: negative age {age_s:.6g} s (a measurement from the future)"
        if age_s > self.max_age_s:
            return (
                f"rejected: age {age_s:.6g} s > solver.delay_compensation_max_age_s "
                f"= {self.max_age_s:g} s"
            )
        return "applied"

    def _segments(self, t0: float, t1: float) -> list[tuple[float, float, SentCommand | None]]:
        """[t0, t1] cut at every command's start and its force ramp's end, each piece with the
        command in force over it (None before the first one recorded)."""
        cuts = {t0, t1}
        for c in self._sent:
            for t in (c.time_s, c.time_s + self.ts_s):
                if t0 < t < t1:
                    cuts.add(t)
        times = sorted(cuts)
        out = []
        for a, b in itertools.pairwise(times):
            if b - a <= 1e-12:
                continue
            active = None
            for c in self._sent:  # the latest command sent at or before a (few: <= 12)
                if c.time_s <= a + 1e-12:
                    active = c
            out.append((a, b, active))
        return out

    def _forces_at(self, t: float, c: SentCommand) -> np.ndarray:
        frac = min(max((t - c.time_s) / self.ts_s, 0.0), 1.0)
        return c.forces_before_N + frac * (c.wheel_forces_N - c.forces_before_N)

    def predict(self, x: np.ndarray, from_s: float, to_s: float) -> np.ndarray:
        """The model state (12, mpcc.model.STATE_NAMES) ``x`` measured at ``from_s``
        predicted to ``to_s`` (s, the controller's clock) under the commands sent. The wheel
        forces start from the ramp in force at ``from_s`` (the state's own are the last
        commanded, the ramp's end); θ is integrated as well (its rate is the speed), though
        the controller re-projects it from the predicted position."""
        z = np.array(x, dtype=float).reshape(vehicle_model.NX)
        segments = self._segments(float(from_s), float(to_s))
        if segments and segments[0][2] is not None:
            z[8:12] = self._forces_at(segments[0][0], segments[0][2])
        u = self._u
        lag = self.steer_lag_s
        for a, b, c in segments:
            n = max(math.ceil((b - a) / self.max_step_s - 1e-9), 1)
            h = (b - a) / n
            u[:] = 0.0
            target, gain = 0.0, 0.0
            if c is not None:
                if a < c.time_s + self.ts_s - 1e-12:  # the force ramp (constant rate)
                    u[1:] = (c.wheel_forces_N - c.forces_before_N) / self.ts_s
                if lag > 0.0:
                    target, gain = c.steer_rad, 1.0 / lag
            for i in range(n):
                if c is not None and lag == 0.0:  # reach the command by the interval's end
                    remaining = c.time_s + self.ts_s - (a + i * h)
                    u[0] = (c.steer_rad - z[7]) / max(remaining, h)
                z = self._step(z, u, target, gain, h)[0].copy()
        return z
