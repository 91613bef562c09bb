"""Closed-loop checks of vanilla MPC, L1-NMPC and DA-MPC (issue 5), on short simulations.

The quadrotor starts at rest at its set point and a constant world force acts from t = 0; the
steady-state error is the mean position error over the last 0.5 s. The MPC runs at 100 Hz here
(the scenarios use 500 / 200 Hz) to keep the suite fast; every controller shares that rate.
"""
import functools
import logging

import numpy as np
import pytest

from dampc_drake.closed_loop import simulate
from dampc_drake.core.control.mpc import MpcController, MpcSettings, STATUS_CODES
from dampc_drake.core.profiles import PiecewiseConstantReference, PiecewiseConstantWrench
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.scenario import Scenario

P0 = (0.0, 0.0, 1.0)
DURATION = 2.5


def _scenario(force, duration=DURATION, controllers=("vanilla-mpc", "l1-nmpc", "da-mpc")):
    return Scenario(
        name="const_force", description="hover under a constant world force", duration=duration, p0=P0,
        reference=PiecewiseConstantReference(times=(0.0,), positions=(P0,)),
        disturbance=PiecewiseConstantWrench(times=(0.0,), wrenches=(tuple(force) + (0.0, 0.0, 0.0),)),
        controllers=controllers, mpc_dt=0.01)


@functools.lru_cache(maxsize=None)
def _run_cached(force, controller):
    return simulate(_scenario(force), controller)


def _run(force, controller):
    """One simulation per (force, controller), shared by the tests of this module (read-only)."""
    return _run_cached(tuple(force), controller)


def _steady_error(log, window=0.5):
    t = log["t"]
    sel = t >= t[-1] - window
    return np.abs(log["x_real"][sel, :3] - log["p_ref"][sel]).mean(axis=0)


def test_no_disturbance_all_controllers_agree():
    logs = {c: _run((0.0, 0.0, 0.0), c) for c in ("vanilla-mpc", "l1-nmpc", "da-mpc")}
    ref = logs["vanilla-mpc"]["x_real"][:, :3]
    for c, log in logs.items():
        dev = np.max(np.linalg.norm(log["x_real"][:, :3] - ref, axis=1))
        assert dev < 0.01, f"{c} deviates from vanilla MPC by {dev:.4f} m with no disturbance"
        assert np.all(log["u"] >= 0) and np.all(log["u"] <= 20), f"{c} input out of box"
    # and they hold the set point
    assert np.max(np.abs(ref - np.array(P0))) < 1e-3


def test_unmatched_force_da_mpc_beats_baselines():
    f = (3.0, 0.0, 0.0)  # +x world force: unmatched for a level quadrotor
    err = {c: np.linalg.norm(_steady_error(_run(f, c))) for c in ("vanilla-mpc", "l1-nmpc", "da-mpc")}
    assert err["vanilla-mpc"] > 0.05, f"the disturbance should matter for vanilla MPC: {err}"
    assert err["da-mpc"] * 5 <= err["vanilla-mpc"], f"DA-MPC not 5x better than vanilla MPC: {err}"
    assert err["da-mpc"] < err["l1-nmpc"], f"DA-MPC not better than L1-NMPC on an unmatched force: {err}"


def test_matched_force_da_mpc_and_l1_remove_90_percent():
    f = (0.0, 0.0, -3.0)  # -z world force: matched (collective thrust)
    err = {c: np.linalg.norm(_steady_error(_run(f, c))) for c in ("vanilla-mpc", "l1-nmpc", "da-mpc")}
    assert err["vanilla-mpc"] > 0.02, f"the disturbance should matter for vanilla MPC: {err}"
    for c in ("l1-nmpc", "da-mpc"):
        assert err[c] <= 0.1 * err["vanilla-mpc"], f"{c} removes < 90 % of vanilla MPC's error: {err}"


def test_da_mpc_estimate_matches_applied_force():
    log = _run((3.0, 0.0, 0.0), "da-mpc")
    sel = log["t"] > 1.0
    err = np.abs(log["d_hat_world"][sel, :3] - log["d_true_world"][sel, :3]).max()
    assert err < 0.06, f"NDOB world-frame force estimate off by {err:.3f} N (2 % of 3 N is 0.06)"


def _controller(mode="vanilla"):
    ref = PiecewiseConstantReference(times=(0.0,), positions=(P0,))
    return MpcController(MpcSettings(mode=mode, period=0.01), ref, QuadrotorParams())


@pytest.mark.parametrize("mode", ["vanilla", "da"])
def test_non_finite_state_holds_safe_input(mode):
    ctl = _controller(mode)
    x = hover_state(P0)
    x[7] = np.nan
    last = np.array([5.0, 5.5, 6.0, 4.0])
    step = ctl.step(x, 0.0, ctl.initial_warm_start(), last_u=last, d_hat_B=np.zeros(6))
    assert step.status == "unsafe_state"
    np.testing.assert_array_equal(step.u, last, err_msg="must hold the last good input")
    step = ctl.step(x, 0.0, None, last_u=None, d_hat_B=np.zeros(6))
    np.testing.assert_allclose(step.u, ctl.params.hover_thrust, err_msg="no last input: hover")
    # a finite state with a non-finite estimate is unsafe too (DA-MPC)
    if mode == "da":
        step = ctl.step(hover_state(P0), 0.0, None, last_u=last, d_hat_B=np.full(6, np.inf))
        assert step.status == "unsafe_state"


def test_failed_solve_applies_closed_loop_fallback():
    ctl = _controller()
    # force a failure: an OCP whose rollout overflows (absurd angular velocity) makes the solver
    # report failure; the controller must then apply the closed-loop fallback (not hold an input)
    x = hover_state(P0)
    x[10:] = 1e200
    last = np.array([5.0, 5.0, 5.0, 5.0])
    step = ctl.step(x, 0.0, ctl.initial_warm_start(), last_u=last)
    assert step.status == "failed" and step.fallback and step.cold_restart
    np.testing.assert_array_equal(step.u, ctl.fallback_input(x, 0.0), err_msg="the LQR fallback's input")
    assert np.all(step.u >= ctl.params.u_min) and np.all(step.u <= ctl.params.u_max)
    assert step.warm.s is None and np.all(step.warm.U == ctl.params.hover_thrust), "next tick starts cold"
    # a small offset: the fallback pushes back towards the reference (x too far +x -> tilt to -x)
    x = hover_state(np.asarray(P0) + np.array([0.2, 0.0, -0.1]))
    u = ctl.fallback_input(x, 0.0)
    assert np.sum(u) > 4 * ctl.params.hover_thrust, "below the set point: more thrust"
    B = ctl.params.allocation
    assert (B @ u)[4] < 0, "beyond the set point in +x: pitch torque about -y tilts the thrust towards -x"


def test_nan_in_closed_loop_is_logged_and_does_not_crash(caplog):
    """The MPC system meets a non-finite state (injected by the NDOB's input) and keeps going."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource
    from dampc_drake.systems.mpc_system import MpcSystem

    b = DiagramBuilder()
    ctl = _controller("vanilla")
    mpc = b.AddSystem(MpcSystem(ctl))
    bad = hover_state(P0)
    bad[0] = np.nan
    src = b.AddSystem(ConstantVectorSource(bad))
    b.Connect(src.get_output_port(0), mpc.GetInputPort("plant_state"))
    d = b.Build()
    sim = Simulator(d)
    with caplog.at_level(logging.WARNING, logger="dampc_drake.mpc"):
        sim.AdvanceTo(0.05)
    ctx = mpc.GetMyContextFromRoot(sim.get_context())
    stats = mpc.GetOutputPort("solver_stats").Eval(ctx)
    assert stats[0] == STATUS_CODES["unsafe_state"]
    np.testing.assert_allclose(mpc.GetOutputPort("rotor_thrust").Eval(ctx), ctl.params.hover_thrust)
    assert any("unsafe_state" in r.getMessage() for r in caplog.records), "the event must be logged"


def test_validity_checks_of_a_plan_and_a_state():
    """``MpcController.valid`` and ``_usable_state`` (compiled in ``core.control.mpc``): a plan
    with a non-finite state or input, or an input outside the box by more than 1e-9, is never
    applied; a state with a NaN, a wrong shape or a quaternion that does not normalise is unusable."""
    import dataclasses

    from dampc_drake.core.control.mpc import MpcController, MpcSettings, _usable_state
    from dampc_drake.core.model.params import QuadrotorParams, hover_state
    from dampc_drake.core.profiles import PiecewiseConstantReference

    P = QuadrotorParams()
    c = MpcController(MpcSettings(), PiecewiseConstantReference(times=(0.0,), positions=((0.0, 0.0, 1.0),)), P)
    x = hover_state((0.0, 0.0, 1.0))
    res = c.solver.solve(c.build_ocp(x, 0.0), warm=c.initial_warm_start())
    assert res.status == "converged" and c.valid(res)
    for k, i, v in ((3, 1, np.nan), (0, 2, np.inf)):
        U = res.U.copy(); U[k, i] = v
        assert not c.valid(dataclasses.replace(res, U=U))
        X = res.X.copy(); X[k + 1, i] = v
        assert not c.valid(dataclasses.replace(res, X=X))
    for bound, sign in ((P.u_max, 1.0), (P.u_min, -1.0)):
        U = res.U.copy(); U[5, 3] = bound + sign * 1e-8
        assert not c.valid(dataclasses.replace(res, U=U))
        U[5, 3] = bound + sign * 1e-10  # the solver's interior-point round-off is accepted
        assert c.valid(dataclasses.replace(res, U=U))
    assert _usable_state(x) and _usable_state(x.astype(np.float32))
    bad = x.copy(); bad[8] = np.nan
    assert not _usable_state(bad)
    bad = x.copy(); bad[3:7] = 0.1  # quaternion norm 0.2
    assert not _usable_state(bad)
    assert not _usable_state(x[:12]) and not _usable_state(np.zeros((13, 1)))
