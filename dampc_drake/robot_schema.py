"""The ``robot:`` block of a scenario (pydantic v2, frozen, extra="forbid", strict; errors are one
line ``robot.field: what is wrong (got ...)`` through ``schema.validate``).

``robot`` is ``quadrotor`` (the default: the analytic quadrotor path of ``closed_loop.py``), the
name of a built-in generic robot (``cart_pole``, ``acrobot``: ``robots/catalog.py``), or a mapping::

    robot:
      name: cart_pole            # built-in defaults, or "custom" with model: path/to/robot.urdf|sdf
      model: null                # URDF / SDF file (required for custom)
      actuated_joints: [CartSlider]          # or actuation_matrix: [[1.0], [0.0]] (nv x nu)
      disturbance:               # channels; channel i is driven by component i of the scenario's
        - {kind: force, body: Pole, point: [0, 0, -0.5], axis: [1, 0, 0]}   # disturbance profile
        - {kind: dof, joint: PolePin}                                        # generalized force
      u_min: [-30]
      u_max: [30]
      x0: [0, 3.04, 0, 0]        # initial state (q, v)
      x_ref: [0, 3.14159, 0, 0]  # regulated state
      Q: [10, 100, 1, 5]         # stage weights per tangent coordinate (times dt); R per input
      R: [0.01]
      QN: [100, 1000, 10, 50]    # terminal weights
      ndob_K: [5, 1]             # eq. 18 K (one per velocity); kp below
      ndob_kp: 5.0

Fields not given take the built-in's defaults. Sizes are checked against the model when it is
loaded (``robots/robot_spec.py``). The model must have its base welded to the world and only 1-DoF
revolute / prismatic joints: a floating base (with or without joints) or a multi-DoF joint is
rejected with one line naming the robot (``models.mbp_model.check_fixed_base``; exit 2).
"""
from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import BaseModel, Field

from .schema import STRICT, _num

BUILTIN_ROBOTS = ("quadrotor", "cart_pole", "acrobot")
MAX_DOF = 50  #: velocities of a robot (the OCP is dense per stage)
MAX_INPUT = 1e4  #: N or N m, an input bound
MAX_WEIGHT = 1e8  #: a cost weight
MAX_GAIN = 1e4  #: an NDOB gain

Num = _num(-1e6, 1e6)
Vec = Annotated[list[Num], Field(min_length=1, max_length=2 * MAX_DOF)]
Weights = Annotated[list[_num(0.0, MAX_WEIGHT)], Field(min_length=1, max_length=2 * MAX_DOF)]
Ident = Annotated[str, Field(min_length=1, max_length=200)]


class ForceChannel(BaseModel):
    model_config = STRICT
    kind: Literal["force"]
    body: Ident
    point: Annotated[list[Num], Field(min_length=3, max_length=3)] = [0.0, 0.0, 0.0]  # in the body frame [m]
    axis: Annotated[list[Num], Field(min_length=3, max_length=3)]  # world direction of the force


class DofChannel(BaseModel):
    model_config = STRICT
    kind: Literal["dof"]
    joint: Ident


Channel = Annotated[Union[ForceChannel, DofChannel], Field(discriminator="kind")]


class RobotDoc(BaseModel):
    model_config = STRICT
    name: Literal["quadrotor", "cart_pole", "acrobot", "custom"] = "quadrotor"
    model: Annotated[str, Field(min_length=1, max_length=1000)] | None = None
    actuated_joints: Annotated[list[Ident], Field(min_length=1, max_length=MAX_DOF)] | None = None
    actuation_matrix: Annotated[list[list[Num]], Field(min_length=1, max_length=MAX_DOF)] | None = None
    disturbance: Annotated[list[Channel], Field(min_length=1, max_length=6)] | None = None
    u_min: Annotated[list[_num(-MAX_INPUT, MAX_INPUT)], Field(min_length=1, max_length=MAX_DOF)] | None = None
    u_max: Annotated[list[_num(-MAX_INPUT, MAX_INPUT)], Field(min_length=1, max_length=MAX_DOF)] | None = None
    x0: Vec | None = None
    x_ref: Vec | None = None
    Q: Weights | None = None
    R: Weights | None = None
    QN: Weights | None = None
    ndob_K: Annotated[list[_num(0.0, MAX_GAIN, gt=True)], Field(min_length=1, max_length=MAX_DOF)] | None = None
    ndob_kp: _num(0.0, MAX_GAIN, gt=True) | None = None


def robot_doc(value) -> RobotDoc | None:
    """None for the quadrotor (default path), else the validated ``RobotDoc``."""
    from .schema import validate

    if value is None or value == "quadrotor":
        return None
    if isinstance(value, str):
        if value not in BUILTIN_ROBOTS:
            raise ValueError(f"robot: must be one of {', '.join(BUILTIN_ROBOTS)} or a mapping (got {value!r})")
        value = {"name": value}
    doc = validate(RobotDoc, value, "robot")
    if doc.name == "quadrotor":
        return None if doc.model_dump(exclude_defaults=True) == {} else _reject_quadrotor_fields()
    if doc.name == "custom" and doc.model is None:
        raise ValueError("robot.model: missing field 'model' (a URDF / SDF file) for a custom robot")
    return doc


def _reject_quadrotor_fields():
    raise ValueError("robot: the quadrotor takes no robot fields (its parameters are core.model.params.QuadrotorParams)")
