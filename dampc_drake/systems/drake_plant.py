"""Drake-native quadrotor (MultibodyPlant free body) with the same ports as ``MujocoQuadrotor``.

Diagram::

    rotor_thrust (4) --> _InputCheck --clipped thrust--> Propeller(4) --+
    disturbance_wrench (6) --^     \\--world wrench (spatial force)-----+--> Multiplexer --> plant
                                       plant.body_poses --> Propeller     applied_spatial_force
    plant.state --> _StateOut --> state (13)

* One rigid body (body frame = CoM frame) with the given mass and inertia, on Drake's quaternion
  floating joint (positions [qw, qx, qy, qz, x, y, z], velocities [w_W, v_W]; checked at build).
* Rotor i: Drake ``Propeller`` at X_BP = (I, r_i), thrust_ratio 1, moment_ratio s_i kappa -- eq. 47.
  Thrusts are clipped to [u_min, u_max] like MuJoCo's ctrlrange.
* Disturbance: ``ExternallyAppliedSpatialForce`` at the body origin (the CoM), world frame.
* ``time_step`` > 0: discrete plant (Drake's discrete solver: semi-implicit Euler without contact);
  0: continuous plant (the Simulator's integrator decides accuracy).
The default context carries ``initial_state``'s pose only (MultibodyPlant has no default velocities):
call ``set_initial_state(context, x)`` (or ``plants.set_plant_state``) for a moving start.
Model mismatch: ``com_offset`` (3) [m, body frame] puts the CoM at that point of the body frame
(rotors stay at the geometric positions, the disturbance acts at the CoM) and the ``state`` output
is then the CoM frame's state, as in ``MujocoQuadrotor``; ``thrust_gain`` (4) scales each
propeller's thrust and moment ratios.
Inputs are sampled at the start of each plant step (zero-order hold), as in MuJoCo. Non-finite or
wrong-size inputs raise ValueError naming the port and value.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import (ExternallyAppliedSpatialForce_, ExternallyAppliedSpatialForceMultiplexer,
                                     MultibodyPlant, Propeller, PropellerInfo)
from pydrake.multibody.tree import RotationalInertia, SpatialInertia
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem

from ..core.model.lie import quat_to_rot
from ..core.model.params import ND, NU, NX, QuadrotorParams, check_state, hover_state
from ..core.model.state_maps import com_from_origin, origin_from_com
from ..core.validation import check_input, check_plant_extras

ExternallyAppliedSpatialForce = ExternallyAppliedSpatialForce_[float]


class _InputCheck(LeafSystem):
    """Validates inputs; outputs clipped thrust (4) and the disturbance as an applied spatial force."""

    def __init__(self, params: QuadrotorParams, body_index, com=None):
        super().__init__()
        self._com = np.zeros(3) if com is None else np.asarray(com, float).copy()
        self._lo, self._hi = float(params.u_min), float(params.u_max)
        self._body_index = body_index
        self._u_in = self.DeclareVectorInputPort("rotor_thrust", NU)
        self._d_in = self.DeclareVectorInputPort("disturbance_wrench", ND)
        self.DeclareVectorOutputPort("thrust", NU, self._calc_thrust)
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc_forces)

    def _calc_thrust(self, context, output: BasicVector):
        port = self._u_in
        if not port.HasValue(context):
            raise RuntimeError("DrakeQuadrotor: input port 'rotor_thrust' is not connected")
        u = check_input("rotor_thrust", port.Eval(context), NU)
        output.SetFromVector(np.clip(u, self._lo, self._hi))

    def _calc_forces(self, context, output):
        port = self._d_in
        d = check_input("disturbance_wrench", port.Eval(context), ND) if port.HasValue(context) \
            else np.zeros(ND)
        f = ExternallyAppliedSpatialForce()
        f.body_index = self._body_index
        f.p_BoBq_B = self._com.copy()
        f.F_Bq_W = SpatialForce(tau=d[3:], f=d[:3])
        output.set_value([f])


class _StateOut(LeafSystem):
    """Plant state [q (qw qx qy qz x y z), v (w_W, v_W)] -> [p_W, q_WB, v_B, w_B]."""

    def __init__(self, com=None):
        super().__init__()
        self._com = com
        self._in = self.DeclareVectorInputPort("plant_state", NX)
        self.DeclareVectorOutputPort("state", NX, self._calc)

    def _calc(self, context, output: BasicVector):
        s = self._in.Eval(context)
        output.SetFromVector(plant_to_x(s, self._com))


def plant_to_x(s, com=None) -> np.ndarray:
    """Drake free-body state (13) -> package state (13) (of the CoM frame if ``com`` (3) is given)."""
    s = np.asarray(s, dtype=float)
    q = s[0:4] / np.linalg.norm(s[0:4])
    R = quat_to_rot(q)
    Rt = R.T
    x = np.empty(NX)
    x[3:7] = q
    x[10:13] = Rt @ s[7:10]
    x[:3], x[7:10] = com_from_origin(s[4:7], R, Rt @ s[10:13], x[10:13], com)
    return x


def x_to_plant(x, com=None) -> np.ndarray:
    """Package state (13) -> Drake free-body state [q (qw qx qy qz x y z), v (w_W, v_W)].

    With ``com`` (3), x is the CoM frame's state and the result is the body origin's."""
    x = check_state(x)
    q = x[3:7] / np.linalg.norm(x[3:7])
    R = quat_to_rot(q)
    p_o, v_o = origin_from_com(x[:3], R, x[7:10], x[10:13], com)
    return np.concatenate([q, p_o, R @ x[10:13], R @ v_o])


class DrakeQuadrotor(Diagram):
    """MultibodyPlant quadrotor with ports ``rotor_thrust`` (4), ``disturbance_wrench`` (6), ``state`` (13)."""

    def __init__(self, params: QuadrotorParams, time_step: float = 1e-3, initial_state=None,
                 com_offset=None, thrust_gain=None):
        super().__init__()
        self.params = params

        com, gain = check_plant_extras(com_offset, thrust_gain)
        self._com = com if com is not None and np.any(com) else None
        gain = np.ones(4) if gain is None else gain
        if not (np.isfinite(time_step) and time_step >= 0):
            raise ValueError(f"time_step must be >= 0 [s] (0: continuous), got {time_step!r}")
        self.time_step = float(time_step)
        b = DiagramBuilder()
        plant = b.AddNamedSystem("plant", MultibodyPlant(self.time_step))
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -params.gravity])
        J = params.J
        inertia = RotationalInertia(J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2])
        body = plant.AddRigidBody("quadrotor", SpatialInertia.MakeFromCentralInertia(
            params.mass, np.zeros(3) if self._com is None else self._com, inertia))
        plant.Finalize()
        self._plant, self._body = plant, body
        self._check_layout(plant, body)
        inputs = b.AddNamedSystem("input_check", _InputCheck(params, body.index(), self._com))
        props = b.AddNamedSystem("propellers", Propeller([
            PropellerInfo(body.index(), RigidTransform(params.r[i]), float(gain[i]),
                          float(gain[i]) * params.yaw_signs[i] * params.kappa)
            for i in range(4)]))
        mux = b.AddNamedSystem("forces", ExternallyAppliedSpatialForceMultiplexer(2))
        out = b.AddNamedSystem("state_out", _StateOut(self._com))
        b.Connect(inputs.GetOutputPort("thrust"), props.get_command_input_port())
        b.Connect(plant.get_body_poses_output_port(), props.get_body_poses_input_port())
        b.Connect(props.get_spatial_forces_output_port(), mux.get_input_port(0))
        b.Connect(inputs.GetOutputPort("spatial_forces"), mux.get_input_port(1))
        b.Connect(mux.get_output_port(0), plant.get_applied_spatial_force_input_port())
        b.Connect(plant.get_state_output_port(), out.get_input_port(0))
        b.ExportInput(inputs.get_input_port(0), "rotor_thrust")
        b.ExportInput(inputs.get_input_port(1), "disturbance_wrench")
        b.ExportOutput(out.get_output_port(0), "state")
        b.BuildInto(self)
        x0 = hover_state() if initial_state is None else check_state(initial_state, "initial_state")
        s0 = x_to_plant(x0, self._com)
        plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform(Quaternion(s0[:4]), s0[4:7]))
        self._x0 = x0

    @staticmethod
    def _check_layout(plant, body):
        c = plant.CreateDefaultContext()
        q = np.array([0.5, 0.5, -0.5, 0.5])
        plant.SetFreeBodyPose(c, body, RigidTransform(Quaternion(q), [1.0, 2.0, 3.0]))
        plant.SetFreeBodySpatialVelocity(c, body, SpatialVelocity([4.0, 5.0, 6.0], [7.0, 8.0, 9.0]))
        s = plant.GetPositionsAndVelocities(c)
        want = np.concatenate([q, [1, 2, 3], [4, 5, 6], [7, 8, 9]])
        if not np.allclose(s, want):
            raise RuntimeError(f"unexpected MultibodyPlant free-body state layout {s} (expected {want})")

    @property
    def plant(self) -> MultibodyPlant:
        return self._plant

    @property
    def initial_state(self) -> np.ndarray:
        """The ``initial_state`` given to the constructor (13)."""
        return self._x0.copy()

    def set_initial_state(self, context, x) -> None:
        """Set the plant state in this diagram's context (or a root context containing it) to x (13)."""
        plant_context = self._plant_context(context, mutable=True)
        self._plant.SetPositionsAndVelocities(plant_context, x_to_plant(x, self._com))

    def get_state(self, context) -> np.ndarray:
        return plant_to_x(self._plant.GetPositionsAndVelocities(self._plant_context(context)), self._com)

    def _plant_context(self, context, mutable=False):
        """The plant's context from this diagram's own context or from a root context containing it."""
        try:
            self.ValidateContext(context)
        except RuntimeError:
            return (self._plant.GetMyMutableContextFromRoot(context) if mutable
                    else self._plant.GetMyContextFromRoot(context))
        return (self.GetMutableSubsystemContext(self._plant, context) if mutable
                else self.GetSubsystemContext(self._plant, context))
