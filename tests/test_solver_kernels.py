"""The allocation-free helpers of the solver's fast path give the same numbers as the readable
functions they replace (``core/solver/ipddp_kernels.py``, ``core/model/quadrotor.py``,
``core/solver/ocp.py``)."""
import numpy as np

from dampc_drake.core.model import quadrotor as quad
from dampc_drake.core.model.lie import quat_to_rot, state_difference
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.solver import ipddp_kernels as kern
from dampc_drake.core.solver.ocp import DEFAULT_PARAMS, ObstacleConstraint, QuadrotorOcp, relaxation_profile


def _random_state(rng, scale=1.0):
    x = rng.normal(size=13) * scale
    x[3:7] /= np.linalg.norm(x[3:7])
    return x


def test_state_difference_into_is_bitwise_state_difference():
    rng = np.random.default_rng(3)
    out = np.empty(12)
    for _ in range(500):
        a = _random_state(rng)
        b = a + rng.normal(size=13) * 10.0 ** rng.uniform(-12, 0)
        b[3:7] /= np.linalg.norm(b[3:7])
        if rng.random() < 0.2:
            b[3:7] *= -1.0  # the double cover: the shortest rotation is taken
        kern._state_difference_into(a, b, out)
        np.testing.assert_array_equal(out, state_difference(a, b))


def test_step_into_matches_step_and_reuses_scratch():
    """The RK4 step into a reused scratch equals the allocating ``step`` (and ``_cont`` writes the
    rotation it used)."""
    P = QuadrotorParams()
    arr = quad.model_arrays(P)
    rng = np.random.default_rng(4)
    w = np.full((5, 13), np.nan)  # stale scratch must not leak into the result
    out = np.empty(13)
    for _ in range(50):
        x = _random_state(rng, 0.5)
        u = rng.uniform(P.u_min, P.u_max, 4)
        dW, dB = rng.normal(size=6), rng.normal(size=6)
        quad._step_into(x, u, dW, dB, 0.05, *arr, out, w)
        np.testing.assert_array_equal(out, quad.step(x, u, dW, dB, 0.05, *arr))
        R, xd = np.empty((3, 3)), np.empty(13)
        quad._cont(x, u, dW, dB, *arr, R, xd)
        np.testing.assert_allclose(R, quat_to_rot(x[3:7]), rtol=0, atol=1e-14)
        np.testing.assert_array_equal(xd, quad.continuous(x, u, dW, dB, *arr))


def test_step_jacobians_with_a_used_workspace_equal_a_fresh_one():
    """The stage-derivative buffers are zeroed once per workspace (their written pattern is fixed):
    Jacobians taken with a workspace used at other states equal those of a fresh workspace."""
    P = QuadrotorParams()
    arr = quad.model_arrays(P)
    m, g, J, Jinv, Bal = arr
    G = quad.input_matrix(m, Jinv, Bal)
    rng = np.random.default_rng(5)
    used = quad._jac_workspace(4, True)
    for _ in range(20):
        x = _random_state(rng, 0.5)
        u = rng.uniform(P.u_min, P.u_max, 4)
        dW, dB = rng.normal(size=6), rng.normal(size=6)
        outs = []
        for ws in (used, quad._jac_workspace(4, True)):
            xn, A, Bu, Bd = np.empty(13), np.empty((12, 12)), np.empty((12, 4)), np.empty((12, 6))
            quad._step_jac_into(x, u, dW, dB, 0.05, m, g, J, Jinv, Bal, G, xn, A, Bu, Bd, True, ws)
            outs.append((xn, A, Bu, Bd))
        for a, b in zip(*outs):
            np.testing.assert_array_equal(a, b)
        # and the Jacobian is the derivative of the step (central differences on the input)
        eps = 1e-6
        fd = np.empty((12, 4))
        for j in range(4):
            e = np.zeros(4); e[j] = eps
            fd[:, j] = state_difference(quad.step(x, u - e, dW, dB, 0.05, *arr),
                                        quad.step(x, u + e, dW, dB, 0.05, *arr)) / (2 * eps)
        np.testing.assert_allclose(outs[0][2], fd, rtol=1e-5, atol=1e-7)


def test_default_params_are_shared_and_equal_to_a_fresh_instance():
    a = QuadrotorOcp(x0=hover_state((1.0, 0.0, 1.0)), p_ref=np.zeros(3))
    b = QuadrotorOcp(x0=hover_state((0.0, 0.0, 1.0)), p_ref=np.zeros(3))
    assert a.params is b.params is DEFAULT_PARAMS
    assert DEFAULT_PARAMS == QuadrotorParams()
    assert a.relax.shape == (a.N, 0)
    np.testing.assert_array_equal(a.u_ref, np.full((a.N, 4), QuadrotorParams().hover_thrust))
    assert a.p_ref.flags.c_contiguous and a.p_ref.flags.writeable


def test_relaxation_profile_still_relaxes_a_violated_obstacle_only():
    x0 = hover_state((0.0, 0.0, 1.0))
    x0[7:10] = (0.5, 0.0, 0.0)  # body = world here: moving towards +x
    inside = ObstacleConstraint("sphere", (0.1, 0.0, 1.0), 0.2)
    clear = ObstacleConstraint("sphere", (3.0, 0.0, 1.0), 0.2)
    prof = relaxation_profile(x0, (clear, inside), 20, 0.05)
    assert np.all(prof[0] == 0.0)
    v0 = 0.2 - 0.1
    assert abs(prof[1, 0] - v0) < 1e-12
    assert prof[1, 1] > v0 + 0.5 * 0.1  # the inward speed adds its dead-time travel to the amplitude
