"""The MPCC controller: build once, then one warm-started solve per sampling interval.

Design decisions (see also README "Controller"):

- **θ** is re-projected onto the reference every step (closest point, searched around the last
  θ), so the contouring/lag errors start from the true geometry even after a disturbance; the
  previous plan only supplies the expansion points θ̄_k of the reference along the horizon.
- **Applied command**: ``plan.wheel_forces_N`` are the planned forces at t = Ts
  (``plan.states[1]``), i.e. the values the first planned input (``plan.inputs[0]``, rates)
  reaches over the first interval; ``plan.steer_rad`` is the planned road-wheel angle
  ``limits.steer_lag_s`` later, less half an interval (:func:`steer_command`: the steering
  actuator's lag inverted in the command; with a lag ≤ Ts/2 it is ``states[1]`` too). A plant
  that integrates rates should apply ``plan.inputs[0]`` under a zero-order hold (and no steering
  lag), a position-commanded plant holds the command. Feed the commanded forces back in the
  next ``VehicleState.wheel_forces_N``.
- **Priority weights** change with the predicted distances *inside* the optimisation (the
  Gaussian law is part of the residual, √q·(D − D_Sft)): a weight frozen from the last plan lags
  one step behind and lets the plan walk into an obstacle between steps; inside the problem the
  solver sees the weight rise as it approaches. The smooth cut-off: :func:`mpcc.ocp.priority_root`.
- **The car's shape** (issue 13): the footprint rectangle of ``params.geometry``; D_V2O is the
  smooth rectangle-to-circle distance, the road edge is kept at the four corners
  (:mod:`mpcc.ocp`).
- **Obstacle slots**: ``ocp.N_OBS_MAX`` (6) obstacles per step, chosen by what the horizon can
  reach and ranked by how near the guessed path comes to them (:meth:`_select_obstacles`).
- **Passing sides**: each obstacle gets one: the side the previous plan passes it on (once the
  plan is past the obstacle's rim), else the side the car is on (decided once the obstacle is
  within half the horizon's reach, provisional before), else left; never a side without room for the
  car between the obstacle and the edge or the next obstacle beside it (:meth:`_room`). The
  obstacle is shifted by ``symmetry_bias_m`` away from that side and inflated by as much, so
  clearance on the passing side is unchanged while an obstacle exactly on the centre line no
  longer gives a zero lateral gradient (the braking-to-a-stop minimum); the far side, which the
  car does not use, closes by twice the bias. Its safety distance is D_Sft,O or what the
  passage on that side allows (:meth:`_safety_distance`), so a gap the car fits through is
  not charged as an emergency all the way through.
- **Slack**: friction circle, anti-redundancy TV and road-edge constraints are soft (one slack
  each per stage, quadratic plus linear penalty); ``plan.slacks`` holds them per stage,
  ``stats.slack_max`` the largest used.
- **Solver modes**: ``rti`` (one QP per step; its preparation, the shifted plan's QP data, runs
  after the command is known, so a step's latency is its feedback phase:
  ``stats.feedback_time_s``), ``sqp`` (the same QPs to convergence, :mod:`mpcc.sqp`) and
  ``converged`` (an interior-point NLP solver, :class:`mpcc.solvers.NlpSolver`).
- **Measurement delay** (:mod:`mpcc.delay`): with the measurement's time stamp
  (``VehicleState.time_s``) and the controller's clock (``step(state, now_s)``) the measured
  state is predicted forward over its age, with the prediction model and the commands sent in
  that window, before θ is projected and the plan starts from it; ``plan.time_s`` is then
  relative to ``now_s``. Age 0, no time stamps or ``solver.delay_compensation = false``: the
  measurement as it is (bit-identical plans).
- **Failures** never raise: the shifted previous plan is used, and after
  ``solver.max_consecutive_failures`` (K = 3 by default) consecutive failures a straight-line
  safe stop (steering back to zero, equal braking on each axle, all rate-limited).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import re
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from mpcc import codegen, fastcall, ocp, solvers, sqp, validate
from mpcc import model as vehicle_model
from mpcc.delay import Compensation, DelayCompensator
from mpcc.params import Params, load_params
from mpcc.reference import Reference

log = logging.getLogger(__name__)

VARIANTS = ("tv-ca", "notv-ca", "tv-noca")
MODES = ("rti", "sqp", "converged")
_CODE_VERSION = "mpcc-ocp-1"


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle (centre in m, world frame; radius in m)."""

    x_m: float
    y_m: float
    radius_m: float

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "radius_m"):
            lo = 0.0 if name == "radius_m" else None
            v = validate.real(f"Obstacle.{name}", getattr(self, name), lo, lo_open=True, unit="m")
            object.__setattr__(self, name, v)


@dataclass(frozen=True)
class VehicleState:
    """Measured state: pose (m, rad), body velocities (m/s, rad/s), steering angle (rad),
    the four wheel forces last commanded (N, fl fr rl rr) and, optionally, the instant the
    measurement was taken (s, the clock ``Controller.step``'s ``now_s`` reads; None: unknown,
    the state is taken as now's)."""

    x_m: float
    y_m: float
    yaw_rad: float
    vx_mps: float
    vy_mps: float
    yaw_rate_radps: float
    steer_rad: float
    wheel_forces_N: Sequence[float] = (0.0, 0.0, 0.0, 0.0)
    time_s: float | None = None

    def __post_init__(self) -> None:  # types and shape here; finiteness in as_array
        for f in dataclasses.fields(self)[:-2]:
            value = validate.real(f"VehicleState.{f.name}", getattr(self, f.name), finite=False)
            object.__setattr__(self, f.name, value)
        validate.four_numbers("VehicleState.wheel_forces_N", self.wheel_forces_N, finite=False)
        if self.time_s is not None:  # a NaN stamp is not compensated for (and logged)
            object.__setattr__(
                self, "time_s", validate.real("VehicleState.time_s", self.time_s, finite=False)
            )

    def as_array(self, theta_m: float) -> np.ndarray:
        """The model state vector (mpcc.model.STATE_NAMES) with progress θ."""
        forces = np.asarray(self.wheel_forces_N, dtype=float).reshape(-1)
        if forces.size != 4:
            raise ValueError(f"wheel_forces_N must have 4 values, got {forces.size}")
        x = np.empty(12)
        x[:8] = (self.x_m, self.y_m, self.yaw_rad, self.vx_mps, self.vy_mps,
                 self.yaw_rate_radps, theta_m, self.steer_rad)  # fmt: skip
        x[8:] = forces
        if not np.isfinite(x).all():
            bad = [
                n for n, v in zip(vehicle_model.STATE_NAMES, x, strict=True) if not np.isfinite(v)
            ]
            raise ValueError(f"VehicleState has non-finite values: {', '.join(bad)}")
        return x


@dataclass(frozen=True)
class PriorityRoots:
    """A step's priority roots (the evaluation's ``weights`` output, (slots + edge corners,
    N + 1)) and what turns them into :attr:`SolveStats.priority_weights`: the obstacle of each
    slot, the number of obstacles and the peak weights (1/m²)."""

    roots: np.ndarray
    order: tuple[int, ...]
    n_obstacles: int
    obstacle_peak: float
    edge_peak: float

    def weights(self) -> np.ndarray:
        """(n_obstacles + 2 edges [left, right], N) in 1/m²: the peak times the root squared
        (paper's Gaussian priority law), each edge the larger of its two corners."""
        w = self.roots
        n, nc, e0 = w.shape[1] - 1, ocp.N_EDGE_CORNERS, ocp.N_OBS_MAX
        q = np.zeros((self.n_obstacles + ocp.N_EDGES, n))
        for slot, j in enumerate(self.order):
            q[j] = self.obstacle_peak * w[slot, 1:] ** 2
        for e in range(ocp.N_EDGES):
            roots = w[e0 + e * nc : e0 + (e + 1) * nc, 1:]
            q[self.n_obstacles + e] = self.edge_peak * np.max(roots, axis=0) ** 2
        return q


@dataclass
class SolveStats:
    """What one ``step()`` did (solve_time_s is the wall time of the whole step).

    ``priority_weights`` is computed from ``priority_source`` when first read: the loop logs
    every other field each step, these only tests and diagnostics read."""

    solve_time_s: float
    iterations: int
    status: str
    success: bool
    fallback: str | None
    consecutive_failures: int
    cost_terms: dict[str, float]
    slack_max: dict[str, float]  # friction_N, tv_N, edge_m
    slack_used: bool
    param_hash: str
    # where solve_time_s went, in s (mpcc.solvers.SolveResult.timing_s): RTI "qp" (feedback),
    # "guess" and "qp_data" (the next step's preparation), sqp "qp_data", "hessian", "qp",
    # "line_search", converged "nlp"; every mode "report" (these stats), "delay_compensation"
    # (the forward prediction over the measurement's age, mpcc.delay, when done); the rest is
    # projection, guess and bounds (and sqp's KKT checks)
    timing_s: dict[str, float] = field(default_factory=dict)
    # what the solver mode did (mpcc.solvers.SolveResult.info): sqp iterations, final KKT
    # residuals, line-search step sizes and merit values
    solver_info: dict[str, object] = field(default_factory=dict)
    # latency: from the measurement to the command (rti: the feedback phase; the preparation
    # for the next step and this report run after it); solve_time_s is the whole step
    feedback_time_s: float = 0.0
    # the measurement's age (s, now_s - VehicleState.time_s; NaN without time stamps), how far
    # the state was predicted forward (s, 0 when not) and why (mpcc.delay.Compensation.status)
    measurement_age_s: float = math.nan
    delay_compensated_s: float = 0.0
    delay_compensation: str = "no_timestamp"
    priority_source: PriorityRoots | None = field(default=None, repr=False)
    _priority_weights: np.ndarray | None = field(
        default=None, init=False, repr=False, compare=False
    )

    @property
    def priority_weights(self) -> np.ndarray:
        """(n_obstacles + 2 edges [left, right], N), in 1/m² (:meth:`PriorityRoots.weights`)."""
        if self._priority_weights is None:
            src = self.priority_source
            self._priority_weights = np.zeros((0, 0)) if src is None else src.weights()
        return self._priority_weights


@dataclass
class StepProblem:
    """One step's problem (scaled decision variables, mpcc.ocp layout): what the solver mode is
    handed (:meth:`Controller.problem_data`)."""

    x0: np.ndarray  # (12,) the measured state with θ re-projected, SI
    w_guess: np.ndarray  # the initial guess: the shifted previous plan, moved off obstacles
    p: np.ndarray  # stage parameters, (N+1) * NP_STAGE
    order: list  # obstacle index of each obstacle slot
    # None in RTI's preparation (the feedback phase sets them from the measurement)
    lbw: np.ndarray | None
    ubw: np.ndarray | None
    lbg: np.ndarray | None
    ubg: np.ndarray | None


@dataclass
class Plan:
    """The command for the next interval, the predicted trajectory and the stats."""

    steer_rad: float
    wheel_forces_N: np.ndarray
    states: np.ndarray  # (N+1, 12), mpcc.model.STATE_NAMES, SI
    inputs: np.ndarray  # (N, 5), mpcc.model.INPUT_NAMES, SI
    time_s: np.ndarray  # (N+1,), relative to now_s (the measurement's time when not given)
    stats: SolveStats
    # (N, 3) at states[0..N-1]: friction and TV slacks (N), road-edge slack (m)
    slacks: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


# ----------------------------------------------------------------------------- the problem
def _source_digest() -> str:
    src = Path(__file__).parent
    code = "".join(
        (src / name).read_text(encoding="utf-8")
        for name in ("ocp.py", "model.py", "tyre.py", "codegen.py")
        if (src / name).exists()
    )
    return hashlib.sha256(code.encode()).hexdigest()


# read once, when the modules are imported: a process that imported the OCP before its source
# was edited must not file its (old) functions under the hash of the edited source (that
# poisoned the disk cache with a stale library while a long test run overlapped an edit)
_SOURCE_DIGEST = _source_digest()


# keys of the compiled sections that are runtime inputs all the same (stage parameters of the
# OCP, mpcc.ocp.CostConfig) or shape the command only (the steering lag, steer_command): a new
# value needs no rebuild
RUNTIME_KEYS = (("limits", "tv_load_difference_factor"), ("limits", "steer_lag_s"))


def _problem_hash(params: Params) -> str:
    # only what is compiled in: weights, footprint and solver settings are runtime inputs
    compiled = ("vehicle", "tyre", "limits", "model")
    data = {k: dict(v) for k, v in params.to_dict().items() if k in compiled}
    for section, key in RUNTIME_KEYS:
        data[section].pop(key)
    data["N"] = params.solver.horizon_steps
    data["ts"] = params.solver.sampling_time_s
    data["rk2_substeps"] = params.solver.rk2_substeps
    data["prediction_floor"] = params.solver.prediction_min_wheel_speed_mps
    blob = json.dumps(
        {"p": data, "code": _SOURCE_DIGEST, "v": _CODE_VERSION,
         "casadi": ca.__version__},
        sort_keys=True,
    )  # fmt: skip
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


class _Problem:
    """Compiled problem functions and solvers, shared by controllers with the same hash."""

    def __init__(self, params: Params, problem_hash: str) -> None:
        n = params.solver.horizon_steps
        stage = ocp.StageFunctions(params, params.solver.sampling_time_s)
        graph = ocp.ProblemGraph(stage, n)
        self.n, self.nw, self.ng = n, graph.nw, graph.ng
        self.fns, self.compiled, self.note = codegen.load_or_build(graph.functions(), problem_hash)
        sp = params.solver
        self.step_fn = vehicle_model.rk2_step(
            ocp.prediction_params(params), sp.sampling_time_s, sp.rk2_substeps
        )
        # the whole-horizon rollout in one call (30 Python calls of step_fn took 3 ms)
        self.rollout_fn = self.step_fn.mapaccum("rollout", n)
        self._solvers: dict[str, object] = {}
        self.params = params

    def solver(self, mode: str) -> object:
        if mode not in self._solvers:
            cls = {"rti": solvers.RtiSolver, "sqp": sqp.SqpSolver}.get(mode, solvers.NlpSolver)
            self._solvers[mode] = cls(self.fns, self.n, self.params.solver)
        return self._solvers[mode]


_PROBLEMS: dict[tuple[str, str], _Problem] = {}


def _get_problem(params: Params) -> tuple[_Problem, str]:
    h = _problem_hash(params)
    key = (h, json.dumps(dataclasses.asdict(params.solver), sort_keys=True))
    if key not in _PROBLEMS:
        _PROBLEMS[key] = _Problem(params, h)
    return _PROBLEMS[key], h


def _resolve_params(params: Params | Mapping | None) -> Params:
    if params is None:
        return load_params()
    if isinstance(params, Params):
        return params
    if isinstance(params, Mapping):
        return load_params(overrides=params)
    raise ValueError(f"params must be Params, a mapping of overrides or None, got {type(params)}")


def steer_command(
    steer_plan_rad: np.ndarray, ts_s: float, lag_s: float, times_s: np.ndarray | None = None
) -> float:
    """The steering command for the next interval (rad): the planned road-wheel angle at
    t_c = max(T_s, T_s/2 + τ), linearly between the plan's stages (``steer_plan_rad`` at
    0, T_s, 2 T_s, …).

    The command is held over the interval, so it acts as a sample at the interval's middle,
    T_s/2; an actuator that lags a ramp by τ (``limits.steer_lag_s``) reaches it τ later. The
    angle planned for T_s/2 + τ is then reached about when the plan wants it: the actuator's lag
    is inverted in the command, not predicted (the road-wheel angle stays the model's state,
    the measurement its start). τ ≤ T_s/2 gives t_c = T_s, the plan's angle at the interval's
    end (an actuator that reaches each command within the interval). Simulated on a 2nd-order
    steering loop (3 Hz, damping 0.8: τ = 2ζ/ω_n = 85 ms) following a 2° sine of 0.3-1 Hz: RMS
    error 0.005-0.06° with t_c = 110 ms against 0.16-0.53° with t_c = T_s. (The shipped τ,
    101 ms, is identified from the whole actuator of the plant: docs/plant.md.)
    ``times_s``: the stages' times ``np.arange(len(steer_plan_rad)) * ts_s``, when the caller
    keeps them.
    """
    t_c = max(ts_s, 0.5 * ts_s + lag_s)
    times = np.arange(len(steer_plan_rad)) * ts_s if times_s is None else times_s
    return float(np.interp(t_c, times, steer_plan_rad))


# ----------------------------------------------------------------------------- controller
class Controller:
    """The MPCC with torque vectoring (paper, section MPCC); see the module docstring."""

    def __init__(
        self,
        variant: str = "tv-ca",
        reference: Reference | None = None,
        obstacles: Sequence[Obstacle] = (),
        road_width_m: float = 8.0,
        target_speed_mps: float = 22.0,
        params: Params | Mapping | None = None,
        mode: str = "rti",
    ) -> None:
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; choose one of {', '.join(VARIANTS)}")
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
        if not isinstance(reference, Reference):
            raise ValueError("reference must be a mpcc.Reference")
        road_width_m = validate.real(
            "road_width_m", road_width_m, 0.0, validate.ROAD_WIDTH_MAX_M, lo_open=True, unit="m"
        )
        target_speed_mps = validate.real(
            "target_speed_mps", target_speed_mps, 0.0, validate.TARGET_SPEED_MAX_MPS, unit="m/s"
        )
        self.variant, self.mode, self.reference = variant, mode, reference
        self.obstacles = validate.obstacles(obstacles, Obstacle)
        # per obstacle, at its closest reference point: the obstacle's lateral offset from the
        # reference (m, left > 0), the point (x, y) and the reference's left normal (nx, ny)
        self._obstacle_frames = []
        self._obstacle_s = []  # the obstacle's arc length on the reference (m)
        for obs in self.obstacles:
            s_o = reference.project(obs.x_m, obs.y_m)
            lateral = reference.frenet(obs.x_m, obs.y_m, s_o)[1]
            px, py, psi, _ = reference.pose(s_o)
            self._obstacle_frames.append((lateral, px, py, -math.sin(psi), math.cos(psi)))
            self._obstacle_s.append(s_o)
        self.road_width_m = float(road_width_m)
        self.target_speed_mps = float(target_speed_mps)
        self.params = _resolve_params(params)
        self.param_hash = self.params.hash()
        if self.params.geometry.vehicle_width_m >= self.road_width_m:
            raise ValueError(f"road_width_m = {road_width_m} is narrower than the car")
        t0 = time.perf_counter()
        self._problem, self.problem_hash = _get_problem(self.params)
        self._solver = self._problem.solver(mode)
        self.build_time_s = time.perf_counter() - t0
        self.compiled = self._problem.compiled
        if not self.compiled:
            warnings.warn(f"mpcc: {self._problem.note}", RuntimeWarning, stacklevel=2)
        log.info("mpcc %s/%s: %s (%.2f s)", variant, mode, self._problem.note, self.build_time_s)
        self.ts_s = self.params.solver.sampling_time_s
        self.horizon = self.params.solver.horizon_steps
        self._lbw0, self._ubw0 = ocp.variable_bounds(self.params, self.horizon)
        self._nw = self._lbw0.size
        # per step the same: the plan's time grid and what the plausibility check reads
        self._plan_times_s = np.arange(self.horizon + 1) * self.ts_s
        nz = ocp.NX + ocp.NU
        stage_start = np.arange(self.horizon + 1) * nz
        # v_y and r of every stage in w, their scales and bounds (m/s, rad/s)
        self._plausible_index = np.concatenate([stage_start + 4, stage_start + 5])
        self._plausible_scale = np.repeat(ocp.X_SCALE[[4, 5]], self.horizon + 1)
        self._plausible_bound = np.repeat([30.0, 5.0], self.horizon + 1)
        self._static_key: tuple | None = None  # what the static caches were built for
        self._zero_rates = np.zeros(ocp.NU_CTRL)
        self._weights = np.array(dataclasses.astuple(ocp.cost_config(self.params)), dtype=float)
        self._lbg, self._ubg = self._constraint_bounds()
        # per-controller buffered calls (mpcc.fastcall): no numpy <-> DM conversion per step
        self._step_call = fastcall.BufferedFunction(self._problem.step_fn)
        self._rollout_call = fastcall.BufferedFunction(self._problem.rollout_fn)
        self._evaluate_call = fastcall.BufferedFunction(self._problem.fns["evaluate"])
        # measurement-delay compensation (mpcc.delay); the switch may be flipped at run time
        self.delay_compensation = bool(self.params.solver.delay_compensation)
        self._delay = DelayCompensator(self.params)
        self._delay_warned: set[str] = set()
        self.reset()

    # ------------------------------------------------------------------ helpers
    def reset(self) -> None:
        """Forget the warm start, the passing sides and the failure count."""
        self._w: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._theta: float | None = None
        self._sides: dict[int, float] = {}
        self._step_sides: dict[int, float] = {}
        self._failures = 0
        self._last_plan: Plan | None = None
        self._prepared: tuple | None = None  # rti: the next step's QP, prepared (see step)
        self._delay.reset()

    def _constraint_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        tv = self.variant != "notv-ca"
        lb, ub = [], []
        for k in range(self.horizon):
            lb.append(np.zeros(ocp.NX))
            ub.append(np.zeros(ocp.NX))
            a, b = ocp.stage_constraint_bounds(tv, first_stage=k == 0)
            lb.append(a)
            ub.append(b)
        return np.concatenate(lb), np.concatenate(ub)

    def _reachable_bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """notv: widen the ±1 N band of stage k to what the force rates reach from x_0."""
        if self.variant != "notv-ca":
            return self._lbg, self._ubg
        diff0 = np.abs(x0[[8, 10]] - x0[[9, 11]]) / 1000.0  # kN
        if np.all(diff0 <= ocp.NOTV_TOLERANCE_KN):
            return self._lbg, self._ubg
        lbg, ubg = self._lbg.copy(), self._ubg.copy()
        step_kn = 2.0 * self.params.limits.wheel_force_rate_max_N_per_s * self.ts_s / 1000.0
        rows = ocp.NX + ocp.NG_STAGE
        for k in range(1, self.horizon):
            reach = np.maximum(diff0 - k * step_kn, 0.0) * 1.001
            a, b = ocp.stage_constraint_bounds(False, False, reach)
            sl = slice(k * rows + ocp.NX, (k + 1) * rows)
            lbg[sl], ubg[sl] = a, b
        return lbg, ubg

    def _rollout(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """States (N+1, 12) from x0 under the inputs (N, 5), one mapped call."""
        (xs,) = self._rollout_call(x0, inputs.T)
        return np.vstack([x0, xs.reshape(self.horizon, ocp.NX)])

    def _pack(
        self, states: np.ndarray, inputs: np.ndarray, slacks: np.ndarray | None = None
    ) -> np.ndarray:
        """The scaled decision vector w (mpcc.ocp layout) of states (N+1, 12), inputs (N, 5)
        and slacks (N, 3, zero when None), SI: each divided by its scale, written in place."""
        n, nx = self.horizon, ocp.NX
        w = np.empty(self._nw)
        body = w[: n * (nx + ocp.NU)].reshape(n, nx + ocp.NU)
        np.divide(states[:n], ocp.X_SCALE, out=body[:, :nx])
        np.divide(states[n], ocp.X_SCALE, out=w[n * (nx + ocp.NU) :])
        np.divide(inputs, ocp.U_SCALE[: ocp.NU_CTRL], out=body[:, nx : nx + ocp.NU_CTRL])
        if slacks is None:
            body[:, nx + ocp.NU_CTRL :] = 0.0
        else:
            np.divide(slacks, ocp.U_SCALE[ocp.NU_CTRL :], out=body[:, nx + ocp.NU_CTRL :])
        return w

    def _unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States (N+1, 12), inputs (N, 5) and slacks (N, 3), SI (new arrays: the inputs and
        slacks are views of one)."""
        n, nz = self.horizon, ocp.NX + ocp.NU
        body = w[: n * nz].reshape(n, nz)
        states = np.empty((n + 1, ocp.NX))
        np.multiply(body[:, : ocp.NX], ocp.X_SCALE, out=states[:n])
        np.multiply(w[n * nz :], ocp.X_SCALE, out=states[n])
        u = body[:, ocp.NX :] * ocp.U_SCALE
        return states, u[:, : ocp.NU_CTRL], u[:, ocp.NU_CTRL :]

    def _initial_guess(self, x0: np.ndarray, unpacked: tuple | None = None) -> np.ndarray:
        """The last plan shifted by one stage from x0 (``unpacked``: ``self._unpack(self._w)``
        when the caller has it; read only), or a rollout from x0 without one.

        The shift: states 1..N and the model's step from state N with the actuators held
        (zero rates), the progress moved to start at x0's θ, stage 0 = x0; inputs 1..N-1 and
        zero rates last; slacks 1..N-1 and the last again. Packed into w in place."""
        n, nx, nc = self.horizon, ocp.NX, ocp.NU_CTRL
        if self._w is None:
            inputs = np.zeros((n, nc))
            return self._pack(self._rollout(x0, inputs), inputs)
        states, inputs, slacks = self._unpack(self._w) if unpacked is None else unpacked
        shifted = np.empty((n + 1, nx))
        shifted[:n] = states[1:]
        shifted[n] = self._step_call(states[-1], self._zero_rates)[0]
        shifted[:, 6] += x0[6] - states[1, 6]  # keep the guessed progress relative to θ0
        shifted[0] = x0
        w = np.empty(self._nw)
        body = w[: n * (nx + ocp.NU)].reshape(n, nx + ocp.NU)
        np.divide(shifted[:n], ocp.X_SCALE, out=body[:, :nx])
        np.divide(shifted[n], ocp.X_SCALE, out=w[n * (nx + ocp.NU) :])
        np.divide(inputs[1:], ocp.U_SCALE[:nc], out=body[: n - 1, nx : nx + nc])
        body[n - 1, nx : nx + nc] = 0.0  # the tail: actuators held
        np.divide(slacks[1:], ocp.U_SCALE[nc:], out=body[: n - 1, nx + nc :])
        np.divide(slacks[-1], ocp.U_SCALE[nc:], out=body[n - 1, nx + nc :])
        return w

    def _swerve_guess(self, w: np.ndarray, unpacked: tuple | None = None) -> np.ndarray:
        """Move the guess off any obstacle it runs into, to the obstacle's passing side.

        A straight guess through an obstacle is a saddle of the obstacle cost (no lateral
        gradient): the Gauss-Newton step then brakes instead of steering. Each stage of the guess
        is moved along the obstacle's reference normal so the footprint (taken straight) clears
        the obstacle by half the safety distance D_Sft,O, fully while the footprint overlaps the
        obstacle lengthwise and tapering to zero over the 15 m before and after; stage 0 (the
        measurement) never moves. Where obstacles on both sides bound the same stage (a gate),
        the stage goes to the middle of what they leave. Only the guess moves: the solver
        decides the actual path.

        The clearance must be *inside* the priority zone (D < D_Sft,O): there the obstacle's
        residual has a slope and the QP sees the obstacle. A guess that clears by D_Sft,O or
        more sits where the weight and its gradient are zero, and the QP at it steers straight
        back through the obstacle (the cause of issue 13's wide-road collisions, where no road
        edge cost held the plan out).

        The QP modes (rti, sqp) move every step's guess; the converged mode only its cold start.
        Its warm start is the previous optimum, shifted, and the interior-point solvers need no
        gradient at the guess (the exact Hessian turns them off a saddle, the symmetry bias
        gives the lateral gradient). The swerve jumps up to 15 m of states sideways, no heading or
        steering to go with them: moved whenever one stage comes within D_Sft,O/2, e.g. the
        stage the shift appends at the horizon's end as an obstacle comes into view, it started
        fatrop and IPOPT 0.15 (scaled) infeasible in the basin of a swerve while the optimum
        brakes: on the model-in-the-loop lane change fatrop failed 5 of 100 steps (restoration,
        iteration limit) and IPOPT 1 (2 more at its limit); with the shifted optimum as the
        warm start both converge on every step and their paths agree to 4 cm (issue 13,
        tests/test_nlp_solvers.py).

        ``unpacked``: ``self._unpack(w)`` when the caller has it (its states are moved in place).
        """
        if self.variant == "tv-noca" or not self.obstacles or not self._step_sides:
            return w
        states, inputs, slacks = self._unpack(w) if unpacked is None else unpacked
        g = self.params.geometry
        half_len = 0.5 * g.vehicle_length_m
        centre = g.vehicle_front_of_cog_m - half_len  # footprint centre ahead of the CoG
        n_st = states.shape[0] - 1
        lo = np.full(n_st, -np.inf)  # bounds on the lateral shift of each stage (m)
        hi = np.full(n_st, np.inf)
        moved = False
        nrm = None
        for j, obs in enumerate(self.obstacles):
            _, _, _, nx_, ny_ = self._obstacle_frames[j]
            if j not in self._step_sides:  # not in this step's problem
                continue
            side = self._step_sides[j]
            clearance = 0.5 * self._safety_distance(j, side)
            tx, ty = ny_, -nx_
            dx, dy = states[1:, 0] - obs.x_m, states[1:, 1] - obs.y_m
            lon, lat = dx * tx + dy * ty + centre, dx * nx_ + dy * ny_
            need = obs.radius_m + 0.5 * g.vehicle_width_m + clearance
            core = half_len + obs.radius_m + clearance
            abs_lon = np.abs(lon)
            if not np.any((abs_lon < core) & (side * lat < need)):
                continue
            taper = np.clip((abs_lon - core) / 15.0, 0.0, 1.0)
            weight = np.cos(0.5 * np.pi * taper) ** 2
            moved = True
            nrm = (nx_, ny_) if nrm is None else nrm
            shift = (need - side * lat) * weight  # the shift that clears, along side
            if side > 0:
                lo = np.maximum(lo, np.where(weight > 0, shift, -np.inf))
            else:
                hi = np.minimum(hi, np.where(weight > 0, -shift, np.inf))
        if not moved:
            return w
        d = np.where(lo <= hi, np.clip(0.0, lo, hi), 0.5 * (lo + hi))
        d = np.where(np.isfinite(d), d, 0.0)
        states[1:, 0] += d * nrm[0]
        states[1:, 1] += d * nrm[1]
        return self._pack(states, inputs, slacks)

    def _static(self) -> dict:
        """What depends only on the obstacles, the road and the settings, built once (again
        if the road width, the desired speed or the variant is changed): each obstacle's
        room (:meth:`_room`) and safety distance per side (:meth:`_safety_distance`), and
        the stage parameters that are the same every step (:meth:`_stage_parameters`)."""
        key = (self.road_width_m, self.target_speed_mps, self.variant)
        if self._static_key != key:
            self._static_cache = {"room": {}, "safety": {}}
            n = self.horizon
            p = np.zeros((n + 1, ocp.NP_STAGE))
            p[:, ocp.P_VDES] = self.target_speed_mps
            p[:, ocp.P_HALFWIDTH] = 0.5 * self.road_width_m
            p[:, ocp.P_TV] = 0.0 if self.variant == "notv-ca" else 1.0
            p[:, ocp.P_CA] = 0.0 if self.variant == "tv-noca" else 1.0
            p[:, ocp.P_W0 : ocp.P_REACH] = self._weights
            for slot in range(ocp.N_OBS_MAX):  # unused slots too: D_Sft divides in the law
                p[:, ocp.P_OBS0 + ocp.NP_OBS * slot + 4] = (
                    self.params.priority.obstacle_safety_distance_m
                )
            self._static_cache["p"] = p
            self._static_key = key
        return self._static_cache

    def _room(self, j: int) -> tuple[float, float, bool, bool]:
        """:meth:`_room_uncached`, once per obstacle (:meth:`_static`)."""
        cache = self._static()["room"]
        if j not in cache:
            cache[j] = self._room_uncached(j)
        return cache[j]

    def _room_uncached(self, j: int) -> tuple[float, float, bool, bool]:
        """Free lateral room (m) to the right and to the left of obstacle j at its station:
        up to the road edge (less the edge clearance) or to the nearest obstacle that overlaps
        it lengthwise within the car's length (the car cannot weave between those); and whether
        each is bounded by an obstacle (True) or by the edge."""
        g = self.params.geometry
        lat_j, r_j = self._obstacle_frames[j][0], self.obstacles[j].radius_m
        edge = 0.5 * self.road_width_m - g.edge_clearance_m
        right, left = (lat_j - r_j) + edge, edge - (lat_j + r_j)
        right_obs = left_obs = False
        for k, obs in enumerate(self.obstacles):
            if k == j:
                continue
            if abs(self._obstacle_s[k] - self._obstacle_s[j]) > (
                g.vehicle_length_m + r_j + obs.radius_m
            ):
                continue
            lat_k = self._obstacle_frames[k][0]
            if lat_k >= lat_j:
                room = (lat_k - obs.radius_m) - (lat_j + r_j)
                if room < left:
                    left, left_obs = room, True
            else:
                room = (lat_j - r_j) - (lat_k + obs.radius_m)
                if room < right:
                    right, right_obs = room, True
        return right, left, right_obs, left_obs

    def _safety_distance(self, j: int, side: float) -> float:
        """Obstacle j's safety distance on its passing side: D_Sft,O, or less when the passage
        is narrower. The priority law charges every stage closer than D_Sft; a passage where
        the car cannot keep D_Sft charges every way through it, and the optimum then avoids the
        passage itself (it brakes to a stop in front of a 2.25 m gate at 30 km/h). So D_Sft is
        capped at the clearance the passage allows: half the room beyond the car's width
        between two obstacles (the car keeps it from both), the room beyond its width up to the
        road edge (the edge keeps its own clearance and cost), never below 5 cm (cached:
        :meth:`_static`)."""
        cache = self._static()["safety"]
        if (j, side) not in cache:
            cache[j, side] = self._safety_distance_uncached(j, side)
        return cache[j, side]

    def _safety_distance_uncached(self, j: int, side: float) -> float:
        right, left, right_obs, left_obs = self._room(j)
        room, shared = (left, left_obs) if side > 0 else (right, right_obs)
        spare = room - self.params.geometry.vehicle_width_m
        if shared:
            spare *= 0.5
        return float(min(self.params.priority.obstacle_safety_distance_m, max(spare, 0.05)))

    def _passing_side(
        self, j: int, obs: Obstacle, lateral: float, guess: np.ndarray | None = None
    ) -> float:
        """+1 (left) or −1 (right): the side the last plan passes on, else the remembered one,
        else the side the car is on (:meth:`_default_side`); but never a side without
        room for the car's width (:meth:`_room`) while the other side has it. (The README's
        former bug: the side read from the last plan could flip to the edge side of an obstacle
        with no room.)"""
        right, left, _, _ = self._room(j)
        width = self.params.geometry.vehicle_width_m
        fits = {1.0: left > width, -1.0: right > width}
        car_lat, near = self._car_lateral(j, guess)
        if self._last_plan is not None and near:
            st = self._last_plan.states
            d = np.hypot(st[:, 0] - obs.x_m, st[:, 1] - obs.y_m)
            i = int(np.argmin(d))
            # the car's lateral offset at its closest approach, on the obstacle's normal
            _, px, py, nx_, ny_ = self._obstacle_frames[j]
            lat_car = (st[i, 0] - px) * nx_ + (st[i, 1] - py) * ny_
            # only a plan that gets past the obstacle's rim says which side it chose: one that
            # runs into the obstacle (braking, the first QPs of a swerve) passes a few cm to
            # either side by chance, and reading a side from it flipped the side at random
            if abs(lat_car - lateral) > obs.radius_m and d[i] < 3.0 * (obs.radius_m + 2.0):
                plan_side = 1.0 if lat_car > lateral else -1.0
                if fits[plan_side] or not fits[-plan_side]:
                    self._sides[j] = plan_side
        if j not in self._sides:
            default = self._default_side(lateral, car_lat)
            if not near:  # provisional: decided again next step, until the car is near
                return self._checked_side(default, fits, left, right)
            self._sides[j] = default
        side = self._sides[j] = self._checked_side(self._sides[j], fits, left, right)
        return side

    @staticmethod
    def _checked_side(side: float, fits: dict, left: float, right: float) -> float:
        """``side`` unless only the other side has room; the roomier side when neither has."""
        if not fits[side] and fits[-side]:
            return -side
        if not fits[side] and not fits[-side]:
            return 1.0 if left >= right else -1.0
        return side

    def _car_lateral(self, j: int, guess: np.ndarray | None) -> tuple[float | None, bool]:
        """The car's lateral offset (m) on obstacle j's reference normal, carried on for up to
        1 s at its lateral speed towards the obstacle (None without a state), and whether the
        obstacle is within half the horizon's reach (then its side is decided for good, and a
        plan's side is read; before, the side is provisional: a plan's tail, drifting back to
        the reference, passes a far obstacle on whichever side the reference does)."""
        if guess is None:
            return None, True
        _, px, py, nx_, ny_ = self._obstacle_frames[j]
        x = guess[0]
        lat = float((x[0] - px) * nx_ + (x[1] - py) * ny_)
        ahead = self._obstacle_s[j] - self.obstacles[j].radius_m - float(x[6])
        # where the car is heading: its lateral speed on the normal over the time to the
        # obstacle, at most 1 s (a swerve in progress carries on)
        vel_n = x[3] * (math.cos(x[2]) * nx_ + math.sin(x[2]) * ny_) + x[4] * (
            -math.sin(x[2]) * nx_ + math.cos(x[2]) * ny_
        )
        t = min(max(ahead, 0.0) / max(abs(float(x[3])), 1.0), 1.0)
        return lat + float(vel_n) * t, bool(ahead < 0.5 * self._reach(x))

    def _reach(self, x0: np.ndarray) -> float:
        """How far ahead of the CoG the footprint can get within the horizon (m): the faster of
        the measured and the desired speed, +20 %, over N·T_s, plus the car's front."""
        v = max(abs(float(x0[3])), self.target_speed_mps)
        return 1.2 * v * self.horizon * self.ts_s + self.params.geometry.vehicle_front_of_cog_m

    def _default_side(self, lateral: float, car_lateral: float | None = None) -> float:
        """The side the car is on (its lateral offset ``car_lateral`` beyond the obstacle's by
        more than the symmetry bias); else away from an obstacle off the reference by more than
        the bias; else left.

        The car's side, not always "away from the reference", and read from the car rather
        than from the guess: on a wide road, after a swerve to the left of one obstacle, a
        second obstacle ahead in the left lane is passed on its left if there is room, instead
        of crossing back in front of it; the guess is no judge, its tail drifts back to the
        reference and the swerve of the provisional side shapes it. The side stays provisional
        (recomputed every step) until the obstacle is within half the horizon's reach."""
        bias = self.params.geometry.symmetry_bias_m
        if car_lateral is not None and abs(car_lateral - lateral) > bias:
            return 1.0 if car_lateral > lateral else -1.0
        return -math.copysign(1.0, lateral) if abs(lateral) > bias else 1.0

    def _select_obstacles(
        self, w_guess: np.ndarray, x0: np.ndarray, states: np.ndarray | None = None
    ) -> list[int]:
        """The obstacles that fill the N_OBS_MAX slots: those the predicted path can reach.

        An obstacle is a candidate unless it lies wholly behind the car's rear or beyond the
        farthest the footprint can get within the horizon (the faster of the measured and the
        desired speed, +20 %, over N·T_s, plus the car's front). Candidates are ranked by how
        near the guess (the shifted last plan) comes to them, not by their distance to the car:
        a post the path brushes outranks a nearer one it never approaches. With more reachable
        obstacles than slots the rest are ignored for this step (reported by ``order``)."""
        if not self.obstacles:
            return []
        g = self.params.geometry
        if states is None:
            states, _, _ = self._unpack(w_guess)
        theta = float(x0[6])
        # ... and the terminal look-ahead's T_L at the desired speed beyond it (mpcc.ocp)
        reach = self._reach(x0) + self.target_speed_mps * self.params.priority.lookahead_time_s
        rear = g.vehicle_length_m - g.vehicle_front_of_cog_m
        ranked = []
        for j, obs in enumerate(self.obstacles):
            s_o = self._obstacle_s[j]
            if s_o + obs.radius_m < theta - rear or s_o - obs.radius_m > theta + reach:
                continue
            d = np.hypot(states[:, 0] - obs.x_m, states[:, 1] - obs.y_m) - obs.radius_m
            ranked.append((float(d.min()), j))
        ranked.sort()
        return [j for _, j in ranked[: ocp.N_OBS_MAX]]

    def _first_ahead(self, order: list[int], theta_end: float) -> set[int]:
        """The obstacles the terminal look-ahead prices (mpcc.ocp.lookahead_residuals): the
        nearest one whose station lies ahead of the guess's end ``theta_end``, and those that
        overlap it lengthwise within the car's length (a wall of several)."""
        ahead = [j for j in order if self._obstacle_s[j] > theta_end]
        if not ahead:
            return set()
        s0 = min(self._obstacle_s[j] for j in ahead)
        span = self.params.geometry.vehicle_length_m
        return {j for j in ahead if self._obstacle_s[j] <= s0 + span}

    def _stage_parameters(
        self, w_guess: np.ndarray, x0: np.ndarray, states: np.ndarray | None = None
    ) -> tuple[np.ndarray, list]:
        """The stage parameters p ((N+1) * NP_STAGE) and the obstacle of each slot, from the
        guess ``w_guess`` (its states SI ``states`` when the caller has them)."""
        n = self.horizon
        if states is None:
            states, _, _ = self._unpack(w_guess)
        theta_bar = states[:, 6]
        p = self._static()["p"].copy()  # what is the same every step
        self.reference.expansion(theta_bar, out=p[:, : ocp.NP_REF])
        p[:, ocp.P_REACH] = float(x0[6]) + self.target_speed_mps * n * self.ts_s
        order = self._select_obstacles(w_guess, x0, states)
        first = self._first_ahead(order, float(states[-1, 6]))
        self._step_sides = {}  # this step's sides, provisional ones included (the swerve guess)
        bias = self.params.geometry.symmetry_bias_m
        width = self.params.geometry.vehicle_width_m
        for slot, j in enumerate(order):
            obs = self.obstacles[j]
            lateral, _, _, nx_, ny_ = self._obstacle_frames[j]  # nx, ny: the left normal
            side = self._step_sides[j] = self._passing_side(j, obs, lateral, states)
            right, left, _, _ = self._room(j)  # blocked: no side fits the car (mpcc.ocp)
            base = ocp.P_OBS0 + ocp.NP_OBS * slot
            p[:, base : base + ocp.NP_OBS] = (
                obs.x_m - side * bias * nx_,
                obs.y_m - side * bias * ny_,
                obs.radius_m + bias,
                1.0,
                self._safety_distance(j, side),
                self._obstacle_s[j],
                float(max(right, left) <= width),
                float(j in first),
            )
        return p.ravel(), order

    # ------------------------------------------------------------------ step
    def problem_data(self, state: VehicleState) -> StepProblem:
        """The problem ``step(state)`` solves next: θ re-projected, the shifted and swerved
        guess, the stage parameters and the bounds (x_0 fixed to the measurement). It changes
        no state but the remembered passing sides, which the same last plan sets alike."""
        return self._problem_at(self._measured(state))

    def _measured(self, state: VehicleState, theta_pred: float | None = None) -> np.ndarray:
        """The measured state vector with θ re-projected onto the reference (from the
        predicted θ by Newton alone when given and it converges: RTI's feedback phase)."""
        x0 = state.as_array(0.0)  # validates
        near = None
        if theta_pred is not None:
            near = self.reference.refine(state.x_m, state.y_m, theta_pred)
        if near is not None:
            x0[6] = near
        elif self._theta is None:
            x0[6] = self.reference.project(state.x_m, state.y_m)
        else:
            x0[6] = self.reference.project(state.x_m, state.y_m, s_guess=self._theta, window_m=10.0)
        return x0

    def _problem_at(
        self, x0: np.ndarray, bounds: bool = True, unpacked_w: tuple | None = None
    ) -> StepProblem:
        """The step's problem from x_0 (measured, or predicted in RTI's preparation, which
        needs no bounds: ``bounds=False`` leaves them None). ``unpacked_w``: the last plan
        ``self._unpack(self._w)`` when the caller has it."""
        swerve = self.mode != "converged" or self._w is None
        w_guess = self._initial_guess(x0, unpacked_w)
        guess = self._unpack(w_guess)
        p, order = self._stage_parameters(w_guess, x0, guess[0])
        if swerve:
            w_guess = self._swerve_guess(w_guess, guess)
        if not bounds:
            return StepProblem(x0, w_guess, p, order, None, None, None, None)
        lbw, ubw = self._lbw0.copy(), self._ubw0.copy()
        lbw[: ocp.NX] = ubw[: ocp.NX] = x0 / ocp.X_SCALE
        lbg, ubg = self._reachable_bounds(x0)
        return StepProblem(x0, w_guess, p, order, lbw, ubw, lbg, ubg)

    def _compensate(
        self, state: VehicleState, now_s: float | None
    ) -> tuple[VehicleState, Compensation]:
        """``state`` predicted from its time stamp to ``now_s`` (:mod:`mpcc.delay`), or as it is
        (switched off, no time stamps, age 0, or an age rejected: logged once per reason)."""
        if now_s is None or state.time_s is None:
            return state, Compensation(math.nan, 0.0, "no_timestamp")
        age = float(now_s) - float(state.time_s)
        if not self.delay_compensation:
            return state, Compensation(age, 0.0, "off")
        status = self._delay.check_age(age)
        if status != "applied":
            if status != "zero_age":
                self._warn_delay(status)
            return state, Compensation(age, 0.0, status)
        x = self._delay.predict(state.as_array(0.0), float(state.time_s), float(now_s))
        if not np.isfinite(x).all():
            status = "rejected: the forward prediction is not finite"
            self._warn_delay(status)
            return state, Compensation(age, 0.0, status)
        predicted = dataclasses.replace(
            state,
            x_m=float(x[0]), y_m=float(x[1]), yaw_rad=float(x[2]),
            vx_mps=float(x[3]), vy_mps=float(x[4]), yaw_rate_radps=float(x[5]),
            steer_rad=float(x[7]), time_s=float(now_s),
        )  # fmt: skip
        return predicted, Compensation(age, age, "applied")

    def _warn_delay(self, status: str) -> None:
        key = re.sub(r"-?\d+(\.\d*)?(e[-+]?\d+)?", "#", status)  # once per kind of reason
        if key not in self._delay_warned:
            self._delay_warned.add(key)
            log.warning("mpcc delay compensation: %s; planning from the measurement", status)

    def step(self, state: VehicleState, now_s: float | None = None) -> Plan:
        """Solve the MPCC from ``state`` and return the plan (never raises on solver failure).

        ``now_s``: the start of the interval the command is for, on the clock of
        ``state.time_s`` (s). With both, the state is predicted forward over its age first
        (:mod:`mpcc.delay`) and the command sent is remembered for the next steps' predictions.
        """
        if not isinstance(state, VehicleState):
            raise ValueError(f"state must be a mpcc.VehicleState, got {type(state).__name__}")
        if now_s is not None:
            now_s = validate.real("now_s", now_s, finite=False)
        t0 = time.perf_counter()
        forces_before = np.asarray(state.wheel_forces_N, dtype=float)
        state, compensation = self._compensate(state, now_s)
        delay_s = time.perf_counter() - t0
        prepared, self._prepared = self._prepared, None
        if prepared is None:
            prob = self.problem_data(state)
        else:
            prob = self._feedback_problem(state, prepared[1])
        x0, w_guess, p, order = prob.x0, prob.w_guess, prob.p, prob.order
        lbw, ubw, lbg, ubg = prob.lbw, prob.ubw, prob.lbg, prob.ubg
        theta = float(x0[6])
        first = self._w is None
        try:
            if prepared is not None:  # rti's feedback phase on the prepared QP
                res = self._solver.feedback(prepared[0], lbw, ubw, lbg, ubg)
            elif self.mode == "rti":
                sp = self.params.solver
                iters = sp.rti_first_step_iterations if first else sp.rti_iterations
                tol = sp.rti_first_step_tolerance if first else 0.0
                res = self._solver.solve(w_guess, p, lbw, ubw, lbg, ubg, iters, tol)
            else:
                res = self._solver.solve(w_guess, p, lbw, ubw, lbg, ubg, self._lam_g)
        except RuntimeError as exc:  # a CasADi evaluation error (NaN in a function, ...)
            log.warning("mpcc solve raised %s", exc)
            res = solvers.SolveResult(w_guess, None, False, f"error: {exc}"[:200], 0, "?")
        ok = res.success and self._plausible(res.w)
        if ok:
            self._failures = 0
            self._w, self._lam_g = res.w, res.lam_g
            fallback = None
        else:
            self._failures += 1
            K = self.params.solver.max_consecutive_failures
            if self._last_plan is not None and self._failures < K:
                fallback = "shifted_previous_plan"
                w_fb = w_guess
            else:
                fallback = "safe_stop"
                w_fb = self._safe_stop(x0)
            log.warning("mpcc step failed (%s): fallback %s", res.status, fallback)
            self._w, self._lam_g = w_fb, None
        unpacked = self._unpack(self._w)
        states, inputs, slacks = unpacked
        self._theta = theta
        lag = self.params.limits.steer_lag_s
        steer = steer_command(states[:, 7], self.ts_s, lag, self._plan_times_s)
        forces = states[1, 8:12].copy()
        feedback_s = time.perf_counter() - t0  # the command is known
        t1 = time.perf_counter()
        stats = self._stats(p, order, res, fallback, ok, slacks)
        stats.timing_s["report"] = time.perf_counter() - t1
        stats.feedback_time_s = feedback_s
        stats.measurement_age_s = compensation.age_s
        stats.delay_compensated_s = compensation.predicted_s
        stats.delay_compensation = compensation.status
        if compensation.predicted_s > 0.0:  # part of the feedback phase (the latency)
            stats.timing_s["delay_compensation"] = delay_s
        if now_s is not None and math.isfinite(now_s):
            self._delay.record(now_s, steer, forces, forces_before)
        plan = Plan(
            steer_rad=steer,
            wheel_forces_N=forces,
            states=states,
            inputs=inputs,
            time_s=self._plan_times_s.copy(),
            stats=stats,
            slacks=slacks,
        )
        self._last_plan = plan
        if self.mode == "rti" and self.params.solver.rti_iterations == 1:
            self._prepare(stats.timing_s, unpacked)
        stats.solve_time_s = time.perf_counter() - t0
        return plan

    def _prepare(self, timing_s: dict[str, float], unpacked: tuple) -> None:
        """RTI's preparation phase for the next step, run once the command is known: the
        shifted plan from the predicted x_1 (its guess, stage parameters and QP data); the
        next ``step`` only embeds the measurement and solves the QP (Diehl's RTI).
        ``unpacked``: ``self._unpack(self._w)`` (the plan's arrays; read only)."""
        t0 = time.perf_counter()
        x_pred = unpacked[0][1].copy()
        prob = self._problem_at(x_pred, bounds=False, unpacked_w=unpacked)
        t1 = time.perf_counter()
        self._prepared = (self._solver.prepare(prob.w_guess, prob.p), prob)
        timing_s["guess"] = t1 - t0
        timing_s["qp_data"] = timing_s.get("qp_data", 0.0) + self._prepared[0][-1]

    def _feedback_problem(self, state: VehicleState, prob: StepProblem) -> StepProblem:
        """The prepared problem with the measured x_0: its bounds (and the notv bands)."""
        x0 = self._measured(state, float(prob.x0[6]))
        x0_scaled = x0 / ocp.X_SCALE
        lbw, ubw = self._lbw0.copy(), self._ubw0.copy()
        lbw[: ocp.NX] = ubw[: ocp.NX] = x0_scaled
        lbg, ubg = self._reachable_bounds(x0)
        w_guess = prob.w_guess.copy()  # the fallback plan starts at the measurement
        w_guess[: ocp.NX] = x0_scaled
        return StepProblem(x0, w_guess, prob.p, prob.order, lbw, ubw, lbg, ubg)

    def _plausible(self, w: np.ndarray) -> bool:
        """Finite, |v_y| < 30 m/s and |r| < 5 rad/s at every stage (read from w in place)."""
        if not np.isfinite(w).all():
            return False
        vy_r = np.abs(w[self._plausible_index] * self._plausible_scale)
        return bool((vy_r < self._plausible_bound).all())

    def _safe_stop(self, x0: np.ndarray) -> np.ndarray:
        """Straight-line stop: steering to zero and equal braking per axle, rate-limited."""
        lim, veh = self.params.limits, self.params.vehicle
        ts, n = self.ts_s, self.horizon
        front, rear = veh.static_axle_loads_N
        cap = 0.5 * lim.friction_safety_factor * self.params.tyre.friction
        target = -np.minimum(lim.wheel_force_max_N, cap * np.array([front, front, rear, rear]) / 2)
        rate_d = lim.steer_rate_max_rad_per_s
        rate_f = lim.wheel_force_rate_max_N_per_s
        x = x0.copy()
        states, inputs = [x0], []
        for _ in range(n):
            tgt = target if x[3] > 1.0 else np.zeros(4)
            u = np.zeros(ocp.NU_CTRL)
            u[0] = np.clip(-x[7] / ts, -rate_d, rate_d)
            u[1:] = np.clip((tgt - x[8:12]) / ts, -rate_f, rate_f)
            x = np.asarray(self._problem.step_fn(x, u)).ravel()
            states.append(x)
            inputs.append(u)
        return self._pack(np.array(states), np.array(inputs))

    def _stats(self, p, order, res, fallback, ok, slacks: np.ndarray) -> SolveStats:
        """The step's stats (``slacks``: the plan's (N, 3) at states[0..N-1], SI)."""
        ev = self._evaluate_call
        ev(self._w, p)
        res_m, f = ev.dense(0), float(ev.res[2][0])
        # each term's rows of the squared residuals, a contiguous block of the row-major matrix
        # (summed as sq[rows].sum() would: the same pairwise summation of the same sequence)
        sq = (res_m * res_m).ravel()
        ncol = res_m.shape[1]
        terms = {
            name: float(np.add.reduce(sq[sl.start * ncol : sl.stop * ncol]))
            for name, sl in ocp.RES_TERMS.items()
        }
        cfg = self.params.cost
        s_scaled = slacks / ocp.U_SCALE[ocp.NU_CTRL :]
        terms["slack"] = float(
            cfg.slack_quadratic_weight * np.sum(s_scaled**2)
            + cfg.slack_linear_weight * np.sum(s_scaled)
        )
        terms["total"] = float(f)
        pr = self.params.priority
        roots = PriorityRoots(
            ev.dense(1), tuple(order), len(self.obstacles),
            pr.obstacle_peak_weight, pr.edge_peak_weight,
        )  # fmt: skip
        smax = slacks[1:].max(axis=0)  # states[0] is the measurement: its slack is given
        slack_max = {"friction_N": float(smax[0]), "tv_N": float(smax[1]), "edge_m": float(smax[2])}
        used = bool(smax[0] > 1.0 or smax[1] > 1.0 or smax[2] > 1e-3)
        return SolveStats(
            solve_time_s=0.0,
            iterations=res.iterations,
            status=res.status,
            success=ok,
            fallback=fallback,
            consecutive_failures=self._failures,
            cost_terms=terms,
            slack_max=slack_max,
            slack_used=used,
            param_hash=self.param_hash,
            timing_s=dict(res.timing_s),
            solver_info=dict(res.info),
            priority_source=roots,
        )
