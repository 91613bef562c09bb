"""A Drake ``MultibodyPlant`` (from URDF / SDF) as a ``core.model.generic_model.ContinuousModel``.

Two kinds of robot:

* **Euclidean** (every joint 1-DoF revolute / prismatic; x = (q, v), q_dot = v), eq. 8:
  M(q) v_dot + C(q, v) v + g(q) = B u + d - b v (v_dot by elimination, M is SPD), with ``B`` (nv, nu) from the actuated joints
  (or given), ``b`` the joints' damping and ``d`` (nv,) a generalized force (the NDOB's d of
  eq. 13-18). M(q) and C v + g are taken from the plant *symbolically* once (``ToSymbolic``,
  ``CalcMassMatrix``, ``CalcBiasTerm - CalcGravityGeneralizedForces``: Drake's tau_g sits on the
  right) and printed as a numba function, v_dot = M^-1 (...) by Gaussian elimination written out
  on scalar locals (``_factor_lines``; arrays and ``_solve_spd`` above ``UNROLL_MAX_NV`` velocities).
* **Free body** (the plant is a single floating rigid body, quaternion base): Newton-Euler in the
  body frame with the plant's mass, inertia and gravity, x = (p_W, q_WB, v_B, w_B) as
  ``core.model.quadrotor``; inputs act through a constant body wrench matrix (6, nu) (rows force xyz,
  torque xyz, e.g. ``QuadrotorParams.allocation``), the disturbance is a world wrench at the CoM.

A floating base carrying joints is not supported (nor multi-DoF joints): ``check_fixed_base`` names
the robot in a one-line error (exit 2 from the command line). Supporting it needs the floating
joint's q_dot = N(q) v in f, a Lie-group NDOB (``core.estimation.ndob_generic`` is Euclidean) and
tangent-space metrics.

Derivatives: exact, in real arithmetic, one evaluation per RK4 stage. Euclidean robots: Drake's
symbolic derivatives of M(q) and C v + g printed as a second numba function
(``euclidean_jacobian_source``); the free body: its Jacobians written out (``_FREE_BODY_JAC``).
Both are checked against the complex step through f (``core.model.generic_model.cs_jacobian``,
``ContinuousModel.complex_step_jacobians``). The alternatives measured in ``benchmarks/robots.py``
are that complex step, Drake's ``AutoDiffXd`` plant and central finite differences of Drake float
evaluations. Integrator: RK4 (``core.model.generic_model``), as the quadrotor model, so that a
quadrotor described by a URDF reproduces ``core.model.quadrotor``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

from ..core.model.generic_model import ContinuousModel, cached_kernels

# names the generated Euclidean f uses (``euclidean_source``, Drake's printing of Expressions)
_EUCLIDEAN_PRELUDE = ("from numpy import sin, cos, sqrt, exp\n"
                      "from dampc_drake.models.mbp_model import _pow as pow, _factor_spd, _solve_factored, _solve_spd\n")


def load_plant(path, time_step: float = 0.0, scene_graph: bool = False):
    """Finalized ``MultibodyPlant`` parsed from a URDF / SDF file (ValueError naming a missing or
    unreadable file). ``scene_graph`` True: (plant, scene_graph, builder) for a Diagram."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
    from pydrake.systems.framework import DiagramBuilder

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"robot.model: file {str(path)!r} does not exist")
    if scene_graph:
        builder = DiagramBuilder()
        plant, sg = AddMultibodyPlantSceneGraph(builder, time_step)
    else:
        plant, sg, builder = MultibodyPlant(time_step), None, None
    try:
        Parser(plant).AddModels(str(path))
    except Exception as exc:  # noqa: BLE001 - Drake's parser raises RuntimeError with a long text
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"robot.model: cannot parse {path.name}: {first[:160]}") from None
    plant.Finalize()
    return (plant, sg, builder) if scene_graph else plant


def velocity_index(plant, joint_name: str, what: str = "robot.actuated_joints") -> int:
    """Velocity index of a 1-DoF joint (ValueError naming an unknown or multi-DoF joint)."""
    names = [plant.get_joint(i).name() for i in plant.GetJointIndices()]
    if not plant.HasJointNamed(joint_name):
        raise ValueError(f"{what}: unknown joint {joint_name!r} (joints: {', '.join(names)})")
    j = plant.GetJointByName(joint_name)
    if j.num_velocities() != 1:
        raise ValueError(f"{what}: joint {joint_name!r} has {j.num_velocities()} DoF, need 1")
    return int(j.velocity_start())


def check_fixed_base(plant, robot: str, path) -> None:
    """ValueError (one line naming the robot and its file) unless every joint of the plant is a 1-DoF
    revolute / prismatic joint on a base fixed to the world (nq == nv: the Euclidean model of this
    module and the NDOB of ``core.estimation.ndob_generic``). A floating base with or without joints
    (Drake adds a quaternion floating joint to a body not joined to the world) and multi-DoF joints
    (ball, planar, ...) are not supported by the generic robot path; the quadrotor's single free body
    is the built-in ``quadrotor``."""
    where = f"robot.model: robot {robot!r} ({Path(str(path)).name})"
    floating = [plant.get_body(b).name() for b in plant.GetFloatingBaseBodies()]
    if floating:
        n1 = sum(1 for i in plant.GetJointIndices() if plant.get_joint(i).num_velocities() == 1)
        raise ValueError(f"{where} has a floating base (body {floating[0]!r}, 6 DoF) with {n1} joint(s): "
                         "not supported; the generic robot path needs a base welded to the world and 1-DoF "
                         "revolute / prismatic joints")
    for i in plant.GetJointIndices():
        j = plant.get_joint(i)
        if j.num_velocities() > 1 or j.num_positions() != j.num_velocities():
            raise ValueError(f"{where}: joint {j.name()!r} is a {j.type_name()} joint ({j.num_positions()} "
                             f"positions, {j.num_velocities()} velocities): not supported; the generic robot path "
                             "needs 1-DoF revolute / prismatic joints")


def actuation_matrix(plant, actuated_joints=None, matrix=None) -> np.ndarray:
    """B (nv, nu): unit columns at the actuated joints' velocities, or ``matrix`` checked for size."""
    nv = plant.num_velocities()
    if matrix is not None:
        B = np.asarray(matrix, float)
        if B.ndim != 2 or B.shape[0] != nv or B.shape[1] < 1:
            raise ValueError(f"robot.actuation_matrix: must be {nv} rows (one per velocity) of nu >= 1 "
                             f"columns (got shape {B.shape})")
        return B
    if not actuated_joints:
        raise ValueError("robot.actuated_joints: give at least one joint (or an actuation_matrix)")
    B = np.zeros((nv, len(actuated_joints)))
    for k, name in enumerate(actuated_joints):
        B[velocity_index(plant, name), k] = 1.0
    return B


def joint_damping(plant) -> np.ndarray:
    """(nv,) viscous damping of the 1-DoF joints (Drake applies -b v)."""
    b = np.zeros(plant.num_velocities())
    for i in plant.GetJointIndices():
        j = plant.get_joint(i)
        if j.num_velocities() == 1:
            b[j.velocity_start()] = float(np.asarray(j.default_damping_vector())[0])
    return b


def _printed(expr, nq: int = 0) -> str:
    """Drake's text of an Expression, with sin(q_i) / cos(q_i) replaced by names computed once."""
    text = str(expr)
    for i in range(nq):
        text = text.replace(f"sin(q{i})", f"s_q{i}").replace(f"cos(q{i})", f"c_q{i}")
    return text


def _symbolic_terms(plant):
    """(q, v, M (nv, nv), bias (nv,)) of the plant as Drake Expressions; bias = C(q, v) v - tau_g(q)."""
    import pydrake.symbolic as sym

    nq, nv = plant.num_positions(), plant.num_velocities()
    if nq != nv:
        raise ValueError(f"robot: a Euclidean model needs nq == nv (got nq={nq}, nv={nv}); a floating base "
                         "must be a single free body")
    ps = plant.ToSymbolic()
    ctx = ps.CreateDefaultContext()
    q = [sym.Variable(f"q{i}") for i in range(nq)]
    v = [sym.Variable(f"v{i}") for i in range(nv)]
    ps.SetPositions(ctx, np.array(q, dtype=object))
    ps.SetVelocities(ctx, np.array(v, dtype=object))
    M = ps.CalcMassMatrix(ctx)
    with np.errstate(invalid="ignore"):  # object arrays of Expressions
        bias = ps.CalcBiasTerm(ctx) - ps.CalcGravityGeneralizedForces(ctx)
    return q, v, M, bias


#: up to this many velocities the generated code eliminates M with scalar locals (no arrays, no
#: allocation but the result); above, with arrays and ``_factor_spd`` / ``_solve_factored``
#: (same operations in the same order: the two give bit-identical results)
UNROLL_MAX_NV = 6


def _mass_and_forces(nq, nv, M, bias, B, damp) -> list:
    """Source lines computing q_i, v_i, sin / cos of q_i and the scalars M{i}_{j} of M and h{i} of
    h = B u + d - bias - b v."""
    lines = [f"    q{i} = x[{i}]" for i in range(nq)] + [f"    v{i} = x[{nq + i}]" for i in range(nv)]
    lines += [f"    s_q{i} = np.sin(q{i})\n    c_q{i} = np.cos(q{i})" for i in range(nq)]
    for i in range(nv):
        for j in range(nv):
            lines.append(f"    M{i}_{j} = {_printed(M[i, j], nq)}")
    for i in range(nv):
        act = " + ".join(f"{B[i, j]!r} * u[{j}]" for j in range(B.shape[1]) if B[i, j] != 0.0) or "0.0"
        lines.append(f"    h{i} = {act} + d[{i}] - ({_printed(bias[i], nq)}) - {damp[i]!r} * v{i}")
    return lines


def _factor_lines(n) -> list:
    """Forward elimination of the scalars M{i}_{j} (the loop of ``_factor_spd``, unrolled):
    multipliers r{i}_{k}, upper triangle left in M{i}_{j} (j >= i)."""
    lines = []
    for k in range(n):
        for i in range(k + 1, n):
            lines.append(f"    r{i}_{k} = M{i}_{k} / M{k}_{k}")
            lines += [f"    M{i}_{j} = M{i}_{j} - r{i}_{k} * M{k}_{j}" for j in range(k + 1, n)]
    return lines


def _substitute_lines(n, col) -> list:
    """Solve for one right-hand side held in the scalars ``col[i]`` (overwritten with the solution),
    after ``_factor_lines``: the substitutions of ``_solve_factored``, unrolled."""
    lines = []
    for k in range(n):
        lines += [f"    {col[i]} = {col[i]} - r{i}_{k} * {col[k]}" for i in range(k + 1, n)]
    for i in range(n - 1, -1, -1):
        rest = "".join(f" - M{i}_{j} * {col[j]}" for j in range(i + 1, n))
        lines.append(f"    {col[i]} = ({col[i]}{rest}) / M{i}_{i}")
    return lines


def _as_arrays(nv) -> list:
    """Lines packing the scalars M{i}_{j}, h{i} into arrays M, h (complex-step safe)."""
    lines = ["    z = 0.0 * x[0]", f"    M = np.zeros(({nv}, {nv})) + z", f"    h = np.zeros({nv}) + z"]
    lines += [f"    M[{i}, {j}] = M{i}_{j}" for i in range(nv) for j in range(nv)]
    return lines + [f"    h[{i}] = h{i}" for i in range(nv)]


def euclidean_source(plant, B: np.ndarray, name: str = "f", terms=None, unroll: bool | None = None) -> str:
    """Python source of f(x, u, d) for a Euclidean plant (module docstring). ``terms``: the result
    of ``_symbolic_terms`` (computed when None); ``unroll``: scalar elimination (default: nv <=
    ``UNROLL_MAX_NV``)."""
    q, v, M, bias = _symbolic_terms(plant) if terms is None else terms
    nq, nv = len(q), len(v)
    unroll = nv <= UNROLL_MAX_NV if unroll is None else unroll
    lines = [f"def {name}(x, u, d):"] + _mass_and_forces(nq, nv, M, bias, B, joint_damping(plant))
    if unroll:
        lines += _factor_lines(nv) + [f"    a{i} = h{i}" for i in range(nv)]
        lines += _substitute_lines(nv, [f"a{i}" for i in range(nv)])
        acc = [f"a{i}" for i in range(nv)]
    else:
        lines += _as_arrays(nv) + ["    a = _solve_spd(M, h)"]
        acc = [f"a[{i}]" for i in range(nv)]
    lines.append("    out = np.empty_like(x)")
    lines += [f"    out[{i}] = v{i}" for i in range(nv)] + [f"    out[{nv + i}] = {acc[i]}" for i in range(nv)]
    lines.append("    return out")
    return "\n".join(lines) + "\n"


def euclidean_jacobian_source(plant, B: np.ndarray, name: str = "fjac", terms=None,
                              unroll: bool | None = None) -> str:
    """Python source of fjac(x, u, d, want_d) -> (x_dot, Fx, Fu, Fd) for a Euclidean plant, in real
    arithmetic from Drake's symbolic derivatives (``Expression.Differentiate``) of M(q) and
    C(q, v) v - tau_g(q): with a = M^-1 h (eq. 8; x_dot bit-identical to ``euclidean_source``),
    da/dq_k = M^-1 (dh/dq_k - dM/dq_k a), da/dv_k = M^-1 dh/dv_k, da/du = M^-1 B, da/dd = M^-1,
    every column by the same elimination of M. One evaluation per RK4 stage instead of the
    1 + nx + nu (+ nd) complex evaluations of ``core.model.generic_model.cs_jacobian``; the two
    agree to round-off (``tests/test_robot_models.py``). ``terms``, ``unroll``: as
    ``euclidean_source``."""
    q, v, M, bias = _symbolic_terms(plant) if terms is None else terms
    nq, nv = len(q), len(v)
    nu = B.shape[1]
    unroll = nv <= UNROLL_MAX_NV if unroll is None else unroll
    damp = joint_damping(plant)
    ncol = nq + nv + nu + nv
    lines = [f"def {name}(x, u, d, want_d=True):"] + _mass_and_forces(nq, nv, M, bias, B, damp)
    # the right-hand sides before M is factored (dM/dq needs a, solved first)
    rhs = [["0.0"] * ncol for _ in range(nv)]
    a_name = (lambda j: f"a{j}") if unroll else (lambda j: f"a[{j}]")  # noqa: E731
    for i in range(nv):
        for k in range(nq):
            terms_ = []
            dh = -bias[i].Differentiate(q[k])
            if not dh.EqualTo(0.0):
                terms_.append(f"({_printed(dh, nq)})")
            for j in range(nv):
                dm = M[i, j].Differentiate(q[k])
                if not dm.EqualTo(0.0):
                    terms_.append(f"- ({_printed(dm, nq)}) * {a_name(j)}")
            if terms_:
                rhs[i][k] = " ".join(terms_)
        for k in range(nv):
            dh = -bias[i].Differentiate(v[k])
            expr = "" if dh.EqualTo(0.0) else f"({_printed(dh, nq)})"
            if i == k and damp[i] != 0.0:
                expr += f" - {damp[i]!r}"
            if expr:
                rhs[i][nq + k] = expr
        for j in range(nu):
            rhs[i][nq + nv + j] = repr(float(B[i, j]))
        rhs[i][nq + nv + nu + i] = "1.0"
    nx = nq + nv
    if unroll:
        lines += _factor_lines(nv) + [f"    a{i} = h{i}" for i in range(nv)]
        lines += _substitute_lines(nv, [f"a{i}" for i in range(nv)])
        for c in range(ncol):
            lines += [f"    g{i}_{c} = {rhs[i][c]}" for i in range(nv)]
            lines += _substitute_lines(nv, [f"g{i}_{c}" for i in range(nv)])
        g = lambda i, c: f"g{i}_{c}"  # noqa: E731
        acc = [f"a{i}" for i in range(nv)]
    else:
        lines += _as_arrays(nv) + ["    U, L = _factor_spd(M)",  # one elimination for a and for G
                                   f"    a = _solve_factored(U, L, h.reshape(({nv}, 1)))[:, 0]",
                                   f"    R = np.empty(({nv}, {ncol}))"]
        lines += [f"    R[{i}, {c}] = {rhs[i][c]}" for i in range(nv) for c in range(ncol)]
        lines.append("    G = _solve_factored(U, L, R)")
        g = lambda i, c: f"G[{i}, {c}]"  # noqa: E731
        acc = [f"a[{i}]" for i in range(nv)]
    lines += [f"    xd = np.empty({nx})", f"    Fx = np.zeros(({nx}, {nx}))", f"    Fu = np.empty(({nx}, {nu}))",
              f"    Fd = np.zeros(({nx}, {nv}))"]
    for i in range(nv):
        lines += [f"    xd[{i}] = v{i}", f"    xd[{nq + i}] = {acc[i]}", f"    Fx[{i}, {nq + i}] = 1.0"]
        lines += [f"    Fx[{nq + i}, {c}] = {g(i, c)}" for c in range(nx)]
        lines += [f"    Fu[{i}, {j}] = 0.0\n    Fu[{nq + i}, {j}] = {g(i, nx + j)}" for j in range(nu)]
    lines.append("    if want_d:")
    lines += [f"        Fd[{nq + i}, {j}] = {g(i, nx + nu + j)}" for i in range(nv) for j in range(nv)]
    lines.append("    return xd, Fx, Fu, Fd")
    return "\n".join(lines) + "\n"


@njit(cache=True)
def _pow(a, b):
    if b == 2:
        return a * a
    return a ** b


@njit(cache=True)
def _factor_spd(M):
    """Gaussian elimination of M without pivoting (M symmetric positive definite; analytic, so the
    complex step goes through it; no LAPACK call for these small systems): (U, L), U the eliminated
    upper triangle, L[i, k] the multiple of row k subtracted from row i (i > k)."""
    n = M.shape[0]
    U = M.copy()
    L = np.zeros_like(M)
    for k in range(n):
        for i in range(k + 1, n):
            r = U[i, k] / U[k, k]
            L[i, k] = r
            for j in range(k, n):
                U[i, j] -= r * U[k, j]
    return U, L


@njit(cache=True)
def _solve_factored(U, L, R):
    """M^-1 R (n, m) from ``_factor_spd(M)``: the row operations of the elimination applied to
    every column of R, then back substitution."""
    n, m = R.shape
    G = R.copy()
    for k in range(n):
        for i in range(k + 1, n):
            r = L[i, k]
            for c in range(m):
                G[i, c] -= r * G[k, c]
    for i in range(n - 1, -1, -1):
        for c in range(m):
            acc = G[i, c]
            for j in range(i + 1, n):
                acc -= U[i, j] * G[j, c]
            G[i, c] = acc / U[i, i]
    return G


@njit(cache=True)
def _solve_spd(M, h):
    """M^-1 h (n,) (``_factor_spd``, ``_solve_factored``)."""
    U, L = _factor_spd(M)
    return _solve_factored(U, L, h.reshape((h.shape[0], 1)))[:, 0]


_COMPILED: dict = {}


def compile_source(src: str, name: str = "f"):
    """njit function from generated source (sin, cos, sqrt, exp, pow available). One dispatcher per
    distinct source and process: the ``core.model.generic_model`` kernels that take it as an argument are
    specialised (compiled) once per dispatcher, so two models of the same robot share them."""
    key = (src, name)
    if key not in _COMPILED:
        _COMPILED[key] = _compile_source(src, name)
    return _COMPILED[key]


def _compile_source(src: str, name: str):
    ns = {"np": np, "sin": np.sin, "cos": np.cos, "sqrt": np.sqrt, "exp": np.exp, "pow": _pow, "_solve_spd": _solve_spd,
          "_factor_spd": _factor_spd, "_solve_factored": _solve_factored}
    exec(compile(src, f"<generated {name}>", "exec"), ns)  # noqa: S102 - our own generated code
    return njit(ns[name])


def euclidean_model(plant, u_lo, u_hi, actuated_joints=None, actuation=None, name: str = "robot",
                    jacobians: str = "analytic"):
    """``ContinuousModel`` of a Euclidean plant (nd = nv generalized-force disturbance). ``jacobians``:
    "analytic" (``euclidean_jacobian_source``) or "complex_step" (through f; the comparison of
    ``benchmarks/robots.py``)."""
    if jacobians not in ("analytic", "complex_step"):
        raise ValueError(f"jacobians must be 'analytic' or 'complex_step', got {jacobians!r}")
    B = actuation_matrix(plant, actuated_joints, actuation)
    terms = _symbolic_terms(plant)
    f = cached_kernels(_EUCLIDEAN_PRELUDE, euclidean_source(plant, B, terms=terms),
                       euclidean_jacobian_source(plant, B, terms=terms) if jacobians == "analytic" else None)
    nv = plant.num_velocities()
    m = ContinuousModel(f, 2 * nv, B.shape[1], nv, u_lo, u_hi, quat=-1, name=name)
    m.B, m.nq, m.nv = B, nv, nv
    return m


def free_body_parameters(plant, body_name: str | None = None):
    """(mass, inertia about the CoM (3, 3), g) of the plant's single free body."""
    if plant.num_velocities() != 6 or plant.num_positions() != 7:
        raise ValueError(f"robot: a floating-base model must be one free body (nq=7, nv=6), got nq="
                         f"{plant.num_positions()}, nv={plant.num_velocities()}")
    bodies = [plant.get_body(i) for i in plant.GetFloatingBaseBodies()]
    body = bodies[0] if body_name is None else plant.GetBodyByName(body_name)
    Mi = body.default_spatial_inertia()
    com = np.asarray(Mi.get_com())
    if np.linalg.norm(com) > 1e-12:
        raise ValueError(f"robot: free body {body.name()!r} has its CoM at {com.tolist()} m from its frame; "
                         "put the frame at the CoM")
    J = np.asarray(Mi.CalcRotationalInertia().CopyToFullMatrix3())
    g = -float(np.asarray(plant.gravity_field().gravity_vector())[2])
    return float(body.default_mass()), J, g


def free_body_function(m: float, J: np.ndarray, g: float, W: np.ndarray, body_disturbance: bool = False):
    """f(x, u, d) of a free rigid body (module docstring); d = world wrench (6,) at the CoM, or with
    ``body_disturbance`` a body-frame wrench (the generalised force held by eq. 37b, as ``d_B`` of
    ``core.model.quadrotor``). Returns the ``core.model.generic_model.cached_kernels`` module of f, the
    parameters written into it as constants (compiled once per machine)."""
    J = np.ascontiguousarray(J, float)
    W = np.ascontiguousarray(W, float)
    arr = lambda a: "np.array(" + repr(np.asarray(a, float).tolist()) + ")"  # noqa: E731 - repr round-trips
    prelude = (f"m = {float(m)!r}\ng = {float(g)!r}\nnu = {W.shape[1]}\nbody = {bool(body_disturbance)}\n"
               f"J = {arr(J)}\nJinv = {arr(np.linalg.inv(J))}\nW = {arr(W)}\n")
    return cached_kernels(prelude, _FREE_BODY_F, _FREE_BODY_JAC)


_FREE_BODY_F = '''\
def f(x, u, d):
    out = np.empty_like(x)
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    R00 = 1 - 2 * (qy * qy + qz * qz); R01 = 2 * (qx * qy - qw * qz); R02 = 2 * (qx * qz + qw * qy)
    R10 = 2 * (qx * qy + qw * qz); R11 = 1 - 2 * (qx * qx + qz * qz); R12 = 2 * (qy * qz - qw * qx)
    R20 = 2 * (qx * qz - qw * qy); R21 = 2 * (qy * qz + qw * qx); R22 = 1 - 2 * (qx * qx + qy * qy)
    vx, vy, vz = x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    out[0] = R00 * vx + R01 * vy + R02 * vz
    out[1] = R10 * vx + R11 * vy + R12 * vz
    out[2] = R20 * vx + R21 * vy + R22 * vz
    out[3] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[4] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[5] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[6] = 0.5 * (qw * wz + qx * wy - qy * wx)
    Wu = np.zeros(6) + 0.0 * u[0]
    for i in range(6):
        for j in range(nu):
            Wu[i] += W[i, j] * u[j]
    if body:  # body-frame wrench: added as is, gravity rotated into the body frame
        for i in range(6):
            Wu[i] += d[i]
        f0, f1, f2 = 0.0 * d[0], 0.0 * d[1], 0.0 * d[2] - m * g
        t0, t1, t2 = 0.0 * d[3], 0.0 * d[4], 0.0 * d[5]
    else:
        f0, f1, f2 = d[0], d[1], d[2] - m * g
        t0, t1, t2 = d[3], d[4], d[5]
    out[7] = (Wu[0] + R00 * f0 + R10 * f1 + R20 * f2) / m - (wy * vz - wz * vy)
    out[8] = (Wu[1] + R01 * f0 + R11 * f1 + R21 * f2) / m - (wz * vx - wx * vz)
    out[9] = (Wu[2] + R02 * f0 + R12 * f1 + R22 * f2) / m - (wx * vy - wy * vx)
    jw0 = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    jw1 = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    jw2 = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    tau0 = -(wy * jw2 - wz * jw1) + Wu[3] + R00 * t0 + R10 * t1 + R20 * t2
    tau1 = -(wz * jw0 - wx * jw2) + Wu[4] + R01 * t0 + R11 * t1 + R21 * t2
    tau2 = -(wx * jw1 - wy * jw0) + Wu[5] + R02 * t0 + R12 * t1 + R22 * t2
    for i in range(3):
        out[10 + i] = Jinv[i, 0] * tau0 + Jinv[i, 1] * tau1 + Jinv[i, 2] * tau2
    return out
'''


# The Jacobians of ``_FREE_BODY_F`` with respect to the raw state (p, q, v, w), u and d, written out
# (real arithmetic; the complex step through f is the check, ``tests/test_robot_models.py``):
# d(R v)/dq_j = (dR/dq_j) v, d(R^T f)/dq_j = (dR/dq_j)^T f, d(w x v)/dv = [w]x, d(w x v)/dw = -[v]x,
# d(w x Jw)/dw = [w]x J - [Jw]x, q_dot = 1/2 q (x) (0, w).
_FREE_BODY_JAC = '''\
def fjac(x, u, d, want_d=True):
    xd = f(x, u, d)
    Fx = np.zeros((13, 13)); Fu = np.zeros((13, nu)); Fd = np.zeros((13, 6))
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (qy * qy + qz * qz); R[0, 1] = 2 * (qx * qy - qw * qz); R[0, 2] = 2 * (qx * qz + qw * qy)
    R[1, 0] = 2 * (qx * qy + qw * qz); R[1, 1] = 1 - 2 * (qx * qx + qz * qz); R[1, 2] = 2 * (qy * qz - qw * qx)
    R[2, 0] = 2 * (qx * qz - qw * qy); R[2, 1] = 2 * (qy * qz + qw * qx); R[2, 2] = 1 - 2 * (qx * qx + qy * qy)
    dR = np.empty((4, 3, 3))  # dR / d(qw, qx, qy, qz)
    dR[0, 0, 0] = 0.0; dR[0, 0, 1] = -2 * qz; dR[0, 0, 2] = 2 * qy
    dR[0, 1, 0] = 2 * qz; dR[0, 1, 1] = 0.0; dR[0, 1, 2] = -2 * qx
    dR[0, 2, 0] = -2 * qy; dR[0, 2, 1] = 2 * qx; dR[0, 2, 2] = 0.0
    dR[1, 0, 0] = 0.0; dR[1, 0, 1] = 2 * qy; dR[1, 0, 2] = 2 * qz
    dR[1, 1, 0] = 2 * qy; dR[1, 1, 1] = -4 * qx; dR[1, 1, 2] = -2 * qw
    dR[1, 2, 0] = 2 * qz; dR[1, 2, 1] = 2 * qw; dR[1, 2, 2] = -4 * qx
    dR[2, 0, 0] = -4 * qy; dR[2, 0, 1] = 2 * qx; dR[2, 0, 2] = 2 * qw
    dR[2, 1, 0] = 2 * qx; dR[2, 1, 1] = 0.0; dR[2, 1, 2] = 2 * qz
    dR[2, 2, 0] = -2 * qw; dR[2, 2, 1] = 2 * qz; dR[2, 2, 2] = -4 * qy
    dR[3, 0, 0] = -4 * qz; dR[3, 0, 1] = -2 * qw; dR[3, 0, 2] = 2 * qx
    dR[3, 1, 0] = 2 * qw; dR[3, 1, 1] = -4 * qz; dR[3, 1, 2] = 2 * qy
    dR[3, 2, 0] = 2 * qx; dR[3, 2, 1] = 2 * qy; dR[3, 2, 2] = 0.0
    v = (x[7], x[8], x[9])
    w = (x[10], x[11], x[12])
    if body:  # world gravity only, no world wrench
        fw = (0.0, 0.0, -m * g)
        tw = (0.0, 0.0, 0.0)
    else:
        fw = (d[0], d[1], d[2] - m * g)
        tw = (d[3], d[4], d[5])
    # position rows: R v
    for i in range(3):
        for j in range(4):
            acc = 0.0
            for k in range(3):
                acc += dR[j, i, k] * v[k]
            Fx[i, 3 + j] = acc
        for k in range(3):
            Fx[i, 7 + k] = R[i, k]
    # quaternion rows: 1/2 q (x) (0, w)
    wx, wy, wz = w
    Fx[3, 4] = -0.5 * wx; Fx[3, 5] = -0.5 * wy; Fx[3, 6] = -0.5 * wz
    Fx[4, 3] = 0.5 * wx; Fx[4, 5] = 0.5 * wz; Fx[4, 6] = -0.5 * wy
    Fx[5, 3] = 0.5 * wy; Fx[5, 4] = -0.5 * wz; Fx[5, 6] = 0.5 * wx
    Fx[6, 3] = 0.5 * wz; Fx[6, 4] = 0.5 * wy; Fx[6, 5] = -0.5 * wx
    Fx[3, 10] = -0.5 * qx; Fx[3, 11] = -0.5 * qy; Fx[3, 12] = -0.5 * qz
    Fx[4, 10] = 0.5 * qw; Fx[4, 11] = -0.5 * qz; Fx[4, 12] = 0.5 * qy
    Fx[5, 10] = 0.5 * qz; Fx[5, 11] = 0.5 * qw; Fx[5, 12] = -0.5 * qx
    Fx[6, 10] = -0.5 * qy; Fx[6, 11] = 0.5 * qx; Fx[6, 12] = 0.5 * qw
    # velocity rows: (W_f u + R^T f_W) / m - w x v (body: + d_f / m)
    vx, vy, vz = v
    Fx[7, 8] = wz; Fx[7, 9] = -wy; Fx[8, 7] = -wz; Fx[8, 9] = wx; Fx[9, 7] = wy; Fx[9, 8] = -wx
    Fx[7, 11] = -vz; Fx[7, 12] = vy; Fx[8, 10] = vz; Fx[8, 12] = -vx; Fx[9, 10] = -vy; Fx[9, 11] = vx
    Jw = np.empty(3)
    for i in range(3):
        Jw[i] = J[i, 0] * wx + J[i, 1] * wy + J[i, 2] * wz
    # d tau / dw = [Jw]x - [w]x J
    Tw = np.empty((3, 3))
    Sw = ((0.0, -wz, wy), (wz, 0.0, -wx), (-wy, wx, 0.0))
    Sj = ((0.0, -Jw[2], Jw[1]), (Jw[2], 0.0, -Jw[0]), (-Jw[1], Jw[0], 0.0))
    for i in range(3):
        for j in range(3):
            acc = Sj[i][j]
            for k in range(3):
                acc -= Sw[i][k] * J[k, j]
            Tw[i, j] = acc
    for i in range(3):
        for j in range(4):
            af = 0.0
            for k in range(3):
                af += dR[j, k, i] * fw[k]
            Fx[7 + i, 3 + j] = af / m
        for j in range(nu):
            Fu[7 + i, j] = W[i, j] / m
    # angular rows: Jinv (-(w x Jw) + W_t u + R^T t_W) (body: + d_t)
    for j in range(4):
        at = np.empty(3)
        for i in range(3):
            acc = 0.0
            for k in range(3):
                acc += dR[j, k, i] * tw[k]
            at[i] = acc
        for i in range(3):
            Fx[10 + i, 3 + j] = Jinv[i, 0] * at[0] + Jinv[i, 1] * at[1] + Jinv[i, 2] * at[2]
    for i in range(3):
        for j in range(3):
            Fx[10 + i, 10 + j] = Jinv[i, 0] * Tw[0, j] + Jinv[i, 1] * Tw[1, j] + Jinv[i, 2] * Tw[2, j]
        for j in range(nu):
            Fu[10 + i, j] = Jinv[i, 0] * W[3, j] + Jinv[i, 1] * W[4, j] + Jinv[i, 2] * W[5, j]
    if want_d:
        for i in range(3):
            for j in range(3):
                if body:
                    Fd[7 + i, j] = (1.0 if i == j else 0.0) / m
                    Fd[10 + i, 3 + j] = Jinv[i, j]
                else:
                    Fd[7 + i, j] = R[j, i] / m
                    Fd[10 + i, 3 + j] = Jinv[i, 0] * R[j, 0] + Jinv[i, 1] * R[j, 1] + Jinv[i, 2] * R[j, 2]
    return xd, Fx, Fu, Fd
'''


def free_body_model(plant, wrench_matrix, u_lo, u_hi, body_name: str | None = None, name: str = "robot",
                    body_disturbance: bool = False):
    """``ContinuousModel`` of a single free body (quaternion state, nd = 6: world wrench, or a
    body-frame wrench with ``body_disturbance``)."""
    W = np.asarray(wrench_matrix, float)
    if W.ndim != 2 or W.shape[0] != 6 or W.shape[1] < 1:
        raise ValueError(f"robot.wrench_matrix: must be 6 rows (force xyz, torque xyz) of nu >= 1 columns "
                         f"(got shape {W.shape})")
    m, J, g = free_body_parameters(plant, body_name)
    model = ContinuousModel(free_body_function(m, J, g, W, body_disturbance), 13, W.shape[1], 6, u_lo, u_hi, quat=3, name=name)
    model.mass, model.J, model.gravity, model.W = m, J, g, W
    model.body_disturbance = bool(body_disturbance)
    return model


def ndob_dynamics(plant, B: np.ndarray):
    """The ``dynamics`` of ``core.estimation.ndob_generic.EulerLagrangeNdob`` consistent with
    ``euclidean_model``: Drake's M(q) and C v + g (``systems.mbp_dynamics``) plus the joints'
    damping b v (``CalcBiasTerm`` leaves it out; without it the observer reads -b v as a
    disturbance: measured on the acrobot, 0.36 instead of 0.40 N m) and the robot's B."""
    from ..systems.mbp_dynamics import MultibodyDynamics

    class _Damped(MultibodyDynamics):
        def bias(self, q, v):
            return super().bias(q, v) + self.damping * np.asarray(v, float)

    dyn = _Damped(plant)
    dyn.damping = joint_damping(plant)
    dyn.B = np.asarray(B, float)
    return dyn
