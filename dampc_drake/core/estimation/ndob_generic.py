"""NDOB of eq. 13-18 for any Euler-Lagrange robot on a Euclidean configuration space (no Drake here).

The robot is described by any object ``dynamics`` with

* ``nq``, ``nv`` (must be equal: Euclidean configuration, q_dot = v),
* ``M(q)`` -> (nv, nv) mass matrix,
* ``bias(q, v)`` -> (nv,) = C(q, v) v + g(q), i.e. everything on the left of eq. 8 except M v_dot.
  (With Drake: CalcBiasTerm - CalcGravityGeneralizedForces, since Drake's tau_g is on the right.)
* ``B`` (nv, nu) actuation matrix.

The nominal system of eq. 14, M v_dot + C v + g = B u + d_hat, is integrated one observer step
(``integrator="euler"``: semi-implicit Euler, v+ = v + dt M^-1 (...), q+ = q + dt v+, one M and one
bias evaluation, the scheme of Drake's discrete MultibodyPlant; ``"rk4"``: four evaluations), then
eq. 18 is applied with e = q_n - q_r, e_dot = v_n - v_r. Timing and order are those of
:mod:`dampc_drake.core.estimation.ndob`: ``update(x_n(k-1), d_hat(k-1), x_r(k), u[k-1,k]) -> (x_n(k), d_hat(k))``.
State x = (q, v) (nq + nv,).
"""
from __future__ import annotations

import numpy as np

from .ndob import NdobParams, check_discrete_stability
from ..validation import finite_vector


class EulerLagrangeNdob:
    """Generic NDOB. Stateless: :meth:`update` is a pure function of its arguments (the dynamics
    object may use scratch memory, e.g. a Drake context, but holds nothing between calls)."""

    def __init__(self, dynamics, ndob: NdobParams, integrator: str = "euler", q_check=None):
        for attr in ("M", "bias", "B", "nq", "nv"):
            if not hasattr(dynamics, attr):
                raise ValueError(f"dynamics must provide {attr!r} (M(q), bias(q, v), B, nq, nv)")
        self.nq, self.nv = int(dynamics.nq), int(dynamics.nv)
        if self.nq != self.nv:
            raise ValueError(f"EulerLagrangeNdob needs a Euclidean configuration (nq == nv), got "
                             f"nq={self.nq}, nv={self.nv} (quaternion joints: use a Lie-group NDOB)")
        if ndob.n != self.nv:
            raise ValueError(f"K must have {self.nv} diagonal gains (one per velocity), got {ndob.n}: {ndob.K}")
        if integrator not in ("euler", "rk4"):
            raise ValueError(f"integrator must be 'euler' or 'rk4', got {integrator!r}")
        self.dynamics = dynamics
        self.ndob = ndob
        self.integrator = integrator
        self.B = np.array(dynamics.B, dtype=float)
        if self.B.ndim != 2 or self.B.shape[0] != self.nv:
            raise ValueError(f"B must be ({self.nv}, nu), got shape {self.B.shape}")
        self.nu = self.B.shape[1]
        self.nx = self.nq + self.nv
        self._Kg = ndob.K_gamma
        # Stability check of the explicit step with the mass matrix at q_check (default q = 0);
        # per-channel with the diagonal of M (exact for diagonal M, indicative otherwise).
        q0 = np.zeros(self.nq) if q_check is None else finite_vector("q_check", q_check, self.nq)
        Md = np.linalg.eigvalsh(np.asarray(dynamics.M(q0), dtype=float))
        self.spectral_radius = check_discrete_stability(
            ndob, np.full(self.nv, np.min(Md)), "rk4" if integrator == "rk4" else "euler")

    def initial(self, x_r):
        x_r = finite_vector("x_r", x_r, self.nx)
        return x_r.copy(), np.zeros(self.nv)

    def _accel(self, q, v, tau):
        return np.linalg.solve(self.dynamics.M(q), tau - self.dynamics.bias(q, v))

    def nominal_step(self, x_n, u, d_hat) -> np.ndarray:
        """One step of eq. 14 over dt with u and d_hat held."""
        nq, dt = self.nq, self.ndob.dt
        q, v = x_n[:nq], x_n[nq:]
        tau = self.B @ u + d_hat
        if self.integrator == "euler":
            v1 = v + dt * self._accel(q, v, tau)
            return np.concatenate([q + dt * v1, v1])
        f = lambda qq, vv: (vv, self._accel(qq, vv, tau))  # noqa: E731
        k1q, k1v = f(q, v)
        k2q, k2v = f(q + 0.5 * dt * k1q, v + 0.5 * dt * k1v)
        k3q, k3v = f(q + 0.5 * dt * k2q, v + 0.5 * dt * k2v)
        k4q, k4v = f(q + dt * k3q, v + dt * k3v)
        return np.concatenate([q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
                               v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)])

    def update(self, x_n, d_hat, x_r, u):
        """(x_n(k), d_hat(k)) from (x_n(k-1), d_hat(k-1), x_r(k), u applied over [k-1, k])."""
        x_n = finite_vector("x_n", x_n, self.nx)
        x_r = finite_vector("x_r", x_r, self.nx)
        d_hat = finite_vector("d_hat", d_hat, self.nv)
        u = finite_vector("u", u, self.nu)
        xn1 = self.nominal_step(x_n, u, d_hat)
        nq = self.nq
        e = xn1[:nq] - x_r[:nq]
        e_dot = xn1[nq:] - x_r[nq:]
        return xn1, -self._Kg * (e_dot + self.ndob.kp * e)

    def error(self, x_n, x_r) -> np.ndarray:
        """x_nr = (q_n - q_r, v_n - v_r)."""
        return finite_vector("x_n", x_n, self.nx) - finite_vector("x_r", x_r, self.nx)
