"""Our IP-DDP (``dampc_drake/core/solver/ipddp.py``): cold solves at tol 1e-7; MPC steps at tol 1e-4
and at most 30 iterations from ``shifted_warm_start`` (shift by the elapsed fraction of a knot,
barrier floor 1e-4), the settings of ``dampc_drake/core/control/mpc.py``. An MPC step builds its
problem as the MPC does at every tick (``core.solver.ocp.QuadrotorOcpFactory``, made once per
problem in ``start_mpc``, and the problem's kernels handed back after the solve,
``QuadrotorOcp.release(recycle=True)``), as Crocoddyl's step reuses its shooting problem. A start
inside the sphere's margin (a few steps of B4-obs) is built by ``problem.ocp(x)`` itself, with the
relaxation ``QuadrotorOcp(recover=True)`` computes from that start alone (the closed-loop MPC
instead anchors its relaxation profile over an episode)."""
from __future__ import annotations

import time

import numpy as np

from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver
from dampc_drake.core.solver.ocp import QuadrotorOcpFactory, no_start_violation, obstacle_columns
from dampc_drake.core.solver.warmstart import shifted_warm_start

from ..problems import DT, MPC_DT, PROBLEMS
from .base import PeerBase, Solve

OURS_COLD = IpddpOptions(tol=1e-7)
OURS_MPC = IpddpOptions(tol=1e-4, max_iter=30)
OURS_MU_FLOOR = 1e-4


class Ours(PeerBase):
    name = "ours"

    def __init__(self):
        self.cold_solver = IpddpSolver(OURS_COLD)
        self.mpc_solver = IpddpSolver(OURS_MPC)
        self.cold_solver.solve(PROBLEMS["B1"].ocp())  # JIT warm-up (not timed)

    def setup(self, problem) -> None:
        self.problem = problem

    def solve_cold(self, U0) -> Solve:
        ocp = self.problem.ocp()
        t = time.perf_counter()
        r = self.cold_solver.solve(ocp, U0=U0)
        dt = time.perf_counter() - t
        return Solve(r.U, r.iterations, r.status, dt)

    def start_mpc(self) -> None:
        ocp = self.problem.ocp()
        self.res = self.cold_solver.solve(ocp)
        self.factory = QuadrotorOcpFactory(ocp.N, ocp.dt, ocp.params, ocp.weights, ocp.obstacles, ocp.intersample,
                                           ocp.intersample_method)
        self.p_knots = np.ascontiguousarray(ocp.p_ref)
        self.obstacles = ocp.obstacles
        self.columns = obstacle_columns(ocp.obstacles) if ocp.obstacles else None

    def _violated(self, x) -> bool:
        """Whether the start x is inside an obstacle's margin (the MPC's one compiled test,
        ``core.control.mpc.recovery_profile``)."""
        return bool(self.obstacles) and not no_start_violation(x, *self.columns)

    def solve_warm(self, x) -> Solve:
        ws = shifted_warm_start(self.res, MPC_DT, DT, mu_floor=OURS_MU_FLOOR)
        # a start inside a margin by the constructor, whose relaxation (recover=True) is the problem's own
        ocp = self.problem.ocp(x) if self._violated(x) else self.factory.build(x, self.p_knots)
        self.res = self.mpc_solver.solve(ocp, warm=ws)
        ocp.release(True)
        return Solve(self.res.U, self.res.iterations, self.res.status)
