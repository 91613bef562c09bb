"""Metrics on synthetic logs with answers known in closed form."""
import numpy as np
import pytest

from dampc_drake import builtin_scenarios as bs
from dampc_drake.core.model.lie import quat_exp
from dampc_drake.metrics import clearance, compute_metrics, normalize_log
from dampc_drake.scenario import Obstacle


def _log(scenario, offset=(0.0, 0.0, 0.0), dt=0.01):
    t = np.arange(0.0, scenario.duration + 1e-9, dt)
    p_ref = scenario.reference.values(t)
    x = np.zeros((t.size, 13))
    x[:, :3] = p_ref + np.asarray(offset)
    x[:, 3] = 1.0
    return dict(t=t, x_real=x, u=np.full((t.size, 4), 5.0), d_true_world=scenario.disturbance.values(t), p_ref=p_ref)


def test_constant_offset_rmse_and_steady_state():
    s = bs.SCENARIO1
    m = compute_metrics(s, _log(s, offset=(0.3, 0.0, -0.4)))
    r = m["position_rmse_m"]
    np.testing.assert_allclose([r["x"], r["y"], r["z"], r["norm"]], [0.3, 0.0, 0.4, 0.5], atol=1e-12,
                               err_msg="RMSE of a constant (0.3, 0, -0.4) m offset")
    assert [e["label"] for e in m["steady_state_error_m"]] == ["3 N along -z", "3 N along +x"]
    for e in m["steady_state_error_m"]:
        np.testing.assert_allclose([e["x"], e["y"], e["z"], e["norm"]], [0.3, 0.0, 0.4, 0.5], atol=1e-12,
                                   err_msg=f"steady-state error, interval {e['label']}")
    assert m["mean_total_thrust_N"] == pytest.approx(20.0, abs=1e-12)
    assert m["min_obstacle_clearance_m"] is None and m["collided"] is False
    assert m["bound_max_ratio"] is None and m["estimate_rmse_N"] is None and m["solve_time_ms"] is None


def test_steady_state_uses_only_the_last_second():
    s = bs.SCENARIO1
    log = _log(s)
    t = log["t"]
    # error 1 m in x until 3 s, 0.2 m in the last second of the first interval [0, 4) s, then a
    # 5 m jump at t = 4 s (the new set point) that decays to 0 after 4.5 s
    log["x_real"][:, 0] += np.where(t < 3.0, 1.0, np.where(t < 4.0 - 1e-9, 0.2, np.where(t < 4.5, 5.0, 0.0)))
    e1, e2 = compute_metrics(s, log)["steady_state_error_m"]
    # half-open window [3, 4) s: samples t = 3.00..3.99; the sample at 4.00 belongs to the next
    # interval (an inclusive end would add (5 - 0.2) / 101 = 0.048 m here)
    assert e1["x"] == pytest.approx(0.2, abs=1e-12), e1
    assert e2["x"] == pytest.approx(0.0, abs=1e-12), e2


def test_clearance_sphere_and_cylinder():
    sph = Obstacle("sphere", (1.0, 0.0, 2.0), 0.5)
    cyl = Obstacle("cylinder", (3.0, 1.0, 0.0), 0.25)
    P = np.array([[1.0, 0.0, 3.0], [3.0, 2.0, 10.0], [1.0, 0.0, 2.1]])
    np.testing.assert_allclose(clearance(P, [sph]), [0.5, np.sqrt(4 + 4 + 64) - 0.5, -0.4], atol=1e-12)
    np.testing.assert_allclose(clearance(P, [cyl]), [np.sqrt(4 + 1) - 0.25, 0.75, np.sqrt(5) - 0.25], atol=1e-12,
                               err_msg="cylinder distance is horizontal")
    np.testing.assert_allclose(clearance(P, [sph, cyl], vehicle_radius=0.1), [0.4, 0.65, -0.5], atol=1e-12)


def test_clearance_and_collision_in_metrics():
    s = bs.SCENARIO3.replace(vehicle_radius=0.0)  # spheres at (1.5, 0, 1.8) r 0.4 and (3.2, 0, 2.2) r 0.4
    log = _log(s, offset=(0.0, 0.0, 0.5))  # z = 2.5 passes 0.3 m above sphere B's centre: 0.1 m inside
    m = compute_metrics(s, log)
    assert m["collided"] is True and m["min_obstacle_clearance_m"] == pytest.approx(-0.1, abs=1e-3)
    assert m["first_collision_s"] == pytest.approx((3.2 - np.sqrt(0.4**2 - 0.3**2)) / 0.5, abs=0.02)
    m = compute_metrics(s, _log(s, offset=(0.0, 0.0, 0.7)))  # z = 2.7: 0.5 m above B's centre
    assert m["collided"] is False and m["min_obstacle_clearance_m"] == pytest.approx(0.1, abs=1e-3)
    m = compute_metrics(s.replace(vehicle_radius=0.15), _log(s, offset=(0.0, 0.0, 0.7)))
    assert m["collided"] is True and m["min_obstacle_clearance_m"] == pytest.approx(-0.05, abs=1e-3)
    # default: the airframe's bounding sphere, 0.226 m arm + 0.127 m propeller
    m = compute_metrics(bs.SCENARIO3, _log(s, offset=(0.0, 0.0, 0.7)))
    assert m["vehicle_radius_m"] == pytest.approx(0.3533, abs=1e-4)
    assert m["min_obstacle_clearance_m"] == pytest.approx(0.1 - 0.3533, abs=1e-3)
    assert m["time_in_collision_s"] > 0 and m["time_inside_margin_s"] == m["time_in_collision_s"], \
        "with no tightening the margin is the obstacle itself"


def test_bound_ratio_uses_tangent_difference():
    s = bs.SCENARIO3
    log = _log(s)
    T = log["t"].size
    xp = log["x_real"].copy()
    xp[:, 0] -= 0.03  # 0.03 m position error ...
    xp[:, 3:7] = quat_exp(np.array([0.0, 0.0, 0.04]))  # ... and 0.04 rad of yaw error (x_real is level)
    xp[:5] = np.nan  # no prediction yet
    log["x_pred"] = xp
    bound = np.full(T, 0.1)
    bound[T // 2] = np.nan  # not computed here
    log["bound_eq45"] = bound
    m = compute_metrics(s, log)
    assert m["bound_max_ratio"] == pytest.approx(0.05 / 0.1, rel=1e-9), "||(0.03, 0.04 rad)|| = 0.05"
    assert m["pred_error_max"] == pytest.approx(0.05, rel=1e-9)


def test_estimate_rmse_solve_times_realtime_factor():
    s = bs.SCENARIO2
    log = _log(s, dt=0.02)
    T = log["t"].size
    d_hat = log["d_true_world"] + np.array([0.3, -0.4, 0.0, 5.0, 5.0, 5.0])  # torque error ignored
    d_hat[:10] = np.nan
    log.update(d_hat_world=d_hat, solve_time_s=np.linspace(0.001, 0.003, 201), wall_time_s=30.0)
    m = compute_metrics(s, log)
    assert m["estimate_rmse_N"] == pytest.approx(0.5, rel=1e-12)
    st = m["solve_time_ms"]
    np.testing.assert_allclose([st["median"], st["p95"], st["max"]], [2.0, 2.9, 3.0], rtol=1e-9)
    assert "zero_iteration_count" not in st  # no iteration log: nothing claimed
    its = np.zeros(201, int)
    its[150:] = 3  # the slowest 51 solves iterated, the others took 0 iterations
    log.update(solver_iterations=its)
    st = compute_metrics(s, log)["solve_time_ms"]
    assert st["zero_iteration_count"] == 150 and st["zero_iteration_fraction"] == pytest.approx(150 / 201)
    assert st["median_iterating"] == pytest.approx(np.median(np.linspace(1.0, 3.0, 201)[150:]), rel=1e-12)
    assert st["iterations_median"] == 0.0
    assert m["realtime_factor"] == pytest.approx(30.0 / 20.0, rel=1e-12) and m["samples"] == T


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda g: g.pop("x_real"), "missing 'x_real'"),
        (lambda g: g.update(u=g["u"][:, :3]), "'u' must have shape"),
        (lambda g: g.update(p_ref=g["p_ref"][:-1]), "'p_ref' must have shape"),
        (lambda g: g["x_real"].__setitem__((7, 0), np.nan), "'x_real' has non-finite entries .*sample 7"),
        (lambda g: g.update(t=g["t"][::-1]), "strictly increasing"),
    ],
)
def test_bad_logs_are_rejected(mutate, match):
    log = _log(bs.SCENARIO1)
    mutate(log)
    with pytest.raises(ValueError, match=match):
        normalize_log(log)


def test_optional_keys_default_to_nan():
    out = normalize_log(_log(bs.SCENARIO1))
    assert np.all(np.isnan(out["x_pred"])) and out["x_pred"].shape == out["x_real"].shape
    assert out["solve_time_s"].shape == (0,) and out["tightening_m"] == 0.0
