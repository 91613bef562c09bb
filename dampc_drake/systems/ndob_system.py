"""The NDOB as a sampled Drake system (thin wrapper around :mod:`dampc_drake.core.estimation.ndob`).

``NdobSystem`` (quadrotor)
--------------------------
* input ``plant_state`` (13): measured real state x_r = [p_W, q_WB, v_B, w_B];
* input ``applied_input`` (4): rotor thrusts [N] applied to the plant;
* output ``disturbance_estimate`` (6): d_hat, body-frame generalized force of eq. 46 [N, N m];
* output ``disturbance_estimate_world`` (6): d_hat rotated to the world frame with the *nominal*
  attitude q_n (the body frame in which d_hat acts on the nominal model; q_n ~ q_r);
* output ``nominal_state`` (13): x_n (the DA-MPC starts its OCP from it, eq. 37c);
* output ``observer_state`` (19): the state [x_n, d_hat] itself (no Python callback; the closed
  loop logs it and derives ``x_nominal`` and ``d_hat_world`` from it after the run).

State: one discrete group of 19 = [x_n (13), d_hat (6)]. Outputs read only that state.

Events: a periodic discrete update every ``ndob.dt`` (1 kHz default) with offset ``offset``
(default ``ndob.dt``: the first update is at t = dt), computing ``(x_n, d_hat) <- QuadrotorNdob.update(x_n, d_hat, x_r, u)``.
Drake events at one tick all read the pre-tick context: the plant's state output is x_r(t_k) and a
sampled controller's output is the u it applied over [t_{k-1}, t_k), which is exactly what the core
update expects (nominal step over the last period, then compare at t_k). Likewise, a controller
ticking at t_k reads the estimate of t_{k-1}. This alignment is exact for a plant updating at
offset 0 with period dt and the default offset. The closed loop (``dampc_drake.closed_loop``) uses
offset 0.25 dt with controllers at 0.5 dt / 0.75 dt: the observer event at (k + 0.25) dt then reads
the plant state of (k + 1) dt and the input the plant applied over [k dt, (k + 1) dt] (controllers
only change their outputs at later offsets), so the alignment is exact there too
(``tests/test_closed_loop.py`` checks x_n == x_r with no disturbance). An offset that puts the
observer *after* a controller in the same plant step would make it see an input change one step
early (a transient in d_hat of about -a B du per channel, a = dt (K_i + 1/gamma^2) / M_i).

Initialisation: an initialization event sets x_n = plant_state, d_hat = 0 when the Simulator is
initialised (``initialize_from_plant=True``); :meth:`set_initial_state` does the same by hand.

Bad measurements: if ``plant_state`` or ``applied_input`` contains a non-finite value at an update,
the update holds the previous x_n and d_hat (nothing NaN propagates into the state; the observer
resumes from where it was when the measurement is finite again). The same holds if the nominal step
itself produced non-finite numbers.

``EulerLagrangeNdobSystem``: the same for :class:`~dampc_drake.core.estimation.ndob_generic.EulerLagrangeNdob`
(ports ``plant_state`` (nq + nv), ``applied_input`` (nu), outputs ``disturbance_estimate`` (nv,
generalized forces) and ``nominal_state`` (nq + nv)).
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from ..core.estimation.ndob import NdobParams, QuadrotorNdob, body_to_world_unchecked, ndob_tick_kernel
from ..core.estimation.ndob_generic import EulerLagrangeNdob
from ..core.model.params import QuadrotorParams


class _NdobSystemBase(LeafSystem):
    def __init__(self, observer, nx: int, nu: int, nd: int, initialize_from_plant: bool,
                 offset: float | None = None):
        super().__init__()
        self.observer = observer
        self.nx, self.nu, self.nd = nx, nu, nd
        init = np.zeros(nx + nd)
        self._state_index = self.DeclareDiscreteState(init)
        self._x_port = self.DeclareVectorInputPort("plant_state", nx)
        self._u_port = self.DeclareVectorInputPort("applied_input", nu)
        self.DeclareVectorOutputPort("disturbance_estimate", nd, self._calc_estimate,
                                     prerequisites_of_calc={self.xd_ticket()})
        dt = observer.ndob.dt
        offset = dt if offset is None else float(offset)
        if not (np.isfinite(offset) and offset >= 0):
            raise ValueError(f"offset must be a finite number >= 0 [s], got {offset!r}")
        self.offset = offset
        self.DeclarePeriodicDiscreteUpdateEvent(dt, offset, self._update)
        if initialize_from_plant:
            self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

    # --- helpers ---------------------------------------------------------------------------------
    def _split(self, context):
        s = context.get_discrete_state(self._state_index).value()
        return s[:self.nx].copy(), s[self.nx:].copy()

    def get_nominal_state(self, context) -> np.ndarray:
        return self._split(context)[0]

    def get_estimate(self, context) -> np.ndarray:
        return self._split(context)[1]

    def set_initial_state(self, context, x_r) -> None:
        """x_n = x_r, d_hat = 0 in this system's context."""
        x_n, d = self.observer.initial(x_r)
        context.SetDiscreteState(self._state_index, np.concatenate([x_n, d]))

    # --- callbacks -------------------------------------------------------------------------------
    def _calc_estimate(self, context, output: BasicVector):
        output.SetFromVector(self._split(context)[1])

    def _calc_nominal(self, context, output: BasicVector):
        output.SetFromVector(self._split(context)[0])

    def _initialize(self, context, discrete_state):
        x_r = np.asarray(self._x_port.Eval(context), dtype=float)
        if not np.all(np.isfinite(x_r)):
            return EventStatus.Failed(self, f"plant_state is non-finite at initialisation: {x_r}")
        x_n, d = self.observer.initial(self._clean(x_r))
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(np.concatenate([x_n, d]))
        return EventStatus.Succeeded()

    def _clean(self, x_r):
        return x_r

    def _update(self, context, discrete_state):
        # The ports fix the sizes and Eval returns fresh float64 arrays, so the only check left per
        # tick is finiteness (the documented hold); one copy of the state gives writable views.
        s = np.array(context.get_discrete_state(self._state_index).value())
        x_r = self._x_port.Eval(context)
        u = self._u_port.Eval(context)
        if not (np.isfinite(x_r).all() and np.isfinite(u).all()):
            return EventStatus.DidNothing()  # hold x_n and d_hat (module docstring)
        x1, d1 = self._step(s[:self.nx], s[self.nx:], self._clean_inplace(x_r), u)
        if not (np.isfinite(x1).all() and np.isfinite(d1).all()):
            return EventStatus.DidNothing()
        s[:self.nx] = x1
        s[self.nx:] = d1
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(s)
        return EventStatus.Succeeded()

    def _clean_inplace(self, x_r):
        """``_clean`` on an array this system owns (may modify it)."""
        return self._clean(x_r)


class NdobSystem(_NdobSystemBase):
    """Quadrotor NDOB LeafSystem; see the module docstring for ports, state and events."""

    def __init__(self, params: QuadrotorParams, ndob: NdobParams | None = None,
                 initialize_from_plant: bool = True, offset: float | None = None):
        obs = QuadrotorNdob(params, ndob)
        super().__init__(obs, 13, 4, 6, initialize_from_plant, offset)
        self.DeclareVectorOutputPort("disturbance_estimate_world", 6, self._calc_world,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("nominal_state", 13, self._calc_nominal,
                                     prerequisites_of_calc={self.xd_ticket()})
        # the whole state [x_n, d_hat] (19) without a Python callback: what the closed loop logs
        self.DeclareStateOutputPort("observer_state", self._state_index)
        # fixed port order: plant_state, applied_input | disturbance_estimate, ..._world, nominal_state,
        # observer_state
        self._kernel_args = obs.kernel_args

    def _update(self, context, discrete_state):
        # One compiled call per tick (core.estimation.ndob.ndob_tick_kernel): the finiteness checks
        # of the documented hold, the quaternion normalisation of ``_clean`` (nq = -1: the norm
        # computed in the kernel, ``quaternion_norm``, with the arithmetic of ``_clean``) and the update, written in
        # place into the update's output (Drake fills it with the current state first, so a
        # rejected tick leaves x_n and d_hat as they were). None is pydrake's Succeeded.
        if ndob_tick_kernel(discrete_state.get_mutable_value(self._state_index), self._x_port.Eval(context),
                            self._u_port.Eval(context), -1.0, *self._kernel_args):
            return EventStatus.DidNothing()  # hold x_n and d_hat (module docstring)

    def _clean(self, x_r):
        return self._clean_inplace(x_r.copy())

    def _clean_inplace(self, x_r):
        # the norm of ``quaternion_norm`` (the sum of squares in index order, every product rounded:
        # the same on every host), in Python floats: no compiled entry point to build at the first run
        a, b, c, d = x_r[3:7].tolist()
        x_r[3:7] /= math.sqrt(a * a + b * b + c * c + d * d)
        return x_r

    def _step(self, x_n, d_hat, x_r, u):
        return self.observer.update_unchecked(x_n, d_hat, x_r, u)

    def _calc_world(self, context, output: BasicVector):
        s = context.get_discrete_state(self._state_index).value()
        output.SetFromVector(body_to_world_unchecked(s[13:19], s[3:7]))


class EulerLagrangeNdobSystem(_NdobSystemBase):
    """Generic NDOB LeafSystem around ``EulerLagrangeNdob(dynamics, ndob, integrator)``."""

    def __init__(self, dynamics, ndob: NdobParams, integrator: str = "euler",
                 initialize_from_plant: bool = True, offset: float | None = None):
        obs = EulerLagrangeNdob(dynamics, ndob, integrator)
        super().__init__(obs, obs.nx, obs.nu, obs.nv, initialize_from_plant, offset)
        self.DeclareVectorOutputPort("nominal_state", obs.nx, self._calc_nominal,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _step(self, x_n, d_hat, x_r, u):
        return self.observer.update(x_n, d_hat, x_r, u)
