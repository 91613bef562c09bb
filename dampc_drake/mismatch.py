"""Model mismatch: the reference plant's parameters set apart from the controllers' nominal model.

``PlantMismatch`` lists what differs; every field is optional (None = as the nominal model).
The controllers (MPC, NDOB, L1) always use the scenario's nominal ``vehicle``; only the plant gets
``plant_params(nominal)`` plus the three effects a ``QuadrotorParams`` cannot express:

* ``com_offset`` (3) [m, body frame]: the centre of mass sits at ``com_offset`` from the geometric
  body origin (where the rotor positions are measured from). The plant's ``state`` output is the
  state of the CoM frame (position of the CoM, body axes, velocity of the CoM), which is what the
  NDOB and the MPC model assume; the rotors then act at ``r_i - com_offset`` from the CoM.
* ``thrust_gain`` (4) [-]: rotor i produces ``thrust_gain[i]`` times the commanded (clipped)
  thrust, and its yaw reaction torque scales with it (0.8 = a motor 20 % weak).
* ``input_delay_s`` [s]: the plant applies the controller's command this much later (a Drake
  ``DiscreteTimeDelay`` at the plant step; must be a multiple of ``Scenario.plant_dt``).

Scenario file form (all keys optional)::

    plant_mismatch:
      mass: 2.4                      # kg
      inertia: [0.045, 0.045, 0.09]  # kg m^2, diagonal about the CoM
      com_offset: [0.01, 0.0, 0.0]   # m, body frame
      rotor_positions: [[0.16, 0.16, 0], [-0.16, 0.16, 0], [-0.16, -0.16, 0], [0.16, -0.16, 0]]
      kappa: 0.016                   # m
      thrust_gain: [0.8, 1, 1, 1]    # rotor 1 at 80 %
      input_delay_s: 0.002           # s
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dampc_drake import schema
from dampc_drake.core.model.params import QuadrotorParams

MAX_COM_OFFSET_M = schema.MAX_COM_OFFSET_M  # m, |com_offset| per axis beyond this is surely a typo


@dataclass(frozen=True)
class PlantMismatch:
    """Parameters of the reference plant that differ from the nominal model (None = nominal).

    Field types and ranges are checked by ``schema.MismatchDoc`` (the limits are documented
    there); ``__post_init__`` adds the rules that need the physics."""

    mass: float | None = None  # kg, > 0
    inertia: tuple | None = None  # kg m^2, 3 diagonal entries about the CoM, > 0
    com_offset: tuple | None = None  # m, body frame, CoM relative to the geometric origin
    rotor_positions: tuple | None = None  # m, (4, 3), body frame from the geometric origin
    kappa: float | None = None  # m, torque/thrust ratio, > 0
    thrust_gain: tuple | None = None  # -, (4,), per-rotor multiplier of the commanded thrust, > 0
    input_delay_s: float | None = None  # s, >= 0, multiple of the plant step

    def __post_init__(self):
        plain = {f.name: schema.plain(getattr(self, f.name)) for f in dataclasses.fields(self)}
        doc = schema.validate(schema.MismatchDoc, plain, "plant_mismatch")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        for k in ("mass", "kappa", "input_delay_s"):
            v = getattr(doc, k)
            set_(k, None if v is None else float(v))
        for k in ("inertia", "com_offset", "thrust_gain"):
            v = getattr(doc, k)
            set_(k, None if v is None else tuple(float(x) for x in v))
        if doc.rotor_positions is not None:
            set_("rotor_positions", tuple(tuple(float(x) for x in r) for r in doc.rotor_positions))
        if self.inertia is not None:
            a, b, c = sorted(self.inertia)
            if a + b < c:  # a rigid body's principal moments satisfy the triangle inequality
                raise ValueError(f"plant_mismatch.inertia: must satisfy J_i + J_j >= J_k (a rigid body) "
                                 f"(got {list(self.inertia)!r})")

    # ------------------------------------------------------------------------------------------
    def plant_params(self, nominal: QuadrotorParams) -> QuadrotorParams:
        """The nominal parameters with mass, inertia, rotor_positions and kappa replaced (the
        result is validated: a singular rotor layout raises ValueError)."""
        changes = {k: getattr(self, k) for k in ("mass", "inertia", "rotor_positions", "kappa")
                   if getattr(self, k) is not None}
        return nominal.with_(**changes) if changes else nominal

    @property
    def com(self) -> np.ndarray | None:
        """(3,) CoM offset [m], or None when zero / not set (the plant is then built as before)."""
        if self.com_offset is None or not any(self.com_offset):
            return None
        return np.array(self.com_offset)

    @property
    def gain(self) -> np.ndarray | None:
        """(4,) thrust gains, or None when all 1 / not set."""
        if self.thrust_gain is None or all(g == 1.0 for g in self.thrust_gain):
            return None
        return np.array(self.thrust_gain)

    def delay_steps(self, plant_dt: float) -> int:
        """Input delay in plant steps (0 without delay); ValueError if not a multiple of plant_dt."""
        if not self.input_delay_s:
            return 0
        ratio = self.input_delay_s / plant_dt
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"plant_mismatch.input_delay_s = {self.input_delay_s!r} must be a multiple of "
                             f"plant_dt = {plant_dt!r}")
        return int(round(ratio))

    @property
    def is_identity(self) -> bool:
        return all(getattr(self, f.name) is None for f in dataclasses.fields(self))

    # ------------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain data with the fields that are set (round-trips through ``from_dict``)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = [list(r) for r in v] if f.name == "rotor_positions" else (
                    list(v) if isinstance(v, tuple) else v)
        return out

    @classmethod
    def from_dict(cls, data) -> "PlantMismatch":
        if isinstance(data, PlantMismatch):
            return data
        if not isinstance(data, dict):
            raise ValueError(f"plant_mismatch: must be a mapping of fields (got {schema.short_repr(data)})")
        doc = schema.validate(schema.MismatchDoc, schema.plain(data), "plant_mismatch")
        return cls(**doc.model_dump())


def params_dict(params: QuadrotorParams, mismatch: PlantMismatch | None = None) -> dict:
    """JSON-safe dict of a parameter set (+ the plant-only effects of ``mismatch``) for the metrics."""
    out = {
        "mass": params.mass,
        "inertia": [float(params.J[i, i]) for i in range(3)],
        "rotor_positions": [[float(v) for v in r] for r in params.rotor_positions],
        "kappa": params.kappa,
        "com_offset": [0.0, 0.0, 0.0],
        "thrust_gain": [1.0, 1.0, 1.0, 1.0],
        "input_delay_s": 0.0,
    }
    if mismatch is not None:
        if mismatch.com_offset is not None:
            out["com_offset"] = list(mismatch.com_offset)
        if mismatch.thrust_gain is not None:
            out["thrust_gain"] = list(mismatch.thrust_gain)
        if mismatch.input_delay_s is not None:
            out["input_delay_s"] = mismatch.input_delay_s
    return {k: (float(v) if isinstance(v, (int, float, np.floating)) else v) for k, v in out.items()}
