"""MPC as a sampled Drake system (vanilla MPC, Problem 1, or DA-MPC, Problem 2).

Ports
-----
inputs:  ``plant_state`` (13); DA-MPC only: ``nominal_state`` (13, the NDOB's x_n) and
         ``disturbance_estimate`` (6, body frame, eq. 46 coordinates).
outputs: ``rotor_thrust`` (4, zero-order hold of the last solve), ``predicted_state`` (13, the
         model's prediction x_p of the state one MPC period after the last solve, eq. 40),
         ``solver_stats`` (6: status code (see ``core.control.mpc.STATUS_CODES``), iterations, solve wall
         time [s], cost, 1 if the closed-loop fallback was applied, 1 if the tick solved cold
         after discarding its warm start), ``predicted_trajectory`` ((N+1) * 13: the last solve's predicted states
         at the knots, row-major, NaN after a failed solve).

State (all in the Context): discrete groups ``u`` (4), ``x_pred`` (13), ``stats`` (6); abstract
state: the ``WarmStart`` (inputs, duals, slacks, barrier parameter), replaced at every tick (in a
holder that Context clones share: the warm start is never mutated, so it is not copied).
An initialization event computes a converged cold plan from the initial plant state, so the
first periodic solve is warm-started (a real vehicle plans before it takes off).
One periodic unrestricted update at ``settings.period`` computes all of them; outputs only read
state (no direct feedthrough, no algebraic loop). Events at one tick read the pre-tick Context,
so with the default offset of half a plant step the MPC sees the plant state and the NDOB's
nominal state of the same physical instant.

Recovery (``core.control.mpc``): an invalid solve is followed by a cold restart; while no valid plan
exists the closed-loop fallback (LQR about hover at the reference, from the measured plant
state) is applied. Status, fallback and cold-restart flags go to ``solver_stats``; a ``logging``
warning is emitted when the controller enters or leaves the fallback.
"""
from __future__ import annotations

import logging

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ..core.control.mpc import STATUS_CODES, MpcController
from ..core.model.params import ND, NX

LOG = logging.getLogger("dampc_drake.mpc")


class _Held:
    """The abstract state's value: a ``WarmStart``, which the MPC replaces and never mutates
    (``core.solver.ipddp.WarmStart``). Drake deep-copies abstract state at every unrestricted
    update and Context clone; a copy of this holder is the holder itself, so clones share the
    (immutable) warm start instead of copying its arrays twice per MPC tick."""

    __slots__ = ("warm",)

    def __init__(self, warm):
        self.warm = warm

    def __deepcopy__(self, memo):
        return self

    def __copy__(self):
        return self


class MpcSystem(LeafSystem):
    def __init__(self, controller: MpcController, offset: float = 0.0, state_time_shift: float = 0.0):
        """``state_time_shift`` [s]: the physical time of the plant state read at an event is the
        event time plus this (half a plant step in the closed loop, whose plant steps at integer
        multiples of its period); the reference is evaluated at that physical time."""
        super().__init__()
        if not (np.isfinite(offset) and offset >= 0 and np.isfinite(state_time_shift)):
            raise ValueError(f"offset must be >= 0 and state_time_shift finite, got {offset!r}, {state_time_shift!r}")
        self.state_time_shift = float(state_time_shift)
        self.controller = controller
        S = controller.settings
        self.is_da = S.mode == "da"
        self._plant_state = self.DeclareVectorInputPort("plant_state", NX)
        self._nominal_state = self._disturbance = None  # DA-MPC only
        if self.is_da:
            self._nominal_state = self.DeclareVectorInputPort("nominal_state", NX)
            self._disturbance = self.DeclareVectorInputPort("disturbance_estimate", ND)
        hover = controller.safe_input(None)
        self._iu = self.DeclareDiscreteState(hover)
        self._ix = self.DeclareDiscreteState(np.full(NX, np.nan))
        self._is = self.DeclareDiscreteState(np.array([-1.0, 0.0, 0.0, np.nan, 0.0, 0.0]))
        self._iw = self.DeclareAbstractState(AbstractValue.Make(_Held(controller.initial_warm_start())))
        self._ntraj = (S.N + 1) * NX
        self._no_traj = np.full(self._ntraj, np.nan)  # the trajectory after a failed solve (copied by set_value)
        self._it = self.DeclareDiscreteState(self._no_traj)
        self.DeclareStateOutputPort("rotor_thrust", self._iu)
        self.DeclareStateOutputPort("predicted_state", self._ix)
        self.DeclareStateOutputPort("solver_stats", self._is)
        self.DeclareStateOutputPort("predicted_trajectory", self._it)
        self.DeclarePeriodicUnrestrictedUpdateEvent(S.period, offset, self._update)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)

    def _initialize(self, context, state):
        """Simulator initialisation: a converged cold solve from the plant state (x_n = x_r and
        d_hat = 0 at that instant), stored as the warm start and the first input."""
        x0 = self._plant_state.Eval(context)
        step = self.controller.initial_plan(x0, context.get_time() + self.state_time_shift)
        if step.status in ("unsafe_state", "failed"):
            LOG.warning("MPC initial plan: %s; starting from hover", step.status)
            return
        state.get_mutable_discrete_state(self._iu).set_value(step.u)
        state.get_mutable_abstract_state(self._iw).set_value(_Held(step.warm))

    def _update(self, context, state):
        # one DiscreteValues handle for reading and writing (this runs at the MPC rate; every
        # pydrake call from here costs microseconds)
        t = context.get_time() + self.state_time_shift
        x_meas = self._plant_state.Eval(context)
        d_hat = None
        if self.is_da:
            x_start = self._nominal_state.Eval(context)
            d_hat = self._disturbance.Eval(context)
        else:
            x_start = x_meas
        warm = context.get_abstract_state(self._iw).get_value().warm
        # Drake hands the update its output already holding the Context's state
        # (System::CalcUnrestrictedUpdate copies it in first): the last input and stats are read
        # from there, before anything is written to it below
        out = state.get_mutable_discrete_state()
        last_u = out.value(self._iu)
        prev = out.value(self._is)
        step = self.controller.step(x_start, t, warm, last_u=last_u, d_hat_B=d_hat, x_meas=x_meas)
        code = STATUS_CODES[step.status]
        if (code >= 3 and prev[0] != code) or (step.fallback and not prev[4]):
            what = "closed-loop fallback (LQR about hover), cold restarts until a valid plan" if step.fallback \
                else f"holding input {np.round(step.u, 3)}"
            LOG.warning("MPC at t=%.4f s: %s; %s", t, step.status, what)
        elif prev[4] and not step.fallback:
            LOG.warning("MPC at t=%.4f s: valid plan again (%s); fallback off", t, step.status)
        out.set_value(self._iu, step.u)
        out.set_value(self._ix, step.x_pred)
        out.set_value(self._is, np.array([code, step.iterations, step.solve_time_s, step.cost, float(step.fallback),
                                          float(step.cold_restart)]))
        out.set_value(self._it, self._no_traj if step.X is None else np.asarray(step.X, float).ravel())
        state.get_mutable_abstract_state(self._iw).set_value(_Held(step.warm))
