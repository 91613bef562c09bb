"""Interior-point differential dynamic programming (IP-DDP) for MPC.

Reference: A. Pavlov, I. Shames, C. Manzie, "Interior Point Differential Dynamic Programming",
IEEE TCST 2021 (arXiv 2004.12710), and its MATLAB reference code ``xapavlov/ipddp``
(``backwardpass.m``, ``forwardpass.m``). The paper's text was not available to us here, so the
equations below carry our own labels (E1-E6) instead of the paper's numbers; each names the
reference-code quantity it matches.

Problem::

    min_U  sum_k l(x_k, u_k) + l_N(x_N)   s.t.  x_{k+1} = f(x_k, u_k),  c(x_k, u_k) <= 0

The inequalities get duals ``s >= 0`` and, in the infeasible variant, slacks ``y >= 0`` with
``c + y = 0``. The perturbed KKT conditions ``S y = mu`` are linearised stage by stage inside the
DDP backward pass (reference code: ``alg.infeas`` branch)::

    (E1) r = S y - mu,   r̂ = S (c + y) - r
    (E2) Q̂u = Qu + cu^T Y^-1 r̂,  Q̂uu = Quu + cu^T Y^-1 S cu,  Q̂ux = Qux + cu^T Y^-1 S cx  (same for x)
    (E3) k = -(Q̂uu + rho I)^-1 Q̂u,   K = -(Q̂uu + rho I)^-1 Q̂ux
    (E4) ks = Y^-1 (r̂ + S cu k),  Ks = Y^-1 S (cx + cu K);  ky = -(c + y) - cu k,  Ky = -(cx + cu K)
    (E5) Vx = Q̂x + K^T Q̂uu k + K^T Q̂u + Q̂ux^T k,   Vxx = Q̂xx + K^T Q̂uu K + K^T Q̂ux + Q̂ux^T K

Here ``Qx, Qu`` already contain ``c^T s`` and the dynamics enter to first order (Gauss-Newton /
iLQR form: no second derivatives of f or c). The feasible variant is the special case ``y = -c``
(then ``r̂ = r``, the reference code's ``else`` branch); we use it for input boxes, so every iterate
and the returned first input satisfy the box, and the infeasible variant for state (obstacle)
constraints, so an initial guess that crosses an obstacle is admissible (REFERENCES.md).

Forward pass (E6): ``u = u + a k + K dx`` with ``dx = x̂ ⊖ x`` on the state manifold, and likewise
``s``, ``y``; fraction-to-boundary ``s, y >= (1 - tau) s_old, y_old`` with ``tau = max(0.99, 1 - mu)``;
step sizes ``a = 2^-i``, i = 0..10. Acceptance uses a filter on (barrier cost
``phi = J - mu sum log y``, primal infeasibility ``theta = sum |c + y|`` over slack rows); when all
constraints are feasible-type, phi must decrease. Barrier update: when the optimality error
``max(|Qu|, |r|, |c + y|) <= 0.2 mu``, ``mu <- max(tol / 10, min(0.2 mu, mu^1.2))``, the backward
pass is re-run on the same linearisation, and the filter is reset *and seeded with the current
iterate* (an empty filter admits spurious steps, cddp-cpp PR 174). Here ``|Qu|`` is the
Lagrangian gradient ``lu + fu^T Vx' + cu^T s`` (the reference code uses the barrier-corrected Q̂u;
both vanish together at a KKT point).

Regularisation: ``Q̂uu + rho I`` (additive, so it does not vanish when ``Quu`` is singular,
unlike the reference MATLAB code's scaling); rho grows by 10x on a failed Cholesky or a failed
line search and shrinks by 10x after a success; at ``rho_max`` the solve stops with status
``failed`` and the current (best) iterate instead of looping forever.

Stopping (all documented, each tested):

* ``converged``: ``max(kkt_error, mu) <= tol``, with ``kkt_error`` the optimality error above;
* ``iteration_cap``: ``max_iter`` iterations done;
* ``time_cap``: ``time_budget_s`` wall time spent (checked between iterations);
* ``failed``: regularisation cap reached, non-finite rollout, initial cost, barrier parameter,
  optimality error or step (an overflowing cost would otherwise keep mu infinite and loop), or the result still violates the
  constraints by more than ``violation_tol`` at the end (the least-violating iterate is
  returned).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import ipddp_kernels as kern
from .ipddp_reference import GenericOcp, backward_pass_reference
from .lie import state_difference, state_integrate
from .ocp import OcpResult, QuadrotorOcp, obstacle_array
from .quadrotor import model_arrays, rollout as _rollout_kernel, linearize as _linearize_kernel

STATUSES = ("converged", "iteration_cap", "time_cap", "failed")


@dataclass(frozen=True)
class IpddpOptions:
    """Solver options. Defaults follow the reference code (``xapavlov/ipddp``) where it has one."""

    tol: float = 1e-7  # KKT tolerance
    max_iter: int = 200
    time_budget_s: float | None = None  # wall-time cap per solve [s]
    mu0: float | None = None  # initial barrier; None -> J / (N * nc) as in the reference code
    s0: float = 0.1  # initial dual
    y0: float = 0.01  # minimum initial slack
    n_alpha: int = 11  # step sizes 1, 1/2, ..., 1/1024
    rho0: float = 0.0
    rho_min: float = 1e-9
    rho_max: float = 1e8
    violation_tol: float = 1e-4  # a final max(c) above this is reported as failed
    fail_on_violation: bool = True  # False: a capped solve that violates keeps its cap status (the MPC judges it)
    reference: bool = False  # use the readable numpy backward pass (slow)
    verbose: bool = False  # print one line per iteration
    central_start: bool = True  # cold start: box duals s = mu / y (else s0 everywhere, as the reference code)

    def __post_init__(self):
        if not (np.isfinite(self.tol) and self.tol > 0):
            raise ValueError(f"tol must be > 0, got {self.tol!r}")
        if not (isinstance(self.max_iter, (int, np.integer)) and self.max_iter >= 1):
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")
        if self.time_budget_s is not None and not (np.isfinite(self.time_budget_s) and self.time_budget_s > 0):
            raise ValueError(f"time_budget_s must be > 0 [s] or None, got {self.time_budget_s!r}")
        if self.mu0 is not None and not (np.isfinite(self.mu0) and self.mu0 > 0):
            raise ValueError(f"mu0 must be > 0 or None, got {self.mu0!r}")
        if not (self.s0 > 0 and self.y0 > 0):
            raise ValueError(f"s0 and y0 must be > 0, got s0={self.s0!r}, y0={self.y0!r}")


@dataclass
class WarmStart:
    """Primal-dual iterate carried between MPC solves (replaced, never mutated, by the MPC).

    The MPC also keeps here (so that it lives in the Drake Context) the last *valid* plan, which
    its closed-loop fallback tracks (``core.fallback``), and whether the previous tick already
    started from a violated constraint (``core.ocp.start_relaxation``).
    """

    U: np.ndarray  # (N, nu)
    s: np.ndarray | None = None  # (N, nc)
    y: np.ndarray | None = None  # (N, nc) (only the slack rows are used)
    mu: float | None = None
    plan_X: np.ndarray | None = None  # (N+1, nx) last valid plan's states at its knots
    plan_t0: float = float("nan")  # s, time of the plan's first knot
    recovery: np.ndarray | None = None  # (n_obstacles, 4) anchored relaxation profile (core.ocp), or None
    recovery_t0: float = float("nan")  # s, time at which ``recovery`` was anchored

    def __deepcopy__(self, memo):
        # Drake deep-copies abstract state on every clone / update; the generic dataclass path is slow
        return WarmStart(U=self.U.copy(), s=None if self.s is None else self.s.copy(),
                         y=None if self.y is None else self.y.copy(), mu=self.mu,
                         plan_X=self.plan_X, plan_t0=self.plan_t0, recovery=self.recovery,
                         recovery_t0=self.recovery_t0)


class _QuadrotorEval:
    """Fast path: numba kernels for the quadrotor OCP."""

    def __init__(self, ocp: QuadrotorOcp):
        self.ocp = ocp
        self.N, self.nu, self.ndx, self.nc = ocp.N, 4, 12, ocp.nc
        self.n_box = ocp.n_box
        self.arr = model_arrays(ocp.params)
        self.obs = obstacle_array(ocp.obstacles)
        self.relax = np.ascontiguousarray(ocp.relax)
        self.chord = int(ocp.chord_code)
        self.W = ocp.weights.packed()
        self.dB = np.asarray(ocp.d_B, float)
        P = ocp.params
        self.umin, self.umax = float(P.u_min), float(P.u_max)
        N, nc = self.N, self.nc
        self.buf = dict(
            lx=np.empty((N, 12)), lu=np.empty((N, 4)), lxx=np.empty((N, 12, 12)), luu=np.empty((N, 4, 4)),
            lux=np.empty((N, 4, 12)), VxN=np.empty(12), VxxN=np.empty((12, 12)),
            c=np.empty((N, nc)), cx=np.empty((N, nc, 12)), cu=np.empty((N, nc, 4)))

    def rollout(self, U):
        o = self.ocp
        return _rollout_kernel(o.x0, U, o.d_W, self.dB, o.dt, *self.arr)

    def cost(self, X, U):
        o = self.ocp
        return kern.quad_cost(X, U, o.p_ref, o.v_ref, o.u_ref, self.W, o.dt)

    def constraints(self, X, U):
        c = np.empty((self.N, self.nc))
        kern.quad_constraints(X, U, np.empty((0, 0, 0)), np.empty((0, 0, 0)), self.obs, self.relax, self.chord,
                              self.umin, self.umax,
                              c, self.buf["cx"], self.buf["cu"], False)
        return c

    def derivatives(self, X, U):
        o, b = self.ocp, self.buf
        A, B = _linearize_kernel(X, U, o.d_W, self.dB, o.dt, *self.arr)
        kern.quad_cost_derivs(X, U, o.p_ref, o.v_ref, o.u_ref, self.W, o.dt, b["lx"], b["lu"], b["lxx"],
                              b["luu"], b["lux"], b["VxN"], b["VxxN"])
        kern.quad_constraints(X, U, A, B, self.obs, self.relax, self.chord, self.umin, self.umax,
                              b["c"], b["cx"], b["cu"], True)
        return (A, B, b["lx"], b["lu"], b["lxx"], b["luu"], b["lux"], b["VxN"], b["VxxN"], b["c"], b["cx"], b["cu"])

    def forward(self, X, U, s, y, gains, alpha):
        o = self.ocp
        k, K, ks, Ks, ky, Ky = gains
        Xn = np.empty_like(X); Un = np.empty_like(U); sn = np.empty_like(s); yn = np.empty_like(y)
        cn = np.empty_like(s)
        ok = kern.quad_forward(o.x0, X, U, s, y, k, K, ks, Ks, ky, Ky, alpha, self.n_box, self.obs,
                               self.relax, self.chord,
                               self.umin, self.umax, o.d_W, self.dB, o.dt, *self.arr, Xn, Un, sn, yn, cn)
        return ok, Xn, Un, sn, yn, cn


class _GenericEval:
    """Reference path for any ``GenericOcp`` (numpy, python loops)."""

    def __init__(self, ocp: GenericOcp):
        self.ocp = ocp
        self.N, self.nu, self.ndx, self.nc, self.n_box = ocp.N, ocp.nu, ocp.ndx, ocp.nc, ocp.n_box

    def rollout(self, U):
        return self.ocp.rollout(U)

    def cost(self, X, U):
        return self.ocp.total_cost(X, U)

    def constraints(self, X, U):
        return self.ocp.constraint_values(X, U)

    def derivatives(self, X, U):
        return self.ocp.derivatives(X, U)

    def forward(self, X, U, s, y, gains, alpha):
        return self.ocp.forward(X, U, s, y, gains, alpha)


def _make_eval(ocp):
    if isinstance(ocp, QuadrotorOcp):
        return _QuadrotorEval(ocp)
    if isinstance(ocp, GenericOcp):
        return _GenericEval(ocp)
    raise TypeError(f"unsupported OCP type {type(ocp).__name__}")


def _all_finite(*values) -> bool:
    """True when every scalar / array in ``values`` is finite (the solver's guard against overflow:
    an infinite cost makes the barrier parameter mu = |J| / (N nc) infinite, and mu = min(0.2 mu,
    mu^1.2) would then never decrease)."""
    return all(bool(np.all(np.isfinite(v))) for v in values)


class IpddpSolver:
    """IP-DDP solver. Stateless between calls: everything a warm start needs is in ``WarmStart``."""

    def __init__(self, options: IpddpOptions | None = None):
        self.options = options or IpddpOptions()

    # ------------------------------------------------------------------ helpers
    def _backward(self, derivs, s, y, mu, rho):
        A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu = derivs
        if self.options.reference:
            return backward_pass_reference(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu, s, y, mu, rho)
        N, ndx, nu = B.shape
        nc = c.shape[1]
        k = np.empty((N, nu)); K = np.empty((N, nu, ndx))
        ks = np.empty((N, nc)); Ks = np.empty((N, nc, ndx))
        ky = np.empty((N, nc)); Ky = np.empty((N, nc, ndx))
        dV = np.zeros(2); err = np.zeros(3)
        ok = kern.backward_pass(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu, s, y, float(mu), float(rho),
                                k, K, ks, Ks, ky, Ky, dV, err)
        return ok, (k, K, ks, Ks, ky, Ky), dV, err

    @staticmethod
    def _merit(ev, J, c, y, mu):
        nb = ev.n_box
        if y.size == 0:
            return J, 0.0
        phi = J - mu * float(np.sum(np.log(y)))
        theta = float(np.sum(np.abs(c[:, nb:] + y[:, nb:]))) if c.shape[1] > nb else 0.0
        return phi, theta

    # ------------------------------------------------------------------ solve
    def solve(self, ocp, U0=None, warm: WarmStart | None = None) -> OcpResult:
        """Solve ``ocp`` from an initial input guess ``U0`` (N, nu) or a ``WarmStart``.

        Returns an ``OcpResult``; never raises from inside the iteration for numerical trouble
        (status ``failed`` instead). Bad arguments raise ``ValueError``.
        """
        t_start = time.perf_counter()
        opt = self.options
        ev = _make_eval(ocp)
        N, nu, nc, nb = ev.N, ev.nu, ev.nc, ev.n_box
        if warm is not None:
            U0 = warm.U
        if U0 is None:
            U0 = ocp.hover_guess() if hasattr(ocp, "hover_guess") else np.zeros((N, nu))
        U = np.array(U0, dtype=float)
        if U.shape != (N, nu):
            raise ValueError(f"initial input guess must have shape ({N}, {nu}), got {U.shape}")
        if not np.all(np.isfinite(U)):
            raise ValueError("initial input guess must be finite")
        # Box rows are feasible-type: push the guess strictly inside the box.
        if nb:
            lo, hi = self._box(ocp)
            margin = 1e-6 * np.maximum(1.0, hi - lo)
            U = np.clip(U, lo + margin, hi - margin)
        X = ev.rollout(U)
        if not np.all(np.isfinite(X)):
            return self._result("failed", ocp, ev, X, U, np.zeros((N, nc)), np.zeros((N, nc)), 0.0, 0, np.inf,
                                t_start, "initial rollout is not finite")
        J = ev.cost(X, U)
        c = ev.constraints(X, U)
        if not (np.isfinite(J) and np.all(np.isfinite(c))):
            return self._result("failed", ocp, ev, X, U, np.zeros((N, nc)), np.zeros((N, nc)), 0.0, 0, np.inf,
                                t_start, "initial cost or constraints are not finite")
        viol0 = float(max(0.0, np.max(c))) if c.size else 0.0
        y = np.maximum(-c, opt.y0)
        if warm is not None and warm.y is not None and warm.y.shape == (N, nc):
            y[:, nb:] = np.maximum(warm.y[:, nb:], 1e-8)
        y[:, :nb] = -c[:, :nb]
        if warm is not None and warm.mu is not None:
            mu = float(warm.mu)
        elif opt.mu0 is not None:
            mu = opt.mu0
        else:
            mu = max(abs(J) / max(N * max(nc, 1), 1), 1e-8) if nc else 0.0
        if warm is not None and warm.s is not None and warm.s.shape == (N, nc):
            s = np.maximum(warm.s, 1e-10)
        else:
            s = np.full((N, nc), opt.s0)
            if opt.central_start and nb:
                # box rows start on the central path (s y = mu): their slacks are large (the guess
                # is far inside the box), and s0 = 0.1 would give a complementarity residual
                # s y >> mu that costs many iterations to remove.
                s[:, :nb] = np.clip(mu / y[:, :nb], 1e-8, opt.s0)
        phi, theta = self._merit(ev, J, c, y, mu)
        filt = [(phi, theta)]
        best = (float(np.max(c)) if c.size else 0.0, X, U, s, y)  # least-violating accepted iterate
        rho = opt.rho0
        dual_reset = False
        status, msg = "iteration_cap", ""
        it = 0
        kkt = np.inf
        gains = None
        while it < opt.max_iter:
            if opt.time_budget_s is not None and time.perf_counter() - t_start > opt.time_budget_s:
                status = "time_cap"
                break
            it += 1
            derivs = ev.derivatives(X, U)
            # backward pass with regularisation; barrier updates re-run it on the same derivatives
            done = nonfinite = False
            while True:
                while True:
                    ok, gains_try, dV, err = self._backward(derivs, s, y, mu, rho)
                    if ok:
                        break
                    rho = max(rho * 10.0, 1e-6)
                    if rho > opt.rho_max:
                        break
                if not ok:
                    break
                gains = gains_try
                kkt = float(np.max(err)) if nc else float(err[0])
                if not _all_finite(mu, kkt, dV, gains_try[0], gains_try[2], gains_try[4]):
                    ok, nonfinite = False, True  # non-finite barrier, residual or step: stop, never loop
                    break
                if max(kkt, mu) <= opt.tol:
                    done = True
                    break
                if nc and kkt <= 0.2 * mu and mu > opt.tol / 10.0:
                    mu = max(opt.tol / 10.0, min(0.2 * mu, mu ** 1.2))
                    phi, theta = self._merit(ev, J, c, y, mu)
                    filt = [(phi, theta)]
                    continue
                break
            if not ok:
                status, msg = "failed", ("non-finite barrier, residual or step" if nonfinite
                                         else "regularisation cap reached in the backward pass")
                break
            if done:
                status = "converged"
                it -= 1  # this iteration only verified optimality
                break
            # forward pass / line search
            tau = max(0.99, 1.0 - mu)
            accepted = False
            alpha = 1.0
            for _ in range(opt.n_alpha):
                okf, Xn, Un, sn, yn, cn = ev.forward(X, U, s, y, gains, alpha)
                alpha *= 0.5
                if not okf:
                    continue
                if nc:
                    if np.any(yn < (1.0 - tau) * y) or np.any(sn < (1.0 - tau) * s):
                        continue
                Jn = ev.cost(Xn, Un)
                if not np.isfinite(Jn):
                    continue
                phin, thetan = self._merit(ev, Jn, cn, yn, mu)
                if nc > nb:
                    if any(phin >= fp and thetan >= ft for fp, ft in filt):
                        continue
                else:
                    if phin >= filt[0][0]:
                        # allow tiny increases from round-off at the optimum
                        if not (phin - filt[0][0] <= 1e-12 * max(1.0, abs(phin))):
                            continue
                accepted = True
                break
            if opt.verbose:
                print(f"it {it:3d} J {J:.8f} mu {mu:.2e} kkt {kkt:.2e} (Qu {err[0]:.1e} r {err[1]:.1e} "
                      f"p {err[2]:.1e}) alpha {2 * alpha if accepted else 0:.4f} rho {rho:.1e}")
            if accepted:
                X, U, s, y, c, J = Xn, Un, sn, yn, cn, Jn
                viol = float(np.max(c)) if c.size else 0.0
                if viol < best[0]:
                    best = (viol, X, U, s, y)
                if nc > nb:
                    filt = [(fp, ft) for fp, ft in filt if not (fp >= phin and ft >= thetan)]
                    filt.append((phin, thetan))
                else:
                    filt = [(phin, thetan)]
                rho = rho / 10.0 if rho > opt.rho_min * 10 else 0.0
            else:
                rho = max(rho * 10.0, 1e-6)
                if rho > opt.rho_max and not dual_reset and nc > nb:
                    # Dual reset (once per solve): a slack row driven to zero inflates its dual
                    # (s = mu / y) and with it the Lagrangian gradient, so no step is accepted.
                    # Put the duals back on the central path s = mu / y and start again with no
                    # regularisation, instead of failing. On the infeasible-start property test
                    # (tests/test_safety.py, 200 cold solves) it turned 3 failures into
                    # 3 converged solves.
                    dual_reset = True
                    s = np.clip(mu / np.maximum(y, 1e-12), 1e-8, max(opt.s0, 1.0))
                    rho = opt.rho0
                    phi, theta = self._merit(ev, J, c, y, mu)
                    filt = [(phi, theta)]
                    continue
                if rho > opt.rho_max:
                    status, msg = "failed", "line search failed at the regularisation cap"
                    break
        if status == "failed" and best[0] < (float(np.max(c)) if c.size else 0.0):
            _, X, U, s, y = best  # report the least-violating iterate seen
        res = self._result(status, ocp, ev, X, U, s, y, mu, it, kkt, t_start, msg, gains)
        res.initial_violation = viol0
        return res

    @staticmethod
    def _box(ocp):
        if isinstance(ocp, QuadrotorOcp):
            return np.full(4, ocp.params.u_min), np.full(4, ocp.params.u_max)
        return np.asarray(ocp.u_lo, float), np.asarray(ocp.u_hi, float)

    def _result(self, status, ocp, ev, X, U, s, y, mu, it, kkt, t_start, msg, gains=None):
        c = ev.constraints(X, U) if ev.nc else np.zeros((ev.N, 0))
        viol = float(max(0.0, np.max(c))) if c.size else 0.0
        if status != "failed" and viol > self.options.violation_tol and status != "converged":
            if self.options.fail_on_violation:
                status, msg = "failed", f"constraints violated by {viol:.3g} at exit"
            else:
                msg = f"constraints violated by {viol:.3g} at exit"
        J = float(ev.cost(X, U))
        return OcpResult(status=status, X=X, U=U, s=s, y=y, mu=float(mu), cost=J, max_violation=viol,
                         iterations=int(it), kkt_error=float(kkt), solve_time_s=time.perf_counter() - t_start,
                         message=msg, K=None if gains is None else gains[1])
