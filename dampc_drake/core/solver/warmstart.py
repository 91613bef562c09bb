"""Warm starts for receding-horizon use of IP-DDP.

The MPC runs every 2-5 ms on 50 ms knots, so the previous solution is shifted by the *fraction*
of a knot that elapsed (linear interpolation in time), not by whole knots.
Inputs, duals and slacks are interpolated; the last knot is held. The barrier parameter is
carried over (and floored, so the first iterations after a change can move).

Closed-loop warm start (``feedback_warm_start`` / ``feedback_rollout``; the MPC's
``MpcSettings.warm_start = "feedback"``), the standard one of DDP-based MPC: the previous plan's
states and its feedback gains K (E3 of ``core.solver.ipddp``, from the solve's last backward pass)
are shifted like the inputs, and at the next tick the shifted plan is rolled forward from the
new start state with ``u_k = clip(u_k^prev + K_k (x_k ⊖ x_k^prev), box)`` (the forward pass E6
with step size 0). Noise in the start state or in the held estimate then moves the warm start's
rollout back towards the previous plan instead of carrying it open loop, e.g. into an obstacle's
tightened margin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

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


@njit(cache=True, no_cfunc_wrapper=True)
def _shift_rows_into(Z, whole, f, out):
    """``shift_array`` of a 2-D float array Z by ``whole + f`` knots (0 <= f < 1, whole < N - 1) into
    out, in one compiled loop (the same arithmetic, so the same numbers); returns whether Z is
    finite."""
    N, m = Z.shape
    finite = True
    n = N - 1 - whole
    for k in range(N):
        for j in range(m):
            if not np.isfinite(Z[k, j]):
                finite = False
            if k < n:
                out[k, j] = (1.0 - f) * Z[whole + k, j] + f * Z[whole + k + 1, j]
            else:
                out[k, j] = Z[N - 1, j]
    return finite


@njit(cache=True, no_cfunc_wrapper=True)
def _shift_iterate(U, s, y, K, whole, f):
    """The four arrays of a warm start (U, s, y, K flattened to (N, nu ndx)) shifted in one call;
    also whether K is finite."""
    Un = np.empty(U.shape)
    sn = np.empty(s.shape)
    yn = np.empty(y.shape)
    Kn = np.empty(K.shape)
    _shift_rows_into(U, whole, f, Un)
    _shift_rows_into(s, whole, f, sn)
    _shift_rows_into(y, whole, f, yn)
    finite = _shift_rows_into(K, whole, f, Kn)
    return Un, sn, yn, Kn, finite


_NO_GAINS = np.empty((0, 0))


def shifted_warm_start(result: OcpResult, elapsed_s: float, knot_dt: float, mu_floor: float = 1e-6,
                       mu_cap: float | None = None) -> WarmStart:
    """Warm start for the next solve, ``elapsed_s`` after the one that produced ``result``: U, s, y
    and the gains K shifted (``shift_array``; K dropped if not finite), mu floored (and capped)."""
    if not (np.isfinite(elapsed_s) and elapsed_s >= 0):
        raise ValueError(f"elapsed time must be >= 0 [s], got {elapsed_s!r}")
    sh = elapsed_s / knot_dt
    R, K = result, result.K
    N = R.U.shape[0]
    arrays = (R.U, R.s, R.y) if K is None else (R.U, R.s, R.y, K)
    if math.isfinite(sh) and sh < N - 1 and all(a.dtype == np.float64 and a.ndim >= 2 and a.shape[0] == N
                                                for a in arrays):
        whole = int(sh)  # = floor(sh), sh >= 0
        U, s, y, Kn, finite = _shift_iterate(R.U, R.s, R.y, _NO_GAINS if K is None else K.reshape(N, -1), whole,
                                             float(sh - whole))
        K = None if K is None or not finite else Kn.reshape(K.shape)
    else:  # whole-horizon shifts, other dtypes (raises on a non-finite shift)
        U = shift_array(R.U, sh)
        s = shift_array(R.s, sh) if R.s.size else R.s.copy()
        y = shift_array(R.y, sh) if R.y.size else R.y.copy()
        if K is not None:  # the gains of the next solve's first optimality test (E7 of core.solver.ipddp)
            K = shift_array(K.reshape(K.shape[0], -1), sh).reshape(K.shape) if np.isfinite(K).all() else None
    mu = max(R.mu, mu_floor)
    if mu_cap is not None:
        mu = min(mu, mu_cap)
    return WarmStart(U=U, s=s, y=y, mu=mu, K=K)


@dataclass
class FeedbackWarmStart(WarmStart):
    """A ``WarmStart`` that also carries the previous plan's states and feedback gains, shifted like
    its inputs, for the closed-loop warm start (``feedback_rollout``). The solver reads only the
    ``WarmStart`` fields."""

    X_nom: np.ndarray | None = None  # (N+1, nx) previous plan's states at the new knots
    # K (WarmStart's field): (N, nu, ndx) previous plan's feedback gains at the new knots


def _normalise_quaternions(X: np.ndarray) -> np.ndarray:
    if X.shape[1] == 13:  # the quadrotor state (p, q, v_B, w_B): the interpolated q is re-normalised
        X[:, 3:7] /= np.linalg.norm(X[:, 3:7], axis=1, keepdims=True)
    return X


def feedback_warm_start(result: OcpResult, elapsed_s: float, knot_dt: float, mu_floor: float = 1e-6,
                        mu_cap: float | None = None) -> WarmStart:
    """``shifted_warm_start`` plus the plan's states and last backward-pass gains ``result.K``,
    shifted by the same fraction of a knot (a plain ``WarmStart`` when the result has no gains)."""
    w = shifted_warm_start(result, elapsed_s, knot_dt, mu_floor=mu_floor, mu_cap=mu_cap)
    if w.K is None:
        return w
    X = _normalise_quaternions(shift_array(np.asarray(result.X, float), elapsed_s / knot_dt))
    return FeedbackWarmStart(U=w.U, s=w.s, y=w.y, mu=w.mu, K=w.K, X_nom=X)


def feedback_rollout(ocp, U: np.ndarray, X_nom: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Closed-loop warm start (the DDP forward pass E6 of ``core.solver.ipddp`` with step size 0):
    from the OCP's start state ``ocp.x0``, ``u_k = clip(U_k + K_k (x_k ⊖ X_nom_k), box)``,
    ``x_{k+1} = f(x_k, u_k)`` with the OCP's own dynamics. Returns the inputs (N, nu); their
    open-loop rollout from ``ocp.x0`` is the closed-loop trajectory, so the solver starts from it.
    When the start state equals the plan's (``x_0 = X_nom_0``) and no input saturates this returns
    ``U`` unchanged. Falls back to ``U`` if the rollout stops being finite."""
    N = U.shape[0]
    lo, hi = ocp.input_bounds() if ocp.n_box else (np.full(U.shape[1], -np.inf), np.full(U.shape[1], np.inf))
    Uc = np.empty_like(U, dtype=float)
    x = np.asarray(ocp.x0, float)
    for k in range(N):
        dx = ocp.difference(X_nom[k], x)
        Uc[k] = np.clip(U[k] + K[k] @ dx, lo, hi)
        x = ocp.step(x, Uc[k])
        if not np.all(np.isfinite(x)):
            return np.array(U, dtype=float)
    return Uc
