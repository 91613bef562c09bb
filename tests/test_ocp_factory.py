"""The MPC tick's fast paths (core/solver/ocp.py ``QuadrotorOcpFactory``, core/solver/quadrotor_eval.py
``QuadrotorKernels.for_problem``, core/control/mpc.py ``_clipped_row`` / ``_start_ok``,
core/solver/warmstart.py ``shifted_warm_start``): the same numbers, bit for bit, as the validated
constructors and numpy calls they replace, and the same errors for bad data."""
import numpy as np
import pytest

from dampc_drake.core.control.mpc import MpcController, MpcSettings, _clipped_row, _start_ok, _usable_state
from dampc_drake.core.model.params import QuadrotorParams
from dampc_drake.core.profiles import CircleReference, PiecewiseConstantReference
from dampc_drake.core.solver.ocp import ObstacleConstraint, QuadrotorOcp, QuadrotorOcpFactory
from dampc_drake.core.solver.ocp_model import Gains
from dampc_drake.core.solver.warmstart import shift_array, shifted_warm_start
from dampc_drake.core.solver.ocp import OcpResult

P = QuadrotorParams()
OBS = (ObstacleConstraint("sphere", (1.0, 0.2, 1.0), 0.3, 0.1), ObstacleConstraint("cylinder", (0.0, 1.0, 0.0), 0.2))
FIELDS = ("x0", "p_ref", "v_ref", "u_ref", "d_W", "d_B", "relax", "q_ref", "N", "dt", "obstacles", "intersample",
          "intersample_method", "recover", "params", "weights")


def _case(rng, N):
    x0 = np.concatenate([rng.normal(size=3), rng.normal(size=4), rng.normal(size=6)])
    x0[3:7] *= rng.uniform(0.6, 1.9) / np.linalg.norm(x0[3:7])  # not unit: both normalise it
    return x0, rng.normal(size=(N + 1, 3)), rng.normal(size=(N + 1, 3)), rng.normal(size=6)


def _same(a, b):
    for f in FIELDS:
        va, vb = getattr(a, f), getattr(b, f)
        if isinstance(va, np.ndarray) or isinstance(vb, np.ndarray):
            assert isinstance(va, np.ndarray) and isinstance(vb, np.ndarray), f
            assert va.dtype == vb.dtype and va.shape == vb.shape and va.flags.c_contiguous, f
            assert np.array_equal(va, vb), f
        else:
            assert va == vb, f
    assert a.nc == b.nc and a.chord_code == b.chord_code


@pytest.mark.parametrize("obstacles,intersample,method", [((), False, "midpoint"), (OBS, False, "midpoint"),
                                                          (OBS, True, "midpoint"), (OBS, True, "segment")])
def test_factory_problems_equal_the_validated_constructor_bit_for_bit(obstacles, intersample, method):
    rng = np.random.default_rng(3)
    N, dt = 12, 0.05
    fac = QuadrotorOcpFactory(N, dt, P, MpcSettings().weights, obstacles, intersample, method)
    static = dict(N=N, dt=dt, params=P, weights=MpcSettings().weights, obstacles=obstacles, intersample=intersample,
                  intersample_method=method)
    U = P.hover_thrust + rng.normal(scale=0.3, size=(N, 4))
    for trial in range(6):
        x0, p, v, d = _case(rng, N)
        kw = dict(x0=x0, p_ref=p, v_ref=None if trial % 3 == 0 else v,
                  d_W=d if trial % 3 == 1 else None, d_B=d if trial % 3 == 2 else None)
        if trial == 5:  # an attitude reference (yaw)
            yaw = rng.uniform(-1, 1, N + 1)
            kw["q_ref"] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
        a = fac.build(**kw, relax=fac.zero_relax)
        b = QuadrotorOcp(**kw, relax=np.zeros((N, len(obstacles))), **static)
        _same(a, b)
        assert not np.shares_memory(a.x0, x0)  # the start state is the problem's own copy
        # the compiled evaluations (the factory's kernels share the packed data, not the buffers)
        X = b.rollout(U)
        assert np.array_equal(a.rollout(U), X) and a.cost(X, U) == b.cost(X, U)
        assert np.array_equal(a.constraints(X, U), b.constraints(X, U))
        da, db = a.derivatives(X, U), b.derivatives(X, U)
        for f in da._fields:
            assert np.array_equal(getattr(da, f), getattr(db, f)), f
        s = np.full((N, a.nc), 0.1)
        y = np.full((N, a.nc), 0.2)
        K = rng.normal(scale=0.1, size=(N, 4, 12))
        ka, ea = a.optimality(X, U, s, y, 0.01, K)
        kb, eb = b.optimality(X, U, s, y, 0.01, K)
        assert ka == kb and np.array_equal(ea, eb)
        g = Gains(rng.normal(scale=0.01, size=(N, 4)), K, np.zeros((N, a.nc)), np.zeros((N, a.nc, 12)),
                  np.zeros((N, a.nc)), np.zeros((N, a.nc, 12)))
        fa, fb = a.forward(X, U, s, y, g, 0.5), b.forward(X, U, s, y, g, 0.5)
        assert fa[0] == fb[0] and all(np.array_equal(u, w) for u, w in zip(fa[1:], fb[1:]))


def test_factory_problems_have_their_own_buffers():
    """Two problems of one factory alive at once (as in tests/test_warm_start_feedback.py) do not
    share derivative buffers: evaluating the second leaves the first's untouched."""
    fac = QuadrotorOcpFactory(8, 0.05, P, MpcSettings().weights)
    x0 = np.array([0.0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    a, b = fac.build(x0, np.zeros((9, 3))), fac.build(x0, np.ones((9, 3)))
    U = np.full((8, 4), P.hover_thrust)
    da = a.derivatives(a.rollout(U), U)
    lx = da.lx.copy()
    b.derivatives(b.rollout(U), U)
    assert np.array_equal(da.lx, lx)


def test_factory_rejects_what_the_constructor_rejects():
    fac = QuadrotorOcpFactory(5, 0.05, P, MpcSettings().weights, OBS)
    x0 = np.array([0.0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    p = np.zeros((6, 3))
    bad = x0.copy()
    bad[3] = 3.0  # quaternion norm 3
    with pytest.raises(ValueError, match="quaternion"):
        fac.build(bad, p)
    with pytest.raises(ValueError, match="p_ref must be finite"):
        fac.build(x0, np.full((6, 3), np.nan))
    with pytest.raises(ValueError, match="d_B must be 6 finite"):
        fac.build(x0, p, d_B=np.array([0, 0, np.inf, 0, 0, 0]))
    with pytest.raises(ValueError, match="shape"):
        fac.build(x0, np.zeros((4, 3)))
    with pytest.raises(ValueError, match="relax"):
        fac.build(x0, p, relax=-np.ones((5, 2)))
    # a relaxation that is not the zeros: the validated constructor's copy of it
    r = np.full((5, 2), 0.01)
    assert np.array_equal(fac.build(x0, p, relax=r).relax, r)


def test_controller_problems_equal_the_constructor_for_the_references():
    """``MpcController.build_ocp`` (factory, direct reference evaluation) against the problem
    built from ``horizon_reference`` with ``QuadrotorOcp``: a set point without preview and a
    circle with preview, vanilla and DA (both held frames)."""
    x = np.array([0.9, 0.1, 1.1, 0.99, 0.05, -0.05, 0.1, 0.2, -0.1, 0.0, 0.1, -0.2, 0.05])
    d = np.array([0.5, -0.2, 1.0, 0.01, -0.02, 0.0])
    for ref, preview in ((PiecewiseConstantReference(times=(0.0, 0.5), positions=((0, 0, 1), (1, 0, 1))), False),
                         (CircleReference(), True)):
        for mode, frame in (("vanilla", "body"), ("da", "body"), ("da", "world")):
            c = MpcController(MpcSettings(mode=mode, held_frame=frame, preview=preview, obstacles=OBS[:1]), ref, P)
            for t in (0.0, 0.37, 0.6):
                a = c.build_ocp(x, t, d)
                Pr, V = c.horizon_reference(t)
                b = QuadrotorOcp(x0=x, p_ref=Pr, v_ref=V, N=c.settings.N, dt=c.settings.knot_dt, params=P,
                                 weights=c.settings.weights, d_W=a.d_W if frame == "world" else None,
                                 d_B=d if mode == "da" and frame == "body" else None, obstacles=c.obstacles,
                                 intersample=c.settings.intersample, intersample_method=c.settings.intersample_method,
                                 relax=np.zeros((c.settings.N, 1)))
                _same(a, b)


def test_compiled_clip_and_start_check_match_numpy():
    rng = np.random.default_rng(0)
    U = rng.uniform(-5.0, 25.0, size=(3, 4))
    U[0, :] = (-0.0, 0.0, 20.0, np.nan)  # signed zero at the lower bound, a tie at the upper, NaN
    for row in (U, U[1:], np.array([[0.0, -0.0, 7.5, 20.0 + 1e-15]])):
        row = np.ascontiguousarray(row)
        got, want = _clipped_row(row, 0.0, 20.0), np.clip(row[0], 0.0, 20.0)
        assert np.array_equal(got, want, equal_nan=True)
        assert np.array_equal(np.signbit(got), np.signbit(want))
    x = np.array([0.0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    for xv, dv in ((x, np.zeros(6)), (x, np.array([0, 0, 0, np.nan, 0, 0])), (x * 0.1, np.zeros(6)),
                   (np.where(np.arange(13) == 4, np.inf, x), np.zeros(6))):
        assert _start_ok(xv, dv) == (_usable_state(xv) and bool(np.all(np.isfinite(dv))))


def test_shifted_warm_start_equals_shift_array():
    """The compiled shift into preallocated arrays against ``shift_array`` (numpy), with and
    without gains, and a non-finite gain (dropped)."""
    rng = np.random.default_rng(1)
    N, nc = 10, 9
    for K in (None, rng.normal(size=(N, 4, 12)), np.full((N, 4, 12), np.nan)):
        res = OcpResult(status="converged", X=rng.normal(size=(N + 1, 13)), U=rng.normal(size=(N, 4)),
                        s=rng.uniform(size=(N, nc)), y=rng.uniform(size=(N, nc)), mu=1e-5, cost=1.0,
                        max_violation=0.0, iterations=1, kkt_error=0.0, solve_time_s=0.0, K=K)
        for el in (0.0, 0.002, 0.05, 0.137):
            w = shifted_warm_start(res, el, 0.05, mu_floor=1e-4)
            sh = el / 0.05
            for got, src in ((w.U, res.U), (w.s, res.s), (w.y, res.y)):
                assert np.array_equal(got, shift_array(src, sh))
            if K is None or not np.isfinite(K).all():
                assert w.K is None
            else:
                assert w.K.shape == K.shape and np.array_equal(w.K, shift_array(K.reshape(N, -1), sh).reshape(K.shape))
            assert w.mu == 1e-4


def test_start_state_normalisation_equals_the_constructor_on_random_states():
    """``_tick_data_ok`` normalises the quaternion as ``QuadrotorOcp.__post_init__`` does (the sum
    of squares in index order, each rounded, then one division per entry), so the two start
    states are equal bit for bit (checked on 20000 random states of various scales); numpy's
    ``q.dot(q)`` (BLAS, whose rounding depends on the host) agrees to round-off."""
    import math
    from dampc_drake.core.solver.ocp import _tick_data_ok

    rng = np.random.default_rng(7)
    p = np.zeros((3, 3))
    d = np.zeros(6)
    X = rng.normal(size=(20000, 13))
    X[:, 3:7] *= (rng.uniform(0.51, 1.99, size=20000) / np.linalg.norm(X[:, 3:7], axis=1))[:, None]
    for i, x0 in enumerate(X):
        x = x0.copy()
        assert _tick_data_ok(x, p, p, d)
        want = x0.copy()
        a, b, c, e = want[3:7].tolist()
        want[3:7] /= math.sqrt(a * a + b * b + c * c + e * e)
        assert np.array_equal(x, want)
        np.testing.assert_allclose(x[3:7], x0[3:7] / np.sqrt(x0[3:7].dot(x0[3:7])), rtol=5e-16, atol=0)
        if i < 300:  # the constructor itself (slower)
            assert np.array_equal(QuadrotorOcp(x0=x0, p_ref=np.zeros(3), N=2).x0, want)


def test_factory_problems_never_share_scratch_buffers():
    """Problems of one factory alive at the same time (and their ``Derivatives``) keep their own
    numbers: ``QuadrotorKernels.for_problem`` gives each problem its own scratch buffers, also
    after ``release``, and the numbers equal a problem built from scratch."""
    fac = QuadrotorOcpFactory(8, 0.05, P, MpcSettings().weights, OBS[:1])
    x0 = np.array([0.0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    U = np.full((8, 4), P.hover_thrust)

    def lx_of(p):
        o = fac.build(x0, np.full((9, 3), p))
        return o, o.derivatives(o.rollout(U), U)

    a, da = lx_of(0.0)
    keep = da.lx.copy()
    b, db = lx_of(1.0)
    assert not np.shares_memory(da.lx, db.lx) and np.array_equal(da.lx, keep)
    a.release()
    c, dc = lx_of(2.0)
    assert not np.shares_memory(da.lx, dc.lx) and not np.shares_memory(db.lx, dc.lx)
    assert np.array_equal(da.lx, keep)
    ref = QuadrotorOcp(x0=x0, p_ref=np.full((9, 3), 2.0), N=8, dt=0.05, params=P, weights=MpcSettings().weights,
                       obstacles=OBS[:1], relax=np.zeros((8, 1)))
    dr = ref.derivatives(ref.rollout(U), U)
    for f in dr._fields:
        assert np.array_equal(getattr(dc, f), getattr(dr, f)), f


def test_no_start_violation_decides_as_relaxation_profile():
    """The compiled all-clear test of the MPC tick against ``relaxation_profile``'s violations
    (spheres and cylinders with margins, start points near and on their surfaces)."""
    from dampc_drake.core.solver.ocp import no_start_violation, obstacle_columns, relaxation_profile

    rng = np.random.default_rng(5)
    for _ in range(400):
        obs = tuple(ObstacleConstraint(str(rng.choice(["sphere", "cylinder"])), tuple(rng.normal(size=3)),
                                       float(rng.uniform(0.1, 1.0)), float(rng.uniform(0.0, 0.3)))
                    for _ in range(int(rng.integers(1, 4))))
        o = obs[0]
        x = np.zeros(13)
        x[3] = 1.0
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        if o.kind == "cylinder":
            u[2] = 0.0
        x[:3] = np.array(o.center) + u * (o.radius + o.margin + rng.choice([-1e-3, 0.0, 1e-12, 1e-3, 0.5]))
        if rng.random() < 0.5:
            x[:3] = rng.normal(scale=2.0, size=3)
        clear = not np.any(relaxation_profile(x, obs, 10, 0.05)[:, 0] > 0)
        assert no_start_violation(x, *obstacle_columns(obs)) == clear
