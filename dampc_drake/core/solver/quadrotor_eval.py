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
the factory's prototype (``QuadrotorKernels.for_problem``: the packed data shared, fresh scratch
buffers, or those of the problem the MPC released at the end of its last tick,
``QuadrotorKernels.recycle``).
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
@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def attitude_ref_cost(X, q_ref, watt, dt):
    J = 0.0
    for k in range(X.shape[0] - 1):
        att = quat_log(quat_mul(quat_conj(q_ref[k]), X[k, 3:7]))
        for i in range(3):
            J += dt * watt[i] * (att[i] * att[i])
    return J


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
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


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def attitude_ref_derivs(X, q_ref, watt, dt, lx, lxx):
    for k in range(X.shape[0] - 1):
        Jri = _attitude_ref_grad_knot(q_ref[k], X[k, 3:7], watt, dt, lx[k])
        for a in range(3):
            for b in range(3):
                h = 0.0
                for i in range(3):
                    h += Jri[i, a] * watt[i] * Jri[i, b]
                lxx[k, 3 + a, 3 + b] += 2.0 * dt * h


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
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
        share them (``tests/test_ocp_factory.py``). The one exception is explicit: the kernels of a
        problem whose owner released them with ``QuadrotorOcp.release(recycle=True)`` (``recycle``)
        are reused, buffers and all, by the next problem (the MPC does so at the end of each tick,
        ``core.control.mpc.MpcController.step``: it saves the allocation of the 13 buffers and
        of the object, about 4 us per tick at N = 20). Nothing is handed on by reference counts."""
        free = self.__dict__.get("_free")
        if free:
            k = free.pop()
            d = k.__dict__
        else:
            k = object.__new__(QuadrotorKernels)
            d = k.__dict__
            d.update(self.__dict__)
            d.pop("_free", None)
            d["buf"] = self._buffers(self.N, self.nc)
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
        elif q_ref is None and self.q_ref is None:  # (a recycled object may carry a q_ref problem's W)
            d["W"] = self.W
        d.pop("_W_qref", None)
        d.pop("_watt", None)
        return k

    def recycle(self, kernels: "QuadrotorKernels") -> None:
        """Take back ``kernels`` (from this prototype's ``for_problem``, released by their problem's
        ``QuadrotorOcp.release(recycle=True)``): the next ``for_problem`` reuses the object and its
        scratch buffers. At most one is kept (the MPC has one problem at a time)."""
        kernels.__dict__["ocp"] = None  # (no reference to the finished problem)
        self.__dict__["_free"] = [kernels]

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
