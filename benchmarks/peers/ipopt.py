"""CasADi + IPOPT, the optimality reference: multiple shooting with the same RK4 step as ours
(quaternion renormalised inside it), exact Hessian, tol 1e-8, box on u, ||p_k - c||^2 >= r^2 at
knots 1..N. An MPC step shifts the previous primal solution and multipliers and solves with
``warm_start_init_point`` (mu_init 1e-4, tol 1e-6, at most 100 iterations)."""
from __future__ import annotations

import time

import numpy as np

from dampc_drake.core.model.params import QuadrotorParams
from dampc_drake.core.solver.warmstart import shift_array

from ..problems import DT, MPC_DT, N
from .base import PeerBase, Solve


class Ipopt(PeerBase):
    name = "ipopt"
    requires = ("casadi",)

    def __init__(self):
        import casadi  # lazy: peers are optional

        self.ca = casadi
        self._cache = {}
        self.F = self._rk4()

    def handles(self, problem) -> bool:
        return not problem.intersample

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

    def setup(self, problem) -> None:
        self.problem = problem
        self.cold = self._nlp(problem, warm=False)

    def solve_cold(self, U0) -> Solve:
        inst = self.problem
        S, lbx, ubx, lbg, ubg, nX = self.cold
        X0 = inst.ocp().rollout(U0)
        w0 = np.r_[X0.ravel(), U0.ravel()]
        sol, it, status, dt = self._call(S, dict(x0=w0, p=inst.x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg))
        return Solve(self._unpack(sol["x"], nX)[1], it, status, dt)

    def start_mpc(self) -> None:
        inst = self.problem
        S, lbx, ubx, lbg, ubg, nX = self.cold
        U0 = inst.ocp().hover_guess()
        X0 = inst.ocp().rollout(U0)
        sol = S(x0=np.r_[X0.ravel(), U0.ravel()], p=inst.x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        self.sol = {k: np.asarray(v).ravel() for k, v in sol.items()}
        self.warm = self._nlp(inst, warm=True)

    def solve_warm(self, x) -> Solve:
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
        lxX, lxU = self._unpack(self.sol["lam_x"], nX)
        lam_x = np.r_[shift_array(lxX, t_shift).ravel(), shift_array(lxU, t_shift).ravel()]
        sol, it, status, _ = self._call(S, dict(x0=np.r_[Xs.ravel(), Us.ravel()], p=x, lbx=lbx, ubx=ubx,
                                                lbg=lbg, ubg=ubg, lam_g0=np.r_[lg_dyn, lg_rest], lam_x0=lam_x))
        self.sol = {k: np.asarray(v).ravel() for k, v in sol.items()}
        return Solve(self._unpack(self.sol["x"], nX)[1], it, status)
