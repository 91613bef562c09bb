"""Compiled per-step array work of the MuJoCo plant (``systems/mujoco_plant.py``), one call each
side of ``mj_step`` instead of a dozen numpy operations (the plant steps at every 1 ms tick, and
each numpy call from its Drake callback costs microseconds there). They act on MjData's arrays
only and import no simulator (``tests/test_architecture.py``).

Scratch-state bookkeeping (``synced``): the plant copies the Context's MuJoCo integration state
into a scratch MjData before each step (``mj_setState``, a plain copy of each state element) and
back after it (``mj_getState``). ``synced`` (n + 1) holds the last state vector copied back
(``synced[:n]``) and a flag ``synced[n]`` (1: the scratch MjData still holds exactly those bits,
nothing has written it since). When the flag is set and the Context's state is bit for bit
``synced[:n]``, ``mj_setState`` would copy every element onto itself: :func:`prepare_step` then
reports that it can be skipped. Anything else that writes the scratch MjData clears the flag.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .state_maps import free_joint_state_into


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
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


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def prepare_step(u, d_W, s, synced, ctrl, xfrc, body, warn) -> int:
    """:func:`load_step_inputs` if the scratch MjData already holds the state ``s`` (module
    docstring: flag set and ``s`` bitwise equal to ``synced[:n]``); returns its code (0: inputs
    written, 1 / 2: non-finite u / d_W). Returns 3 (nothing written) if it does not: the caller
    copies ``s`` in with ``mj_setState`` and calls :func:`load_step_inputs`. A return of 0 clears
    the flag (the caller steps the MjData next)."""
    n = s.shape[0]
    if synced[n] == 0.0:
        return 3
    a = s.view(np.int64)
    b = synced[:n].view(np.int64)
    for i in range(n):
        if a[i] != b[i]:
            return 3
    code = load_step_inputs(u, d_W, ctrl, xfrc, body, warn)
    if code == 0:
        synced[n] = 0.0
    return code


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def store_step_state(qpos, qvel, x, warn) -> bool:
    """x (13) into ``x`` from the stepped qpos / qvel of a free joint at the CoM
    (``state_maps.free_joint_state_into``); True if any warning counter is nonzero."""
    free_joint_state_into(qpos, qvel, x)
    for i in range(warn.shape[0]):
        if warn[i] != 0:
            return True
    return False


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def finish_step(qpos, qvel, x, warn, s, synced) -> bool:
    """:func:`store_step_state`; without a warning also records ``s`` (the state ``mj_getState``
    just copied out of the scratch MjData) in ``synced`` with the flag set (module docstring).
    True if any warning counter is nonzero (the flag stays clear)."""
    if store_step_state(qpos, qvel, x, warn):
        return True
    n = s.shape[0]
    a = s.view(np.int64)
    b = synced[:n].view(np.int64)
    for i in range(n):  # the bits (a NaN payload too), as the comparison in prepare_step
        b[i] = a[i]
    synced[n] = 1.0
    return False
