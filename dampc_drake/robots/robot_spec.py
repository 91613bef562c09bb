"""A scenario's ``robot:`` block (``robot_schema.RobotDoc``) resolved against its model file:
the plant, the ``ContinuousModel`` of the MPC (``models.mbp_model``), the disturbance channels and
the cost / observer data, with every size checked (ValueError, one line naming the field)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models.mbp_model import check_fixed_base, euclidean_model, load_plant, ndob_dynamics, velocity_index
from .catalog import BUILTIN_DEFAULTS, model_path


@dataclass
class RobotSpec:
    name: str
    path: str
    plant: object  # finalized continuous MultibodyPlant (scratch evaluations)
    model: object  # core.model.generic_model.ContinuousModel (nd = nv)
    B: np.ndarray  # (nv, nu)
    channels: list  # dicts: kind force (body, point, axis) | dof (index)
    x0: np.ndarray
    x_ref: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    QN: np.ndarray
    ndob_K: tuple
    ndob_kp: float

    def ndob_dynamics(self):
        return ndob_dynamics(self.plant, self.B)


def _vec(field, value, n):
    a = np.asarray(value, float)
    if a.shape != (n,):
        raise ValueError(f"robot.{field}: must have {n} numbers (got {len(a) if a.ndim == 1 else a.shape})")
    return a


def resolve(doc) -> RobotSpec:
    data = dict(BUILTIN_DEFAULTS.get(doc.name, {}))
    data.update({k: v for k, v in doc.model_dump(exclude_none=True).items() if k != "name"})
    if "disturbance" in data:
        data["disturbance"] = [c if isinstance(c, dict) else c.model_dump() for c in data["disturbance"]]
    path = model_path(doc.model if doc.model is not None else doc.name)
    plant = load_plant(path)
    check_fixed_base(plant, doc.name, path)
    nq, nv = plant.num_positions(), plant.num_velocities()
    if "actuation_matrix" in data:
        data.pop("actuated_joints", None)
    if "actuated_joints" not in data and "actuation_matrix" not in data:
        raise ValueError("robot.actuated_joints: missing (or give actuation_matrix)")
    for k in ("u_min", "u_max", "x0", "x_ref", "Q", "R", "QN", "ndob_K", "disturbance"):
        if k not in data:
            raise ValueError(f"robot: missing field {k!r}")
    nu = len(data["actuated_joints"]) if "actuated_joints" in data else np.asarray(data["actuation_matrix"]).shape[-1]
    u_lo, u_hi = _vec("u_min", data["u_min"], nu), _vec("u_max", data["u_max"], nu)
    if np.any(u_lo >= u_hi):
        raise ValueError(f"robot.u_min: must be below u_max (got {u_lo.tolist()} and {u_hi.tolist()})")
    model = euclidean_model(plant, u_lo, u_hi, data.get("actuated_joints"), data.get("actuation_matrix"),
                            name=doc.name)
    channels = []
    for i, c in enumerate(data["disturbance"]):
        if c["kind"] == "dof":
            channels.append({"kind": "dof", "index": velocity_index(plant, c["joint"], f"robot.disturbance[{i}].joint")})
        else:
            if not plant.HasBodyNamed(c["body"]):
                from pydrake.multibody.tree import BodyIndex

                names = [plant.get_body(BodyIndex(b)).name() for b in range(plant.num_bodies())]
                raise ValueError(f"robot.disturbance[{i}].body: unknown body {c['body']!r} (bodies: {', '.join(names)})")
            axis = np.asarray(c["axis"], float)
            if np.linalg.norm(axis) == 0:
                raise ValueError(f"robot.disturbance[{i}].axis: must be non-zero (got {c['axis']})")
            channels.append({"kind": "force", "body": c["body"], "point": np.asarray(c["point"], float),
                             "axis": axis / np.linalg.norm(axis)})
    nx = nq + nv
    return RobotSpec(doc.name, path, plant, model, model.B, channels, _vec("x0", data["x0"], nx),
                     _vec("x_ref", data["x_ref"], nx), _vec("Q", data["Q"], nx), _vec("R", data["R"], nu),
                     _vec("QN", data["QN"], nx), tuple(_vec("ndob_K", data["ndob_K"], nv).tolist()),
                     float(data.get("ndob_kp", 3.0)))


def generalized_disturbance(spec: RobotSpec, plant, context, values) -> np.ndarray:
    """tau_d (nv,) of channel magnitudes ``values`` (n_channels,) at the context's state:
    a DoF channel adds to its velocity, a force channel adds J_v(q)^T axis (point Jacobian)."""
    from pydrake.multibody.tree import JacobianWrtVariable

    tau = np.zeros(plant.num_velocities())
    for c, val in zip(spec.channels, values):
        if c["kind"] == "dof":
            tau[c["index"]] += val
        else:
            frame = plant.GetBodyByName(c["body"]).body_frame()
            Jv = plant.CalcJacobianTranslationalVelocity(context, JacobianWrtVariable.kV, frame, c["point"],
                                                         plant.world_frame(), plant.world_frame())
            tau += Jv.T @ (c["axis"] * val)
    return tau
