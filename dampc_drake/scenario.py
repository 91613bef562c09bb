"""Scenarios as data: one frozen, validated ``Scenario`` per experiment of the paper (Sec. V).

A scenario holds everything a closed-loop run needs that is not a controller gain: the
initial position, the reference and disturbance profiles (objects of
``dampc_drake.core.profiles``), the obstacles, the controllers compared, the rates and the
NDOB gain gamma^2 of eq. 45. It round-trips through a plain dict (``to_dict`` /
``from_dict``), so a scenario can also be written as YAML or JSON and run with
``dampc run path/to/file.yaml``::

    name: my_line
    description: straight line through two spheres
    duration: 4.0
    p0: [0, 0, 2]
    reference: {type: LinearReference, p0: [0, 0, 2], p1: [5, 0, 2], duration: 10.0}
    disturbance: {type: SinusoidalWrench, offset: [0, 0, 0, 0, 0, 0],
                  amplitude: [0.5, 0.5, -0.5, 0.1, 0.1, 0.1],
                  omega: [0.4488, 0.4488, 0.4488, 0.4488, 0.4488, 0.4488], phase: [0, 0, 0, 0, 0, 0]}
    obstacles: [{kind: sphere, center: [1.5, 0, 1.8], radius: 0.4}]
    controllers: [vanilla-mpc, da-mpc]
    plant_mismatch: {mass: 2.4, thrust_gain: [0.8, 1, 1, 1], input_delay_s: 0.002}

Users' own references and disturbances: ``reference: {type: WaypointReference, file: wp.csv}``
(columns t,x,y,z[,yaw]; relative to the scenario file; read by ``read_waypoint_csv`` and kept as
inline ``times`` / ``positions`` / ``yaw``), ``disturbance: {sum: [{...}, {...}]}`` (a
``SumWrench`` of any other profiles) and ``{type: DrydenGust, ...}`` (``core/profiles/``).

``vehicle`` (optional) is the controllers' nominal vehicle, fields of ``core.model.params.QuadrotorParams``
(``vehicle: {mass: 2.4}``; fields not given keep their defaults there). ``controllers`` is a list of
names (short form) or a mapping of name to settings (long form; ``controllers.ControllerConfig``)::

    controllers:
      vanilla-mpc: {}
      da-mpc: {mpc: {weights: {Wp: [20, 20, 20]}, max_iter: 30}, ndob: {K: [2000, 2000, 2000, 10, 10, 10]}}

the names are stored in ``controllers`` and the settings in ``controller_settings``.
``plant_mismatch`` (optional; see ``dampc_drake.mismatch.PlantMismatch``) sets the reference
plant's parameters apart from the controllers' nominal model. ``vehicle_radius`` (m, optional)
is the vehicle's collision radius (None: the airframe's bounding sphere); ``intersample``
(default true) also constrains the obstacle distance between the MPC knots (false: at the knots
only, as in the paper). Fields not given take the defaults below. Every field's type and range
is checked by ``schema.ScenarioDoc`` (strict types, no inf / nan, physical limits), for a file,
``from_dict`` and direct construction alike; a violation is a ``ValueError`` of one line
``scenario.<field>: what is wrong (got ...)``. Files are read by ``io_yaml.load_document``.
``realism`` (optional; see ``dampc_drake.realism``) adds sensors, a state estimator, rotor
dynamics and compute latency.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import schema
from .controllers import NAMES as CONTROLLERS, ControllerConfig
from .core.solver.ocp import ObstacleConstraint
from .core.model.params import QuadrotorParams
from .schema import validate

PLANTS = ("mujoco", "drake")

#: MPC period with state (obstacle) constraints, 200 Hz, and without, 500 Hz (paper Sec. V-A).
MPC_DT_OBSTACLES = 5e-3
MPC_DT_FREE = 2e-3
#: ``Scenario.fast()``: at most this many simulated seconds, MPC at 100 Hz.
FAST_DURATION = 1.2
FAST_MPC_DT = 1e-2


@dataclass(frozen=True)
class Obstacle(ObstacleConstraint):
    """A scenario's obstacle: a ``core.solver.ocp.ObstacleConstraint`` without margin (one obstacle type:
    geometry and ``signed_distance`` live there), checked by ``schema.ObstacleDoc``. A sphere, or a
    vertical cylinder of infinite height (a pillar; its centre's z is ignored)."""

    def __post_init__(self):
        if self.margin != 0.0:
            raise ValueError(f"obstacle.margin: a scenario obstacle has none; the controllers add the vehicle "
                             f"radius and the eq. 45 tightening (got {self.margin!r})")
        doc = validate(schema.ObstacleDoc, schema.plain(self.to_dict()), "obstacle")
        object.__setattr__(self, "center", tuple(doc.center))
        object.__setattr__(self, "radius", float(doc.radius))
        super().__post_init__()

    def constraint(self, grow: float = 0.0) -> ObstacleConstraint:
        """The constraint the MPC keeps: this obstacle with its radius grown by ``grow`` [m] (the
        vehicle radius); the eq. 45 tightening is added on top as the margin (``core.control.mpc``)."""
        return ObstacleConstraint(self.kind, self.center, self.radius + float(grow))

    def to_dict(self) -> dict:
        center = list(self.center) if isinstance(self.center, (list, tuple, np.ndarray)) else self.center
        return {"kind": self.kind, "center": center, "radius": self.radius}

    @classmethod
    def from_dict(cls, data) -> "Obstacle":
        if isinstance(data, Obstacle):
            return data
        doc = validate(schema.ObstacleDoc, schema.plain(data), "obstacle")
        return cls(kind=doc.kind, center=tuple(doc.center), radius=doc.radius)


# --------------------------------------------------------------------------------------
# Profiles (reference / disturbance) <-> dict. The profile classes are frozen dataclasses
# in dampc_drake.core.profiles; the dict form is {"type": ClassName, <field>: value, ...}.
# --------------------------------------------------------------------------------------
PROFILE_TYPES = {"reference": schema.REFERENCE_TAGS, "disturbance": schema.DISTURBANCE_TAGS}


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def profile_to_dict(profile) -> dict:
    """``{"type": ClassName, **fields}`` of a profile dataclass (arrays as nested lists)."""
    if not dataclasses.is_dataclass(profile):
        raise ValueError(f"profile must be a dataclass from dampc_drake.core.profiles, got {profile!r}")
    out = {"type": type(profile).__name__}
    if out["type"] == "SumWrench":
        return {**out, "sum": [profile_to_dict(p) for p in profile.sum]}
    for f in dataclasses.fields(profile):
        if f.init:
            out[f.name] = _jsonable(getattr(profile, f.name))
    return out


_PROFILE_MODELS = {"reference": schema.Reference, "disturbance": schema.Disturbance}


def profile_from_dict(role: str, data):
    """Build the profile object described by ``data`` (see ``profile_to_dict``).

    Every field is required in a scenario file, even those with a default in the class: a data
    file says what it means (``schema.py`` has the profile models and their limits)."""
    if dataclasses.is_dataclass(data) and not isinstance(data, type):
        return data
    from pydantic import TypeAdapter

    adapter = _adapter(role)
    try:
        doc = adapter.validate_python(schema.plain(data))
    except Exception as exc:  # pydantic.ValidationError
        errors = exc.errors(include_url=False) if hasattr(exc, "errors") else None
        if not errors:
            raise ValueError(f"{role}: {exc}") from None
        err = dict(errors[0])
        err["loc"] = (role,) + tuple(err.get("loc", ()))
        raise ValueError(schema.describe(err, "scenario")) from None
    return _profile_object(doc)


_ADAPTERS = {}


def _adapter(role):
    from pydantic import TypeAdapter

    if role not in _ADAPTERS:
        _ADAPTERS[role] = TypeAdapter(_PROFILE_MODELS[role])
    return _ADAPTERS[role]


def _profile_object(doc):
    from dampc_drake.core import profiles

    fields = doc.model_dump()
    cls = getattr(profiles, fields.pop("type"))
    if cls is profiles.SumWrench:
        return cls(sum=tuple(_profile_object(term) for term in doc.sum))
    try:
        return cls(**fields)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{type(doc).__name__}: {exc}") from None


# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """One experiment: initial state, reference, disturbance, obstacles, controllers, rates."""

    name: str  # identifier, used as the output folder name
    description: str  # one or two sentences, written into summary.md
    duration: float  # s, simulated time
    p0: tuple  # m, initial position (world); the quadrotor starts at rest, level
    reference: object  # position reference profile (core.profiles), value(t) -> (3,) m
    disturbance: object  # world-frame wrench profile (core.profiles), value(t) -> (6,) N, N m
    obstacles: tuple = ()  # Obstacle, ...
    controllers: tuple = CONTROLLERS  # subset of CONTROLLERS, in plotting order (or the long form's mapping)
    controller_settings: dict = None  # name -> ControllerConfig (gains as data; None / missing: the core defaults)
    vehicle: QuadrotorParams = dataclasses.field(default_factory=QuadrotorParams)  # the controllers' nominal vehicle
    disturbance_intervals: tuple = ()  # ((t0 [s], t1 [s], label), ...) shaded in figures; steady state
    plant_dt: float = 1e-3  # s, reference plant (MuJoCo) step
    ndob_dt: float = 1e-3  # s, NDOB period (1000 Hz)
    mpc_dt: float | None = None  # s, MPC period; None -> 5e-3 with obstacles, 2e-3 without
    horizon_dt: float = 0.05  # s, MPC knot spacing
    horizon_steps: int = 20  # knots (T = 1 s)
    ndob_gamma2: float = 0.02  # gamma^2 of the NDOB (eq. 45, Fig. 9b)
    bound_dt: float = 5e-3  # s, Delta t of eq. 45 (r_d_bar = max change of ||d|| over bound_dt)
    vehicle_radius: float | None = None  # m, collision sphere of the vehicle (controllers, metrics, figures); None: the airframe's bounding sphere
    intersample: bool = True  # obstacle constraints on the segments between knots; False: knots only (the paper's setting)
    held_estimate_frame: str = "body"  # DA-MPC holds d_hat over the horizon in this frame: "body" (eq. 37b) | "world"
    plant: str = "mujoco"  # "mujoco" | "drake": the reference plant
    plant_mismatch: object = None  # PlantMismatch (dampc_drake.mismatch) or None: plant = nominal model
    realism: object = None  # Realism (dampc_drake.realism) or None: the paper's ideal loop
    is_fast: bool = False  # True for the shortened test variant made by fast()
    robot: object = None  # None / "quadrotor": the analytic quadrotor; else robot_schema.RobotDoc (generic robot)

    def __post_init__(self):
        """Validate through ``schema.ScenarioDoc`` (the same rules as a file), then store the
        runtime form: profile objects, ``Obstacle`` objects, ``PlantMismatch``, tuples, floats."""
        doc = validate(schema.ScenarioDoc, self._plain_fields(), "scenario")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        for f in ("duration", "plant_dt", "ndob_dt", "horizon_dt", "ndob_gamma2", "bound_dt"):
            set_(f, float(getattr(doc, f)))
        set_("p0", tuple(doc.p0))
        for role in ("reference", "disturbance"):
            if not (dataclasses.is_dataclass(getattr(self, role)) and hasattr(getattr(self, role), "value")):
                set_(role, _profile_object(getattr(doc, role)))
        set_("obstacles", tuple(o if isinstance(o, Obstacle) else Obstacle.from_dict(o) for o in self.obstacles))
        set_("controllers", tuple(doc.controllers))
        set_("controller_settings", {k: ControllerConfig.from_dict(v.overrides())
                                     for k, v in doc.controller_settings.items() if v.overrides()})
        for name, cfg in self.controller_settings.items():
            _check_config(name, cfg)
        if not isinstance(self.vehicle, QuadrotorParams):
            try:
                set_("vehicle", QuadrotorParams(**doc.vehicle.model_dump(exclude_none=True)))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"scenario.vehicle: {exc}") from None
        set_("disturbance_intervals", tuple((iv.t0, iv.t1, iv.label) for iv in doc.disturbance_intervals))
        set_("mpc_dt", float(doc.mpc_dt) if doc.mpc_dt is not None else
             (MPC_DT_OBSTACLES if self.obstacles else MPC_DT_FREE))
        if doc.mpc_dt is None:
            schema._multiple("mpc_dt", self.mpc_dt, self.plant_dt)
        set_("horizon_steps", int(doc.horizon_steps))
        set_("vehicle_radius", None if doc.vehicle_radius is None else float(doc.vehicle_radius))
        set_("held_estimate_frame", str(doc.held_estimate_frame))
        rv = self.resolved_vehicle_radius()
        for i, o in enumerate(self.obstacles):
            if float(o.signed_distance(np.asarray(self.p0))) - rv <= 0.0:
                raise ValueError(
                    f"scenario.vehicle_radius: a vehicle of radius {rv:.3g} m at p0 = {list(self.p0)} overlaps "
                    f"obstacle {i} ({o.kind} at {list(o.center)}, radius {o.radius:g} m): no free space at the start")
        from dampc_drake.robot_schema import RobotDoc, robot_doc

        if not isinstance(self.robot, RobotDoc):
            set_("robot", robot_doc(self.robot))
        if self.plant_mismatch is not None:
            from dampc_drake.mismatch import PlantMismatch

            if not isinstance(self.plant_mismatch, PlantMismatch):
                set_("plant_mismatch", PlantMismatch.from_dict(doc.plant_mismatch.model_dump(exclude_none=True)))
            try:  # the plant's parameter set must be valid on this nominal vehicle (e.g. a singular rotor layout)
                self.plant_mismatch.plant_params(self.vehicle)
            except ValueError as exc:
                raise ValueError(f"scenario.plant_mismatch: {exc}") from None
        if self.realism is not None:
            from dampc_drake.realism import Realism

            rl = self.realism
            if isinstance(rl, dict):
                rl = Realism.from_dict(rl)
            if not isinstance(rl, Realism):
                raise ValueError(f"scenario.realism: must be a mapping of realism fields or null (got {rl!r})")
            rl.latency_steps(self.plant_dt)  # multiple of plant_dt, else ValueError
            set_("realism", rl)

    def _plain_fields(self) -> dict:
        """The fields as plain data (what a file would hold), for validation."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("reference", "disturbance") and dataclasses.is_dataclass(v) and not isinstance(v, type):
                v = profile_to_dict(v)
            elif f.name == "obstacles" and isinstance(v, (list, tuple)):
                v = [o.to_dict() if isinstance(o, Obstacle) else o for o in v]
            elif f.name == "controllers" and isinstance(v, tuple):
                v = list(v)
            elif f.name == "controller_settings":
                v = {} if v is None else {k: ControllerConfig.from_dict(c).to_dict() for k, c in v.items()}
            elif f.name == "vehicle" and isinstance(v, QuadrotorParams):
                v = _vehicle_dict(v)
            elif f.name == "disturbance_intervals" and isinstance(v, (list, tuple)):
                v = [_interval_dict(item) for item in v]
            elif f.name in ("plant_mismatch", "realism") and hasattr(v, "to_dict"):
                v = v.to_dict()
            elif f.name == "robot" and hasattr(v, "model_dump"):
                v = v.model_dump(exclude_none=True)
            out[f.name] = schema.plain(v)
        return out

    # ----------------------------------------------------------------------------------
    def resolved_vehicle_radius(self, params: QuadrotorParams | None = None) -> float:
        """``vehicle_radius``, or when it is None the bounding sphere of ``params`` (None: this
        scenario's nominal ``vehicle``)."""
        if self.vehicle_radius is not None:
            return float(self.vehicle_radius)
        return float((self.vehicle if params is None else params).collision_radius)

    def controller_config(self, name: str) -> ControllerConfig:
        """The settings of controller ``name`` (empty: the core's defaults)."""
        return self.controller_settings.get(name) or ControllerConfig()

    @property
    def mpc_rate_hz(self) -> float:
        return 1.0 / self.mpc_dt

    def fast(self) -> "Scenario":
        """Shortened variant for tests: at most FAST_DURATION s, MPC at 100 Hz, same physics.

        Disturbance intervals are clipped to the new duration (dropped when they start after it).
        """
        if self.is_fast:
            return self
        mpc_dt = max(self.mpc_dt, FAST_MPC_DT)
        return self.with_duration(min(self.duration, FAST_DURATION)).replace(mpc_dt=mpc_dt, is_fast=True)

    def with_duration(self, duration: float) -> "Scenario":
        """Copy with another duration; disturbance intervals clipped (dropped when they start after it)."""
        intervals = tuple((t0, min(t1, duration), lab) for t0, t1, lab in self.disturbance_intervals if t0 < duration)
        return dataclasses.replace(self, duration=duration, disturbance_intervals=intervals)

    def replace(self, **changes) -> "Scenario":
        """Copy with fields replaced (validated)."""
        return dataclasses.replace(self, **changes)

    # ----------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain-data form (JSON/YAML-safe) that ``from_dict`` turns back into an equal Scenario."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("reference", "disturbance"):
                v = profile_to_dict(v)
            elif f.name == "obstacles":
                v = [o.to_dict() for o in v]
            elif f.name == "disturbance_intervals":
                v = [{"t0": t0, "t1": t1, "label": lab} for t0, t1, lab in v]
            elif f.name in ("plant_mismatch", "realism"):
                v = None if v is None else v.to_dict()
            elif f.name == "robot":
                if v is None:
                    continue  # the quadrotor: the document of a quadrotor scenario is unchanged
                v = v.model_dump(exclude_none=True)
            elif f.name == "controller_settings":
                v = {k: c.to_dict() for k, c in v.items()}
            elif f.name == "vehicle":
                v = _vehicle_dict(v)
            else:
                v = _jsonable(v)
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data, base_dir=None) -> "Scenario":
        """Validated construction from plain data (``schema.ScenarioDoc``); ValueError, one line.
        A reference ``file:`` (CSV waypoints, ``resolve_profile_files``) is read relative to
        ``base_dir`` (None: the working directory)."""
        if not isinstance(data, dict):
            raise ValueError(f"scenario: must be a mapping of fields (got {type(data).__name__})")
        doc = validate(schema.ScenarioDoc, schema.plain(resolve_profile_files(data, base_dir)), "scenario")
        return cls(**doc.model_dump())


def _vehicle_dict(params: QuadrotorParams) -> dict:
    return {f.name: _jsonable(getattr(params, f.name)) for f in dataclasses.fields(params)}


def _check_config(name: str, cfg: ControllerConfig) -> None:
    """Build the core objects a controller config overrides, so a bad combination fails here."""
    from .core.control.l1 import L1Params
    from .core.control.mpc import MpcSettings
    from .core.estimation.ndob import NdobParams

    for part, build in (("mpc", lambda: MpcSettings(**cfg.mpc_fields())), ("ndob", lambda: cfg.ndob_params(NdobParams())),
                        ("l1", lambda: cfg.l1_params() if cfg.l1 else L1Params())):
        try:
            build()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"scenario.controller_settings.{name}.{part}: {exc}") from None


def _interval_dict(item):
    """(t0, t1[, label]) or {t0, t1[, label]} as a mapping (label "t0-t1 s" when a tuple has none)."""
    if isinstance(item, (list, tuple)) and len(item) in (2, 3):
        t0, t1 = item[0], item[1]
        if len(item) == 3:
            label = item[2]
        elif all(isinstance(t, (int, float)) and not isinstance(t, bool) for t in (t0, t1)):
            label = f"{t0:g}-{t1:g} s"
        else:
            label = ""
        return {"t0": t0, "t1": t1, "label": label}
    return item


def load_scenario_file(path) -> Scenario:
    """Read a scenario from a .yaml/.yml or .json file (see the module docstring); ValueError
    ``<file>: scenario.<field>: what is wrong (got ...)`` (reading rules: ``io_yaml.py``)."""
    from dampc_drake.io_yaml import display_name, load_document

    path = Path(path)
    data = load_document(path, "scenario file")
    try:
        return Scenario.from_dict(data, base_dir=path.parent)
    except ValueError as exc:
        raise ValueError(f"{display_name(path)}: {exc}") from None


# --------------------------------------------------------------------------------------
# Waypoints from a CSV file
# --------------------------------------------------------------------------------------
WAYPOINT_COLUMNS = ("t", "x", "y", "z", "yaw")


def read_waypoint_csv(path) -> dict:
    """Waypoints of a CSV file: {"times", "positions"[, "yaw"]}. Columns t [s], x, y, z [m] and
    optionally yaw [rad], comma separated, one waypoint per line; an optional header line naming
    the columns (``t,x,y,z`` or ``t,x,y,z,yaw``); blank lines and lines starting with ``#`` are
    skipped. At most ``io_yaml.MAX_BYTES`` bytes and ``schema.MAX_WAYPOINTS`` waypoints. ValueError
    naming the file and line (the range checks are the schema's, ``WaypointReferenceDoc``)."""
    import math

    from dampc_drake.io_yaml import display_name, read_text

    path = Path(path)
    name = display_name(path)
    text = read_text(path, "waypoint file", encoding="utf-8-sig")
    rows, ncol = [], None
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if not rows and ncol is None and not _numeric(cells[0]):
            header = tuple(c.lower() for c in cells)
            if header not in (WAYPOINT_COLUMNS[:4], WAYPOINT_COLUMNS):
                raise ValueError(f"{name} line {lineno}: header must be t,x,y,z or t,x,y,z,yaw (got {line[:60]!r})")
            ncol = len(header)
            continue
        if ncol is None:
            ncol = len(cells)
        if len(cells) != ncol or ncol not in (4, 5):
            cols = ",".join(WAYPOINT_COLUMNS[:ncol if ncol in (4, 5) else 4])
            raise ValueError(f"{name} line {lineno}: expected {ncol if ncol in (4, 5) else 4} numbers {cols} "
                             f"(got {line[:60]!r})")
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            raise ValueError(f"{name} line {lineno}: not a number (got {line[:60]!r})") from None
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{name} line {lineno}: must be finite (got {line[:60]!r})")
        rows.append(vals)
        if len(rows) > schema.MAX_WAYPOINTS:
            raise ValueError(f"{name}: more than {schema.MAX_WAYPOINTS} waypoints")
    if len(rows) < 2:
        raise ValueError(f"{name}: must have at least 2 waypoints, got {len(rows)}")
    out = {"times": [r[0] for r in rows], "positions": [r[1:4] for r in rows]}
    if ncol == 5:
        out["yaw"] = [r[4] for r in rows]
    return out


def _numeric(cell: str) -> bool:
    try:
        float(cell)
        return True
    except ValueError:
        return False


def resolve_profile_files(data: dict, base_dir=None) -> dict:
    """``data`` with a ``reference: {type: WaypointReference, file: ...}`` replaced by the file's
    waypoints (``read_waypoint_csv``; a relative path is taken relative to ``base_dir``, None: the
    working directory). A ``yaw`` number given next to ``file`` is a constant yaw; a yaw column in
    the file and a ``yaw`` field together are refused. The scenario keeps the waypoints, not the
    path: its record (``to_dict``) is complete without the file."""
    ref = data.get("reference") if isinstance(data, dict) else None
    if not (isinstance(ref, dict) and "file" in ref):
        return data
    where = "scenario.reference.file"
    f = ref["file"]
    if ref.get("type") != "WaypointReference":
        raise ValueError(f"{where}: a file is read only for type WaypointReference (got type {ref.get('type')!r})")
    if not isinstance(f, str) or not f.strip() or len(f) > 4096:
        raise ValueError(f"{where}: must be the path of a CSV file (got {schema.short_repr(f)})")
    both = [k for k in ("times", "positions") if k in ref]
    if both:
        raise ValueError(f"{where}: give either file or times/positions, not both (got {', '.join(both)})")
    path = Path(f).expanduser()
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    try:
        wp = read_waypoint_csv(path)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    if "yaw" in wp and ref.get("yaw") is not None:
        raise ValueError(f"{where}: the file has a yaw column and the reference a yaw field; give one")
    out = {k: v for k, v in ref.items() if k != "file"}
    out.update(wp)
    return {**data, "reference": out}
