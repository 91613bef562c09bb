"""MuJoCo quadrotor as a Drake LeafSystem (the reference plant).

Ports
-----
* input ``rotor_thrust`` (4) [N]: held over each step (zero-order hold). Values outside
  [u_min, u_max] are clipped by MuJoCo's ``ctrlrange`` (the state output reflects clipped thrusts).
* input ``disturbance_wrench`` (6): world force [N] and world torque [N m] at the CoM, written into
  ``xfrc_applied`` (overwritten every step). Unconnected means zero.
* output ``state`` (13): [p_W, q_WB (w x y z), v_B, w_B] with v_B = R^T (world linear velocity of
  qvel[0:3]) and w_B = qvel[3:6] (MuJoCo's free joint angular velocity is already in the body frame).

Model mismatch: ``com_offset`` (3) [m, body frame] puts the CoM away from the body origin (the rotor
sites stay at the geometric rotor positions); ``thrust_gain`` (4) scales each motor (see
``core.model.mjcf``). With a CoM offset c the ``state`` output (and ``set_initial_state``/``get_state``)
is the state of the CoM frame -- what the NDOB and the MPC model assume: p_W = p_origin + R c,
v_B = R^T v_origin_W + w_B x c (MuJoCo's free-joint qvel[0:3] is the world velocity of the body
origin). The disturbance wrench acts at the CoM (``xfrc_applied``). Without them (default) the
computations are exactly those of the nominal plant.

State
-----
Discrete group 0 is MuJoCo's full integration state ``mj_getState(..., mjSTATE_INTEGRATION)``
(time, qpos, qvel, act, warm start, ctrl, applied forces), updated by one periodic discrete event
every ``time_step``: copy the Context state into a scratch ``MjData`` (``mj_setState``), set ``ctrl``
and ``xfrc_applied`` from the inputs, ``mj_step``, copy back (``mj_getState``). The Context is the
only source of the state, so contexts clone, reset and re-simulate identically. The copy in is
skipped when it would change nothing: ``mj_setState`` only copies each state element, so when
the scratch MjData still holds, bit for bit, the state this system copied out at its last step
and the Context's state is that vector (the usual case: one Context stepping on), every element
would be copied onto itself (``core/model/plant_io.py``: ``prepare_step``; any other state, a
cloned or reset Context, or a scratch written by :meth:`mj_state_from_x`, is copied in).
Discrete group 1 is the 13-vector x of that MuJoCo state (:meth:`x_from_mj_state`), written by
the same update and by :meth:`set_initial_state`; the ``state`` output is that group itself (a
state output port: reading it runs no Python, which the closed loop does at every plant step
for the loggers, the NDOB, the MPC and L1). Group 1 is a function of group 0: set the state
through :meth:`set_initial_state`, not by writing group 0 alone.

Errors: a wrong-size or non-finite input raises ``ValueError`` naming the port and value; any MuJoCo
warning during a step (bad qacc, ...) raises ``RuntimeError`` instead of continuing silently.
"""
from __future__ import annotations

import mujoco
import numpy as np
from pydrake.systems.framework import LeafSystem

from ..core.model.lie import quat_to_rot
from ..core.model.mjcf import load_model
from ..core.model.plant_io import finish_step, load_step_inputs, prepare_step
from ..core.model.state_maps import com_from_origin, free_joint_state_into, origin_from_com
from ..core.validation import check_input
from ..core.model.params import ND, NU, NX, QuadrotorParams, check_state, hover_state
from ._context import own_context

_SIG = mujoco.mjtState.mjSTATE_INTEGRATION


class MujocoQuadrotor(LeafSystem):
    """MuJoCo reference plant; see the module docstring for ports and state."""

    def __init__(self, params: QuadrotorParams, time_step: float = 1e-3,
                 initial_state=None, integrator: str = "RK4", com_offset=None, thrust_gain=None):
        super().__init__()
        self.params = params
        self.time_step = float(time_step)
        self.model = load_model(self.params, self.time_step, integrator, com_offset, thrust_gain)
        self._com = None if com_offset is None or not np.any(np.asarray(com_offset, float)) \
            else np.asarray(com_offset, float).copy()
        self._data = mujoco.MjData(self.model)  # scratch: holds the Context's state for a step (module docstring)
        self._warn = self._data.warning.number  # view of the scratch warning counters
        # views of the scratch arrays the step reads and writes (they live as long as _data)
        self._qpos, self._qvel = self._data.qpos, self._data.qvel
        self._ctrl, self._xfrc = self._data.ctrl, self._data.xfrc_applied
        self._zero_wrench = np.zeros(ND)
        self._body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "quadrotor")
        self._nstate = mujoco.mj_stateSize(self.model, _SIG)
        self._iq = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_TIME)
        self._iv = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_TIME | mujoco.mjtState.mjSTATE_QPOS)
        # the state last copied out of the scratch MjData and a flag "the scratch still holds it"
        # (core/model/plant_io.py); clear until the first step
        self._synced = np.zeros(self._nstate + 1)
        assert self.model.nq == 7 and self.model.nv == 6 and self.model.nu == NU
        x0 = hover_state() if initial_state is None else initial_state
        self._x0 = check_state(x0, "initial_state")
        s0 = self.mj_state_from_x(x0)
        self._state_index = self.DeclareDiscreteState(s0)
        self._x_index = self.DeclareDiscreteState(self.x_from_mj_state(s0))  # group 1: x of group 0
        self._u_in = self.DeclareVectorInputPort("rotor_thrust", NU)
        self._d_in = self.DeclareVectorInputPort("disturbance_wrench", ND)
        self.DeclareStateOutputPort("state", self._x_index)
        self.DeclarePeriodicDiscreteUpdateEvent(self.time_step, 0.0, self._update)

    # --- state conversion -------------------------------------------------------------------
    def mj_state_from_x(self, x) -> np.ndarray:
        """MuJoCo integration-state vector for the 13-vector x (all forces/ctrl zero)."""
        x = check_state(x, "initial_state")
        q = x[3:7] / np.linalg.norm(x[3:7])
        d = self._data
        self._synced[-1] = 0.0  # the scratch MjData no longer holds the last stepped state
        mujoco.mj_resetData(self.model, d)
        R = quat_to_rot(q)
        # x is the CoM state; MuJoCo's free joint is at the body origin (core/model/state_maps.py)
        p_o, v_o = origin_from_com(x[:3], R, x[7:10], x[10:13], self._com)
        d.qpos[:3] = p_o
        d.qpos[3:7] = q
        d.qvel[:3] = R @ v_o
        d.qvel[3:6] = x[10:13]
        s = np.empty(self._nstate)
        mujoco.mj_getState(self.model, d, s, _SIG)
        return s

    def x_from_mj_state(self, s) -> np.ndarray:
        """13-vector state from a MuJoCo integration-state vector."""
        s = np.ascontiguousarray(s, dtype=float)
        qpos = s[self._iq:self._iq + 7]
        qvel = s[self._iv:self._iv + 6]
        x = np.empty(NX)
        self._x_into(qpos, qvel, x)
        return x

    def _x_into(self, qpos, qvel, x) -> None:
        """x (13) into ``x`` from MuJoCo's qpos (7) and qvel (6) (module docstring)."""
        free_joint_state_into(qpos, qvel, x)  # origin = CoM: com_from_origin would be the identity
        if self._com is not None:
            self._to_com(qpos, qvel, x)

    def _to_com(self, qpos, qvel, x) -> None:
        """Replace the position and body velocity of ``x`` (the free joint's, at the body origin)
        by the CoM's, for a CoM offset (module docstring; core/model/state_maps.py)."""
        R = quat_to_rot(np.ascontiguousarray(qpos[3:7]))
        x[:3], x[7:10] = com_from_origin(qpos[:3], R, R.T @ qvel[:3], x[10:13], self._com)

    @property
    def initial_state(self) -> np.ndarray:
        """The ``initial_state`` given to the constructor (13): the default context's state."""
        return self._x0.copy()

    def set_initial_state(self, context, x) -> None:
        """Set the plant state to the 13-vector x in this system's context or a root context containing it."""
        context = self._own(context, mutable=True)
        s = self.mj_state_from_x(x)
        context.SetDiscreteState(self._state_index, s)
        context.SetDiscreteState(self._x_index, self.x_from_mj_state(s))

    def get_state(self, context) -> np.ndarray:
        """The 13-vector state in this system's context (or a root context containing it): the
        ``state`` output."""
        context = self._own(context)
        return context.get_discrete_state(self._x_index).value().copy()

    def _own(self, context, mutable=False):
        return own_context(self, context, mutable)

    # --- Drake callbacks --------------------------------------------------------------------
    def _update(self, context, discrete_state):
        # The ports fix the sizes; the compiled helpers (core/model/plant_io.py) check finiteness,
        # write ctrl / xfrc_applied / the warning counters and read x back, in one call each.
        try:
            u = self._u_in.Eval(context)
        except RuntimeError:
            if not self._u_in.HasValue(context):
                raise RuntimeError("MujocoQuadrotor: input port 'rotor_thrust' is not connected") from None
            raise
        try:
            d_W = self._d_in.Eval(context)
        except RuntimeError:  # unconnected: zero wrench
            if self._d_in.HasValue(context):
                raise
            d_W = self._zero_wrench
        m, d = self.model, self._data
        # Drake hands the update its output already holding the Context's discrete state
        # (System::CalcDiscreteVariableUpdate copies it in first): s is the state to step from, and
        # a writable view of where the stepped state goes
        s = discrete_state.get_mutable_value(self._state_index)
        bad = prepare_step(u, d_W, s, self._synced, self._ctrl, self._xfrc, self._body, self._warn)
        if bad == 3:  # the scratch MjData does not hold s (module docstring): copy it in
            mujoco.mj_setState(m, d, s, _SIG)
            bad = load_step_inputs(u, d_W, self._ctrl, self._xfrc, self._body, self._warn)
        if bad:  # raises (ValueError naming the port and value)
            check_input("rotor_thrust", u, NU) if bad == 1 else check_input("disturbance_wrench", d_W, ND)
        mujoco.mj_step(m, d)
        mujoco.mj_getState(m, d, s, _SIG)
        x = discrete_state.get_mutable_value(self._x_index)
        if finish_step(self._qpos, self._qvel, x, self._warn, s, self._synced):
            warn = [(mujoco.mjtWarning(i).name, int(n)) for i, n in enumerate(self._warn) if n]
            raise RuntimeError(f"MuJoCo warning(s) {warn} at t={context.get_time():.6g} with "
                               f"rotor_thrust={u}, disturbance_wrench={d_W}")
        if self._com is not None:  # finish_step wrote the free joint's x
            self._to_com(self._qpos, self._qvel, x)
