"""Compiled evaluation of ``core.solver.ocp.QuadrotorOcp`` (the solver's fast path): numba kernels of
``core.model.quadrotor`` (RK4 step, exact tangent Jacobians) and ``core.solver.ipddp_kernels`` (cost,
constraints, fused forward pass). ``QuadrotorOcp`` builds one ``QuadrotorKernels`` on first use and
delegates the ``core.solver.ocp_model.OcpModel`` methods to it; the problem data are read at that moment
(a ``QuadrotorOcp`` is not to be changed once it has been evaluated).

The packed read-only data that depend only on immutable inputs (``model_arrays`` of the frozen
``QuadrotorParams``, the packed weights of the frozen ``QuadrotorCostWeights``, the packed
obstacle tuple) are computed once per distinct value (``packed_constants``) instead of once per
problem: the MPC builds one problem per tick with the same parameters. The kernels never write
to them. A problem of a ``core.solver.ocp.QuadrotorOcpFactory`` (the MPC's) gets its kernels from
the factory's prototype (``QuadrotorKernels.for_problem``: the packed data shared, the previous
tick's scratch buffers fresh).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

from . import ipddp_kernels as kern
from .ocp_model import Derivatives
from ..model.quadrotor import linearize as _linearize_kernel
from ..model.quadrotor import model_arrays
from ..model.quadrotor import rollout as _rollout_kernel
from ..model.quadrotor import step as _step_kernel
from ..model.quadrotor import step_jac as _step_jac_kernel
from ..model.lie import quat_conj, quat_log, quat_mul, so3_left_jacobian_inv


#: A, B for ``quad_constraints`` without Jacobians (not read then); read-only by convention
_NO_JACOBIANS = np.empty((0, 0, 0))


@lru_cache(maxsize=64)
def _params_arrays(params):
    return model_arrays(params)


@lru_cache(maxsize=64)
def _weights_packed(weights):
    return weights.packed()


@lru_cache(maxsize=256)
def _obstacles_packed(obstacles: tuple):
    from .ocp import obstacle_array

    return obstacle_array(obstacles)


def packed_constants(params, weights, obstacles: tuple):
    """(model_arrays(params), weights.packed(), obstacle_array(obstacles)), each computed once per
    distinct (hashable, frozen) value and shared; read-only by convention (the kernels only read
    them)."""
    return _params_arrays(params), _weights_packed(weights), _obstacles_packed(tuple(obstacles))


# ---------------------------------------------------------------- attitude reference (q_ref)
# With ``QuadrotorOcp.q_ref`` the running attitude term is att^T Watt att, att = Log(q_ref_k^-1 q_k):
# the base kernels run with Watt = 0 and these add the term. Gradient and Gauss-Newton Hessian in the
# tangent direction dtheta of q Exp(dtheta): att(dtheta) = att + Jr^-1(att) dtheta, Jr^-1(phi) =
# Jl^-1(phi)^T, so g = 2 dt Jr^-T Watt att (exact) and H = 2 dt Jr^-T Watt Jr^-1.
@njit(cache=True, no_cfunc_wrapper=True)
def attitude_ref_cost(X, q_ref, watt, dt):
    J = 0.0
    for k in range(X.shape[0] - 1):
        att = quat_log(quat_mul(quat_conj(q_ref[k]), X[k, 3:7]))
        for i in range(3):
            J += dt * watt[i] * att[i] ** 2
    return J


@njit(cache=True, no_cfunc_wrapper=True)
def _attitude_ref_grad_knot(q_ref_k, q_k, watt, dt, lx_k):
    """Knot k's attitude-reference gradient added to lx_k (12,); returns Jr^-1(att) (3x3)."""
    att = quat_log(quat_mul(quat_conj(q_ref_k), q_k))
    Jri = so3_left_jacobian_inv(att).T  # Jr^-1(att)
    for a in range(3):
        g = 0.0
        for i in range(3):
            g += Jri[i, a] * watt[i] * att[i]
        lx_k[3 + a] += 2.0 * dt * g
    return Jri


@njit(cache=True, no_cfunc_wrapper=True)
def attitude_ref_derivs(X, q_ref, watt, dt, lx, lxx):
    for k in range(X.shape[0] - 1):
        Jri = _attitude_ref_grad_knot(q_ref[k], X[k, 3:7], watt, dt, lx[k])
        for a in range(3):
            for b in range(3):
                h = 0.0
                for i in range(3):
                    h += Jri[i, a] * watt[i] * Jri[i, b]
                lxx[k, 3 + a, 3 + b] += 2.0 * dt * h


@njit(cache=True, no_cfunc_wrapper=True)
def attitude_ref_grad(X, q_ref, watt, dt, lx):
    """The gradient part of ``attitude_ref_derivs`` alone (added to lx)."""
    for k in range(X.shape[0] - 1):
        _attitude_ref_grad_knot(q_ref[k], X[k, 3:7], watt, dt, lx[k])


class QuadrotorKernels:
    """Packed data and scratch buffers of one ``QuadrotorOcp`` (shapes: ``core.solver.ocp_model``)."""

    def __init__(self, ocp, obstacles_packed: np.ndarray | None = None):
        self.ocp = ocp
        self.N, self.nc, self.n_box = ocp.N, ocp.nc, ocp.n_box
        self.arr, self.W, obs = packed_constants(ocp.params, ocp.weights, ocp.obstacles)
        self.q_ref = getattr(ocp, "q_ref", None)
        if self.q_ref is not None:  # the attitude term is added by attitude_ref_* (above)
            self.watt = np.ascontiguousarray(self.W[3, :3])
            self.W = self.W.copy()
            self.W[3] = 0.0
        self.obs = obs if obstacles_packed is None else obstacles_packed
        self.relax = np.ascontiguousarray(ocp.relax)
        self.chord = int(ocp.chord_code)
        self.dB = np.asarray(ocp.d_B, float)
        P = ocp.params
        self.umin, self.umax = float(P.u_min), float(P.u_max)
        self.buf = self._buffers(self.N, self.nc)

    @staticmethod
    def _buffers(N, nc):
        empty = np.empty
        return dict(
            lx=empty((N, 12)), lu=empty((N, 4)), lxx=empty((N, 12, 12)), luu=empty((N, 4, 4)),
            lux=empty((N, 4, 12)), VxN=empty(12), VxxN=empty((12, 12)),
            c=empty((N, nc)), cx=empty((N, nc, 12)), cu=empty((N, nc, 4)),
            gx=empty((N, 12)), gu=empty((N, 4)), gN=empty(12))  # optimality's own (derivatives' stay valid)

    def for_problem(self, ocp) -> "QuadrotorKernels":
        """The kernels of ``ocp``, a problem of the same ``core.solver.ocp.QuadrotorOcpFactory`` as
        this one's (same N, vehicle, weights, obstacles and between-knots method): the packed
        read-only data shared with this object, the problem's own arrays (``relax``, ``d_B``,
        ``q_ref``) and fresh scratch buffers, so equal to ``QuadrotorKernels(ocp)`` without packing
        or looking up the constants again (the MPC builds one problem per tick).

        Every problem gets its own scratch buffers (``buf``): two problems alive at once never
        share them (``tests/test_ocp_factory.py``). Handing the previous tick's buffers on would save
        the 3.3 us of their allocation (N = 20) but would rest on reference counts, so it is not done."""
        k = object.__new__(QuadrotorKernels)
        d = k.__dict__
        d.update(self.__dict__)
        d["ocp"] = ocp
        d["relax"] = np.ascontiguousarray(ocp.relax)
        d["dB"] = np.asarray(ocp.d_B, float)
        q_ref = ocp.q_ref
        d["q_ref"] = q_ref
        if q_ref is not None and self.q_ref is None:  # the attitude term by attitude_ref_* (as __init__)
            W = self.__dict__.get("_W_qref")
            if W is None:
                W = self.W.copy()
                W[3] = 0.0
                self.__dict__["_W_qref"] = W
                self.__dict__["_watt"] = np.ascontiguousarray(self.W[3, :3])
            d["W"], d["watt"] = W, self.__dict__["_watt"]
        d.pop("_W_qref", None)
        d.pop("_watt", None)
        d.pop("_fargs", None)  # the fused drivers' arguments are the problem's own (``_fused_args``)
        d["buf"] = self._buffers(self.N, self.nc)
        return k

    def step(self, x, u):
        o = self.ocp
        return _step_kernel(np.asarray(x, float), np.asarray(u, float), o.d_W, self.dB, o.dt, *self.arr)

    def step_jacobians(self, x, u):
        o = self.ocp
        _, A, B, _ = _step_jac_kernel(np.asarray(x, float), np.asarray(u, float), o.d_W, self.dB, o.dt, *self.arr)
        return A, B

    def rollout(self, U):
        o = self.ocp
        return _rollout_kernel(o.x0, np.ascontiguousarray(U, dtype=float), o.d_W, self.dB, o.dt, *self.arr)

    def cost(self, X, U):
        o = self.ocp
        J = kern.quad_cost(X, U, o.p_ref, o.v_ref, o.u_ref, self.W, o.dt)
        if self.q_ref is not None:
            J += attitude_ref_cost(X, self.q_ref, self.watt, o.dt)
        return J

    def constraints(self, X, U):
        c = np.empty((self.N, self.nc))
        kern.quad_constraints(X, U, _NO_JACOBIANS, _NO_JACOBIANS, self.obs, self.relax, self.chord,
                              self.umin, self.umax, c, self.buf["cx"], self.buf["cu"], False)
        return c

    def derivatives(self, X, U) -> Derivatives:
        o, b = self.ocp, self.buf
        A, B = _linearize_kernel(X, U, o.d_W, self.dB, o.dt, *self.arr)
        kern.quad_cost_derivs(X, U, o.p_ref, o.v_ref, o.u_ref, self.W, o.dt, b["lx"], b["lu"], b["lxx"],
                              b["luu"], b["lux"], b["VxN"], b["VxxN"])
        if self.q_ref is not None:
            attitude_ref_derivs(X, self.q_ref, self.watt, o.dt, b["lx"], b["lxx"])
        kern.quad_constraints(X, U, A, B, self.obs, self.relax, self.chord, self.umin, self.umax,
                              b["c"], b["cx"], b["cu"], True)
        return Derivatives(A, B, b["lx"], b["lu"], b["lxx"], b["luu"], b["lux"], b["VxN"], b["VxxN"],
                           b["c"], b["cx"], b["cu"])

    def optimality(self, X, U, s, y, mu, K):
        """Optimality error (E7 of ``core.solver.ipddp``) of the iterate (X, U, s, y) at barrier mu
        with the gains K (N, 4, 12) (None: K = 0), without the Jacobians: returns (kkt, err (3,)),
        equal up to round-off to ``ipddp_kernels.kkt_residual`` on ``derivatives(X, U)`` (cost
        gradients by ``quad_cost_grad`` / ``attitude_ref_grad``, the dynamics' transposed
        products by ``ipddp_kernels.quad_kkt_residual``)."""
        o, b = self.ocp, self.buf
        kern.quad_cost_grad(X, U, o.p_ref, o.v_ref, o.u_ref, self.W, o.dt, b["gx"], b["gu"], b["gN"])
        if self.q_ref is not None:
            attitude_ref_grad(X, self.q_ref, self.watt, o.dt, b["gx"])
        err = np.zeros(3)
        kkt = kern.quad_kkt_residual(X, U, b["gx"], b["gu"], b["gN"], self.obs, self.relax, self.chord, self.umin,
                                     self.umax, o.d_W, self.dB, o.dt, *self.arr, s, y, float(mu),
                                     kern.NO_GAINS if K is None else K, err)
        return kkt, err

    # ---------------- the fused drivers (``IpddpSolver.solve``'s common path; ``OcpModel`` optional method
    # ``fused_steps`` of ``core.solver.ocp_model``)
    def _fused_args(self):
        """(cost, constraint, dynamics) argument tuples of the fused drivers, built once per problem:
        the same objects the methods above pass (problems without ``q_ref`` only, ``fused``)."""
        a = self.__dict__.get("_fargs")
        if a is None:
            o = self.ocp
            cost = (o.p_ref, o.v_ref, o.u_ref, self.W, o.dt)
            con = (self.obs, self.relax, self.chord, self.umin, self.umax)
            dyn = (o.d_W, self.dB) + tuple(self.arr)
            lo, hi = o.input_bounds()
            a = self.__dict__["_fargs"] = (cost, con, dyn, o.x0, lo, hi)
        return a

    def fused(self):
        """This object if its fused drivers apply (no attitude reference ``q_ref``), else None (the
        solver's Python path). The attitude terms are left out of the drivers on purpose: compiling
        ``attitude_ref_*`` inside a driver compiles ``core.model.lie`` helpers with argument types
        of its own, and a kernel compiled afterwards (``quad_forward``) then reuses those and
        rounds differently from the Python path (found by hashing kernel outputs after each
        driver's first compile)."""
        return self if self.q_ref is None else None

    def start(self, U, wy, ws, y0, mu, s0, central):
        """``fused_start`` on U (N, 4), a fresh array the call may clip in place. mu: the barrier
        given (warm start or ``mu0``), or NaN for J / (N nc). Returns its tuple."""
        cost, con, dyn, x0, lo, hi = self._fused_args()
        b = self.buf
        return fused_start(U, lo, hi, x0, *cost, *con, *dyn, self.n_box, b["cx"], b["cu"], _NO_JACOBIANS, wy, ws,
                           y0, mu, s0, central)

    def linearize_kkt(self, X, U, s, y, mu, K):
        """``derivatives(X, U)`` and ``kkt_residual`` on them (K None: K = 0) in one call:
        returns (derivs ``Derivatives``, kkt, err (3,)), equal to the two separately."""
        cost, con, dyn, _, _, _ = self._fused_args()
        b = self.buf
        err = np.zeros(3)
        A, B, kkt = fused_linearize_kkt(X, U, *cost, *con, *dyn, b["lx"], b["lu"], b["lxx"], b["luu"], b["lux"],
                                        b["VxN"], b["VxxN"], b["c"], b["cx"], b["cu"], s, y, float(mu),
                                        kern.NO_GAINS if K is None else K, err)
        return Derivatives(A, B, b["lx"], b["lu"], b["lxx"], b["luu"], b["lux"], b["VxN"], b["VxxN"],
                           b["c"], b["cx"], b["cu"]), kkt, err

    def optimality_fused(self, X, U, s, y, mu, K):
        """``optimality`` in one compiled call (same results)."""
        cost, con, dyn, _, _, _ = self._fused_args()
        b = self.buf
        return fused_optimality(X, U, *cost, b["gx"], b["gu"], b["gN"], *con, *dyn, s, y, float(mu),
                                kern.NO_GAINS if K is None else K)

    def backward_full_step(self, derivs, X, U, s, y, mu, rho, keep):
        """``fused_step``: backward pass at rho, then the full step's trial. Returns its tuple."""
        cost, con, dyn, x0, _, _ = self._fused_args()
        return fused_step(*derivs, s, y, float(mu), float(rho), x0, X, U, keep, self.n_box, *cost, *con, *dyn)

    def forward(self, X, U, s, y, gains, alpha):
        o = self.ocp
        k, K, ks, Ks, ky, Ky = gains
        # (np.empty of the shapes: C-ordered float64 like the kernels' outputs, and about half the
        # cost of np.empty_like per array)
        Xn = np.empty(X.shape); Un = np.empty(U.shape); sn = np.empty(s.shape); yn = np.empty(y.shape)
        cn = np.empty(s.shape)
        ok = kern.quad_forward(o.x0, X, U, s, y, k, K, ks, Ks, ky, Ky, alpha, self.n_box, self.obs,
                               self.relax, self.chord, self.umin, self.umax, o.d_W, self.dB, o.dt, *self.arr,
                               Xn, Un, sn, yn, cn)
        return ok, Xn, Un, sn, yn, cn


# ---------------------------------------------------------------- fused drivers (the solver's common path)
# Each driver calls the existing kernels above (and of ``ipddp_kernels``) in the order and with the
# arguments the Python path of ``core.solver.ipddp.IpddpSolver`` uses, in one compiled call instead of
# four to six (every numba dispatch from Python costs about 0.1-0.3 us per argument; the quadrotor's
# kernels take 20-33). Plain drivers (no fastmath): the kernels keep their own flags, and the
# arithmetic done here (the barrier guess of ``_initial_iterate``) is the Python expression's, in IEEE
# double, so the results are bit-identical to the Python path (``tests/test_fused_steps.py``).
# Every kernel must be called here with the argument TYPES of the Python path: a constant argument
# (``True``) would be typed ``Literal[bool]`` and a global array read-only, which compiles another
# specialisation of the kernel (its branches folded, other rounding under its fastmath flags) that
# the Python calls then reuse as well, changing the Python path's bits too. Hence ``with_jac`` is a
# run-time boolean and the empty Jacobians an argument.
@njit(cache=True, no_cfunc_wrapper=True)
def fused_start(U, lo, hi, x0, p_ref, v_ref, u_ref, W, dt, obs, relax, chord, umin, umax,
                dW, dB, m, g, Jm, Jinv, Bal, n_box, cx, cu, no_jac, wy, ws, y0, mu_in, s0, central):
    """The initial iterate of ``IpddpSolver._initial_iterate`` for the quadrotor: U (N, 4, a fresh
    copy) pushed into the box (``into_box``), ``rollout``, ``all_finite``, ``cost``,
    ``constraints``, the barrier (mu_in, or J / (N nc) floored at 1e-8 when mu_in is NaN),
    ``start_duals`` and ``merit_terms``. Returns (code, X, J, c, y, s, mu, cmax, logsum, theta):
    code 0 ok, 1 non-finite rollout or cost / constraints (the caller redoes the Python path),
    3 non-finite U."""
    N = U.shape[0]
    nc = cx.shape[1]
    c = np.empty((N, nc))
    y = np.empty((N, nc))
    s = np.empty((N, nc))
    if n_box:
        finite = kern.into_box(U, lo, hi)
    else:
        finite = kern.all_finite(U)
    if not finite:
        return 3, U, 0.0, c, y, s, 0.0, 0.0, 0.0, 0.0
    X = _rollout_kernel(x0, U, dW, dB, dt, m, g, Jm, Jinv, Bal)
    if not kern.all_finite(X):
        return 1, X, 0.0, c, y, s, 0.0, 0.0, 0.0, 0.0
    J = kern.quad_cost(X, U, p_ref, v_ref, u_ref, W, dt)
    kern.quad_constraints(X, U, no_jac, no_jac, obs, relax, chord, umin, umax, c, cx, cu, n_box < 0)  # False, not a literal
    if not np.isnan(mu_in):
        mu = mu_in
    elif nc:
        mu = max(abs(J) / max(N * max(nc, 1), 1), 1e-8)
    else:
        mu = 0.0
    ok, cmax = kern.start_duals(c, wy, ws, n_box, y0, mu, s0, central, y, s)
    if not (ok and np.isfinite(J)):
        return 1, X, J, c, y, s, mu, 0.0, 0.0, 0.0
    logsum = theta = 0.0
    if nc:
        logsum, theta = kern.merit_terms(c, y, n_box)
    return 0, X, J, c, y, s, mu, cmax, logsum, theta


@njit(cache=True, no_cfunc_wrapper=True)
def fused_linearize_kkt(X, U, p_ref, v_ref, u_ref, W, dt, obs, relax, chord, umin, umax,
                        dW, dB, m, g, Jm, Jinv, Bal, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu, s, y, mu, K, err):
    """``QuadrotorKernels.derivatives`` followed by ``kkt_residual`` (E7) on them (the start of an
    iteration of ``IpddpSolver.solve``). Returns (A, B, kkt); the other derivatives are written into
    the buffers passed, err (3,) as ``kkt_residual``."""
    A, B = _linearize_kernel(X, U, dW, dB, dt, m, g, Jm, Jinv, Bal)
    kern.quad_cost_derivs(X, U, p_ref, v_ref, u_ref, W, dt, lx, lu, lxx, luu, lux, VxN, VxxN)
    kern.quad_constraints(X, U, A, B, obs, relax, chord, umin, umax, c, cx, cu, chord >= -(1 << 62))  # True, not a literal
    kkt = kern.kkt_residual(A, B, lx, lu, VxN, c, cx, cu, s, y, mu, K, err)
    return A, B, kkt


@njit(cache=True, no_cfunc_wrapper=True)
def fused_optimality(X, U, p_ref, v_ref, u_ref, W, dt, gx, gu, gN, obs, relax, chord, umin, umax,
                     dW, dB, m, g, Jm, Jinv, Bal, s, y, mu, K):
    """``QuadrotorKernels.optimality`` in one call: returns (kkt, err (3,))."""
    kern.quad_cost_grad(X, U, p_ref, v_ref, u_ref, W, dt, gx, gu, gN)
    err = np.zeros(3)
    kkt = kern.quad_kkt_residual(X, U, gx, gu, gN, obs, relax, chord, umin, umax, dW, dB, dt, m, g, Jm, Jinv, Bal,
                                 s, y, mu, K, err)
    return kkt, err


@njit(cache=True, no_cfunc_wrapper=True)
def fused_step(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu, s, y, mu, rho, x0, X, U, keep, n_box,
               p_ref, v_ref, u_ref, W, dt, obs, relax, chord, umin, umax, dW, dB, m, g, Jm, Jinv, Bal):
    """One backward pass (E1-E5) at rho (``IpddpSolver._backward``), ``step_finite``, and the first
    trial of the line search (E6, alpha = 1: ``quad_forward``, ``trial_terms``, ``cost``).

    Returns (code, (k, K, ks, Ks, ky, Ky), dV, (Xn, Un, sn, yn, cn), Jn, logsum, theta, cmax):
    code 0 Cholesky failed at rho, 1 non-finite step, 2 trial computed (the filter is the caller's),
    3 the full step is not admissible (non-finite rollout, fraction to boundary or cost)."""
    N, ndx, nu = B.shape
    nc = c.shape[1]
    k = np.empty((N, nu)); K = np.empty((N, nu, ndx))
    ks = np.empty((N, nc)); Ks = np.empty((N, nc, ndx))
    ky = np.empty((N, nc)); Ky = np.empty((N, nc, ndx))
    dV = np.zeros(2); err = np.zeros(3)
    Xn = np.empty(X.shape); Un = np.empty(U.shape); sn = np.empty(s.shape); yn = np.empty(y.shape)
    cn = np.empty(s.shape)
    gains = (k, K, ks, Ks, ky, Ky)
    trial = (Xn, Un, sn, yn, cn)
    ok = kern.backward_pass(A, B, lx, lu, lxx, luu, lux, VxN, VxxN, c, cx, cu, s, y, mu, rho,
                            k, K, ks, Ks, ky, Ky, dV, err)
    if not ok:
        return 0, gains, dV, trial, 0.0, 0.0, 0.0, 0.0
    if not kern.step_finite(dV, k, ks, ky):
        return 1, gains, dV, trial, 0.0, 0.0, 0.0, 0.0
    okf = kern.quad_forward(x0, X, U, s, y, k, K, ks, Ks, ky, Ky, 1.0, n_box, obs, relax, chord, umin, umax,
                            dW, dB, dt, m, g, Jm, Jinv, Bal, Xn, Un, sn, yn, cn)
    if not okf:
        return 3, gains, dV, trial, 0.0, 0.0, 0.0, 0.0
    logsum = theta = cmax = 0.0
    if nc:
        okb, logsum, theta, cmax = kern.trial_terms(s, y, sn, yn, cn, keep, n_box)
        if not okb:
            return 3, gains, dV, trial, 0.0, 0.0, 0.0, 0.0
    Jn = kern.quad_cost(Xn, Un, p_ref, v_ref, u_ref, W, dt)
    if not np.isfinite(Jn):
        return 3, gains, dV, trial, 0.0, 0.0, 0.0, 0.0
    return 2, gains, dV, trial, Jn, logsum, theta, cmax
