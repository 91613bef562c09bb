"""Bounds of the NDOB (Theorem 1-2, eq. 20-36) and of the DA-MPC prediction (eq. 38-45). Plain numpy.

Notation follows the paper: n generalized coordinates, x_nr = (e_nr, e_dot_nr) (2n,), M_n, C_n the
nominal inertia and Coriolis matrices, K = diag(K_i), K_p = kp I, gamma^2 = ``gamma2``::

    Q = [[kp^2 K, 0], [0, K]],  R = (K + I/gamma^2)^-1                           (20)
    A = [[0, I], [-M^-1 C kp, -M^-1 C - kp I]],  B = [[0], [M^-1]]              (22)
    P = [[kp^2 M + kp K, kp M], [kp M, M]]                                      (23)
    K_bar = Q + P B R^-1 B^T P                                                  (27)
    ||x_nr|| <= sqrt(3 gamma^2 / lambda_min(K_bar)) d_bar                        (30)
    ||x_r - x_p|| <= sqrt(3 gamma^2 / lambda_min(.)) d_bar + sigma_bar r_d_bar dt (44)

**Discrepancy eq. 30 / eq. 44.** Eq. 44 (and the set S of eq. 45) prints lambda_min(K) where
Theorem 2 (eq. 30) has lambda_min(K_bar). Eq. 44 is obtained by substituting (30) and (43) into
(38), so K_bar is the consistent choice and is the default here (``lam="K_bar"``); ``lam="K"`` gives
the printed formula. Per channel K_bar = [[kp^2 (K_i + Kg_i), kp Kg_i], [kp Kg_i, K_i + Kg_i]] with
Kg = K + 1/gamma^2, whose eigenvalues for kp = 1 are exactly K_i and K_i + 2 Kg_i: for kp = 1 the
two formulas agree, for kp > 1 lambda_min(K_bar) > lambda_min(K) (the printed one is then more
conservative), for kp < 1 the printed one is optimistic.

**Riccati identity (25).** Plugging (20)-(23) in gives the residual
``[[kp^2, kp], [kp, 1]] kron (M_dot - C - C^T)``; it vanishes iff M_dot = C + C^T. For the quadrotor
(M_n constant) this requires a *skew* C_n; :func:`quadrotor_coriolis` returns the skew factorisation
of the eq. 46 velocity terms, C(xi) = blockdiag(m [w]x, -[J w]x) (C xi = (m w x v, w x J w)). The
non-skew factorisation blockdiag(m [w]x, [w]x J) gives the same C xi but a nonzero residual.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .estimation.ndob import NdobParams
from .model.params import QuadrotorParams


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _check_M(ndob: NdobParams, M_n):
    M = np.asarray(M_n, dtype=float)
    n = ndob.n
    if M.shape != (n, n):
        raise ValueError(f"M_n must be {n}x{n} to match K, got shape {M.shape}")
    if not np.all(np.isfinite(M)) or not np.allclose(M, M.T) or np.min(np.linalg.eigvalsh(M)) <= 0:
        raise ValueError(f"M_n must be finite, symmetric positive definite, got {M!r}")
    return M


def _check_C(ndob: NdobParams, C_n):
    n = ndob.n
    if C_n is None:
        return np.zeros((n, n))
    C = np.asarray(C_n, dtype=float)
    if C.shape != (n, n) or not np.all(np.isfinite(C)):
        raise ValueError(f"C_n must be a finite {n}x{n} matrix, got shape {C.shape}")
    return C


def quadrotor_coriolis(params: QuadrotorParams, w_B) -> np.ndarray:
    """Skew Coriolis matrix of eq. 46 (with the m w x v term): C xi = (m w x v, w x J w)."""
    w = np.asarray(w_B, dtype=float)
    C = np.zeros((6, 6))
    C[:3, :3] = params.mass * _hat(w)
    C[3:, 3:] = -_hat(params.J @ w)
    return C


@dataclass(frozen=True)
class NdobMatrices:
    """Q, R, A, B, P (eq. 20-23) and K_bar (eq. 27) for one (K, kp, gamma, M_n, C_n)."""

    Q: np.ndarray
    R: np.ndarray
    A: np.ndarray
    B: np.ndarray
    P: np.ndarray
    K_bar: np.ndarray


def ndob_matrices(ndob: NdobParams, M_n, C_n=None) -> NdobMatrices:
    """Matrices of eq. 20-23 and 27. C_n defaults to 0 (zero velocity)."""
    M = _check_M(ndob, M_n)
    C = _check_C(ndob, C_n)
    n, kp = ndob.n, ndob.kp
    K = np.diag(ndob.K_diag)
    I = np.eye(n)
    Z = np.zeros((n, n))
    Minv = np.linalg.inv(M)
    Q = np.block([[kp ** 2 * K, Z], [Z, K]])
    R = np.linalg.inv(K + I / ndob.gamma2)
    A = np.block([[Z, I], [-Minv @ C * kp, -Minv @ C - kp * I]])
    B = np.vstack([Z, Minv])
    P = np.block([[kp * M * kp + kp * K, kp * M], [M * kp, M]])
    Rinv = K + I / ndob.gamma2
    K_bar = Q + P @ B @ Rinv @ B.T @ P
    return NdobMatrices(Q=Q, R=R, A=A, B=B, P=P, K_bar=0.5 * (K_bar + K_bar.T))


def riccati_residual(ndob: NdobParams, M_n, C_n=None, M_dot=None) -> np.ndarray:
    """Left side of eq. 25, P_dot + P A + A^T P - P B (R^-1 - I/gamma^2) B^T P + Q (2n x 2n).

    P_dot is built from M_dot (default 0: constant M_n as for the quadrotor).
    """
    mats = ndob_matrices(ndob, M_n, C_n)
    n, kp = ndob.n, ndob.kp
    Md = np.zeros((n, n)) if M_dot is None else np.asarray(M_dot, dtype=float)
    if Md.shape != (n, n):
        raise ValueError(f"M_dot must be {n}x{n}, got shape {Md.shape}")
    P_dot = np.block([[kp ** 2 * Md, kp * Md], [kp * Md, Md]])
    P, A, B = mats.P, mats.A, mats.B
    W = np.linalg.inv(mats.R) - np.eye(n) / ndob.gamma2
    return P_dot + P @ A + A.T @ P - P @ B @ W @ B.T @ P + mats.Q


def _lam(ndob: NdobParams, M_n, lam: str) -> float:
    if lam == "K_bar":
        return float(np.min(np.linalg.eigvalsh(ndob_matrices(ndob, M_n).K_bar)))
    if lam == "K":
        return float(np.min(ndob.K_diag))
    raise ValueError(f"lam must be 'K_bar' (Theorem 2, default) or 'K' (eq. 44 as printed), got {lam!r}")


def _check_pos(name, v, allow_zero=True):
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    return float(v)


def ndob_bound(ndob: NdobParams, M_n, d_bar: float, lam: str = "K_bar") -> float:
    """Theorem 2, eq. 30: sqrt(3 gamma^2 / lambda_min(K_bar)) d_bar (bound on ||x_nr||)."""
    d_bar = _check_pos("d_bar", d_bar)
    return float(np.sqrt(3.0 * ndob.gamma2 / _lam(ndob, M_n, lam)) * d_bar)


def ndob_bound_unapproximated(ndob: NdobParams, M_n, d_bar: float, c: float | None = None) -> float:
    """Eq. 34 before the approximation (28): sqrt(3 gamma^2 / (lambda_min(K_bar) - 3 kp^2 c gamma^2)) d_bar.

    c bounds ||[C_n M_n] x||^2 <= c ||x||^2 (eq. 29); default with C_n = 0: c = lambda_max(M_n)^2.
    Returns inf when the denominator is not positive (gamma not "sufficiently small").
    """
    d_bar = _check_pos("d_bar", d_bar)
    M = _check_M(ndob, M_n)
    if c is None:
        c = float(np.max(np.linalg.eigvalsh(M)) ** 2)
    den = _lam(ndob, M, "K_bar") - 3.0 * ndob.kp ** 2 * c * ndob.gamma2
    return float(np.sqrt(3.0 * ndob.gamma2 / den) * d_bar) if den > 0 else float("inf")


def sigma_bar(M_n) -> float:
    """Maximum singular value of M_n^-1 (||g_d|| in eq. 43); constant for the quadrotor."""
    return float(np.max(np.linalg.svd(np.linalg.inv(np.asarray(M_n, dtype=float)), compute_uv=False)))


def prediction_bound(ndob: NdobParams, M_n, d_bar: float, r_d_bar: float, dt_mpc: float,
                     lam: str = "K_bar") -> float:
    """Eq. 44: bound on ||x_r - x_p|| over one MPC period dt_mpc [s] (lam: see module docstring)."""
    r_d_bar = _check_pos("r_d_bar", r_d_bar)
    dt_mpc = _check_pos("dt_mpc", dt_mpc)
    return ndob_bound(ndob, M_n, d_bar, lam) + sigma_bar(M_n) * r_d_bar * dt_mpc


def tightening_radius(ndob: NdobParams, M_n, d_bar: float, r_d_bar: float, dt_mpc: float,
                      lam: str = "K_bar") -> float:
    """Radius [m] by which position (obstacle) constraints are tightened: the set S of eq. 45.

    Projection to position: the bound is on the full state-space norm ||x_r - x_p||, which bounds
    every sub-vector, in particular the position part. On SE(3) the translational part of the log,
    v = J_l(phi)^-1 R^T dp, satisfies ||dp|| <= ||v|| (J_l is normal with singular values
    1 and sqrt(2 (1 - cos th)) / th <= 1), so the position error is at most the same number: a
    conservative radius (it also spends on position the budget of the velocity components).
    """
    return prediction_bound(ndob, M_n, d_bar, r_d_bar, dt_mpc, lam)


def disturbance_bounds(profile_fn, t_grid, dt: float = 0.005, mode: str = "norm"):
    """(d_bar, r_d_bar) for a disturbance profile.

    d_bar = max_t ||d(t)||; r_d_bar = max_t | ||d(t + dt)|| - ||d(t)|| | (mode "norm", the default) or
    max_t ||d(t + dt) - d(t)|| (mode "vector", the quantity of eq. 41; never smaller).
    ``profile_fn`` maps a time [s] to a wrench (n,).
    """
    ts = np.asarray(t_grid, dtype=float)
    if ts.ndim != 1 or ts.size < 1 or not np.all(np.isfinite(ts)):
        raise ValueError(f"t_grid must be a finite non-empty 1-D array, got shape {ts.shape}")
    _check_pos("dt", dt, allow_zero=False)
    D0 = np.array([profile_fn(t) for t in ts], dtype=float)
    D1 = np.array([profile_fn(t + dt) for t in ts], dtype=float)
    if not (np.all(np.isfinite(D0)) and np.all(np.isfinite(D1))):
        raise ValueError("profile_fn returned non-finite values")
    n0 = np.linalg.norm(D0, axis=1)
    n1 = np.linalg.norm(D1, axis=1)
    d_bar = float(np.max(n0))
    if mode == "norm":
        r = float(np.max(np.abs(n1 - n0)))
    elif mode == "vector":
        r = float(np.max(np.linalg.norm(D1 - D0, axis=1)))
    else:
        raise ValueError(f"mode must be 'norm' or 'vector', got {mode!r}")
    return d_bar, r


def modelling_error_bound(M_n, B_n, M_r, B_r, u_min: float, u_max: float, d_bar: float) -> float:
    """Bound on ||w_me|| of eq. 17 for a plant (M_r, B_r) that differs from the nominal (M_n, B_n).

    Terms kept: (M_n M_r^-1 B_r - B_n) u, maximised over the corners of the input box (a convex
    function of u peaks at a corner), and ||M_n M_r^-1 - I|| d_bar. For the quadrotor the gravity
    term vanishes (the body-frame gravity force is m R^T g in both models, and M_n M_r^-1 scales
    it back) and the Coriolis term (C_n - M_n M_r^-1 C_r) q_dot is neglected (it is second order
    in the body rates, which stay below ~1 rad/s in the scenarios). ``B_*`` (6 x 4) map the rotor
    thrusts to the body-frame generalised force (eq. 47)."""
    Mn, Mr = np.asarray(M_n, float), np.asarray(M_r, float)
    Bn, Br = np.asarray(B_n, float), np.asarray(B_r, float)
    A = Mn @ np.linalg.inv(Mr)
    G = A @ Br - Bn
    nu = Bn.shape[1]
    corners = np.array([[u_max if (i >> j) & 1 else u_min for j in range(nu)] for i in range(2 ** nu)])
    w_u = float(np.max(np.linalg.norm(corners @ G.T, axis=1)))
    w_d = float(np.linalg.norm(A - np.eye(A.shape[0]), 2)) * _check_pos("d_bar", d_bar)
    return w_u + w_d


def effective_disturbance_bound(d_bar: float, *w_terms) -> float:
    """Eq. 26: d_bar_eff = sqrt(||d||^2 + ||w_me||^2), with ||w_me|| bounded by the sum of the
    given modelling-error terms (plant mismatch, rotor lag, estimate noise; triangle inequality)."""
    w = sum(_check_pos("w_me term", float(t)) for t in w_terms)
    return float(np.sqrt(_check_pos("d_bar", d_bar) ** 2 + w ** 2))
