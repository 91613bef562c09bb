"""Reference plants (MuJoCo, Drake MultibodyPlant) and signal sources.

The nominal model is stepped at the plant step (1 ms) with the same zero-order-hold inputs the plant
sampled, so MuJoCo's RK4 (same scheme, same step) agrees to round-off; Drake's discrete plant
(semi-implicit Euler) agrees to O(time_step).
"""
import mujoco
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dampc_drake.core import profiles as P
from dampc_drake.core.model.lie import quat_exp, quat_to_rot, state_difference
from dampc_drake.core.model.mjcf import load_model, quadrotor_mjcf
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.systems.mujoco_plant import MujocoQuadrotor
from dampc_drake.systems.plants import get_plant_state, make_plant, set_plant_state
from dampc_drake.systems.sources import DisturbanceSource, ReferenceSource

PARAMS = QuadrotorParams()
DT = 1e-3
U_OPEN = np.full(4, PARAMS.hover_thrust) + np.array([0.02, -0.01, -0.02, 0.015])  # small differential
D_OPEN = P.SinusoidalWrench(offset=(0.3, -0.2, 0.5, 0.002, -0.001, 0.001),
                            amplitude=(0.2, 0.1, -0.3, 0.001, 0.002, -0.001),
                            omega=(3.0, 5.0, 2.0, 4.0, 1.0, 6.0), phase=(0, 1, 2, 0, 1, 2))


def _x0():
    x = hover_state((0.2, -0.1, 1.0))
    x[3:7] = quat_exp(np.array([0.05, -0.03, 0.4]))
    x[7:10] = [0.1, -0.05, 0.02]
    x[10:] = [0.02, -0.01, 0.05]
    return x


def _build(kind, u, disturbance=None, log=True, time_step=DT, **kw):
    b = DiagramBuilder()
    plant = b.AddSystem(make_plant(kind, PARAMS, time_step, **kw))
    src = b.AddSystem(ConstantVectorSource(np.asarray(u, float)))
    b.Connect(src.get_output_port(), plant.GetInputPort("rotor_thrust"))
    if disturbance is not None:
        ds = b.AddSystem(DisturbanceSource(disturbance))
        b.Connect(ds.get_output_port(), plant.GetInputPort("disturbance_wrench"))
    logger = LogVectorOutput(plant.GetOutputPort("state"), b) if log else None
    return b.Build(), plant, logger


def _simulate(kind, u, disturbance, x0, T, time_step=DT):
    diagram, plant, logger = _build(kind, u, disturbance, time_step=time_step)
    sim = Simulator(diagram)
    set_plant_state(plant, sim.get_mutable_context(), x0)
    sim.AdvanceTo(T)
    return plant, sim, logger.FindLog(sim.get_context())


def _nominal(x0, u, disturbance, n):
    """Nominal RK4 at the plant step with the disturbance sampled at the step start (ZOH)."""
    model = QuadrotorModel(PARAMS)
    X = [x0]
    for k in range(n):
        d = np.zeros(6) if disturbance is None else disturbance.value(k * DT)
        X.append(model.step(X[-1], u, DT, d_W=d))
    return np.array(X)


def _errors(x_ref, x):
    e = state_difference(x_ref, x)
    return np.linalg.norm(e[:3]), np.linalg.norm(e[3:6])


# --- MJCF -------------------------------------------------------------------------------------

def test_mjcf_carries_params_exactly():
    params = QuadrotorParams(mass=1.7, inertia=(0.03, 0.031, 0.05), kappa=0.02)
    m = load_model(params)
    assert m.nbody == 2 and m.nq == 7 and m.nv == 6 and m.nu == 4
    assert m.body_mass[1] == 1.7, f"body mass {m.body_mass[1]} != 1.7"
    np.testing.assert_array_equal(m.body_inertia[1], [0.03, 0.031, 0.05], err_msg="diag inertia")
    np.testing.assert_array_equal(m.body_ipos[1], np.zeros(3), err_msg="CoM at body origin")
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[0.0, 20.0]] * 4, err_msg="ctrlrange")
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and m.opt.timestep == 1e-3
    assert "contype=\"0\"" in quadrotor_mjcf(params)
    # actuator generalized force == eq. 47 at a random attitude
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    d.qpos[3:7] = q / np.linalg.norm(q)
    u = rng.uniform(0.0, 20.0, 4)
    d.ctrl[:] = u
    mujoco.mj_forward(m, d)
    W = params.allocation @ u
    R = quat_to_rot(d.qpos[3:7].copy())
    np.testing.assert_allclose(d.qfrc_actuator[:3], R @ W[:3], atol=1e-12, err_msg="world force = R B_f u")
    np.testing.assert_allclose(d.qfrc_actuator[3:], W[3:], atol=1e-12, err_msg="body torque = B_tau u")


def test_full_inertia_mjcf_matches_params():
    J = np.array([[0.04, 0.002, -0.001], [0.002, 0.05, 0.003], [-0.001, 0.003, 0.08]])
    m = load_model(QuadrotorParams(inertia=tuple(map(tuple, J))))
    Rp = np.empty(9)
    mujoco.mju_quat2Mat(Rp, m.body_iquat[1])
    Rp = Rp.reshape(3, 3)
    np.testing.assert_allclose(Rp @ np.diag(m.body_inertia[1]) @ Rp.T, J, atol=1e-12,
                               err_msg="fullinertia round trip")


# --- MuJoCo plant -----------------------------------------------------------------------------

def test_hover_holds_still_for_2s():
    x0 = hover_state((0.0, 0.0, 1.0))
    plant, sim, log = _simulate("mujoco", np.full(4, PARAMS.hover_thrust), None, x0, 2.0)
    drift = np.max(np.linalg.norm(log.data()[:3].T - x0[:3], axis=1))
    assert drift < 1e-6, f"hover drift {drift:.3e} m over 2 s"
    assert log.sample_times()[-1] == pytest.approx(2.0)
    assert not plant._data.warning.number.any(), f"MuJoCo warnings {plant._data.warning.number}"


@pytest.mark.parametrize("kind", ["mujoco", "drake"])
def test_state_roundtrip(kind):
    x0 = _x0()
    plant = make_plant(kind, PARAMS)
    ctx = plant.CreateDefaultContext()
    np.testing.assert_allclose(get_plant_state(plant, ctx)[:7], hover_state()[:7], atol=0,
                               err_msg="default context is the default initial_state")
    plant.set_initial_state(ctx, x0)
    np.testing.assert_allclose(plant.GetOutputPort("state").Eval(ctx), x0, atol=1e-15,
                               err_msg=f"{kind}: state output after set_initial_state")


def test_nominal_model_matches_mujoco_open_loop():
    x0, n = _x0(), 1000
    plant, sim, log = _simulate("mujoco", U_OPEN, D_OPEN, x0, n * DT)
    X = _nominal(x0, U_OPEN, D_OPEN, n)
    assert log.data().shape == (13, n + 1)
    worst_p = worst_a = 0.0
    for k in range(n + 1):
        ep, ea = _errors(X[k], log.data()[:, k])
        worst_p, worst_a = max(worst_p, ep), max(worst_a, ea)
    assert worst_p < 1e-3 and worst_a < 1e-3, f"position {worst_p:.2e} m, attitude {worst_a:.2e} rad"
    # same scheme and step: round-off level (guards against an integrator mismatch)
    assert worst_p < 1e-9 and worst_a < 1e-9, f"RK4 vs RK4: position {worst_p:.2e}, attitude {worst_a:.2e}"
    motion = np.linalg.norm(state_difference(x0, X[-1])[:6])
    assert motion > 0.1, f"test trajectory should move (moved {motion:.3f})"
    assert not plant._data.warning.number.any()


def test_drake_plant_matches_mujoco_open_loop():
    x0, n = _x0(), 1000
    _, _, log_m = _simulate("mujoco", U_OPEN, D_OPEN, x0, n * DT)
    _, _, log_d = _simulate("drake", U_OPEN, D_OPEN, x0, n * DT)
    np.testing.assert_array_equal(log_m.sample_times(), log_d.sample_times())
    errs = np.array([_errors(log_m.data()[:, k], log_d.data()[:, k]) for k in range(n + 1)])
    assert errs[:, 0].max() < 1e-3, f"Drake vs MuJoCo position error {errs[:, 0].max():.2e} m"
    assert errs[:, 1].max() < 1e-3, f"Drake vs MuJoCo attitude error {errs[:, 1].max():.2e} rad"


def test_continuous_drake_plant_matches_nominal():
    """time_step=0: continuous MultibodyPlant, tight integrator; constant inputs (no ZOH question)."""
    x0 = _x0()
    d = P.SinusoidalWrench(offset=(0.3, -0.2, 0.5, 0.002, -0.001, 0.001))
    diagram, plant, _ = _build("drake", U_OPEN, d, log=False, time_step=0.0)
    sim = Simulator(diagram)
    sim.get_mutable_integrator().set_target_accuracy(1e-9)
    set_plant_state(plant, sim.get_mutable_context(), x0)
    sim.AdvanceTo(1.0)
    ep, ea = _errors(_nominal(x0, U_OPEN, d, 1000)[-1], get_plant_state(plant, sim.get_context()))
    assert ep < 1e-6 and ea < 1e-6, f"continuous Drake vs nominal: {ep:.2e} m, {ea:.2e} rad"


def test_thrust_clipped_to_ctrlrange():
    """Thrusts above u_max act as u_max (MuJoCo ctrlrange; Saturation-like clip in the Drake plant)."""
    x0 = hover_state((0.0, 0.0, 1.0))
    u_big, u_max = np.array([25.0, 21.0, 30.0, 20.5]), np.full(4, PARAMS.u_max)
    for kind in ("mujoco", "drake"):
        _, _, log_big = _simulate(kind, u_big, None, x0, 0.2)
        _, _, log_max = _simulate(kind, u_max, None, x0, 0.2)
        np.testing.assert_array_equal(log_big.data(), log_max.data(), err_msg=f"{kind}: clip to u_max")
    ep, _ = _errors(_nominal(x0, u_max, None, 200)[-1], log_big.data()[:, -1])
    assert ep < 5e-3, f"Drake plant at u_max vs nominal after 0.2 s: {ep:.2e} m (semi-implicit Euler)"


# --- determinism ------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["mujoco", "drake"])
def test_determinism_and_cloned_context(kind):
    diagram, plant, logger = _build(kind, U_OPEN, D_OPEN)

    def run(context):
        sim = Simulator(diagram, context)
        sim.AdvanceTo(0.3)
        log = logger.FindLog(sim.get_context())
        return log.sample_times().copy(), log.data().copy()

    ctx = diagram.CreateDefaultContext()
    set_plant_state(plant, ctx, _x0())
    ctx_clone = ctx.Clone()
    t1, x1 = run(ctx.Clone())
    t2, x2 = run(ctx.Clone())
    t3, x3 = run(ctx_clone)
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(x1, x2, err_msg=f"{kind}: two runs differ")
    np.testing.assert_array_equal(x1, x3, err_msg=f"{kind}: cloned context re-simulates differently")
    # re-simulating the same context after resetting it
    sim = Simulator(diagram)
    for _ in range(2):
        sim.get_mutable_context().SetTime(0.0)
        sim.get_mutable_context().SetStateAndParametersFrom(ctx)
        sim.Initialize()
        sim.AdvanceTo(0.3)
        np.testing.assert_array_equal(get_plant_state(plant, sim.get_context()), x1[:, -1],
                                      err_msg=f"{kind}: re-initialised simulator")


# --- bad input --------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["mujoco", "drake"])
def test_non_finite_input_raises_naming_value(kind):
    for port, bad in (("rotor_thrust", [5.0, np.nan, 5.0, 5.0]),
                      ("disturbance_wrench", [0.0, 0.0, np.inf, 0.0, 0.0, 0.0])):
        plant = make_plant(kind, PARAMS)
        ctx = plant.CreateDefaultContext()
        plant.GetInputPort("rotor_thrust").FixValue(ctx, np.full(4, PARAMS.hover_thrust))
        plant.GetInputPort(port).FixValue(ctx, np.array(bad))
        sim = Simulator(plant, ctx)
        with pytest.raises((ValueError, RuntimeError), match=f"{port}.*(nan|inf)"):
            sim.AdvanceTo(0.01)


@pytest.mark.parametrize("kind", ["mujoco", "drake"])
def test_wrong_size_input_raises(kind):
    plant = make_plant(kind, PARAMS)
    ctx = plant.CreateDefaultContext()
    with pytest.raises(RuntimeError, match="size=4 for input port 'rotor_thrust'.*size=3"):
        plant.GetInputPort("rotor_thrust").FixValue(ctx, np.zeros(3))
    with pytest.raises(RuntimeError, match="size=6 for input port 'disturbance_wrench'.*size=5"):
        plant.GetInputPort("disturbance_wrench").FixValue(ctx, np.zeros(5))


def test_plant_errors():
    with pytest.raises(ValueError, match="'bullet'"):
        make_plant("bullet", PARAMS)
    with pytest.raises(ValueError, match="time_step"):
        MujocoQuadrotor(PARAMS, time_step=-1e-3)
    with pytest.raises(ValueError, match="quaternion"):
        make_plant("mujoco", PARAMS, initial_state=np.r_[0, 0, 0, 2.0, 0, 0, 0, np.zeros(6)])
    with pytest.raises(ValueError, match="shape"):
        make_plant("drake", PARAMS, initial_state=np.zeros(12))
    plant = make_plant("mujoco", PARAMS)
    sim = Simulator(plant)  # rotor_thrust not connected
    with pytest.raises(RuntimeError, match="rotor_thrust"):
        sim.AdvanceTo(0.01)


# --- sources and profiles ---------------------------------------------------------------------

def test_scenario_profiles():
    d1 = P.scenario1_disturbance()
    np.testing.assert_array_equal(d1.value(0.0), [0, 0, -3, 0, 0, 0])
    np.testing.assert_array_equal(d1.value(3.999), [0, 0, -3, 0, 0, 0])
    np.testing.assert_array_equal(d1.value(4.0), [3, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(d1.value(8.0), [3, 0, 0, 0, 0, 0])
    t = 0.37
    np.testing.assert_allclose(P.scenario2_disturbance().value(t), [
        1.2 + 0.15 * np.sin(0.4 * np.pi * t), 0.5 + 0.2 * np.sin(2 * np.pi * t), 2 + 0.4 * np.sin(np.pi * t),
        0, 0, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(P.scenario3_disturbance().value(t),
                               np.sin(np.pi * t / 7) * np.array([0.5, 0.5, -0.5, 0.1, 0.1, 0.1]), atol=1e-15)
    c = P.scenario2_reference()
    np.testing.assert_allclose(c.value(0.0), [1, 0, 1], atol=1e-15)
    np.testing.assert_allclose(c.value(2.5), [0, 1, 1], atol=1e-12, err_msg="CCW: quarter turn reaches +y")
    np.testing.assert_allclose(c.value(20.0), [1, 0, 1], atol=1e-12, err_msg="two turns in 20 s")
    lin = P.scenario3_reference()
    np.testing.assert_allclose(lin.value(5.0), [2.5, 0, 2])
    np.testing.assert_allclose(lin.value(12.0), [5, 0, 2])
    np.testing.assert_allclose(lin.velocity(12.0), [0, 0, 0])
    r1 = P.scenario1_reference()
    np.testing.assert_array_equal(r1.value(1.0), [0, 0, 0.5])
    np.testing.assert_array_equal(r1.value(4.0), [1, 0, 1])


@pytest.mark.parametrize("ref", [P.CircleReference(center=(0.5, -1.0), radius=2.0, period=7.0, z=1.5, ccw=False),
                                 P.LinearReference(p0=(1, 2, 3), p1=(-1, 0, 4), duration=3.0),
                                 P.PiecewiseConstantReference()])
def test_reference_velocity_is_derivative(ref):
    ts = np.array([0.3, 1.1, 2.2, 4.5, 6.6])
    h = 1e-6
    fd = (ref.values(ts + h) - ref.values(ts - h)) / (2 * h)
    np.testing.assert_allclose(ref.velocities(ts), fd, atol=1e-6, err_msg=f"{ref}")
    np.testing.assert_array_equal(ref.values(ts)[2], ref.value(ts[2]))


@pytest.mark.parametrize("make, match", [
    (lambda: P.PiecewiseConstantWrench(times=(0.0, 4.0), wrenches=((0,) * 6,)), "wrenches"),
    (lambda: P.PiecewiseConstantWrench(times=(4.0, 0.0), wrenches=((0,) * 6,) * 2), "increasing"),
    (lambda: P.SinusoidalWrench(offset=(0, 0, np.nan, 0, 0, 0)), "offset"),
    (lambda: P.SinusoidalWrench(omega=(1, 2, 3)), "omega"),
    (lambda: P.CircleReference(radius=-1.0), "radius"),
    (lambda: P.LinearReference(duration=0.0), "duration"),
    (lambda: P.PiecewiseConstantReference(positions=((0, 0), (1, 1))), "positions"),
])
def test_bad_profiles_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_sources_are_pure_functions_of_time():
    d = DisturbanceSource(P.scenario2_disturbance())
    r = ReferenceSource(P.scenario2_reference())
    assert d.num_continuous_states() == 0 and d.num_discrete_state_groups() == 0
    assert r.num_continuous_states() == 0 and r.num_discrete_state_groups() == 0
    for sys_, port, f in ((d, "disturbance_wrench", d.profile.value), (r, "position_reference", r.profile.value),
                          (r, "velocity_reference", r.profile.velocity)):
        ctx = sys_.CreateDefaultContext()
        for t in (0.0, 1.234, 7.5):
            ctx.SetTime(t)
            np.testing.assert_array_equal(sys_.GetOutputPort(port).Eval(ctx), f(t), err_msg=f"{port} at t={t}")
    with pytest.raises(ValueError, match="6-D wrench"):
        DisturbanceSource(P.scenario2_reference())
    with pytest.raises(ValueError, match="position reference"):
        ReferenceSource(P.scenario1_disturbance())


# --- Python-free output paths (systems/mujoco_plant.py state group, systems/sources.py) ---------

def test_free_joint_state_map_is_numpys_bit_for_bit():
    """The compiled qpos/qvel -> x map sums R^T v in index order, each product rounded: the same
    bits as those sums written out (the same on every host), and numpy's R.T @ v (BLAS, whose
    rounding depends on the host's kernel) to round-off."""
    from dampc_drake.core.model.state_maps import free_joint_state_into
    rng = np.random.default_rng(7)
    x = np.empty(13)
    for _ in range(2000):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        qpos = np.r_[rng.normal(size=3), q]
        qvel = rng.normal(size=6) * 10.0 ** rng.uniform(-6, 2)
        free_joint_state_into(qpos, qvel, x)
        R = quat_to_rot(q)
        v = qvel
        vB = [R[0, i] * v[0] + R[1, i] * v[1] + R[2, i] * v[2] for i in range(3)]
        want = np.r_[qpos, vB, qvel[3:]]
        assert np.array_equal(x.view(np.int64), want.view(np.int64)), (qpos, qvel)
        np.testing.assert_allclose(x[7:10], R.T @ qvel[:3], rtol=0, atol=1e-15 * np.abs(qvel[:3]).max())


@pytest.mark.parametrize("com", [None, (0.01, -0.02, 0.005)])
def test_mujoco_state_port_is_the_x_of_the_mujoco_state(com):
    """The state port reads discrete group 1, which each step (and set_initial_state) must keep
    equal to the x of MuJoCo's integration state in group 0, bit for bit."""
    diagram, plant, logger = _build("mujoco", U_OPEN, D_OPEN, com_offset=com)
    sim = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    set_plant_state(plant, ctx, _x0())
    port = plant.GetOutputPort("state")

    def check():
        x = port.Eval(ctx)
        want = plant.x_from_mj_state(ctx.get_discrete_state(0).value())
        assert np.array_equal(x, want) and np.array_equal(get_plant_state(plant, ctx), want)
        return x

    x0 = check()
    np.testing.assert_allclose(x0, _x0(), atol=1e-15)
    for T in (0.001, 0.0105, 0.2):
        sim.AdvanceTo(T)
        check()
    assert not np.allclose(port.Eval(ctx)[7:10], x0[7:10]), "the plant moved"


def _ulp_times(times):
    out = [-1.0, 0.0, 1e-300, 1e3]
    for b in times:
        t = b
        for _ in range(3):
            t = np.nextafter(t, -np.inf)
        for _ in range(7):
            out.append(float(t))
            t = np.nextafter(t, np.inf)
    return out


def test_piecewise_constant_disturbance_source_is_the_profile_bit_for_bit():
    from pydrake.systems.primitives import TrajectorySource
    from dampc_drake.systems.sources import disturbance_source
    profiles = [P.scenario1_disturbance(), P.PiecewiseConstantWrench(times=(0.3,), wrenches=((1.0, 2, 3, 4, 5, 6),)),
                P.PiecewiseConstantWrench(times=(-0.5, 0.1, 0.7, 2.3),
                                          wrenches=((1e-3, 0, 0, 0, 0, 0), (0, -2.5, 0, 0, 1e-4, 0),
                                                    (0.1, 0.2, 0.3, 0, 0, 0), (7.0, 0, 0, 0, 0, -1e-6)))]
    for prof in profiles:
        src = disturbance_source(prof)
        assert isinstance(src, TrajectorySource), prof
        ctx = src.CreateDefaultContext()
        for t in _ulp_times(prof.times) + list(np.arange(0.0, 3.0, 1e-3)):
            ctx.SetTime(t)
            v = src.get_output_port(0).Eval(ctx)
            assert np.array_equal(v.view(np.int64), prof.value(float(t)).view(np.int64)), (prof, t, v)
    # a negative zero would come out as +0.0 from the polynomial, other profiles are Python
    neg = P.PiecewiseConstantWrench(times=(0.0,), wrenches=((-0.0, 0, 0, 0, 0, 0),))
    assert isinstance(disturbance_source(neg), DisturbanceSource)
    assert isinstance(disturbance_source(P.scenario2_disturbance()), DisturbanceSource)


# --- the scratch MjData: skipped copy-in only when it is a no-op --------------------------------

def _plant_alone(com=None):
    plant = MujocoQuadrotor(PARAMS, DT, com_offset=com)
    ctx = plant.CreateDefaultContext()
    plant.GetInputPort("rotor_thrust").FixValue(ctx, U_OPEN)
    plant.GetInputPort("disturbance_wrench").FixValue(ctx, D_OPEN.value(0.0))
    return plant, ctx


def _step(plant, ctx):
    """One periodic update of ``plant`` in ``ctx`` (what the Simulator does at a step), in place."""
    ctx.SetDiscreteState(plant.EvalUniquePeriodicDiscreteUpdate(ctx))
    ctx.SetTime(ctx.get_time() + DT)


@pytest.mark.parametrize("com", [None, (0.01, -0.02, 0.005)])
def test_interleaved_contexts_step_as_if_alone(com):
    """Two contexts of one MujocoQuadrotor (one scratch MjData) stepped alternately -- same time,
    different states -- each give exactly the states of a plant stepping only that context; so
    does a context whose MuJoCo state was changed by one ulp of one velocity between steps
    (skipping the copy into the scratch MjData must need bit-for-bit equality, module docstring
    of core/model/plant_io.py)."""
    x_a, x_b = _x0(), _x0()
    x_b[7] += 0.3
    solo = []
    for x in (x_a, x_b):
        plant, ctx = _plant_alone(com)
        plant.set_initial_state(ctx, x)
        traj = []
        for _ in range(20):
            _step(plant, ctx)
            traj.append(ctx.get_discrete_state(0).value().copy())
        solo.append(np.array(traj))
        assert not np.array_equal(traj[0], traj[-1]), "the plant moved"
    plant, ctx_a = _plant_alone(com)
    ctx_b = ctx_a.Clone()
    plant.set_initial_state(ctx_a, x_a)
    plant.set_initial_state(ctx_b, x_b)
    for k in range(20):
        for ctx, ref in ((ctx_a, solo[0]), (ctx_b, solo[1])):
            _step(plant, ctx)
            assert ctx.get_discrete_state(0).value().tobytes() == ref[k].tobytes(), k
    # one ulp of one qvel entry written into the Context between two steps of it (stepped last,
    # so the scratch MjData holds its state but for that ulp)
    _step(plant, ctx_a)
    s = ctx_a.get_discrete_state(0).value().copy()
    s[plant._iv + 1] = np.nextafter(s[plant._iv + 1], np.inf)
    ctx_a.SetDiscreteState(0, s)
    _step(plant, ctx_a)
    fresh, ctx_f = _plant_alone(com)
    ctx_f.SetTime(ctx_a.get_time() - DT)
    ctx_f.SetDiscreteState(0, s)
    _step(fresh, ctx_f)
    assert ctx_a.get_discrete_state(0).value().tobytes() == ctx_f.get_discrete_state(0).value().tobytes()
    assert ctx_a.get_discrete_state(1).value().tobytes() == ctx_f.get_discrete_state(1).value().tobytes()
    # set_initial_state (which writes the scratch MjData) between steps
    plant.set_initial_state(ctx_b, x_a)
    _step(plant, ctx_b)
    assert ctx_b.get_discrete_state(0).value().tobytes() == solo[0][0].tobytes()
    # mj_state_from_x (it builds the state in the scratch MjData) between two steps of one context
    ref = ctx_f  # of the other plant
    ref.SetTime(ctx_b.get_time())
    ref.SetDiscreteState(ctx_b.get_discrete_state())
    _step(fresh, ref)
    plant.mj_state_from_x(x_b)
    _step(plant, ctx_b)
    assert ctx_b.get_discrete_state(0).value().tobytes() == ref.get_discrete_state(0).value().tobytes()


@pytest.mark.parametrize("name", ["scenario2", "scenario3"])
def test_sampled_sinusoidal_source_is_the_profile_at_the_plant_steps(name):
    """disturbance_source(profile, dt, T) of a SinusoidalWrench is a C++ TrajectorySource equal,
    bit for bit, to the profile's own numpy evaluation at every t_k = k dt up to past T, holding
    d(t_k) in between; driving a plant and a logger at dt it gives the same logs, bit for bit, as
    the Python DisturbanceSource (the times the closed loop reads it)."""
    from pydrake.systems.primitives import TrajectorySource
    from dampc_drake import builtin_scenarios
    from dampc_drake.systems.sources import disturbance_source
    sc = builtin_scenarios.get(name)
    prof = sc.disturbance
    T = float(sc.duration)
    src = disturbance_source(prof, DT, T)
    assert isinstance(src, TrajectorySource)
    ctx = src.CreateDefaultContext()
    port = src.get_output_port(0)
    for k in range(int(round(T / DT)) + 2):
        t = k * DT
        ctx.SetTime(t)
        assert port.Eval(ctx).tobytes() == prof.value(t).tobytes(), (name, t)
    ctx.SetTime(0.0105)  # between steps: the sample of the step
    assert port.Eval(ctx).tobytes() == prof.value(0.01).tobytes()

    def run(source):
        b = DiagramBuilder()
        plant = b.AddSystem(make_plant("mujoco", PARAMS, DT))
        u = b.AddSystem(ConstantVectorSource(U_OPEN))
        s = b.AddSystem(source)
        b.Connect(u.get_output_port(), plant.GetInputPort("rotor_thrust"))
        b.Connect(s.get_output_port(0), plant.GetInputPort("disturbance_wrench"))
        lx = LogVectorOutput(plant.GetOutputPort("state"), b, DT)
        ld = LogVectorOutput(s.get_output_port(0), b, DT)
        sim = Simulator(b.Build())
        set_plant_state(plant, sim.get_mutable_context(), _x0())
        sim.AdvanceTo(0.7)
        c = sim.get_context()
        return [lg.FindLog(c).data().tobytes() for lg in (lx, ld)]

    assert run(disturbance_source(prof, DT, 0.7)) == run(DisturbanceSource(prof))
    # no period or duration, or a negative zero among the samples: the Python source
    assert isinstance(disturbance_source(prof), DisturbanceSource)
    neg = P.SinusoidalWrench(offset=(-0.0, 0, 0, 0, 0, 0), amplitude=(-1.0, 0, 0, 0, 0, 0), omega=(1.0,) * 6)
    assert np.signbit(neg.value(0.0)[0])  # -0.0 + -1 sin(0) = -0.0
    assert isinstance(disturbance_source(neg, DT, 1.0), DisturbanceSource)
    with pytest.raises(ValueError, match="sample_period"):
        disturbance_source(prof, 0.0, 1.0)


def test_sampled_source_keeps_python_past_max_samples():
    """A run longer than ``sources.MAX_SAMPLES`` plant steps keeps the Python source (the table's
    memory grows with the duration, about 1.6 kB per sample); one just inside it is tabulated."""
    from pydrake.systems.primitives import TrajectorySource
    from dampc_drake.systems import sources
    prof = P.SinusoidalWrench(amplitude=(1.0, 0, 0, 0, 0, 0), omega=(2.0,) * 6)
    inside = (sources.MAX_SAMPLES - 2) * DT
    assert isinstance(sources.disturbance_source(prof, DT, inside), TrajectorySource)
    assert isinstance(sources.disturbance_source(prof, DT, inside + 2 * DT), DisturbanceSource)
