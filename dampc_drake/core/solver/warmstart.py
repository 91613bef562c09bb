"""Warm starts for receding-horizon use of IP-DDP.

The MPC runs every 2-5 ms on 50 ms knots, so the previous solution is shifted by the *fraction*
of a knot that elapsed (linear interpolation in time), not by whole knots.
Inputs, duals and slacks are interpolated; the last knot is held. The barrier parameter is
carried over (and floored, so the first iterations after a change can move).
"""
from __future__ import annotations

import numpy as np

from .ipddp import WarmStart
from .ocp import OcpResult


def shift_array(Z: np.ndarray, shift_knots: float) -> np.ndarray:
    """Z (N, m) sampled at knots 0..N-1; return Z at knots shift, 1 + shift, ... (held at the end)."""
    if not (np.isfinite(shift_knots) and shift_knots >= 0):
        raise ValueError(f"shift must be a finite number of knots >= 0, got {shift_knots!r}")
    N = Z.shape[0]
    whole = int(np.floor(shift_knots))
    f = float(shift_knots - whole)
    if whole >= N - 1:
        return np.repeat(Z[-1:], N, axis=0)
    out = np.empty_like(Z, dtype=float)
    n = N - 1 - whole  # knots k with k + whole + 1 <= N - 1: interpolate
    out[:n] = (1.0 - f) * Z[whole:whole + n] + f * Z[whole + 1:whole + 1 + n]
    out[n:] = Z[-1]
    return out


def shifted_warm_start(result: OcpResult, elapsed_s: float, knot_dt: float, mu_floor: float = 1e-6,
                       mu_cap: float | None = None) -> WarmStart:
    """Warm start for the next solve, ``elapsed_s`` after the one that produced ``result``."""
    if not (np.isfinite(elapsed_s) and elapsed_s >= 0):
        raise ValueError(f"elapsed time must be >= 0 [s], got {elapsed_s!r}")
    sh = elapsed_s / knot_dt
    U = shift_array(result.U, sh)
    s = shift_array(result.s, sh) if result.s.size else result.s.copy()
    y = shift_array(result.y, sh) if result.y.size else result.y.copy()
    mu = max(result.mu, mu_floor)
    if mu_cap is not None:
        mu = min(mu, mu_cap)
    return WarmStart(U=U, s=s, y=y, mu=mu)
