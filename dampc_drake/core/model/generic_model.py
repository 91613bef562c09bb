"""A robot as a continuous model x_dot = f(x, u, d), discretised by RK4, with exact tangent-space
Jacobians (numba; no Drake here).

``f(x, u, d) -> x_dot`` is a numba-compiled function of arrays x (nx,), u (nu,), d (nd,) that is
*analytic* (sums, products, quotients, sin / cos, ``np.linalg.solve``; no abs, comparisons or
normalisation inside). The Jacobians of f come from a generated ``fjac`` in real arithmetic
when the model has one (``cached_kernels``; ``models.mbp_model`` generates them), else from the
complex step: f called with complex arrays, the Jacobian column j read as Im f(x + i h e_j) / h
with h = 1e-30 (no subtractive cancellation, so exact to round-off, unlike finite differences);
the complex step stays the check of the generated ones. The RK4 kernels are plain loops (no BLAS
products or slice assignments: numba compiles them several times faster, and they allocate
nothing per knot). ``d`` is the disturbance of the
model (eq. 8: a generalized force on the velocities for a Euclidean robot; a world wrench at the
CoM for a free body).

State manifold. Euclidean robots: x = (q, v), tangent = R^nx. A free rigid body uses the layout of
``core.model.quadrotor`` at ``quat`` = 3: x = (p_W, q_WB (wxyz), v_B, w_B), tangent 12-D with the
right perturbation q ⊗ Exp(dθ) (``core.model.lie``). The RK4 step integrates the raw state (quaternion
included, q_dot = 1/2 q ⊗ (0, w)) and renormalises the quaternion at the end, as
``core.model.quadrotor.step``; its Jacobians chain the four stages exactly, with the tangent maps
E(q) (in) and E⁺(q_n)(I - q_n q_nᵀ)/|q_n| (out) of ``core.model.quadrotor.tangent_maps``.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import numba
import numpy as np
from numba import njit

from .lie import quat_exp, quat_log, quat_mul, quat_conj

H_CS = 1e-30  # complex-step size


@njit(cache=True)
def cs_jacobian(f, x, u, d, want_d=True):
    """(x_dot (nx,), Fx (nx, nx), Fu (nx, nu), Fd (nx, nd)) of f by the complex step (Fd zero
    unless ``want_d``)."""
    nx, nu, nd = x.shape[0], u.shape[0], d.shape[0]
    xc = x.astype(np.complex128)
    uc = u.astype(np.complex128)
    dc = d.astype(np.complex128)
    f0 = f(xc, uc, dc)
    xd = np.empty(nx)
    for i in range(nx):
        xd[i] = f0[i].real
    Fx = np.empty((nx, nx)); Fu = np.empty((nx, nu)); Fd = np.zeros((nx, nd))
    for j in range(nx):
        xc[j] += 1j * H_CS
        fj = f(xc, uc, dc)
        xc[j] = x[j]
        for i in range(nx):
            Fx[i, j] = fj[i].imag / H_CS
    for j in range(nu):
        uc[j] += 1j * H_CS
        fj = f(xc, uc, dc)
        uc[j] = u[j]
        for i in range(nx):
            Fu[i, j] = fj[i].imag / H_CS
    for j in range(nd if want_d else 0):
        dc[j] += 1j * H_CS
        fj = f(xc, uc, dc)
        dc[j] = d[j]
        for i in range(nx):
            Fd[i, j] = fj[i].imag / H_CS
    return xd, Fx, Fu, Fd


@njit(cache=True)
def _normalise(xn, quat):
    if quat < 0:
        return
    n = np.sqrt(xn[quat] ** 2 + xn[quat + 1] ** 2 + xn[quat + 2] ** 2 + xn[quat + 3] ** 2)
    if n > 0.0 and np.isfinite(n):
        for i in range(quat, quat + 4):
            xn[i] /= n
    else:
        xn[:] = np.nan


@njit(cache=True)
def rk4_step(f, x, u, d, dt, quat):
    """One RK4 step of dt (quaternion block at index ``quat`` renormalised; -1: none)."""
    k1 = f(x, u, d)
    k2 = f(x + 0.5 * dt * k1, u, d)
    k3 = f(x + 0.5 * dt * k2, u, d)
    k4 = f(x + dt * k3, u, d)
    xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    _normalise(xn, quat)
    return xn


@njit(cache=True)
def tangent_in(x, quat, ndx):
    """E (nx, ndx): d x / d dx at x (identity; quaternion block 1/2 Q(q)[:, 1:])."""
    nx = x.shape[0]
    E = np.zeros((nx, ndx))
    if quat < 0:
        for i in range(nx):
            E[i, i] = 1.0
        return E
    for i in range(quat):
        E[i, i] = 1.0
    qw, qx, qy, qz = x[quat], x[quat + 1], x[quat + 2], x[quat + 3]
    Q = ((-qx, -qy, -qz), (qw, -qz, qy), (qz, qw, -qx), (-qy, qx, qw))
    for i in range(4):
        for j in range(3):
            E[quat + i, quat + j] = 0.5 * Q[i][j]
    for i in range(quat + 4, nx):
        E[i, i - 1] = 1.0
    return E


@njit(cache=True)
def rk4_jac_into(f, x, u, d, dt, quat, ndx, want_d, xn, out, S, acc, dk, T, xs, ks):
    """RK4 step of x into ``xn`` (nx,) and its Jacobians in tangent coordinates into ``out``
    (ndx, ndx + nu + nd) = [A, B, Bd] (module docstring); ``S, acc, dk, T`` (nx, ndx + nu + nd),
    ``xs`` (nx,), ``ks`` (4, nx) are workspaces (no allocation here but the Jacobians of f).
    Returns False (xn and out NaN) when the quaternion block is not normalisable."""
    nx, nu, nd = x.shape[0], u.shape[0], d.shape[0]
    ncol = ndx + nu + nd
    # plain loops instead of slice assignments, BLAS products and array literals throughout:
    # the same arithmetic, much less for numba to compile
    for i in range(nx):
        for j in range(ncol):
            S[i, j] = 0.0
            acc[i, j] = 0.0
    if quat < 0:
        for i in range(nx):
            S[i, i] = 1.0
    else:
        E = tangent_in(x, quat, ndx)
        for i in range(nx):
            for j in range(ndx):
                S[i, j] = E[i, j]
    for s in range(4):
        c = 0.0 if s == 0 else (dt if s == 3 else 0.5 * dt)
        w = 2.0 if (s == 1 or s == 2) else 1.0
        for i in range(nx):
            xs[i] = x[i] + c * ks[s - 1, i] if s > 0 else x[i]
            for j in range(ncol):
                T[i, j] = S[i, j] + c * dk[i, j] if s > 0 else S[i, j]
        k, Fx, Fu, Fd = cs_jacobian(f, xs, u, d, want_d)
        for i in range(nx):
            ks[s, i] = k[i]
            for j in range(ncol):
                a = 0.0
                for m in range(nx):
                    a += Fx[i, m] * T[m, j]
                dk[i, j] = a
            for j in range(nu):
                dk[i, ndx + j] += Fu[i, j]
            if want_d:
                for j in range(nd):
                    dk[i, ndx + nu + j] += Fd[i, j]
            for j in range(ncol):
                acc[i, j] += w * dk[i, j]
    h6 = dt / 6.0
    for i in range(nx):
        xn[i] = x[i] + h6 * (ks[0, i] + 2.0 * ks[1, i] + 2.0 * ks[2, i] + ks[3, i])
        for j in range(ncol):
            T[i, j] = S[i, j] + h6 * acc[i, j]
    if quat < 0:
        for i in range(nx):
            for j in range(ncol):
                out[i, j] = T[i, j]
        return True
    nq = np.sqrt(xn[quat] ** 2 + xn[quat + 1] ** 2 + xn[quat + 2] ** 2 + xn[quat + 3] ** 2)
    if not (nq > 0.0 and np.isfinite(nq)):
        for i in range(nx):
            xn[i] = np.nan
        for i in range(ndx):
            for j in range(ncol):
                out[i, j] = np.nan
        return False
    for i in range(quat, quat + 4):
        xn[i] /= nq
    q0, q1, q2, q3 = xn[quat], xn[quat + 1], xn[quat + 2], xn[quat + 3]
    qn = (q0, q1, q2, q3)
    # P = 4 E(qn)^T (I - qn qn^T) / |q| (3, 4); loops, no BLAS call (numba compiles those slowly)
    Ep = ((-q1, q0, q3, -q2), (-q2, -q3, q0, q1), (-q3, q2, -q1, q0))
    P = np.empty((3, 4))
    for i in range(3):
        for j in range(4):
            acc = 0.0
            for m in range(4):
                acc += 2.0 * Ep[i][m] * ((1.0 if m == j else 0.0) - qn[m] * qn[j])
            P[i, j] = acc / nq
    for i in range(quat):
        for j in range(ncol):
            out[i, j] = T[i, j]
    for i in range(3):
        for j in range(ncol):
            acc = 0.0
            for m in range(4):
                acc += P[i, m] * T[quat + m, j]
            out[quat + i, j] = acc
    for i in range(quat + 4, nx):
        for j in range(ncol):
            out[i - 1, j] = T[i, j]
    return True


@njit(cache=True)
def rk4_step_jac(f, x, u, d, dt, quat, ndx, want_d=True):
    """(x_next (nx,), A (ndx, ndx), B (ndx, nu), Bd (ndx, nd)): RK4 step and its exact Jacobians
    in tangent coordinates (module docstring; ``rk4_jac_into``)."""
    nx, nu, nd = x.shape[0], u.shape[0], d.shape[0]
    ncol = ndx + nu + nd
    xn = np.empty(nx)
    out = np.empty((ndx, ncol))
    rk4_jac_into(f, x, u, d, dt, quat, ndx, want_d, xn, out, np.empty((nx, ncol)), np.empty((nx, ncol)),
                 np.zeros((nx, ncol)), np.empty((nx, ncol)), np.empty(nx), np.zeros((4, nx)))
    A = np.empty((ndx, ndx)); B = np.empty((ndx, nu)); Bd = np.empty((ndx, nd))
    for i in range(ndx):
        for j in range(ndx):
            A[i, j] = out[i, j]
        for j in range(nu):
            B[i, j] = out[i, ndx + j]
        for j in range(nd):
            Bd[i, j] = out[i, ndx + nu + j]
    return xn, A, B, Bd


@njit(cache=True)
def difference(x0, x1, quat):
    """x1 ⊖ x0 (ndx,)."""
    if quat < 0:
        return x1 - x0
    nx = x0.shape[0]
    out = np.empty(nx - 1)
    for i in range(quat):
        out[i] = x1[i] - x0[i]
    out[quat:quat + 3] = quat_log(quat_mul(quat_conj(x0[quat:quat + 4]), x1[quat:quat + 4]))
    for i in range(quat + 4, nx):
        out[i - 1] = x1[i] - x0[i]
    return out


@njit(cache=True)
def integrate(x, dx, quat):
    """x ⊕ dx (nx,)."""
    if quat < 0:
        return x + dx
    nx = x.shape[0]
    out = np.empty(nx)
    for i in range(quat):
        out[i] = x[i] + dx[i]
    out[quat:quat + 4] = quat_mul(x[quat:quat + 4], quat_exp(dx[quat:quat + 3]))
    for i in range(quat + 4, nx):
        out[i] = x[i] + dx[i - 1]
    return out


@njit(cache=True)
def rollout(f, x0, U, d, dt, quat):
    """X (N+1, nx) from x0 under U (N, nu), d held."""
    N = U.shape[0]
    X = np.empty((N + 1, x0.shape[0]))
    X[0] = x0
    for k in range(N):
        X[k + 1] = rk4_step(f, X[k], U[k], d, dt, quat)
    return X


@njit(cache=True)
def jacobians(f, X, U, d, dt, quat, ndx, want_d):
    """(X_next (N, nx), A (N, ndx, ndx), B (N, ndx, nu), Bd (N, ndx, nd)): the RK4 step of every knot
    (X[k], U[k]), k < N = len(U), and its exact tangent Jacobians (``rk4_jac_into``), all in one
    call with one workspace (Bd zero unless ``want_d``). The solver's linearisation and the
    single-step Jacobians both come through here: one compiled entry point per robot."""
    N, nu = U.shape
    nx, nd = X.shape[1], d.shape[0]
    ncol = ndx + nu + nd
    Xn = np.empty((N, nx))
    A = np.empty((N, ndx, ndx)); B = np.empty((N, ndx, nu)); Bd = np.empty((N, ndx, nd))
    out = np.empty((ndx, ncol))
    S = np.empty((nx, ncol)); acc = np.empty((nx, ncol)); dk = np.zeros((nx, ncol)); T = np.empty((nx, ncol))
    xs = np.empty(nx); ks = np.zeros((4, nx))
    for k in range(N):
        rk4_jac_into(f, X[k], U[k], d, dt, quat, ndx, want_d, Xn[k], out, S, acc, dk, T, xs, ks)
        for i in range(ndx):
            for j in range(ndx):
                A[k, i, j] = out[i, j]
            for j in range(nu):
                B[k, i, j] = out[i, ndx + j]
            for j in range(nd):
                Bd[k, i, j] = out[i, ndx + nu + j]
    return Xn, A, B, Bd


@njit(cache=True)
def _gain_row(out, base, step, G, dx, alpha):
    """out = base + alpha step + G dx (rows of ``forward``; a loop: no BLAS call for small sizes)."""
    for i in range(out.shape[0]):
        acc = 0.0
        for j in range(dx.shape[0]):
            acc += G[i, j] * dx[j]
        out[i] = base[i] + alpha * step[i] + acc


@njit(cache=True)
def forward(f, x0, X, U, s, y, kk, KK, ks, Ks, ky, Ky, alpha, d, dt, quat, Xn, Un, sn, yn):
    """Closed-loop rollout of the gains (E6 of ``core.solver.ipddp``); False on a non-finite state."""
    N, nu = U.shape
    Xn[0] = x0
    dx = np.empty(KK.shape[2])
    for k in range(N):
        if quat < 0:
            for i in range(dx.shape[0]):
                dx[i] = Xn[k, i] - X[k, i]
        else:
            dx[:] = difference(X[k], Xn[k], quat)
        _gain_row(Un[k], U[k], kk[k], KK[k], dx, alpha)
        _gain_row(sn[k], s[k], ks[k], Ks[k], dx, alpha)
        _gain_row(yn[k], y[k], ky[k], Ky[k], dx, alpha)
        Xn[k + 1] = rk4_step(f, Xn[k], Un[k], d, dt, quat)
        for i in range(Xn.shape[1]):
            if not np.isfinite(Xn[k + 1, i]):
                return False
    return True


class BoundKernels:
    """The kernels above with ``f`` bound (no disk cache: compiled once per process and ``f``)."""

    def __init__(self, f):
        self.f = f

    def cs_jacobian(self, x, u, d, want_d):
        return cs_jacobian(self.f, x, u, d, want_d)

    def fjac(self, x, u, d, want_d):
        return cs_jacobian(self.f, x, u, d, want_d)

    def rk4_step(self, x, u, d, dt, quat):
        return rk4_step(self.f, x, u, d, dt, quat)

    def rk4_step_jac(self, x, u, d, dt, quat, ndx, want_d):
        return rk4_step_jac(self.f, x, u, d, dt, quat, ndx, want_d)

    def rollout(self, x0, U, d, dt, quat):
        return rollout(self.f, x0, U, d, dt, quat)

    def jacobians(self, X, U, d, dt, quat, ndx, want_d):
        return jacobians(self.f, X, U, d, dt, quat, ndx, want_d)

    def forward(self, *args):
        return forward(self.f, *args)


_KERNELS = ("cs_jacobian", "rk4_jac_into", "rk4_step", "rk4_step_jac", "rollout", "jacobians", "forward")


def _kernel_sources() -> str:
    """The kernels taking ``f`` above, as source text calling a module-level ``f`` instead (numba
    lowers a function passed as an argument to a process-specific address: not cacheable). The
    RK4 Jacobian takes the Jacobians of f from a module-level ``fjac(x, u, d, want_d)`` with the
    result of ``cs_jacobian`` (``cached_kernels``: a generated analytic one, or the complex step)."""
    import inspect
    import re

    out = []
    for name in _KERNELS:
        src = inspect.getsource(globals()[name].py_func)
        src = src.replace("cs_jacobian(f, xs, u, d, want_d)", "fjac(xs, u, d, want_d)")
        src = re.sub(r"\b(" + "|".join(_KERNELS) + r")\(f, ", r"\1(", src)
        out.append(src)
    return "\n\n" + "\n\n".join(out)


_LOADED: dict = {}


def kernel_cache_dir() -> Path:
    """Where generated robot kernels live: $DAMPC_KERNEL_CACHE, else ~/.cache/dampc_drake/kernels
    (a temporary directory if that is not writable)."""
    d = Path(os.environ.get("DAMPC_KERNEL_CACHE", Path.home() / ".cache" / "dampc_drake" / "kernels"))
    try:
        d.mkdir(parents=True, exist_ok=True)
        if os.access(d, os.W_OK):
            return d
    except OSError:
        pass
    d = Path(tempfile.gettempdir()) / "dampc_drake_kernels"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _dependency_sources() -> str:
    """The sources a generated kernel module depends on besides its own text: this module and the
    ``core/model/lie.py`` / ``params.py`` helpers its kernels call. Numba keeps a cached caller when
    only a callee's file changed (the strict-IEEE change of ``params.FASTMATH`` in performance round
    four is such a change: lie.py's helpers had carried fast-math flags before it)."""
    here = Path(__file__).parent
    return "".join((here / n).read_text() for n in ("generic_model.py", "lie.py", "params.py"))


def _kernel_module_name(body: str) -> str:
    """``dampc_robot_kernels_<hash>`` of a generated module's text, :func:`_dependency_sources` and
    the numba version (:func:`cached_kernels`)."""
    h = hashlib.sha256((body + _dependency_sources() + numba.__version__).encode()).hexdigest()[:20]
    return f"dampc_robot_kernels_{h}"


def cached_kernels(prelude: str, f_source: str, jac_source: str | None = None):
    """The kernels of this module specialised to one ``f``, as a generated module on disk whose
    functions are all ``njit(cache=True)``: numba cannot cache a kernel that takes a function as an
    argument, but it can cache the same kernels written against a module-level ``f``, so a robot's
    complex-step dynamics are compiled once per machine instead of once per process.

    ``prelude``: imports / constants for ``f_source`` (which defines ``def f(x, u, d)``, analytic,
    module docstring). ``jac_source`` (optional) defines ``def fjac(x, u, d, want_d)`` returning
    what ``cs_jacobian`` returns (x_dot, Fx, Fu, Fd) in real arithmetic (e.g. from symbolic
    derivatives, ``models.mbp_model.euclidean_jacobian_source``); without it the RK4 Jacobians use
    the complex step. The file name hashes the source, this module's own source and the numba
    version, and the sources of ``core/model/lie.py`` and ``params.py`` whose helpers they call
    (numba does not invalidate a cached caller when a callee changes). Returns the module
    (attributes ``f``, ``fjac``, ``cs_jacobian``, ``rk4_step``, ``rk4_step_jac``, ``rollout``,
    ``jacobians``, ``forward``: the kernels above without their first argument; the models and
    the OCP call only ``rollout``, ``jacobians`` and ``forward``, so that numba compiles three
    entry points per robot)."""
    body = ("import numpy as np\nfrom numba import njit\n"
            "from dampc_drake.core.model.generic_model import H_CS, _normalise, tangent_in, difference, _gain_row\n"
            + prelude + "\n\n@njit(cache=True)\n" + f_source
            + ("\n\n@njit(cache=True)\n" + jac_source if jac_source else "") + _kernel_sources()
            + ("" if jac_source else "\n\nfjac = cs_jacobian\n"))
    name = _kernel_module_name(body)
    if name in _LOADED:
        return _LOADED[name]
    path = kernel_cache_dir() / f"{name}.py"
    if not path.is_file() or path.read_text() != body:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(body)
        os.replace(tmp, path)  # atomic: concurrent processes see a whole file (same text, same hash)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except RuntimeError as exc:  # numba found no writable cache location: compile without a cache
        if "cannot cache" not in str(exc):
            raise
        mod = type(sys)(name)
        mod.__file__ = str(path)
        sys.modules[name] = mod
        exec(compile(body.replace("@njit(cache=True)", "@njit"), str(path), "exec"), mod.__dict__)  # noqa: S102
    _LOADED[name] = mod
    return mod


class ContinuousModel:
    """A robot for ``core.solver.generic_ocp.ManifoldOcp``: f (numba, module docstring) or a module of
    ``cached_kernels``, sizes nx, nu, nd, the quaternion index ``quat`` (-1: Euclidean) and the
    input box (u_lo, u_hi) (nu,). ``kern``: the kernels bound to f."""

    def __init__(self, f, nx: int, nu: int, nd: int, u_lo, u_hi, quat: int = -1, name: str = "robot"):
        if hasattr(f, "rk4_step_jac"):
            self.kern, f = f, f.f
        else:
            self.kern = BoundKernels(f)
        self.f, self.nx, self.nu, self.nd, self.quat, self.name = f, int(nx), int(nu), int(nd), int(quat), name
        self.ndx = self.nx - (1 if self.quat >= 0 else 0)
        self.u_lo = np.asarray(u_lo, float).reshape(self.nu)
        self.u_hi = np.asarray(u_hi, float).reshape(self.nu)
        if np.any(self.u_lo >= self.u_hi):
            raise ValueError(f"{name}: input bounds need u_lo < u_hi, got {self.u_lo} and {self.u_hi}")

    def continuous(self, x, u, d=None):
        d = np.zeros(self.nd) if d is None else np.asarray(d, float)
        return self.f(np.asarray(x, float), np.asarray(u, float), d)

    def continuous_jacobians(self, x, u, d=None):
        """(x_dot, Fx, Fu, Fd) in raw coordinates (the kernels' ``fjac``: analytic when generated,
        else the complex step)."""
        d = np.zeros(self.nd) if d is None else np.asarray(d, float)
        return self.kern.fjac(np.asarray(x, float), np.asarray(u, float), d, True)

    def complex_step_jacobians(self, x, u, d=None):
        """(x_dot, Fx, Fu, Fd) in raw coordinates by the complex step through f (the check of
        ``continuous_jacobians``)."""
        d = np.zeros(self.nd) if d is None else np.asarray(d, float)
        return self.kern.cs_jacobian(np.asarray(x, float), np.asarray(u, float), d, True)

    def step(self, x, u, dt, d=None):
        """One RK4 step (the kernels' ``rollout`` over one knot)."""
        d = np.zeros(self.nd) if d is None else np.asarray(d, float)
        U = np.array(u, dtype=float).reshape(1, self.nu)
        return self.kern.rollout(np.asarray(x, float), U, d, float(dt), self.quat)[1].copy()

    def step_jacobians(self, x, u, dt, d=None):
        """(x_next, A, B, Bd) in tangent coordinates (the kernels' ``jacobians`` at one knot)."""
        d = np.zeros(self.nd) if d is None else np.asarray(d, float)
        X = np.array(x, dtype=float).reshape(1, self.nx)
        U = np.array(u, dtype=float).reshape(1, self.nu)
        Xn, A, B, Bd = self.kern.jacobians(X, U, d, float(dt), self.quat, self.ndx, True)
        return Xn[0], A[0], B[0], Bd[0]

    def difference(self, x0, x1):
        return difference(np.asarray(x0, float), np.asarray(x1, float), self.quat)

    def integrate(self, x, dx):
        return integrate(np.asarray(x, float), np.asarray(dx, float), self.quat)
