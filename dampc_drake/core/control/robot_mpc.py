"""Receding-horizon controller of a generic robot (``core.solver.generic_ocp.ManifoldOcp``).

Problem 1 (vanilla MPC): the OCP starts from the measured state and has no disturbance model.
Problem 2 (DA-MPC, eq. 37b-c): it starts from the NDOB's nominal state x_n and holds the estimate
d_hat (generalized force, eq. 13-18) over the horizon. A solve is applied when it converged or
stopped at the iteration cap with a finite plan (inputs always inside the box: feasible variant);
otherwise the previous input is held and the next tick solves cold.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..solver.generic_ocp import ManifoldOcp, TrackingCost
from ..solver.ipddp import IpddpOptions, IpddpSolver
from .mpc import STATUS_CODES
from ..solver.warmstart import shifted_warm_start


@dataclass(frozen=True)
class RobotMpcSettings:
    mode: str = "vanilla"  # "vanilla" | "da"
    period: float = 0.01  # s, MPC update period
    N: int = 25  # knots
    knot_dt: float = 0.04  # s
    tol: float = 1e-4
    max_iter: int = 10
    cold_max_iter: int = 100
    mu_floor: float = 1e-4


class RobotMpc:
    def __init__(self, model, settings: RobotMpcSettings, x_ref, Q, R, QN):
        self.model, self.settings = model, settings
        self.x_ref, self.Q, self.R, self.QN = np.asarray(x_ref, float), Q, R, QN
        self.solver = IpddpSolver(IpddpOptions(tol=settings.tol, max_iter=settings.max_iter, fail_on_violation=False))
        self.cold = IpddpSolver(IpddpOptions(tol=settings.tol, max_iter=settings.cold_max_iter, fail_on_violation=False))
        # the cost does not depend on the start state: one object for every tick
        self.cost = TrackingCost(model, self.x_ref, np.zeros(model.nu), Q, R, QN, settings.N, settings.knot_dt)
        self._guess = np.zeros((settings.N, model.nu))

    def ocp(self, x_start, d_hat=None) -> ManifoldOcp:
        S, m = self.settings, self.model
        d = d_hat if (S.mode == "da" and d_hat is not None) else None
        return ManifoldOcp(m, x_start, S.N, S.knot_dt, self.cost, d=d, u_guess=self._guess)

    def step(self, x_start, warm, last_u, d_hat=None):
        """(u (nu,), warm, status code, iterations, solve time [s])."""
        x_start = np.asarray(x_start, float)
        if not np.all(np.isfinite(x_start)) or (d_hat is not None and not np.all(np.isfinite(d_hat))):
            return np.asarray(last_u, float), None, STATUS_CODES["unsafe_state"], 0, 0.0
        ocp = self.ocp(x_start, d_hat)
        res = (self.solver if warm is not None else self.cold).solve(ocp, warm=warm)
        ok = res.status != "failed" and np.all(np.isfinite(res.U)) and np.all(np.isfinite(res.X))
        if not ok:
            return np.asarray(last_u, float), None, STATUS_CODES["failed"], res.iterations, res.solve_time_s
        u = np.clip(res.U[0], self.model.u_lo, self.model.u_hi)
        nxt = shifted_warm_start(res, self.settings.period, self.settings.knot_dt, mu_floor=self.settings.mu_floor)
        return u, nxt, STATUS_CODES[res.status], res.iterations, res.solve_time_s
