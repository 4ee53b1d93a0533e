"""The controller's parameters: ``mpcc/params.toml`` loaded into typed, immutable objects.

Each TOML section ``[name]`` maps to one frozen dataclass (a *section*), and ``Params`` holds one
attribute per section. Every field is validated when the section is constructed (from the file,
from overrides or directly): its type (``bool`` is not a number), finiteness and the range given in
its metadata. Any problem raises :class:`ParamsError` naming ``section.key``.

How to add a section (e.g. ``[cost]``):

1. write ``@dataclass(frozen=True) class CostParams(Section)`` with typed fields, each
   ``q_contour: float = param(lo=0.0)`` (``lo``/``hi`` bounds, ``lo_open``/``hi_open`` for strict
   ones, ``choices=(...)`` for strings); put cross-field checks in ``check(self)``;
2. add ``cost: CostParams`` to :class:`Params` (the field name is the TOML section name);
3. add ``[cost]`` with every key, each with a comment giving its source, to ``params.toml``.

Field types may be ``float`` (ints are accepted and converted), ``int``, ``bool`` or ``str``.
Fields have no defaults on purpose: the TOML file is the one place a value lives.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import tomllib
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, ClassVar

DEFAULT_PATH = Path(__file__).with_name("params.toml")

_RANGE = "mpcc_range"


class ParamsError(ValueError):
    """A parameter file, override or value is malformed; the message names the key."""


@dataclass(frozen=True)
class Range:
    """Allowed interval of a numeric field; ``None`` means unbounded on that side."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | None = None

    def contains(self, value: float) -> bool:
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            return False
        return not (
            self.hi is not None and (value > self.hi or (self.hi_open and value == self.hi))
        )

    def __str__(self) -> str:
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        return f"{left}{lo}, {hi}{right}"


def param(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A dataclass field with its allowed range (no default: the value comes from the file)."""
    return field(metadata={_RANGE: Range(lo, hi, lo_open, hi_open, choices)})


def positive() -> Any:
    """A field that must be strictly positive."""
    return param(lo=0.0, lo_open=True)


@cache
def _field_types(cls: type) -> dict[str, type]:
    return typing.get_type_hints(cls)


class Section:
    """Base of every parameter section: validates types and ranges on construction."""

    _TYPE_NAMES: ClassVar[dict[type, str]] = {
        float: "a number",
        int: "an integer",
        bool: "true or false",
        str: "a string",
    }

    def __post_init__(self) -> None:
        name = section_name(type(self))
        types = _field_types(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            key = f"{name}.{f.name}"
            value = _coerce(key, value, types[f.name])
            object.__setattr__(self, f.name, value)
            rng: Range | None = f.metadata.get(_RANGE)
            if rng is None:
                continue
            if isinstance(value, str):
                if rng.choices is not None and value not in rng.choices:
                    raise ParamsError(f"{key} = {value!r} is not one of {list(rng.choices)}")
            elif not isinstance(value, bool) and not rng.contains(value):
                raise ParamsError(f"{key} = {value:g} is out of range {rng}")
        self.check()

    def check(self) -> None:
        """Cross-field checks; override in a section and raise ParamsError naming the keys."""


def _coerce(key: str, value: Any, typ: type) -> Any:
    """Check ``value`` against the field type; ints become floats for float fields."""
    ok = not isinstance(value, bool) or typ is bool
    if typ is float:
        ok = ok and isinstance(value, int | float)
    else:
        ok = ok and isinstance(value, typ)
    if not ok:
        expected = Section._TYPE_NAMES.get(typ, typ.__name__)
        raise ParamsError(
            f"{key} = {value!r} has the wrong type ({type(value).__name__}); expected {expected}"
        )
    if typ is float:
        value = float(value)
        if not math.isfinite(value):
            raise ParamsError(f"{key} = {value} is not finite")
    return value


@dataclass(frozen=True)
class VehicleParams(Section):
    """Vehicle body parameters (paper Table I, plus CoG height, roll split, wheel radius).

    The ranges are those of road cars, so a typo (a unit slip, a sign) is refused rather than
    compiled into a controller: 500 kg (a microcar) to 5 t (a laden van); yaw inertia 100 to
    2e4 kg m² (m (L² + W²)/12 of those); axle distances 0.5 to 3 m and tracks 0.8 to 2.5 m
    (wheelbases 1.8 to 4 m); CoG 0 to 1.5 m up; wheel radius 0.15 to 0.6 m (10" to 24" rims
    with tyre); air 0 to 2 kg/m³ (1.2 at sea level); C_d ≤ 2 (a flat plate ~1.2); A_f ≤ 10 m²;
    rolling resistance ≤ 5 kN (C_rr 0.1 at 5 t); gravity on Earth 9.78 to 9.83 m/s².
    The two axle steer coefficients (roll and compliance steer lumped per axle, see
    :mod:`mpcc.model`) are bounded at ±0.02 rad/(m/s²) each.
    """

    mass_kg: float = param(500.0, 5000.0)
    yaw_inertia_kgm2: float = param(100.0, 2.0e4)
    lf_m: float = param(0.5, 3.0)
    lr_m: float = param(0.5, 3.0)
    track_front_m: float = param(0.8, 2.5)
    track_rear_m: float = param(0.8, 2.5)
    cog_height_m: float = param(0.0, 1.5)
    roll_stiffness_front_share: float = param(0.0, 1.0)
    wheel_radius_m: float = param(0.15, 0.6)
    air_density_kgpm3: float = param(0.0, 2.0)
    drag_coefficient: float = param(0.0, 2.0)
    frontal_area_m2: float = param(0.0, 10.0)
    rolling_resistance_N: float = param(0.0, 5000.0)
    gravity_mps2: float = param(9.7, 9.9)
    # suspension (roll + compliance) steer per unit lateral acceleration, rad/(m/s^2): up to
    # 0.02 rad/(m/s^2) = 11 deg/g of understeer per axle, five times a soft saloon's total
    lateral_accel_steer_front_rad_per_mps2: float = param(-0.02, 0.02)
    lateral_accel_steer_rear_rad_per_mps2: float = param(-0.02, 0.02)

    @property
    def wheelbase_m(self) -> float:
        """l_f + l_r."""
        return self.lf_m + self.lr_m

    @property
    def static_axle_loads_N(self) -> tuple[float, float]:
        """(front, rear) axle loads at rest: m g l_r / L, m g l_f / L."""
        w = self.mass_kg * self.gravity_mps2
        return w * self.lr_m / self.wheelbase_m, w * self.lf_m / self.wheelbase_m


@dataclass(frozen=True)
class TyreParams(Section):
    """Extended Fiala tyre (paper Table II, plus ζ and the smoothing constants of mpcc.tyre)."""

    c1: float = positive()
    c2: float = positive()
    c3: float = positive()
    nominal_load_N: float = param(500.0, 2.0e4)  # F_z0 of a car tyre: 0.5 to 20 kN
    friction: float = param(0.0, 3.0, lo_open=True)  # road μ: > 3 is no road (slicks ~1.7)
    saturation_gradient: float = param(0.0, 2.0)
    saturation_hold_start: float = param(1.0, 2.0, hi_open=True)
    saturation_hold_end: float = param(1.0, 2.0, lo_open=True)
    abs_smoothing: float = param(0.0, 0.1, lo_open=True)
    min_vertical_load_N: float = positive()
    lateral_capacity_floor: float = param(0.0, 0.5, lo_open=True)
    min_stiffness_per_peak: float = positive()

    def check(self) -> None:
        if self.saturation_hold_start >= self.saturation_hold_end:
            raise ParamsError(
                f"tyre.saturation_hold_start = {self.saturation_hold_start:g} must be below "
                f"tyre.saturation_hold_end = {self.saturation_hold_end:g}"
            )


@dataclass(frozen=True)
class LimitParams(Section):
    """Actuator and safety limits (paper Table III, S_f, and the TV load-difference factor T_s)."""

    steer_max_deg: float = param(0.0, 90.0, lo_open=True, hi_open=True)
    steer_rate_max_deg_per_s: float = param(0.0, 1000.0, lo_open=True)  # EPS: ~90-700 deg/s
    steer_lag_s: float = param(0.0, 0.5)  # 0.5 s: ten intervals, a lag no EPS loop has
    wheel_force_max_N: float = param(0.0, 2.0e4, lo_open=True)  # 20 kN: μ 3 on a 6.7 kN wheel
    wheel_force_rate_max_N_per_s: float = positive()
    friction_safety_factor: float = param(0.0, 1.0, lo_open=True)
    tv_load_difference_factor: float = param(1.0)

    @property
    def steer_max_rad(self) -> float:
        return math.radians(self.steer_max_deg)

    @property
    def steer_rate_max_rad_per_s(self) -> float:
        return math.radians(self.steer_rate_max_deg_per_s)


@dataclass(frozen=True)
class ModelParams(Section):
    """Low-speed guards and smoothing widths of the double-track model (mpcc.model)."""

    min_wheel_speed_mps: float = positive()
    wheel_speed_smoothing_mps: float = positive()
    speed_smoothing_mps: float = positive()
    rolling_resistance_speed_mps: float = positive()


@dataclass(frozen=True)
class CostParams(Section):
    """MPCC tracking and input weights (paper J_track, J_inp) and the slack penalties.

    Weights multiply squared SI residuals, with forces in kN and force rates in kN/s (the OCP's
    scaling), so every term is O(1) near its typical size.
    """

    contouring_weight: float = param(0.0)
    lag_weight: float = param(0.0)
    velocity_weight: float = param(0.0)
    steer_rate_weight: float = positive()
    force_rate_weight: float = positive()
    force_weight: float = param(0.0)
    slack_quadratic_weight: float = positive()
    slack_linear_weight: float = param(0.0)


@dataclass(frozen=True)
class PriorityParams(Section):
    """Collision-avoidance prioritisation (paper eq. J_obs and the Gaussian law of q_V2O)."""

    obstacle_peak_weight: float = param(0.0)
    obstacle_safety_distance_m: float = positive()
    edge_peak_weight: float = param(0.0)
    edge_safety_distance_m: float = positive()
    cutoff_start_fraction: float = param(0.0, 1.0, hi_open=True)
    # T_L of the terminal look-ahead (mpcc.ocp.lookahead_residuals), s at the desired speed;
    # 0 switches the term off
    lookahead_time_s: float = param(0.0, 10.0)


@dataclass(frozen=True)
class GeometryParams(Section):
    """The controller's picture of the car's footprint: a rectangle, for the distances to the
    obstacles (V2O) and to the road edges (V2E, at its corners); see mpcc.ocp."""

    vehicle_length_m: float = positive()
    vehicle_width_m: float = positive()
    vehicle_front_of_cog_m: float = positive()
    edge_clearance_m: float = param(0.0)
    shape_smoothing_m: float = param(0.0, 0.05, lo_open=True)
    symmetry_bias_m: float = param(0.0)

    def check(self) -> None:
        if self.vehicle_front_of_cog_m >= self.vehicle_length_m:
            raise ParamsError(
                f"geometry.vehicle_front_of_cog_m = {self.vehicle_front_of_cog_m:g} must be less "
                f"than geometry.vehicle_length_m = {self.vehicle_length_m:g} (the CoG lies "
                "inside the footprint)"
            )


@dataclass(frozen=True)
class SolverParams(Section):
    """Horizon, sampling time and the solver settings of the modes (mpcc.solvers, mpcc.sqp)."""

    horizon_steps: int = param(2, 200)
    # 1 ms (no car actuator responds faster: the motors' filter is 6 ms) to 0.2 s (one RK2
    # step per interval is unstable far below that for the lateral tyre modes, rk2_substeps)
    sampling_time_s: float = param(0.001, 0.2)
    rk2_substeps: int = param(1, 16)
    prediction_min_wheel_speed_mps: float = positive()
    rti_first_step_iterations: int = param(1, 50)
    rti_first_step_tolerance: float = param(0.0)
    rti_iterations: int = param(1, 50)
    sqp_max_iterations: int = param(1, 200)
    sqp_max_qp_iterations: int = param(0, 100000)
    sqp_hessian: str = param(choices=("exact-projected", "gauss-newton"))
    sqp_hessian_floor: float = positive()
    sqp_stationarity_tolerance: float = positive()
    sqp_feasibility_tolerance: float = positive()
    sqp_complementarity_tolerance: float = positive()
    sqp_accept_violation: float = positive()
    sqp_step_tolerance: float = param(0.0)
    sqp_armijo_fraction: float = param(0.0, 0.5, lo_open=True, hi_open=True)
    sqp_min_step: float = param(0.0, 1.0, lo_open=True)
    qp_max_iterations: int = param(1, 1000)
    qp_tolerance: float = positive()
    nlp_solver: str = param(choices=("fatrop", "ipopt"))
    fatrop_objective_scale: float = positive()
    fatrop_ipopt_rescue: bool = param()
    fatrop_min_speed_mps: float = param(0.0)
    nlp_max_iterations: int = param(1, 3000)
    nlp_tolerance: float = positive()
    max_consecutive_failures: int = param(1, 1000)
    wall_time_limit_s: float = param(0.0)
    delay_compensation: bool = param()
    # 0.5 ms (the plant's 1 ms timestep, halved) to 50 ms (one interval: no finer than the OCP)
    delay_compensation_step_s: float = param(0.0005, 0.05)
    delay_compensation_max_age_s: float = param(0.0, 5.0, lo_open=True)


@dataclass(frozen=True)
class Params:
    """All controller parameters; one attribute per TOML section (the section registry)."""

    vehicle: VehicleParams
    tyre: TyreParams
    limits: LimitParams
    model: ModelParams
    cost: CostParams
    priority: PriorityParams
    geometry: GeometryParams
    solver: SolverParams

    # convenience shortcuts used throughout the controller
    @property
    def wheelbase_m(self) -> float:
        return self.vehicle.wheelbase_m

    @property
    def steer_max_rad(self) -> float:
        return self.limits.steer_max_rad

    @property
    def steer_rate_max_rad_per_s(self) -> float:
        return self.limits.steer_rate_max_rad_per_s

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain mapping {section: {key: value}}, the TOML file's shape."""
        return {name: dataclasses.asdict(getattr(self, name)) for name in sections()}

    def with_overrides(self, overrides: Mapping[str, Mapping[str, Any]] | None) -> Params:
        """A copy with some values replaced: ``{"tyre": {"friction": 0.8}}``."""
        return _build(_merge(self.to_dict(), overrides or {}), source="overrides")

    def hash(self) -> str:
        """Stable sha256 hex digest of the canonical values (same values -> same hash)."""
        canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()


@cache
def sections() -> dict[str, type]:
    """The section registry, read from the fields of :class:`Params`: name -> dataclass."""
    return dict(_field_types(Params))


@cache
def _section_names() -> dict[type, str]:
    return {cls: name for name, cls in sections().items()}


def section_name(cls: type) -> str:
    """TOML name of a section class (its attribute name in :class:`Params`)."""
    return _section_names().get(cls, cls.__name__)


def _merge(base: dict[str, dict[str, Any]], overrides: Mapping[str, Any]) -> dict:
    if not isinstance(overrides, Mapping):
        raise ParamsError(
            f"overrides must be a mapping of sections, got {type(overrides).__name__}"
        )
    merged = {name: dict(values) for name, values in base.items()}
    for name, values in overrides.items():
        _check_section_name(name)
        if not isinstance(values, Mapping):
            raise ParamsError(
                f"override [{name}] must be a mapping of keys, got {type(values).__name__}"
            )
        for key, value in values.items():
            _check_key(name, key)
            merged[name][key] = value
    return merged


def _check_section_name(name: str) -> None:
    if name not in sections():
        raise ParamsError(
            f"unknown section [{name}]{_suggest(name, sections())}; "
            f"known sections: {', '.join(sections())}"
        )


def _check_key(section: str, key: str) -> None:
    known = [f.name for f in dataclasses.fields(sections()[section])]
    if key not in known:
        raise ParamsError(f"unknown key {section}.{key}{_suggest(key, known)}")


def _suggest(word: str, options: Any) -> str:
    close = difflib.get_close_matches(str(word), list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _build(data: Mapping[str, Any], source: str) -> Params:
    for name in data:
        _check_section_name(name)
    values = {}
    for name, cls in sections().items():
        if name not in data:
            raise ParamsError(f"{source}: missing section [{name}]")
        table = data[name]
        if not isinstance(table, Mapping):
            raise ParamsError(f"{source}: [{name}] must be a table, got {type(table).__name__}")
        for key in table:
            _check_key(name, key)
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in table]
        if missing:
            raise ParamsError(f"{source}: missing key {name}.{missing[0]}")
        values[name] = cls(**table)
    return Params(**values)


def load_params(
    path: str | Path | None = None, overrides: Mapping[str, Mapping[str, Any]] | None = None
) -> Params:
    """Load the parameter file (default ``mpcc/params.toml``) and apply ``overrides``.

    Raises :class:`ParamsError` for a missing or malformed file, unknown sections or keys,
    wrong types, non-finite or out-of-range values; the message names the key.
    """
    path = DEFAULT_PATH if path is None else Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParamsError(f"cannot read parameter file {path}: {exc.strerror or exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamsError(f"{path}: malformed TOML: {exc}") from exc
    params = _build(data, source=str(path))
    return params.with_overrides(overrides) if overrides else params


@cache
def default_params() -> Params:
    """The default parameters (``mpcc/params.toml``), loaded once."""
    return load_params()
