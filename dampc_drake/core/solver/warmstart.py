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

import dataclasses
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


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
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


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _shift_iterate_into(U, s, y, K, whole, f, Un, sn, yn, Kn):
    """The four arrays of a warm start (U, s, y, K flattened to (N, nu ndx)) shifted in one call
    into Un, sn, yn, Kn (allocated by the caller: cheaper than returning four new arrays from
    compiled code); returns whether K is finite."""
    _shift_rows_into(U, whole, f, Un)
    _shift_rows_into(s, whole, f, sn)
    _shift_rows_into(y, whole, f, yn)
    return _shift_rows_into(K, whole, f, Kn)


_NO_GAINS = np.empty((0, 0))
#: WarmStart's fields with their defaults (all immutable: None / NaN)
_WARM_DEFAULTS = {f.name: f.default for f in dataclasses.fields(WarmStart) if f.default is not dataclasses.MISSING}
assert not hasattr(WarmStart, "__post_init__") and all(f.default_factory is dataclasses.MISSING
                                                       for f in dataclasses.fields(WarmStart))
_F64 = np.dtype(np.float64)


def shifted_warm_start(result: OcpResult, elapsed_s: float, knot_dt: float, mu_floor: float = 1e-6,
                       mu_cap: float | None = None) -> WarmStart:
    """Warm start for the next solve, ``elapsed_s`` after the one that produced ``result``: U, s, y
    and the gains K shifted (``shift_array``; K dropped if not finite), mu floored (and capped)."""
    if not (math.isfinite(elapsed_s) and elapsed_s >= 0):
        raise ValueError(f"elapsed time must be >= 0 [s], got {elapsed_s!r}")
    sh = elapsed_s / knot_dt
    R, K = result, result.K
    U0, s0, y0 = R.U, R.s, R.y
    N = U0.shape[0]
    f64 = _F64
    if math.isfinite(sh) and sh < N - 1 and U0.dtype == f64 and s0.dtype == f64 and y0.dtype == f64 \
            and U0.ndim >= 2 and s0.ndim >= 2 and y0.ndim >= 2 and s0.shape[0] == N and y0.shape[0] == N \
            and (K is None or (K.dtype == f64 and K.ndim >= 2 and K.shape[0] == N)):
        whole = int(sh)  # = floor(sh), sh >= 0
        empty = np.empty
        U, s, y = empty(U0.shape), empty(s0.shape), empty(y0.shape)
        if K is None:
            _shift_iterate_into(U0, s0, y0, _NO_GAINS, whole, float(sh - whole), U, s, y, _NO_GAINS)
        else:
            Kn = empty(K.shape)
            finite = _shift_iterate_into(U0, s0, y0, K.reshape(N, -1), whole, float(sh - whole), U, s, y,
                                         Kn.reshape(N, -1))
            K = Kn if finite else None
    else:  # whole-horizon shifts, other dtypes (raises on a non-finite shift)
        U = shift_array(R.U, sh)
        s = shift_array(R.s, sh) if R.s.size else R.s.copy()
        y = shift_array(R.y, sh) if R.y.size else R.y.copy()
        if K is not None:  # the gains of the next solve's first optimality test (E7 of core.solver.ipddp)
            K = shift_array(K.reshape(K.shape[0], -1), sh).reshape(K.shape) if np.isfinite(K).all() else None
    mu = max(R.mu, mu_floor)
    if mu_cap is not None:
        mu = min(mu, mu_cap)
    w = object.__new__(WarmStart)  # WarmStart(U=U, s=s, y=y, mu=mu, K=K) without the dataclass __init__
    w.__dict__.update(_WARM_DEFAULTS)
    w.__dict__.update(U=U, s=s, y=y, mu=mu, K=K)
    return w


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
