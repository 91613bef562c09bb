"""Scenario data: the four built-in scenarios match the paper (Sec. V-B, V-C), validation errors name the field,
dict/YAML round-trips, fast() variants, and the obstacle layouts of scenarios 3 and 4."""
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.ndimage as ndi
import yaml

from dampc_drake import builtin_scenarios as bs
from dampc_drake.scenario import Obstacle, Scenario, load_scenario_file

REPO = Path(__file__).resolve().parents[1]


def test_scenario1_matches_spec():
    s = bs.SCENARIO1
    np.testing.assert_allclose(s.p0, (1, 0, 1), err_msg="scenario1 p0")
    np.testing.assert_allclose(s.reference.value(1.0), (0, 0, 0.5), err_msg="p_des before 4 s")
    np.testing.assert_allclose(s.reference.value(4.0), (1, 0, 1), err_msg="p_des from 4 s")
    np.testing.assert_allclose(s.disturbance.value(3.99), (0, 0, -3, 0, 0, 0), err_msg="d before 4 s")
    np.testing.assert_allclose(s.disturbance.value(6.0), (3, 0, 0, 0, 0, 0), err_msg="d after 4 s")
    assert s.duration == 8.0 and s.controllers == ("vanilla-mpc", "l1-nmpc", "da-mpc")
    assert [i[:2] for i in s.disturbance_intervals] == [(0.0, 4.0), (4.0, 8.0)]
    assert s.mpc_dt == pytest.approx(2e-3) and s.ndob_dt == pytest.approx(1e-3) and s.plant_dt == pytest.approx(1e-3)


def test_scenario2_matches_spec():
    s = bs.SCENARIO2
    ts = np.array([0.0, 2.5, 5.0, 10.0, 13.7])
    np.testing.assert_allclose(s.reference.values(ts)[:4], [[1, 0, 1], [0, 1, 1], [-1, 0, 1], [1, 0, 1]],
                               atol=1e-12, err_msg="circle: start (1,0,1), CCW, period 10 s")
    t = ts[-1]
    want = [1.2 + 0.15 * math.sin(0.4 * math.pi * t), 0.5 + 0.2 * math.sin(2 * math.pi * t),
            2 + 0.4 * math.sin(math.pi * t), 0, 0, 0]
    np.testing.assert_allclose(s.disturbance.value(t), want, atol=1e-12, err_msg="scenario2 d(t)")
    assert s.duration == 20.0 and s.ndob_gamma2 == 0.02


@pytest.mark.parametrize("name", ["scenario3", "scenario4"])
def test_obstacle_scenarios_match_spec(name):
    s = bs.get(name)
    np.testing.assert_allclose(s.reference.value(0.0), (0, 0, 2), err_msg=name)
    np.testing.assert_allclose(s.reference.value(5.0), (2.5, 0, 2), err_msg=name)
    np.testing.assert_allclose(s.reference.value(10.0), (5, 0, 2), err_msg=name)
    t = 2.3
    np.testing.assert_allclose(s.disturbance.value(t), math.sin(math.pi * t / 7) * np.array([0.5, 0.5, -0.5, 0.1, 0.1, 0.1]),
                               atol=1e-12, err_msg=name)
    assert s.mpc_dt == pytest.approx(5e-3), "200 Hz with state constraints"
    assert "vanilla-mpc" in s.controllers and "da-mpc" in s.controllers


def _field(obstacles, P):
    return np.min([ob.signed_distance(P) for ob in obstacles], axis=0)


@pytest.mark.parametrize("name, min_hits", [("scenario3", 2), ("scenario4", 4)])
def test_reference_line_collides(name, min_hits):
    s = bs.get(name)
    P = s.reference.values(np.linspace(0, 10, 2001))
    hits = [ob for ob in s.obstacles if ob.signed_distance(P).min() < -0.05]
    assert len(hits) >= min_hits, f"{name}: the reference line must go through obstacles, hits {hits}"
    for p in (s.p0, s.reference.value(10.0)):
        assert _field(s.obstacles, np.array([p]))[0] > 0.4, f"{name}: start/goal {p} too close to an obstacle"


def test_scenario4_has_a_corridor_for_a_0p3m_tube():
    """Voxel search: start and goal connected through points >= 0.45 m from every obstacle."""
    s = bs.SCENARIO4
    assert len(s.obstacles) >= 8
    h = 0.05
    xs, ys, zs = np.arange(-0.5, 5.5 + h / 2, h), np.arange(-2.0, 2.0 + h / 2, h), np.arange(0.5, 3.5 + h / 2, h)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    D = _field(s.obstacles, np.stack([X, Y, Z], axis=-1))
    lab, _ = ndi.label(D >= 0.45)
    i0 = (np.argmin(abs(xs)), np.argmin(abs(ys)), np.argmin(abs(zs - 2)))
    i1 = (np.argmin(abs(xs - 5)), i0[1], i0[2])
    assert lab[i0] != 0 and lab[i0] == lab[i1], "no corridor with 0.45 m clearance from start to goal"


def test_dict_and_yaml_round_trip(tmp_path):
    for s in bs.BUILTIN.values():
        d = s.to_dict()
        assert Scenario.from_dict(d) == s, s.name
        path = tmp_path / f"{s.name}.yaml"
        path.write_text(yaml.safe_dump(d))
        assert load_scenario_file(path) == s, f"{s.name} via YAML"
        f = s.fast()
        assert Scenario.from_dict(f.to_dict()) == f, f"{s.name} fast"


def test_fast_variant():
    for s in bs.BUILTIN.values():
        f = s.fast()
        assert 1.0 <= f.duration <= 1.5 and f.mpc_dt >= 0.01 - 1e-12 and f.is_fast, s.name
        assert f.fast() is f
        assert all(t1 <= f.duration for _t0, t1, _ in f.disturbance_intervals), s.name
        assert f.obstacles == s.obstacles and f.reference == s.reference


def _base():
    return bs.SCENARIO3.to_dict()


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d.pop("duration"), "missing field 'duration'"),
        (lambda d: d.pop("reference"), "missing field 'reference'"),
        (lambda d: d.update(speed=3), "unknown field 'speed'"),
        (lambda d: d.update(duration=float("nan")), "scenario.duration: must be finite"),
        (lambda d: d.update(duration=-1.0), "scenario.duration: must be > 0"),
        (lambda d: d.update(p0=[0, float("inf"), 2]), r"scenario.p0\[1\]: must be finite"),
        (lambda d: d.update(p0=[0, 0]), "scenario.p0: must be 3 numbers"),
        (lambda d: d["obstacles"][0].update(radius=float("nan")), r"obstacles\[0\].radius: must be finite"),
        (lambda d: d["obstacles"][0].update(kind="cube"), r"obstacles\[0\].kind: must be one of"),
        (lambda d: d["obstacles"][0].pop("center"), "missing field 'center'"),
        (lambda d: d["reference"].update(p1=[5, 0, float("nan")]), r"reference.p1\[2\]: must be finite"),
        (lambda d: d["reference"].pop("duration"), "scenario.reference: missing field 'duration'"),
        (lambda d: d["disturbance"].update(type="Gust"), "disturbance: type must be one of"),
        (lambda d: d.update(controllers=["pid"]), r"controllers\[0\]: must be one of .*\(got 'pid'\)"),
        (lambda d: d.update(disturbance_intervals=[{"t0": 3, "t1": 99}]), "disturbance_intervals"),
        (lambda d: d.update(mpc_dt=0.0025), "mpc_dt"),
        (lambda d: d.update(plant="bullet"), "scenario.plant: must be one of"),
    ],
)
def test_validation_errors_name_the_field(mutate, match):
    d = _base()
    mutate(d)
    with pytest.raises(ValueError, match=match) as info:
        Scenario.from_dict(d)
    assert "\n" not in str(info.value), "one-line message"


def test_yaml_file_errors(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(_base()).replace("duration: 10.0\n", "duration: .nan\n", 1))
    with pytest.raises(ValueError, match="bad.yaml: scenario.duration: must be finite"):
        load_scenario_file(p)
    p.write_text("name: [unclosed\n")
    with pytest.raises(ValueError, match="cannot parse"):
        load_scenario_file(p)
    with pytest.raises(ValueError, match="cannot read"):
        load_scenario_file(tmp_path / "missing.yaml")


def test_obstacle_distance():
    s = Obstacle("sphere", (1, 2, 3), 0.5)
    c = Obstacle("cylinder", (1, 2, 3), 0.5)
    np.testing.assert_allclose(s.signed_distance([1, 2, 5]), 1.5, err_msg="sphere, 2 m above centre")
    np.testing.assert_allclose(c.signed_distance([1, 2, 50]), -0.5, err_msg="cylinder is infinite in z")
    np.testing.assert_allclose(c.signed_distance([4, 6, -7]), 4.5, err_msg="cylinder: horizontal distance")
    with pytest.raises(ValueError, match="radius: must be > 0"):
        Obstacle("sphere", (0, 0, 0), 0.0)


def test_scenario_scripts_define_the_builtin_scenarios():
    for n in range(1, 5):
        path = REPO / "scenarios" / f"scenario{n}.py"
        spec = importlib.util.spec_from_file_location(f"_scen{n}", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)  # __main__ guard: importing does not run anything
        assert mod.SCENARIO is bs.get(f"scenario{n}")


def test_unknown_builtin():
    with pytest.raises(ValueError, match="unknown scenario 'scenario9'"):
        bs.get("scenario9")
