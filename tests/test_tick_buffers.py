"""The MPC tick's reuse of its problem's compiled evaluation (``core/solver/ocp.py``
``QuadrotorOcp.release(recycle=True)``, ``core/solver/quadrotor_eval.py``
``QuadrotorKernels.recycle``): the next problem of the factory takes the released kernels and
scratch buffers, and its numbers are those of a problem built from scratch."""
import numpy as np

from dampc_drake.core.control.mpc import MpcController, MpcSettings
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.profiles import PiecewiseConstantReference
from dampc_drake.core.solver.ocp import ObstacleConstraint, QuadrotorCostWeights, QuadrotorOcp, QuadrotorOcpFactory
from dampc_drake.core.solver.ocp_model import Gains

P = QuadrotorParams()
# a nonzero attitude weight: a problem with q_ref evaluates with the attitude term moved out of W
W = QuadrotorCostWeights(Watt=(0.5, 0.5, 0.5))
OBS = (ObstacleConstraint("sphere", (0.6, 0.0, 1.0), 0.2),)
N = 8


def _evaluations(ocp, U, s, y, gains):
    X = ocp.rollout(U)
    d = ocp.derivatives(X, U)
    out = [X, ocp.cost(X, U), ocp.constraints(X, U), *[a.copy() for a in d]]
    out += list(ocp.optimality(X, U, s, y, 0.01, gains.K))
    out += list(ocp.forward(X, U, s, y, gains, 0.5))
    return out


def _same(a, b):
    assert len(a) == len(b)
    for u, v in zip(a, b):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


def test_recycled_kernels_are_reused_with_the_numbers_of_a_fresh_problem():
    fac = QuadrotorOcpFactory(N, 0.05, P, W, OBS, intersample=True)
    rng = np.random.default_rng(3)
    nc = fac.nc
    U = P.hover_thrust + 0.2 * rng.standard_normal((N, 4))
    s, y = 0.1 + rng.random((N, nc)), 0.1 + rng.random((N, nc))
    gains = Gains(*(0.01 * rng.standard_normal(sh) for sh in ((N, 4), (N, 4, 12), (N, nc), (N, nc, 12), (N, nc),
                                                             (N, nc, 12))))
    x0 = hover_state((0.0, 0.0, 1.0))
    yaw = np.array([np.cos(0.2), 0.0, 0.0, np.sin(0.2)])
    cases = [dict(p=0.0), dict(p=0.3, d_B=np.array([0.1, -0.2, 0.3, 0.01, 0.0, -0.02]), q_ref=yaw), dict(p=-0.2)]
    used = None
    for case in cases:  # the second has q_ref (its own W), the third again none: W must be restored
        p_ref = np.full((N + 1, 3), case["p"])
        ocp = fac.build(x0, p_ref, d_B=case.get("d_B"), q_ref=case.get("q_ref"))
        got = _evaluations(ocp, U, s, y, gains)
        k = ocp._kernels()
        if used is not None:
            assert k is used[0] and k.buf["lx"] is used[1], "the released kernels were not reused"
        ref = QuadrotorOcp(x0=x0, p_ref=p_ref, N=N, dt=0.05, params=P, weights=W, obstacles=OBS, intersample=True,
                           d_B=case.get("d_B"), q_ref=case.get("q_ref"), relax=np.zeros((N, 1)))
        _same(got, _evaluations(ref, U, s, y, gains))
        used = (k, k.buf["lx"])
        ocp.release(recycle=True)
        assert "_kernel_cache" not in ocp.__dict__ and "derivatives" not in ocp.__dict__
        assert k.ocp is None  # the factory keeps no reference to the finished problem


def test_a_released_problem_evaluates_again_and_plain_release_recycles_nothing():
    fac = QuadrotorOcpFactory(N, 0.05, P, W, OBS)
    x0 = hover_state((0.0, 0.0, 1.0))
    U = np.full((N, 4), P.hover_thrust)
    a = fac.build(x0, np.zeros((N + 1, 3)))
    X = a.rollout(U)
    ka = a._kernels()
    a.release()
    b = fac.build(x0, np.zeros((N + 1, 3)))
    assert b._kernels() is not ka  # release() without recycle hands nothing on
    np.testing.assert_array_equal(a.rollout(U), X)  # kernels built again on use
    assert a._kernels() is not ka and a._kernels() is not b._kernels()


def test_mpc_ticks_recycle_one_kernel_object():
    """The MPC releases each tick's problem with recycle: consecutive ticks evaluate with the same
    kernels object, and a controller that never recycles (a fresh one per tick) gives the same plans."""
    S = MpcSettings(N=10, period=0.01)
    ref = PiecewiseConstantReference(times=(0.0,), positions=((0.2, -0.1, 1.1),))
    a, b = MpcController(S, ref, P), MpcController(S, ref, P)
    b.ocp_factory._static["_kernel_proto"].recycle = lambda k: None  # b: fresh kernels every tick
    x = hover_state((0.0, 0.0, 1.0))
    wa = wb = None
    seen = set()
    for i in range(6):
        t = 0.01 * i
        sa, sb = a.step(x, t, wa), b.step(x, t, wb)
        seen.add(id(a.ocp_factory._static["_kernel_proto"].__dict__["_free"][0]))
        np.testing.assert_array_equal(sa.u, sb.u)
        np.testing.assert_array_equal(sa.X, sb.X)
        np.testing.assert_array_equal(sa.warm.U, sb.warm.U)
        wa, wb = sa.warm, sb.warm
        x = sa.x_pred
    assert len(seen) == 1


def test_solver_scratch_never_reaches_a_result():
    """``IpddpSolver._backward`` keeps k, ks, Ks, ky, Ky, dV, err in the solver's scratch arrays:
    a result (and the gains K it returns) must be untouched by the next solve with the same solver,
    and equal to what a fresh solver returns."""
    from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver

    fac = QuadrotorOcpFactory(N, 0.05, P, W, OBS, intersample=True)
    x0 = hover_state((0.0, 0.0, 1.0))
    opt = IpddpOptions(tol=1e-6, max_iter=30, final_gains=True)
    shared = IpddpSolver(opt)
    first = shared.solve(fac.build(x0, np.full((N + 1, 3), 0.3)))
    keep = {f: np.array(getattr(first, f)) for f in ("X", "U", "s", "y", "K")}
    second = shared.solve(fac.build(x0, np.full((N + 1, 3), -0.4)))
    assert first.iterations > 1 and second.iterations > 1 and first.K is not None
    for f, v in keep.items():
        np.testing.assert_array_equal(getattr(first, f), v, err_msg=f)
    again = IpddpSolver(opt).solve(fac.build(x0, np.full((N + 1, 3), -0.4)))
    for f in ("X", "U", "s", "y", "K"):
        np.testing.assert_array_equal(getattr(second, f), getattr(again, f), err_msg=f)


def test_mpc_system_logs_each_fallback_transition_once(caplog):
    """``MpcSystem._update`` reads the previous tick's stats from the update's pre-filled output
    (systems/mpc_system.py): a fault window gives one warning when the fallback starts and one
    when it ends, not one per faulted tick."""
    import logging

    from dampc_drake.closed_loop import simulate
    from dampc_drake.core.profiles import PiecewiseConstantWrench
    from dampc_drake.scenario import Scenario

    sc = Scenario(name="t", description="fault", duration=0.3, p0=(0.0, 0.0, 1.0),
                  reference=PiecewiseConstantReference(times=(0.0,), positions=((0.2, 0.0, 1.1),)),
                  disturbance=PiecewiseConstantWrench(times=(0.0,), wrenches=((0.0,) * 6,)),
                  controllers=("vanilla-mpc",), mpc_dt=0.01)
    with caplog.at_level(logging.WARNING, logger="dampc_drake.mpc"):
        log = simulate(sc, "vanilla-mpc", fault_windows=((0.1, 0.2),))
    assert log["fallback"].sum() >= 9  # the faulted ticks fell back
    msgs = [r.getMessage() for r in caplog.records]
    assert sum("closed-loop fallback" in m for m in msgs) == 1, msgs
    assert sum("fallback off" in m for m in msgs) == 1, msgs
