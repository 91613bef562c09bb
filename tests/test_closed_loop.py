"""The closed-loop Diagram: event timing, prediction alignment, reproducibility, numeric guards."""
import numpy as np
from pydrake.systems.analysis import InitializeParams, Simulator

from dampc_drake.closed_loop import build_diagram, simulate
from dampc_drake.core.solver import ipddp_kernels as kern
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.profiles import PiecewiseConstantReference, PiecewiseConstantWrench
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.scenario import Scenario
from dampc_drake.systems.plants import set_plant_state


def _scenario(force=(0.0, 0.0, 0.0), duration=0.3, p0=(0.0, 0.0, 1.0), target=(0.3, -0.2, 1.2)):
    return Scenario(
        name="t", description="timing", duration=duration, p0=p0,
        reference=PiecewiseConstantReference(times=(0.0,), positions=(target,)),
        disturbance=PiecewiseConstantWrench(times=(0.0,), wrenches=(tuple(force) + (0.0, 0.0, 0.0),)),
        controllers=("da-mpc",), mpc_dt=0.01)


def test_ndob_and_prediction_timing_is_exact_without_disturbance():
    """MuJoCo RK4 at 1 ms equals the nominal model, so with the event offsets of the closed loop
    the nominal state must equal the real one and x_pred (for time t) must equal x_real(t)."""
    log = simulate(_scenario(), "da-mpc")
    x_r, x_n = log["x_real"], log["x_nominal"]
    assert np.max(np.abs(x_n - x_r)) < 1e-9, "NDOB nominal state drifts: event timing is off"
    assert np.max(np.abs(log["d_hat_world"])) < 1e-6, "spurious disturbance estimate"
    ok = np.all(np.isfinite(log["x_pred"]), axis=1)
    assert ok.sum() >= 20
    err = np.max(np.abs(log["x_pred"][ok] - x_r[ok]))
    # x_pred is one RK4 step of the MPC period; the plant takes ten 1 ms RK4 steps: O(h^5) apart
    assert err < 1e-6, f"x_pred is not aligned with x_real (max error {err:.3e})"
    # one sample off would be visibly wrong: the quadrotor moves
    shifted = np.max(np.abs(log["x_pred"][ok][1:] - x_r[np.flatnonzero(ok)[1:] - 1]))
    assert shifted > 1e-5


def test_cloned_context_resimulates_identically():
    loop = build_diagram(_scenario(force=(1.0, 0.5, -0.5)), "da-mpc")
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    set_plant_state(loop.plant, loop.plant.GetMyMutableContextFromRoot(ctx), hover_state((0.0, 0.0, 1.0)))
    sim.Initialize()
    sim.AdvanceTo(0.1)
    clone = ctx.Clone()
    sim.AdvanceTo(0.25)
    x_a = loop.plant.GetOutputPort("state").Eval(loop.plant.GetMyContextFromRoot(ctx)).copy()
    sim2 = Simulator(loop.diagram, clone)
    # continue, not restart: a restart would re-run the NDOB's initialisation event (x_n = x_r)
    sim2.Initialize(InitializeParams(suppress_initialization_events=True))
    sim2.AdvanceTo(0.25)
    x_b = loop.plant.GetOutputPort("state").Eval(loop.plant.GetMyContextFromRoot(sim2.get_context()))
    np.testing.assert_array_equal(x_a, x_b, err_msg="a cloned context must re-simulate bit-identically")


def test_overflow_guards_survive_fast_math():
    """np.isfinite must not be folded away by numba fast-math (it would hide overflow)."""
    m = QuadrotorModel(QuadrotorParams())
    x = hover_state()
    x[3] = 1e200  # quaternion overflows in the RK4 stages
    x[10:] = 1e200
    out = m.step(x, np.full(4, 5.0), 0.05)
    assert not np.all(np.isfinite(out)), "overflowed step must report NaN, not a finite state"
    # Cholesky in the backward pass rejects a non-finite pivot
    H = np.array([[np.inf, 0.0], [0.0, 1.0]])
    assert not kern._chol_solve_inplace(H, np.ones((2, 1)), 2, np.zeros((2, 2)))


def test_theorem2_bound_holds_on_mujoco_closed_loop_scenario3():
    """Scenario 3's disturbance on the MuJoCo plant under DA-MPC: ||x_nr|| <= eq. 30 at every step."""
    from dampc_drake.builtin_scenarios import SCENARIO3
    from dampc_drake.closed_loop import disturbance_bound_terms, ndob_params_for
    from dampc_drake.core import bounds
    from dampc_drake.core.estimation.ndob import QuadrotorNdob
    from dampc_drake.core.model.params import QuadrotorParams

    sc = SCENARIO3.fast()
    log = simulate(sc, "da-mpc")
    P = QuadrotorParams()
    obs = QuadrotorNdob(P, ndob_params_for(sc))
    d_bar, _ = disturbance_bound_terms(SCENARIO3)
    bound = bounds.ndob_bound(ndob_params_for(sc), P.mass_matrix, d_bar)
    err = np.array([np.linalg.norm(obs.error(xn, xr)) for xn, xr in zip(log["x_nominal"], log["x_real"])])
    assert np.all(np.isfinite(err))
    assert err.max() <= bound, f"max ||x_nr|| = {err.max():.4g} exceeds the Theorem 2 bound {bound:.4g}"
    assert err.max() > 0.0


def test_mpc_outputs_predicted_trajectory():
    loop = build_diagram(_scenario(duration=0.05), "da-mpc")
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    set_plant_state(loop.plant, loop.plant.GetMyMutableContextFromRoot(ctx), hover_state((0.0, 0.0, 1.0)))
    sim.AdvanceTo(0.05)
    mpc = loop.diagram.GetSubsystemByName("mpc")
    mctx = mpc.GetMyContextFromRoot(ctx)
    X = np.asarray(mpc.GetOutputPort("predicted_trajectory").Eval(mctx)).reshape(-1, 13)
    assert X.shape == (loop.settings.N + 1, 13)
    assert np.all(np.isfinite(X))
    # the plan starts at the nominal state and heads for the set point (0.3, -0.2, 1.2)
    assert np.linalg.norm(X[-1, :3] - np.array([0.3, -0.2, 1.2])) < np.linalg.norm(X[0, :3] - np.array([0.3, -0.2, 1.2]))
    np.testing.assert_allclose(np.linalg.norm(X[:, 3:7], axis=1), 1.0, atol=1e-12)


def test_profile_scalar_value_is_the_vectorised_one_bit_for_bit():
    """The loop's scalar path (``value`` of a finite float, core/profiles/base.py: the disturbance
    source, the eq. 45 grid, the MPC's held set point) must give exactly ``values``, including at
    piece boundaries."""
    from dampc_drake import builtin_scenarios
    from dampc_drake.core import profiles

    rng = np.random.default_rng(3)
    extra = (profiles.PiecewiseConstantWrench(times=(-1.0, 0.5, 2.0), wrenches=((1, 2, 3, 4, 5, 6), (0,) * 6, (-1,) * 6)),
             profiles.SinusoidalWrench(offset=(1, 0, 0, 0, 0, 2), amplitude=(0.3,) * 6, omega=(1, 2, 3, 4, 5, 6),
                                       phase=(0.1,) * 6))
    profs = [p for s in builtin_scenarios.BUILTIN.values() for p in (s.disturbance, s.reference)] + list(extra)
    for prof in profs:
        f = prof.value
        bounds_ = [float(t) for t in getattr(prof, "times", ())]
        ts = np.r_[rng.uniform(-2.0, 25.0, 400), bounds_, np.nextafter(bounds_, -np.inf), 0.0]
        for t in ts:
            a, b = f(float(t)), prof.values(np.array([t]))[0]
            assert a.shape == b.shape and np.array_equal(a, b), (type(prof).__name__, t, a, b)
        assert f(1.0) is not f(1.0), "each call returns its own array"


def test_ndob_logs_are_the_observer_state_split():
    """DA-MPC logs the NDOB's observer_state once; x_nominal and d_hat_world are its split, the world
    estimate computed after the run: the last row must equal the NDOB's own output ports exactly."""
    from dampc_drake.closed_loop import collect_logs

    sc = _scenario(force=(1.0, 0.5, -0.5), duration=0.2)
    loop = build_diagram(sc, "da-mpc")
    assert "ndob_state" in loop.loggers and "x_nominal" not in loop.loggers
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    set_plant_state(loop.plant, loop.plant.GetMyMutableContextFromRoot(ctx), hover_state(sc.p0))
    sim.Initialize()
    sim.AdvanceTo(sc.duration)
    log = collect_logs(sc, loop, ctx, 0.0)
    ndob = loop.diagram.GetSubsystemByName("ndob")
    nctx = ndob.GetMyContextFromRoot(ctx)
    np.testing.assert_array_equal(log["x_nominal"][-1], ndob.GetOutputPort("nominal_state").Eval(nctx))
    np.testing.assert_array_equal(log["d_hat_world"][-1], ndob.GetOutputPort("disturbance_estimate_world").Eval(nctx))
    assert np.max(np.abs(log["d_hat_world"][-1][:3] - [1.0, 0.5, -0.5])) < 0.1, "the estimate sees the force"
    assert log["x_nominal"].shape == log["x_real"].shape and log["d_hat_world"].shape == (log["t"].size, 6)
