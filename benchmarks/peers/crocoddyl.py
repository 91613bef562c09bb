"""Crocoddyl BoxFDDP on a pinocchio free-flyer (our mass and inertia) with four thrusters, RK4 at
dt (Crocoddyl's own Lie-group RK4, not bit-identical to ours: ``CrocoddylModel.dynamics_check``).
Problems without obstacles only (BoxFDDP has no state constraints). ``CrocoddylModel`` is shared
with the CSQP adapter (``benchmarks/peers/csqp.py``)."""
from __future__ import annotations

import time

import numpy as np

from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.core.solver.warmstart import shift_array

from ..problems import DT, MPC_DT, N
from .base import PeerBase, Solve

PEER_MPC_MAX_ITER = 30  # iteration cap of the peers' warm MPC solves (same as ours)
CROC_DYN_TOL = 1e-6  # continuous dynamics must agree to this (pin 4.1 garbage trap)
CROC_STEP_TOL = 1e-3  # one RK4 step near hover: discretisations differ (Lie-group vs quaternion RK4)


def to_pin(x):
    """Our state (p, q_wxyz, v_B, w_B) as pinocchio's (p, q_xyzw, v_B, w_B)."""
    return np.concatenate([x[:3], x[4:7], x[3:4], x[7:]])


def from_pin(y):
    return np.concatenate([y[:3], y[6:7], y[3:6], y[7:]])


class CrocoddylModel(PeerBase):
    """The pinocchio free-flyer, its thrusters, the benchmark cost as Crocoddyl residuals, and a
    cache of one (problem, solver) per benchmark problem. Subclasses choose the solver
    (``make_solver``) and the constraints (``_constraints``)."""

    requires = ("crocoddyl", "pinocchio")

    def __init__(self):
        import crocoddyl
        import pinocchio as pin

        self.croc, self.pin = crocoddyl, pin
        P = QuadrotorParams()
        self.P = P
        model = pin.Model()
        jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root_joint")
        model.appendBodyToJoint(jid, pin.Inertia(P.mass, np.zeros(3), P.J), pin.SE3.Identity())
        self.fid = model.addFrame(pin.Frame("base_link", jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
        model.gravity.linear[:] = [0.0, 0.0, -P.gravity]
        self.model = model
        self.state = crocoddyl.StateMultibody(model)
        # yaw_signs +1 -> CW in Crocoddyl's convention (checked against P.allocation below).
        th = [crocoddyl.Thruster(pin.SE3(np.eye(3), np.array(r)), P.kappa,
                                 crocoddyl.ThrusterType.CW if s > 0 else crocoddyl.ThrusterType.CCW)
              for r, s in zip(P.r, P.yaw_signs)]
        self.act = crocoddyl.ActuationModelFloatingBaseThrusters(self.state, th)
        self._check = self.dynamics_check()
        self._solvers = {}

    def check(self) -> dict:
        return {"crocoddyl_dynamics_check": self._check}

    def skip_reason(self) -> str | None:
        c = self._check
        ok = c["continuous_max_diff"] <= CROC_DYN_TOL and c["step_max_diff_slow"] <= CROC_STEP_TOL \
            and c["allocation_max_diff"] <= 1e-12
        return None if ok else f"dynamics disagree with ours: {c}"

    def _dam(self, costs, constraints=None):
        croc = self.croc
        if constraints is None:
            dam = croc.DifferentialActionModelFreeFwdDynamics(self.state, self.act, costs)
        else:
            dam = croc.DifferentialActionModelFreeFwdDynamics(self.state, self.act, costs, constraints)
        dam.u_lb = np.full(4, self.P.u_min)
        dam.u_ub = np.full(4, self.P.u_max)
        return dam

    def _iam(self, dam, dt):
        iam = self.croc.IntegratedActionModelRK(dam, self.croc.RKType.four, dt)
        iam.u_lb = np.full(4, self.P.u_min)
        iam.u_ub = np.full(4, self.P.u_max)
        return iam

    def dynamics_check(self) -> dict:
        """Our continuous dynamics and RK4 step vs Crocoddyl's, from seeded random states/inputs."""
        croc = self.croc
        mdl = QuadrotorModel(self.P)
        dam = self._dam(croc.CostModelSum(self.state, 4))
        iam = self._iam(dam, DT)
        dd, di = dam.createData(), iam.createData()
        ad = self.act.createData()
        rng = np.random.default_rng(0)
        cont, step, step_slow = 0.0, 0.0, 0.0
        for _ in range(20):
            x = np.zeros(13)
            x[:3] = rng.normal(size=3)
            q = rng.normal(size=4)
            x[3:7] = q / np.linalg.norm(q)
            x[7:] = rng.normal(size=6)
            u = rng.uniform(0.0, 20.0, 4)
            dam.calc(dd, to_pin(x), u)
            cont = max(cont, float(np.abs(dd.xout - mdl.continuous(x, u)[7:]).max()))
            iam.calc(di, to_pin(x), u)
            xn_c, xn = from_pin(di.xnext), mdl.step(x, u, DT)
            if xn_c[3] * xn[3] < 0:
                xn_c[3:7] *= -1
            step = max(step, float(np.abs(xn_c - xn).max()))
            # near hover (the benchmark's regime): small velocities
            x[7:] *= 0.1
            iam.calc(di, to_pin(x), u)
            xn_c, xn = from_pin(di.xnext), mdl.step(x, u, DT)
            if xn_c[3] * xn[3] < 0:
                xn_c[3:7] *= -1
            step_slow = max(step_slow, float(np.abs(xn_c - xn).max()))
        # Order of the discrepancy in dt (a modelling bug would give O(dt), a discretisation
        # difference a higher order).
        order_diffs = []
        for h in (DT, DT / 2, DT / 4):
            iam_h = self._iam(self._dam(croc.CostModelSum(self.state, 4)), h)
            dh = iam_h.createData()
            iam_h.calc(dh, to_pin(x), u)
            xn_c, xn = from_pin(dh.xnext), mdl.step(x, u, h)
            if xn_c[3] * xn[3] < 0:
                xn_c[3:7] *= -1
            order_diffs.append(float(np.abs(xn_c - xn).max()))
        order = float(np.log2(order_diffs[1] / order_diffs[2]))
        y = to_pin(hover_state())
        self.act.calc(ad, y, np.ones(4))
        self.act.calcDiff(ad, y, np.ones(4))
        alloc = float(np.abs(np.asarray(ad.dtau_du) - self.P.allocation).max())
        return {"continuous_max_diff": cont, "step_max_diff": step, "step_max_diff_slow": step_slow,
                "allocation_max_diff": alloc, "step_diff_vs_dt": order_diffs, "step_diff_order": order,
                "note": "continuous dynamics must agree to %.0e; one RK4 step (dt 0.05) differs by O(1e-4..1e-3) "
                        "from a random state, O(dt^3) locally, because Crocoddyl integrates on the Lie group (pinocchio "
                        "integrate = SE(3) exp at every RK stage) while ours runs RK4 on (p, q) and "
                        "renormalises q; costs are re-simulated with ours" % CROC_DYN_TOL}

    def _costs(self, inst, terminal):
        croc = self.croc
        st = self.state
        costs = croc.CostModelSum(st, 4)
        wp, wv, ww = (100.0, 10.0, 0.0) if terminal else (10.0, 1.0, 0.1)
        # Crocoddyl's quadratic activations are 0.5 r^T W r: weights doubled.
        pos = croc.ResidualModelFrameTranslation(st, self.fid, np.array(inst.p_ref, float), 4)
        costs.addCost("p", croc.CostModelResidual(st, croc.ActivationModelWeightedQuad(np.full(3, 2 * wp)), pos), 1.0)
        # |R v_B| = |v_B|: a body-velocity residual is the benchmark's world-velocity term.
        wx = np.r_[np.zeros(6), np.full(3, 2 * wv), np.full(3, 2 * ww)]
        vel = croc.ResidualModelState(st, st.zero(), 4)
        costs.addCost("v", croc.CostModelResidual(st, croc.ActivationModelWeightedQuad(wx), vel), 1.0)
        if not terminal:
            ctl = croc.ResidualModelControl(st, np.full(4, self.P.hover_thrust))
            costs.addCost("u", croc.CostModelResidual(st, croc.ActivationModelWeightedQuad(np.full(4, 0.02)), ctl), 1.0)
        return costs

    def _constraints(self, inst, k):
        return None

    def shooting_problem(self, inst, x0):
        running = [self._iam(self._dam(self._costs(inst, False), self._constraints(inst, k)), DT) for k in range(N)]
        term = self._iam(self._dam(self._costs(inst, True), self._constraints(inst, N)), 0.0)
        pb = self.croc.ShootingProblem(to_pin(x0), running, term)
        pb.nthreads = 1  # its default here is 2 (OpenMP over nodes), which is ~20x slower on 20 knots
        return pb

    def make_solver(self, problem):
        raise NotImplementedError

    def _timed_cold(self, U0, *solve_args) -> Solve:
        """A cold solve from the rollout of ``U0`` (the rollout counted in the time), with the
        solver's own arguments ``solve_args`` after (xs, us)."""
        pb, s = self.pb, self.solver
        pb.x0 = to_pin(self.problem.x0)
        us = [u.copy() for u in U0]
        t = time.perf_counter()
        xs = pb.rollout(us)
        conv = s.solve(xs, us, *solve_args)
        dt = time.perf_counter() - t
        return Solve(np.array(s.us), int(s.iter), "converged" if conv else "not_converged", dt)

    def setup(self, problem) -> None:
        self.problem = problem
        if problem.name not in self._solvers:
            pb = self.shooting_problem(problem, problem.x0)
            self._solvers[problem.name] = (pb, self.make_solver(pb))
        self.pb, self.solver = self._solvers[problem.name]


class Crocoddyl(CrocoddylModel):
    """BoxFDDP; Crocoddyl's default ``th_stop`` (5e-5), and cold solves also at ``tight_th_stop``."""

    name = "crocoddyl"
    tight_th_stop = 1e-9

    def handles(self, problem) -> bool:
        return not problem.obstacles

    def make_solver(self, problem):
        return self.croc.SolverBoxFDDP(problem)

    @property
    def th_stop(self) -> float:
        return self.solver.th_stop

    def solve_cold(self, U0) -> Solve:
        return self._timed_cold(U0, 200, True, 1e-9)

    def solve_cold_tight(self, U0) -> Solve:
        """``solve_cold`` with ``th_stop = tight_th_stop`` instead of Crocoddyl's default."""
        s = self.solver
        old = s.th_stop
        s.th_stop = self.tight_th_stop
        try:
            return self.solve_cold(U0)
        finally:
            s.th_stop = old

    def start_mpc(self) -> None:
        pb, s = self.pb, self.solver
        pb.x0 = to_pin(self.problem.x0)
        us = list(self.problem.ocp().hover_guess())
        s.solve(pb.rollout(us), us, 200, True, 1e-9)
        self.U = np.array(s.us)

    def solve_warm(self, x) -> Solve:
        pb, s = self.pb, self.solver
        pb.x0 = to_pin(x)
        us = list(shift_array(self.U, MPC_DT / DT))
        conv = s.solve(pb.rollout(us), us, PEER_MPC_MAX_ITER, True, 1e-9)
        self.U = np.array(s.us)
        return Solve(self.U, int(s.iter), "converged" if conv else "iteration_cap")
