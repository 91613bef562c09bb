"""Drake adapter of the L1 adaptive augmentation (``core.control.l1``): the inner loop of L1-NMPC.

Ports::

    plant_state (13) --+                         +--> rotor_thrust (4)       [N]
                       +--> L1AugmentationSystem +--> matched_estimate (4)   [N, N m] filtered (T, tau)
    mpc_input   (4)  --+                         +--> sigma_hat (6)          raw (T, tau_xyz, f_x, f_y)
                                                 +--> skipped_updates (1)    non-finite inputs in a row

* One periodic discrete update every ``l1.Ts`` seconds (offset ``offset``, default 0) runs
  ``L1Augmentation.update`` on the inputs and stores the whole L1 state (21 numbers) in the
  Context's discrete group 0, and its output rotor thrusts (``IDX_U``) again in group 1, which
  the ``rotor_thrust`` port outputs as it is (a state output port: the plant reads it at every
  step without a Python call). Outputs read only that state: zero-order hold, no direct
  feedthrough, no algebraic loop with the plant or the MPC. Group 1 is a copy of part of
  group 0: set the state through :meth:`set_initial_state`.
* Events at one tick read the pre-tick Context: the update sees the MPC input the MPC output
  before the tick, and whatever ``plant_state`` the plant outputs before its own update at that
  tick. The predictor assumes the rotor thrusts it output at its previous update were applied
  between the two plant states it measured. With a discrete plant stepping at offset 0 and
  ``Ts`` equal to its step, ``offset = plant_step / 2`` makes that exact (the update then sees the
  freshly stepped state and its output is the one the plant's next step integrates); with
  offset 0 the plant applies each output one plant step later than the predictor assumes,
  which the low-pass filter tolerates (omega_c * delay = 0.05 rad at the defaults).
* Non-finite ``plant_state`` or ``mpc_input``: the update is skipped -- the last rotor thrusts
  are held (they are within [u_min, u_max]), the estimate is frozen, and ``skipped_updates``
  counts it; the next finite sample re-synchronises the predictor. The simulation never raises.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ..core.control.l1 import IDX_FILT, IDX_SIGMA, IDX_SKIPPED, IDX_U, L1_STATE_SIZE, L1Augmentation, L1Params
from ..core.model.params import NU, NX, QuadrotorParams, hover_state
from ._context import own_context


class L1AugmentationSystem(LeafSystem):
    """Sampled L1 augmentation: MPC rotor thrusts in, augmented rotor thrusts out (see module doc)."""

    def __init__(self, params: QuadrotorParams, l1: L1Params | None = None,
                 initial_state=None, offset: float = 0.0):
        super().__init__()
        self.aug = L1Augmentation(params, l1)
        self.params, self.l1 = self.aug.params, self.aug.l1
        if not (np.isfinite(offset) and offset >= 0):
            raise ValueError(f"offset must be >= 0 [s], got {offset!r}")
        x0 = hover_state() if initial_state is None else initial_state
        self._s0 = self.aug.initial(x0)
        self._x_in = self.DeclareVectorInputPort("plant_state", NX)
        self._u_in = self.DeclareVectorInputPort("mpc_input", NU)
        self._index = self.DeclareDiscreteState(BasicVector(self._s0))
        self._u_index = self.DeclareDiscreteState(BasicVector(self._s0[IDX_U]))  # group 1: s[IDX_U]
        self.DeclarePeriodicDiscreteUpdateEvent(self.l1.Ts, float(offset), self._update)
        deps = {self.discrete_state_ticket(self._index)}
        self.DeclareStateOutputPort("rotor_thrust", self._u_index)
        self.DeclareVectorOutputPort("matched_estimate", 4, self._out(IDX_FILT), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("sigma_hat", 6, self._out(IDX_SIGMA), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("skipped_updates", 1, self._out(slice(IDX_SKIPPED, IDX_SKIPPED + 1)),
                                     prerequisites_of_calc=deps)

    def _out(self, idx):
        def calc(context, output: BasicVector):
            output.SetFromVector(context.get_discrete_state(self._index).get_value()[idx])
        return calc

    def _update(self, context, discrete_state):
        xp, up = self._x_in, self._u_in
        try:  # the ports fix the sizes (float64): the core update without its checks, from the
            # update's output, which Drake pre-fills with the Context's state (a read-only view)
            s_next = self.aug.update_unchecked(discrete_state.get_value(self._index), xp.Eval(context),
                                               up.Eval(context))
        except RuntimeError:
            if not xp.HasValue(context) or not up.HasValue(context):
                raise RuntimeError("L1AugmentationSystem: input ports 'plant_state' and 'mpc_input' must be "
                                   "connected") from None
            raise
        discrete_state.set_value(self._index, s_next)
        discrete_state.set_value(self._u_index, s_next[IDX_U])

    def set_initial_state(self, context, x, u0=None) -> None:
        """Reset the L1 state (this system's context or a root context containing it) to rest on x (13)."""
        context = self._own(context, mutable=True)
        s = self.aug.initial(x, u0)
        context.SetDiscreteState(self._index, s)
        context.SetDiscreteState(self._u_index, s[IDX_U])

    def get_l1_state(self, context) -> np.ndarray:
        """The L1 state vector (21,) in this system's context (or a root context containing it)."""
        return np.array(self._own(context).get_discrete_state(self._index).get_value())

    def _own(self, context, mutable=False):
        return own_context(self, context, mutable)

    @property
    def state_size(self) -> int:
        return L1_STATE_SIZE
