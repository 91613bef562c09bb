"""mim-solvers CSQP on the Crocoddyl model of ``benchmarks/peers/crocoddyl.py``, with the input box
as a control-residual constraint and the sphere as a (Python) residual ``||p - c||^2 >= r^2`` at
knots 1..N. Obstacle problems at the knots only (no ``intersample``)."""
from __future__ import annotations


import numpy as np

from dampc_drake.core.solver.warmstart import shift_array

from ..problems import DT, MPC_DT, N
from .base import Solve
from .crocoddyl import PEER_MPC_MAX_ITER, CrocoddylModel, to_pin


class Csqp(CrocoddylModel):
    name = "csqp"
    requires = ("crocoddyl", "pinocchio", "mim_solvers")

    def __init__(self):
        super().__init__()
        import mim_solvers

        self.mim = mim_solvers
        croc = self.croc

        class SphereResidual(croc.ResidualModelAbstract):
            """r = ||p - c||^2 (constraint r >= radius^2); p = root position, pinocchio state."""

            def __init__(self, state, nu, center):
                croc.ResidualModelAbstract.__init__(self, state, 1, nu, True, False, False)
                self.c = np.asarray(center, float)

            def calc(self, data, x, u=None):
                d = x[:3] - self.c
                data.r[0] = d @ d

            def calcDiff(self, data, x, u=None):
                qx, qy, qz, qw = x[3:7]
                R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                              [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                              [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)]])
                Rx = np.zeros((1, self.state.ndx))
                Rx[0, :3] = 2.0 * (x[:3] - self.c) @ R  # d p / d(dq_lin) = R (local tangent)
                data.Rx[:] = Rx.reshape(np.shape(data.Rx))

        self.SphereResidual = SphereResidual

    def handles(self, problem) -> bool:
        return bool(problem.obstacles) and not problem.intersample

    def _constraints(self, inst, k):
        croc, st = self.croc, self.state
        cm = croc.ConstraintModelManager(st, 4)
        if k < N:
            box = croc.ConstraintModelResidual(st, croc.ResidualModelControl(st, 4),
                                               np.full(4, self.P.u_min), np.full(4, self.P.u_max))
            cm.addConstraint("ubox", box)
        if k >= 1:
            for j, o in enumerate(inst.obstacles):
                res = self.SphereResidual(st, 4, o.center)
                cm.addConstraint(f"sphere{j}", croc.ConstraintModelResidual(
                    st, res, np.array([(o.radius + o.margin) ** 2]), np.array([np.inf])))
        return cm

    def make_solver(self, problem):
        s = self.mim.SolverCSQP(problem)
        s.termination_tolerance = 1e-6
        s.max_qp_iters = 1000
        s.with_callbacks = False
        return s

    def solve_cold(self, U0) -> Solve:
        return self._timed_cold(U0, 100)

    def start_mpc(self) -> None:
        pb, s = self.pb, self.solver
        pb.x0 = to_pin(self.problem.x0)
        us = list(self.problem.ocp().hover_guess())
        s.solve(pb.rollout(us), us, 100)
        self.U = np.array(s.us)

    def solve_warm(self, x) -> Solve:
        pb, s = self.pb, self.solver
        pb.x0 = to_pin(x)
        us = list(shift_array(self.U, MPC_DT / DT))
        conv = s.solve(pb.rollout(us), us, PEER_MPC_MAX_ITER)
        self.U = np.array(s.us)
        return Solve(self.U, int(s.iter), "converged" if conv else "iteration_cap")
