"""Built-in robots: where their model files are and what their defaults are.

* ``quadrotor``: ``robots/quadrotor.urdf`` (our parameters, ``core.model.params.QuadrotorParams``), one
  free body; rotors act through ``QuadrotorParams.allocation``. ``robot: quadrotor`` in a scenario
  keeps the analytic path (``closed_loop.py``); the URDF is used by the generic-path cross-checks.
* ``cart_pole``: Drake's ``examples/multibody/cart_pole/cart_pole.sdf``; force on the cart
  (``CartSlider``); push at the pole tip (unmatched) as the disturbance.
* ``acrobot``: Drake's ``examples/acrobot/Acrobot.urdf``; torque at the elbow, disturbance torque
  at the passive shoulder (unmatched).
"""
from __future__ import annotations

from pathlib import Path

QUADROTOR_URDF = str(Path(__file__).with_name("quadrotor.urdf"))

DRAKE_RESOURCES = {
    "cart_pole": "drake/examples/multibody/cart_pole/cart_pole.sdf",
    "acrobot": "drake/examples/acrobot/Acrobot.urdf",
}

#: defaults of the built-in generic robots (every field may be overridden in ``robot:``)
BUILTIN_DEFAULTS = {
    "cart_pole": dict(
        actuated_joints=["CartSlider"], u_min=[-30.0], u_max=[30.0],
        # push at the pole tip: a world-x force at the tip (0, 0, -0.5) of frame "Pole"
        disturbance=[{"kind": "force", "body": "Pole", "point": [0.0, 0.0, -0.5], "axis": [1.0, 0.0, 0.0]}],
        x0=[0.0, 3.0415926535897931, 0.0, 0.0], x_ref=[0.0, 3.141592653589793, 0.0, 0.0],
        Q=[10.0, 100.0, 1.0, 5.0], R=[0.01], QN=[100.0, 1000.0, 10.0, 50.0],
        ndob_K=[5.0, 1.0], ndob_kp=5.0),
    "acrobot": dict(
        actuated_joints=["elbow"], u_min=[-20.0], u_max=[20.0],
        disturbance=[{"kind": "dof", "joint": "shoulder"}],
        x0=[3.0415926535897931, 0.05, 0.0, 0.0], x_ref=[3.141592653589793, 0.0, 0.0, 0.0],
        Q=[100.0, 50.0, 5.0, 5.0], R=[0.01], QN=[1000.0, 500.0, 50.0, 50.0],
        ndob_K=[2.0, 1.0], ndob_kp=5.0),
}


def model_path(name_or_path: str) -> str:
    """File of a built-in robot, or the given path."""
    if name_or_path == "quadrotor":
        return QUADROTOR_URDF
    if name_or_path in DRAKE_RESOURCES:
        from pydrake.common import FindResourceOrThrow

        return FindResourceOrThrow(DRAKE_RESOURCES[name_or_path])
    return name_or_path
