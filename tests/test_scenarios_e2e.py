"""Every built-in scenario end to end with the real closed loop, in --fast mode (issue 6)."""
import json
import math

import pytest

from dampc_drake import builtin_scenarios
from dampc_drake.cli import main

EXPECTED_FIGS = {
    "scenario1": {"fig7_position_xz", "fig8_total_thrust", "fig9a_tracking", "fig9b_disturbance_estimate", "fig10c_bound"},
    "scenario2": {"fig7_position_xz", "fig8_total_thrust", "fig9a_tracking", "fig9b_disturbance_estimate", "fig10c_bound"},
    "scenario3": {"fig10b_xz_tube", "fig10c_bound", "fig1_scene_3d", "fig9b_disturbance_estimate"},
    "scenario4": {"fig10b_xz_tube", "fig10c_bound", "fig1_scene_3d"},
}


def _finite(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@pytest.mark.parametrize("name", list(builtin_scenarios.BUILTIN))
def test_fast_scenario_end_to_end(name, tmp_path):
    argv = ["run", name, "--fast", "--out", str(tmp_path), "--jobs", "1", "--quiet"]
    if name != "scenario3":
        argv.append("--no-replay")
    assert main(argv) == 0
    d = tmp_path / name
    doc = json.loads((d / "metrics.json").read_text())
    sc = builtin_scenarios.get(name)
    assert set(doc["controllers"]) == set(sc.controllers)
    for c, m in doc["controllers"].items():
        rm = m["position_rmse_m"]
        assert all(_finite(rm[k]) and 0 <= rm[k] < 2.0 for k in ("x", "y", "z", "norm")), (c, rm)
        assert _finite(m["mean_total_thrust_N"]) and 0 < m["mean_total_thrust_N"] < 80, (c, m["mean_total_thrust_N"])
        st = m["solve_time_ms"]
        assert all(_finite(st[k]) and st[k] > 0 for k in ("median", "p95", "max")), (c, st)
        assert _finite(m["realtime_factor"]) and m["realtime_factor"] > 0
        assert isinstance(m["collided"], bool)
        if sc.obstacles:
            assert _finite(m["min_obstacle_clearance_m"])
        else:
            assert m["min_obstacle_clearance_m"] is None and m["collided"] is False
        if c == "da-mpc":
            assert _finite(m["estimate_rmse_N"]) and m["estimate_rmse_N"] < 1.0
            assert _finite(m["bound_max_ratio"]) and m["bound_max_ratio"] > 0
        else:
            assert m["estimate_rmse_N"] is None and m["bound_max_ratio"] is None
        assert (d / f"{c}.npz").stat().st_size > 1000
    for stem in EXPECTED_FIGS[name]:
        for ext in ("png", "pdf"):
            f = d / f"{stem}.{ext}"
            assert f.exists() and f.stat().st_size > 5000, f
    assert (d / "summary.md").read_text().count("|") > 20
    if name == "scenario3":
        for c in sc.controllers:
            assert (d / f"replay_{c}.html").stat().st_size > 100_000
    assert not any(p.name.startswith(".tmp") for p in tmp_path.iterdir()), "temporary folder left behind"


def test_user_reference_and_disturbance_example_end_to_end(tmp_path):
    """``scenarios/examples/waypoints_wind_gusts.yaml``: CSV waypoints with a yaw column, a sum of
    sinusoidal gusts and Dryden wind; every controller tracks the yaw (its yaw error is well below
    the reference's own excursion from the start yaw, which an untracked yaw would keep)."""
    import os

    import numpy as np

    from dampc_drake.scenario import load_scenario_file

    path = os.path.join(os.path.dirname(__file__), "..", "scenarios", "examples", "waypoints_wind_gusts.yaml")
    assert main(["run", path, "--fast", "--out", str(tmp_path), "--jobs", "1", "--quiet", "--no-replay"]) == 0
    sc = load_scenario_file(path)
    d = tmp_path / sc.name
    doc = json.loads((d / "metrics.json").read_text())
    assert set(doc["controllers"]) == set(sc.controllers)
    for c, m in doc["controllers"].items():
        rm = m["position_rmse_m"]
        assert all(_finite(rm[k]) and 0 <= rm[k] < 0.5 for k in ("x", "y", "z", "norm")), (c, rm)
        assert m["solver_failed_fraction"] == 0.0, c
        log = np.load(d / f"{c}.npz")
        yaw_ref_rms = float(np.sqrt(np.mean(log["yaw_ref"] ** 2)))
        assert yaw_ref_rms > 0.05, "the fast run must turn the nose for the check to mean anything"
        assert _finite(m["yaw_rmse_rad"]) and m["yaw_rmse_rad"] < 0.5 * yaw_ref_rms, (c, m["yaw_rmse_rad"], yaw_ref_rms)
        np.testing.assert_allclose(log["p_ref"], sc.reference.values(log["t"]))
