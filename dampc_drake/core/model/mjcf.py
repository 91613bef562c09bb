"""MJCF of the quadrotor generated from ``QuadrotorParams`` (the only core module importing mujoco).

The numbers live in ``QuadrotorParams`` only; this module writes them into the XML with
``repr(float)`` (shortest round-trip decimal), so the compiled ``MjModel`` carries them exactly.

Model
-----
* One body on a free joint, body frame = CoM frame (unless ``com_offset`` is given, below): ``<inertial pos="0 0 0">`` with the given mass
  and inertia (``diaginertia`` when diagonal, ``fullinertia`` otherwise). ``inertiafromgeom="false"``
  and ``contype=conaffinity=0`` geoms (visual only) so nothing else adds mass or contact.
* Four sites at the rotor positions (site frame aligned with the body frame) and four
  ``<motor site=... gear="0 0 1 0 0 s_i kappa">`` actuators: the force ``u_i`` along body z at
  ``r_i`` gives the torque ``r_i x (0, 0, u_i)`` plus the yaw reaction ``s_i kappa u_i`` -- eq. 47.
  ``ctrlrange = [u_min, u_max]`` with ``ctrllimited="true"``: MuJoCo clips out-of-range thrusts.
* Gravity ``(0, 0, -g)``; no ground, no contact, no air (density = viscosity = 0).
* Integrator ``RK4`` by default at ``time_step`` = 1 ms: the same scheme and step as the nominal
  model's RK4, so the two agree to ~1e-9 over 1 s (tests/test_plants.py). ``Euler`` is MuJoCo's
  semi-implicit Euler and agrees only to ~1e-4 m.
"""
from __future__ import annotations

import mujoco
import numpy as np

from .params import QuadrotorParams
from ..validation import check_plant_extras

_INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")


def _f(v: float) -> str:
    return repr(float(v))


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


_check_extras = check_plant_extras  # shared with systems/drake_plant.py (core/validation.py)


def quadrotor_mjcf(params: QuadrotorParams, time_step: float = 1e-3,
                   integrator: str = "RK4", com_offset=None, thrust_gain=None) -> str:
    """MJCF string of the quadrotor (see module docstring).

    Model mismatch (both default to None = the model above, byte-identical XML):
    ``com_offset`` (3) [m, body frame] moves the CoM (``<inertial pos=...>``) away from the body
    origin, the rotor sites staying at the geometric ``params.rotor_positions``; ``thrust_gain`` (4)
    scales motor i's gear (thrust and yaw torque) so rotor i produces gain_i times its (clipped) ctrl.
    """
    com, gain = _check_extras(com_offset, thrust_gain)
    if not (np.isfinite(time_step) and time_step > 0):
        raise ValueError(f"time_step must be a positive finite number [s], got {time_step!r}")
    if integrator not in _INTEGRATORS:
        raise ValueError(f"integrator must be one of {_INTEGRATORS}, got {integrator!r}")
    J = params.J
    if np.count_nonzero(J - np.diag(np.diag(J))) == 0:
        inertia = f'diaginertia="{_vec(np.diag(J))}"'
    else:  # MuJoCo order: ixx iyy izz ixy ixz iyz
        inertia = f'fullinertia="{_vec([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])}"'
    r = params.r
    arm = float(np.max(np.linalg.norm(r[:, :2], axis=1)))
    sites = "\n".join(
        f'      <site name="rotor{i + 1}" pos="{_vec(r[i])}" size="{_f(0.3 * arm)} 0.005" type="cylinder"/>'
        for i in range(4))
    if gain is None:
        gears = [f"0 0 1 0 0 {_f(params.yaw_signs[i] * params.kappa)}" for i in range(4)]
    else:
        gears = [f"0 0 {_f(gain[i])} 0 0 {_f(gain[i] * params.yaw_signs[i] * params.kappa)}" for i in range(4)]
    motors = "\n".join(
        f'    <motor name="thrust{i + 1}" site="rotor{i + 1}" '
        f'gear="{gears[i]}" '
        f'ctrllimited="true" ctrlrange="{_f(params.u_min)} {_f(params.u_max)}"/>'
        for i in range(4))
    ipos = "0 0 0" if com is None else _vec(com)
    arms = "\n".join(
        f'      <geom type="capsule" fromto="0 0 0 {_vec(r[i])}" size="0.01"/>' for i in range(4))
    return f"""<mujoco model="quadrotor">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{_f(time_step)}" integrator="{integrator}" gravity="0 0 {_f(-params.gravity)}"
          density="0" viscosity="0">
    <flag contact="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0" mass="0" rgba="0.3 0.3 0.8 1"/>
  </default>
  <worldbody>
    <body name="quadrotor" pos="0 0 0">
      <freejoint name="root"/>
      <inertial pos="{ipos}" mass="{_f(params.mass)}" {inertia}/>
      <geom type="box" size="{_f(0.3 * arm)} {_f(0.3 * arm)} 0.02"/>
{arms}
{sites}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


def load_model(params: QuadrotorParams, time_step: float = 1e-3,
               integrator: str = "RK4", com_offset=None, thrust_gain=None) -> mujoco.MjModel:
    """Compiled ``MjModel`` of :func:`quadrotor_mjcf`."""
    return mujoco.MjModel.from_xml_string(quadrotor_mjcf(params, time_step, integrator, com_offset, thrust_gain))


def _drop_warning(_msg: str) -> None:
    return None


def silence_warning_log() -> None:
    """Install a MuJoCo user warning handler: without one, MuJoCo's C library appends each warning
    to ``MUJOCO_LOG.TXT`` in the working directory. The plant (``systems/mujoco_plant.py``) already
    turns any warning into a ``RuntimeError`` through the ``MjData.warning`` counters."""
    mujoco.set_mju_user_warning(_drop_warning)
