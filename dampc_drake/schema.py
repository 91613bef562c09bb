"""One schema for every input document: scenarios, plant mismatch, campaign specs (pydantic v2).

Choice: pydantic v2 rather than Drake's ``yaml_load_typed``. Both check field names and types,
but pydantic also gives strict scalar types (a string is never a bool, a bool is never a number),
``allow_inf_nan=False``, range constraints on each field, discriminated unions on the profile
``type`` and a structured error (location, kind, input) from which one line is built; and it does
not pull Drake into input checking. The models here only *validate plain data*; the runtime
objects stay the frozen dataclasses of ``scenario.py``, ``mismatch.py`` and
``core/profiles/``, whose ``__post_init__`` sends their own plain form (``to_dict()``) through
these models. So a file, ``Scenario.from_dict`` and a direct ``Scenario(...)`` / ``replace`` obey
the same rules, and the numeric core keeps no pydantic dependency.

Every model is frozen, ``extra="forbid"`` and strict. ``validate(model, data, owner)`` returns
the model or raises ``ValueError`` with one line ``owner.field: what is wrong (got value)``, the
value cut to ``MAX_VALUE_CHARS`` characters.

Physical sanity limits are the module constants below, each with its reason: each bounds a
run's cost (so nothing valid runs for ever) or rejects an input no quadrotor experiment can mean.
The paper's scenarios (Sec. V) use at most 20 s, 1 kHz plant steps, a 20-knot 1 s horizon,
metre-scale positions and disturbances of a few newtons.
"""
from __future__ import annotations

import math
import reprlib
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from .controllers import NAMES as CONTROLLER_NAMES  # the controller registry (controllers.py)

MAX_DURATION_S = 600.0  #: s, simulated time of one run (30x the paper's longest, 20 s)
MIN_PLANT_DT_S = 1e-4  #: s, plant step; 0.1 ms is already 10^4 plant steps per simulated second
MAX_PLANT_DT_S = 1e-2  #: s, above 10 ms the explicit rigid-body step misses the rotor dynamics
MAX_RATE_DT_S = 0.1  #: s, NDOB / MPC period; slower than 10 Hz does not stabilise a quadrotor
MIN_HORIZON_DT_S = 1e-3  #: s, knot spacing (one plant step at 1 kHz)
MAX_HORIZON_DT_S = 1.0  #: s, knot spacing
MAX_HORIZON_STEPS = 200  #: knots: the solve is O(N); 10x the paper's 20
MAX_HORIZON_S = 10.0  #: s, horizon length horizon_dt * horizon_steps
MAX_PLANT_STEPS = 2_000_000  #: duration / plant_dt: about an hour of wall time per controller
MAX_POSITION_M = 1e4  #: m, any position, centre or reference point (10 km; far beyond any room)
MAX_RADIUS_M = 1e3  #: m, obstacle / circle radius
MAX_VEHICLE_RADIUS_M = 10.0  #: m, collision radius of the vehicle itself
MAX_FORCE_N = 1e3  #: N, disturbance force component (500x the 2 kg vehicle's weight / 10)
MAX_TORQUE_NM = 1e2  #: N m, disturbance torque component
MAX_OMEGA = 1e3  #: rad/s, disturbance frequency (below the 1 kHz plant's Nyquist, 3142 rad/s)
MAX_PHASE = 1e3  #: rad
MAX_TIME_S = 1e5  #: s, a profile's time points and durations
MIN_PERIOD_S = 0.1  #: s, circle period: faster than 10 turns a second is no flight
MAX_PIECES = 1000  #: pieces of a piecewise-constant profile
MAX_INTERVALS = 100  #: shaded disturbance intervals
MAX_OBSTACLES = 100  #: obstacles (the MPC has one constraint row per obstacle and knot)
MAX_NAME = 64  #: characters of a name (it becomes a folder name)
MAX_TEXT = 1000  #: characters of a description or label
MAX_GAMMA2 = 1e3  #: NDOB gamma^2 (eq. 45); the paper uses 0.02
MAX_MASS_KG = 100.0  #: kg, plant mass
MAX_INERTIA = 10.0  #: kg m^2, principal moment
MAX_COM_OFFSET_M = 0.5  #: m per axis, beyond this is surely a typo (the arms are 0.16 m)
MAX_ROTOR_POS_M = 5.0  #: m, rotor position component
MAX_KAPPA_M = 1.0  #: m, torque / thrust ratio (nominal 0.016)
MAX_THRUST_GAIN = 10.0  #: -, per-rotor thrust multiplier
MAX_DELAY_S = 1.0  #: s, input delay (a delay line of delay / plant_dt states; 1e6 s broke Drake)
MAX_SAMPLES = 100_000  #: campaign samples (n_samples x controllers tasks)
MAX_SEED = 2**64 - 1  #: campaign seed (numpy SeedSequence entropy)
MAX_SCALE = 100.0  #: campaign disturbance scale factor
MAX_DELAY_CHOICES = 20  #: campaign input-delay choices
MAX_VALUE_CHARS = 80  #: characters of an offending value quoted in an error
MAX_WAYPOINTS = 10_000  #: waypoints of a WaypointReference (inline or CSV)
#: s, least time between two waypoints: the finest MPC knot spacing (MIN_HORIZON_DT_S); closer ones
#: are no manoeuvre any horizon resolves, and at 1e-300 s the spline's slopes overflow to inf
MIN_WAYPOINT_GAP_S = MIN_HORIZON_DT_S
MAX_YAW_RAD = 1e3  #: rad, a yaw angle (about 160 turns; angles are not wrapped)
MAX_WIND_MPS = 100.0  #: m/s, mean wind component and airspeed (hurricane force is 33 m/s)
MIN_AIRSPEED_MPS = 0.1  #: m/s, Dryden airspeed V (the time constants L / V grow without bound as V -> 0)
MAX_GUST_SIGMA_MPS = 50.0  #: m/s, Dryden turbulence intensity
MAX_GUST_LENGTH_M = 1e4  #: m, Dryden length scale (the standard's are at most 533 m)
MIN_GUST_LENGTH_M = 0.1  #: m, Dryden length scale: time constants L / V >= 1 ms (the gust grid is 5 ms)
MAX_DRAG = 100.0  #: N s/m, linear drag coefficient (a 2 kg quadrotor's is about 0.3)
MAX_PROFILE_SEED = 2**63 - 1  #: seed of a seeded profile (numpy SeedSequence entropy)
MAX_SUM_TERMS = 20  #: profiles in a sum

STRICT = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)


def _length(n: int):
    def check(v):
        if not isinstance(v, list) or len(v) != n:
            raise ValueError(f"must be {n} numbers")
        return v
    return BeforeValidator(check)


def _num(lo: float, hi: float, gt: bool = False):
    return Annotated[float, Field(gt=lo) if gt else Field(ge=lo), Field(le=hi)]


def _vec(n: int, bound: float):
    return Annotated[list[_num(-bound, bound)], _length(n)]


Position = _vec(3, MAX_POSITION_M)
Wrench = Annotated[list[float], _length(6)]  # components bounded per axis in _check_wrench
TimeS = _num(0.0, MAX_TIME_S)
Name = Annotated[str, Field(min_length=1, max_length=MAX_NAME, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")]
Text = Annotated[str, Field(max_length=MAX_TEXT)]


def _finite_number(v) -> bool:
    """A finite int or float, not a bool (an int of any size is finite: no float conversion, which
    overflows beyond 1e308)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    return isinstance(v, int) or math.isfinite(v)


def _check_wrench(name: str, w: list) -> None:
    for k, v in enumerate(w):
        bound = MAX_FORCE_N if k < 3 else MAX_TORQUE_NM
        if abs(v) > bound:
            unit = "N" if k < 3 else "N m"
            raise ValueError(f"{name}[{k}] must be within +-{bound:g} {unit}, got {v!r}")


def _increasing(times: list) -> None:
    if any(b <= a for a, b in zip(times, times[1:])):
        raise ValueError(f"times must be strictly increasing, got {times!r}")


def _rows_per_time(name: str, times: list, rows: list) -> None:
    """A piecewise-constant profile: increasing times and one row of ``name`` per time."""
    _increasing(times)
    if len(rows) != len(times):
        raise ValueError(f"{name} must have one row per time ({len(times)}), got {len(rows)}")


# ----------------------------------------------------------------------------------- profiles
class PiecewiseConstantReferenceDoc(BaseModel):
    model_config = STRICT
    type: Literal["PiecewiseConstantReference"]
    times: Annotated[list[TimeS], Field(min_length=1, max_length=MAX_PIECES)]
    positions: Annotated[list[Position], Field(min_length=1, max_length=MAX_PIECES)]

    @model_validator(mode="after")
    def _shape(self):
        _rows_per_time("positions", self.times, self.positions)
        return self


class CircleReferenceDoc(BaseModel):
    model_config = STRICT
    type: Literal["CircleReference"]
    center: _vec(2, MAX_POSITION_M)
    radius: _num(0.0, MAX_RADIUS_M, gt=True)
    period: _num(MIN_PERIOD_S, MAX_TIME_S)
    z: _num(-MAX_POSITION_M, MAX_POSITION_M)
    ccw: bool


class LinearReferenceDoc(BaseModel):
    model_config = STRICT
    type: Literal["LinearReference"]
    p0: Position
    p1: Position
    duration: _num(0.0, MAX_TIME_S, gt=True)


class PiecewiseConstantWrenchDoc(BaseModel):
    model_config = STRICT
    type: Literal["PiecewiseConstantWrench"]
    times: Annotated[list[TimeS], Field(min_length=1, max_length=MAX_PIECES)]
    wrenches: Annotated[list[Wrench], Field(min_length=1, max_length=MAX_PIECES)]

    @model_validator(mode="after")
    def _shape(self):
        _rows_per_time("wrenches", self.times, self.wrenches)
        for i, w in enumerate(self.wrenches):
            _check_wrench(f"wrenches[{i}]", w)
        return self


class SinusoidalWrenchDoc(BaseModel):
    model_config = STRICT
    type: Literal["SinusoidalWrench"]
    offset: Wrench
    amplitude: Wrench
    omega: Annotated[list[_num(0.0, MAX_OMEGA)], _length(6)]
    phase: _vec(6, MAX_PHASE)

    @model_validator(mode="after")
    def _bounds(self):
        _check_wrench("offset", self.offset)
        _check_wrench("amplitude", self.amplitude)
        return self


class WaypointReferenceDoc(BaseModel):
    """Time-stamped waypoints (``core.profiles.WaypointReference``). In a file, ``file: path.csv``
    (columns t,x,y,z[,yaw]) may stand for ``times``/``positions``/``yaw``; ``scenario.py`` reads it
    (``read_waypoint_csv``) before this model sees the data."""

    model_config = STRICT
    type: Literal["WaypointReference"]
    times: Annotated[list[TimeS], Field(min_length=2, max_length=MAX_WAYPOINTS)]
    positions: Annotated[list[Position], Field(min_length=2, max_length=MAX_WAYPOINTS)]
    yaw: Any = None  # None | one angle | one angle per waypoint [rad]; checked in _shape

    @model_validator(mode="after")
    def _shape(self):
        _rows_per_time("positions", self.times, self.positions)
        for k, (a, b) in enumerate(zip(self.times, self.times[1:])):
            if b - a < MIN_WAYPOINT_GAP_S * (1.0 - 1e-9):  # a 1 ms grid written in decimals passes
                raise ValueError(f"times must be at least {MIN_WAYPOINT_GAP_S:g} s apart, got {b - a:.3g} s between "
                                 f"times[{k}] = {a!r} and times[{k + 1}] = {b!r}")
        y, n = self.yaw, len(self.times)
        if y is not None:
            angles = y if isinstance(y, list) else [y]
            ok = all(_finite_number(a) and abs(a) <= MAX_YAW_RAD for a in angles)
            if not ok or (isinstance(y, list) and len(y) != n):
                raise ValueError(f"yaw must be one angle or one angle per waypoint ({n}), finite numbers within "
                                 f"+-{MAX_YAW_RAD:g} rad, got {short_repr(y)}")
        return self


class DrydenGustDoc(BaseModel):
    """Mean wind plus Dryden turbulence as a force (``core.profiles.DrydenGust``); every field required."""

    model_config = STRICT
    type: Literal["DrydenGust"]
    mean_wind: _vec(3, MAX_WIND_MPS)
    intensity: Annotated[list[_num(0.0, MAX_GUST_SIGMA_MPS)], _length(3)]
    length_scale: Annotated[list[_num(MIN_GUST_LENGTH_M, MAX_GUST_LENGTH_M)], _length(3)]
    airspeed: _num(MIN_AIRSPEED_MPS, MAX_WIND_MPS)
    drag: Annotated[list[_num(0.0, MAX_DRAG)], _length(3)]
    seed: Annotated[int, Field(ge=0, le=MAX_PROFILE_SEED)]

    @model_validator(mode="after")
    def _force(self):
        for k in range(3):  # mean plus six standard deviations of gust, times the drag
            f = self.drag[k] * (abs(self.mean_wind[k]) + 6.0 * max(self.intensity))
            if f > MAX_FORCE_N:
                raise ValueError(f"drag[{k}] * (|mean_wind[{k}]| + 6 max(intensity)) must be <= {MAX_FORCE_N:g} N, "
                                 f"got {f:g}")
        return self


Reference = Annotated[Union[PiecewiseConstantReferenceDoc, CircleReferenceDoc, LinearReferenceDoc,
                            WaypointReferenceDoc], Field(discriminator="type")]
#: a term of a sum of disturbances: any disturbance but a sum
DisturbanceTerm = Annotated[Union[PiecewiseConstantWrenchDoc, SinusoidalWrenchDoc, DrydenGustDoc],
                            Field(discriminator="type")]


class SumWrenchDoc(BaseModel):
    """A sum of disturbance profiles (``core.profiles.SumWrench``); in a file also ``{sum: [...]}``."""

    model_config = STRICT
    type: Literal["SumWrench"]
    sum: Annotated[list[DisturbanceTerm], Field(min_length=1, max_length=MAX_SUM_TERMS)]


def _sum_shorthand(v):
    """``{sum: [...]}`` without a type is a ``SumWrench``."""
    if isinstance(v, dict) and "sum" in v and "type" not in v:
        return {"type": "SumWrench", **v}
    return v


Disturbance = Annotated[Union[PiecewiseConstantWrenchDoc, SinusoidalWrenchDoc, DrydenGustDoc, SumWrenchDoc],
                        Field(discriminator="type"), BeforeValidator(_sum_shorthand)]
REFERENCE_TAGS = ("PiecewiseConstantReference", "CircleReference", "LinearReference", "WaypointReference")
DISTURBANCE_TAGS = ("PiecewiseConstantWrench", "SinusoidalWrench", "DrydenGust", "SumWrench")
PROFILE_TAGS = set(REFERENCE_TAGS) | set(DISTURBANCE_TAGS)


# ----------------------------------------------------------------------------------- scenario
class ObstacleDoc(BaseModel):
    model_config = STRICT
    kind: Literal["sphere", "cylinder"]
    center: Position
    radius: _num(0.0, MAX_RADIUS_M, gt=True)


class IntervalDoc(BaseModel):
    model_config = STRICT
    t0: _num(0.0, MAX_DURATION_S)
    t1: _num(0.0, MAX_DURATION_S)
    label: Text = ""


class MismatchDoc(BaseModel):
    """Plant parameters apart from the nominal model (``mismatch.py``); None = nominal."""

    model_config = STRICT
    mass: _num(0.0, MAX_MASS_KG, gt=True) | None = None
    inertia: Annotated[list[_num(0.0, MAX_INERTIA, gt=True)], _length(3)] | None = None
    com_offset: _vec(3, MAX_COM_OFFSET_M) | None = None
    rotor_positions: Annotated[list[_vec(3, MAX_ROTOR_POS_M)], Field(min_length=4, max_length=4)] | None = None
    kappa: _num(0.0, MAX_KAPPA_M, gt=True) | None = None
    thrust_gain: Annotated[list[_num(0.0, MAX_THRUST_GAIN, gt=True)], _length(4)] | None = None
    input_delay_s: _num(0.0, MAX_DELAY_S) | None = None


def _names(v):
    """``controllers``: a list of names (short form), one name, or the long form's mapping
    {name: settings} (its keys, in order; the settings go to ``controller_settings``)."""
    if isinstance(v, str):
        return [v]
    if isinstance(v, dict):
        return list(v)
    return v


Controllers = Annotated[list[Literal[CONTROLLER_NAMES]], Field(min_length=1, max_length=len(CONTROLLER_NAMES)),
                        BeforeValidator(_names)]


def _names_only(v):
    if isinstance(v, dict):
        raise ValueError("must be a list of controller names such as [vanilla-mpc, da-mpc]; the mapping form "
                         "{name: settings} belongs in the scenario (its controllers field)")
    return _names(v)


#: a campaign's controllers: names only (their settings come with the base scenario)
ControllerNames = Annotated[list[Literal[CONTROLLER_NAMES]], Field(min_length=1, max_length=len(CONTROLLER_NAMES)),
                            BeforeValidator(_names_only)]

MAX_WEIGHT = 1e6  #: MPC cost weight (the paper's largest, the terminal position weight, is 100)
MAX_GAIN = 1e6  #: NDOB gain K component [N s/m or N m s/rad] (the paper's: 3000 / 10)
MAX_ITER = 10_000  #: solver iterations per solve
MAX_RATE = 1e4  #: 1/s or rad/s: NDOB kp, L1 cut-offs and predictor gains


def _weights(n: int):
    return Annotated[list[_num(0.0, MAX_WEIGHT)], _length(n)] | None


class CostWeightsDoc(BaseModel):
    """Fields of ``core.solver.ocp.QuadrotorCostWeights`` replaced on ``core.control.mpc.MPC_WEIGHTS``."""

    model_config = STRICT
    Wp: _weights(3) = None
    Wv: _weights(3) = None
    Ww: _weights(3) = None
    Watt: _weights(3) = None
    Wu: _weights(4) = None
    WpN: _weights(3) = None
    WvN: _weights(3) = None


class MpcConfigDoc(BaseModel):
    """Fields of ``core.control.mpc.MpcSettings`` a scenario may set (None: the default there)."""

    model_config = STRICT
    weights: CostWeightsDoc | None = None
    tol: _num(0.0, 1.0, gt=True) | None = None
    max_iter: Annotated[int, Field(ge=1, le=MAX_ITER)] | None = None
    cold_max_iter: Annotated[int, Field(ge=1, le=MAX_ITER)] | None = None
    mu_floor: _num(0.0, 1.0, gt=True) | None = None
    time_budget_s: _num(0.0, MAX_RATE_DT_S, gt=True) | None = None
    warm_start: Literal["shift", "feedback"] | None = None  # "feedback": closed-loop warm start (opt-in)
    fallback_filter: bool | None = None  # obstacle safety filter on the LQR fallback (opt-in)


class NdobConfigDoc(BaseModel):
    """Fields of ``core.estimation.ndob.NdobParams`` (eq. 18 gains K, kp); gamma^2 is the scenario's ``ndob_gamma2``."""

    model_config = STRICT
    K: Annotated[list[_num(0.0, MAX_GAIN, gt=True)], _length(6)] | None = None
    kp: _num(0.0, MAX_RATE, gt=True) | None = None


class L1ConfigDoc(BaseModel):
    """Fields of ``core.control.l1.L1Params`` (Nyquist and Hurwitz checks there)."""

    model_config = STRICT
    Ts: _num(0.0, MAX_RATE_DT_S, gt=True) | None = None
    As_v: Annotated[list[_num(-MAX_RATE, 0.0)], _length(3)] | None = None
    As_w: Annotated[list[_num(-MAX_RATE, 0.0)], _length(3)] | None = None
    cutoff_thrust: _num(0.0, MAX_RATE, gt=True) | None = None
    cutoff_torque: _num(0.0, MAX_RATE, gt=True) | None = None
    compensate: bool | None = None


class ControllerConfigDoc(BaseModel):
    """One controller's settings in the long form of ``controllers`` (``controllers.ControllerConfig``)."""

    model_config = STRICT
    mpc: MpcConfigDoc | None = None
    ndob: NdobConfigDoc | None = None
    l1: L1ConfigDoc | None = None

    def overrides(self) -> dict:
        """The fields given, as plain data: {"mpc": {...}, "ndob": {...}, "l1": {...}}."""
        return {k: v for k, v in self.model_dump(exclude_none=True).items() if v}


class VehicleDoc(BaseModel):
    """The nominal vehicle (``core.model.params.QuadrotorParams``; None: its default). Cross-field rules
    (positive-definite inertia, u_min < u_max, a regular allocation) are checked there."""

    model_config = STRICT
    mass: _num(0.0, MAX_MASS_KG, gt=True) | None = None
    inertia: Annotated[list, Field(min_length=3, max_length=3)] | None = None  # 3 diagonal entries or 3 rows
    rotor_positions: Annotated[list[_vec(3, MAX_ROTOR_POS_M)], Field(min_length=4, max_length=4)] | None = None
    kappa: _num(0.0, MAX_KAPPA_M, gt=True) | None = None
    yaw_signs: _vec(4, 1.0) | None = None  # each +-1 (checked by QuadrotorParams)
    u_min: _num(0.0, MAX_FORCE_N) | None = None
    u_max: _num(0.0, MAX_FORCE_N, gt=True) | None = None
    gravity: _num(0.0, 100.0) | None = None
    prop_radius: _num(0.0, MAX_ROTOR_POS_M) | None = None

    @model_validator(mode="after")
    def _inertia(self):
        J = self.inertia
        if J is not None:
            flat = [v for row in J for v in (row if isinstance(row, list) else [row])]
            if not all(_finite_number(v) for v in flat) \
                    or len(flat) not in (3, 9):
                raise ValueError(f"inertia must be 3 finite diagonal entries or 3 rows of 3 [kg m^2], got {short_repr(J)}")
            if any(abs(v) > MAX_INERTIA for v in flat):
                raise ValueError(f"inertia entries must be within +-{MAX_INERTIA:g} kg m^2, got {short_repr(J)}")
        return self


def _multiple(name: str, value: float, step: float) -> None:
    ratio = value / step
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ValueError(f"{name} = {value!r} must be a multiple of plant_dt = {step!r}")


class ScenarioDoc(BaseModel):
    """A scenario file (``scenario.py``). Cross-field rules: rates are multiples of ``plant_dt``,
    intervals lie in [0, duration], at most MAX_PLANT_STEPS plant steps."""

    model_config = STRICT
    name: Name
    description: Text
    duration: _num(0.0, MAX_DURATION_S, gt=True)
    p0: Position
    reference: Reference
    disturbance: Disturbance
    obstacles: Annotated[list[ObstacleDoc], Field(max_length=MAX_OBSTACLES)] = []
    controllers: Controllers = list(CONTROLLER_NAMES)
    #: the long form's settings, name -> ControllerConfigDoc (a mapping ``controllers`` fills it)
    controller_settings: dict[Literal[CONTROLLER_NAMES], ControllerConfigDoc] = {}
    vehicle: VehicleDoc = VehicleDoc()
    disturbance_intervals: Annotated[list[IntervalDoc], Field(max_length=MAX_INTERVALS)] = []
    plant_dt: _num(MIN_PLANT_DT_S, MAX_PLANT_DT_S) = 1e-3
    ndob_dt: _num(MIN_PLANT_DT_S, MAX_RATE_DT_S) = 1e-3
    mpc_dt: _num(MIN_PLANT_DT_S, MAX_RATE_DT_S) | None = None
    horizon_dt: _num(MIN_HORIZON_DT_S, MAX_HORIZON_DT_S) = 0.05
    horizon_steps: Annotated[int, Field(ge=1, le=MAX_HORIZON_STEPS)] = 20
    ndob_gamma2: _num(0.0, MAX_GAMMA2, gt=True) = 0.02
    bound_dt: _num(MIN_PLANT_DT_S, MAX_RATE_DT_S) = 5e-3
    vehicle_radius: _num(0.0, MAX_VEHICLE_RADIUS_M) | None = None
    intersample: bool = True
    held_estimate_frame: Literal["body", "world"] = "body"  # DA-MPC's held estimate: eq. 37b (body) or world
    plant: Literal["mujoco", "drake"] = "mujoco"
    plant_mismatch: MismatchDoc | None = None
    realism: dict | None = None  # validated by realism.Realism (its own pydantic model)
    is_fast: bool = False
    robot: dict | str | None = None  # checked by robot_schema.robot_doc

    @model_validator(mode="before")
    @classmethod
    def _long_form(cls, data):
        """``controllers: {name: settings}``: names to ``controllers``, settings to ``controller_settings``."""
        if isinstance(data, dict) and isinstance(data.get("controllers"), dict):
            ctrl = data["controllers"]
            if "controller_settings" in data and data["controller_settings"]:
                raise ValueError("give controller settings either in the mapping form of 'controllers' or in "
                                 "'controller_settings', not both")
            data = {**data, "controller_settings": {k: ({} if v is None else v) for k, v in ctrl.items()}}
        return data

    @model_validator(mode="after")
    def _cross(self):
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"controllers has duplicates: {self.controllers!r}")
        for k in ("ndob_dt", "mpc_dt"):
            if getattr(self, k) is not None:
                _multiple(k, getattr(self, k), self.plant_dt)
        if self.plant_mismatch is not None and self.plant_mismatch.input_delay_s:
            ratio = self.plant_mismatch.input_delay_s / self.plant_dt
            if abs(ratio - round(ratio)) > 1e-6:
                raise ValueError(f"plant_mismatch.input_delay_s = {self.plant_mismatch.input_delay_s!r} must be "
                                 f"a multiple of plant_dt = {self.plant_dt!r}")
        if self.horizon_dt * self.horizon_steps > MAX_HORIZON_S + 1e-9:
            raise ValueError(f"horizon_dt * horizon_steps must be <= {MAX_HORIZON_S:g} s, "
                             f"got {self.horizon_dt * self.horizon_steps:g}")
        if self.duration / self.plant_dt > MAX_PLANT_STEPS:
            raise ValueError(f"duration / plant_dt must be <= {MAX_PLANT_STEPS} plant steps, "
                             f"got {self.duration / self.plant_dt:.3g}")
        for iv in self.disturbance_intervals:
            if not (0.0 <= iv.t0 < iv.t1 <= self.duration + 1e-9):
                raise ValueError(f"disturbance_intervals: need 0 <= t0 < t1 <= duration ({self.duration:g} s), "
                                 f"got t0 = {iv.t0:g}, t1 = {iv.t1:g}")
        return self


# ----------------------------------------------------------------------------------- campaign
Range = Annotated[list[_num(0.0, MAX_SCALE)], _length(2)]


def _ordered(name: str, r: list | None) -> None:
    if r is not None and r[1] < r[0]:
        raise ValueError(f"{name} must have lo <= hi, got {r!r}")


class CampaignDisturbanceDoc(BaseModel):
    model_config = STRICT
    offset_scale: Range | None = None
    amplitude_scale: Range | None = None
    random_direction: bool = False
    omega: Annotated[list[_num(0.0, MAX_OMEGA)], _length(2)] | None = None
    random_phase: bool = False

    @model_validator(mode="after")
    def _lo_hi(self):
        for k in ("offset_scale", "amplitude_scale", "omega"):
            _ordered(k, getattr(self, k))
        return self


class CampaignMismatchDoc(BaseModel):
    model_config = STRICT
    mass_rel: Annotated[float, Field(ge=0.0, lt=1.0)] | None = None
    inertia_rel: Annotated[float, Field(ge=0.0, lt=1.0)] | None = None
    kappa_rel: Annotated[float, Field(ge=0.0, lt=1.0)] | None = None
    thrust_gain: Annotated[list[_num(0.0, MAX_THRUST_GAIN, gt=True)], _length(2)] | None = None
    com_offset_max: _num(0.0, MAX_COM_OFFSET_M) | None = None
    input_delay_s: Annotated[list[_num(0.0, MAX_DELAY_S)], Field(min_length=1, max_length=MAX_DELAY_CHOICES)] | None = None

    @model_validator(mode="after")
    def _lo_hi(self):
        _ordered("thrust_gain", self.thrust_gain)
        return self


MAX_FIELD_OBSTACLES = 30  #: obstacles of a random campaign obstacle field (per kind)


class CampaignObstacleFieldDoc(BaseModel):
    """Random obstacles along the base scenario's straight-line reference (``campaign.py``)."""

    model_config = STRICT
    n_spheres: Annotated[list[Annotated[int, Field(ge=0, le=MAX_FIELD_OBSTACLES)]], _length(2)] = [2, 4]
    n_pillars: Annotated[list[Annotated[int, Field(ge=0, le=MAX_FIELD_OBSTACLES)]], _length(2)] = [0, 2]
    radius: Annotated[list[_num(0.0, MAX_RADIUS_M, gt=True)], _length(2)] = [0.2, 0.5]
    along: Annotated[list[_num(0.0, 1.0)], _length(2)] = [0.2, 0.8]
    lateral: _num(0.0, MAX_RADIUS_M) = 0.3
    start_clearance: _num(0.0, MAX_RADIUS_M) = 0.1

    @model_validator(mode="after")
    def _lo_hi(self):
        for k in ("n_spheres", "n_pillars", "radius", "along"):
            _ordered(k, getattr(self, k))
        if self.n_spheres[1] + self.n_pillars[1] == 0:
            raise ValueError("an obstacle field needs n_spheres or n_pillars above 0")
        return self


class CampaignDoc(BaseModel):
    """A campaign spec (``campaign.py``): exactly one of ``base`` (a built-in name) or ``scenario``."""

    model_config = STRICT
    name: Name | None = None
    base: Name | None = None
    scenario: dict | None = None  # validated as a ScenarioDoc by Scenario.from_dict (owner "scenario")
    n_samples: Annotated[int, Field(ge=1, le=MAX_SAMPLES)]
    seed: Annotated[int, Field(ge=0, le=MAX_SEED)]
    controllers: ControllerNames | None = None
    duration: _num(0.0, MAX_DURATION_S, gt=True) | None = None
    fast: bool = False
    success_rmse_m: _num(0.0, MAX_RADIUS_M, gt=True) = 0.15
    max_solver_failure_frac: _num(0.0, 1.0) = 0.1
    save_logs: bool = False
    disturbance: CampaignDisturbanceDoc | None = None
    mismatch: CampaignMismatchDoc | None = None
    obstacle_field: CampaignObstacleFieldDoc | None = None
    # realistic-loop campaigns: sample i flies noise_levels[i % len] x the sensor noise, with its own
    # sensor seed; the base's realism block (or the --realistic preset when it has none)
    noise_levels: Annotated[list[_num(0.0, 100.0)], Field(min_length=1, max_length=20)] | None = None
    fail_samples: Annotated[list[Annotated[int, Field(ge=0, le=MAX_SAMPLES)]], Field(max_length=MAX_SAMPLES)] = []

    @model_validator(mode="after")
    def _one_base(self):
        if (self.base is None) == (self.scenario is None):
            raise ValueError("give exactly one of 'base' (a built-in scenario name) or 'scenario' (inline)")
        if self.controllers is not None and len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"controllers has duplicates: {self.controllers!r}")
        return self


# ----------------------------------------------------------------------------------- errors
_REPR = reprlib.Repr()
_REPR.maxstring, _REPR.maxother, _REPR.maxlist, _REPR.maxdict, _REPR.maxlevel = 90, 90, 8, 8, 3
_REPR.maxlong = 90


def short_repr(value) -> str:
    """``repr`` of ``value`` cut to MAX_VALUE_CHARS characters (safe on huge or deep values)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 256:
        text = f"<integer of {len(str(abs(value)))} digits>" if value.bit_length() < 20000 else "<huge integer>"
    elif isinstance(value, float) and not math.isfinite(value):
        text = repr(value)
    else:
        text = _REPR.repr(value)
    text = " ".join(text.split())
    return text if len(text) <= MAX_VALUE_CHARS else text[:MAX_VALUE_CHARS - 3] + "..."


_BOUNDS = {"greater_than": ("gt", ">"), "greater_than_equal": ("ge", ">="), "less_than": ("lt", "<"),
           "less_than_equal": ("le", "<=")}
_KINDS = {"float_type": "must be a number", "int_type": "must be an integer", "bool_type": "must be true or false",
          "string_type": "must be a string", "list_type": "must be a list", "dict_type": "must be a mapping",
          "model_type": "must be a mapping", "finite_number": "must be finite", "int_from_float": "must be an integer",
          "model_attributes_type": "must be a mapping", "none_required": "must be empty"}


def _where(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in PROFILE_TAGS or part.startswith("function-") or part in ("list[...]",):
            continue  # discriminated-union tags and validator wrappers are not fields
        else:
            out += f".{part}" if out else str(part)
    return out


def describe(err: dict, owner: str) -> str:
    """One line for one pydantic error dict: ``owner.field: what is wrong (got value)``."""
    kind, loc, ctx = err["type"], tuple(err.get("loc", ())), err.get("ctx") or {}
    where = _where(loc)
    if kind == "missing":
        parent = _where(loc[:-1])
        return f"{owner}{'.' + parent if parent else ''}: missing field {loc[-1]!r}"
    if kind == "extra_forbidden":
        parent = _where(loc[:-1])
        return f"{owner}{'.' + parent if parent else ''}: unknown field {loc[-1]!r}"
    if kind in _BOUNDS:
        key, sym = _BOUNDS[kind]
        bound = ctx.get(key)
        what = f"must be {sym} {bound:g}" if isinstance(bound, (int, float)) else f"must be {sym} {bound}"
    elif kind in _KINDS:
        what = _KINDS[kind]
    elif kind == "literal_error":
        what = f"must be one of {ctx.get('expected', '')}"
    elif kind == "union_tag_not_found":
        tags = sorted(DISTURBANCE_TAGS if "disturbance" in loc else REFERENCE_TAGS)
        if "sum" in loc:
            tags = [t for t in tags if t != "SumWrench"]
        return f"{owner}{'.' + where if where else ''}: missing field 'type' (one of {', '.join(tags)})"
    elif kind == "union_tag_invalid":
        what = f"type must be one of {ctx.get('expected_tags', '')}"
        return f"{owner}.{where}: {what} (got {short_repr(ctx.get('tag'))})"
    elif kind in ("too_short", "too_long"):
        n = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        what = f"must have {'at least' if kind == 'too_short' else 'at most'} {n} items"
    elif kind in ("string_too_long", "string_too_short"):
        n = ctx.get("max_length") if kind == "string_too_long" else ctx.get("min_length")
        what = f"must have {'at most' if kind == 'string_too_long' else 'at least'} {n} characters"
    elif kind == "string_pattern_mismatch":
        what = "must be an identifier [A-Za-z0-9_.-] starting with a letter or digit"
    elif kind == "value_error":
        what = " ".join(str(err.get("msg", "")).removeprefix("Value error, ").split())
        if "got" in what or not loc:  # the message quotes the value, or the input is the whole document
            return f"{owner}{'.' + where if where else ''}: {what}"
    else:
        what = str(err.get("msg", kind)).replace("Input should be", "must be")
    got = "" if "input" not in err else f" (got {short_repr(err['input'])})"
    return f"{owner}{'.' + where if where else ''}: {what}{got}"


def validate(model, data, owner: str):
    """``model.model_validate(data)``, or ValueError with one line describing the first error."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        raise ValueError(describe(errors[0], owner)) from None


def plain(value):
    """Tuples (and numpy scalars / arrays) of Python-built objects as lists / floats, so that the
    strict models accept Python-built data as they accept parsed YAML / JSON."""
    import numpy as np

    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value
