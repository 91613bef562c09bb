"""Readable numpy reference of the IP-DDP backward pass and a generic Euclidean OCP.

Slow but obvious; the tests compare the compiled kernels (``ipddp_kernels``) against it.
``GenericOcp`` implements ``core.solver.ocp_model.OcpModel`` with numpy callables (LQ test problems);
robots use ``core.solver.generic_ocp.ManifoldOcp``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .ocp_model import Derivatives, Gains, forward_reference


def backward_pass_reference(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu, s, y, mu, reg):
    """Same contract as ``ipddp_kernels.backward_pass`` but returns (ok, gains, dV, err)."""
    N, ndx, nu = B.shape
    nc = c.shape[1]
    k = np.zeros((N, nu)); K = np.zeros((N, nu, ndx))
    ks = np.zeros((N, nc)); Ks = np.zeros((N, nc, ndx))
    ky = np.zeros((N, nc)); Ky = np.zeros((N, nc, ndx))
    Vx, Vxx = VxN.copy(), VxxN.copy()
    dV = np.zeros(2)
    err = np.zeros(3)
    for t in reversed(range(N)):
        Qx = lx[t] + A[t].T @ Vx
        Qu = lu[t] + B[t].T @ Vx
        Qxx = lxx[t] + A[t].T @ Vxx @ A[t]
        Qux = lux[t] + B[t].T @ Vxx @ A[t]
        Quu = luu[t] + B[t].T @ Vxx @ B[t]
        st, yt, ct = s[t], y[t], c[t]
        r = st * yt - mu                      # complementarity residual
        rhat = st * (ct + yt) - r             # infeasible-variant residual (eq. of Sec. III-C)
        sig = st / yt
        Qx = Qx + cx[t].T @ st
        Qu = Qu + cu[t].T @ st
        err[0] = max(err[0], np.max(np.abs(Qu)) if nu else 0.0)
        if nc:
            err[1] = max(err[1], np.max(np.abs(r)))
            err[2] = max(err[2], np.max(np.abs(ct + yt)))
        Qhx = Qx + cx[t].T @ (rhat / yt)
        Qhu = Qu + cu[t].T @ (rhat / yt)
        Qhxx = Qxx + cx[t].T @ (sig[:, None] * cx[t])
        Qhux = Qux + cu[t].T @ (sig[:, None] * cx[t])
        Qhuu = Quu + cu[t].T @ (sig[:, None] * cu[t])
        H = Qhuu + reg * np.eye(nu)
        try:
            L = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            return False, None, dV, err
        sol = np.linalg.solve(L.T, np.linalg.solve(L, np.column_stack([-Qhu, -Qhux])))
        k[t], K[t] = sol[:, 0], sol[:, 1:]
        ks[t] = (rhat + st * (cu[t] @ k[t])) / yt
        Ks[t] = st[:, None] * (cx[t] + cu[t] @ K[t]) / yt[:, None]
        ky[t] = -(ct + yt) - cu[t] @ k[t]
        Ky[t] = -(cx[t] + cu[t] @ K[t])
        Vx = Qhx + K[t].T @ Qhuu @ k[t] + K[t].T @ Qhu + Qhux.T @ k[t]
        Vxx = Qhxx + K[t].T @ Qhuu @ K[t] + K[t].T @ Qhux + Qhux.T @ K[t]
        Vxx = 0.5 * (Vxx + Vxx.T)
        dV += np.array([Qhu @ k[t], 0.5 * k[t] @ Qhuu @ k[t]])
    return True, Gains(k, K, ks, Ks, ky, Ky), dV, err


def kkt_residual_reference(A, B, lx, lu, VxN, c, cx, cu, s, y, mu, K=None):
    """Readable ``ipddp_kernels.kkt_residual``: returns (err (3,), Qu (N, nu)). The backward pass's
    value-function gradient recursion (E2, E5) with given gains K (None: K = 0):
    lam_N = VxN, w = (s (c + y) - (s y - mu)) / y, Qu_k = lu_k + B_k^T lam_{k+1} + cu_k^T s_k,
    lam_k = lx_k + A_k^T lam_{k+1} + cx_k^T (s_k + w_k) + K_k^T (Qu_k + cu_k^T w_k);
    err = (max |Qu|, max |s y - mu|, max |c + y|). Where w = 0 (on the central path, c + y = 0),
    Qu is the gradient of the Lagrangian J + sum_k s_k^T c_k with respect to the feedforward d of
    the inputs u_k = U_k + d_k + K_k dx_k (with K = 0: in U)."""
    N, ndx, nu = B.shape
    lam = np.array(VxN, float)
    Qu = np.zeros((N, nu))
    for t in reversed(range(N)):
        w = (s[t] * (c[t] + y[t]) - (s[t] * y[t] - mu)) / y[t] if c.size else np.zeros(0)
        Qu[t] = lu[t] + B[t].T @ lam + cu[t].T @ s[t]
        lam_next = lx[t] + A[t].T @ lam + cx[t].T @ (s[t] + w)
        if K is not None:
            lam_next = lam_next + K[t].T @ (Qu[t] + cu[t].T @ w)
        lam = lam_next
    err = np.zeros(3)
    if Qu.size:
        err[0] = np.max(np.abs(Qu))
    if c.size:
        err[1] = np.max(np.abs(s * y - mu))
        err[2] = np.max(np.abs(c + y))
    return err, Qu


@dataclass
class GenericOcp:
    """Euclidean OCP: x_{k+1} = step(x_k, u_k); cost sum (x-x_ref)^T Q (x-x_ref) + (u-u_ref)^T R (u-u_ref)
    + terminal with QN (no 1/2); input box u_lo <= u <= u_hi (feasible variant) and optional
    linear state constraints G x_{k+1} <= h (infeasible variant).

    ``jac(x, u) -> (A, B)``; shapes x (nx,), u (nu,).
    """

    step: Callable
    jac: Callable
    x0: np.ndarray
    N: int
    Q: np.ndarray
    R: np.ndarray
    QN: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    u_lo: np.ndarray | None = None
    u_hi: np.ndarray | None = None
    G: np.ndarray | None = None
    h: np.ndarray | None = None

    def __post_init__(self):
        self.x0 = np.asarray(self.x0, float)
        if not np.all(np.isfinite(self.x0)):
            raise ValueError(f"x0 must be finite, got {self.x0}")
        self.nx = self.ndx = self.x0.shape[0]
        self.nu = np.asarray(self.R).shape[0]
        for name, M, n in (("Q", self.Q, self.nx), ("QN", self.QN, self.nx), ("R", self.R, self.nu)):
            if np.asarray(M).shape != (n, n):
                raise ValueError(f"{name} must be {n}x{n}, got shape {np.asarray(M).shape}")
        self.x_ref = np.broadcast_to(np.asarray(self.x_ref, float), (self.N + 1, self.nx)).copy()
        self.u_ref = np.broadcast_to(np.asarray(self.u_ref, float), (self.N, self.nu)).copy()
        self.n_box = 0 if self.u_lo is None else 2 * self.nu
        self.n_state = 0 if self.G is None else np.asarray(self.G).shape[0]
        self.nc = self.n_box + self.n_state

    # ---------------- core.solver.ocp_model.OcpModel
    def input_bounds(self):
        return np.asarray(self.u_lo, float), np.asarray(self.u_hi, float)

    def initial_guess(self):
        return np.zeros((self.N, self.nu))

    @staticmethod
    def integrate(x, dx):
        return np.asarray(x, float) + dx

    @staticmethod
    def difference(x0, x1):
        return np.asarray(x1, float) - x0

    def step_jacobians(self, x, u):
        return self.jac(x, u)

    def cost(self, X, U):
        return self.total_cost(X, U)

    def constraints(self, X, U):
        return self.constraint_values(X, U)

    def rollout(self, U):
        X = np.empty((self.N + 1, self.nx))
        X[0] = self.x0
        for k in range(self.N):
            X[k + 1] = self.step(X[k], U[k])
        return X

    def total_cost(self, X, U):
        ex = X - self.x_ref
        eu = U - self.u_ref
        return float(np.einsum("ki,ij,kj->", ex[:-1], self.Q, ex[:-1]) + np.einsum("ki,ij,kj->", eu, self.R, eu)
                     + ex[-1] @ self.QN @ ex[-1])

    def constraint_values(self, X, U):
        c = np.empty((self.N, self.nc))
        if self.n_box:
            c[:, : self.nu] = U - self.u_hi
            c[:, self.nu: 2 * self.nu] = self.u_lo - U
        if self.n_state:
            c[:, self.n_box:] = X[1:] @ np.asarray(self.G).T - self.h
        return c

    def max_violation(self, X, U):
        return float(max(0.0, np.max(self.constraint_values(X, U)))) if self.nc else 0.0

    def derivatives(self, X, U):
        N, nx, nu = self.N, self.nx, self.nu
        A = np.empty((N, nx, nx)); B = np.empty((N, nx, nu))
        for k in range(N):
            A[k], B[k] = self.jac(X[k], U[k])
        ex = X - self.x_ref
        lx = 2 * ex[:-1] @ self.Q
        lu = 2 * (U - self.u_ref) @ self.R
        lxx = np.broadcast_to(2 * self.Q, (N, nx, nx)).copy()
        luu = np.broadcast_to(2 * self.R, (N, nu, nu)).copy()
        lux = np.zeros((N, nu, nx))
        VxN = 2 * self.QN @ ex[-1]
        VxxN = 2 * np.asarray(self.QN, float)
        c = self.constraint_values(X, U)
        cx = np.zeros((N, self.nc, nx)); cu = np.zeros((N, self.nc, nu))
        if self.n_box:
            cu[:, :nu, :] = np.eye(nu)
            cu[:, nu:2 * nu, :] = -np.eye(nu)
        if self.n_state:
            G = np.asarray(self.G)
            cx[:, self.n_box:, :] = G @ A
            cu[:, self.n_box:, :] = G @ B
        return Derivatives(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu)

    def forward(self, X, U, s, y, gains, alpha):
        """The readable forward pass through this OCP's own ``step`` and ``difference``."""
        return forward_reference(self, X, U, s, y, gains, alpha)
