"""Compiled per-step array work of the MuJoCo plant (``systems/mujoco_plant.py``), one call each
side of ``mj_step`` instead of a dozen numpy operations (the plant steps at every 1 ms tick, and
each numpy call from its Drake callback costs microseconds there). They act on MjData's arrays
only and import no simulator (``tests/test_architecture.py``).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .state_maps import free_joint_state_into


@njit(cache=True, no_cfunc_wrapper=True)
def load_step_inputs(u, d_W, ctrl, xfrc, body, warn) -> int:
    """Write the step's inputs: ``ctrl = u``, ``xfrc`` (nbody, 6) zero except row ``body`` = d_W,
    the warning counters ``warn`` zero. Returns 0, or 1 / 2 (nothing written) if u / d_W has a
    non-finite entry: the caller then raises naming the port and value."""
    for i in range(u.shape[0]):
        if not np.isfinite(u[i]):
            return 1
    for i in range(d_W.shape[0]):
        if not np.isfinite(d_W[i]):
            return 2
    for i in range(u.shape[0]):
        ctrl[i] = u[i]
    for b in range(xfrc.shape[0]):
        for j in range(xfrc.shape[1]):
            xfrc[b, j] = d_W[j] if b == body else 0.0
    for i in range(warn.shape[0]):
        warn[i] = 0
    return 0


@njit(cache=True, no_cfunc_wrapper=True)
def store_step_state(qpos, qvel, x, warn) -> bool:
    """x (13) into ``x`` from the stepped qpos / qvel of a free joint at the CoM
    (``state_maps.free_joint_state_into``); True if any warning counter is nonzero."""
    free_joint_state_into(qpos, qvel, x)
    for i in range(warn.shape[0]):
        if warn[i] != 0:
            return True
    return False
