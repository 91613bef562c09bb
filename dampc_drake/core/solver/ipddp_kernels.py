"""Compiled (numba) inner loops of IP-DDP: the backward pass (any model) and the quadrotor's
cost, constraint and forward-pass kernels. The readable reference versions live in
``ipddp_reference.py``; tests check the two agree.

Names follow the math (Crocoddyl style): ``lx, lu, lxx, luu, lux, Qx, Qu, Qxx, Quu, Qux, Vx, Vxx,
k, K``; ``s`` duals, ``y`` slacks, ``c`` constraint values (``c <= 0``), ``mu`` barrier parameter.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..model.lie import quat_conj, quat_log, quat_mul
from ..model.params import FASTMATH
# FASTMATH (strict IEEE, core/model/params.py): a change of it must also change this file, since numba's
# cache checks only the kernel's own source file (an unchanged file would keep the old machine code).
from ..model.quadrotor import _step_into, _step_vjp_into, _vjp_workspace, input_matrix


#: ``K`` for the kernels that take gains, when there are none (K = 0: the open-loop
#: parametrisation); read-only by convention
NO_GAINS = np.empty((0, 0, 0))


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def _state_difference_into(x0, x1, out):
    """``core.model.lie.state_difference`` (x1 ⊖ x0) into out (12,), bit for bit (the quaternion part
    through the same ``lie`` functions; a scalar rewrite of them rounded differently), with fewer
    temporary arrays."""
    for i in range(3):
        out[i] = x1[i] - x0[i]
    r = quat_log(quat_mul(quat_conj(x0[3:7]), x1[3:7]))
    out[3] = r[0]
    out[4] = r[1]
    out[5] = r[2]
    for i in range(6):
        out[6 + i] = x1[7 + i] - x0[7 + i]


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def _chol_solve_inplace(H, b_mat, n, L):
    """Cholesky of H (n x n) into L; solve H X = b_mat in place. Returns False if not PD."""
    for i in range(n):
        for j in range(i + 1):
            acc = H[i, j]
            for l in range(j):
                acc -= L[i, l] * L[j, l]
            if i == j:
                if acc <= 1e-14 or not np.isfinite(acc):
                    return False
                L[i, i] = np.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    m = b_mat.shape[1]
    for col in range(m):
        for i in range(n):
            acc = b_mat[i, col]
            for l in range(i):
                acc -= L[i, l] * b_mat[l, col]
            b_mat[i, col] = acc / L[i, i]
        for i in range(n - 1, -1, -1):
            acc = b_mat[i, col]
            for l in range(i + 1, n):
                acc -= L[l, i] * b_mat[l, col]
            b_mat[i, col] = acc / L[i, i]
    return True


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def backward_pass(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu, s, y, mu, reg,
                  k_out, K_out, ks_out, Ks_out, ky_out, Ky_out, dV, err):
    """Primal-dual IP-DDP backward pass (Pavlov et al. 2021, Sec. III-B; infeasible form).

    Writes gains into the *_out arrays, the expected change dV[0:2] and the optimality errors
    err[0:3] = (max |Qu|, max |s y - mu|, max |c + y|). Returns False when the regularised
    Q̂uu is not positive definite (caller raises the regularisation).
    """
    N, ndx, nu = B.shape
    nc = c.shape[1]
    Vx = VxN.copy()
    Vxx = VxxN.copy()
    Qx = np.empty(ndx)
    Qu = np.empty(nu)
    Qxx = np.empty((ndx, ndx))
    Qux = np.empty((nu, ndx))
    Quu = np.empty((nu, nu))
    VA = np.empty((ndx, ndx))
    VB = np.empty((ndx, nu))
    rhs = np.empty((nu, ndx + 1))
    L = np.zeros((nu, nu))
    H = np.empty((nu, nu))
    QK = np.empty((nu, ndx))
    Qs = np.empty(nu)
    rh = np.empty(nc)
    dV[0] = 0.0
    dV[1] = 0.0
    e_u = 0.0
    e_r = 0.0
    e_p = 0.0
    for t in range(N - 1, -1, -1):
        At = A[t]
        Bt = B[t]
        # Qx = lx + A^T Vx, Qu = lu + B^T Vx  (loops ordered for contiguous inner access)
        for i in range(ndx):
            Qx[i] = lx[t, i]
        for i in range(nu):
            Qu[i] = lu[t, i]
        for j in range(ndx):
            vj = Vx[j]
            for i in range(ndx):
                Qx[i] += At[j, i] * vj
            for i in range(nu):
                Qu[i] += Bt[j, i] * vj
        # VA = Vxx A, VB = Vxx B
        for i in range(ndx):
            for j in range(ndx):
                VA[i, j] = 0.0
            for j in range(nu):
                VB[i, j] = 0.0
            for l in range(ndx):
                a = Vxx[i, l]
                for j in range(ndx):
                    VA[i, j] += a * At[l, j]
                for j in range(nu):
                    VB[i, j] += a * Bt[l, j]
        # Qxx = lxx + A^T VA, Qux = lux + B^T VA, Quu = luu + B^T VB
        for i in range(ndx):
            for j in range(ndx):
                Qxx[i, j] = lxx[t, i, j]
        for i in range(nu):
            for j in range(ndx):
                Qux[i, j] = lux[t, i, j]
            for j in range(nu):
                Quu[i, j] = luu[t, i, j]
        for l in range(ndx):
            for i in range(ndx):
                a = At[l, i]
                for j in range(ndx):
                    Qxx[i, j] += a * VA[l, j]
            for i in range(nu):
                b = Bt[l, i]
                for j in range(ndx):
                    Qux[i, j] += b * VA[l, j]
                for j in range(nu):
                    Quu[i, j] += b * VB[l, j]
        # constraint terms (Qs: the Lagrangian gradient lu + B^T Vx + cu^T s, the stationarity residual)
        for i in range(nu):
            Qs[i] = Qu[i]
        for q in range(nc):
            sq = s[t, q]
            yq = y[t, q]
            rq = sq * yq - mu
            rhat = sq * (c[t, q] + yq) - rq
            rh[q] = rhat
            sig = sq / yq
            w = rhat / yq
            if abs(rq) > e_r:
                e_r = abs(rq)
            pr = abs(c[t, q] + yq)
            if pr > e_p:
                e_p = pr
            for i in range(ndx):
                cxi = cx[t, q, i]
                if cxi != 0.0:
                    Qx[i] += (sq + w) * cxi
                    for j in range(ndx):
                        Qxx[i, j] += sig * cxi * cx[t, q, j]
            for i in range(nu):
                cui = cu[t, q, i]
                if cui != 0.0:
                    Qs[i] += sq * cui
                    Qu[i] += (sq + w) * cui
                    for j in range(nu):
                        Quu[i, j] += sig * cui * cu[t, q, j]
                    for j in range(ndx):
                        Qux[i, j] += sig * cui * cx[t, q, j]
        for i in range(nu):
            if abs(Qs[i]) > e_u:
                e_u = abs(Qs[i])
        for i in range(nu):
            for j in range(nu):
                H[i, j] = Quu[i, j] + (reg if i == j else 0.0)
            rhs[i, 0] = -Qu[i]
            for j in range(ndx):
                rhs[i, 1 + j] = -Qux[i, j]
        if not _chol_solve_inplace(H, rhs, nu, L):
            return False
        kt = k_out[t]
        Kt = K_out[t]
        for i in range(nu):
            kt[i] = rhs[i, 0]
            for j in range(ndx):
                Kt[i, j] = rhs[i, 1 + j]
        # dual / slack gains
        for q in range(nc):
            sq = s[t, q]
            yq = y[t, q]
            rhat = rh[q]
            cuk = 0.0
            for i in range(nu):
                cuk += cu[t, q, i] * kt[i]
            ks_out[t, q] = (rhat + sq * cuk) / yq
            ky_out[t, q] = -(c[t, q] + yq) - cuk
            for j in range(ndx):
                acc = cx[t, q, j]
                for i in range(nu):
                    acc += cu[t, q, i] * Kt[i, j]
                Ks_out[t, q, j] = sq * acc / yq
                Ky_out[t, q, j] = -acc
        # value function
        for i in range(ndx):
            acc = Qx[i]
            for a in range(nu):
                # K^T Quu k + K^T Qu + Qux^T k
                tmp = Qu[a]
                for b in range(nu):
                    tmp += Quu[a, b] * kt[b]
                acc += Kt[a, i] * tmp + Qux[a, i] * kt[a]
            Vx[i] = acc
        # Vxx = Qxx + K^T (Qux + Quu K) + Qux^T K
        for a in range(nu):
            for j in range(ndx):
                acc = Qux[a, j]
                for b in range(nu):
                    acc += Quu[a, b] * Kt[b, j]
                QK[a, j] = acc
        for i in range(ndx):
            for j in range(ndx):
                Vxx[i, j] = Qxx[i, j]
        for a in range(nu):
            for i in range(ndx):
                ka = Kt[a, i]
                qa = Qux[a, i]
                for j in range(ndx):
                    Vxx[i, j] += ka * QK[a, j] + qa * Kt[a, j]
        for i in range(ndx):
            for j in range(i + 1, ndx):
                m_ = 0.5 * (Vxx[i, j] + Vxx[j, i])
                Vxx[i, j] = m_
                Vxx[j, i] = m_
        d0 = 0.0
        d1 = 0.0
        for i in range(nu):
            d0 += Qu[i] * kt[i]
            tmp = 0.0
            for j in range(nu):
                tmp += Quu[i, j] * kt[j]
            d1 += 0.5 * kt[i] * tmp
        dV[0] += d0
        dV[1] += d1
    err[0] = e_u
    err[1] = e_r
    err[2] = e_p
    return True


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _max_abs(e, v):
    """The running maximum e of |v| for the optimality error (E7): NaN once a v is not finite."""
    if abs(v) > e:
        return abs(v)
    if not np.isfinite(v):
        return np.nan
    return e


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _store_errors(e_u, e_r, e_p, err):
    """err[0:3] = (e_u, e_r, e_p); returns their maximum, NaN if one is NaN."""
    err[0] = e_u
    err[1] = e_r
    err[2] = e_p
    if np.isnan(e_u) or np.isnan(e_r) or np.isnan(e_p):
        return np.nan
    return max(e_u, max(e_r, e_p))


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def kkt_residual(A, B, lx, lu, VxN, c, cx, cu, s, y, mu, K, err):
    """Optimality error of the iterate from its linearisation alone (E7 of ``core.solver.ipddp``),
    without the backward pass: the backward pass's error (``backward_pass``, err) with the
    value-function gradient propagated through given gains K (N, nu, ndx) instead of the pass's own
    (K of shape (0, ...): K = 0)::

        lam_N = VxN,  w_k = Y_k^-1 r̂_k,  r̂ = S (c + y) - (S y - mu)       (E1)
        Qu_k = lu_k + B_k^T lam_{k+1} + cu_k^T s_k                          (reported)
        lam_k = Q̂x_k + K_k^T Q̂u_k,  Q̂x_k = lx_k + A_k^T lam_{k+1} + cx_k^T (s_k + w_k),
                                   Q̂u_k = Qu_k + cu_k^T w_k               (E2)

    With the pass's own gains at rho = 0 this is its recursion exactly (E5: Vx = Q̂x + K^T Q̂u when
    Q̂uu k = -Q̂u). Writes err[0:3] = (max |Qu|, max |s y - mu|, max |c + y|) (NaN where a term is
    not finite) and returns max(err). ``ipddp_reference.kkt_residual_reference`` is the readable
    version.
    """
    N, ndx, nu = B.shape
    nc = c.shape[1]
    fb = K.shape[0] == N
    lam = VxN.copy()
    nxt = np.empty(ndx)
    Qh = np.empty(nu)
    e_u = 0.0
    e_r = 0.0
    e_p = 0.0
    for t in range(N - 1, -1, -1):
        At = A[t]
        Bt = B[t]
        for i in range(nu):
            acc = lu[t, i]
            for j in range(ndx):
                acc += Bt[j, i] * lam[j]
            Qh[i] = acc
        for i in range(ndx):
            nxt[i] = lx[t, i]
        for j in range(ndx):
            lj = lam[j]
            if lj != 0.0:
                for i in range(ndx):
                    nxt[i] += At[j, i] * lj
        for q in range(nc):
            sq = s[t, q]
            yq = y[t, q]
            rq = sq * yq - mu
            pq = c[t, q] + yq
            e_r = _max_abs(e_r, rq)
            e_p = _max_abs(e_p, pq)
            w = (sq * pq - rq) / yq
            for i in range(nu):
                cui = cu[t, q, i]
                if cui != 0.0:
                    Qh[i] += sq * cui
            for i in range(ndx):
                cxi = cx[t, q, i]
                if cxi != 0.0:
                    nxt[i] += (sq + w) * cxi
        for i in range(nu):  # Qh is Qu here: the reported stationarity residual
            e_u = _max_abs(e_u, Qh[i])
        if np.isnan(e_u) or np.isnan(e_r) or np.isnan(e_p):
            break
        if fb:
            for q in range(nc):
                sq = s[t, q]
                yq = y[t, q]
                w = (sq * (c[t, q] + yq) - (sq * yq - mu)) / yq
                if w != 0.0:
                    for i in range(nu):
                        Qh[i] += w * cu[t, q, i]
            for a in range(nu):
                qa = Qh[a]
                for i in range(ndx):
                    nxt[i] += K[t, a, i] * qa
        for i in range(ndx):
            lam[i] = nxt[i]
    return _store_errors(e_u, e_r, e_p, err)


# ---------------------------------------------------------------- iterate bookkeeping (any model)
# Fused replacements of chains of small numpy calls in ``core.solver.ipddp`` (each numpy call costs
# about a microsecond of dispatch; the arrays are N x nc, a few hundred numbers). No fastmath: the
# finiteness tests must survive, and the sums are plain sequential loops, used for every merit
# value the filter compares (``merit_terms``, ``trial_terms``).
@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def merit_terms(c, y, n_box):
    """(sum log y over all rows, sum |c + y| over the slack rows n_box..nc) of y, c (N, nc): the
    barrier term and the infeasibility theta of the merit (``IpddpSolver._merit``)."""
    N, nc = y.shape
    logsum = 0.0
    theta = 0.0
    for k in range(N):
        for q in range(nc):
            logsum += np.log(y[k, q])
            if q >= n_box:
                theta += abs(c[k, q] + y[k, q])
    return logsum, theta


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def trial_terms(s, y, sn, yn, cn, keep, n_box):
    """Line-search trial (E6): fraction to boundary sn >= keep s and yn >= keep y (keep = 1 - tau),
    then ``merit_terms(cn, yn, n_box)`` and the largest constraint value max cn (NaN if an entry
    is NaN, as ``np.max``; the iterate's ``c_max`` if the trial is accepted, without a numpy
    reduction in ``IpddpSolver._accept``). Returns (ok, logsum, theta, cmax); ok False on a
    violated bound."""
    N, nc = y.shape
    for k in range(N):
        for q in range(nc):
            if yn[k, q] < keep * y[k, q] or sn[k, q] < keep * s[k, q]:
                return False, 0.0, 0.0, 0.0
    logsum, theta = merit_terms(cn, yn, n_box)
    cmax = -np.inf
    for k in range(N):
        for q in range(nc):
            v = cn[k, q]
            if v > cmax:
                cmax = v
            elif np.isnan(v):
                return True, logsum, theta, np.nan
    return True, logsum, theta, cmax


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def all_finite(Z):
    """Every entry of the 2-D array Z is finite."""
    for i in range(Z.shape[0]):
        for j in range(Z.shape[1]):
            if not np.isfinite(Z[i, j]):
                return False
    return True


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def step_finite(dV, k, ks, ky):
    """The backward pass's expected decrease dV (2,) and feedforward steps k (N, nu), ks, ky (N, nc)
    are all finite (the solver's guard against an overflowing step)."""
    if not (np.isfinite(dV[0]) and np.isfinite(dV[1])):
        return False
    return all_finite(k) and all_finite(ks) and all_finite(ky)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def into_box(U, lo, hi):
    """U (N, nu) clipped in place strictly inside the box, into [lo + m, hi - m] with the margin
    m = 1e-6 max(1, hi - lo) per input (as ``np.clip(U, lo + m, hi - m)``); returns False if U is
    not finite (U then untouched from the first non-finite entry on)."""
    N, nu = U.shape
    for k in range(N):
        for i in range(nu):
            u = U[k, i]
            if not np.isfinite(u):
                return False
            m = 1e-6 * max(1.0, hi[i] - lo[i])
            U[k, i] = min(max(u, lo[i] + m), hi[i] - m)
    return True


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def start_duals(c, wy, ws, n_box, y0, mu, s0, central, y, s):
    """Slacks and duals of the first iterate (``IpddpSolver._initial_iterate``) into y, s (N, nc):
    y = max(-c, y0), the slack rows from the warm start wy (max(wy, 1e-8)) when wy has c's shape,
    the box rows y = -c; s = max(ws, 1e-10) when ws has c's shape, else s0 with the box rows on
    the central path clip(mu / y, 1e-8, s0) when ``central``. Returns (finite, max c): finite
    False (y, s unset) when c is not finite."""
    N, nc = c.shape
    cmax = -np.inf
    for k in range(N):
        for q in range(nc):
            v = c[k, q]
            if not np.isfinite(v):
                return False, 0.0
            if v > cmax:
                cmax = v
    warm_y = wy.shape[0] == N and wy.shape[1] == nc
    warm_s = ws.shape[0] == N and ws.shape[1] == nc
    for k in range(N):
        for q in range(nc):
            if q < n_box:
                yq = -c[k, q]
            elif warm_y:
                yq = max(wy[k, q], 1e-8)
            else:
                yq = max(-c[k, q], y0)
            y[k, q] = yq
            if warm_s:
                s[k, q] = max(ws[k, q], 1e-10)
            elif central and q < n_box:
                s[k, q] = min(max(mu / yq, 1e-8), s0)
            else:
                s[k, q] = s0
    return True, cmax


# ---------------------------------------------------------------- quadrotor kernels
@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def quad_cost(X, U, p_ref, v_ref, u_ref, W, dt):
    """Total cost of a quadrotor trajectory (same formula as ``QuadrotorOcp.total_cost``)."""
    N = U.shape[0]
    J = 0.0
    for k in range(N + 1):
        x = X[k]
        qw, qx, qy, qz = x[3], x[4], x[5], x[6]
        vx, vy, vz = x[7], x[8], x[9]
        # world velocity R v
        r0 = (1 - 2 * (qy * qy + qz * qz)) * vx + 2 * (qx * qy - qw * qz) * vy + 2 * (qx * qz + qw * qy) * vz
        r1 = 2 * (qx * qy + qw * qz) * vx + (1 - 2 * (qx * qx + qz * qz)) * vy + 2 * (qy * qz - qw * qx) * vz
        r2 = 2 * (qx * qz - qw * qy) * vx + 2 * (qy * qz + qw * qx) * vy + (1 - 2 * (qx * qx + qy * qy)) * vz
        ev = (r0 - v_ref[k, 0], r1 - v_ref[k, 1], r2 - v_ref[k, 2])
        ep = (x[0] - p_ref[k, 0], x[1] - p_ref[k, 1], x[2] - p_ref[k, 2])
        if k < N:
            l = 0.0
            att = quat_log(x[3:7])
            for i in range(3):
                l += W[0, i] * (ep[i] * ep[i]) + W[1, i] * (ev[i] * ev[i]) + W[2, i] * (x[10 + i] * x[10 + i]) + W[3, i] * (att[i] * att[i])
            for i in range(4):
                du = U[k, i] - u_ref[k, i]
                l += W[4, i] * (du * du)
            J += dt * l
        else:
            for i in range(3):
                J += W[5, i] * (ep[i] * ep[i]) + W[6, i] * (ev[i] * ev[i])
    return J


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _velocity_map_into(x, R, rv, Jm):
    """At the state x (13,): R = R(q) (3x3), rv = R v_B (3,) and Jm = d(R v_B)/d(dtheta, dv) =
    [-R [v]x | R] (3x6), the world-velocity residual's value and Jacobian of the cost (written out:
    a BLAS matmul here cost about a microsecond per knot)."""
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    R[0, 0] = 1 - 2 * (qy * qy + qz * qz); R[0, 1] = 2 * (qx * qy - qw * qz); R[0, 2] = 2 * (qx * qz + qw * qy)
    R[1, 0] = 2 * (qx * qy + qw * qz); R[1, 1] = 1 - 2 * (qx * qx + qz * qz); R[1, 2] = 2 * (qy * qz - qw * qx)
    R[2, 0] = 2 * (qx * qz - qw * qy); R[2, 1] = 2 * (qy * qz + qw * qx); R[2, 2] = 1 - 2 * (qx * qx + qy * qy)
    v = x[7:10]
    for i in range(3):
        rv[i] = R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]
    for i in range(3):
        Jm[i, 0] = -(R[i, 1] * v[2] - R[i, 2] * v[1])
        Jm[i, 1] = -(R[i, 2] * v[0] - R[i, 0] * v[2])
        Jm[i, 2] = -(R[i, 0] * v[1] - R[i, 1] * v[0])
        for j in range(3):
            Jm[i, 3 + j] = R[i, j]


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _quad_cost_terms(X, U, p_ref, v_ref, u_ref, W, dt, lx, lu, VxN, lxx, luu, lux, VxxN, hessians):
    """The gradients lx (N, 12), lu (N, 4), VxN (12,) of the quadrotor cost in tangent
    coordinates and, with ``hessians``, its Gauss-Newton Hessians lxx, luu, lux, VxxN (else those
    arguments are not touched)."""
    N = U.shape[0]
    lx[:, :] = 0.0
    lu[:, :] = 0.0
    VxN[:] = 0.0
    if hessians:
        lxx[:, :, :] = 0.0
        luu[:, :, :] = 0.0
        lux[:, :, :] = 0.0
        VxxN[:, :] = 0.0
    Jm = np.empty((3, 6))  # d(R v)/d(dtheta, dv)
    R = np.empty((3, 3))
    rv = np.empty(3)
    for k in range(N + 1):
        x = X[k]
        _velocity_map_into(x, R, rv, Jm)
        if k < N:
            sc = 2.0 * dt
            Wp = W[0]
            Wv = W[1]
            gx = lx[k]
        else:
            sc = 2.0
            Wp = W[5]
            Wv = W[6]
            gx = VxN
        for i in range(3):
            gx[i] += sc * Wp[i] * (x[i] - p_ref[k, i])
        # velocity residual on tangent indices 3:6 (theta) and 6:9 (v)
        for i in range(3):
            ri = rv[i] - v_ref[k, i]
            for a in range(6):
                gx[3 + a] += sc * Wv[i] * Jm[i, a] * ri
        if k < N:
            att = quat_log(x[3:7])
            for i in range(3):
                gx[9 + i] += sc * W[2, i] * x[10 + i]
                gx[3 + i] += sc * W[3, i] * att[i]
            for i in range(4):
                lu[k, i] = sc * W[4, i] * (U[k, i] - u_ref[k, i])
        if hessians:
            Hx = lxx[k] if k < N else VxxN
            for i in range(3):
                Hx[i, i] += sc * Wp[i]
            for i in range(3):
                for a in range(6):
                    for b in range(6):
                        Hx[3 + a, 3 + b] += sc * Wv[i] * Jm[i, a] * Jm[i, b]
            if k < N:
                for i in range(3):
                    Hx[9 + i, 9 + i] += sc * W[2, i]
                    Hx[3 + i, 3 + i] += sc * W[3, i]
                for i in range(4):
                    luu[k, i, i] = sc * W[4, i]


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def quad_cost_derivs(X, U, p_ref, v_ref, u_ref, W, dt, lx, lu, lxx, luu, lux, VxN, VxxN):
    """Gauss-Newton derivatives of the quadrotor cost in tangent coordinates (``_quad_cost_terms``)."""
    # (the flag as a run-time bool, not the literal True: one compiled _quad_cost_terms for both callers)
    _quad_cost_terms(X, U, p_ref, v_ref, u_ref, W, dt, lx, lu, VxN, lxx, luu, lux, VxxN, VxxN.shape[0] > 0)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def quad_cost_grad(X, U, p_ref, v_ref, u_ref, W, dt, lx, lu, VxN):
    """The gradients lx (N, 12), lu (N, 4), VxN (12,) of ``quad_cost_derivs`` alone (no
    Gauss-Newton Hessians): what the optimality error (E7) needs."""
    none3 = np.empty((0, 0, 0))
    none2 = np.empty((0, 0))
    _quad_cost_terms(X, U, p_ref, v_ref, u_ref, W, dt, lx, lu, VxN, none3, none3, none3, none2, none2.shape[0] > 0)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def quad_kkt_residual(X, U, lx, lu, VxN, obs, relax, chord, umin, umax, dW, dB, dt, m, g, J, Jinv, Bal,
                      s, y, mu, K, err):
    """``kkt_residual`` (E7 of ``core.solver.ipddp``) of the quadrotor problem without its
    linearisation: the products A_k^T v and B_k^T v it needs come from the reverse-mode
    ``core.model.quadrotor._step_vjp_into`` (A_k, B_k never formed), the constraint rows from their
    structure in ``quad_constraints``.

    Box rows: cu = +-I, cx = 0. Obstacle row of kind 0 / 1 / 2 (``_row_offset``): with h = -d / |d|
    and lam its segment parameter, cx = lam h^T A_k[0:3] + (1 - lam) h^T [I 0] and
    cu = lam h^T B_k[0:3], so that every cx^T a + cu^T b term of E7 is pushed through the dynamics
    with lam_{k+1}: v1 = lam_{k+1} + sum_q (s_q + w_q) lam_q h_q (on the position rows) gives
    A^T v1 (Q̂x) and B^T v1 (Q̂u); the reported Qu (cu^T s, not cu^T (s + w)) subtracts B^T vd,
    vd = sum_q w_q lam_q h_q. Same arguments as ``kkt_residual`` otherwise (lx, lu, VxN the cost
    gradients, e.g. ``quad_cost_grad``), same err (3,) and return value up to round-off."""
    N, nu = U.shape
    nc = s.shape[1]
    nob = obs.shape[0]
    nrow = 2 if chord == 2 else 1
    fb = K.shape[0] == N
    G = input_matrix(m, Jinv, Bal)
    ws = _vjp_workspace(nu, 2)
    lam = VxN.copy()
    nxt = np.empty(12)
    Wv = np.zeros((2, 12))
    ATw = np.empty((2, 12))
    BTw = np.empty((2, nu))
    cv = np.empty(nc)
    wq = np.empty(nc)
    Qu = np.empty(nu)
    Qh = np.empty(nu)
    e_u = 0.0
    e_r = 0.0
    e_p = 0.0
    for t in range(N - 1, -1, -1):
        _stage_values(X[t], X[t + 1], U[t], obs, relax[t], chord, umin, umax, cv)
        for q in range(nc):
            sq = s[t, q]
            yq = y[t, q]
            rq = sq * yq - mu
            pq = cv[q] + yq
            e_r = _max_abs(e_r, rq)
            e_p = _max_abs(e_p, pq)
            wq[q] = (sq * pq - rq) / yq
        for i in range(12):
            Wv[0, i] = lam[i]
            Wv[1, i] = 0.0
            nxt[i] = lx[t, i]
        for r in range(nrow):  # obstacle rows: their gradient in p_{k+1} (and p_k) times s + w
            kind = (1 if chord == 1 else 0) if r == 0 else 2
            for j in range(nob):
                q = 2 * nu + r * nob + j
                d0, d1, d2, n, lm = _row_offset(X[t], X[t + 1], obs[j], kind)
                n = max(n, 1e-12)
                h0 = -d0 / n
                h1 = -d1 / n
                h2 = -d2 / n
                a = s[t, q] + wq[q]
                Wv[0, 0] += a * lm * h0
                Wv[0, 1] += a * lm * h1
                Wv[0, 2] += a * lm * h2
                b = wq[q] * lm
                Wv[1, 0] += b * h0
                Wv[1, 1] += b * h1
                Wv[1, 2] += b * h2
                if lm < 1.0:
                    nxt[0] += a * (1.0 - lm) * h0
                    nxt[1] += a * (1.0 - lm) * h1
                    nxt[2] += a * (1.0 - lm) * h2
        _step_vjp_into(X[t], U[t], dW, dB, dt, m, g, J, Jinv, Bal, G, Wv, 2 if nob else 1, ATw, BTw, ws)
        for i in range(nu):
            Qh[i] = lu[t, i] + BTw[0, i]
            Qu[i] = Qh[i] - BTw[1, i] if nob else Qh[i]
        if nc >= 2 * nu:  # the box rows: cu = +I (rows 0..nu-1), -I (rows nu..2nu-1)
            for i in range(nu):
                sp = s[t, i]
                sm = s[t, nu + i]
                Qu[i] += sp - sm
                Qh[i] += (sp + wq[i]) - (sm + wq[nu + i])
        for i in range(12):
            nxt[i] += ATw[0, i]
        for i in range(nu):  # Qu: the reported stationarity residual
            e_u = _max_abs(e_u, Qu[i])
        if np.isnan(e_u) or np.isnan(e_r) or np.isnan(e_p):
            break
        if fb:
            for a in range(nu):
                qa = Qh[a]
                for i in range(12):
                    nxt[i] += K[t, a, i] * qa
        for i in range(12):
            lam[i] = nxt[i]
    return _store_errors(e_u, e_r, e_p, err)


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _obstacle_offset(p, ob):
    """Offset (d0, d1, d2) of position p from obstacle ob (packed by ``obstacle_array``) and its norm;
    a cylinder (ob[4] = 1) ignores z."""
    d0 = p[0] - ob[0]
    d1 = p[1] - ob[1]
    d2 = 0.0 if ob[4] > 0.5 else p[2] - ob[2]
    return d0, d1, d2, np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _segment_offset(pa, pb, ob):
    """Offset (d0, d1, d2) from obstacle ob to the closest point of the segment [pa, pb], its norm
    and the segment parameter lam in [0, 1] of that point (cylinder, ob[4] = 1: in the xy plane).

    By the envelope theorem the distance's gradient is ``(1 - lam) n`` with respect to pa and
    ``lam n`` with respect to pb (n the unit offset), also where lam is clipped to 0 or 1.
    """
    cyl = ob[4] > 0.5
    e0 = pb[0] - pa[0]
    e1 = pb[1] - pa[1]
    e2 = 0.0 if cyl else pb[2] - pa[2]
    a0 = pa[0] - ob[0]
    a1 = pa[1] - ob[1]
    a2 = 0.0 if cyl else pa[2] - ob[2]
    ee = e0 * e0 + e1 * e1 + e2 * e2
    lam = 0.0
    if ee > 1e-18:
        lam = -(a0 * e0 + a1 * e1 + a2 * e2) / ee
        lam = min(1.0, max(0.0, lam))
    d0 = a0 + lam * e0
    d1 = a1 + lam * e1
    d2 = a2 + lam * e2
    return d0, d1, d2, np.sqrt(d0 * d0 + d1 * d1 + d2 * d2), lam


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _point_offset(pa, pb, ob, lam):
    """Offset (d0, d1, d2) from obstacle ob to the point (1 - lam) pa + lam pb, its norm and lam
    (the gradient is (1 - lam) n on pa and lam n on pb, n the unit offset)."""
    q = np.empty(3)
    for i in range(3):
        q[i] = (1.0 - lam) * pa[i] + lam * pb[i]
    d0, d1, d2, n = _obstacle_offset(q, ob)
    return d0, d1, d2, n, lam


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _row_offset(pa, pb, ob, kind):
    """Obstacle row of kind 0 (the knot pb), 1 (the closest point of the segment [pa, pb]) or 2
    (the segment's midpoint): offset, its norm and the segment parameter of the point."""
    if kind == 1:
        return _segment_offset(pa, pb, ob)
    return _point_offset(pa, pb, ob, 0.5 if kind == 2 else 1.0)


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _stage_values(p_prev, p_next, u, obs, relax, chord, umin, umax, out):
    """One stage's constraint values into out (nc,): boxes [u - umax, umin - u], then per obstacle
    (radius + margin - relax) - distance, for the rows of ``chord`` (``core.solver.ocp.INTERSAMPLE_MODES``):
    0 the next knot; 1 the segment [p_prev, p_next]; 2 the next knot, then (rows 2 nu + n_obs ..)
    the segment's midpoint."""
    nu = u.shape[0]
    nob = obs.shape[0]
    for i in range(nu):
        out[i] = u[i] - umax
        out[nu + i] = umin - u[i]
    for j in range(nob):
        out[2 * nu + j] = obs[j, 3] - relax[j] - _row_offset(p_prev, p_next, obs[j], 1 if chord == 1 else 0)[3]
        if chord == 2:
            out[2 * nu + nob + j] = obs[j, 3] - relax[j] - _row_offset(p_prev, p_next, obs[j], 2)[3]


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def quad_constraints(X, U, A, B, obs, relax, chord, umin, umax, c, cx, cu, with_jac):
    """Stage constraints: boxes on u_k (rows 0..2nu-1), obstacles (rows 2nu..) on p_{k+1}, on the
    segment [p_k, p_{k+1}] or on both p_{k+1} and the segment's midpoint (``chord`` 0 / 1 / 2, see
    ``_stage_values``); relax (N, n_obstacles) [m] is subtracted from the radii (infeasible-start
    relaxation, ``core.solver.ocp.start_relaxation``)."""
    N, nu = U.shape
    nob = obs.shape[0]
    if with_jac:
        cx[:, :, :] = 0.0
        cu[:, :, :] = 0.0
    nrow = 2 if chord == 2 else 1
    for k in range(N):
        _stage_values(X[k], X[k + 1], U[k], obs, relax[k], chord, umin, umax, c[k])
        if not with_jac:
            continue
        for i in range(nu):
            cu[k, i, i] = 1.0
            cu[k, nu + i, i] = -1.0
        for r in range(nrow):
            kind = (1 if chord == 1 else 0) if r == 0 else 2
            for j in range(nob):
                d0, d1, d2, n, lam = _row_offset(X[k], X[k + 1], obs[j], kind)
                n = max(n, 1e-12)
                h0 = -d0 / n
                h1 = -d1 / n
                h2 = -d2 / n
                row = 2 * nu + r * nob + j
                for a in range(A.shape[2]):
                    cx[k, row, a] = lam * (h0 * A[k, 0, a] + h1 * A[k, 1, a] + h2 * A[k, 2, a])
                if lam < 1.0:  # the segment's start p_k: world position = first 3 tangent coordinates
                    cx[k, row, 0] += (1.0 - lam) * h0
                    cx[k, row, 1] += (1.0 - lam) * h1
                    cx[k, row, 2] += (1.0 - lam) * h2
                for a in range(nu):
                    cu[k, row, a] = lam * (h0 * B[k, 0, a] + h1 * B[k, 1, a] + h2 * B[k, 2, a])


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def quad_forward(x0, X, U, s, y, kk, KK, ks, Ks, ky, Ky, alpha, n_box, obs, relax, chord, umin, umax,
                 dW, dB, dt, m, g, J, Jinv, Bal, Xn, Un, sn, yn, cn):
    """Forward pass at step alpha: new trajectory, duals, slacks and constraint values.

    Box rows (the first n_box) use the feasible variant, y = -c. Returns False on a non-finite
    state.
    """
    N, nu = U.shape
    nc = s.shape[1]
    w = np.empty((5, 13))
    dx = np.empty(12)
    for i in range(Xn.shape[1]):  # element copy: no array-to-slice assignment (see lie.state_difference)
        Xn[0, i] = x0[i]
    for k in range(N):
        _state_difference_into(X[k], Xn[k], dx)
        for i in range(nu):
            acc = U[k, i] + alpha * kk[k, i]
            for j in range(dx.shape[0]):
                acc += KK[k, i, j] * dx[j]
            Un[k, i] = acc
        for q in range(nc):
            a_s = s[k, q] + alpha * ks[k, q]
            a_y = y[k, q] + alpha * ky[k, q]
            for j in range(dx.shape[0]):
                a_s += Ks[k, q, j] * dx[j]
                a_y += Ky[k, q, j] * dx[j]
            sn[k, q] = a_s
            yn[k, q] = a_y
        _step_into(Xn[k], Un[k], dW, dB, dt, m, g, J, Jinv, Bal, Xn[k + 1], w)
        for i in range(13):
            if not np.isfinite(Xn[k + 1, i]):
                return False
        _stage_values(Xn[k], Xn[k + 1], Un[k], obs, relax[k], chord, umin, umax, cn[k])
        for q in range(n_box):
            yn[k, q] = -cn[k, q]
    return True
