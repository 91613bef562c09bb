"""The closed-loop warm start (``core.solver.warmstart.feedback_rollout``, ``MpcSettings.warm_start``)
and the fallback's obstacle safety filter (``core.control.fallback.cbf_reference``)."""
import copy

import numpy as np
import pytest

from dampc_drake.core.control.fallback import HoverLqr, cbf_reference
from dampc_drake.core.control.mpc import MPC_WEIGHTS, MpcController, MpcSettings
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.core.profiles import LinearReference
from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver
from dampc_drake.core.solver.ocp import ObstacleConstraint
from dampc_drake.core.solver.warmstart import (FeedbackWarmStart, feedback_rollout, feedback_warm_start,
                                               shifted_warm_start)

P = QuadrotorParams()
REF = LinearReference(p0=(0.0, 0.0, 2.0), p1=(5.0, 0.0, 2.0), duration=10.0)
OBST = (ObstacleConstraint("sphere", (1.5, 0.0, 1.8), 0.4, 0.35),)


def _controller(warm_start="feedback", obstacles=OBST):
    s = MpcSettings(mode="vanilla", period=0.005, N=20, knot_dt=0.05, obstacles=obstacles, warm_start=warm_start)
    return MpcController(s, REF, P)


def _converged(c, x0, t=0.0):
    ocp = c.build_ocp(x0, t)
    res = IpddpSolver(IpddpOptions(tol=c.settings.tol, max_iter=200)).solve(ocp)
    assert res.status == "converged" and res.K is not None and res.K.shape == (20, 4, 12)
    return ocp, res


def test_feedback_rollout_from_the_plans_own_start_returns_the_plan():
    c = _controller()
    ocp, res = _converged(c, hover_state(np.array([0.0, 0.0, 2.0])))
    w = feedback_warm_start(res, 0.0, 0.05)
    assert isinstance(w, FeedbackWarmStart)
    U = feedback_rollout(ocp, w.U, w.X_nom, w.K)
    assert np.max(np.abs(U - res.U)) < 1e-8


def test_feedback_warm_start_keeps_a_perturbed_rollout_nearer_the_plan_than_the_shift():
    c = _controller()
    x0 = hover_state(np.array([0.0, 0.0, 2.0]))
    _, res = _converged(c, x0)
    w = feedback_warm_start(res, 0.005, 0.05)
    ws = shifted_warm_start(res, 0.005, 0.05)
    assert np.allclose(w.U, ws.U)  # the same shifted inputs ...
    # ... next tick from a measured state off the plan: 3 cm, a body rate, a velocity error
    x1 = c.model.step(x0, res.U[0], 0.005)
    x1[:3] += (0.0, 0.03, -0.03)
    x1[7:10] += (0.0, 0.1, 0.0)
    x1[10:] += (0.3, -0.3, 0.1)
    ocp1 = c.build_ocp(x1, 0.005)
    dev = {}
    for name, U in (("shift", ws.U), ("feedback", feedback_rollout(ocp1, w.U, w.X_nom, w.K))):
        X = ocp1.rollout(U)
        dev[name] = float(np.max(np.linalg.norm(X[:, :3] - w.X_nom[:, :3], axis=1)))
        assert np.all(U >= P.u_min - 1e-12) and np.all(U <= P.u_max + 1e-12)
    assert dev["feedback"] < 0.5 * dev["shift"], dev


def test_mpc_step_with_feedback_warm_start_carries_gains_and_stays_valid():
    c = _controller()
    x0 = hover_state(np.array([0.0, 0.0, 2.0]))
    st = c.initial_plan(x0)
    assert isinstance(st.warm, FeedbackWarmStart) and st.warm.K is not None
    w2 = copy.deepcopy(st.warm)  # Drake deep-copies the abstract state
    assert isinstance(w2, FeedbackWarmStart) and np.array_equal(w2.K, st.warm.K)
    x1 = c.model.step(x0, st.u, 0.005)
    x1[:3] += 0.02
    nxt = c.step(x1, 0.005, w2)
    assert not nxt.fallback and nxt.status in ("converged", "iteration_cap")
    assert isinstance(nxt.warm, FeedbackWarmStart)
    # the shift setting keeps the plain warm start
    assert not isinstance(_controller("shift").initial_plan(x0).warm, FeedbackWarmStart)


def test_warm_start_setting_is_validated():
    assert MpcSettings().warm_start in ("shift", "feedback")
    with pytest.raises(ValueError, match="warm_start"):
        MpcSettings(warm_start="closed")


# ---------------------------------------------------------------- the fallback's safety filter
SPHERE = ObstacleConstraint("sphere", (1.5, 0.05, 2.0), 0.4, 0.35)  # grown by a 0.35 m vehicle radius


def _fly_fallback(obstacles, x0, v0, p_ref, T=4.0, dt=0.005):
    f = HoverLqr(P, MPC_WEIGHTS, dt, obstacles=obstacles)
    m = QuadrotorModel(P)
    x = hover_state(np.array(x0, float))
    x[7:10] = v0
    h = []
    for _ in range(int(T / dt)):
        x = m.step(x, f.input(x, np.array(p_ref, float), np.zeros(3)), dt)
        h.append(float(SPHERE.signed_distance(x[:3])) - SPHERE.margin)
    return np.array(h), x


@pytest.mark.parametrize("x0, v0, p_ref", [((0.5, 0, 2), (0, 0, 0), (2.4, 0, 2)),  # set point behind the sphere
                                           ((0.0, 0, 2), (1.5, 0, 0), (1.6, 0, 2))])  # flying at it, set point inside
def test_fallback_flight_towards_a_sphere_stops_short_of_it(x0, v0, p_ref):
    h_plain, _ = _fly_fallback((), x0, v0, p_ref)
    assert h_plain.min() < 0.0  # the plain LQR flies through the (grown) sphere
    h, x = _fly_fallback((SPHERE,), x0, v0, p_ref)
    assert h.min() > 0.0, f"clearance {h.min():.3f} m"
    assert np.all(np.isfinite(x)) and np.linalg.norm(x[7:10]) < 1.0


def test_cbf_reference_is_the_closed_form_projection():
    p = np.array([0.5, 0.05, 2.0])  # 1.0 m from the centre: clearance h = 0.25 m, normal -x
    p_ref, v_ref = cbf_reference(p, np.zeros(3), np.array([2.5, 1.05, 2.0]), np.array([1.0, 0.2, 0.0]), (SPHERE,),
                                 alpha=2.0)
    assert np.allclose(p_ref, [0.5, 1.05, 2.0])  # the inward component of the set point removed
    assert np.allclose(v_ref, [0.5, 0.2, 0.0])  # approach speed n.v = -alpha h = -0.5 m/s
    far = np.array([-3.0, 0.05, 2.0])  # outside the braking distance: untouched
    p2, v2 = cbf_reference(far, np.zeros(3), np.array([2.5, 0.0, 2.0]), np.array([1.0, 0.0, 0.0]), (SPHERE,))
    assert np.allclose(p2, [2.5, 0.0, 2.0]) and np.allclose(v2, [1.0, 0.0, 0.0])


def test_fallback_filter_setting_reaches_the_controllers_fallback():
    on = MpcController(MpcSettings(obstacles=(SPHERE,), fallback_filter=True), REF, P)
    off = MpcController(MpcSettings(obstacles=(SPHERE,)), REF, P)
    assert on.fallback.obstacles == (SPHERE,) and off.fallback.obstacles == ()
    x = hover_state(np.array([0.5, 0.05, 2.0]))
    x[7:10] = (1.0, 0.0, 0.0)  # flying at the sphere, 0.25 m from its grown surface
    u_on, u_off = on.fallback_input(x, 0.3), off.fallback_input(x, 0.3)
    assert np.all(np.isfinite(u_on)) and not np.allclose(u_on, u_off)
