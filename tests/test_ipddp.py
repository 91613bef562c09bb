"""IP-DDP solver (dampc_drake/core/solver/ipddp.py): LQR / QP optimality, compiled vs reference backward pass, quadrotor cost and
constraint derivatives, the benchmark problems B1-B4 (benchmarks/problems.py), stopping rules, bad input, warm-start shifts."""
import numpy as np
import pytest
from scipy.optimize import lsq_linear, minimize

from dampc_drake.core.solver import ipddp_kernels as kern
from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver, WarmStart
from dampc_drake.core.solver.ipddp_reference import GenericOcp, backward_pass_reference, kkt_residual_reference
from dampc_drake.core.model.lie import quat_exp, state_integrate
from dampc_drake.core.solver.ocp import (BENCHMARK_WEIGHTS, ObstacleConstraint, OcpResult, QuadrotorCostWeights,
                                  QuadrotorOcp, obstacle_array)
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.core.solver.warmstart import shift_array, shifted_warm_start

from benchmarks.problems import (MPC_DT, MPC_STEPS, MPC_SUBSTEPS, P_REF_B1, SPHERE, crossing_guess, ipopt_cost,
                                 problem, side)

P_REF_B1 = np.array(P_REF_B1)
SPHERE_B2 = SPHERE


def _b1(obstacles=(), **kw):
    """B1, or a variant of it with other obstacles / OCP fields."""
    return problem("B1").ocp(obstacles=obstacles, **kw)


def _b3():
    return problem("B3").ocp()


# ---------------------------------------------------------------- linear-quadratic problems
def _lq_problem(rng, N=15, box=None):
    nx, nu, h = 4, 2, 0.1
    A = np.array([[1, 0, h, 0], [0, 1, 0, h], [0, 0, 1, 0], [0, 0, 0, 1]], float) + 0.02 * rng.normal(size=(nx, nx))
    B = np.array([[0.5 * h * h, 0], [0, 0.5 * h * h], [h, 0], [0, h]]) + 0.02 * rng.normal(size=(nx, nu))
    M = rng.normal(size=(nx, nx))
    Q = M @ M.T / nx + 0.1 * np.eye(nx)
    M = rng.normal(size=(nu, nu))
    R = M @ M.T / nu + 0.05 * np.eye(nu)
    QN = 10.0 * Q
    x0 = np.array([2.0, -1.0, 0.5, 1.0])
    x_ref = rng.normal(0.0, 0.3, (N + 1, nx))
    u_ref = rng.normal(0.0, 0.2, (N, nu))
    kw = {} if box is None else dict(u_lo=np.full(nu, -box), u_hi=np.full(nu, box))
    ocp = GenericOcp(step=lambda x, u: A @ x + B @ u, jac=lambda x, u: (A, B), x0=x0, N=N, Q=Q, R=R, QN=QN,
                     x_ref=x_ref, u_ref=u_ref, **kw)
    return ocp, A, B


def _riccati(ocp, A, B):
    """Finite-horizon, time-varying affine LQR by the backward Riccati recursion (cost without 1/2).

    V_k(x) = 1/2 x^T S_k x + s_k^T x + const; u_k = K_k x_k + k_k.
    """
    N, Q, R, QN = ocp.N, ocp.Q, ocp.R, ocp.QN
    S = 2.0 * QN
    s = -2.0 * QN @ ocp.x_ref[N]
    Ks, ks = [None] * N, [None] * N
    for t in reversed(range(N)):
        Hxx = 2.0 * Q + A.T @ S @ A
        Huu = 2.0 * R + B.T @ S @ B
        Hux = B.T @ S @ A
        hx = -2.0 * Q @ ocp.x_ref[t] + A.T @ s
        hu = -2.0 * R @ ocp.u_ref[t] + B.T @ s
        K = -np.linalg.solve(Huu, Hux)
        k = -np.linalg.solve(Huu, hu)
        S = Hxx + Hux.T @ K
        S = 0.5 * (S + S.T)
        s = hx + Hux.T @ k
        Ks[t], ks[t] = K, k
    X = np.empty((N + 1, ocp.nx))
    U = np.empty((N, ocp.nu))
    X[0] = ocp.x0
    for t in range(N):
        U[t] = Ks[t] @ X[t] + ks[t]
        X[t + 1] = A @ X[t] + B @ U[t]
    return X, U


def _condensed(ocp, A, B):
    """X_{1..N} = Phi x0 + Gamma U (stacked); returns Phi, Gamma."""
    N, nx, nu = ocp.N, ocp.nx, ocp.nu
    Phi = np.zeros((N * nx, nx))
    Gam = np.zeros((N * nx, N * nu))
    Ak = np.eye(nx)
    for k in range(1, N + 1):
        Ak = A @ Ak
        Phi[(k - 1) * nx:k * nx] = Ak
        for j in range(k):
            Gam[(k - 1) * nx:k * nx, j * nu:(j + 1) * nu] = np.linalg.matrix_power(A, k - 1 - j) @ B
    return Phi, Gam


def _lsq_form(ocp, A, B):
    """Cost (up to a constant) = ||C U - d||^2 with U stacked (N nu)."""
    N, nx, nu = ocp.N, ocp.nx, ocp.nu
    Phi, Gam = _condensed(ocp, A, B)
    Lq = np.linalg.cholesky(ocp.Q).T
    LN = np.linalg.cholesky(ocp.QN).T
    Lr = np.linalg.cholesky(ocp.R).T
    Wx = np.zeros((N * nx, N * nx))
    for k in range(1, N + 1):
        Wx[(k - 1) * nx:k * nx, (k - 1) * nx:k * nx] = LN if k == N else Lq
    Wu = np.kron(np.eye(N), Lr)
    C = np.vstack([Wx @ Gam, Wu])
    d = np.concatenate([Wx @ (ocp.x_ref[1:].ravel() - Phi @ ocp.x0), Wu @ ocp.u_ref.ravel()])
    return C, d, Phi, Gam


def test_unconstrained_lq_equals_riccati():
    rng = np.random.default_rng(20240301)
    ocp, A, B = _lq_problem(rng)
    X_lqr, U_lqr = _riccati(ocp, A, B)
    res = IpddpSolver(IpddpOptions(tol=1e-10)).solve(ocp, U0=np.zeros((ocp.N, ocp.nu)))
    assert res.status == "converged", f"LQ problem: status {res.status} ({res.message})"
    np.testing.assert_allclose(res.U, U_lqr, rtol=0, atol=1e-8, err_msg="IP-DDP inputs vs Riccati, seed 20240301")
    np.testing.assert_allclose(res.X, X_lqr, rtol=0, atol=1e-8, err_msg="IP-DDP states vs Riccati, seed 20240301")
    assert res.iterations <= 2, f"an LQ problem should take one Newton step, took {res.iterations}"
    np.testing.assert_allclose(res.cost, ocp.total_cost(X_lqr, U_lqr), rtol=1e-12, err_msg="cost vs Riccati cost")


def test_box_constrained_lq_equals_independent_qp():
    rng = np.random.default_rng(777)
    box = 0.6
    ocp, A, B = _lq_problem(rng, box=box)
    C, d, Phi, Gam = _lsq_form(ocp, A, B)
    qp = lsq_linear(C, d, bounds=(-box, box), method="bvls", tol=1e-14, lsmr_tol=None)
    assert qp.success, qp.message
    U_qp = qp.x.reshape(ocp.N, ocp.nu)
    n_active = int(np.sum(np.abs(np.abs(U_qp) - box) < 1e-9))
    assert 3 <= n_active < U_qp.size, f"test needs some active and some inactive bounds, {n_active} active"
    X_qp = np.vstack([ocp.x0, (Phi @ ocp.x0 + Gam @ qp.x).reshape(ocp.N, ocp.nx)])

    res = IpddpSolver(IpddpOptions(tol=1e-10)).solve(ocp, U0=np.zeros((ocp.N, ocp.nu)))
    assert res.status == "converged", f"box LQ: status {res.status} ({res.message})"
    np.testing.assert_allclose(res.U, U_qp, rtol=0, atol=1e-6, err_msg=f"IP-DDP vs BVLS QP, box {box}, seed 777")
    np.testing.assert_allclose(res.X, X_qp, rtol=0, atol=1e-6, err_msg="states vs QP")
    assert np.all(res.U <= box) and np.all(res.U >= -box), "iterate left the box (feasible variant)"
    np.testing.assert_allclose(res.cost, ocp.total_cost(X_qp, U_qp), rtol=1e-8, err_msg="cost vs QP cost")


def _qp_active_set_polish(H, g, G, h, z0, tol=1e-6):
    """Exact solution of min 1/2 z^T H z + g^T z s.t. G z <= h from an approximate one: solve the
    equality-constrained KKT on the active set of z0 and check primal and dual feasibility."""
    act = np.flatnonzero(G @ z0 - h > -tol)
    n, m = H.shape[0], act.size
    KKT = np.block([[H, G[act].T], [G[act], np.zeros((m, m))]])
    sol = np.linalg.solve(KKT, np.concatenate([-g, h[act]]))
    z, lam = sol[:n], sol[n:]
    assert np.all(lam >= -1e-9), f"active-set polish: negative multipliers {lam.min()}"
    assert np.all(G @ z - h <= 1e-9), "active-set polish: infeasible"
    return z, act


def test_state_constrained_lq_equals_independent_qp():
    """Linear state constraints G x_{k+1} <= h use the infeasible variant (slacks); the zero input
    guess violates them."""
    rng = np.random.default_rng(4242)
    ocp0, A, B = _lq_problem(rng, N=12)
    G1 = np.array([[1.0, 0.0, 0.0, 0.0]])  # x_1 position <= 1.2 (x0 has 2.0: the guess violates)
    h1 = np.array([1.2])
    ocp = GenericOcp(step=ocp0.step, jac=ocp0.jac, x0=ocp0.x0, N=ocp0.N, Q=ocp0.Q, R=ocp0.R, QN=ocp0.QN,
                     x_ref=ocp0.x_ref, u_ref=ocp0.u_ref, G=G1, h=h1)
    C, d, Phi, Gam = _lsq_form(ocp, A, B)
    H = 2.0 * C.T @ C
    g = -2.0 * C.T @ d
    Gx = np.kron(np.eye(ocp.N), G1)
    Gz = Gx @ Gam
    hz = np.tile(h1, ocp.N) - Gx @ Phi @ ocp.x0
    z0 = minimize(lambda z: 0.5 * z @ H @ z + g @ z, np.zeros(H.shape[0]), jac=lambda z: H @ z + g,
                  constraints=[dict(type="ineq", fun=lambda z: hz - Gz @ z, jac=lambda z: -Gz)],
                  method="SLSQP", options=dict(ftol=1e-14, maxiter=500)).x
    z, act = _qp_active_set_polish(H, g, Gz, hz, z0)
    assert act.size >= 1, "test needs an active state constraint"
    U_qp = z.reshape(ocp.N, ocp.nu)
    U_guess = np.zeros((ocp.N, ocp.nu))
    assert ocp.max_violation(ocp.rollout(U_guess), U_guess) > 0.1, "guess should violate the state constraint"

    res = IpddpSolver(IpddpOptions(tol=1e-10)).solve(ocp, U0=U_guess)
    assert res.status == "converged", f"state-constrained LQ: status {res.status} ({res.message})"
    np.testing.assert_allclose(res.U, U_qp, rtol=0, atol=1e-6, err_msg="IP-DDP vs QP (state constraints), seed 4242")
    assert res.max_violation <= 1e-8, f"state constraint violated by {res.max_violation}"


# ---------------------------------------------------------------- backward pass: compiled vs reference
def _random_bp_data(rng, N=6, ndx=7, nu=3, nc=5):
    A = rng.normal(size=(N, ndx, ndx)) / np.sqrt(ndx) + 0.5 * np.eye(ndx)
    B = rng.normal(size=(N, ndx, nu))
    lxx = np.empty((N, ndx, ndx)); luu = np.empty((N, nu, nu)); lux = np.empty((N, nu, ndx))
    for t in range(N):
        M = rng.normal(size=(ndx + nu, ndx + nu))
        H = M @ M.T / (ndx + nu) + 0.1 * np.eye(ndx + nu)  # joint PD stage Hessian
        lxx[t], luu[t], lux[t] = H[:ndx, :ndx], H[ndx:, ndx:], H[ndx:, :ndx]
    M = rng.normal(size=(ndx, ndx))
    VxxN = M @ M.T / ndx + 0.1 * np.eye(ndx)
    return dict(A=A, B=B, lx=rng.normal(size=(N, ndx)), lu=rng.normal(size=(N, nu)), lxx=lxx, luu=luu, lux=lux,
                VxN=rng.normal(size=ndx), VxxN=VxxN, c=rng.normal(0.0, 0.5, (N, nc)),
                cx=rng.normal(size=(N, nc, ndx)), cu=rng.normal(size=(N, nc, nu)),
                s=rng.uniform(0.05, 1.0, (N, nc)), y=rng.uniform(0.05, 1.0, (N, nc)))


def _compiled_bp(D, mu, reg):
    N, ndx, nu = D["B"].shape
    nc = D["c"].shape[1]
    out = dict(k=np.empty((N, nu)), K=np.empty((N, nu, ndx)), ks=np.empty((N, nc)), Ks=np.empty((N, nc, ndx)),
               ky=np.empty((N, nc)), Ky=np.empty((N, nc, ndx)), dV=np.zeros(2), err=np.zeros(3))
    ok = kern.backward_pass(D["A"], D["B"], D["lx"], D["lu"], D["lxx"], D["luu"], D["lux"], D["VxN"], D["VxxN"],
                            D["c"], D["cx"], D["cu"], D["s"], D["y"], mu, reg, out["k"], out["K"], out["ks"],
                            out["Ks"], out["ky"], out["Ky"], out["dV"], out["err"])
    return ok, out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_backward_pass_equals_reference(seed):
    rng = np.random.default_rng(seed)
    nc = (5, 0, 2)[seed]
    D = _random_bp_data(rng, nc=nc)
    mu, reg = 0.05 * (seed + 1), (0.0, 1e-3, 0.3)[seed]
    ok, out = _compiled_bp(D, mu, reg)
    ok_r, gains_r, dV_r, err_r = backward_pass_reference(*(D[n] for n in ("A", "B", "lx", "lu", "lxx", "luu", "lux",
                                                                           "VxN", "VxxN", "c", "cx", "cu", "s", "y")),
                                                         mu, reg)
    assert ok and ok_r, f"seed {seed}: backward pass not PD (compiled {ok}, reference {ok_r})"
    ref = dict(zip(("k", "K", "ks", "Ks", "ky", "Ky"), gains_r), dV=dV_r, err=err_r)
    for name in ("k", "K", "ks", "Ks", "ky", "Ky", "dV", "err"):
        scale = max(1.0, float(np.max(np.abs(ref[name]))) if ref[name].size else 1.0)
        np.testing.assert_allclose(out[name], ref[name], rtol=0, atol=1e-9 * scale,
                                   err_msg=f"backward pass output {name}, seed {seed}, nc={nc}, mu={mu}, reg={reg}")


def test_compiled_backward_pass_reports_indefinite_like_reference():
    rng = np.random.default_rng(5)
    D = _random_bp_data(rng)
    D["luu"] = -D["luu"] - 50.0 * np.eye(3)  # strongly indefinite stage Hessian
    ok, _ = _compiled_bp(D, 0.1, 0.0)
    ok_r = backward_pass_reference(*(D[n] for n in ("A", "B", "lx", "lu", "lxx", "luu", "lux", "VxN", "VxxN",
                                                     "c", "cx", "cu", "s", "y")), 0.1, 0.0)[0]
    assert not ok and not ok_r, f"indefinite Quu must be rejected (compiled ok={ok}, reference ok={ok_r})"


def test_reference_solver_path_equals_compiled_on_b1():
    fast = IpddpSolver().solve(_b1())
    ref = IpddpSolver(IpddpOptions(reference=True)).solve(_b1())
    assert fast.status == ref.status == "converged", f"statuses {fast.status}, {ref.status}"
    np.testing.assert_allclose(ref.U, fast.U, rtol=0, atol=1e-6, err_msg="B1: reference vs compiled inputs")
    np.testing.assert_allclose(ref.X, fast.X, rtol=0, atol=1e-6, err_msg="B1: reference vs compiled states")
    np.testing.assert_allclose(ref.cost, fast.cost, rtol=1e-9, err_msg="B1: reference vs compiled cost")


# ---------------------------------------------------------------- optimality error (E7): adjoint kernel vs reference
def _kkt_args(D):
    return [D[n] for n in ("A", "B", "lx", "lu", "VxN", "c", "cx", "cu", "s", "y")]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_kkt_residual_equals_reference(seed):
    rng = np.random.default_rng(20 + seed)
    nc = (5, 0, 2)[seed]
    D = _random_bp_data(rng, nc=nc)
    D["cx"][:, :1] = 0.0  # rows without a state part (as the input box) and a zero dual
    D["s"][0, :1] = 0.0
    mu = 0.03 * (seed + 1)
    K = rng.normal(size=(6, 3, 7))
    for gains in (None, K):
        err = np.zeros(3)
        kern.kkt_residual(*_kkt_args(D), mu, np.empty((0, 0, 0)) if gains is None else gains, err)
        err_r, _ = kkt_residual_reference(*_kkt_args(D), mu, gains)
        np.testing.assert_allclose(err, err_r, rtol=1e-12, atol=1e-14,
                                   err_msg=f"seed {seed}, nc={nc}, gains {'K' if gains is not None else 'none'}")
    # a non-finite derivative is reported, never skipped by the max (a NaN compares false)
    D["lx"][2, 0] = np.nan
    assert np.isnan(kern.kkt_residual(*_kkt_args(D), mu, K, np.zeros(3)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kkt_residual_with_the_backward_pass_gains_is_its_error(seed):
    """E7 with the gains of a backward pass at rho = 0 on the same data is that pass's own error
    (the convergence test before E7): the value-function gradient of E5 is Q̂x + K^T Q̂u."""
    rng = np.random.default_rng(30 + seed)
    nc = (5, 0, 2)[seed]
    D = _random_bp_data(rng, nc=nc)
    mu = 0.05 * (seed + 1)
    ok, out = _compiled_bp(D, mu, 0.0)
    assert ok
    err = np.zeros(3)
    kern.kkt_residual(*_kkt_args(D), mu, out["K"], err)
    np.testing.assert_allclose(err, out["err"], rtol=1e-9, atol=1e-12, err_msg=f"seed {seed}, nc={nc}")
    if nc:  # and not with other gains (the test has teeth)
        kern.kkt_residual(*_kkt_args(D), mu, np.zeros_like(out["K"]), err)
        assert abs(err[0] - out["err"][0]) > 1e-3 * out["err"][0]


def _nonlinear_ocp(N=5):
    """A small Euclidean OCP with nonlinear dynamics and linear state constraints (GenericOcp)."""
    h = 0.1

    def step(x, u):
        return np.array([x[0] + h * x[1], x[1] + h * (np.sin(x[0]) + u[0] * x[2]), x[2] + h * (u[1] - x[2] ** 2)])

    def jac(x, u):
        A = np.array([[1.0, h, 0.0], [h * np.cos(x[0]), 1.0, h * u[0]], [0.0, 0.0, 1.0 - 2 * h * x[2]]])
        B = np.array([[0.0, 0.0], [h * x[2], 0.0], [0.0, h]])
        return A, B

    rng = np.random.default_rng(7)
    return GenericOcp(step=step, jac=jac, x0=np.array([0.3, -0.2, 0.5]), N=N, Q=np.diag([1.0, 0.5, 0.2]),
                      R=np.diag([0.1, 0.3]), QN=np.diag([5.0, 2.0, 1.0]), x_ref=rng.normal(0, 0.3, (N + 1, 3)),
                      u_ref=np.zeros((N, 2)), u_lo=np.full(2, -3.0), u_hi=np.full(2, 3.0),
                      G=np.array([[1.0, 0.5, 0.0]]), h=np.array([0.8]))


def test_kkt_residual_is_the_lagrangian_gradient():
    """On the central path (y = -c, s y = mu: r̂ = 0) Qu of E7 is the derivative of
    L = J + sum s^T c along the rollout: in U (no gains), and in the feedforward d of
    u_k = U_k + d_k + K_k (x_k - X_k) (gains K), by central differences."""
    ocp = _nonlinear_ocp()
    rng = np.random.default_rng(8)
    U = rng.uniform(-2.0, 2.0, (ocp.N, ocp.nu))
    X = ocp.rollout(U)
    d = ocp.derivatives(X, U)
    mu = 0.1
    y = -d.c
    assert np.all(y > 0), "the test point must be strictly feasible"
    s = mu / y
    K = rng.normal(0.0, 0.5, (ocp.N, ocp.nu, ocp.ndx))

    def lagrangian(dU, gains):
        Xn = np.empty_like(X); Un = np.empty_like(U)
        Xn[0] = ocp.x0
        for t in range(ocp.N):
            Un[t] = U[t] + dU[t] + (0.0 if gains is None else gains[t] @ (Xn[t] - X[t]))
            Xn[t + 1] = ocp.step(Xn[t], Un[t])
        return ocp.cost(Xn, Un) + float(np.sum(s * ocp.constraints(Xn, Un)))

    for gains in (None, K):
        _, Qu = kkt_residual_reference(d.A, d.B, d.lx, d.lu, d.VxN, d.c, d.cx, d.cu, s, y, mu, gains)
        fd = np.empty_like(Qu)
        eps = 1e-6
        for t in range(ocp.N):
            for i in range(ocp.nu):
                e = np.zeros_like(U); e[t, i] = eps
                fd[t, i] = (lagrangian(e, gains) - lagrangian(-e, gains)) / (2 * eps)
        np.testing.assert_allclose(Qu, fd, rtol=1e-6, atol=1e-7, err_msg=f"gains {'K' if gains is not None else 'none'}")


@pytest.mark.parametrize("obstacles", [(), (SPHERE_B2,)])
def test_reported_kkt_error_is_the_adjoint_error_of_the_returned_iterate(obstacles):
    """A converged solve reports the optimality error E7 of the iterate it returns, in the
    parametrisation of the gains it returns."""
    ocp = _b1(obstacles)
    res = IpddpSolver(IpddpOptions(tol=1e-6)).solve(ocp)
    assert res.status == "converged" and res.K is not None
    d = ocp.derivatives(res.X, res.U)
    err, _ = kkt_residual_reference(d.A, d.B, d.lx, d.lu, d.VxN, d.c, d.cx, d.cu, res.s, res.y, res.mu, res.K)
    assert res.kkt_error == pytest.approx(float(err.max()), rel=1e-9, abs=1e-15)
    assert res.kkt_error <= 1e-6


def test_warm_resolve_of_a_converged_plan_stops_at_once_and_carries_gains():
    """The warm start's gains parametrise the first optimality test: re-solving a converged plan
    (B3: no input at its bound, so the start is the plan itself) takes no iteration; without
    ``final_gains`` it passes the warm start's gains on, with it those of a backward pass at the plan."""
    ocp = _b3()
    res = IpddpSolver(IpddpOptions(tol=1e-6)).solve(ocp)
    assert res.status == "converged"
    d = ocp.derivatives(res.X, res.U)
    warm = shifted_warm_start(res, 0.0, ocp.dt, mu_floor=res.mu)
    assert warm.K is not None
    for final_gains in (False, True):
        again = IpddpSolver(IpddpOptions(tol=1e-6, final_gains=final_gains)).solve(ocp, warm=warm)
        assert again.status == "converged" and again.iterations == 0
        np.testing.assert_array_equal(again.U, res.U)
        if final_gains:  # the gains of a backward pass at the returned iterate (rho = rho0 = 0)
            ok, gains, _, _ = backward_pass_reference(*d, again.s, again.y, again.mu, 0.0)
            assert ok
            np.testing.assert_allclose(again.K, gains.K, rtol=1e-9, atol=1e-9)
        else:  # no backward pass ran: the warm start's gains are passed on
            np.testing.assert_array_equal(again.K, warm.K)


# ---------------------------------------------------------------- quadrotor cost and constraints
def _random_traj(rng, N):
    X = np.empty((N + 1, 13))
    X[:, :3] = rng.normal(0.0, 1.0, (N + 1, 3))
    q = rng.normal(size=(N + 1, 4))
    q[:, 0] = np.abs(q[:, 0]) + 0.3  # keep Log(q) away from the pi cut
    X[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    X[:, 7:10] = rng.normal(0.0, 1.0, (N + 1, 3))
    X[:, 10:13] = rng.normal(0.0, 1.0, (N + 1, 3))
    U = rng.uniform(0.0, 20.0, (N, 4))
    return X, U


def _cost_case(seed, N=5):
    rng = np.random.default_rng(seed)
    X, U = _random_traj(rng, N)
    w = QuadrotorCostWeights(Wp=tuple(rng.uniform(1, 10, 3)), Wv=tuple(rng.uniform(0.5, 2, 3)),
                             Ww=tuple(rng.uniform(0.05, 0.5, 3)), Watt=(0.4, 0.4, 0.4),
                             Wu=tuple(rng.uniform(0.01, 0.1, 4)), WpN=tuple(rng.uniform(50, 100, 3)),
                             WvN=tuple(rng.uniform(5, 10, 3)))
    ocp = QuadrotorOcp(x0=X[0], p_ref=rng.normal(0, 1, (N + 1, 3)), N=N, weights=w,
                       v_ref=rng.normal(0, 0.5, (N + 1, 3)), u_ref=rng.uniform(3, 8, (N, 4)))
    return ocp, X, U


def _qcost(ocp, X, U):
    return kern.quad_cost(X, U, ocp.p_ref, ocp.v_ref, ocp.u_ref, ocp.weights.packed(), ocp.dt)


def _qderivs(ocp, X, U):
    N = ocp.N
    d = dict(lx=np.empty((N, 12)), lu=np.empty((N, 4)), lxx=np.empty((N, 12, 12)), luu=np.empty((N, 4, 4)),
             lux=np.empty((N, 4, 12)), VxN=np.empty(12), VxxN=np.empty((12, 12)))
    kern.quad_cost_derivs(X, U, ocp.p_ref, ocp.v_ref, ocp.u_ref, ocp.weights.packed(), ocp.dt, d["lx"], d["lu"],
                          d["lxx"], d["luu"], d["lux"], d["VxN"], d["VxxN"])
    return d


@pytest.mark.parametrize("seed", [11, 12])
def test_quad_cost_equals_numpy_reference(seed):
    ocp, X, U = _cost_case(seed)
    np.testing.assert_allclose(_qcost(ocp, X, U), ocp.total_cost(X, U), rtol=1e-10,
                               err_msg=f"quad_cost vs QuadrotorOcp.total_cost, seed {seed}")
    ocp_b = QuadrotorOcp(x0=X[0], p_ref=P_REF_B1, N=ocp.N, weights=BENCHMARK_WEIGHTS)
    np.testing.assert_allclose(_qcost(ocp_b, X, U), ocp_b.total_cost(X, U), rtol=1e-10,
                               err_msg=f"quad_cost vs total_cost, benchmark weights, seed {seed}")


@pytest.mark.parametrize("seed", [11, 12])
def test_quad_cost_gradient_matches_manifold_finite_differences(seed):
    """Every tangent direction (p, theta, v, w) and u; Watt is isotropic, for which the Gauss-Newton
    attitude gradient 2 W Log(q) is exact (Jr(theta)^-T theta = theta)."""
    ocp, X, U = _cost_case(seed)
    d = _qderivs(ocp, X, U)
    h = 1e-6
    for k in range(ocp.N + 1):
        g_fd = np.empty(12)
        for j in range(12):
            e = np.zeros(12)
            e[j] = h
            Xp, Xm = X.copy(), X.copy()
            Xp[k] = state_integrate(X[k], e)
            Xm[k] = state_integrate(X[k], -e)
            g_fd[j] = (_qcost(ocp, Xp, U) - _qcost(ocp, Xm, U)) / (2 * h)
        g = d["lx"][k] if k < ocp.N else d["VxN"]
        np.testing.assert_allclose(g, g_fd, rtol=1e-6, atol=1e-6, err_msg=f"state gradient at knot {k}, seed {seed}")
    for k in range(ocp.N):
        gu_fd = np.empty(4)
        for j in range(4):
            Up, Um = U.copy(), U.copy()
            Up[k, j] += h
            Um[k, j] -= h
            gu_fd[j] = (_qcost(ocp, X, Up) - _qcost(ocp, X, Um)) / (2 * h)
        np.testing.assert_allclose(d["lu"][k], gu_fd, rtol=1e-6, atol=1e-6, err_msg=f"lu at knot {k}, seed {seed}")
    assert np.all(d["lux"] == 0.0), "the quadrotor cost has no x-u cross terms"


def test_quad_cost_gauss_newton_hessian_exact_on_linear_residuals():
    """The p, v, w residuals are linear in (dp, dv, dw) (R fixed), so the GN Hessian on those tangent
    indices equals the true one; same for u."""
    ocp, X, U = _cost_case(13)
    d = _qderivs(ocp, X, U)
    idx = [0, 1, 2, 6, 7, 8, 9, 10, 11]
    h = 1e-4

    def f_at(k, dx):
        Xp = X.copy()
        Xp[k] = state_integrate(X[k], dx)
        return _qcost(ocp, Xp, U)

    for k in range(ocp.N + 1):
        Hfd = np.empty((9, 9))
        for a, i in enumerate(idx):
            for b, j in enumerate(idx):
                ei = np.zeros(12); ei[i] = h
                ej = np.zeros(12); ej[j] = h
                Hfd[a, b] = (f_at(k, ei + ej) - f_at(k, ei - ej) - f_at(k, -ei + ej) + f_at(k, -ei - ej)) / (4 * h * h)
        Hgn = (d["lxx"][k] if k < ocp.N else d["VxxN"])[np.ix_(idx, idx)]
        np.testing.assert_allclose(Hgn, Hfd, rtol=1e-5, atol=1e-4, err_msg=f"GN Hessian (p, v, w) at knot {k}")
    for k in range(ocp.N):
        np.testing.assert_allclose(d["luu"][k], np.diag(2 * ocp.dt * np.array(ocp.weights.Wu)), rtol=1e-12,
                                   err_msg=f"luu at knot {k}")
        Hfd = np.empty((4, 4))
        for i in range(4):
            for j in range(4):
                def fu(a, b):
                    Up = U.copy(); Up[k, i] += a; Up[k, j] += b
                    return _qcost(ocp, X, Up)
                Hfd[i, j] = (fu(h, h) - fu(h, -h) - fu(-h, h) + fu(-h, -h)) / (4 * h * h)
        np.testing.assert_allclose(d["luu"][k], Hfd, rtol=1e-5, atol=1e-4, err_msg=f"luu vs FD at knot {k}")


@pytest.mark.parametrize("intersample, method", [(False, "midpoint"), (True, "segment"), (True, "midpoint")])
def test_quad_constraints_values_and_jacobians(intersample, method):
    """Kernel constraint values equal the numpy reference and its Jacobians equal central finite
    differences, for knot and between-knot (segment, midpoint) constraints, with an infeasible-start
    relaxation active (the start is inside the sphere's margin)."""
    from dampc_drake.core.solver.ocp import segment_distance
    rng = np.random.default_rng(99)
    N, dt = 8, 0.05
    params = QuadrotorParams()
    model = QuadrotorModel(params)
    obstacles = (ObstacleConstraint("sphere", (0.3, 0.1, 1.1), 0.3, margin=0.05),
                 ObstacleConstraint("cylinder", (-0.2, 0.4, 0.0), 0.25, margin=0.02))
    x0 = hover_state((0.1, 0.2, 0.85))  # 0.015 m inside the sphere's margin
    x0[3:7] = quat_exp(np.array([0.2, -0.1, 0.3]))
    x0[7:] = rng.normal(0.0, 0.5, 6)
    U = rng.uniform(3.0, 8.0, (N, 4))
    U[0, 0], U[1, 2] = 21.0, -0.5  # box violated: values must still be right
    ocp = QuadrotorOcp(x0=x0, p_ref=P_REF_B1, N=N, dt=dt, obstacles=obstacles, intersample=intersample,
                       intersample_method=method)
    assert ocp.relax[0, 0] > 0.0 and ocp.relax[:, 1].max() == 0.0, "only the violated obstacle is relaxed"
    X = model.rollout(x0, U, dt)
    A, B = model.linearize(X, U, dt)
    nc = ocp.nc
    c = np.empty((N, nc)); cx = np.empty((N, nc, 12)); cu = np.empty((N, nc, 4))
    kern.quad_constraints(X, U, A, B, obstacle_array(obstacles), ocp.relax, ocp.chord_code, params.u_min,
                          params.u_max, c, cx, cu, True)
    np.testing.assert_allclose(c, ocp.constraint_values(X, U), rtol=0, atol=1e-10,
                               err_msg="quad_constraints vs QuadrotorOcp.constraint_values")
    h = 1e-6
    stage = [0]

    def obs_rows(xk, uk):
        p = model.step(xk, uk, dt)[:3]
        out, mids = [], []
        for j, o in enumerate(obstacles):
            if ocp.chord_code == 1:
                dist = float(segment_distance(xk[:3], p, o.center, o.kind == "cylinder")) - o.radius
            else:
                dist = o.signed_distance(p)
            out.append(-(dist - o.margin) - ocp.relax[stage[0], j])
            if ocp.chord_code == 2:
                mids.append(-(o.signed_distance(0.5 * (xk[:3] + p)) - o.margin) - ocp.relax[stage[0], j])
        return np.array(out + mids)

    for k in range(N):
        stage[0] = k
        np.testing.assert_allclose(c[k, 8:], obs_rows(X[k], U[k]), rtol=0, atol=1e-10, err_msg=f"values, stage {k}")
        nrow = nc - 8
        cx_fd = np.empty((nrow, 12))
        for j in range(12):
            e = np.zeros(12); e[j] = h
            cx_fd[:, j] = (obs_rows(state_integrate(X[k], e), U[k]) - obs_rows(state_integrate(X[k], -e), U[k])) / (2 * h)
        cu_fd = np.empty((nrow, 4))
        for j in range(4):
            e = np.zeros(4); e[j] = h
            cu_fd[:, j] = (obs_rows(X[k], U[k] + e) - obs_rows(X[k], U[k] - e)) / (2 * h)
        np.testing.assert_allclose(cx[k, 8:], cx_fd, rtol=1e-5, atol=1e-7, err_msg=f"obstacle cx at stage {k}")
        np.testing.assert_allclose(cu[k, 8:], cu_fd, rtol=1e-5, atol=1e-7, err_msg=f"obstacle cu at stage {k}")
        np.testing.assert_array_equal(cu[k, :8], np.vstack([np.eye(4), -np.eye(4)]), err_msg=f"box cu, stage {k}")
        assert np.all(cx[k, :8] == 0.0), f"box rows have no state Jacobian, stage {k}"


# ---------------------------------------------------------------- benchmark problems (benchmarks/problems.py)
@pytest.mark.parametrize("name", ["B1", "B3"])
def test_benchmark_converges_to_ipopt_optimum(name):
    ocp = problem(name).ocp()
    ipopt = ipopt_cost(name)
    opt = IpddpOptions()
    res = IpddpSolver(opt).solve(ocp)  # hover guess
    assert res.status == "converged", f"{name}: status {res.status} ({res.message}) after {res.iterations} it"
    assert res.kkt_error <= opt.tol, f"{name}: converged with kkt_error {res.kkt_error} > tol {opt.tol}"
    assert abs(res.cost - ipopt) <= 1e-3 * ipopt, f"{name}: cost {res.cost:.7f} vs IPOPT {ipopt} (> 0.1 %)"
    np.testing.assert_allclose(res.cost, ocp.total_cost(res.X, res.U), rtol=1e-10, err_msg=f"{name}: reported cost")
    np.testing.assert_allclose(res.X, ocp.rollout(res.U), rtol=0, atol=1e-12, err_msg=f"{name}: X is U's rollout")
    assert np.all(res.U >= 0.0) and np.all(res.U <= 20.0), f"{name}: inputs outside [0, 20] N"


def _b2_side_and_cost(res):
    return side(res.X), ipopt_cost("B2", res.X)


def test_b2_from_hover_guess():
    ocp = problem("B2").ocp()
    res = IpddpSolver().solve(ocp)
    assert res.status == "converged", f"B2 hover guess: status {res.status} ({res.message})"
    assert res.max_violation <= 1e-6, f"B2 hover guess: violation {res.max_violation}"
    assert ocp.max_violation(res.X, res.U) <= 1e-6
    side, ipopt = _b2_side_and_cost(res)
    assert abs(res.cost - ipopt) <= 1e-3 * ipopt, f"B2 ({side}): cost {res.cost:.7f} vs IPOPT {ipopt}"


def test_b2_from_guess_through_the_sphere():
    """Infeasible start: B1's optimum flies straight through B2's sphere."""
    U_guess = crossing_guess()
    ocp = problem("B2-cross").ocp()
    X_guess = ocp.rollout(U_guess)
    viol0 = ocp.max_violation(X_guess, U_guess)
    assert viol0 > 0.1, f"the guess should go through the sphere, violation only {viol0}"
    res = IpddpSolver().solve(ocp, U0=U_guess)
    assert res.status == "converged", f"B2 infeasible start: status {res.status} ({res.message})"
    assert res.max_violation <= 1e-6, f"B2 infeasible start: violation {res.max_violation} (guess {viol0})"
    dist = SPHERE_B2.signed_distance(res.X[1:, :3])
    assert np.all(dist >= -1e-6), f"B2 knots inside the sphere: min signed distance {dist.min()}"
    side, ipopt = _b2_side_and_cost(res)
    assert abs(res.cost - ipopt) <= 1e-3 * ipopt, f"B2 infeasible start ({side}): cost {res.cost:.7f} vs {ipopt}"


@pytest.mark.parametrize("name", ["B4", "B4-obs"])
def test_b4_warm_started_mpc_loop(name):
    """2 s closed loop on the nominal model, MPC at 100 Hz, first input held 10 ms (10 RK4 steps of 1 ms)."""
    inst = problem(name)
    obstacles = inst.obstacles
    model = QuadrotorModel(QuadrotorParams())
    solver = IpddpSolver(IpddpOptions(tol=1e-4, max_iter=30))
    x = inst.x0.copy()
    warm = None
    statuses, min_dist = [], np.inf
    for i in range(MPC_STEPS):
        ocp = inst.ocp(x)
        res = solver.solve(ocp, warm=warm)
        statuses.append(res.status)
        u = res.U[0]
        assert np.all(np.isfinite(u)) and np.all(u >= 0.0) and np.all(u <= 20.0), \
            f"solve {i}: first input {u} outside [0, 20] N (status {res.status})"
        for _ in range(MPC_SUBSTEPS):
            x = model.step(x, u, MPC_DT / MPC_SUBSTEPS)
            min_dist = min(min_dist, float(SPHERE_B2.signed_distance(x[:3])))
        warm = shifted_warm_start(res, MPC_DT, ocp.dt, mu_floor=1e-4)
    assert "failed" not in statuses, f"some solves failed: {statuses.count('failed')} of 200"
    assert statuses.count("converged") >= 190, f"only {statuses.count('converged')} of 200 solves converged"
    err = np.linalg.norm(x[:3] - P_REF_B1)
    assert err <= 0.02, f"after 2 s the position is {x[:3]}, {err:.4f} m from the goal (> 2 cm)"
    assert np.linalg.norm(x[7:10]) <= 0.05, f"after 2 s the speed is still {np.linalg.norm(x[7:10]):.3f} m/s"
    if obstacles:
        # Constraints hold at the 50 ms knots only; between knots the path may cut the sphere by the
        # chord sag r (1 - cos(v dt / 2 r)) ~ 2 mm at ~1 m/s (no margin in B4-obs).
        assert min_dist >= -3e-3, f"closed loop entered the sphere by {-min_dist * 1e3:.2f} mm"


# ---------------------------------------------------------------- the cheap optimality test
def _optimality_cases():
    """(label, ocp, guess): B1, B2, B2-cross (infeasible start), B4-obs-seg (midpoint rows), B2 with
    segment rows, a cylinder and a sphere on midpoint rows with a relaxation, B1 with q_ref."""
    from benchmarks.problems import initial_guess

    out = [(name, problem(name).ocp(), initial_guess(problem(name))) for name in ("B1", "B2", "B2-cross", "B4-obs-seg")]
    out[2] = ("B2-cross", problem("B2-cross").ocp(), crossing_guess())
    hover = problem("B2").ocp().hover_guess()
    out.append(("segment", problem("B2").ocp(intersample=True, intersample_method="segment"), hover))
    cyl = ObstacleConstraint("cylinder", (0.6, 0.1, 0.0), 0.15)
    out.append(("midpoint+cylinder", problem("B2").ocp(intersample=True, obstacles=(SPHERE, cyl)), hover))
    q_ref = np.array([np.cos(0.3), 0.0, np.sin(0.1), np.sin(0.3)])
    out.append(("q_ref", _b1(q_ref=q_ref / np.linalg.norm(q_ref)), hover))
    return out


@pytest.mark.parametrize("case", range(7))
def test_optimality_equals_kkt_residual_of_the_linearisation(case):
    """``QuadrotorOcp.optimality`` (E7 through the RK4 step's vector-Jacobian products) equals
    ``derivatives`` + ``kkt_residual`` to round-off: random perturbed inputs, duals, slacks, mu and
    gains (and none), with one stage's obstacle duals made dominant so that the max |Qu| is set by
    an obstacle row's terms pushed through the dynamics."""
    name, ocp, U0 = _optimality_cases()[case]
    rng = np.random.default_rng(31 + case)
    nb = ocp.n_box
    for trial in range(8):
        U = U0 + rng.normal(0.0, 0.3, U0.shape)
        X = ocp.rollout(U)
        s = rng.uniform(0.01, 2.0, (ocp.N, ocp.nc))
        y = rng.uniform(0.01, 2.0, (ocp.N, ocp.nc))
        y[:, :nb] = -ocp.constraints(X, U)[:, :nb] if trial % 2 else y[:, :nb]  # box rows on / off c + y = 0
        if ocp.nc > nb and trial >= 4:
            s[rng.integers(ocp.N), nb:] *= 1e3
        mu = float(10.0 ** rng.uniform(-6, 0))
        K = None if trial % 4 == 0 else rng.normal(0.0, 1.0, (ocp.N, 4, 12))
        d = ocp.derivatives(X, U)
        err = np.zeros(3)
        kkt = kern.kkt_residual(d.A, d.B, d.lx, d.lu, d.VxN, d.c, d.cx, d.cu, s, y, mu,
                                np.empty((0, 0, 0)) if K is None else K, err)
        kkt2, err2 = ocp.optimality(X, U, s, y, mu, K)
        np.testing.assert_allclose(err2, err, rtol=1e-12, atol=0, err_msg=f"{name}, trial {trial}")
        assert kkt2 == max(err2) and abs(kkt2 - kkt) <= 1e-12 * kkt


def test_optimality_at_a_converged_iterate_and_non_finite():
    """At B2's converged iterate the two evaluations agree to 1e-12 absolute (errors ~1e-8 there);
    a non-finite input makes both NaN."""
    ocp = problem("B2").ocp()
    res = IpddpSolver(IpddpOptions(tol=1e-7)).solve(ocp)
    d = ocp.derivatives(res.X, res.U)
    err = np.zeros(3)
    kern.kkt_residual(d.A, d.B, d.lx, d.lu, d.VxN, d.c, d.cx, d.cu, res.s, res.y, res.mu, res.K, err)
    _, err2 = ocp.optimality(res.X, res.U, res.s, res.y, res.mu, res.K)
    assert err.max() <= 1e-7
    np.testing.assert_allclose(err2, err, rtol=0, atol=1e-12)
    s = res.s.copy()
    s[3, 8] = np.nan  # the obstacle row
    assert np.isnan(ocp.optimality(res.X, res.U, s, res.y, res.mu, res.K)[0])


class _Counting:
    """Proxy of an OcpModel counting ``derivatives`` / ``optimality`` calls; ``hide`` removes
    ``optimality`` (the solver then runs as without the method)."""

    def __init__(self, model, counts, hide=False):
        self._m, self._counts, self._hide = model, counts, hide

    def __getattr__(self, name):
        if name == "optimality" and self._hide:
            raise AttributeError(name)
        attr = getattr(self._m, name)
        if name in ("derivatives", "optimality"):
            def counted(*a):
                self._counts[name] = self._counts.get(name, 0) + 1
                return attr(*a)
            return counted
        return attr


def _assert_same(a, b, info):
    assert (a.status, a.iterations) == (b.status, b.iterations), info
    for f in ("X", "U", "s", "y"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=1e-10, err_msg=f"{f}, {info}")
    assert a.mu == b.mu and abs(a.kkt_error - b.kkt_error) <= 1e-10, info


@pytest.mark.parametrize("name", ["B1", "B2", "B2-cross", "B3"])
def test_cheap_optimality_test_leaves_cold_solves_unchanged(name):
    """A cold solve with ``optimality`` takes the same iterates, status, iteration count and
    (to round-off) kkt_error as without it, and linearises fewer times."""
    ocp = problem(name).ocp()
    U0 = crossing_guess() if name == "B2-cross" else None
    runs = []
    for hide in (False, True):
        counts = {}
        res = IpddpSolver(IpddpOptions(tol=1e-7)).solve(_Counting(ocp, counts, hide), U0=U0)
        runs.append((res, counts))
    (a, ca), (b, cb) = runs
    _assert_same(a, b, name)
    assert a.status == "converged" and ca.get("optimality", 0) >= 1 and "optimality" not in cb
    assert ca["derivatives"] == cb["derivatives"] - 1  # the final check alone skipped the linearisation


@pytest.mark.parametrize("name", ["B4", "B4-obs", "B4-obs-seg"])
def test_cheap_optimality_test_leaves_warm_mpc_loops_unchanged(name):
    """The warm-started MPC loops (B4 protocol) with and without ``optimality``: the same statuses
    and iteration counts at every step and the same plans to 1e-10, with far fewer linearisations."""
    inst = problem(name)
    model = QuadrotorModel(QuadrotorParams())
    solver = IpddpSolver(IpddpOptions(tol=1e-4, max_iter=30))
    loops = []
    for hide in (False, True):
        counts, x, warm, out = {}, inst.x0.copy(), None, []
        for i in range(MPC_STEPS):
            ocp = inst.ocp(x)
            res = solver.solve(_Counting(ocp, counts, hide), warm=warm)
            out.append(res)
            for _ in range(MPC_SUBSTEPS):
                x = model.step(x, res.U[0], MPC_DT / MPC_SUBSTEPS)
            warm = shifted_warm_start(res, MPC_DT, ocp.dt, mu_floor=1e-4)
        loops.append((out, counts))
    (ra, ca), (rb, cb) = loops
    for i, (a, b) in enumerate(zip(ra, rb)):
        _assert_same(a, b, f"{name} step {i}")
    assert ca["derivatives"] <= 0.75 * cb["derivatives"], (ca, cb)
    assert ca["optimality"] >= 100, ca


def test_cheap_optimality_test_not_used_with_final_gains_or_reference():
    """``final_gains`` (the converged solve's backward pass needs the linearisation) and
    ``reference`` never call ``optimality``."""
    for kw in ({"final_gains": True}, {"reference": True}):
        counts = {}
        res = IpddpSolver(IpddpOptions(tol=1e-7, **kw)).solve(_Counting(_b1(), counts))
        assert res.status == "converged" and "optimality" not in counts, kw


# ---------------------------------------------------------------- stopping rules
def test_iteration_cap():
    res = IpddpSolver(IpddpOptions(max_iter=2)).solve(_b1())
    assert res.status == "iteration_cap", f"max_iter=2: status {res.status} ({res.message})"
    assert res.iterations == 2, f"max_iter=2: {res.iterations} iterations"
    assert np.all(np.isfinite(res.U)) and np.all(res.U >= 0.0) and np.all(res.U <= 20.0)


def test_time_cap():
    res = IpddpSolver(IpddpOptions(time_budget_s=1e-9)).solve(_b1())
    assert res.status == "time_cap", f"time_budget_s=1e-9: status {res.status} ({res.message})"
    assert np.all(np.isfinite(res.U)) and np.all(res.U >= 0.0) and np.all(res.U <= 20.0)
    assert res.X.shape == (21, 13) and np.all(np.isfinite(res.X))


def test_converged_meets_tolerance():
    for tol in (1e-4, 1e-8):
        res = IpddpSolver(IpddpOptions(tol=tol)).solve(_b1((SPHERE_B2,)))
        assert res.status == "converged", f"tol={tol}: status {res.status}"
        assert res.kkt_error <= tol and res.mu <= tol, f"tol={tol}: kkt {res.kkt_error}, mu {res.mu}"


# ---------------------------------------------------------------- bad input
def test_bad_input_raises_clear_errors():
    ocp = _b1()
    solver = IpddpSolver()
    with pytest.raises(ValueError, match=r"initial input guess must have shape \(20, 4\)"):
        solver.solve(ocp, U0=np.full((19, 4), 5.0))
    with pytest.raises(ValueError, match=r"initial input guess must have shape"):
        solver.solve(ocp, warm=WarmStart(U=np.full((20, 3), 5.0)))
    with pytest.raises(ValueError, match="initial input guess must be finite"):
        U = np.full((20, 4), 5.0)
        U[3, 1] = np.nan
        solver.solve(ocp, U0=U)
    with pytest.raises(ValueError, match=r"p_ref must have shape"):
        QuadrotorOcp(x0=hover_state((1.0, 0.0, 1.0)), p_ref=np.zeros((20, 3)))
    with pytest.raises(ValueError, match=r"p_ref must have shape"):
        QuadrotorOcp(x0=hover_state((1.0, 0.0, 1.0)), p_ref=np.zeros(2))
    x_bad = hover_state((1.0, 0.0, 1.0))
    x_bad[8] = np.inf
    with pytest.raises(ValueError, match="x0 must be finite"):
        QuadrotorOcp(x0=x_bad, p_ref=P_REF_B1)
    with pytest.raises(ValueError, match=r"x0 must have shape \(13,\)"):
        QuadrotorOcp(x0=np.zeros(12), p_ref=P_REF_B1)
    with pytest.raises(ValueError, match="time_budget_s must be > 0"):
        IpddpOptions(time_budget_s=-0.001)
    with pytest.raises(ValueError, match="max_iter must be a positive integer"):
        IpddpOptions(max_iter=0)
    with pytest.raises(ValueError, match="x0 must be finite"):
        GenericOcp(step=lambda x, u: x, jac=None, x0=np.array([0.0, np.nan]), N=3, Q=np.eye(2), R=np.eye(1),
                   QN=np.eye(2), x_ref=np.zeros(2), u_ref=np.zeros(1))


def _assert_failed_least_violating(ocp, res, lower_bound, label):
    U0 = np.clip(ocp.hover_guess(), ocp.params.u_min, ocp.params.u_max)
    viol0 = ocp.max_violation(ocp.rollout(U0), U0)
    assert res.status == "failed", f"{label}: status {res.status}, violation {res.max_violation}"
    assert np.all(np.isfinite(res.X)) and np.all(np.isfinite(res.U)), f"{label}: non-finite iterate returned"
    assert np.all(res.U >= ocp.params.u_min) and np.all(res.U <= ocp.params.u_max), f"{label}: U outside box"
    np.testing.assert_allclose(res.max_violation, ocp.max_violation(res.X, res.U), rtol=0, atol=1e-9,
                               err_msg=f"{label}: reported violation")
    assert lower_bound <= res.max_violation <= viol0 + 1e-9, \
        f"{label}: violation {res.max_violation} not in [unavoidable {lower_bound}, hover guess {viol0}]"


def test_unavoidable_cylinder_returns_failed():
    """x0 on the axis of a cylinder of radius 0.5: in the first 50 ms the position can move at most
    1/2 (4 u_max / m) dt^2 = 4.6 cm, so the knot-1 violation is >= 0.45 m whatever the inputs.
    Without the infeasible-start relaxation (``recover=False``) the solve must report failure."""
    ocp = _b1((ObstacleConstraint("cylinder", (1.0, 0.0, 0.0), 0.5),), recover=False)
    res = IpddpSolver().solve(ocp)
    a_max = 4 * ocp.params.u_max / ocp.params.mass
    _assert_failed_least_violating(ocp, res, 0.5 - 0.5 * a_max * ocp.dt ** 2, "cylinder r=0.5 around x0")


def test_weak_rotors_over_obstacle_returns_failed():
    """u_max below hover thrust: the drone falls into a cylinder below it whatever it does at knot 1."""
    params = QuadrotorParams(u_max=3.0)  # 4 * 3 N < m g = 21.4 N
    ocp = QuadrotorOcp(x0=hover_state((1.0, 0.0, 1.0)), p_ref=P_REF_B1, params=params,
                       obstacles=(ObstacleConstraint("cylinder", (1.0, 0.0, 0.0), 0.5),), recover=False)
    res = IpddpSolver().solve(ocp)
    _assert_failed_least_violating(ocp, res, 0.45, "u_max=3 N, cylinder r=0.5 around x0")


@pytest.mark.parametrize("radius", [5.0, 50.0])
def test_x0_at_centre_of_big_sphere_returns_failed(radius):
    ocp = _b1((ObstacleConstraint("sphere", (1.0, 0.0, 1.0), radius),), recover=False)
    res = IpddpSolver().solve(ocp)  # must not raise
    a_max = 4 * ocp.params.u_max / ocp.params.mass
    _assert_failed_least_violating(ocp, res, radius - 0.5 * a_max * ocp.dt ** 2, f"x0 at centre of sphere r={radius}")


# ---------------------------------------------------------------- warm-start shifts
def test_shift_array():
    rng = np.random.default_rng(3)
    Z = rng.normal(size=(20, 4))
    np.testing.assert_array_equal(shift_array(Z, 0.0), Z, err_msg="shift by 0 must be the identity")
    np.testing.assert_allclose(shift_array(Z, 1.0), np.vstack([Z[1:], Z[-1:]]), rtol=0, atol=1e-15,
                               err_msg="shift by 1 knot: drop the first, hold the last")
    np.testing.assert_allclose(shift_array(Z, 3.0), np.vstack([Z[3:], np.repeat(Z[-1:], 3, 0)]), rtol=0,
                               atol=1e-15, err_msg="shift by 3 knots")
    for f in (0.2, 0.5, 2.7):
        i = int(np.floor(f))
        a = f - i
        idx0 = np.minimum(np.arange(20) + i, 19)
        idx1 = np.minimum(idx0 + 1, 19)
        expected = (1 - a) * Z[idx0] + a * Z[idx1]
        expected[np.arange(20) + i >= 19] = Z[-1]
        np.testing.assert_allclose(shift_array(Z, f), expected, rtol=1e-13, atol=1e-14, err_msg=f"shift by {f} knots")
    np.testing.assert_allclose(shift_array(Z, 25.0), np.repeat(Z[-1:], 20, 0), rtol=0, atol=0,
                               err_msg="shift beyond the horizon holds the last knot")
    with pytest.raises(ValueError, match="shift must be a finite number of knots >= 0"):
        shift_array(Z, -0.1)


def test_shifted_warm_start():
    rng = np.random.default_rng(4)
    N = 20
    res = OcpResult(status="converged", X=np.zeros((N + 1, 13)), U=rng.uniform(0, 20, (N, 4)),
                    s=rng.uniform(0.1, 1, (N, 9)), y=rng.uniform(0.1, 1, (N, 9)), mu=1e-7, cost=1.0,
                    max_violation=0.0, iterations=3, kkt_error=1e-8, solve_time_s=1e-3)
    w = shifted_warm_start(res, 0.01, 0.05, mu_floor=1e-4)
    for name in ("U", "s", "y"):
        Z = getattr(res, name)
        exp = 0.8 * Z + 0.2 * np.vstack([Z[1:], Z[-1:]])
        np.testing.assert_allclose(getattr(w, name), exp, rtol=1e-13, atol=1e-14, err_msg=f"warm {name}, 0.2 knot")
    assert w.mu == 1e-4, f"mu must be floored to 1e-4, got {w.mu}"
    w0 = shifted_warm_start(res, 0.0, 0.05, mu_floor=1e-9)
    np.testing.assert_array_equal(w0.U, res.U, err_msg="zero elapsed time: identity")
    assert w0.mu == 1e-7
    assert shifted_warm_start(res, 0.0, 0.05, mu_floor=1e-4, mu_cap=1e-5).mu == 1e-5
    np.testing.assert_allclose(shifted_warm_start(res, 0.05, 0.05).U, np.vstack([res.U[1:], res.U[-1:]]), rtol=0,
                               atol=1e-14, err_msg="a full knot of elapsed time")
    assert np.all(w.U >= 0) and np.all(w.U <= 20), "interpolation of box-feasible inputs stays in the box"
    with pytest.raises(ValueError, match="elapsed time must be >= 0"):
        shifted_warm_start(res, -0.01, 0.05)
    assert w.K is None  # a result without gains
    # the gains of the next solve's first optimality test (E7) are shifted like the inputs, and
    # dropped when not finite; the compiled shift equals shift_array (also past the horizon)
    res.K = rng.normal(size=(N, 4, 12))
    for elapsed in (0.01, 0.137, 0.96, 1.5):
        wk = shifted_warm_start(res, elapsed, 0.05)
        for name in ("U", "s", "y"):
            np.testing.assert_array_equal(getattr(wk, name), shift_array(getattr(res, name), elapsed / 0.05))
        np.testing.assert_array_equal(wk.K, shift_array(res.K.reshape(N, -1), elapsed / 0.05).reshape(N, 4, 12))
    res.K[7, 2, 3] = np.inf
    assert shifted_warm_start(res, 0.01, 0.05).K is None


# ---------------------------------------------------------------- non-finite guard
@pytest.mark.timeout(120)
@pytest.mark.parametrize("distance", [1e200, 1e120])
def test_far_reference_fails_instead_of_looping(distance):
    """A reference so far away that the cost overflows (1e200 m: J = inf) or the barrier/step does
    (1e120 m) gives status failed after at most one iteration; before the guard the barrier update
    mu <- min(0.2 mu, mu^1.2) kept mu = inf and the solve never returned."""
    ocp = QuadrotorOcp(x0=hover_state((0.0, 0.0, 1.0)), p_ref=np.array([distance, 0.0, 1.0]),
                       obstacles=(SPHERE_B2,))
    res = IpddpSolver().solve(ocp)
    assert res.status == "failed", f"distance {distance:g}: status {res.status}"
    assert res.iterations <= 1 and "finite" in res.message, res.message
