"""The realistic loop: sensors and estimator, observer gain rule, rotor lag, compute latency,
the realism block's validation, and the ideal loop as its noise-free limit."""
import dataclasses
import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dampc_drake import cli
from dampc_drake.closed_loop import simulate
from dampc_drake.core.estimation import state_estimator as E
from dampc_drake.core.estimation.ndob import NdobParams, QuadrotorNdob, design_gains, one_step_gain
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.profiles import PiecewiseConstantReference, PiecewiseConstantWrench
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.realism import Realism
from dampc_drake.scenario import Scenario
from dampc_drake.systems.realism_systems import LatencyBuffer, RotorLag

P = QuadrotorParams()
M = np.diag(P.mass_matrix)


def _hover_run(D, seed, T=4000, dt=1e-3, p_offset=(0.0, 0.0, 0.0), v_offset=(0.0, 0.0, 0.0)):
    """Open-loop hover under a slowly varying force; sensors, estimator; returns errors (T, 12)."""
    model = QuadrotorModel(P)
    ncap = int(round(1.0 / D.mocap_rate_hz / dt))
    est = E.StateEstimator(dt, 1.0 / D.mocap_rate_hz, D.mocap_position_std_m, D.accel_noise_density,
                           D.accel_bias_walk, D.attitude_rate, attitude_std=D.mocap_attitude_std_rad)
    x = hover_state((0.0, 0.0, 1.0))
    u = np.full(4, P.hover_thrust)
    b = E.normals(seed, E.STREAM_BIAS, 0, 6)
    bg, ba = D.gyro_bias_std * b[:3], D.accel_bias_std * b[3:]
    p0, q0 = E.mocap_measure(x, D.mocap_position_std_m, D.mocap_attitude_std_rad, E.normals(seed, E.STREAM_MOCAP, 0, 6))
    s = est.initial(p0 + np.asarray(p_offset), q0, x[10:13] + bg)
    s[E.IX] = (s[E.IX].reshape(3, 3) + np.c_[np.zeros(3), np.asarray(v_offset), np.zeros(3)]).ravel()
    seq, mp, mq = 0, p0, q0
    errs = []
    for k in range(1, T + 1):
        xp = x
        x = model.step(x, u, dt, d_W=np.array([0.3 * np.sin(k * dt), 0.2, 0.0, 0.0, 0.0, 0.0]))
        gy, ac = E.imu_measure(xp, x, dt, P.gravity, bg, ba, D.gyro_noise_density / np.sqrt(dt),
                               D.accel_noise_density / np.sqrt(dt), E.normals(seed, E.STREAM_IMU, k, 6))
        if k % ncap == 0:
            seq += 1
            mp, mq = E.mocap_measure(x, D.mocap_position_std_m, D.mocap_attitude_std_rad,
                                     E.normals(seed, E.STREAM_MOCAP, seq, 6))
        s = est.update(s, gy, ac, mp, mq, seq)
        errs.append(E.state_error(est.estimate(s), x))
    return np.array(errs)


def test_estimator_converges_on_noisy_hover_within_bound():
    D = E.SensorDefaults()
    err = _hover_run(D, seed=5, p_offset=(0.05, -0.03, 0.02), v_offset=(0.3, 0.0, -0.2))
    late = np.sqrt(np.mean(err[2000:] ** 2, axis=0))
    # bounds: position below the capture's 1 mm jitter (the filter averages it), attitude below
    # the capture's 0.5 deg, body velocity 5 mm/s, rates 3x the gyro's per-sample noise + bias error
    assert np.all(late[0:3] < 1e-3), late[0:3]
    assert np.all(late[3:6] < np.deg2rad(0.25)), late[3:6]
    assert np.all(late[6:9] < 5e-3), late[6:9]
    assert np.all(late[9:12] < 5e-3), late[9:12]
    # it converges from a wrong start (5 cm, 0.3 m/s off)
    assert np.max(np.abs(err[:20, 0:3])) > 0.01 and np.max(np.abs(err[:20, 6:9])) > 0.1


def test_estimator_is_exact_without_noise():
    D = dataclasses.replace(E.SensorDefaults(), mocap_position_std_m=0.0, mocap_attitude_std_rad=0.0,
                            gyro_noise_density=0.0, gyro_bias_std=0.0, gyro_bias_walk=0.0,
                            accel_noise_density=0.0, accel_bias_std=0.0, accel_bias_walk=0.0)
    err = _hover_run(D, seed=1, T=1000)
    assert np.max(np.abs(err)) < 1e-8


def test_noise_is_a_pure_function_of_seed_stream_tick():
    a = E.normals(3, E.STREAM_IMU, 5000, 12).copy()
    E._block.cache_clear()
    np.testing.assert_array_equal(a, E.normals(3, E.STREAM_IMU, 5000, 12))
    assert not np.array_equal(a, E.normals(4, E.STREAM_IMU, 5000, 12))


# --- observer gain rule -----------------------------------------------------------------------

@pytest.mark.parametrize("bw", [0.5, 5.0, 50.0, 400.0])
@pytest.mark.parametrize("noise", [0.0, 1e-5, 1e-3])
def test_gain_rule_keeps_one_step_gain_at_most_one(bw, noise):
    d = design_gains(M, 1e-3, bw, np.r_[np.zeros(3), np.full(3, noise)], np.r_[np.full(3, noise), np.zeros(3)],
                     np.r_[np.full(3, 0.1), np.full(3, 0.02)])
    g = one_step_gain(d.ndob, M)
    assert np.all(g <= 1.0 + 1e-12) and np.all(g > 0)
    assert np.all(np.array(d.ndob.K) > 0) and d.ndob.kp > 0
    assert np.all(d.noise_std <= np.r_[np.full(3, 0.1), np.full(3, 0.02)] * (1 + 1e-6))


def test_paper_gain_overshoots_and_rule_gain_does_not():
    """A -3 N step: K = 3000 (g = 1.40) overshoots with alternating sign; the rule's gain does not."""
    assert one_step_gain(NdobParams(), M)[0] == pytest.approx(1.399, abs=2e-3)
    design = design_gains(M, 1e-3, 30.0, 0.0, 0.0, 10.0)

    def response(ndob):
        obs = QuadrotorNdob(P, ndob)
        model = QuadrotorModel(P)
        x = hover_state((0, 0, 1.0))
        u = np.full(4, P.hover_thrust)
        xn, d = obs.initial(x)
        out = []
        for _ in range(200):
            x = model.step(x, u, 1e-3, d_W=np.array([0.0, 0.0, -3.0, 0, 0, 0]))
            xn, d = obs.update(xn, d, x, u)
            out.append(obs.estimate_world(d, xn)[2])
        return np.array(out)

    paper, rule = response(NdobParams()), response(design.ndob)
    assert paper.min() < -4.0 and paper[1] > -3.0  # 40 % overshoot, then undershoot
    # no overshoot beyond the slow mode's tail kp M / (K + 1/gamma^2) = kp dt / g (Remark 1)
    tail = design.ndob.kp * 1e-3 / one_step_gain(design.ndob, M)[2]
    assert rule.min() > -3.0 * (1 + 2 * tail)
    flips = lambda r: int(np.sum(np.diff(np.sign(np.diff(r))) != 0))  # noqa: E731
    assert flips(rule) <= 1 and flips(paper) >= 5  # no alternating sign


# --- rotor lag and latency --------------------------------------------------------------------

def test_rotor_lag_step_response_matches_time_constant():
    tau, dt = 0.03, 1e-3
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(np.full(4, 10.0)))
    lag = b.AddSystem(RotorLag(tau, dt, 0.0, 8.0 + 12.0, np.zeros(4), offset=0.9 * dt))
    b.Connect(src.get_output_port(), lag.GetInputPort("u_cmd"))
    lg = LogVectorOutput(lag.GetOutputPort("thrust"), b, dt)
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(0.2)
    log = lg.FindLog(sim.get_context())
    t, T = log.sample_times(), log.data()[0]
    # the thrust the plant integrates from step k on: 10 (1 - exp(-k dt / tau))
    k = np.round(t / dt).astype(int)
    np.testing.assert_allclose(T, 10.0 * (1 - np.exp(-k * dt / tau)), atol=1e-12)
    i = np.argmin(np.abs(t - tau))
    assert T[i] == pytest.approx(10.0 * (1 - np.exp(-1)), rel=1e-9)  # 63.2 % at t = tau
    with pytest.raises(ValueError, match="time constant"):
        RotorLag(0.0, dt, 0.0, 20.0, np.zeros(4), 0.0)


def test_rotor_lag_saturates():
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(np.full(4, 50.0)))
    lag = b.AddSystem(RotorLag(0.01, 1e-3, 0.0, 12.0, np.zeros(4), offset=0.9e-3))
    b.Connect(src.get_output_port(), lag.GetInputPort("u_cmd"))
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.3)
    T = lag.GetOutputPort("thrust").Eval(lag.GetMyContextFromRoot(sim.get_context()))
    np.testing.assert_allclose(T, 12.0, rtol=1e-9)


def test_sensor_estimator_and_latency_ports_are_their_state():
    """imu, state_estimate and the latency buffer's u are state ports of a second discrete group
    (no Python at every plant step); the updates and set_initial must keep it the function of the
    first group that the output documents, bit for bit."""
    from dampc_drake.closed_loop import build_diagram, initialize_realism
    from dampc_drake.realism import REALISTIC
    from dampc_drake.builtin_scenarios import SCENARIO1
    from dampc_drake.systems.plants import set_plant_state
    sc = SCENARIO1.with_duration(0.03).replace(realism=REALISTIC)
    loop = build_diagram(sc, "da-mpc")
    d = loop.diagram
    sim = Simulator(d)
    root = sim.get_mutable_context()
    x0 = hover_state(sc.p0)
    set_plant_state(loop.plant, loop.plant.GetMyMutableContextFromRoot(root), x0)
    initialize_realism(loop, root, x0)
    imu, est, lat = (d.GetSubsystemByName(n) for n in ("imu", "estimator", "latency"))

    def check():
        ci, ce, cl = (s.GetMyContextFromRoot(root) for s in (imu, est, lat))
        assert np.array_equal(imu.GetOutputPort("imu").Eval(ci), ci.get_discrete_state(0).get_value()[19:25])
        assert np.array_equal(est.GetOutputPort("state_estimate").Eval(ce),
                              est.estimator.estimate(est.get_estimator_state(ce)))
        assert np.array_equal(lat.GetOutputPort("u").Eval(cl), cl.get_discrete_state(0).get_value()[0:4])
        return est.GetOutputPort("state_estimate").Eval(ce)

    e0 = check()
    np.testing.assert_allclose(e0[:3], x0[:3], atol=0.01)
    sim.Initialize()
    for T in (0.0011, 0.0106, 0.03):
        sim.AdvanceTo(T)
        check()
    assert not np.array_equal(check(), e0), "the estimate moved"
    assert not np.array_equal(lat.GetOutputPort("u").Eval(lat.GetMyContextFromRoot(root)),
                              np.full(4, P.hover_thrust)), "the latency buffer released an MPC input"


def _latency_numpy(s, cap, k, push, n, u):
    """The latency buffer's step as numpy code (the reference of core.model.actuation.latency_tick)."""
    slots = s[4:].reshape(cap, 6)
    if push:
        free = np.flatnonzero(slots[:, 0] < 0)
        j = int(free[0]) if free.size else int(np.argmin(slots[:, 0]))
        slots[j, 0], slots[j, 1] = k, k + n
        slots[j, 2:6] = u
    due = np.flatnonzero((slots[:, 0] >= 0) & (slots[:, 1] <= k))
    if due.size:
        j = int(due[np.argmax(slots[due, 0])])
        s[0:4] = slots[j, 2:6]
        slots[slots[:, 0] <= slots[j, 0]] = -1.0
        return True
    return False


def test_actuation_kernels_are_the_numpy_code_bit_for_bit():
    from dampc_drake.core.model.actuation import latency_tick, rotor_lag_into
    rng = np.random.default_rng(3)
    for cap, nper in ((3, 2), (8, 1), (64, 5)):
        a = np.full(4 + 6 * cap, -1.0)
        a[0:4] = P.hover_thrust
        b = a.copy()
        for k in range(400):
            push = k % nper == 0
            n = int(rng.integers(0, 12))  # random delays: releases out of order, full buffers
            u = rng.normal(size=4)
            assert latency_tick(a, cap, k, push, n, u) == _latency_numpy(b, cap, k, push, n, u), k
            assert np.array_equal(a, b), (cap, k)
    out = np.empty(4)
    for _ in range(2000):
        T = rng.uniform(-1, 12, 4)
        u = rng.choice([0.0, -0.0, 12.0, np.nan, np.inf, -np.inf, 3.3], 4) if rng.uniform() < 0.3 else rng.uniform(-5, 20, 4)
        alpha, lo, hi = rng.uniform(0.01, 1.0), rng.choice([0.0, 0.5]), rng.choice([12.0, 8.0])
        rotor_lag_into(T, u, alpha, lo, hi, out)
        want = T + alpha * (np.clip(u, lo, hi) - T)
        assert np.array_equal(out.view(np.int64), want.view(np.int64)), (T, u, alpha, lo, hi)


class _FakeMpc(LeafSystem):
    """Outputs u = (j, 0, 0, 0) after its j-th tick (period nper dt, offset 0.5 dt) and a solve time."""

    def __init__(self, dt, nper, solve_time):
        super().__init__()
        self._i = self.DeclareDiscreteState(np.zeros(4))
        self.DeclareStateOutputPort("u", self._i)
        self.DeclareVectorOutputPort("stats", 6, lambda c, o: o.SetFromVector([0, 1, solve_time, 0, 0, 0]))
        self.DeclarePeriodicDiscreteUpdateEvent(nper * dt, 0.5 * dt, self._tick)

    def _tick(self, context, ds):
        v = context.get_discrete_state(self._i).get_value()
        ds.get_mutable_vector(self._i).SetFromVector([v[0] + 1, 0, 0, 0])


@pytest.mark.parametrize("n_fixed, solve_time, measured, expect_n", [(0, 0.0, False, 0), (3, 0.0, False, 3),
                                                                      (7, 0.0, False, 7), (0, 2.4e-3, True, 3)])
def test_latency_applies_each_input_at_the_right_plant_step(n_fixed, solve_time, measured, expect_n):
    dt, nper = 1e-3, 2
    b = DiagramBuilder()
    mpc = b.AddSystem(_FakeMpc(dt, nper, solve_time))
    buf = b.AddSystem(LatencyBuffer(dt, nper, n_fixed, measured, u0=np.full(4, -1.0), offset=0.6 * dt))
    b.Connect(mpc.GetOutputPort("u"), buf.GetInputPort("u_in"))
    b.Connect(mpc.GetOutputPort("stats"), buf.GetInputPort("solver_stats"))
    sim = Simulator(b.Build())
    ctx = sim.get_context()
    seen = []
    for k in range(1, 40):  # what the plant step at k dt reads
        sim.AdvanceTo(k * dt)
        seen.append(buf.GetOutputPort("u").Eval(buf.GetMyContextFromRoot(ctx))[0])
    seen = np.array(seen)
    # the j-th solve (j = 1, 2, ...) happens at plant step (j - 1) nper from the state of
    # ((j - 1) nper + 1) dt; it must be applied from plant step (j - 1) nper + 1 + n on
    ks = np.arange(1, 40)
    want = np.where(ks >= 1 + expect_n, (ks - 1 - expect_n) // nper + 1, -1.0)
    np.testing.assert_array_equal(seen, want)


# --- realism block, scenario, CLI ---------------------------------------------------------------

def _scenario(duration=0.3, realism=None, controllers=("da-mpc",)):
    return Scenario(
        name="rl", description="realism", duration=duration, p0=(0.0, 0.0, 1.0),
        reference=PiecewiseConstantReference(times=(0.0,), positions=((0.2, -0.1, 1.1),)),
        disturbance=PiecewiseConstantWrench(times=(0.0,), wrenches=((0.5, 0.0, -1.0, 0.0, 0.0, 0.02),)),
        controllers=controllers, mpc_dt=0.01, realism=realism)


def test_scenario_round_trips_with_realism():
    s = _scenario(realism={"seed": 3, "rotor": {"time_constant_s": 0.02}, "latency": {"mode": "fixed", "fixed_s": 0.003}})
    assert isinstance(s.realism, Realism) and s.realism.rotor.time_constant_s == 0.02
    back = Scenario.from_dict(json.loads(json.dumps(s.to_dict())))
    assert back == s
    with pytest.raises(ValueError, match=r"realism\.latency\.fixed_s: must be a multiple of plant_dt"):
        _scenario(realism={"latency": {"mode": "fixed", "fixed_s": 0.0025}})


@pytest.mark.parametrize("controller", ["da-mpc", "l1-nmpc", "vanilla-mpc"])
def test_zero_noise_no_lag_no_latency_gives_the_ideal_logs_exactly(controller):
    ideal = simulate(_scenario(controllers=(controller,)), controller)
    real = simulate(_scenario(controllers=(controller,), realism=Realism.ideal_equivalent()), controller)
    for key in ("x_real", "x_nominal", "x_pred", "u", "d_hat_world", "solver_iterations", "bound_eq45"):
        np.testing.assert_array_equal(real[key], ideal[key], err_msg=key)


def test_zero_noise_kalman_loop_stays_on_the_ideal_one():
    rl = Realism.ideal_equivalent().model_copy(update={"estimator": Realism().estimator})
    ideal = simulate(_scenario(), "da-mpc")
    real = simulate(_scenario(realism=rl), "da-mpc")
    # attitude propagation with the mean of two gyro samples: O(dt^2 w_dot) per step (measured 4.6e-7)
    assert np.max(np.abs(real["x_est"] - real["x_real"])) < 1e-6
    assert np.max(np.abs(real["x_real"][:, :3] - ideal["x_real"][:, :3])) < 1e-6


def test_realistic_loop_runs_and_estimates():
    log = simulate(_scenario(duration=0.5, realism=Realism()), "da-mpc")
    e = log["x_est"] - log["x_real"]
    assert np.sqrt(np.mean(e[:, :3] ** 2)) < 3e-3  # the controller sees a ~mm estimate
    assert np.max(np.abs(e[:, :3])) > 1e-5  # and it is noisy, not the true state
    assert "thrust_applied" in log and np.all(np.isfinite(log["x_real"]))
    assert np.isfinite(log["bound_eq45"][0]) and log["bound_eq45"][0] > 0


@pytest.mark.parametrize("block, msg", [
    ({"mocap": {"position_std_m": -0.001}}, "realism.mocap.position_std_m"),
    ({"latency": {"mode": "fixed", "fixed_s": 0.0015}}, "realism.latency.fixed_s"),
    ({"rotor": {"time_constant_s": 0.0}}, "realism.rotor.time_constant_s"),
    ({"rotor": {"time_constant_s": -0.02}}, "realism.rotor.time_constant_s"),
    ({"noise_scale": -1.0}, "realism.noise_scale"),
])
def test_cli_rejects_bad_realism_with_one_line_and_exit_2(tmp_path, capsys, block, msg):
    s = _scenario().to_dict()
    s["realism"] = block
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(s))
    rc = cli.main(["run", str(f), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and msg in err, err
    assert not (tmp_path / "out" / "rl").exists()


def test_held_estimate_frame_setting_routes_the_estimate():
    """body (eq. 37b) holds the generalised force and turns it with the predicted attitude; world
    rotates it once with the start attitude. At a 33 deg tilt the horizon's predictions differ."""
    from dampc_drake.core.model.lie import quat_exp
    from dampc_drake.core.control.mpc import MpcController, MpcSettings

    ref = PiecewiseConstantReference(times=(0.0,), positions=((0.0, 0.0, 1.0),))
    x = hover_state((0.0, 0.0, 1.0))
    x[3:7] = quat_exp(np.array([np.deg2rad(33.0), 0.0, 0.0]))
    x[10:13] = [0.5, 0.0, 0.0]
    d_B = np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0])
    ocps = {f: MpcController(MpcSettings(mode="da", held_frame=f), ref, P).build_ocp(x, 0.0, d_B) for f in ("body", "world")}
    np.testing.assert_array_equal(ocps["body"].d_B, d_B)
    assert not np.any(ocps["body"].d_W) and not np.any(ocps["world"].d_B)
    U = np.full((20, 4), QuadrotorParams().hover_thrust)
    Xb, Xw = ocps["body"].rollout(U), ocps["world"].rollout(U)
    np.testing.assert_allclose(Xb[1, :3], Xw[1, :3], atol=1e-4)  # same start: same first step
    assert np.linalg.norm(Xb[-1, :3] - Xw[-1, :3]) > 0.01  # they differ over the horizon
    with pytest.raises(ValueError, match="held_frame"):
        MpcSettings(held_frame="inertial")


def test_cli_realistic_flag_adds_the_preset(tmp_path):
    f = tmp_path / "s.json"
    f.write_text(json.dumps(_scenario(duration=0.2).to_dict()))
    rc = cli.main(["run", str(f), "--realistic", "--out", str(tmp_path / "out"), "--quiet", "--no-replay", "--jobs", "1"])
    assert rc == 0
    doc = json.loads((tmp_path / "out" / "rl" / "metrics.json").read_text())
    assert doc["scenario"]["realism"] == Realism().to_dict()
    rc = cli.main(["run", str(f), "--out", str(tmp_path / "out2"), "--quiet", "--no-replay", "--jobs", "1"])
    assert rc == 0 and json.loads((tmp_path / "out2" / "rl" / "metrics.json").read_text())["scenario"]["realism"] is None
