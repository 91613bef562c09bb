#!/usr/bin/env python
"""Solver benchmark on SPEC.md's "Benchmark OCP" (issue 3, item 4).

Instances (SPEC.md): B1 (reach p_ref), B2 (B1 plus a sphere; from the hover guess and, as
``B2-cross``, from a guess whose rollout goes through the sphere), B3 (recover from 30 deg roll and
a spin), B4 / B4-obs (2 s receding horizon at 100 Hz on the nominal model, warm started).

Solvers, side by side in one run:

* ``ours``      IP-DDP of ``dampc_drake.core.solver.ipddp`` (cold: tol 1e-7; MPC: tol 1e-4, 30 iterations,
                warm start shifted by the elapsed fraction of a knot, barrier floor 1e-4);
* ``ipopt``     CasADi + IPOPT, exact Hessian, multiple shooting with the same RK4 step
                (quaternion renormalised), box on u, ||p_k - c||^2 >= r^2 at knots 1..N;
                MPC: primal-dual warm start from the shifted previous solution;
* ``crocoddyl`` BoxFDDP on a pinocchio free-flyer with thrusters, RK4 at dt (Crocoddyl's own
                Lie-group RK4, not bit-identical to ours: see ``_meta.crocoddyl_dynamics_check``);
                instances without obstacles only (BoxFDDP has no state constraints);
* ``csqp``      mim-solvers CSQP on the same Crocoddyl model with the sphere as a (Python)
                residual constraint; obstacle instances only.

Every ``cost`` is the SPEC cost of the solver's *inputs* re-simulated with our RK4
(``QuadrotorOcp.rollout`` then ``QuadrotorOcp.total_cost``), never a solver's own number;
``max_violation`` is measured on the same rollout (input box and sphere). Times are wall-clock
per solve (cold instances, ``--repeats`` repeats) or per MPC step (B4: shift + solve), in ms.

Usage::

    python benchmarks/solver.py [--json PATH] [--only ours ipopt crocoddyl csqp] [--repeats N]

The peers (casadi, crocoddyl, pinocchio, mim_solvers) are imported lazily, so ``--only ours``
runs without them.
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS",
           "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse
import json
import platform
import sys
import time
from dataclasses import dataclass

import numpy as np

from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver
from dampc_drake.core.solver.ocp import ObstacleConstraint, QuadrotorOcp
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.core.solver.warmstart import shift_array, shifted_warm_start

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _meta import run_meta, start as _run_start  # noqa: E402

SOLVERS = ("ours", "ipopt", "crocoddyl", "csqp")
N, DT = 20, 0.05
SPHERE = ObstacleConstraint("sphere", (0.5, 0.0, 0.75), 0.2)
MPC_DT = 0.01  # s between MPC solves (100 Hz)
MPC_SUBSTEPS = 10  # RK4 substeps of the plant per MPC period
MPC_STEPS = 200  # 2 s
# Our MPC settings (the lead's /tmp/b4.py).
OURS_COLD = IpddpOptions(tol=1e-7)
OURS_MPC = IpddpOptions(tol=1e-4, max_iter=30)
OURS_MU_FLOOR = 1e-4
PEER_MPC_MAX_ITER = 30  # iteration cap of the peers' warm MPC solves (same as ours)
CROC_DYN_TOL = 1e-6  # continuous dynamics must agree to this (pin 4.1 garbage trap)
CROC_STEP_TOL = 1e-3  # one RK4 step near hover: discretisations differ (Lie-group vs quaternion RK4)


# ----------------------------------------------------------------------------- instances
@dataclass(frozen=True)
class Instance:
    name: str
    x0: np.ndarray
    p_ref: tuple
    obstacles: tuple = ()
    guess: str = "hover"  # "hover" | "cross"
    mpc: bool = False
    intersample: bool = False  # obstacle constraints on the segments between knots (ours only)

    def ocp(self, x0=None) -> QuadrotorOcp:
        return QuadrotorOcp(x0=self.x0 if x0 is None else x0, p_ref=np.array(self.p_ref, float), N=N, dt=DT,
                            obstacles=self.obstacles, intersample=self.intersample)


def _x0_b3() -> np.ndarray:
    x = hover_state((0.0, 0.0, 1.0))
    a = np.deg2rad(30.0)
    x[3:7] = (np.cos(a / 2), np.sin(a / 2), 0.0, 0.0)
    x[10:13] = (1.0, -1.0, 0.5)
    return x


INSTANCES = (
    Instance("B1", hover_state((1.0, 0.0, 1.0)), (0.0, 0.0, 0.5)),
    Instance("B2", hover_state((1.0, 0.0, 1.0)), (0.0, 0.0, 0.5), (SPHERE,)),
    Instance("B2-cross", hover_state((1.0, 0.0, 1.0)), (0.0, 0.0, 0.5), (SPHERE,), guess="cross"),
    Instance("B3", _x0_b3(), (0.0, 0.0, 1.0)),
    Instance("B4", hover_state((1.0, 0.0, 1.0)), (0.0, 0.0, 0.5), mpc=True),
    Instance("B4-obs", hover_state((1.0, 0.0, 1.0)), (0.0, 0.0, 0.5), (SPHERE,), mpc=True),
    # B4-obs with the constraints between knots that the MPC uses by default (core/solver/ocp.py)
    Instance("B4-obs-seg", hover_state((1.0, 0.0, 1.0)), (0.0, 0.0, 0.5), (SPHERE,), mpc=True, intersample=True),
)
# Which solvers run which instance (BoxFDDP: no state constraints; CSQP: obstacle instances).
RUNS = {"ours": lambda inst: True, "ipopt": lambda inst: not inst.intersample,
        "crocoddyl": lambda inst: not inst.obstacles,
        "csqp": lambda inst: bool(inst.obstacles) and not inst.intersample}


_CROSS_GUESS = None


def crossing_guess() -> np.ndarray:
    """Inputs whose rollout from B1's x0 goes through the sphere: B1's unconstrained optimum
    (the straight-ish path from (1, 0, 1) to (0, 0, 0.5) passes the sphere's centre)."""
    global _CROSS_GUESS
    if _CROSS_GUESS is None:
        r = IpddpSolver(OURS_COLD).solve(INSTANCES[0].ocp())
        _CROSS_GUESS = r.U.copy()
        X = INSTANCES[0].ocp().rollout(_CROSS_GUESS)
        dmin = SPHERE.signed_distance(X[1:, :3]).min()
        assert dmin < 0, f"crossing guess does not enter the sphere (min distance {dmin})"
    return _CROSS_GUESS


def initial_guess(inst: Instance) -> np.ndarray:
    if inst.guess == "cross":
        return crossing_guess().copy()
    return inst.ocp().hover_guess()


def side(X: np.ndarray) -> str:
    """'over' / 'under' the sphere: z where the trajectory crosses x = 0.5 vs the centre's 0.75."""
    cx, cz = SPHERE.center[0], SPHERE.center[2]
    for k in range(len(X) - 1):
        a, b = X[k, 0] - cx, X[k + 1, 0] - cx
        if a == 0 or a * b < 0 or b == 0:
            t = 0.0 if a == b else a / (a - b)
            z = X[k, 2] + t * (X[k + 1, 2] - X[k, 2])
            return "over" if z > cz else "under"
    return "none"


def score(inst: Instance, U: np.ndarray, x0=None) -> dict:
    """Cost and violation of the inputs U under OUR RK4 and the shared SPEC cost."""
    ocp = inst.ocp(x0)
    U = np.asarray(U, float)
    X = ocp.rollout(U)
    out = {"cost": ocp.total_cost(X, U), "max_violation": ocp.max_violation(X, U)}
    if inst.obstacles:
        out["side"] = side(X)
        out["min_clearance_m"] = float(SPHERE.signed_distance(X[1:, :3]).min())
    return out


def stats_ms(times_s) -> dict:
    t = np.asarray(times_s) * 1e3
    return {"median": float(np.median(t)), "p95": float(np.percentile(t, 95)), "max": float(t.max()),
            "n": int(t.size)}


# ----------------------------------------------------------------------------- solvers
class Ours:
    name = "ours"

    def __init__(self):
        self.cold_solver = IpddpSolver(OURS_COLD)
        self.mpc_solver = IpddpSolver(OURS_MPC)
        # JIT warm-up (not timed).
        self.cold_solver.solve(INSTANCES[0].ocp())

    def cold(self, inst, U0):
        ocp = inst.ocp()
        t = time.perf_counter()
        r = self.cold_solver.solve(ocp, U0=U0)
        dt = time.perf_counter() - t
        return r.U, r.iterations, r.status, dt

    def mpc_start(self, inst):
        self.inst = inst
        self.res = self.cold_solver.solve(inst.ocp())

    def mpc_step(self, x):
        ws = shifted_warm_start(self.res, MPC_DT, DT, mu_floor=OURS_MU_FLOOR)
        self.res = self.mpc_solver.solve(self.inst.ocp(x), warm=ws)
        return self.res.U, self.res.iterations, self.res.status


class Ipopt:
    """CasADi + IPOPT, multiple shooting, exact Hessian (the optimality reference)."""

    name = "ipopt"

    def __init__(self):
        import casadi  # noqa: F401  (lazy: peers optional)

        self.ca = casadi
        self._cache = {}
        self.F = self._rk4()

    def _rk4(self):
        ca = self.ca
        P = QuadrotorParams()
        m, g = P.mass, P.gravity
        J = ca.DM(P.J)
        Jinv = ca.DM(np.linalg.inv(P.J))
        Bal = ca.DM(P.allocation)
        x = ca.SX.sym("x", 13)
        u = ca.SX.sym("u", 4)

        def rot(q):
            w, a, b, c = q[0], q[1], q[2], q[3]
            return ca.vertcat(
                ca.horzcat(1 - 2 * (b * b + c * c), 2 * (a * b - w * c), 2 * (a * c + w * b)),
                ca.horzcat(2 * (a * b + w * c), 1 - 2 * (a * a + c * c), 2 * (b * c - w * a)),
                ca.horzcat(2 * (a * c - w * b), 2 * (b * c + w * a), 1 - 2 * (a * a + b * b)))

        def f(x, u):
            q, v, w = x[3:7], x[7:10], x[10:13]
            R = rot(q)
            wr = Bal @ u
            qd = 0.5 * ca.vertcat(-q[1] * w[0] - q[2] * w[1] - q[3] * w[2],
                                  q[0] * w[0] + q[2] * w[2] - q[3] * w[1],
                                  q[0] * w[1] + q[3] * w[0] - q[1] * w[2],
                                  q[0] * w[2] + q[1] * w[1] - q[2] * w[0])
            vd = wr[0:3] / m + R.T @ ca.DM([0, 0, -g]) - ca.cross(w, v)
            wd = Jinv @ (wr[3:6] - ca.cross(w, J @ w))
            return ca.vertcat(R @ v, qd, vd, wd)

        k1 = f(x, u)
        k2 = f(x + 0.5 * DT * k1, u)
        k3 = f(x + 0.5 * DT * k2, u)
        k4 = f(x + DT * k3, u)
        xn = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xn = ca.vertcat(xn[0:3], xn[3:7] / ca.norm_2(xn[3:7]), xn[7:13])
        self.rot = rot
        return ca.Function("F", [x, u], [xn])

    def _nlp(self, inst, warm):
        key = (inst.p_ref, inst.obstacles, warm)
        if key in self._cache:
            return self._cache[key]
        ca = self.ca
        P = QuadrotorParams()
        uh = P.hover_thrust
        X = ca.SX.sym("X", 13, N + 1)
        U = ca.SX.sym("U", 4, N)
        x0 = ca.SX.sym("x0", 13)
        pref = ca.DM(inst.p_ref)
        J = 0
        g = [X[:, 0] - x0]
        lbg, ubg = [0.0] * 13, [0.0] * 13
        for k in range(N):
            xk, uk = X[:, k], U[:, k]
            vw = self.rot(xk[3:7]) @ xk[7:10]
            ep = xk[0:3] - pref
            eu = uk - uh
            J += DT * (10 * ca.dot(ep, ep) + ca.dot(vw, vw) + 0.1 * ca.dot(xk[10:13], xk[10:13])
                       + 0.01 * ca.dot(eu, eu))
            g.append(X[:, k + 1] - self.F(xk, uk))
            lbg += [0.0] * 13
            ubg += [0.0] * 13
        xN = X[:, N]
        vw = self.rot(xN[3:7]) @ xN[7:10]
        ep = xN[0:3] - pref
        J += 100 * ca.dot(ep, ep) + 10 * ca.dot(vw, vw)
        for o in inst.obstacles:
            c = ca.DM(o.center)
            rr = (o.radius + o.margin) ** 2
            for k in range(1, N + 1):
                d = X[0:3, k] - c
                g.append(ca.dot(d, d))
                lbg.append(rr)
                ubg.append(ca.inf)
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.hessian_approximation": "exact", "ipopt.tol": 1e-8}
        if warm:
            opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-4,
                         "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
                         "ipopt.warm_start_slack_bound_push": 1e-6, "ipopt.tol": 1e-6,
                         "ipopt.max_iter": 100})
        S = ca.nlpsol("ipopt", "ipopt", {"x": w, "f": J, "g": ca.vertcat(*g), "p": x0}, opts)
        nX = 13 * (N + 1)
        lbx = np.r_[np.full(nX, -np.inf), np.full(4 * N, P.u_min)]
        ubx = np.r_[np.full(nX, np.inf), np.full(4 * N, P.u_max)]
        self._cache[key] = (S, lbx, ubx, np.array(lbg), np.array(ubg), nX)
        return self._cache[key]

    @staticmethod
    def _unpack(w, nX):
        w = np.asarray(w).ravel()
        return w[:nX].reshape(N + 1, 13), w[nX:].reshape(N, 4)

    def _call(self, S, args):
        t = time.perf_counter()
        sol = S(**args)
        dt = time.perf_counter() - t
        st = S.stats()
        status = "converged" if st["success"] else str(st["return_status"])
        return sol, int(st["iter_count"]), status, dt

    def cold(self, inst, U0):
        S, lbx, ubx, lbg, ubg, nX = self._nlp(inst, warm=False)
        X0 = inst.ocp().rollout(U0)
        w0 = np.r_[X0.ravel(), U0.ravel()]
        sol, it, status, dt = self._call(S, dict(x0=w0, p=inst.x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg))
        _, U = self._unpack(sol["x"], nX)
        return U, it, status, dt

    def mpc_start(self, inst):
        self.inst = inst
        S, lbx, ubx, lbg, ubg, nX = self._nlp(inst, warm=False)
        U0 = inst.ocp().hover_guess()
        X0 = inst.ocp().rollout(U0)
        sol = S(x0=np.r_[X0.ravel(), U0.ravel()], p=inst.x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        self.sol = {k: np.asarray(v).ravel() for k, v in sol.items()}
        self.warm = self._nlp(inst, warm=True)

    def mpc_step(self, x):
        S, lbx, ubx, lbg, ubg, nX = self.warm
        t_shift = MPC_DT / DT
        X, U = self._unpack(self.sol["x"], nX)
        Xs = shift_array(X, t_shift)
        Xs[:, 3:7] /= np.linalg.norm(Xs[:, 3:7], axis=1, keepdims=True)
        Xs[0] = x
        Us = shift_array(U, t_shift)
        lam_g = self.sol["lam_g"]
        lg_dyn = shift_array(lam_g[:13 * (N + 1)].reshape(N + 1, 13), t_shift).ravel()
        lg_rest = lam_g[13 * (N + 1):]
        if lg_rest.size:
            lg_rest = shift_array(lg_rest.reshape(-1, N).T, t_shift).T.ravel()
        lx = self.sol["lam_x"]
        lxX, lxU = self._unpack(lx, nX)
        lam_x = np.r_[shift_array(lxX, t_shift).ravel(), shift_array(lxU, t_shift).ravel()]
        sol, it, status, _ = self._call(S, dict(x0=np.r_[Xs.ravel(), Us.ravel()], p=x, lbx=lbx, ubx=ubx,
                                                lbg=lbg, ubg=ubg, lam_g0=np.r_[lg_dyn, lg_rest], lam_x0=lam_x))
        self.sol = {k: np.asarray(v).ravel() for k, v in sol.items()}
        return self._unpack(self.sol["x"], nX)[1], it, status


def _to_pin(x):
    return np.concatenate([x[:3], x[4:7], x[3:4], x[7:]])


def _from_pin(y):
    return np.concatenate([y[:3], y[6:7], y[3:6], y[7:]])


class Crocoddyl:
    """Crocoddyl BoxFDDP on a pinocchio free-flyer (SPEC mass/inertia) with four thrusters."""

    name = "crocoddyl"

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
        self.check = self.dynamics_check()
        self.ok = self.check["continuous_max_diff"] <= CROC_DYN_TOL and self.check["step_max_diff_slow"] <= CROC_STEP_TOL \
            and self.check["allocation_max_diff"] <= 1e-12
        self._solvers = {}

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
            dam.calc(dd, _to_pin(x), u)
            cont = max(cont, float(np.abs(dd.xout - mdl.continuous(x, u)[7:]).max()))
            iam.calc(di, _to_pin(x), u)
            xn_c, xn = _from_pin(di.xnext), mdl.step(x, u, DT)
            if xn_c[3] * xn[3] < 0:
                xn_c[3:7] *= -1
            step = max(step, float(np.abs(xn_c - xn).max()))
            # near hover (the benchmark's regime): small velocities
            x[7:] *= 0.1
            iam.calc(di, _to_pin(x), u)
            xn_c, xn = _from_pin(di.xnext), mdl.step(x, u, DT)
            if xn_c[3] * xn[3] < 0:
                xn_c[3:7] *= -1
            step_slow = max(step_slow, float(np.abs(xn_c - xn).max()))
        # Order of the discrepancy in dt (a modelling bug would give O(dt), a discretisation
        # difference a higher order).
        order_diffs = []
        for h in (DT, DT / 2, DT / 4):
            iam_h = self._iam(self._dam(croc.CostModelSum(self.state, 4)), h)
            dh = iam_h.createData()
            iam_h.calc(dh, _to_pin(x), u)
            xn_c, xn = _from_pin(dh.xnext), mdl.step(x, u, h)
            if xn_c[3] * xn[3] < 0:
                xn_c[3:7] *= -1
            order_diffs.append(float(np.abs(xn_c - xn).max()))
        order = float(np.log2(order_diffs[1] / order_diffs[2]))
        y = _to_pin(hover_state())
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
        # |R v_B| = |v_B|: a body-velocity residual is the SPEC world-velocity term.
        wx = np.r_[np.zeros(6), np.full(3, 2 * wv), np.full(3, 2 * ww)]
        vel = croc.ResidualModelState(st, st.zero(), 4)
        costs.addCost("v", croc.CostModelResidual(st, croc.ActivationModelWeightedQuad(wx), vel), 1.0)
        if not terminal:
            ctl = croc.ResidualModelControl(st, np.full(4, self.P.hover_thrust))
            costs.addCost("u", croc.CostModelResidual(st, croc.ActivationModelWeightedQuad(np.full(4, 0.02)), ctl), 1.0)
        return costs

    def _constraints(self, inst, k):
        return None

    def problem(self, inst, x0):
        running = [self._iam(self._dam(self._costs(inst, False), self._constraints(inst, k)), DT) for k in range(N)]
        term = self._iam(self._dam(self._costs(inst, True), self._constraints(inst, N)), 0.0)
        pb = self.croc.ShootingProblem(_to_pin(x0), running, term)
        pb.nthreads = 1  # its default here is 2 (OpenMP over nodes), which is ~20x slower on 20 knots
        return pb

    def make_solver(self, problem):
        s = self.croc.SolverBoxFDDP(problem)
        return s

    def _get(self, inst):
        if inst.name not in self._solvers:
            pb = self.problem(inst, inst.x0)
            self._solvers[inst.name] = (pb, self.make_solver(pb))
        return self._solvers[inst.name]

    def cold(self, inst, U0):
        pb, s = self._get(inst)
        pb.x0 = _to_pin(inst.x0)
        us = [u.copy() for u in U0]
        t = time.perf_counter()
        xs = pb.rollout(us)
        conv = s.solve(xs, us, 200, True, 1e-9)
        dt = time.perf_counter() - t
        return np.array(s.us), int(s.iter), "converged" if conv else "not_converged", dt

    def cold_tight(self, inst, U0, th_stop=1e-9):
        """The same with a tighter stopping threshold than Crocoddyl's default (extra figure)."""
        pb, s = self._get(inst)
        old = s.th_stop
        s.th_stop = th_stop
        try:
            return self.cold(inst, U0)
        finally:
            s.th_stop = old

    def mpc_start(self, inst):
        self.inst = inst
        pb, s = self._get(inst)
        pb.x0 = _to_pin(inst.x0)
        us = list(inst.ocp().hover_guess())
        s.solve(pb.rollout(us), us, 200, True, 1e-9)
        self.U = np.array(s.us)

    def mpc_step(self, x):
        pb, s = self._get(self.inst)
        pb.x0 = _to_pin(x)
        us = list(shift_array(self.U, MPC_DT / DT))
        conv = s.solve(pb.rollout(us), us, PEER_MPC_MAX_ITER, True, 1e-9)
        self.U = np.array(s.us)
        return self.U, int(s.iter), "converged" if conv else "iteration_cap"


class Csqp(Crocoddyl):
    """mim-solvers CSQP: the Crocoddyl model plus the input box and the sphere as constraints."""

    name = "csqp"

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

    def cold(self, inst, U0):
        pb, s = self._get(inst)
        pb.x0 = _to_pin(inst.x0)
        us = [u.copy() for u in U0]
        t = time.perf_counter()
        xs = pb.rollout(us)
        conv = s.solve(xs, us, 100)
        dt = time.perf_counter() - t
        return np.array(s.us), int(s.iter), "converged" if conv else "not_converged", dt

    def mpc_start(self, inst):
        self.inst = inst
        pb, s = self._get(inst)
        pb.x0 = _to_pin(inst.x0)
        us = list(inst.ocp().hover_guess())
        s.solve(pb.rollout(us), us, 100)
        self.U = np.array(s.us)

    def mpc_step(self, x):
        pb, s = self._get(self.inst)
        pb.x0 = _to_pin(x)
        us = list(shift_array(self.U, MPC_DT / DT))
        conv = s.solve(pb.rollout(us), us, PEER_MPC_MAX_ITER)
        self.U = np.array(s.us)
        return self.U, int(s.iter), "converged" if conv else "iteration_cap"


FACTORIES = {"ours": Ours, "ipopt": Ipopt, "crocoddyl": Crocoddyl, "csqp": Csqp}


# ----------------------------------------------------------------------------- runners
def run_cold(solver, inst, repeats) -> dict:
    U0 = initial_guess(inst)
    times, its, statuses, U = [], [], [], None
    for _ in range(repeats):
        U, it, status, dt = solver.cold(inst, U0.copy())
        times.append(dt)
        its.append(it)
        statuses.append(status)
    out = score(inst, U)
    out.update({"time_ms": stats_ms(times), "iterations": float(np.median(its)), "status": statuses[-1],
                "guess": inst.guess})
    if hasattr(solver, "cold_tight") and not isinstance(solver, Csqp):
        out["th_stop"] = solver._get(inst)[1].th_stop
        tt, it2 = [], []
        for _ in range(repeats):
            U2, it, _st, dt = solver.cold_tight(inst, U0.copy())
            tt.append(dt)
            it2.append(it)
        out["tight"] = {"th_stop": 1e-9, "cost": score(inst, U2)["cost"], "time_ms": stats_ms(tt),
                        "iterations": float(np.median(it2))}
    if inst.obstacles:
        out["guess_min_clearance_m"] = float(SPHERE.signed_distance(inst.ocp().rollout(U0)[1:, :3]).min())
    return out


def run_mpc(solver, inst, repeats) -> dict:
    """B4 / B4-obs: 2 s closed loop on the nominal model; time per MPC step (shift + solve)."""
    P = QuadrotorParams()
    mdl = QuadrotorModel(P)
    times, its, statuses = [], [], {}
    worst_pred_viol, u_lo, u_hi, clear = 0.0, np.inf, -np.inf, np.inf
    closed_cost, sides = [], []
    x = None
    for _ in range(repeats):
        solver.mpc_start(inst)
        x = inst.x0.copy()
        path = [x[:3].copy()]
        J = 0.0
        for _step in range(MPC_STEPS):
            t = time.perf_counter()
            U, it, status = solver.mpc_step(x)
            times.append(time.perf_counter() - t)
            its.append(it)
            statuses[status] = statuses.get(status, 0) + 1
            U = np.asarray(U)
            worst_pred_viol = max(worst_pred_viol, score(inst, U, x)["max_violation"])
            u = U[0]
            u_lo, u_hi = min(u_lo, u.min()), max(u_hi, u.max())
            ocp = inst.ocp(x)
            J += ocp.stage_cost(0, x, np.clip(u, P.u_min, P.u_max)) * (MPC_DT / DT)
            for _i in range(MPC_SUBSTEPS):
                x = mdl.step(x, np.clip(u, P.u_min, P.u_max), MPC_DT / MPC_SUBSTEPS)
                path.append(x[:3].copy())
                if inst.obstacles:
                    clear = min(clear, float(SPHERE.signed_distance(x[:3])))
        closed_cost.append(J)
        sides.append(side(np.array(path)))
    box_viol = max(0.0, P.u_min - u_lo, u_hi - P.u_max)
    out = {"cost": float(np.median(closed_cost)),
           "cost_definition": "closed-loop SPEC running cost integrated over the 2 s (rectangle rule at 100 Hz)",
           "time_ms": stats_ms(times), "iterations": float(np.median(its)), "iterations_max": int(max(its)),
           "status_counts": statuses,
           "max_violation": float(max(worst_pred_viol, box_viol)),
           "max_violation_definition": "max over MPC steps of the returned plan's violation (our rollout from the "
                                       "current state, box and sphere at knots 1..N) and of the applied input's box",
           "applied_u_range": [float(u_lo), float(u_hi)],
           "final_position_error_m": float(np.linalg.norm(x[:3] - np.array(inst.p_ref))),
           "mpc_loops": repeats}
    if inst.obstacles:
        out["side"] = sides[-1] if len(set(sides)) == 1 else "/".join(sides)
        # The sphere is imposed at the 50 ms knots only; the plant, sampled every 1 ms, can clip it between knots.
        out["closed_loop_min_clearance_m"] = clear
    return out


TARGETS = "issue 3 'Figures to reach'"


def compare(results: dict) -> dict:
    """Ratios ours / peer and the issue's targets (B2: against IPOPT's optimum on the same side)."""
    out = {"ratios": {}, "targets": {}}
    ipopt_side = {}
    for name in ("B2", "B2-cross"):
        r = results.get(name, {}).get("ipopt")
        if r and "error" not in r:
            ipopt_side[r["side"]] = min(ipopt_side.get(r["side"], np.inf), r["cost"])
    for inst, row in results.items():
        o = row.get("ours")
        if not o or "error" in o:
            continue
        for name, r in row.items():
            if name == "ours" or "error" in r:
                continue
            out["ratios"][f"{inst}/{name}"] = {"time_median_ratio": o["time_ms"]["median"] / r["time_ms"]["median"],
                                               "cost_gap_rel": (o["cost"] - r["cost"]) / abs(r["cost"])}
        t = out["targets"]
        if inst in ("B1", "B3") and "ipopt" in row and "error" not in row["ipopt"]:
            gap = (o["cost"] - row["ipopt"]["cost"]) / row["ipopt"]["cost"]
            t[f"{inst}: cost within 0.1% of IPOPT"] = {"gap_rel": gap, "pass": bool(gap <= 1e-3)}
        if inst in ("B2", "B2-cross") and o.get("side") in ipopt_side:
            ref = ipopt_side[o["side"]]
            gap = (o["cost"] - ref) / ref
            t[f"{inst}: cost within 0.1% of IPOPT on the same side ({o['side']})"] = {
                "gap_rel": gap, "ipopt_same_side_cost": ref, "pass": bool(gap <= 1e-3)}
        if not inst.startswith("B4"):
            t[f"{inst}: violation <= 1e-6"] = {"value": o["max_violation"], "pass": bool(o["max_violation"] <= 1e-6)}
        tm = o["time_ms"]
        if inst == "B4":
            t["B4: warm median <= 2 ms"] = {"value": tm["median"], "pass": bool(tm["median"] <= 2.0)}
            t["B4: warm p95 <= 5 ms"] = {"value": tm["p95"], "pass": bool(tm["p95"] <= 5.0)}
            c = row.get("crocoddyl")
            if c and "error" not in c:
                t["B4: median no slower than Crocoddyl"] = {"ours": tm["median"], "crocoddyl": c["time_ms"]["median"],
                                                            "pass": bool(tm["median"] <= c["time_ms"]["median"])}
        if inst == "B4-obs":
            t["B4-obs: warm median <= 5 ms"] = {"value": tm["median"], "pass": bool(tm["median"] <= 5.0)}
            t["B4-obs: warm p95 <= 10 ms"] = {"value": tm["p95"], "pass": bool(tm["p95"] <= 10.0)}
        if inst == "B1" and "crocoddyl" in row and "error" not in row["crocoddyl"]:
            c = row["crocoddyl"]["time_ms"]["median"]
            t["B1: cold no slower than Crocoddyl (default th_stop)"] = {"ours": tm["median"], "crocoddyl": c,
                                                                        "pass": bool(tm["median"] <= c)}
            if "tight" in row["crocoddyl"]:
                c2 = row["crocoddyl"]["tight"]["time_ms"]["median"]
                t["B1: cold no slower than Crocoddyl (th_stop 1e-9)"] = {"ours": tm["median"], "crocoddyl": c2,
                                                                         "pass": bool(tm["median"] <= c2)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=str, default=None, help="write results to this JSON file")
    ap.add_argument("--only", nargs="+", choices=SOLVERS, default=list(SOLVERS), help="solvers to run")
    ap.add_argument("--repeats", type=int, default=7, help="repeats per cold instance (>= 1)")
    ap.add_argument("--mpc-repeats", type=int, default=2, help="closed loops per MPC instance (>= 1)")
    ap.add_argument("--instances", nargs="+", default=[i.name for i in INSTANCES],
                    choices=[i.name for i in INSTANCES])
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.mpc_repeats < 1:
        ap.error(f"--repeats and --mpc-repeats must be >= 1, got {args.repeats}, {args.mpc_repeats}")

    started = _run_start()
    meta = {"python": sys.version.split()[0], "machine": platform.machine(), "processor": platform.processor(),
            "threads": "1 (OMP/OPENBLAS/MKL/NUMBA_NUM_THREADS=1)", "repeats": args.repeats,
            "mpc_repeats": args.mpc_repeats, "skipped": {}}
    solvers = {}
    for name in args.only:
        try:
            s = FACTORIES[name]()
        except ImportError as e:
            meta["skipped"][name] = f"not installed: {e}"
            print(f"[skip] {name}: {e}", file=sys.stderr)
            continue
        if isinstance(s, Crocoddyl):
            meta["crocoddyl_dynamics_check"] = s.check
            if not s.ok:
                meta["skipped"][name] = f"dynamics disagree with ours: {s.check}"
                print(f"[skip] {name}: dynamics check failed {s.check}", file=sys.stderr)
                continue
        solvers[name] = s
    meta["versions"] = _versions()

    results = {}
    for inst in INSTANCES:
        if inst.name not in args.instances:
            continue
        results[inst.name] = {}
        for name, s in solvers.items():
            cond = RUNS[name]
            if cond is not None and not cond(inst):
                continue
            t0 = time.perf_counter()
            try:
                r = run_mpc(s, inst, args.mpc_repeats) if inst.mpc else run_cold(s, inst, args.repeats)
            except Exception as e:  # a peer failing must not kill the whole run; record it
                r = {"error": f"{type(e).__name__}: {e}"}
            results[inst.name][name] = r
            print(f"  {inst.name:9s} {name:10s} done in {time.perf_counter() - t0:6.1f} s", file=sys.stderr)

    comp = compare(results)
    print_table(results, comp)
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            meta.update(run_meta(started, **{k: v for k, v in meta.items() if k not in ("python", "machine")}))
            json.dump({"_meta": meta, "_comparison": comp, **results}, f, indent=2, default=float)
        print(f"wrote {args.json}")
    return 0


def _versions() -> dict:
    out = {"numpy": np.__version__}
    for mod, attr in (("casadi", "__version__"), ("crocoddyl", "__version__"), ("pinocchio", "__version__"),
                      ("numba", "__version__")):
        if mod in sys.modules:
            out[mod] = getattr(sys.modules[mod], attr, "?")
    try:
        from importlib.metadata import version
        out["mim-solvers"] = version("mim-solvers")
    except Exception:
        pass
    return out


def print_table(results: dict, comp: dict) -> None:
    hdr = f"{'instance':9s} {'solver':10s} {'cost':>11s} {'med ms':>8s} {'p95 ms':>8s} {'max ms':>8s} " \
          f"{'iters':>6s} {'viol':>9s}  status / side"
    print(hdr)
    print("-" * len(hdr))
    for inst, row in results.items():
        for name, r in row.items():
            if "error" in r:
                print(f"{inst:9s} {name:10s} ERROR {r['error']}")
                continue
            t = r["time_ms"]
            extra = r.get("status", "")
            if "status_counts" in r:
                extra = ",".join(f"{k}:{v}" for k, v in r["status_counts"].items())
            if "side" in r:
                extra += f" side={r['side']}"
            if "closed_loop_min_clearance_m" in r:
                extra += f" clear={r['closed_loop_min_clearance_m']:+.1e}"
            if "final_position_error_m" in r:
                extra += f" |p_end-p_ref|={r['final_position_error_m']:.1e}"
            print(f"{inst:9s} {name:10s} {r['cost']:11.6f} {t['median']:8.2f} {t['p95']:8.2f} {t['max']:8.2f} "
                  f"{r['iterations']:6.1f} {r['max_violation']:9.2e}  {extra}")
            if "tight" in r:
                tt = r["tight"]
                print(f"{'':9s} {'  th1e-9':10s} {tt['cost']:11.6f} {tt['time_ms']['median']:8.2f} "
                      f"{tt['time_ms']['p95']:8.2f} {tt['time_ms']['max']:8.2f} {tt['iterations']:6.1f}")
    print()
    print("ours / peer: median time ratio (< 1: ours faster), cost gap (ours - peer) / peer")
    for key, v in comp["ratios"].items():
        print(f"  {key:22s} time {v['time_median_ratio']:7.3f}   cost {v['cost_gap_rel']:+.2e}")
    print()
    print(f"targets ({TARGETS}):")
    for key, v in comp["targets"].items():
        vals = ", ".join(f"{k}={x:.4g}" if isinstance(x, float) else f"{k}={x}" for k, x in v.items() if k != "pass")
        print(f"  [{'PASS' if v['pass'] else 'FAIL'}] {key}: {vals}")


if __name__ == "__main__":
    sys.exit(main())
