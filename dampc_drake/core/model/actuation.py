"""Compiled per-step kernels of the realistic loop's actuation path (``dampc_drake/realism.py``):
the compute-latency buffer and the first-order rotor lag of ``systems/realism_systems.py``, which
run at every plant step. Each is the numpy code it replaces, operation for operation (the same
numbers bit for bit; ``tests/test_realism.py``).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def latency_tick(s, cap, k, push, n, u) -> bool:
    """One plant step ``k`` of the latency buffer's state ``s`` = [output (4), ``cap`` slots of
    (compute step, release step, u (4))], in place (``systems/realism_systems.LatencyBuffer``).

    ``push``: store ``u`` in the first free slot (compute step < 0; none free: the oldest) with
    release step k + n. Then release the newest slot that is due (release step <= k): output = its
    u, and that slot and every older one are emptied (-1). Returns whether an input was released."""
    if push:
        j = -1
        for i in range(cap):
            if s[4 + 6 * i] < 0:
                j = i
                break
        if j < 0:  # argmin: the first of the oldest
            j = 0
            for i in range(1, cap):
                if s[4 + 6 * i] < s[4 + 6 * j]:
                    j = i
        r = 4 + 6 * j
        s[r] = k
        s[r + 1] = k + n
        for m in range(4):
            s[r + 2 + m] = u[m]
    j = -1
    for i in range(cap):  # the due slot with the largest compute step (the first one on ties)
        r = 4 + 6 * i
        if s[r] >= 0 and s[r + 1] <= k and (j < 0 or s[r] > s[4 + 6 * j]):
            j = i
    if j < 0:
        return False
    rj = 4 + 6 * j
    for m in range(4):
        s[m] = s[rj + 2 + m]
    c = s[rj]
    for i in range(cap):
        r = 4 + 6 * i
        if s[r] <= c:
            for m in range(6):
                s[r + m] = -1.0
    return True


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def rotor_lag_into(T, u, alpha, u_min, u_max, out) -> None:
    """out = T + alpha (clip(u, u_min, u_max) - T), with numpy's float clip (a NaN stays NaN;
    max then min as ``a > b ? a : b`` / ``a < b ? a : b``)."""
    for i in range(T.shape[0]):
        v = u[i]
        if not np.isnan(v):
            v = v if v > u_min else u_min
        if not np.isnan(v):
            v = v if v < u_max else u_max
        out[i] = T[i] + alpha * (v - T[i])
