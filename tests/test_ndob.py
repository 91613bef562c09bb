"""NDOB (paper eq. 13-18, Sec. V-A): quadrotor core, generic Euler-Lagrange version, Drake systems.

"Real" plants: the nominal QuadrotorModel stepped at 1 ms with a known world wrench (always), MuJoCo
via mujoco.mj_step (when dampc_drake.core.model.mjcf is present), and Drake's cart-pole.
All plants are stabilised near level by a small attitude/altitude PD (``_hover_ctrl``).
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dampc_drake.core.bounds import disturbance_bounds, ndob_bound
from dampc_drake.core.model.lie import config_error, quat_exp, quat_log, quat_mul, quat_to_rot
from dampc_drake.core.estimation.ndob import (NdobParams, QuadrotorNdob, body_to_world, discrete_spectral_radius,
                                   world_to_body)
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.profiles import scenario2_disturbance, scenario3_disturbance
from dampc_drake.core.model.quadrotor import QuadrotorModel

P = QuadrotorParams()
MODEL = QuadrotorModel(P)
A4 = np.linalg.inv(P.allocation[2:, :])
DT = 1e-3


def _hover_ctrl(x, z_ref=1.0):
    """Small PD keeping the body near level and near z_ref (not a tracking controller)."""
    R = quat_to_rot(x[3:7])
    th = quat_log(x[3:7])
    vz = (R @ x[7:10])[2]
    fz = P.mass * (P.gravity - 4.0 * (x[2] - z_ref) - 3.0 * vz) / max(R[2, 2], 0.5)
    tau = -P.J @ (100.0 * th + 20.0 * x[10:13])
    return np.clip(A4 @ np.r_[fz, tau], P.u_min, P.u_max)


def _run_nominal_plant(ndob, profile, T, obs_cls=QuadrotorNdob):
    """Real plant = QuadrotorModel RK4 at 1 ms with world wrench profile(t); returns logs."""
    obs = obs_cls(P, ndob)
    x_r = hover_state((0.0, 0.0, 1.0))
    x_n, d_hat = obs.initial(x_r)
    N = int(round(T / DT))
    est_W, true_W, xnr = np.zeros((N, 6)), np.zeros((N, 6)), np.zeros(N)
    for k in range(N):
        d_W = profile(k * DT)
        u = _hover_ctrl(x_r)
        x_r = MODEL.step(x_r, u, DT, d_W=d_W)
        x_n, d_hat = obs.update(x_n, d_hat, x_r, u)
        est_W[k] = body_to_world(d_hat, x_n[3:7])
        true_W[k] = d_W
        xnr[k] = np.linalg.norm(obs.error(x_n, x_r))
    return est_W, true_W, xnr


def _settle_time(est, true, tol=0.02):
    err = np.linalg.norm(est - true, axis=1) / np.linalg.norm(true, axis=1)
    bad = np.flatnonzero(err > tol)
    return 0.0 if bad.size == 0 else (bad[-1] + 1) * DT


def _rms_ratio(est, true):
    return np.sqrt(np.mean(np.sum((est - true) ** 2, 1))) / np.sqrt(np.mean(np.sum(true ** 2, 1)))


# --- parameters and validation -----------------------------------------------------------------

def test_params_defaults_and_diagonal_matrix():
    nd = NdobParams()
    assert nd.gamma2 == 0.02 and nd.dt == 1e-3 and len(nd.K) == 6
    nd2 = NdobParams(K=np.diag([1.0, 2, 3, 4, 5, 6]))
    assert nd2.K == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert_allclose(NdobParams.from_gamma(0.2).gamma2, 0.04, err_msg="from_gamma squares gamma")


@pytest.mark.parametrize("kw, word", [
    (dict(gamma2=0.0), "gamma2"), (dict(gamma2=-0.02), "gamma2"), (dict(gamma2=np.nan), "gamma2"),
    (dict(K=(1, 1, 1, 1, 1, 0)), "K"), (dict(K=(1, 1, 1, -1, 1, 1)), "K"),
    (dict(K=np.ones((6, 6))), "diagonal"), (dict(K=np.ones((6, 5))), "square"),
    (dict(kp=0.0), "kp"), (dict(dt=-1e-3), "dt"),
])
def test_params_rejects_bad(kw, word):
    with pytest.raises(ValueError, match=word):
        NdobParams(**kw)


def test_from_gamma_rejects_nonpositive():
    for g in (0.0, -0.1):
        with pytest.raises(ValueError, match="gamma"):
            NdobParams.from_gamma(g)


def test_unstable_discretisation_rejected():
    # gamma^2 = 0.005: dt (K + 200) / J_x = 5.2 > 2 -> explicit observer unstable
    with pytest.raises(ValueError, match="unstable"):
        QuadrotorNdob(P, NdobParams(gamma2=0.005))
    with pytest.raises(ValueError, match="6 diagonal gains"):
        QuadrotorNdob(P, NdobParams(K=(1.0, 1.0)))
    rho = discrete_spectral_radius(NdobParams(), np.diag(P.mass_matrix))
    assert np.all(rho < 1), rho


def test_update_rejects_bad_states():
    obs = QuadrotorNdob(P, NdobParams())
    x = hover_state((0, 0, 1))
    d, u = np.zeros(6), np.full(4, P.hover_thrust)
    with pytest.raises(ValueError, match="x_r must have shape"):
        obs.update(x, d, x[:12], u)
    with pytest.raises(ValueError, match="x_n must have shape"):
        obs.update(np.r_[x, 0.0], d, x, u)
    bad = x.copy()
    bad[8] = np.nan
    with pytest.raises(ValueError, match="x_r has non-finite"):
        obs.update(x, d, bad, u)
    with pytest.raises(ValueError, match="d_hat has non-finite"):
        obs.update(x, np.r_[np.inf, np.zeros(5)], x, u)
    with pytest.raises(ValueError, match="u must have shape"):
        obs.update(x, d, x, u[:3])
    bq = x.copy()
    bq[3] = 2.0
    with pytest.raises(ValueError, match="unit norm"):
        obs.update(x, d, bq, u)
    with pytest.raises(ValueError, match="x_r"):
        obs.initial(np.full(13, np.nan))


def test_update_is_pure():
    obs = QuadrotorNdob(P, NdobParams())
    rng = np.random.default_rng(0)
    x_r = hover_state((0, 0, 1))
    x_r[7:] = rng.normal(size=6)
    x_n = x_r.copy()
    x_n[:3] += 0.01
    d = rng.normal(size=6)
    u = np.full(4, 5.0)
    args = [a.copy() for a in (x_n, d, x_r, u)]
    a1 = obs.update(*args)
    a2 = obs.update(*args)
    for a, b in zip(a1, a2):
        assert_allclose(a, b, rtol=0, atol=0, err_msg="update must be deterministic")
    for a, b in zip(args, (x_n, d, x_r, u)):
        assert_allclose(a, b, rtol=0, atol=0, err_msg="update must not mutate its inputs")


def test_wrench_frames_roundtrip():
    rng = np.random.default_rng(1)
    q = quat_exp(rng.normal(size=3))
    d = rng.normal(size=6)
    assert_allclose(world_to_body(body_to_world(d, q), q), d, atol=1e-12, err_msg="round trip")
    qz = quat_exp(np.array([0, 0, np.pi / 2]))  # body x = world y
    assert_allclose(body_to_world(np.r_[1.0, 0, 0, 0, 0, 1], qz), [0, 1, 0, 0, 0, 1], atol=1e-12,
                    err_msg="90 deg yaw maps body x to world y")


# --- sign convention ---------------------------------------------------------------------------

def test_config_error_rate_is_velocity_difference():
    """d/dt log(g_r^-1 g_n) ~= xi_n - xi_r (right difference, body twists) near e = 0."""
    rng = np.random.default_rng(2)
    x_r = hover_state((0.3, -0.2, 1.0))
    x_r[3:7] = quat_exp(rng.normal(size=3) * 0.5)
    x_r[7:] = rng.normal(size=6)
    x_n = x_r.copy()
    x_n[7:] += rng.normal(size=6) * 0.3
    u = np.full(4, P.hover_thrust)
    h = 1e-5
    xr1, xn1 = MODEL.step(x_r, u, h), MODEL.step(x_n, u, h)
    rate = (config_error(xn1[:3], xn1[3:7], xr1[:3], xr1[3:7])
            - config_error(x_n[:3], x_n[3:7], x_r[:3], x_r[3:7])) / h
    assert_allclose(rate, x_n[7:] - x_r[7:], atol=1e-3, err_msg="right difference rate")
    # the paper's printed form log(q_n^-1 q_r) has the opposite sign
    rate_p = (config_error(xr1[:3], xr1[3:7], xn1[:3], xn1[3:7])
              - config_error(x_r[:3], x_r[3:7], x_n[:3], x_n[3:7])) / h
    assert_allclose(rate_p, -(x_n[7:] - x_r[7:]), atol=1e-3, err_msg="printed form has opposite sign")


def test_wrong_sign_diverges():
    """Same observer loop with e = log(g_n^-1 g_r) (paper's printed order): the nominal runs away."""
    nd = NdobParams()
    obs = QuadrotorNdob(P, nd)
    Kg, kp = nd.K_gamma, nd.kp
    d_W = np.array([0.0, 0.0, -3.0, 0, 0, 0])
    x_r = hover_state((0, 0, 1))
    xn_ok, d_ok = obs.initial(x_r)
    xn_bad, d_bad = xn_ok.copy(), d_ok.copy()
    for _ in range(3000):
        u = _hover_ctrl(x_r)
        x_r = MODEL.step(x_r, u, DT, d_W=d_W)
        xn_ok, d_ok = obs.update(xn_ok, d_ok, x_r, u)
        xn_bad = MODEL.step(xn_bad, u, DT, d_B=d_bad)
        e = config_error(x_r[:3], x_r[3:7], xn_bad[:3], xn_bad[3:7])
        d_bad = -Kg * ((xn_bad[7:] - x_r[7:]) + kp * e)
    err_ok = np.linalg.norm(obs.error(xn_ok, x_r))
    err_bad = np.linalg.norm(obs.error(xn_bad, x_r))
    assert err_bad > 100 * err_ok and err_bad > 0.1, (err_ok, err_bad)
    # right sign: estimate of a downward world force points down (world frame)
    assert body_to_world(d_ok, xn_ok[3:7])[2] < -2.9


# --- estimation performance on the nominal plant ---------------------------------------------

@pytest.mark.parametrize("d_W", [[0, 0, -3.0, 0, 0, 0], [3.0, 0, 0, 0, 0, 0]])
def test_constant_3N_nominal_plant(d_W):
    d_W = np.array(d_W)
    est, true, _ = _run_nominal_plant(NdobParams(gamma2=0.02), lambda t: d_W, 1.0)
    ts = _settle_time(est, true)
    assert ts < 0.5, f"settling time {ts} s for d_W={d_W}"
    assert_allclose(est[-1], d_W, atol=0.02 * 3, err_msg=f"final estimate for d_W={d_W}")


def test_scenario2_rms_nominal_plant():
    est, true, _ = _run_nominal_plant(NdobParams(gamma2=0.02), scenario2_disturbance().value, 10.0)
    r = _rms_ratio(est, true)
    assert r < 0.05, f"RMS error ratio {r:.4f}"


def test_scenario3_below_theorem2_bound():
    nd = NdobParams(gamma2=0.02)
    prof = scenario3_disturbance().value
    d_bar, _ = disturbance_bounds(prof, np.arange(0.0, 10.0, 1e-3))
    bound = ndob_bound(nd, P.mass_matrix, d_bar)
    _, _, xnr = _run_nominal_plant(nd, prof, 10.0)
    assert np.all(xnr <= bound), f"max ||x_nr|| {xnr.max():.4g} > bound {bound:.4g}"


def test_smaller_gamma_smaller_error():
    # small K so that 1/gamma^2 dominates the gain K + I/gamma^2 (the high-gain part, Remark 1)
    errs, xmax = [], []
    for g2 in (0.08, 0.04, 0.02):
        nd = NdobParams(K=(10.0, 10.0, 10.0, 2.0, 2.0, 2.0), gamma2=g2)
        est, true, xnr = _run_nominal_plant(nd, scenario2_disturbance().value, 4.0)
        errs.append(_rms_ratio(est, true))
        xmax.append(np.max(xnr))
    assert errs[0] > errs[1] > errs[2], f"RMS errors {errs} not decreasing with gamma"
    assert xmax[0] > xmax[1] > xmax[2], f"max ||x_nr|| {xmax} not decreasing with gamma"
    assert errs[2] < 0.7 * errs[0], f"RMS errors {errs}: gamma^2 / 4 should cut the error clearly"


# --- MuJoCo plant ------------------------------------------------------------------------------

def _mujoco():
    mujoco = pytest.importorskip("mujoco")
    mjcf = pytest.importorskip("dampc_drake.core.model.mjcf")
    return mujoco, mjcf


def _run_mujoco(ndob, profile, T, integrator="RK4"):
    mujoco, mjcf = _mujoco()
    m = mjcf.load_model(P, DT, integrator)
    d = mujoco.MjData(m)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "quadrotor")
    d.qpos[:3] = (0, 0, 1)
    d.qpos[3:7] = (1, 0, 0, 0)
    mujoco.mj_forward(m, d)

    def state():
        x = np.empty(13)
        x[:7] = d.qpos
        x[3:7] /= np.linalg.norm(x[3:7])
        x[7:10] = quat_to_rot(x[3:7]).T @ d.qvel[:3]
        x[10:] = d.qvel[3:6]
        return x

    obs = QuadrotorNdob(P, ndob)
    x_r = state()
    x_n, d_hat = obs.initial(x_r)
    N = int(round(T / DT))
    est, true = np.zeros((N, 6)), np.zeros((N, 6))
    for k in range(N):
        d_W = profile(k * DT)
        u = _hover_ctrl(x_r)
        d.ctrl[:] = u
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[body] = d_W
        mujoco.mj_step(m, d)
        x_r = state()
        x_n, d_hat = obs.update(x_n, d_hat, x_r, u)
        est[k] = body_to_world(d_hat, x_n[3:7])
        true[k] = d_W
    assert not any(w.number for w in d.warning), "MuJoCo warnings"
    return est, true


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
@pytest.mark.parametrize("d_W", [[0, 0, -3.0, 0, 0, 0], [3.0, 0, 0, 0, 0, 0]])
def test_constant_3N_mujoco(d_W, integrator):
    """MuJoCo RK4 matches the nominal model to ~1e-13; Euler (semi-implicit) adds model mismatch."""
    d_W = np.array(d_W)
    est, true = _run_mujoco(NdobParams(gamma2=0.02), lambda t: d_W, 1.0, integrator)
    ts = _settle_time(est, true)
    assert ts < 0.5, f"MuJoCo ({integrator}) settling time {ts} s for d_W={d_W}; final {est[-1]}"


def test_scenario2_rms_mujoco():
    est, true = _run_mujoco(NdobParams(gamma2=0.02), scenario2_disturbance().value, 10.0)
    r = _rms_ratio(est, true)
    assert r < 0.05, f"MuJoCo RMS error ratio {r:.4f}"


# --- generic Euler-Lagrange version on Drake's cart-pole ---------------------------------------

CART_POLE = "drake/examples/multibody/cart_pole/cart_pole.sdf"
CP_NDOB = NdobParams(K=(100.0, 50.0), kp=5.0, gamma2=0.02)


def _cart_pole(time_step):
    from pydrake.all import FindResourceOrThrow, MultibodyPlant, Parser
    plant = MultibodyPlant(time_step)
    Parser(plant).AddModels(FindResourceOrThrow(CART_POLE))
    plant.Finalize()
    return plant


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_generic_cart_pole_pole_disturbance(integrator):
    from pydrake.all import Simulator

    from dampc_drake.core.estimation.ndob_generic import EulerLagrangeNdob
    from dampc_drake.systems.mbp_dynamics import MultibodyDynamics
    tau_pole = 0.5  # N m on the unactuated PolePin joint
    real = _cart_pole(1e-3)
    sim = Simulator(real)
    ctx = sim.get_mutable_context()
    real.get_applied_generalized_force_input_port().FixValue(ctx, [0.0, tau_pole])
    obs = EulerLagrangeNdob(MultibodyDynamics(_cart_pole(0.0)), CP_NDOB, integrator=integrator)
    x = real.GetPositionsAndVelocities(ctx)
    x_n, d_hat = obs.initial(x)
    D = []
    for k in range(2000):
        u = np.array([-20.0 * x[0] - 10.0 * x[2]])  # cart PD; the pole swings freely
        real.get_actuation_input_port().FixValue(ctx, u)
        sim.AdvanceTo((k + 1) * 1e-3)
        x = real.GetPositionsAndVelocities(ctx)
        x_n, d_hat = obs.update(x_n, d_hat, x, u)
        D.append(d_hat)
    D = np.array(D)
    assert abs(x[1]) > 0.05, "the disturbance should have moved the pole"
    late = D[1000:]
    assert np.all(np.abs(late[:, 1] - tau_pole) < 0.02 * tau_pole), \
        f"pole estimate in [{late[:, 1].min():.4f}, {late[:, 1].max():.4f}], true {tau_pole}"
    assert np.all(np.abs(late[:, 0]) < 0.02 * tau_pole * 10), f"cart estimate {late[:, 0].min()}..{late[:, 0].max()}"


def test_generic_rejects_bad_inputs():
    from dampc_drake.core.estimation.ndob_generic import EulerLagrangeNdob
    from dampc_drake.systems.mbp_dynamics import MultibodyDynamics
    dyn = MultibodyDynamics(_cart_pole(0.0))
    with pytest.raises(ValueError, match="2 diagonal gains"):
        EulerLagrangeNdob(dyn, NdobParams())
    obs = EulerLagrangeNdob(dyn, CP_NDOB)
    with pytest.raises(ValueError, match="x_r must have shape"):
        obs.update(np.zeros(4), np.zeros(2), np.zeros(3), np.zeros(1))
    with pytest.raises(ValueError, match="x_r has non-finite"):
        obs.update(np.zeros(4), np.zeros(2), np.array([0, np.nan, 0, 0]), np.zeros(1))


# --- Drake systems -----------------------------------------------------------------------------

def _ndob_diagram(d_W, T=0.3):
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dampc_drake.systems.ndob_system import NdobSystem
    mj = pytest.importorskip("dampc_drake.systems.mujoco_plant")
    b = DiagramBuilder()
    plant = b.AddSystem(mj.MujocoQuadrotor(P, DT, initial_state=hover_state((0, 0, 1))))
    u = b.AddSystem(ConstantVectorSource(np.full(4, P.hover_thrust)))
    dist = b.AddSystem(ConstantVectorSource(np.asarray(d_W, float)))
    ndob = b.AddSystem(NdobSystem(P, NdobParams()))
    b.Connect(u.get_output_port(), plant.get_input_port(0))
    b.Connect(dist.get_output_port(), plant.get_input_port(1))
    b.Connect(plant.get_output_port(0), ndob.GetInputPort("plant_state"))
    b.Connect(u.get_output_port(), ndob.GetInputPort("applied_input"))
    diagram = b.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(T)
    return diagram, ndob, sim


def test_ndob_system_ports_and_estimate():
    d_W = np.array([3.0, 0, 0, 0, 0, 0])
    diagram, ndob, sim = _ndob_diagram(d_W)
    ctx = ndob.GetMyContextFromRoot(sim.get_context())
    est_W = ndob.GetOutputPort("disturbance_estimate_world").Eval(ctx)
    assert_allclose(est_W, d_W, atol=0.06, err_msg="world-frame estimate after 0.3 s (open-loop hover)")
    x_n = ndob.GetOutputPort("nominal_state").Eval(ctx)
    est_B = ndob.GetOutputPort("disturbance_estimate").Eval(ctx)
    assert_allclose(body_to_world(est_B, x_n[3:7]), est_W, atol=1e-12, err_msg="world port = R_n d_B")
    assert [ndob.get_input_port(i).get_name() for i in range(2)] == ["plant_state", "applied_input"]
    assert {ndob.get_output_port(i).get_name() for i in range(3)} == {
        "disturbance_estimate", "disturbance_estimate_world", "nominal_state"}


def test_ndob_system_holds_on_nonfinite_and_matches_core():
    from pydrake.systems.analysis import Simulator

    from dampc_drake.systems.ndob_system import NdobSystem
    sys_ = NdobSystem(P, NdobParams(), initialize_from_plant=False)
    sim = Simulator(sys_)
    ctx = sim.get_mutable_context()
    x_r = hover_state((0, 0, 1))
    x_r[7] = 0.1
    u = np.full(4, P.hover_thrust)
    sys_.set_initial_state(ctx, hover_state((0, 0, 1)))
    x_port, u_port = sys_.GetInputPort("plant_state"), sys_.GetInputPort("applied_input")
    x_port.FixValue(ctx, x_r)
    u_port.FixValue(ctx, u)
    state = lambda: ctx.get_discrete_state(0).CopyToVector()  # noqa: E731
    # Drake handles the update scheduled at t_k at the start of the step from t_k: sample mid-period
    sim.AdvanceTo(0.9e-3)
    assert_allclose(state()[:13], hover_state((0, 0, 1)), atol=0, err_msg="no update before t = dt")
    sim.AdvanceTo(1.5e-3)
    s1 = state()
    ref = QuadrotorNdob(P, NdobParams()).update(hover_state((0, 0, 1)), np.zeros(6), x_r, u)
    assert_allclose(s1, np.concatenate(ref), atol=1e-12, err_msg="system update = core update")
    bad = x_r.copy()
    bad[2] = np.nan
    x_port.FixValue(ctx, bad)
    sim.AdvanceTo(2.5e-3)
    assert_allclose(state(), s1, rtol=0, atol=0, err_msg="non-finite plant_state must hold x_n and d_hat")
    x_port.FixValue(ctx, x_r)
    u_port.FixValue(ctx, np.full(4, np.inf))
    sim.AdvanceTo(3.5e-3)
    assert_allclose(state(), s1, rtol=0, atol=0, err_msg="non-finite applied_input must hold")
    u_port.FixValue(ctx, u)
    sim.AdvanceTo(4.5e-3)
    assert np.all(np.isfinite(state())) and not np.array_equal(state(), s1), "resumes when finite"
    assert_allclose(sys_.GetOutputPort("nominal_state").Eval(ctx), state()[:13], atol=0)
    assert_allclose(sys_.GetOutputPort("disturbance_estimate").Eval(ctx), state()[13:], atol=0)


def test_generic_ndob_system_cart_pole():
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dampc_drake.systems.mbp_dynamics import MultibodyDynamics
    from dampc_drake.systems.ndob_system import EulerLagrangeNdobSystem
    b = DiagramBuilder()
    plant = b.AddSystem(_cart_pole(1e-3))
    u = b.AddSystem(ConstantVectorSource([0.0]))
    dist = b.AddSystem(ConstantVectorSource([0.0, 0.5]))
    obs = b.AddSystem(EulerLagrangeNdobSystem(MultibodyDynamics(_cart_pole(0.0)), CP_NDOB))
    b.Connect(u.get_output_port(), plant.get_actuation_input_port())
    b.Connect(dist.get_output_port(), plant.get_applied_generalized_force_input_port())
    b.Connect(plant.get_state_output_port(), obs.GetInputPort("plant_state"))
    b.Connect(u.get_output_port(), obs.GetInputPort("applied_input"))
    sim = Simulator(b.Build())
    sim.AdvanceTo(1.0)
    est = obs.GetOutputPort("disturbance_estimate").Eval(obs.GetMyContextFromRoot(sim.get_context()))
    assert abs(est[1] - 0.5) < 0.02 * 0.5, f"pole estimate {est}"


def test_core_has_no_drake_import():
    code = ("import sys, dampc_drake.core.estimation.ndob, dampc_drake.core.estimation.ndob_generic, dampc_drake.core.bounds; "
            "print('pydrake' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stdout + out.stderr


def test_ndob_system_offset():
    from dampc_drake.systems.ndob_system import NdobSystem
    assert NdobSystem(P, NdobParams()).offset == 1e-3
    assert NdobSystem(P, NdobParams(), offset=0.25e-3).offset == 0.25e-3
    with pytest.raises(ValueError, match="offset"):
        NdobSystem(P, NdobParams(), offset=-1.0)


def test_tick_kernel_is_the_system_update_and_holds():
    """ndob_tick_kernel (the NdobSystem's one call per tick) = update_unchecked on the normalised
    x_r, written into s; status 1 / 2 leave s (and, for 1, x_r) untouched."""
    import math

    from dampc_drake.core.estimation.ndob import ndob_tick_kernel
    obs = QuadrotorNdob(P, NdobParams())
    x_n = hover_state((0, 0, 1))
    d = np.array([0.1, -0.2, 0.3, 0.01, 0.0, -0.02])
    x_r = hover_state((0.01, 0, 1.0))
    x_r[3:7] = [0.9, 0.1, -0.05, 0.2]  # not unit: the kernel normalises it
    x_r[7:] = [0.1, -0.2, 0.05, 0.3, -0.1, 0.2]
    u = np.full(4, P.hover_thrust) + [0.1, -0.1, 0.2, 0.0]
    clean = x_r.copy()
    clean[3:7] /= np.linalg.norm(clean[3:7])
    ref = np.concatenate(obs.update_unchecked(x_n, d, clean, u))
    s = np.concatenate([x_n, d])
    xr = x_r.copy()
    q = xr[3:7]
    assert ndob_tick_kernel(s, xr, u, math.sqrt(q.dot(q)), *obs.kernel_args) == 0
    np.testing.assert_array_equal(s, ref)
    for bad_x, bad_u in ((np.nan, 0.0), (0.0, np.inf)):
        s1, xr1, u1 = np.concatenate([x_n, d]), x_r.copy(), u.copy()
        xr1[8] += bad_x
        u1[2] += bad_u
        before = (s1.copy(), xr1.copy())
        assert ndob_tick_kernel(s1, xr1, u1, 1.0, *obs.kernel_args) == 1
        np.testing.assert_array_equal(s1, before[0])
        np.testing.assert_array_equal(xr1, before[1])
    s2 = np.concatenate([x_n, d])
    assert ndob_tick_kernel(s2, x_r.copy(), u, 0.0, *obs.kernel_args) == 2, "norm 0: non-finite step"
    np.testing.assert_array_equal(s2, np.concatenate([x_n, d]))


def test_observer_state_port_is_the_state():
    from dampc_drake.core.estimation.ndob import body_to_world
    from dampc_drake.systems.ndob_system import NdobSystem
    sys_ = NdobSystem(P, NdobParams(), initialize_from_plant=False)
    ctx = sys_.CreateDefaultContext()
    x = hover_state((0, 0, 1))
    x[3:7] = [0.96, 0.1, -0.2, 0.15]
    x[3:7] /= np.linalg.norm(x[3:7])
    d = np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    ctx.SetDiscreteState(0, np.concatenate([x, d]))
    np.testing.assert_array_equal(sys_.GetOutputPort("observer_state").Eval(ctx), np.concatenate([x, d]))
    np.testing.assert_array_equal(sys_.GetOutputPort("disturbance_estimate_world").Eval(ctx), body_to_world(d, x[3:7]))


def test_tick_kernel_computes_the_norm_as_numpy():
    """nq < 0: ndob_tick_kernel computes the quaternion norm itself (quaternion_norm): the sum of
    the four squares in index order, each rounded, bit for bit on every host (what the NdobSystem
    divides by, ``_clean``), and numpy.linalg.norm to round-off (BLAS ddot, whose rounding depends
    on the host's kernel); so the tick gives the same numbers as with that norm passed in."""
    import math
    from dampc_drake.core.estimation.ndob import ndob_tick_kernel, quaternion_norm
    rng = np.random.default_rng(7)
    Q = rng.normal(size=(20000, 4))
    Q[:10000] /= np.linalg.norm(Q[:10000], axis=1)[:, None]  # near-unit, as measured states are
    Q[:10000] += 1e-9 * rng.normal(size=(10000, 4))
    Q[-3:] = [[1.0, 0, 0, 0], [0.0, -0.0, 0, 1e-160], [1e154, 3e153, -2e154, 1.0]]
    x = hover_state((0, 0, 1))
    bad = 0
    with np.errstate(over="ignore"):  # the 1e154 row overflows to inf in both
        for q in Q:
            x[3:7] = q
            a, b, c, d = q.tolist()
            n = quaternion_norm(x)
            bad += n != math.sqrt(a * a + b * b + c * c + d * d)
            assert n == np.linalg.norm(x[3:7]) or abs(n - np.linalg.norm(x[3:7])) <= 4.5e-16 * n
    assert bad == 0
    obs = QuadrotorNdob(P, NdobParams())
    x_r = hover_state((0.01, 0, 1.0))
    x_r[3:7] = [0.9, 0.1, -0.05, 0.2]
    x_r[7:] = [0.1, -0.2, 0.05, 0.3, -0.1, 0.2]
    u = np.full(4, P.hover_thrust) + [0.1, -0.1, 0.2, 0.0]
    s0 = np.concatenate([hover_state((0, 0, 1)), [0.1, -0.2, 0.3, 0.01, 0.0, -0.02]])
    s1, s2, x1, x2 = s0.copy(), s0.copy(), x_r.copy(), x_r.copy()
    a, b, c, d = x_r[3:7].tolist()  # the index-order norm (numpy's BLAS norm may round otherwise on some hosts)
    assert ndob_tick_kernel(s1, x1, u, math.sqrt(a * a + b * b + c * c + d * d), *obs.kernel_args) == 0
    assert ndob_tick_kernel(s2, x2, u, -1.0, *obs.kernel_args) == 0
    assert s1.tobytes() == s2.tobytes() and x1.tobytes() == x2.tobytes()
