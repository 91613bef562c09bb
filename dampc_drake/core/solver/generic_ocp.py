"""The MPC problem of any robot given as a ``core.model.generic_model.ContinuousModel`` (Problem 1 /
Problem 2 of the paper for a general Euler-Lagrange system, eq. 8 and 37), implementing
``core.solver.ocp_model.OcpModel``.

Dynamics x_{k+1} = RK4(f(., u_k, d), dt) with the disturbance ``d`` held over the horizon (zero
for vanilla MPC, the NDOB estimate for DA-MPC, eq. 37b). Constraints: the input box
u_lo <= u <= u_hi (feasible variant). Cost: a ``TrackingCost`` (tangent-space quadratic, below)
or any object with ``value(X, U)`` and ``derivatives(X, U)`` of the same shapes, e.g.
``QuadrotorTrackingCost`` (the cost of ``core.solver.ocp.QuadrotorOcp``, for the quadrotor through this
generic path).
"""
from __future__ import annotations

import numpy as np

from ..model import generic_model as gm
from . import ipddp_kernels as kern
from .ocp_model import Derivatives


def _traj(name, value, n, m):
    a = np.asarray(value, float)
    if a.shape == (m,):
        a = np.tile(a, (n, 1))
    if a.shape != (n, m) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be ({m},) or ({n}, {m}) finite numbers, got shape {a.shape}")
    return np.ascontiguousarray(a)


class TrackingCost:
    """sum_k dt (e_k^T Q e_k + (u_k - u_ref,k)^T R (u_k - u_ref,k)) + e_N^T QN e_N, e_k =
    x_k ⊖ x_ref,k (tangent, ``ContinuousModel.difference``); Gauss-Newton derivatives with
    d e / d dx = I (exact for a Euclidean state). Q, QN (ndx,) or (ndx, ndx), R (nu,) or (nu, nu)."""

    def __init__(self, model, x_ref, u_ref, Q, R, QN, N: int, dt: float):
        self.model, self.N, self.dt = model, int(N), float(dt)
        nx, ndx, nu = model.nx, model.ndx, model.nu
        self.x_ref = _traj("x_ref", x_ref, self.N + 1, nx)
        self.u_ref = _traj("u_ref", u_ref, self.N, nu)
        mat = lambda W, n: np.diag(np.asarray(W, float)) if np.ndim(W) == 1 else np.asarray(W, float)  # noqa: E731
        self.Q, self.R, self.QN = mat(Q, ndx), mat(R, nu), mat(QN, ndx)
        for nm, W, n in (("Q", self.Q, ndx), ("R", self.R, nu), ("QN", self.QN, ndx)):
            if W.shape != (n, n):
                raise ValueError(f"cost weight {nm} must be {n} numbers or {n}x{n}, got shape {W.shape}")
        # the constant Gauss-Newton Hessians, made once (read, never written, by the solver)
        N = self.N
        self._lxx = np.broadcast_to(2 * self.dt * self.Q, (N, ndx, ndx)).copy()
        self._luu = np.broadcast_to(2 * self.dt * self.R, (N, nu, nu)).copy()
        self._lux = np.zeros((N, nu, ndx))
        self._VxxN = 2 * self.QN

    def _errors(self, X):
        q = self.model.quat
        if q < 0:  # Euclidean: x ⊖ x_ref = x - x_ref, one array operation
            return np.asarray(X, float) - self.x_ref
        return np.array([gm.difference(self.x_ref[k], X[k], q) for k in range(self.N + 1)])

    def value(self, X, U) -> float:
        E = self._errors(X)
        eu = U - self.u_ref
        return float(self.dt * (np.einsum("ki,ij,kj->", E[:-1], self.Q, E[:-1])
                                + np.einsum("ki,ij,kj->", eu, self.R, eu)) + E[-1] @ self.QN @ E[-1])

    def derivatives(self, X, U):
        E = self._errors(X)
        lx = 2 * self.dt * E[:-1] @ self.Q
        lu = 2 * self.dt * (U - self.u_ref) @ self.R
        return lx, lu, self._lxx, self._luu, self._lux, self._VxxN @ E[-1], self._VxxN


class QuadrotorTrackingCost:
    """The cost of ``core.solver.ocp.QuadrotorOcp`` (``QuadrotorCostWeights``, kernels of
    ``core.solver.ipddp_kernels``) on the 13-state layout of a free-body ``ContinuousModel``."""

    def __init__(self, p_ref, v_ref, u_ref, weights, N: int, dt: float):
        self.N, self.dt = int(N), float(dt)
        self.p_ref = _traj("p_ref", p_ref, self.N + 1, 3)
        self.v_ref = _traj("v_ref", v_ref, self.N + 1, 3)
        self.u_ref = _traj("u_ref", u_ref, self.N, 4)
        self.W = weights.packed()

    def value(self, X, U) -> float:
        return kern.quad_cost(X, U, self.p_ref, self.v_ref, self.u_ref, self.W, self.dt)

    def derivatives(self, X, U):
        N = self.N
        out = (np.empty((N, 12)), np.empty((N, 4)), np.empty((N, 12, 12)), np.empty((N, 4, 4)),
               np.empty((N, 4, 12)), np.empty(12), np.empty((12, 12)))
        kern.quad_cost_derivs(X, U, self.p_ref, self.v_ref, self.u_ref, self.W, self.dt, *out)
        return out


_BOX_JACOBIANS: dict = {}


class ManifoldOcp:
    """``OcpModel`` of a ``ContinuousModel`` robot (module docstring). x0 (nx,), d (nd,) or None."""

    def __init__(self, model, x0, N: int, dt: float, cost, d=None, u_guess=None):
        if not (isinstance(N, (int, np.integer)) and not isinstance(N, bool) and N >= 1):
            raise ValueError(f"N must be a positive integer, got {N!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0 [s], got {dt!r}")
        self.robot, self.N, self.dt, self.cost_fn = model, int(N), float(dt), cost
        self.nx, self.ndx, self.nu = model.nx, model.ndx, model.nu
        x0 = np.asarray(x0, float).copy()
        if x0.shape != (self.nx,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be {self.nx} finite numbers, got {x0!r}")
        if model.quat >= 0:
            x0[model.quat:model.quat + 4] /= np.linalg.norm(x0[model.quat:model.quat + 4])
        self.x0 = x0
        self.d = np.zeros(model.nd) if d is None else np.asarray(d, float).reshape(model.nd)
        self.n_box = 2 * self.nu
        self.nc = self.n_box
        self.u_lo, self.u_hi = model.u_lo, model.u_hi
        mid = 0.5 * (self.u_lo + self.u_hi)
        self._guess = np.tile(mid, (self.N, 1)) if u_guess is None else _traj("u_guess", u_guess, self.N, self.nu)

    # -- sizes and bounds
    def input_bounds(self):
        return self.u_lo, self.u_hi

    def initial_guess(self):
        return self._guess.copy()

    # -- manifold
    def integrate(self, x, dx):
        return gm.integrate(np.asarray(x, float), np.asarray(dx, float), self.robot.quat)

    def difference(self, x0, x1):
        return gm.difference(np.asarray(x0, float), np.asarray(x1, float), self.robot.quat)

    # -- dynamics
    def step(self, x, u):
        U = np.array(u, dtype=float).reshape(1, self.nu)
        return self.robot.kern.rollout(np.asarray(x, float), U, self.d, self.dt, self.robot.quat)[1].copy()

    def step_jacobians(self, x, u):
        X = np.array(x, dtype=float).reshape(1, self.nx)
        U = np.array(u, dtype=float).reshape(1, self.nu)
        _, A, B, _ = self.robot.kern.jacobians(X, U, self.d, self.dt, self.robot.quat, self.ndx, False)
        return A[0], B[0]

    def rollout(self, U):
        return self.robot.kern.rollout(self.x0, np.ascontiguousarray(U, dtype=float), self.d, self.dt, self.robot.quat)

    # -- cost and constraints
    def cost(self, X, U) -> float:
        return float(self.cost_fn.value(X, U))

    def constraints(self, X, U):
        return np.concatenate((U - self.u_hi, self.u_lo - U), axis=1)

    def _box_jacobians(self):
        """(cx, cu) of the input box: constant, made once per problem size and shared (the solver
        reads them, never writes)."""
        key = (self.N, self.nc, self.nu, self.ndx)
        if key not in _BOX_JACOBIANS:
            N, nu = self.N, self.nu
            cu = np.zeros((N, self.nc, nu))
            cu[:, :nu, :] = np.eye(nu)
            cu[:, nu:, :] = -np.eye(nu)
            _BOX_JACOBIANS[key] = (np.zeros((N, self.nc, self.ndx)), cu)
        return _BOX_JACOBIANS[key]

    def derivatives(self, X, U) -> Derivatives:
        _, A, B, _ = self.robot.kern.jacobians(X, U, self.d, self.dt, self.robot.quat, self.ndx, False)
        lx, lu, lxx, luu, lux, VxN, VxxN = self.cost_fn.derivatives(X, U)
        cx, cu = self._box_jacobians()
        return Derivatives(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, self.constraints(X, U), cx, cu)

    def forward(self, X, U, s, y, gains, alpha):
        k, K, ks, Ks, ky, Ky = gains
        Xn = np.empty_like(X); Un = np.empty_like(U); sn = np.empty_like(s); yn = np.empty_like(y)
        ok = self.robot.kern.forward(self.x0, X, U, s, y, k, K, ks, Ks, ky, Ky, float(alpha), self.d, self.dt,
                        self.robot.quat, Xn, Un, sn, yn)
        if not ok:
            return False, Xn, Un, sn, yn, None
        cn = self.constraints(Xn, Un)
        yn[:, : self.n_box] = -cn[:, : self.n_box]
        return True, Xn, Un, sn, yn, cn
