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
                  amplitude: [0.5, 0.5, -0.5, 0.1, 0.1, 0.1], omega: 0.4488, phase: 0.0}
    obstacles: [{kind: sphere, center: [1.5, 0, 1.8], radius: 0.4}]
    controllers: [vanilla-mpc, da-mpc]
    plant_mismatch: {mass: 2.4, thrust_gain: [0.8, 1, 1, 1], input_delay_s: 0.002}

``plant_mismatch`` (optional; see ``dampc_drake.mismatch.PlantMismatch``) sets the reference
plant's parameters apart from the controllers' nominal model. ``realism`` (optional; see
``dampc_drake.realism``) adds sensors, a state estimator, rotor dynamics and compute latency. Fields not given take the
defaults below; unknown, missing, mistyped, non-finite or out-of-range fields raise a
``ValueError`` naming the field.
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .core.validation import finite_number

CONTROLLERS = ("vanilla-mpc", "l1-nmpc", "da-mpc")
PLANTS = ("mujoco", "drake")
OBSTACLE_KINDS = ("sphere", "cylinder")

#: MPC period with state (obstacle) constraints, 200 Hz (SPEC.md), and without, 500 Hz.
MPC_DT_OBSTACLES = 5e-3
MPC_DT_FREE = 2e-3
#: ``Scenario.fast()``: at most this many simulated seconds, MPC at 100 Hz.
FAST_DURATION = 1.2
FAST_MPC_DT = 1e-2

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def _finite_vector(owner: str, name: str, value, n: int) -> tuple:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"{owner}.{name} must be {n} numbers, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    return tuple(float(v) for v in arr)


_finite_scalar = finite_number  # shared with mismatch.py (core/validation.py)


@dataclass(frozen=True)
class Obstacle:
    """A spherical obstacle, or a vertical cylinder of infinite height (a pillar)."""

    kind: str  # "sphere" | "cylinder" (axis along world z, infinite height)
    center: tuple  # m, world frame (x, y, z); z is ignored for a cylinder
    radius: float  # m

    def __post_init__(self):
        if self.kind not in OBSTACLE_KINDS:
            raise ValueError(f"Obstacle.kind must be one of {OBSTACLE_KINDS}, got {self.kind!r}")
        object.__setattr__(self, "center", _finite_vector("Obstacle", "center", self.center, 3))
        object.__setattr__(self, "radius", _finite_scalar("Obstacle", "radius", self.radius, positive=True))

    def signed_distance(self, p) -> np.ndarray:
        """Distance [m] from point(s) p (..., 3) to the surface; negative inside."""
        p = np.asarray(p, dtype=float)
        d = p - np.asarray(self.center)
        if self.kind == "cylinder":
            d = d[..., :2]
        return np.linalg.norm(d, axis=-1) - self.radius

    def to_dict(self) -> dict:
        return {"kind": self.kind, "center": list(self.center), "radius": self.radius}

    @classmethod
    def from_dict(cls, data) -> "Obstacle":
        if isinstance(data, Obstacle):
            return data
        if not isinstance(data, dict):
            raise ValueError(f"obstacle must be a mapping with kind, center, radius; got {data!r}")
        _check_keys("obstacle", data, required={"kind", "center", "radius"}, allowed={"kind", "center", "radius"})
        return cls(kind=data["kind"], center=data["center"], radius=data["radius"])


# --------------------------------------------------------------------------------------
# Profiles (reference / disturbance) <-> dict. The profile classes are frozen dataclasses
# in dampc_drake.core.profiles; the dict form is {"type": ClassName, <field>: value, ...}.
# --------------------------------------------------------------------------------------
PROFILE_TYPES = {
    "reference": ("PiecewiseConstantReference", "CircleReference", "LinearReference"),
    "disturbance": ("PiecewiseConstantWrench", "SinusoidalWrench"),
}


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
    for f in dataclasses.fields(profile):
        if f.init:
            out[f.name] = _jsonable(getattr(profile, f.name))
    return out


def profile_from_dict(role: str, data):
    """Build the profile object described by ``data`` (see ``profile_to_dict``)."""
    if not isinstance(data, dict):
        if dataclasses.is_dataclass(data):
            return data
        raise ValueError(f"{role} must be a mapping with a 'type' key, got {data!r}")
    if "type" not in data:
        raise ValueError(f"{role} is missing field 'type' (one of {', '.join(PROFILE_TYPES[role])})")
    kind = data["type"]
    if kind not in PROFILE_TYPES[role]:
        raise ValueError(f"{role}.type must be one of {', '.join(PROFILE_TYPES[role])}, got {kind!r}")
    from dampc_drake.core import profiles

    cls = getattr(profiles, kind)
    # Every field is required in a scenario file, even those with a default in the class:
    # a data file says what it means.
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    required = names
    kwargs = {k: v for k, v in data.items() if k != "type"}
    _check_keys(f"{role} ({kind})", kwargs, required=required, allowed=names)
    _check_finite(role, kwargs)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{role} ({kind}): {exc}") from None


def _check_finite(owner: str, data: dict) -> None:
    for key, value in data.items():
        if isinstance(value, (str, bool)) or value is None:
            continue
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            continue
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{owner}.{key} must be finite, got {value!r}")


def _check_keys(owner: str, data: dict, required, allowed) -> None:
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ValueError(f"{owner}: unknown field {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")
    missing = sorted(set(required) - set(data))
    if missing:
        raise ValueError(f"{owner}: missing field {missing[0]!r}")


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
    controllers: tuple = CONTROLLERS  # subset of CONTROLLERS, in plotting order
    disturbance_intervals: tuple = ()  # ((t0 [s], t1 [s], label), ...) shaded in figures; steady state
    plant_dt: float = 1e-3  # s, reference plant (MuJoCo) step
    ndob_dt: float = 1e-3  # s, NDOB period (1000 Hz)
    mpc_dt: float | None = None  # s, MPC period; None -> 5e-3 with obstacles, 2e-3 without
    horizon_dt: float = 0.05  # s, MPC knot spacing
    horizon_steps: int = 20  # knots (T = 1 s)
    ndob_gamma2: float = 0.02  # gamma^2 of the NDOB (eq. 45, Fig. 9b)
    bound_dt: float = 5e-3  # s, Delta t of eq. 45 (r_d_bar = max change of ||d|| over bound_dt)
    body_radius: float = 0.0  # m, radius of the quadrotor's collision sphere in the metrics
    plant: str = "mujoco"  # "mujoco" | "drake": the reference plant
    plant_mismatch: object = None  # PlantMismatch (dampc_drake.mismatch) or None: plant = nominal model
    realism: object = None  # Realism (dampc_drake.realism) or None: the paper's ideal loop
    is_fast: bool = False  # True for the shortened test variant made by fast()

    def __post_init__(self):
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise ValueError(f"Scenario.name must be a non-empty identifier [A-Za-z0-9_.-], got {self.name!r}")
        if not isinstance(self.description, str):
            raise ValueError(f"Scenario.description must be a string, got {self.description!r}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("duration", _finite_scalar("Scenario", "duration", self.duration, positive=True))
        set_("p0", _finite_vector("Scenario", "p0", self.p0, 3))
        for role in ("reference", "disturbance"):
            value = getattr(self, role)
            if isinstance(value, dict):
                value = profile_from_dict(role, value)
                set_(role, value)
            if not hasattr(value, "value"):
                raise ValueError(f"Scenario.{role} must be a profile object with value(t), got {value!r}")
        obstacles = self.obstacles
        if isinstance(obstacles, (Obstacle, dict)) or not hasattr(obstacles, "__iter__"):
            raise ValueError(f"Scenario.obstacles must be a sequence of obstacles, got {obstacles!r}")
        set_("obstacles", tuple(Obstacle.from_dict(o) for o in obstacles))
        ctrls = (self.controllers,) if isinstance(self.controllers, str) else tuple(self.controllers)
        if not ctrls:
            raise ValueError("Scenario.controllers must name at least one controller")
        for c in ctrls:
            if c not in CONTROLLERS:
                raise ValueError(f"Scenario.controllers: unknown controller {c!r} (known: {', '.join(CONTROLLERS)})")
        if len(set(ctrls)) != len(ctrls):
            raise ValueError(f"Scenario.controllers has duplicates: {ctrls!r}")
        set_("controllers", ctrls)
        set_("disturbance_intervals", self._validated_intervals())
        for k in ("plant_dt", "ndob_dt", "horizon_dt", "ndob_gamma2", "bound_dt"):
            set_(k, _finite_scalar("Scenario", k, getattr(self, k), positive=True))
        if self.mpc_dt is None:
            set_("mpc_dt", MPC_DT_OBSTACLES if self.obstacles else MPC_DT_FREE)
        set_("mpc_dt", _finite_scalar("Scenario", "mpc_dt", self.mpc_dt, positive=True))
        if isinstance(self.horizon_steps, bool) or int(self.horizon_steps) != self.horizon_steps or self.horizon_steps < 1:
            raise ValueError(f"Scenario.horizon_steps must be a positive integer, got {self.horizon_steps!r}")
        set_("horizon_steps", int(self.horizon_steps))
        body_radius = _finite_scalar("Scenario", "body_radius", self.body_radius)
        if body_radius < 0:
            raise ValueError(f"Scenario.body_radius must be >= 0 [m], got {self.body_radius!r}")
        set_("body_radius", body_radius)
        for k in ("ndob_dt", "mpc_dt"):
            ratio = getattr(self, k) / self.plant_dt
            if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
                raise ValueError(f"Scenario.{k} = {getattr(self, k)!r} must be a multiple of plant_dt = {self.plant_dt!r}")
        if self.plant not in PLANTS:
            raise ValueError(f"Scenario.plant must be one of {PLANTS}, got {self.plant!r}")
        if self.plant_mismatch is not None:
            from dampc_drake.mismatch import PlantMismatch

            pm = self.plant_mismatch
            if isinstance(pm, dict):
                pm = PlantMismatch.from_dict(pm)
            if not isinstance(pm, PlantMismatch):
                raise ValueError(f"Scenario.plant_mismatch must be a mapping of mismatch fields or None, got {pm!r}")
            pm.delay_steps(self.plant_dt)  # multiple of plant_dt, else ValueError
            set_("plant_mismatch", pm)
        if self.realism is not None:
            from dampc_drake.realism import Realism

            rl = self.realism
            if isinstance(rl, dict):
                rl = Realism.from_dict(rl)
            if not isinstance(rl, Realism):
                raise ValueError(f"Scenario.realism must be a mapping of realism fields or None, got {rl!r}")
            rl.latency_steps(self.plant_dt)  # multiple of plant_dt, else ValueError
            set_("realism", rl)
        if not isinstance(self.is_fast, bool):
            raise ValueError(f"Scenario.is_fast must be true or false, got {self.is_fast!r}")

    def _validated_intervals(self) -> tuple:
        out = []
        for item in self.disturbance_intervals:
            if isinstance(item, dict):
                _check_keys("disturbance_intervals item", item, {"t0", "t1"}, {"t0", "t1", "label"})
                item = (item["t0"], item["t1"], item.get("label", ""))
            if not isinstance(item, (tuple, list)) or len(item) not in (2, 3):
                raise ValueError(f"Scenario.disturbance_intervals items must be (t0, t1, label), got {item!r}")
            t0 = _finite_scalar("Scenario", "disturbance_intervals t0", item[0])
            t1 = _finite_scalar("Scenario", "disturbance_intervals t1", item[1])
            label = str(item[2]) if len(item) == 3 else f"{t0:g}-{t1:g} s"
            if not (0.0 <= t0 < t1 <= self.duration + 1e-9):
                raise ValueError(
                    f"Scenario.disturbance_intervals: need 0 <= t0 < t1 <= duration ({self.duration:g} s), got {item!r}"
                )
            out.append((t0, t1, label))
        return tuple(out)

    # ----------------------------------------------------------------------------------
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
            else:
                v = _jsonable(v)
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data) -> "Scenario":
        """Validated construction from plain data; unknown/missing/non-finite fields -> ValueError."""
        if not isinstance(data, dict):
            raise ValueError(f"a scenario must be a mapping of fields, got {type(data).__name__}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        required = {n for n, f in fields.items() if f.default is dataclasses.MISSING}
        _check_keys("scenario", data, required=required, allowed=set(fields))
        kwargs = dict(data)
        kwargs["reference"] = profile_from_dict("reference", data["reference"])
        kwargs["disturbance"] = profile_from_dict("disturbance", data["disturbance"])
        for key in ("obstacles", "controllers", "disturbance_intervals"):
            if key in kwargs:
                if kwargs[key] is None:
                    kwargs[key] = ()
                elif isinstance(kwargs[key], (list, tuple)):
                    kwargs[key] = tuple(kwargs[key])
        return cls(**kwargs)


def load_scenario_file(path) -> Scenario:
    """Read a scenario from a .yaml/.yml or .json file (see the module docstring)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"cannot read scenario file {str(path)!r}: {exc.strerror}") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as exc:  # parse errors of either format
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"cannot parse scenario file {str(path)!r}: {first}") from None
    try:
        return Scenario.from_dict(data)
    except ValueError as exc:
        raise ValueError(f"{path.name}: {exc}") from None
