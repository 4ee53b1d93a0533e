"""The MPCC behind the controller protocol: ``mpcc.Controller.step(VehicleState) -> Plan`` as
``step(Measurement) -> Command``, its solver statistics and prediction as ``info()``.

The adapter adds what the MPCC's state has and a measurement has not: the four wheel forces
last commanded (zero before the first step), and the controller's clock. The protocol calls
``step`` every ``ts_s`` from the scenario's start, the instant of the measurement ``reset`` is
given; so the k-th call (from 0) is for the interval that starts at t_0 + k·ts_s: the ``now_s``
the MPCC compares with the measurement's time stamp (``Measurement.time_s``, the instant it was
taken) to predict it forward over its age (:mod:`mpcc.delay`). Neither the loop's nor the
scenario's delay setting is read. A planner whose ``step`` takes no ``now_s`` is called
without it. Any object with ``ts_s`` and
``step(state) -> plan`` (a plan: ``steer_rad``, ``wheel_forces_N``, ``states``, ``stats``) can
stand behind it; the loop's tests put a fake there.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np

from scenarios.controllers.protocol import Command, Measurement
from scenarios.scenario import Scenario


def make_mpcc(scenario: Scenario) -> Any:
    """The MPCC configured by the scenario (reference, obstacles, road, target, overrides)."""
    from mpcc import Controller, Obstacle, Reference

    road = scenario.road
    if road.kind == "curvature":
        ref = Reference.from_curvature(list(road.s_m), list(road.curvature_per_m))
    else:
        ref = Reference.from_waypoints(list(road.x_m), list(road.y_m))
    obstacles = [Obstacle(x_m=o.x_m, y_m=o.y_m, radius_m=o.radius_m) for o in scenario.obstacles]
    c = scenario.controller
    return Controller(
        variant=c.variant,
        reference=ref,
        obstacles=obstacles,
        road_width_m=road.width_m,
        target_speed_mps=scenario.target_speed_mps,
        params=c.overrides or None,
        mode=c.mode,
    )


def vehicle_state(m: Measurement, wheel_forces_N: np.ndarray) -> Any:
    """The MPCC's :class:`mpcc.VehicleState`: the measurement and the forces last commanded."""
    from mpcc import VehicleState

    return VehicleState(
        x_m=float(m.x_m),
        y_m=float(m.y_m),
        yaw_rad=float(m.yaw_rad),
        vx_mps=float(m.vx_mps),
        vy_mps=float(m.vy_mps),
        yaw_rate_radps=float(m.yaw_rate_radps),
        steer_rad=float(m.steer_rad),
        wheel_forces_N=np.asarray(wheel_forces_N, dtype=float).copy(),
        time_s=float(m.time_s),
    )


def _takes_now(planner: Any) -> bool:
    """Does ``planner.step`` accept the ``now_s`` keyword (mpcc.Controller.step does)?"""
    try:
        params = inspect.signature(planner.step).parameters
    except (TypeError, ValueError):
        return False
    return "now_s" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


class MpccAdapter:
    """An MPCC-style planner as a protocol controller.

    Its provenance (``params``, ``param_hash``, ``mode``, ``compiled``, ``horizon``,
    ``build_time_s``, ...) reads through to the planner.
    """

    def __init__(
        self,
        planner: Any,
        state_factory: Callable[[Measurement, np.ndarray], Any] = vehicle_state,
    ) -> None:
        self.planner = planner
        self.state_factory = state_factory
        self.ts_s = float(planner.ts_s)
        self._last_forces = np.zeros(4)
        self._plan: Any = None
        self._takes_now = _takes_now(planner)
        self._start_s: float | None = None  # the clock: t_0 + k ts_s at the k-th step
        self._steps = 0

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name in ("planner", "state_factory"):
            raise AttributeError(name)
        return getattr(self.planner, name)

    def reset(self, measurement: Measurement) -> None:
        reset = getattr(self.planner, "reset", None)
        if callable(reset):
            reset()
        self._last_forces = np.zeros(4)
        self._plan = None
        self._start_s = float(measurement.time_s)
        self._steps = 0

    def now_s(self) -> float | None:
        """The start of the interval the next ``step`` is for (s): t_0 + k·ts_s."""
        return None if self._start_s is None else self._start_s + self._steps * self.ts_s

    def step(self, measurement: Measurement) -> Command:
        if self._start_s is None:  # stepped without a reset: the first call is the start
            self._start_s = float(measurement.time_s)
        state = self.state_factory(measurement, self._last_forces)
        if self._takes_now:
            plan = self.planner.step(state, now_s=self.now_s())
        else:
            plan = self.planner.step(state)
        self._steps += 1
        self._plan = plan
        command = Command(float(plan.steer_rad), np.asarray(plan.wheel_forces_N, dtype=float))
        self._last_forces = command.wheel_forces_N.copy()
        return command

    def info(self) -> dict[str, Any]:
        """The last plan's solver statistics and predicted states (protocol ``KNOWN_INFO``)."""
        if self._plan is None:
            return {}
        st = self._plan.stats
        return {
            "solve_time_s": float(st.solve_time_s),
            "feedback_time_s": float(getattr(st, "feedback_time_s", st.solve_time_s)),
            "iterations": int(st.iterations),
            "status": str(st.status),
            "fallback": st.fallback,
            "slack_used": bool(getattr(st, "slack_used", False)),
            "cost_terms": {k: float(v) for k, v in dict(getattr(st, "cost_terms", {})).items()},
            "predicted_states": np.asarray(self._plan.states, dtype=float).copy(),
            **_delay_info(st),
        }


def _delay_info(stats: Any) -> dict[str, float]:
    """The delay compensation's figures (logged as ``signals/controller/<key>``): the
    measurement's age and how far it was predicted (s), and 1 when an age was rejected."""
    if not hasattr(stats, "delay_compensation"):
        return {}
    age = float(stats.measurement_age_s)
    out = {"delay_compensated_s": float(stats.delay_compensated_s)}
    if np.isfinite(age):
        out["measurement_age_s"] = age
    out["delay_compensation_rejected"] = float(str(stats.delay_compensation).startswith("rejected"))
    return out
