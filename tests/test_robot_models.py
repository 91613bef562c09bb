"""Model interface and MultibodyPlant models: the Protocol on every model, the quadrotor from a
URDF against the analytic quadrotor, Jacobians against finite differences and the generated
analytic Jacobians against the complex step on three robots, the
symbolic dynamics against Drake's own time derivatives, whole solves of the reference path
against the compiled one, and the generic NDOB converging on the cart-pole and the acrobot."""
import numpy as np
import pytest
from pydrake.common import FindResourceOrThrow

from dampc_drake.core.solver.generic_ocp import ManifoldOcp, QuadrotorTrackingCost, TrackingCost
from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver
from dampc_drake.core.solver.ipddp_reference import GenericOcp
from dampc_drake.core.model.lie import quat_exp
from dampc_drake.core.estimation.ndob import NdobParams
from dampc_drake.core.estimation.ndob_generic import EulerLagrangeNdob
from dampc_drake.core.solver.ocp import QuadrotorOcp
from dampc_drake.core.solver.ocp_model import OcpModel
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.models.mbp_model import euclidean_model, free_body_model, load_plant, ndob_dynamics
from dampc_drake.robots.catalog import QUADROTOR_URDF

P = QuadrotorParams()
CART_POLE = FindResourceOrThrow("drake/examples/multibody/cart_pole/cart_pole.sdf")
ACROBOT = FindResourceOrThrow("drake/examples/acrobot/Acrobot.urdf")


@pytest.fixture(scope="module")
def quad():
    return free_body_model(load_plant(QUADROTOR_URDF), P.allocation, np.full(4, P.u_min), np.full(4, P.u_max))


@pytest.fixture(scope="module")
def cart_pole():
    plant = load_plant(CART_POLE)
    return plant, euclidean_model(plant, [-20.0], [20.0], ["CartSlider"])


@pytest.fixture(scope="module")
def acrobot():
    plant = load_plant(ACROBOT)
    return plant, euclidean_model(plant, [-10.0], [10.0], ["elbow"])


def _random_quad_state(rng):
    x = np.zeros(13)
    x[:3] = rng.normal(size=3)
    x[3:7] = quat_exp(rng.normal(0.0, 0.6, 3))
    x[7:10] = rng.normal(size=3)
    x[10:] = rng.normal(size=3)
    return x


def test_every_model_implements_the_protocol(quad, cart_pole):
    qo = QuadrotorOcp(x0=hover_state((1.0, 0.0, 1.0)), p_ref=np.zeros(3))
    go = GenericOcp(step=lambda x, u: x + u, jac=lambda x, u: (np.eye(1), np.eye(1)), x0=np.zeros(1), N=3,
                    Q=np.eye(1), R=np.eye(1), QN=np.eye(1), x_ref=np.zeros(1), u_ref=np.zeros(1))
    _, cp = cart_pole
    mo = ManifoldOcp(cp, np.zeros(4), 10, 0.02, TrackingCost(cp, np.zeros(4), np.zeros(1), np.ones(4), [0.1],
                                                                np.ones(4), 10, 0.02))
    for ocp in (qo, go, mo):
        assert isinstance(ocp, OcpModel), f"{type(ocp).__name__} does not implement OcpModel"


def test_quadrotor_urdf_matches_analytic_step_and_jacobians(quad):
    assert quad.mass == P.mass and np.allclose(quad.J, P.J, rtol=0, atol=1e-15), (quad.mass, quad.J)
    qm = QuadrotorModel(P)
    rng = np.random.default_rng(12)
    worst = 0.0
    for _ in range(20):
        x = _random_quad_state(rng)
        u = rng.uniform(1.0, 9.0, 4)
        d = rng.normal(0.0, 2.0, 6)
        xa, Aa, Ba, Da = qm.step_jac(x, u, 0.05, d_W=d)
        xg, Ag, Bg, Dg = quad.step_jacobians(x, u, 0.05, d)
        for a, g in ((xa, xg), (Aa, Ag), (Ba, Bg), (Da, Dg)):
            worst = max(worst, float(np.max(np.abs(a - g))))
    assert worst <= 1e-9, f"generic (URDF) vs analytic quadrotor: max difference {worst:.3g}"


def _fd_step_jacobians(model, x, u, dt, h=1e-6):
    ndx = model.ndx
    A = np.empty((ndx, ndx)); B = np.empty((ndx, model.nu))
    x1 = model.step(x, u, dt)
    for j in range(ndx):
        e = np.zeros(ndx); e[j] = h
        A[:, j] = (model.difference(x1, model.step(model.integrate(x, e), u, dt))
                   - model.difference(x1, model.step(model.integrate(x, -e), u, dt))) / (2 * h)
    for j in range(model.nu):
        e = np.zeros(model.nu); e[j] = h
        B[:, j] = (model.difference(x1, model.step(x, u + e, dt)) - model.difference(x1, model.step(x, u - e, dt))) / (2 * h)
    return A, B


@pytest.mark.parametrize("robot", ["quad", "cart_pole", "acrobot"])
def test_jacobians_match_finite_differences(robot, request):
    fx = request.getfixturevalue(robot)
    model = fx if robot == "quad" else fx[1]
    rng = np.random.default_rng(3)
    for _ in range(5):
        if robot == "quad":
            x, u = _random_quad_state(rng), rng.uniform(1.0, 9.0, 4)
        else:
            x, u = rng.normal(0.0, 1.0, model.nx), rng.normal(0.0, 2.0, model.nu)
        _, A, B, _ = model.step_jacobians(x, u, 0.02)
        Af, Bf = _fd_step_jacobians(model, x, u, 0.02)
        assert np.max(np.abs(A - Af)) < 1e-6 * max(1.0, np.max(np.abs(A))), f"{robot}: A vs FD {np.max(np.abs(A - Af)):.3g}"
        assert np.max(np.abs(B - Bf)) < 1e-6 * max(1.0, np.max(np.abs(B))), f"{robot}: B vs FD {np.max(np.abs(B - Bf)):.3g}"


@pytest.mark.parametrize("robot", ["quad", "cart_pole", "acrobot"])
def test_analytic_jacobians_equal_complex_step(robot, request):
    """The generated real-arithmetic Jacobians of f (Drake's symbolic derivatives for the Euclidean
    robots, the written-out free-body ones) against the complex step through the same f, at random
    states (quaternions of norm 0.8-1.2: f is used off the unit sphere inside RK4)."""
    fx = request.getfixturevalue(robot)
    model = fx if robot == "quad" else fx[1]
    rng = np.random.default_rng(11)
    for _ in range(10):
        if robot == "quad":
            x, u = _random_quad_state(rng), rng.uniform(1.0, 9.0, 4)
            x[3:7] *= rng.uniform(0.8, 1.2)
        else:
            x, u = rng.normal(0.0, 1.0, model.nx), rng.normal(0.0, 2.0, model.nu)
        d = rng.normal(0.0, 1.0, model.nd)
        ana, cs = model.continuous_jacobians(x, u, d), model.complex_step_jacobians(x, u, d)
        for name, a, c in zip(("x_dot", "Fx", "Fu", "Fd"), ana, cs):
            err = float(np.max(np.abs(a - c)))
            assert err <= 1e-12 * max(1.0, float(np.max(np.abs(c)))), f"{robot}: {name} analytic vs complex step {err:.3g}"
        np.testing.assert_array_equal(ana[0], model.continuous(x, u, d))


def test_array_elimination_path_is_bit_identical_to_unrolled(acrobot):
    """Above ``UNROLL_MAX_NV`` velocities the generated code solves with arrays (``_factor_spd``,
    ``_solve_factored``) instead of scalar locals: the same operations in the same order, so the
    acrobot's f and Jacobians from the array path equal the model's bit for bit."""
    from dampc_drake.models.mbp_model import compile_source, euclidean_jacobian_source, euclidean_source

    plant, model = acrobot
    f = compile_source(euclidean_source(plant, model.B, unroll=False))
    fjac = compile_source(euclidean_jacobian_source(plant, model.B, unroll=False), "fjac")
    rng = np.random.default_rng(4)
    for _ in range(5):
        x, u, d = rng.normal(size=4), rng.normal(size=1), rng.normal(size=2)
        np.testing.assert_array_equal(f(x, u, d), model.continuous(x, u, d))
        for a, b in zip(fjac(x, u, d, True), model.continuous_jacobians(x, u, d)):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("robot", ["cart_pole", "acrobot"])
def test_symbolic_dynamics_equal_drake_time_derivatives(robot, request):
    plant, model = request.getfixturevalue(robot)
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    for _ in range(5):
        x, u, d = rng.normal(size=4), rng.normal(size=1), rng.normal(size=2)
        plant.SetPositionsAndVelocities(ctx, x)
        plant.get_actuation_input_port().FixValue(ctx, u)
        plant.get_applied_generalized_force_input_port().FixValue(ctx, d)
        ref = plant.EvalTimeDerivatives(ctx).CopyToVector()
        np.testing.assert_allclose(model.continuous(x, u, d), ref, rtol=0, atol=1e-10, err_msg=robot)


def _cart_pole_ocp(model, N=20):
    x_up = np.array([0.0, np.pi, 0.0, 0.0])
    cost = TrackingCost(model, x_up, np.zeros(1), [10.0, 50.0, 1.0, 1.0], [0.05], [100.0, 500.0, 10.0, 10.0], N, 0.05)
    return ManifoldOcp(model, np.array([0.1, np.pi - 0.3, 0.0, 0.2]), N, 0.05, cost, u_guess=np.zeros((N, 1)))


def test_reference_path_whole_solve_equals_compiled(cart_pole):
    _, model = cart_pole
    fast = IpddpSolver(IpddpOptions(tol=1e-8)).solve(_cart_pole_ocp(model))
    ref = IpddpSolver(IpddpOptions(tol=1e-8, reference=True)).solve(_cart_pole_ocp(model))
    assert fast.status == ref.status == "converged", (fast.status, ref.status, fast.message, ref.message)
    assert fast.iterations == ref.iterations, (fast.iterations, ref.iterations)
    np.testing.assert_allclose(ref.U, fast.U, rtol=0, atol=1e-8, err_msg="cart-pole: reference vs compiled inputs")
    np.testing.assert_allclose(ref.cost, fast.cost, rtol=1e-10, err_msg="cart-pole: reference vs compiled cost")


def test_generic_quadrotor_solve_equals_analytic(quad):
    qo = QuadrotorOcp(x0=hover_state((1.0, 0.0, 1.0)), p_ref=np.array([0.0, 0.0, 0.5]))
    go = ManifoldOcp(quad, qo.x0, qo.N, qo.dt, QuadrotorTrackingCost(qo.p_ref, qo.v_ref, qo.u_ref, qo.weights, qo.N, qo.dt),
                     u_guess=qo.hover_guess())
    r1, r2 = IpddpSolver().solve(qo), IpddpSolver().solve(go)
    assert r1.status == r2.status == "converged" and r1.iterations == r2.iterations, (r1.status, r2.status)
    assert abs(r1.cost - r2.cost) <= 1e-9 * r1.cost, (r1.cost, r2.cost)
    assert np.max(np.abs(r1.X - r2.X)) <= 1e-9


def test_generic_ndob_converges_cart_pole(cart_pole):
    """Plant = the model's own RK4 at 1 kHz, pole released upright, a constant 0.3 N m on the pole
    joint, u = 0; the NDOB (eq. 13-18) estimate must reach d within 0.4 s."""
    plant, model = cart_pole
    ndob = EulerLagrangeNdob(ndob_dynamics(plant, model.B), NdobParams(K=(1.0, 1.0), kp=4.0, gamma2=0.02, dt=1e-3))
    d = np.array([0.0, 0.3])
    x = np.array([0.0, np.pi, 0.0, 0.0])
    xn, dh = ndob.initial(x)
    u = np.zeros(1)
    for _ in range(400):
        x = model.step(x, u, 1e-3, d)
        xn, dh = ndob.update(xn, dh, x, u)
    assert np.max(np.abs(dh - d)) < 0.05 * np.max(np.abs(d)), f"cart-pole: d_hat {dh} vs d {d}"


def test_generic_ndob_acrobot_settles_at_its_gravity_offset(acrobot):
    """Acrobot hanging, 0.4 N m on the passive shoulder, u = 0, 4 s. The estimate settles, but not
    at d: at rest eq. 18 gives d_hat = -K_gamma kp e with e = q_n - q_r != 0, and the nominal model
    sits at q_n, so d_hat = d + g(q_n) - g(q_r) (about 10 % off here: gravity stiffness ~20 N m/rad
    against K_gamma kp = 204). The test checks that relation, which is a property of the observer."""
    plant, model = acrobot
    dyn = ndob_dynamics(plant, model.B)
    ndob = EulerLagrangeNdob(dyn, NdobParams(K=(1.0, 1.0), kp=4.0, gamma2=0.02, dt=1e-3))
    d = np.array([0.4, 0.0])
    x = np.zeros(4)
    xn, dh = ndob.initial(x)
    u = np.zeros(1)
    hist = []
    for _ in range(4000):
        x = model.step(x, u, 1e-3, d)
        xn, dh = ndob.update(xn, dh, x, u)
        hist.append(dh)
    hist = np.array(hist)
    assert np.ptp(hist[-500:], axis=0).max() < 2e-3, f"estimate not settled: {np.ptp(hist[-500:], axis=0)}"
    predicted = d + dyn.bias(xn[:2], np.zeros(2)) - dyn.bias(x[:2], np.zeros(2))
    assert np.max(np.abs(dh - predicted)) < 0.02 * 0.4, f"d_hat {dh} vs d + g(q_n) - g(q_r) = {predicted}"
    assert np.max(np.abs(dh - d)) > 0.02, "the offset should be visible (else this test shows nothing)"


def test_generic_quadrotor_closed_loop_scenario1_matches_analytic():
    """Scenario 1 (paper Fig. 6-8, shortened by ``Scenario.fast``), DA-MPC with its NDOB and the
    body-frame held estimate (eq. 37b): the closed loop with the OCP built on the URDF free body
    (``core.control.generic_quadrotor``) flies the analytic loop's path to within 1 mm."""
    from dampc_drake.builtin_scenarios import SCENARIO1
    from dampc_drake.closed_loop import simulate
    from dampc_drake.core.control.generic_quadrotor import GenericQuadrotorController

    sc = SCENARIO1.fast()
    ana = simulate(sc, "da-mpc")
    gen = simulate(sc, "da-mpc", controller_cls=GenericQuadrotorController)
    assert ana["x_real"].shape == gen["x_real"].shape
    dp = np.max(np.abs(ana["x_real"][:, :3] - gen["x_real"][:, :3]))
    assert dp <= 1e-3, f"generic vs analytic closed loop: max position difference {dp:.3g} m"
    moved = np.max(np.linalg.norm(ana["x_real"][:, :3] - ana["x_real"][0, :3], axis=1))
    assert moved > 0.1, f"the vehicle should fly towards p_des (moved {moved:.3g} m)"
    assert not np.any(gen["solver_status"] == 3), "generic path: failed solves"
    assert np.array_equal(ana["solver_iterations"], gen["solver_iterations"]), "iteration counts differ"


def test_robot_kernels_are_one_generated_module_per_robot(cart_pole, acrobot):
    """Two models of the same robot share one generated kernel module (``core.model.generic_model.
    cached_kernels``, compiled once per machine); another robot gets its own."""
    from pathlib import Path

    from dampc_drake.core.model.generic_model import kernel_cache_dir

    plant, model = cart_pole
    again = euclidean_model(plant, [-1.0], [1.0], ["CartSlider"])
    assert again.kern is model.kern and again.f is model.kern.f
    assert acrobot[1].kern is not model.kern
    path = Path(model.kern.__file__)
    assert path.is_file() and path.parent == kernel_cache_dir(), path
    x, u = np.array([0.1, 3.0, 0.2, -0.1]), np.array([1.5])
    np.testing.assert_array_equal(again.step(x, u, 0.02), model.step(x, u, 0.02))
