"""Interior-point differential dynamic programming (IP-DDP) for MPC.

Reference: A. Pavlov, I. Shames, C. Manzie, "Interior Point Differential Dynamic Programming",
IEEE TCST 2021 (arXiv 2004.12710), and its MATLAB reference code ``xapavlov/ipddp``
(``backwardpass.m``, ``forwardpass.m``). The paper's text was not available to us here, so the
equations below carry our own labels (E1-E7) instead of the paper's numbers; each names the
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
constraints, so an initial guess that crosses an obstacle is admissible.

Forward pass (E6): ``u = u + a k + K dx`` with ``dx = x̂ ⊖ x`` on the state manifold, and likewise
``s``, ``y``; fraction-to-boundary ``s, y >= (1 - tau) s_old, y_old`` with ``tau = max(0.99, 1 - mu)``;
step sizes ``a = 2^-i``, i = 0..10. Acceptance uses a filter on (barrier cost
``phi = J - mu sum log y``, primal infeasibility ``theta = sum |c + y|`` over slack rows); when all
constraints are feasible-type, phi must decrease.

Optimality error (the convergence and barrier-update test) ``max(|Qu|, |r|, |c + y|)`` over all
stages and rows, computed from the linearisation alone, *before* the backward pass
(``ipddp_kernels.kkt_residual``)::

    (E7) lam_N = VxN,  Qu_k = lu_k + B_k^T lam_{k+1} + cu_k^T s_k,
         lam_k = Q̂x_k + K_k^T Q̂u_k  (Q̂x, Q̂u of E2 with lam_{k+1} for Vx')

with K the gains of the previous backward pass (the first iteration: the warm start's
``WarmStart.K``, or K = 0 without them). This is the backward pass's own error (E5 gives
Vx = Q̂x + K^T Q̂u when rho = 0), which was the test before, with the previous gains instead of
the pass's own, so that a converged solve no longer pays a full backward pass only to confirm it
(and every barrier update another). Where r̂ = 0 (the duals on the central path, c + y = 0), Qu is
the gradient of the Lagrangian ``J + sum_k s_k^T c_k`` with respect to the feedforward d of the
inputs u_k = U_k + d_k + K_k dx_k (K = 0: its gradient in U, the open-loop adjoint); it vanishes
exactly when that gradient does, for any K. The feedback parametrisation matters at a finite
tolerance: with K = 0 the error of a shifted MPC warm start is often 100x larger (strong feedback
gains of the attitude loop), and the warm-started B4 loop needed 50 % more iterations.
Barrier update: when this error ``<= 0.2 mu``, ``mu <- max(tol / 10, min(0.2 mu, mu^1.2))`` (the
filter is reset *and seeded with the current iterate*: an empty filter admits spurious steps,
cddp-cpp PR 174), the error is re-evaluated with the new mu (E7 costs a few percent of a backward
pass) and the rule repeats on the same linearisation; then one backward pass runs with the final mu.

Cheap optimality test. A model may provide the optional ``OcpModel.optimality(X, U, s, y, mu, K)``:
E7 of the iterate without its linearisation (the quadrotor's computes the products A_k^T v,
B_k^T v by reverse-mode differentiation of the RK4 step, ``core.model.quadrotor._step_vjp_into``:
about 30 us at N = 20 without obstacles, 35-40 us with, against 85-95 us for ``derivatives`` +
``kkt_residual``). The solver calls it instead of ``derivatives`` +
``kkt_residual`` for the check right after a full step (alpha = 1) from an iterate whose error was
at most ``_CHEAP_TEST_KKT`` (100) x tol, the case in which the check usually passes (B4 / B4-obs
of ``benchmarks/phases.py``, a cold solve and 200 warm steps: 91 % / 75 % of those checks passed,
against 81 % / 49 % of the checks after every accepted step; after a shortened step none did). When it passes (after
the barrier updates, evaluated the same way) the solve stops without linearising; when it fails,
``derivatives`` and E7 run as before, from the barrier parameter reached. The decisions are those
of the full test up to round-off (the two agree to about 1e-15 relative, ``tests/test_ipddp.py``),
so the iterates are unchanged; not with ``final_gains`` (the converged solve then linearises for
its backward pass anyway) or ``reference``.

Regularisation: ``Q̂uu + rho I`` (additive, so it does not vanish when ``Quu`` is singular,
unlike the reference MATLAB code's scaling); rho grows by 10x on a failed Cholesky or a failed
line search and shrinks by 10x after a success; at ``rho_max`` the solve stops with status
``failed`` and the current (best) iterate instead of looping forever.

Structure. The solver depends only on ``core.solver.ocp_model.OcpModel`` (no type dispatch). One
iteration of ``IpddpSolver.solve`` is: ``model.derivatives`` -> ``_kkt_error`` (E7; stop if
converged; or first the cheap ``model.optimality``, below) -> ``_barrier_updates`` (repeated while
the error allows, stop if converged) ->
``_backward_regularised`` (E1-E5 with the rho loop) -> ``_line_search`` (E6 with
fraction-to-boundary and ``_filter_accepts``) -> ``_accept`` or ``_reject``. An
optional ``callback(IterationInfo)`` is called once per iteration (``verbose`` prints it).

Stopping (all documented, each tested):

* ``converged``: ``max(kkt_error, mu) <= tol``, with ``kkt_error`` the optimality error E7 of the
  returned iterate (a converged solve runs no backward pass at it unless ``final_gains``);
* ``iteration_cap``: ``max_iter`` iterations done;
* ``time_cap``: ``time_budget_s`` wall time spent (checked between iterations);
* ``failed``: regularisation cap reached, non-finite rollout, initial cost, barrier parameter,
  optimality error or step (an overflowing cost would otherwise keep mu infinite and loop), or the result still violates the
  constraints by more than ``violation_tol`` at the end (the least-violating iterate is
  returned).
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field

import numpy as np

from typing import Callable, NamedTuple

from . import ipddp_kernels as kern
from .ipddp_reference import backward_pass_reference, kkt_residual_reference
from .ocp import OcpResult
from .ocp_model import Gains, OcpModel, forward_reference

STATUSES = ("converged", "iteration_cap", "time_cap", "failed")
_NO_ROWS = np.empty((0, 0))  # start_duals without a warm start's slacks / duals
_CHEAP_TEST_KKT = 100.0  # the cheap optimality test follows full steps from kkt <= this x tol (docstring)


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
    reference: bool = False  # readable numpy backward and forward passes through the Protocol (slow)
    verbose: bool = False  # print one line per iteration (``print_iteration`` as the callback)
    central_start: bool = True  # cold start: box duals s = mu / y (else s0 everywhere, as the reference code)
    # converged solves also run the backward pass at the returned iterate, so that OcpResult.K are
    # the gains at the plan (the MPC's feedback warm start); else K are the last iteration's gains
    final_gains: bool = False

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

    ``K``: the gains of the parametrisation in which the first iteration measures optimality (E7);
    None: the open-loop one (a warm start from a converged solve then usually costs an iteration).
    The MPC also keeps here (so that it lives in the Drake Context) the last *valid* plan, which
    its closed-loop fallback tracks (``core.control.fallback``), and whether the previous tick already
    started from a violated constraint (``core.solver.ocp.start_relaxation``).
    """

    U: np.ndarray  # (N, nu)
    s: np.ndarray | None = None  # (N, nc)
    y: np.ndarray | None = None  # (N, nc) (only the slack rows are used)
    mu: float | None = None
    plan_X: np.ndarray | None = None  # (N+1, nx) last valid plan's states at its knots
    plan_t0: float = float("nan")  # s, time of the plan's first knot
    recovery: np.ndarray | None = None  # (n_obstacles, 4) anchored relaxation profile (core.solver.ocp), or None
    recovery_t0: float = float("nan")  # s, time at which ``recovery`` was anchored
    K: np.ndarray | None = None  # (N, nu, ndx) previous plan's feedback gains (E3), shifted: the first optimality test's (E7)

    def __deepcopy__(self, memo):
        # Drake deep-copies abstract state on every clone / update; the generic dataclass path is
        # slow. A shallow copy of the same class (subclasses keep their fields) with the iterate
        # arrays copied; the plan and recovery arrays are never mutated, so they are shared.
        new = copy.copy(self)
        new.U = self.U.copy()
        new.s = None if self.s is None else self.s.copy()
        new.y = None if self.y is None else self.y.copy()
        return new



class IterationInfo(NamedTuple):
    """What the iteration callback receives, once per iteration (after the line search)."""

    iteration: int
    cost: float  # J of the iterate the line search started from
    mu: float
    kkt: float  # optimality error max(|Qu|, |r|, |c + y|) (E7, at the iterate the step started from)
    err: tuple  # (|Qu|, |r|, |c + y|)
    alpha: float  # accepted step size (0 when rejected)
    rho: float  # regularisation used by the backward pass
    accepted: bool


def print_iteration(info: IterationInfo) -> None:
    """The ``verbose`` callback: one line per iteration."""
    e = info.err
    print(f"it {info.iteration:3d} J {info.cost:.8f} mu {info.mu:.2e} kkt {info.kkt:.2e} (Qu {e[0]:.1e} r {e[1]:.1e} "
          f"p {e[2]:.1e}) alpha {info.alpha:.4f} rho {info.rho:.1e}")


@dataclass
class _Iterate:
    """The primal-dual iterate and the globalisation state of one solve.

    X (N+1, nx), U (N, nu), s / y / c (N, nc), J cost, mu barrier, rho regularisation,
    filt list of (phi, theta), best = (max c, X, U, s, y) of the least-violating accepted iterate,
    c_max = max c (0 without constraints); nc, nb: the model's ``nc`` and ``n_box``, read once per
    solve (a model may compute them as properties, as ``core.solver.ocp.QuadrotorOcp`` does).
    """

    X: np.ndarray
    U: np.ndarray
    s: np.ndarray
    y: np.ndarray
    c: np.ndarray
    J: float
    mu: float
    rho: float
    filt: list = field(default_factory=list)
    best: tuple = ()
    dual_reset: bool = False
    c_max: float = 0.0
    nc: int = 0
    nb: int = 0


class IpddpSolver:
    """IP-DDP solver. Stateless between calls: everything a warm start needs is in ``WarmStart``
    (the solver keeps only scratch arrays that no result refers to, ``_backward``).

    ``callback(IterationInfo)``: called once per iteration (default: ``print_iteration`` when
    ``options.verbose``, else nothing)."""

    def __init__(self, options: IpddpOptions | None = None, callback: Callable | None = None):
        self.options = options or IpddpOptions()
        self.callback = callback if callback is not None else (print_iteration if self.options.verbose else None)
        self._ws = {}  # (N, nu, nc, ndx) -> the backward pass's scratch outputs (``_backward``)

    # ------------------------------------------------------------------ named steps
    def _backward(self, derivs, s, y, mu, rho):
        """One backward pass (E1-E5) at regularisation rho.

        Args: derivs ``Derivatives`` along the iterate; s, y (N, nc); mu, rho floats.
        Returns: (ok, gains ``Gains`` or None, dV (2,) expected decrease terms, err (3,)
        = max |Qu|, max |r|, max |c + y|); ok False when Q̂uu + rho I is not positive definite.
        """
        A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu = derivs
        if self.options.reference:
            return backward_pass_reference(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu, s, y, mu, rho)
        N, ndx, nu = B.shape
        nc = c.shape[1]
        # Of the outputs only K outlives the solve (the result's gains, ``OcpResult.K``): it is new
        # at every pass. k, ks, Ks, ky, Ky, dV and err are read only by this iteration's line
        # search and step test, so they live in the solver's scratch arrays for these sizes,
        # overwritten by the next pass (a successful pass writes every entry: dV first, the gains
        # stage by stage, err at its end; after a failed one, ok False, the solver reads none of
        # them). Saves 6 allocations per iteration, about 2 us.
        key = (N, nu, nc, ndx)
        w = self._ws.get(key)
        if w is None:
            w = self._ws[key] = (np.empty((N, nu)), np.empty((N, nc)), np.empty((N, nc, ndx)), np.empty((N, nc)),
                           np.empty((N, nc, ndx)), np.empty(2), np.empty(3))
        k, ks, Ks, ky, Ky, dV, err = w
        K = np.empty((N, nu, ndx))
        ok = kern.backward_pass(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu, s, y, float(mu), float(rho),
                                k, K, ks, Ks, ky, Ky, dV, err)
        return ok, Gains(k, K, ks, Ks, ky, Ky), dV, err

    def _kkt_error(self, derivs, s, y, mu, K):
        """Optimality error (E7) of the iterate from its linearisation ``derivs``, with the gains K
        (N, nu, ndx) of the previous backward pass (None: K = 0). Returns (kkt, err): err (3,) =
        (max |Qu|, max |s y - mu|, max |c + y|), kkt = max(err) (NaN if a term is not finite)
        (``ipddp_kernels.kkt_residual``; numpy ``kkt_residual_reference`` when ``options.reference``)."""
        A, B, lx, lu, _, _, _, VxN, _, c, cx, cu = derivs
        if self.options.reference:
            err = kkt_residual_reference(A, B, lx, lu, VxN, c, cx, cu, s, y, mu, K)[0]
            return float(err.max()), err
        err = np.zeros(3)
        kkt = kern.kkt_residual(A, B, lx, lu, VxN, c, cx, cu, s, y, float(mu), kern.NO_GAINS if K is None else K, err)
        return kkt, err

    def _backward_regularised(self, derivs, s, y, mu, rho):
        """Backward pass, raising rho (x10, at least 1e-6) until Q̂uu + rho I is positive definite.

        Args: as ``_backward``. Returns: (ok, gains, dV (2,), err (3,), rho); ok False when rho
        passed ``rho_max``.
        """
        while True:
            ok, gains, dV, err = self._backward(derivs, s, y, mu, rho)
            if ok:
                return True, gains, dV, err, rho
            rho = max(rho * 10.0, 1e-6)
            if rho > self.options.rho_max:
                return False, gains, dV, err, rho

    def _barrier_update(self, mu: float, kkt: float, nc: int):
        """Barrier update rule: the new mu = max(tol / 10, min(0.2 mu, mu^1.2)) when the optimality
        error kkt <= 0.2 mu (and mu > tol / 10, nc > 0), else None (keep mu)."""
        tol = self.options.tol
        if nc and kkt <= 0.2 * mu and mu > tol / 10.0:
            return max(tol / 10.0, min(0.2 * mu, mu ** 1.2))
        return None

    def _barrier_updates(self, model, it: _Iterate, kkt: float, err, K, derivs):
        """The convergence test ``max(kkt, mu) <= tol`` of the error (kkt, err) and, while it fails
        and ``_barrier_update`` applies, the barrier update (filter reset and seeded with the
        iterate) and the error E7 re-evaluated at the new mu with the gains K: from ``derivs``
        (``_kkt_error``), or by ``model.optimality`` when derivs is None. Returns (kkt, err, done)."""
        tol = self.options.tol
        done = max(kkt, it.mu) <= tol
        while not done and math.isfinite(kkt):
            mu_new = self._barrier_update(it.mu, kkt, it.nc)
            if mu_new is None:
                break
            it.mu = mu_new
            it.filt = [self._merit(model, it.J, it.c, it.y, it.mu)]
            if derivs is None:
                kkt, err = model.optimality(it.X, it.U, it.s, it.y, it.mu, K)
            else:
                kkt, err = self._kkt_error(derivs, it.s, it.y, it.mu, K)
            done = max(kkt, it.mu) <= tol
        return kkt, err, done

    @staticmethod
    def _merit(model, J, c, y, mu):
        """(phi, theta): barrier cost J - mu sum log y and primal infeasibility sum |c + y| over the
        slack rows (columns n_box..nc of c, y (N, nc))."""
        if y.size == 0:
            return J, 0.0
        logsum, theta = kern.merit_terms(c, y, model.n_box)
        return J - mu * logsum, theta

    @staticmethod
    def _filter_accepts(phin: float, thetan: float, filt: list, has_slack_rows: bool) -> bool:
        """Filter acceptance of a trial (phin, thetan). With slack rows: not dominated by any filter
        entry (phi >= phi_f and theta >= theta_f). Without: phi decreases against the single entry
        (a round-off increase of 1e-12 relative is allowed at the optimum)."""
        if has_slack_rows:
            return not any(phin >= fp and thetan >= ft for fp, ft in filt)
        if phin >= filt[0][0]:
            return phin - filt[0][0] <= 1e-12 * max(1.0, abs(phin))
        return True

    def _line_search(self, model, it: _Iterate, gains: Gains):
        """Backtracking line search (E6): alpha = 1, 1/2, ... (``n_alpha`` trials), each trial the
        model's closed-loop ``forward`` rollout, then fraction-to-boundary s, y >= (1 - tau) s_old,
        y_old (tau = max(0.99, 1 - mu)), a finite cost and ``_filter_accepts``.

        Returns: (accepted, alpha, trial) with trial = (Xn, Un, sn, yn, cn, Jn, phin, thetan, cmax)
        (cmax = max cn, 0 without constraints) or None.
        """
        opt = self.options
        nc, nb = it.nc, it.nb
        forward = (lambda *a: forward_reference(model, *a)) if opt.reference else model.forward
        keep = 1.0 - max(0.99, 1.0 - it.mu)  # 1 - tau
        alpha = 1.0
        for _ in range(opt.n_alpha):
            okf, Xn, Un, sn, yn, cn = forward(it.X, it.U, it.s, it.y, gains, alpha)
            alpha *= 0.5
            if not okf:
                continue
            logsum = thetan = cmax = 0.0
            if nc:  # fraction to boundary, the merit's barrier and infeasibility terms, max cn
                okb, logsum, thetan, cmax = kern.trial_terms(it.s, it.y, sn, yn, cn, keep, nb)
                if not okb:
                    continue
            Jn = float(model.cost(Xn, Un))
            if not math.isfinite(Jn):
                continue
            phin = Jn - it.mu * logsum if nc else Jn
            if not self._filter_accepts(phin, thetan, it.filt, nc > nb):
                continue
            return True, 2.0 * alpha, (Xn, Un, sn, yn, cn, Jn, phin, thetan, cmax)
        return False, 0.0, None

    def _accept(self, model, it: _Iterate, trial) -> None:
        """Take the trial step: update the iterate, the least-violating record, the filter
        (dominated entries removed) and shrink rho by 10 (to 0 below 10 rho_min)."""
        Xn, Un, sn, yn, cn, Jn, phin, thetan, cmax = trial
        it.X, it.U, it.s, it.y, it.c, it.J = Xn, Un, sn, yn, cn, Jn
        viol = it.c_max = cmax  # max cn (``kern.trial_terms``; 0 without constraints)
        if viol < it.best[0]:
            it.best = (viol, it.X, it.U, it.s, it.y)
        if it.nc > it.nb:
            it.filt = [(fp, ft) for fp, ft in it.filt if not (fp >= phin and ft >= thetan)]
            it.filt.append((phin, thetan))
        else:
            it.filt = [(phin, thetan)]
        it.rho = it.rho / 10.0 if it.rho > self.options.rho_min * 10 else 0.0

    def _reject(self, model, it: _Iterate) -> str | None:
        """No step accepted: raise rho by 10. At ``rho_max`` reset the duals once per solve (on the
        central path s = mu / y, rho back to rho0: a slack row driven to zero inflates its dual and
        with it the Lagrangian gradient, so no step is accepted; on the 200 cold infeasible starts
        of ``tests/test_safety.py`` this turned 3 failures into 3 converged solves), and fail on
        the second time. Returns None to go on, or the failure message."""
        opt = self.options
        it.rho = max(it.rho * 10.0, 1e-6)
        if it.rho > opt.rho_max and not it.dual_reset and model.nc > model.n_box:
            it.dual_reset = True
            it.s = np.clip(it.mu / np.maximum(it.y, 1e-12), 1e-8, max(opt.s0, 1.0))
            it.rho = opt.rho0
            it.filt = [self._merit(model, it.J, it.c, it.y, it.mu)]
            return None
        if it.rho > opt.rho_max:
            return "line search failed at the regularisation cap"
        return None

    def _initial_iterate(self, model, U0, warm):
        """Primal-dual start: inputs pushed strictly inside the box, rollout, slacks y = max(-c, y0)
        (box rows y = -c), barrier mu (warm start, ``mu0`` or J / (N nc)), duals (warm start, or s0
        with box rows on the central path s = mu / y when ``central_start``).

        Args: U0 (N, nu) or None; warm ``WarmStart`` or None.
        Returns: (iterate ``_Iterate`` or None, initial violation, failure message or "").
        """
        opt = self.options
        N, nu, nc, nb = model.N, model.nu, model.nc, model.n_box
        if warm is not None:
            U0 = warm.U
        if U0 is None:
            U0 = model.initial_guess()
        U = np.array(U0, dtype=float)
        if U.shape != (N, nu):
            raise ValueError(f"initial input guess must have shape ({N}, {nu}), got {U.shape}")
        if nb:  # box rows are feasible-type: push the guess strictly inside the box
            lo, hi = model.input_bounds()
            finite = kern.into_box(U, np.asarray(lo, float), np.asarray(hi, float))
        else:
            finite = kern.all_finite(U)
        if not finite:
            raise ValueError("initial input guess must be finite")
        X = model.rollout(U)
        if not kern.all_finite(X):
            return _Iterate(X, U, np.zeros((N, nc)), np.zeros((N, nc)), None, np.nan, 0.0, 0.0), np.nan, \
                "initial rollout is not finite"
        J = float(model.cost(X, U))
        c = model.constraints(X, U)
        if warm is not None and warm.mu is not None:
            mu = float(warm.mu)
        elif opt.mu0 is not None:
            mu = opt.mu0
        else:
            mu = max(abs(J) / max(N * max(nc, 1), 1), 1e-8) if nc else 0.0
        y, s = np.empty((N, nc)), np.empty((N, nc))
        wy = warm.y if warm is not None and warm.y is not None else _NO_ROWS
        ws = warm.s if warm is not None and warm.s is not None else _NO_ROWS
        ok, c_max = kern.start_duals(c, wy, ws, nb, opt.y0, mu, opt.s0, opt.central_start, y, s)
        if not (ok and math.isfinite(J)):
            return _Iterate(X, U, np.zeros((N, nc)), np.zeros((N, nc)), c, J, 0.0, 0.0), np.nan, \
                "initial cost or constraints are not finite"
        c_max = c_max if nc else 0.0
        viol0 = max(0.0, c_max)
        # _Iterate(X, U, s, y, c, J, mu, rho0, filt, best, c_max=c_max, nc=nc, nb=nb) without the
        # dataclass __init__ (the same fields; once per solve)
        it = object.__new__(_Iterate)
        it.__dict__.update(X=X, U=U, s=s, y=y, c=c, J=J, mu=mu, rho=opt.rho0, filt=[self._merit(model, J, c, y, mu)],
                           best=(c_max, X, U, s, y), dual_reset=False, c_max=c_max, nc=nc, nb=nb)
        return it, viol0, ""

    # ------------------------------------------------------------------ solve
    def solve(self, ocp: OcpModel, U0=None, warm: WarmStart | None = None) -> OcpResult:
        """Solve ``ocp`` (any ``core.solver.ocp_model.OcpModel``) from an initial input guess ``U0``
        (N, nu) or a ``WarmStart``.

        Returns an ``OcpResult``; never raises from inside the iteration for numerical trouble
        (status ``failed`` instead). Bad arguments raise ``ValueError``.
        """
        t_start = time.perf_counter()
        opt = self.options
        model = ocp
        it, viol0, msg0 = self._initial_iterate(model, U0, warm)
        if msg0:
            return self._result("failed", model, it.X, it.U, it.s, it.y, 0.0, 0, np.inf, t_start, msg0)
        status, msg = "iteration_cap", ""
        n_iter = 0
        kkt = np.inf
        gains = None
        K = getattr(warm, "K", None)  # gains of the optimality test (E7): the warm start's, then the last backward pass's
        if K is not None and K.shape != (model.N, model.nu, model.ndx):
            K = None
        # the model's optimality error without the linearisation (optional ``OcpModel.optimality``),
        # tried first right after an accepted step (module docstring, "Cheap optimality test")
        optimality = None if (opt.reference or opt.final_gains) else getattr(model, "optimality", None)
        cheap = False
        while n_iter < opt.max_iter:
            if opt.time_budget_s is not None and time.perf_counter() - t_start > opt.time_budget_s:
                status = "time_cap"
                break
            n_iter += 1
            done = False
            if cheap:
                kkt, err = optimality(it.X, it.U, it.s, it.y, it.mu, K)
                kkt, err, done = self._barrier_updates(model, it, kkt, err, K, None)
            if not done:
                derivs = model.derivatives(it.X, it.U)
                # optimality error from the linearisation (E7); barrier updates on the same derivatives
                kkt, err = self._kkt_error(derivs, it.s, it.y, it.mu, K)
                kkt, err, done = self._barrier_updates(model, it, kkt, err, K, derivs)
            # non-finite barrier or residual: stop (an infinite cost makes mu = |J| / (N nc) infinite,
            # and mu = min(0.2 mu, mu^1.2) would never decrease)
            if not (math.isfinite(it.mu) and math.isfinite(kkt)):
                status, msg = "failed", "non-finite barrier, residual or step"
                break
            if not done or opt.final_gains:  # backward pass (E1-E5) with the final mu
                ok, gains_try, dV, _, it.rho = self._backward_regularised(derivs, it.s, it.y, it.mu, it.rho)
                if not ok:
                    status, msg = "failed", "regularisation cap reached in the backward pass"
                    break
                gains = gains_try
                K = gains.K
                if not kern.step_finite(dV, gains.k, gains.ks, gains.ky):
                    status, msg = "failed", "non-finite barrier, residual or step"
                    break
            if done:
                status = "converged"
                n_iter -= 1  # this iteration only verified optimality
                break
            J_before, rho_used = it.J, it.rho
            accepted, alpha, trial = self._line_search(model, it, gains)
            if self.callback is not None:
                self.callback(IterationInfo(n_iter, float(J_before), float(it.mu), kkt, tuple(float(e) for e in err),
                                            alpha, rho_used, accepted))
            # the next check tries the cheap test only after a full step from an iterate already near
            # the tolerance (module docstring, "Cheap optimality test")
            cheap = optimality is not None and accepted and alpha == 1.0 and kkt <= _CHEAP_TEST_KKT * opt.tol
            if accepted:
                self._accept(model, it, trial)
            else:
                fail = self._reject(model, it)
                if fail:
                    status, msg = "failed", fail
                    break
        c_now, J_now, c_max = it.c, it.J, it.c_max  # of the iterate, already evaluated
        if status == "failed" and it.best[0] < c_max:
            _, it.X, it.U, it.s, it.y = it.best  # report the least-violating iterate seen
            c_now = J_now = c_max = None
        if K is not None and (gains is None or K is not gains.K):
            K = K.copy()  # the warm start's gains (no backward pass ran): the result owns its arrays
        res = self._result(status, model, it.X, it.U, it.s, it.y, it.mu, n_iter, kkt, t_start, msg, K, c_now, J_now,
                           c_max)
        res.initial_violation = viol0
        return res

    def _result(self, status, model, X, U, s, y, mu, n_iter, kkt, t_start, msg, K=None, c=None, J=None, c_max=None):
        """The ``OcpResult`` of (X, U, s, y); c (N, nc), J and c_max: the constraints, cost and
        max c of (X, U) when the caller has them (the iterate's), else evaluated here."""
        if c is None:
            c = model.constraints(X, U) if model.nc else np.zeros((model.N, 0))
        if c_max is None:
            c_max = float(np.max(c)) if c.size else 0.0
        viol = max(0.0, c_max)
        if status != "failed" and viol > self.options.violation_tol and status != "converged":
            if self.options.fail_on_violation:
                status, msg = "failed", f"constraints violated by {viol:.3g} at exit"
            else:
                msg = f"constraints violated by {viol:.3g} at exit"
        J = float(model.cost(X, U) if J is None else J)
        return OcpResult(status=status, X=X, U=U, s=s, y=y, mu=float(mu), cost=J, max_violation=viol,
                         iterations=int(n_iter), kkt_error=float(kkt), solve_time_s=time.perf_counter() - t_start,
                         message=msg, K=K)
