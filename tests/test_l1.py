"""L1 adaptive augmentation (core.control.l1, systems.l1_system) on the nominal quadrotor model at 1 ms.

The "MPC" is either the hover thrust (open loop) or a small PD position/attitude controller
written here; the plant is ``QuadrotorModel.step`` with a world-frame disturbance wrench.
"""
import numpy as np
import pytest
from numpy.testing import assert_allclose
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from dampc_drake.core.control.l1 import L1Augmentation, L1Params
from dampc_drake.core.model.lie import quat_to_rot
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.systems.l1_system import L1AugmentationSystem

P = QuadrotorParams()
MODEL = QuadrotorModel(P)
H = 1e-3  # plant step [s]
A4 = P.allocation[2:6, :]
A4INV = np.linalg.inv(A4)
HOVER = np.full(4, P.hover_thrust)
P_REF = np.array([0.0, 0.0, 1.0])


def pd_controller(x):
    """Near-hover PD: position -> thrust and tilt, attitude (small angle) -> torques; rotor thrusts."""
    R = quat_to_rot(x[3:7])
    v_W = R @ x[7:10]
    a_des = -4.0 * (x[:3] - P_REF) - 3.0 * v_W
    F = P.mass * (a_des + np.array([0.0, 0.0, P.gravity]))
    b3d = F / np.linalg.norm(F)
    b1d = np.cross(np.cross(b3d, [1.0, 0.0, 0.0]), b3d)  # yaw 0
    b1d /= np.linalg.norm(b1d)
    Rd = np.column_stack([b1d, np.cross(b3d, b1d), b3d])
    E = 0.5 * (Rd.T @ R - R.T @ Rd)
    e_R = np.array([E[2, 1], E[0, 2], E[1, 0]])
    tau = -np.array([4.0, 4.0, 2.0]) * e_R - np.array([0.6, 0.6, 0.4]) * x[10:13]
    T = F @ R[:, 2]
    return np.clip(A4INV @ np.concatenate([[T], tau]), P.u_min, P.u_max)


def run(d_W, seconds, controller=None, l1=None, x0=None):
    """Closed loop at 1 ms: L1 update on x_k, plant step with its output. Returns logs."""
    aug = L1Augmentation(P, l1 or L1Params())
    x = hover_state(P_REF) if x0 is None else x0.copy()
    s = aug.initial(x)
    n = int(round(seconds / H))
    X, U, Y, S = np.empty((n + 1, 13)), np.empty((n, 4)), np.empty((n, 4)), np.empty((n, 6))
    X[0] = x
    for k in range(n):
        u_mpc = HOVER if controller is None else controller(x)
        if l1 is False:
            u = u_mpc
        else:
            s, u = aug.update(s, x, u_mpc)
            Y[k], S[k] = aug.matched_estimate(s), aug.sigma_hat(s)
        x = MODEL.step(x, u, H, d_W=d_W)
        X[k + 1], U[k] = x, u
    return X, U, Y, S


def settle_time(signal, target, rel):
    """First time [s] after which |signal - target| <= rel |target| for good."""
    bad = np.flatnonzero(np.abs(signal - target) > rel * abs(target))
    return 0.0 if bad.size == 0 else (bad[-1] + 1) * H


def test_matched_thrust_disturbance_is_estimated_and_cancelled():
    # 3 N along world -z on a level body: body z force -3 N -> sigma_m0 = -3 N, u_ad = +3 N.
    d_W = np.array([0.0, 0.0, -3.0, 0.0, 0.0, 0.0])
    X, U, Y, S = run(d_W, 0.6)
    t95 = settle_time(Y[:, 0], -3.0, 0.05)
    assert t95 < 0.5, f"thrust estimate within 5 % of -3 N only after {t95:.3f} s (final {Y[-1, 0]:.4f} N)"
    assert_allclose(Y[-1], [-3.0, 0, 0, 0], atol=0.03, err_msg="filtered matched estimate at 0.6 s")
    assert_allclose(U[-1].sum() - 4 * P.hover_thrust, 3.0, atol=0.03, err_msg="extra collective thrust")
    # vertical acceleration cancelled: over the last 0.2 s it is < 2 % of the uncompensated 3/m
    vz = X[:, 9]
    acc = (vz[-1] - vz[-201]) / 0.2
    assert abs(acc) < 0.02 * 3.0 / P.mass, f"residual vertical acceleration {acc:.4g} m/s^2"
    # open loop keeps the velocity gained while the filter converged (~3 N / (m omega_c) = 2.8 cm/s)
    assert np.max(np.abs(X[:, :3] - P_REF)) < 0.03, "body left the hover point by > 3 cm in 0.6 s (open loop)"

    # in closed loop with the PD 'MPC', L1 removes the PD's steady-state offset 3 N / (m * 4/s^2)
    Xpd, *_ = run(d_W, 3.0, controller=pd_controller, l1=False)
    Xl1, Ul1, *_ = run(d_W, 3.0, controller=pd_controller)
    e_pd, e_l1 = abs(Xpd[-1, 2] - 1.0), abs(Xl1[-1, 2] - 1.0)
    assert e_pd > 0.3 and e_l1 < 0.02 * e_pd, f"steady z error PD {e_pd:.4f} m vs PD+L1 {e_l1:.5f} m"


def test_body_torque_disturbance_is_cancelled():
    tau = np.array([0.15, -0.10, 0.05])  # N m, world = body frame for the level start
    d_W = np.concatenate([np.zeros(3), tau])
    Xpd, *_ = run(d_W, 2.0, controller=pd_controller, l1=False)
    X, U, Y, S = run(d_W, 2.0, controller=pd_controller)
    R = quat_to_rot(X[-1, 3:7])
    tau_B = R.T @ tau
    assert_allclose(S[-1, 1:4], tau_B, rtol=0.02, atol=1e-3, err_msg="raw torque estimate")
    assert_allclose(Y[-1, 1:4], tau_B, rtol=0.02, atol=1e-3, err_msg="filtered torque estimate")
    for i in range(3):
        t95 = settle_time(Y[:, 1 + i], tau[i], 0.05)
        assert t95 < 0.5, f"torque axis {i}: within 5 % only after {t95:.3f} s"
    tilt_pd = np.linalg.norm(Xpd[-1, 4:7])
    tilt_l1 = np.linalg.norm(X[-1, 4:7])
    assert tilt_pd > 0.01 and tilt_l1 < 0.05 * tilt_pd, f"steady attitude error PD {tilt_pd:.4g} vs L1 {tilt_l1:.4g}"
    assert np.max(np.abs(X[:, 10:13])) < 0.5, "body rates stayed small"


def test_unmatched_force_is_estimated_not_compensated():
    d_W = np.array([3.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # +x world = body x for the level body
    X, U, Y, S = run(d_W, 0.3)
    assert_allclose(S[-1, 4:6], [3.0, 0.0], rtol=0.01, atol=1e-3, err_msg="unmatched (body f_x, f_y) estimate")
    assert np.max(np.abs(Y[:, 0])) < 0.01, f"thrust channel picked up {np.max(np.abs(Y[:, 0])):.3g} N"
    assert np.max(np.abs(Y[:, 1:4])) < 1e-6, "torque channels picked up an unmatched force"
    assert_allclose(U, np.broadcast_to(HOVER, U.shape), atol=0.01, err_msg="u_ad stays ~0 under an unmatched force")


def test_outputs_within_rotor_limits_and_nonfinite_input_holds():
    rng = np.random.default_rng(7)
    for trial in range(3):
        d_W = np.concatenate([rng.uniform(-30, 30, 3), rng.uniform(-2, 2, 3)])
        X, U, Y, S = run(d_W, 0.3, controller=pd_controller)
        assert np.all(np.isfinite(U)), f"trial {trial}: non-finite output"
        assert U.min() >= P.u_min and U.max() <= P.u_max, \
            f"trial {trial} d_W={d_W}: output range [{U.min():.3f}, {U.max():.3f}] N"
    aug = L1Augmentation(P)
    x = hover_state(P_REF)
    s, u = aug.update(aug.initial(x), x, HOVER + 1.0)
    for bad_x, bad_u in [(np.full(13, np.nan), HOVER), (x, np.array([np.inf, 1, 1, 1]))]:
        s2, u2 = aug.update(s, bad_x, bad_u)
        assert_allclose(u2, u, err_msg="non-finite input must hold the last output")
        assert_allclose(s2[:20], s[:20], err_msg="non-finite input must freeze the L1 state")
        assert aug.skipped_updates(s2) == 1
    s3, u3 = aug.update(s2, x, HOVER)
    assert aug.skipped_updates(s3) == 0 and np.all(np.isfinite(s3)), "finite input re-synchronises"
    assert_allclose(aug.sigma_hat(s3), aug.sigma_hat(s), err_msg="resync keeps the estimate")


class _Plant(LeafSystem):
    """QuadrotorModel stepped at H (offset 0) with a constant world wrench; port 'rotor_thrust', 'state'."""

    def __init__(self, x0, d_W, nan_after=None):
        super().__init__()
        self._d_W = np.array(d_W, dtype=float)
        self._nan_after = nan_after
        self.DeclareVectorInputPort("rotor_thrust", 4)
        self.DeclareDiscreteState(BasicVector(x0))
        self.DeclareVectorOutputPort("state", 13, self._calc, prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(H, 0.0, self._step)

    def _calc(self, context, output):
        x = context.get_discrete_state(0).get_value()
        if self._nan_after is not None and context.get_time() > self._nan_after:
            x = np.full(13, np.nan)
        output.SetFromVector(x)

    def _step(self, context, ds):
        x = context.get_discrete_state(0).get_value()
        ds.get_mutable_vector(0).SetFromVector(MODEL.step(x, self.get_input_port(0).Eval(context), H,
                                                          d_W=self._d_W))


def _diagram(x0, d_W, nan_after=None):
    b = DiagramBuilder()
    plant = b.AddSystem(_Plant(x0, d_W, nan_after))
    l1 = b.AddSystem(L1AugmentationSystem(P, L1Params(), initial_state=x0, offset=H / 2))
    mpc = b.AddSystem(ConstantVectorSource(HOVER))
    b.Connect(plant.get_output_port(0), l1.GetInputPort("plant_state"))
    b.Connect(mpc.get_output_port(0), l1.GetInputPort("mpc_input"))
    b.Connect(l1.GetOutputPort("rotor_thrust"), plant.get_input_port(0))
    return b.Build(), plant, l1


def test_drake_system_matches_pure_function_and_clone_resimulates():
    x0 = hover_state(P_REF)
    d_W = np.array([0.5, 0.0, -3.0, 0.05, -0.02, 0.01])
    diagram, plant, l1 = _diagram(x0, d_W)
    assert not l1.HasAnyDirectFeedthrough(), "outputs must read only the discrete state"
    sim = Simulator(diagram)
    sim.AdvanceTo(0.0105)  # plant ticks 0..10 ms, L1 ticks 0.5..9.5 ms (10 updates)
    s_drake = l1.get_l1_state(sim.get_context())
    aug = L1Augmentation(P, L1Params())
    s, x, u = aug.initial(x0), x0.copy(), HOVER.copy()
    for k in range(11):
        x = MODEL.step(x, u, H, d_W=d_W)
        if k < 10:
            s, u = aug.update(s, x, HOVER)
    assert_allclose(s_drake, s, rtol=0, atol=1e-12, err_msg="Drake L1 state vs pure update loop")
    assert_allclose(l1.GetOutputPort("rotor_thrust").Eval(l1.GetMyContextFromRoot(sim.get_context())), u,
                    atol=1e-12, err_msg="rotor_thrust output")
    # a cloned context re-simulates identically
    ctx2 = sim.get_context().Clone()
    sim.AdvanceTo(0.05)
    sim2 = Simulator(diagram, ctx2)
    sim2.AdvanceTo(0.05)
    assert_allclose(l1.get_l1_state(sim2.get_context()), l1.get_l1_state(sim.get_context()), rtol=0, atol=0,
                    err_msg="clone re-simulation")
    # non-finite plant state after 20 ms: output held, skipped updates counted, no exception
    diagram, plant, l1 = _diagram(x0, d_W, nan_after=0.02)
    sim = Simulator(diagram)
    sim.AdvanceTo(0.0201)
    u_before = l1.get_l1_state(sim.get_context())[16:20]
    sim.AdvanceTo(0.03)
    c = l1.GetMyContextFromRoot(sim.get_context())
    assert_allclose(l1.GetOutputPort("rotor_thrust").Eval(c), u_before, err_msg="held output on NaN state")
    assert l1.GetOutputPort("skipped_updates").Eval(c)[0] >= 9


def test_rotor_thrust_port_is_the_states_output_thrusts():
    """rotor_thrust reads a second discrete group (a state port, no Python): the update and
    set_initial_state must keep it equal to the L1 state's IDX_U entries, bit for bit."""
    from dampc_drake.core.control.l1 import IDX_U
    x0 = hover_state(P_REF)
    diagram, plant, l1 = _diagram(x0, np.array([0.5, 0.0, -3.0, 0.05, -0.02, 0.01]))
    sim = Simulator(diagram)
    c = l1.GetMyMutableContextFromRoot(sim.get_mutable_context())
    port = l1.GetOutputPort("rotor_thrust")
    l1.set_initial_state(c, x0, u0=HOVER + np.array([0.1, -0.2, 0.3, 0.0]))
    assert np.array_equal(port.Eval(c), l1.get_l1_state(c)[IDX_U])
    assert np.array_equal(port.Eval(c), HOVER + np.array([0.1, -0.2, 0.3, 0.0]))
    for T in (0.0006, 0.0105, 0.05):
        sim.AdvanceTo(T)
        assert np.array_equal(port.Eval(c), l1.get_l1_state(c)[IDX_U]), T
    assert not np.array_equal(port.Eval(c), HOVER), "the augmentation acted"


@pytest.mark.parametrize("kwargs, word", [
    (dict(As_v=0.5), "As_v"), (dict(As_w=(-1.0, 0.0, -1.0)), "As_w"), (dict(As_v=(-1.0, -2.0)), "As_v"),
    (dict(cutoff_thrust=0.0), "cutoff_thrust"), (dict(cutoff_torque=-5.0), "cutoff_torque"),
    (dict(cutoff_thrust=5000.0), "5000"), (dict(Ts=0.0), "Ts"), (dict(Ts=-1e-3), "-0.001"),
    (dict(Ts=float("nan")), "Ts"),
])
def test_bad_params_raise(kwargs, word):
    with pytest.raises(ValueError, match=word):
        L1Params(**kwargs)
