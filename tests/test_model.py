"""Nominal quadrotor model: exact RK4 Jacobians vs central differences on the manifold; parameter checks."""
import numpy as np
import pytest

from dampc_drake.core.model.lie import quat_exp, state_difference, state_integrate
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.model.quadrotor import QuadrotorModel

EPS = 1e-6


def _random_case(rng, params):
    x = np.empty(13)
    x[:3] = rng.normal(0.0, 2.0, 3)
    q = rng.normal(size=4)
    x[3:7] = q / np.linalg.norm(q)
    x[7:10] = rng.normal(0.0, 1.0, 3)
    x[10:13] = rng.normal(0.0, 2.0, 3)
    u = rng.uniform(params.u_min, params.u_max, 4)
    d_W = np.concatenate([rng.normal(0.0, 2.0, 3), rng.normal(0.0, 0.2, 3)])
    return x, u, d_W


def _fd_jacobians(model, x, u, d_W, dt):
    """Central differences of the step in tangent coordinates (x ⊕ dx, output x_next ⊖ ...)."""
    xn = model.step(x, u, dt, d_W=d_W)

    def diff(xa, xb):  # (xa ⊖ xn) - (xb ⊖ xn)
        return state_difference(xn, xa) - state_difference(xn, xb)

    A = np.empty((12, 12))
    for j in range(12):
        e = np.zeros(12)
        e[j] = EPS
        A[:, j] = diff(model.step(state_integrate(x, e), u, dt, d_W=d_W),
                       model.step(state_integrate(x, -e), u, dt, d_W=d_W)) / (2 * EPS)
    Bu = np.empty((12, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = EPS
        Bu[:, j] = diff(model.step(x, u + e, dt, d_W=d_W), model.step(x, u - e, dt, d_W=d_W)) / (2 * EPS)
    Bd = np.empty((12, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = EPS
        Bd[:, j] = diff(model.step(x, u, dt, d_W=d_W + e), model.step(x, u, dt, d_W=d_W - e)) / (2 * EPS)
    return xn, A, Bu, Bd


def _rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-12)


@pytest.mark.parametrize("dt", [1e-3, 0.05])
def test_step_jacobians_match_central_differences(dt):
    params = QuadrotorParams()
    model = QuadrotorModel(params)
    rng = np.random.default_rng(12345)
    for trial in range(10):
        x, u, d_W = _random_case(rng, params)
        xn, A, Bu, Bd = model.step_jac(x, u, dt, d_W=d_W)
        xn_fd, A_fd, Bu_fd, Bd_fd = _fd_jacobians(model, x, u, d_W, dt)
        info = f"trial {trial}, dt={dt}, x={x}, u={u}, d_W={d_W}"
        np.testing.assert_allclose(xn, xn_fd, rtol=0, atol=1e-12, err_msg="x_next of step_jac vs step, " + info)
        for name, J, J_fd in (("A", A, A_fd), ("Bu", Bu, Bu_fd), ("Bd", Bd, Bd_fd)):
            assert _rel(J, J_fd) < 1e-5, f"{name}: relative error {_rel(J, J_fd):.2e} >= 1e-5, {info}"


def test_linearize_batch_matches_step_jac():
    params = QuadrotorParams()
    model = QuadrotorModel(params)
    rng = np.random.default_rng(7)
    N, dt = 20, 0.05
    U = rng.uniform(4.0, 7.0, (N, 4))
    X = model.rollout(hover_state((0.0, 0.0, 1.0)), U, dt)
    A, B = model.linearize(X, U, dt)
    assert A.shape == (N, 12, 12) and B.shape == (N, 12, 4)
    for k in range(N):
        _, Ak, Bk, _ = model.step_jac(X[k], U[k], dt)
        np.testing.assert_allclose(A[k], Ak, rtol=1e-12, atol=1e-12, err_msg=f"linearize A at knot {k}")
        np.testing.assert_allclose(B[k], Bk, rtol=1e-12, atol=1e-12, err_msg=f"linearize B at knot {k}")


@pytest.mark.parametrize("dt", [1e-3, 0.05])
def test_step_vjp_equals_transposed_linearisation(dt):
    """``step_vjp`` (reverse mode through the RK4 stages, no Jacobian formed) gives A^T w and B^T w
    of ``linearize`` to round-off, on random states, inputs, both disturbances and adjoints w."""
    from dampc_drake.core.model.quadrotor import linearize, model_arrays, step_vjp

    params = QuadrotorParams()
    arr = model_arrays(params)
    rng = np.random.default_rng(2024)
    for trial in range(40):
        x, u, d_W = _random_case(rng, params)
        x[7:] += rng.normal(size=6)  # fast body rates and velocities: every block of F contributes
        d_B = rng.normal(size=6)
        w = rng.normal(size=12) * 10.0 ** rng.uniform(-3, 3, 12)
        A, B = linearize(x[None].copy(), u[None].copy(), d_W, d_B, dt, *arr)
        ATw, BTw = step_vjp(x, u, d_W, d_B, dt, *arr, w)
        for name, got, want in (("A^T w", ATw, A[0].T @ w), ("B^T w", BTw, B[0].T @ w)):
            scale = np.abs(A[0] if name == "A^T w" else B[0]).T @ np.abs(w)  # round-off scale of each entry
            assert np.all(np.abs(got - want) <= 1e-13 * scale), \
                f"{name}, trial {trial}, dt={dt}: max error {np.max(np.abs(got - want) / scale):.2e} relative"


def test_world_wrench_equals_rotated_body_wrench():
    """d_W and d_B = (R^T f_W, R^T tau_W) give the same dynamics (the NDOB's disturbance coordinates)."""
    from dampc_drake.core.model.lie import quat_to_rot

    model = QuadrotorModel(QuadrotorParams())
    rng = np.random.default_rng(3)
    x, u, d_W = _random_case(rng, model.params)
    R = quat_to_rot(x[3:7])
    d_B = np.concatenate([R.T @ d_W[:3], R.T @ d_W[3:]])
    np.testing.assert_allclose(model.continuous(x, u, d_W=d_W), model.continuous(x, u, d_B=d_B),
                               rtol=1e-12, atol=1e-12, err_msg="world vs body disturbance wrench")


def test_hover_is_equilibrium():
    model = QuadrotorModel(QuadrotorParams())
    u = np.full(4, model.params.hover_thrust)
    xd = model.continuous(hover_state((1.0, 2.0, 3.0)), u)
    np.testing.assert_allclose(xd, np.zeros(13), atol=1e-12, err_msg="hover thrust must give x_dot = 0")


@pytest.mark.parametrize("bad, match", [
    (dict(mass=-2.18), "-2.18"),
    (dict(mass=float("nan")), "nan"),
    (dict(inertia=(0.0406, -0.0416, 0.0813)), "-0.0416"),
    (dict(inertia=((0.04, 0.1, 0.0), (0.1, 0.04, 0.0), (0.0, 0.0, 0.08))), "positive definite"),
    (dict(kappa=0.0), "kappa"),
    (dict(u_min=5.0, u_max=1.0), "u_min=5.0"),
])
def test_bad_params_raise_naming_value(bad, match):
    with pytest.raises(ValueError, match=match):
        QuadrotorParams(**bad)


def test_bad_model_input_raises():
    model = QuadrotorModel(QuadrotorParams())
    with pytest.raises(ValueError, match="shape"):
        model.step(hover_state(), np.zeros(3), 0.01)
    with pytest.raises(ValueError, match="shape"):
        model.step(hover_state(), np.zeros(4), 0.01, d_W=np.zeros(5))


def test_quaternion_stays_unit():
    model = QuadrotorModel(QuadrotorParams())
    x = hover_state()
    x[3:7] = quat_exp(np.array([0.3, -0.2, 0.1]))
    x[10:] = [3.0, -2.0, 1.0]
    X = model.rollout(x, np.full((200, 4), 6.0), 0.05)
    np.testing.assert_allclose(np.linalg.norm(X[:, 3:7], axis=1), 1.0, atol=1e-12,
                               err_msg="quaternion norm after RK4 steps")


def test_linearize_equals_the_step_jacobians_bit_for_bit():
    """``linearize`` (four-rotor stage products by ``quadrotor._mm13x16``, rows in registers) and
    ``step_jac`` (with the disturbance columns: the general ``_mm``) add the same products in the
    same order, so their A and B agree bit for bit, on random states (exact zeros among the body
    rates: the skipped terms), inputs, held wrenches and step sizes over many magnitudes."""
    from dampc_drake.core.model import quadrotor as qm

    P = QuadrotorParams()
    arr = qm.model_arrays(P)
    rng = np.random.default_rng(5)
    for trial in range(60):
        n = 8
        scale = 10.0 ** rng.uniform(-3, 2)
        X = rng.normal(size=(n + 1, 13))
        X[:, :3] *= 10.0 * scale
        X[:, 3:7] /= np.linalg.norm(X[:, 3:7], axis=1)[:, None]
        X[:, 7:] *= scale * 10.0 ** rng.uniform(-6, 1, size=(n + 1, 1))
        X[rng.uniform(size=n + 1) < 0.2, 10:13] = 0.0
        U = P.hover_thrust * (1.0 + 0.5 * rng.normal(size=(n, 4)))
        dW = rng.normal(size=6) * (0.0 if trial % 3 == 0 else 10.0 ** rng.uniform(-3, 1))
        dB = rng.normal(size=6) * (0.0 if trial % 2 == 0 else 0.1)
        dt = float(rng.choice([0.002, 0.02, 0.05]))
        A, B = qm.linearize(X, U, dW, dB, dt, *arr)
        for k in range(n):
            _, Ak, Bk, _ = qm.step_jac(X[k].copy(), U[k].copy(), dW, dB, dt, *arr)
            assert A[k].tobytes() == Ak.tobytes() and B[k].tobytes() == Bk.tobytes(), (trial, k)
