"""Issue 7: scenario files with plant mismatch, and Monte Carlo campaigns on Dask.

Real closed-loop runs, kept short: `fast` scenarios (MPC at 100 Hz) of 0.3-0.4 s.
"""
import json
import os
import re

import numpy as np
import pytest
import yaml

os.environ.setdefault("MPLBACKEND", "Agg")

from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402
from pydrake.systems.primitives import ConstantVectorSource  # noqa: E402

from dampc_drake import builtin_scenarios as bs, campaign, cli, runner  # noqa: E402
from dampc_drake.core.model.params import QuadrotorParams, hover_state  # noqa: E402
from dampc_drake.core.model.quadrotor import QuadrotorModel  # noqa: E402
from dampc_drake.metrics import compute_metrics  # noqa: E402
from dampc_drake.mismatch import PlantMismatch  # noqa: E402
from dampc_drake.scenario import Scenario, load_scenario_file  # noqa: E402
from dampc_drake.systems.plants import make_plant, set_plant_state  # noqa: E402

import fake_sim  # noqa: E402

WALL_KEYS = {"wall_time_s", "realtime_factor", "solve_time_ms"}
MISMATCH = {"mass": 2.4, "inertia": [0.045, 0.04, 0.08], "com_offset": [0.005, -0.003, 0.0],
            "kappa": 0.018, "thrust_gain": [0.85, 1.0, 1.0, 0.95], "input_delay_s": 0.002}


def _main(argv, capsys):
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def _strip_wall(m):
    return {k: v for k, v in m.items() if k not in WALL_KEYS}


# --- scenario files and mismatch ------------------------------------------------------------

def test_yaml_scenario_gives_the_builtin_metrics(tmp_path):
    """SCENARIO1.fast() written as YAML and run through the runner: the same metrics, bit for bit."""
    s = campaign.with_duration(bs.SCENARIO1.fast(), 0.4)
    path = tmp_path / "s1.yaml"
    path.write_text(yaml.safe_dump(s.to_dict()))
    loaded = load_scenario_file(path)
    assert loaded == s
    kw = dict(controllers=["da-mpc"], jobs=1, progress=False, replay=False)
    a = runner.run_scenario(s, out_dir=tmp_path / "builtin", **kw)
    b = runner.run_scenario(loaded, out_dir=tmp_path / "yaml", **kw)
    ma, mb = _strip_wall(a.metrics["da-mpc"]), _strip_wall(b.metrics["da-mpc"])
    assert ma == mb, {k: (ma[k], mb[k]) for k in ma if ma[k] != mb.get(k)}
    assert ma["nominal_params"] == ma["plant_params"], "no mismatch: plant = nominal"


def test_mismatch_round_trip_and_metrics_record_both_parameter_sets(tmp_path):
    s = bs.SCENARIO2.fast().replace(plant_mismatch=MISMATCH)
    assert isinstance(s.plant_mismatch, PlantMismatch) and s.plant_mismatch.mass == 2.4
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(s.to_dict()))
    assert load_scenario_file(path) == s
    assert Scenario.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    m = compute_metrics(s, fake_sim.fake_simulate(s, "da-mpc", lambda t: None))
    nom = QuadrotorParams()
    assert m["nominal_params"]["mass"] == nom.mass and m["nominal_params"]["thrust_gain"] == [1.0] * 4
    pp = m["plant_params"]
    assert pp["mass"] == 2.4 and pp["inertia"] == [0.045, 0.04, 0.08] and pp["kappa"] == 0.018
    assert pp["com_offset"] == MISMATCH["com_offset"] and pp["thrust_gain"] == MISMATCH["thrust_gain"]
    assert pp["input_delay_s"] == 0.002


@pytest.mark.parametrize(
    "mismatch, match",
    [
        ({"masss": 2.0}, "plant_mismatch: unknown field 'masss'"),
        ({"mass": "heavy"}, r"plant_mismatch.mass: must be a number \(got 'heavy'\)"),
        ({"thrust_gain": [1, 1, 1]}, "plant_mismatch.thrust_gain: must be 4 numbers"),
        ({"mass": float("nan")}, "plant_mismatch.mass: must be finite"),
        ({"com_offset": [0, float("inf"), 0]}, r"plant_mismatch.com_offset\[1\]: must be finite"),
        ({"mass": 0.0}, "plant_mismatch.mass: must be > 0"),
        ({"thrust_gain": [1, 1, 0, 1]}, r"plant_mismatch.thrust_gain\[2\]: must be > 0"),
        ({"input_delay_s": -0.001}, "plant_mismatch.input_delay_s: must be >= 0"),
        ({"input_delay_s": 0.0015}, "input_delay_s = 0.0015 must be a multiple of plant_dt"),
        ({"inertia": [0.01, 0.01, 0.05]}, "J_i \\+ J_j >= J_k"),
        ([1, 2], "plant_mismatch: must be a mapping"),
    ],
)
def test_bad_mismatch_field_is_one_line_exit_2(mismatch, match, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.fake_simulate)
    d = bs.SCENARIO2.fast().to_dict()
    d["plant_mismatch"] = mismatch
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(d))
    rc, _, err = _main(["run", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and err.count("\n") == 1 and err.startswith("dampc: error: bad.yaml: "), err
    assert re.search(match, err), err
    assert not (tmp_path / "o").exists()


def _plant_run(kind, u, x0, T, **mm):
    b = DiagramBuilder()
    plant = b.AddSystem(make_plant(kind, QuadrotorParams(), 1e-3, initial_state=x0, **mm))
    src = b.AddSystem(ConstantVectorSource(np.asarray(u, float)))
    b.Connect(src.get_output_port(), plant.GetInputPort("rotor_thrust"))
    sim = Simulator(b.Build())
    set_plant_state(plant, plant.GetMyMutableContextFromRoot(sim.get_mutable_context()), x0)
    sim.AdvanceTo(T)
    return plant.get_state(plant.GetMyContextFromRoot(sim.get_context()))


def test_plant_thrust_gain_and_com_offset():
    p = QuadrotorParams()
    x0 = hover_state((0.0, 0.0, 1.0))
    x0[7:10] = (0.2, -0.1, 0.05)
    x0[10:13] = (0.1, 0.2, -0.3)
    u = p.hover_thrust * np.array([1.02, 0.99, 1.01, 0.98])
    gain = np.array([0.8, 1.0, 1.1, 0.9])
    # thrust gain == the nominal model driven by gain * u (MuJoCo: same RK4, round-off level)
    xm = _plant_run("mujoco", u, x0, 0.3, thrust_gain=gain)
    xn = QuadrotorModel(p).rollout(x0, np.tile(gain * u, (300, 1)), 1e-3)[-1]
    np.testing.assert_allclose(xm, xn, atol=1e-9, err_msg="MuJoCo thrust_gain vs nominal model with gain*u")
    # CoM offset: state output is the CoM's; set/get round-trips; both plants agree; the torque of
    # equal hover thrusts about a CoM at +x pitches the body: w_y(t) ~ c_x * 4 T / J_y * t
    c = np.array([0.01, 0.0, 0.0])
    for kind in ("mujoco", "drake"):
        plant = make_plant(kind, p, 1e-3, com_offset=c)
        ctx = plant.CreateDefaultContext()
        plant.set_initial_state(ctx, x0)
        np.testing.assert_allclose(plant.get_state(ctx), x0, atol=1e-14, err_msg=f"{kind}: CoM state round trip")
    hover = np.full(4, p.hover_thrust)
    x_m = _plant_run("mujoco", hover, hover_state((0, 0, 1)), 0.1, com_offset=c)
    x_d = _plant_run("drake", hover, hover_state((0, 0, 1)), 0.1, com_offset=c)
    wy = c[0] * 4 * p.hover_thrust / p.J[1, 1] * 0.1
    assert x_m[11] == pytest.approx(wy, rel=0.02), f"MuJoCo w_y {x_m[11]:.4f} vs {wy:.4f} rad/s"
    np.testing.assert_allclose(x_d, x_m, atol=2e-3, err_msg="Drake vs MuJoCo with a CoM offset")


# --- campaigns ------------------------------------------------------------------------------

SPEC = {
    "name": "test_campaign",
    "base": "scenario2",
    "n_samples": 4,
    "seed": 11,
    "controllers": ["vanilla-mpc", "da-mpc"],
    "fast": True,
    "duration": 0.3,
    "success_rmse_m": 0.2,
    "disturbance": {"offset_scale": [0.5, 1.5], "amplitude_scale": [0.5, 1.5], "random_direction": True,
                    "omega": [0.5, 6.0], "random_phase": True},
    "mismatch": {"mass_rel": 0.2, "inertia_rel": 0.2, "thrust_gain": [0.85, 1.0], "com_offset_max": 0.01,
                 "input_delay_s": [0.0, 0.002]},
    "fail_samples": [2],
}


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return campaign.run_campaign(campaign.CampaignSpec.from_dict(SPEC), out, serial=True, progress=False)


def test_samples_are_deterministic():
    a, b = campaign.CampaignSpec.from_dict(SPEC), campaign.CampaignSpec.from_dict(dict(SPEC))
    for i in range(4):
        assert a.sample_params(i) == b.sample_params(i)
        assert a.sample_scenario(i) == b.sample_scenario(i)
    assert a.sample_params(0) != a.sample_params(1)
    c = campaign.CampaignSpec.from_dict({**SPEC, "seed": 12})
    assert c.sample_params(0) != a.sample_params(0)
    for i in range(50):  # ranges respected and physical inertia
        p = a.sample_params(i)
        assert abs(p["mass_kg"] / 2.18 - 1) <= 0.2 and 0.85 <= min(p[f"thrust_gain_{k}"] for k in range(1, 5))
        J = sorted(p[f"inertia_{x}"] for x in "xyz")
        assert J[0] + J[1] >= J[2]
        assert p["input_delay_s"] in (0.0, 0.002)
        f = np.array([p["dist_offset_fx"], p["dist_offset_fy"], p["dist_offset_fz"]])
        assert 0.5 * 2.38 < np.linalg.norm(f) < 1.5 * 2.39


def test_failing_sample_recorded_others_continue(serial_run):
    rows = serial_run.rows
    assert [(int(r["sample"]), r["controller"]) for r in rows] == [(i, c) for i in range(4)
                                                                  for c in ("vanilla-mpc", "da-mpc")]
    for r in rows:
        if r["sample"] == "2":
            assert r["status"] == "failed" and "injected failure" in r["error"] and r["success"] == "false", r
            assert r["position_rmse_m"] == ""
        else:
            assert r["status"] == "ok" and r["error"] == "", r
            rmse = float(r["position_rmse_m"])
            assert 0 < rmse < 0.5 and float(r["mean_total_thrust_N"]) > 10, r
    assert serial_run.summary["da-mpc"]["failed"] == 1 and serial_run.summary["da-mpc"]["ok"] == 3
    for stem in ("campaign_rmse", "campaign_success"):
        assert (serial_run.out_dir / f"{stem}.png").stat().st_size > 5000
    assert "| da-mpc | 4 | 3 | 1 |" in (serial_run.out_dir / "summary.md").read_text()


def test_dask_cluster_gives_the_serial_table(serial_run, tmp_path):
    res = campaign.run_campaign(campaign.CampaignSpec.from_dict(SPEC), tmp_path, workers=2, progress=False,
                                figures=False)
    assert res.executed == 8 and res.skipped == 0
    diffs = campaign.compare_tables(serial_run.rows, res.rows)
    assert diffs == [], diffs[:5]
    assert (tmp_path / "campaign.csv").read_text().splitlines()[0] == ",".join(campaign.CampaignSpec.from_dict(
        SPEC).columns())


def test_interrupted_campaign_resumes(serial_run, tmp_path, capsys):
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(yaml.safe_dump(SPEC))
    out = tmp_path / "out"
    rc, stdout, err = _main(["campaign", str(spec_path), "--out", str(out), "--serial", "--max-tasks", "3",
                             "--quiet"], capsys)
    assert rc == 0 and "3 tasks run, 0 already done" in stdout, (stdout, err)
    # an interrupted write leaves a partial last line: it is dropped, the row recomputed
    with (out / "campaign.csv").open("a") as f:
        f.write("1,da-mpc,2.2")
    res = campaign.run_campaign(campaign.load_spec(spec_path), out, serial=True, progress=False, figures=False)
    assert res.executed == 5 and res.skipped == 3, (res.executed, res.skipped)
    assert campaign.compare_tables(serial_run.rows, res.rows) == []
    # delete two rows: exactly those two are recomputed
    lines = (out / "campaign.csv").read_text().splitlines()
    (out / "campaign.csv").write_text("\n".join(lines[:3] + lines[5:]) + "\n")
    res = campaign.run_campaign(campaign.load_spec(spec_path), out, serial=True, progress=False, figures=False)
    assert res.executed == 2 and res.skipped == 6
    assert campaign.compare_tables(serial_run.rows, res.rows) == []
    # a different spec in the same directory is refused
    spec_path.write_text(yaml.safe_dump({**SPEC, "seed": 99}))
    rc, _, err = _main(["campaign", str(spec_path), "--out", str(out), "--serial"], capsys)
    assert rc == 2 and "different spec (field 'seed' differs)" in err, err


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d.update(n_sample=3), "campaign spec: unknown field 'n_sample'"),
        (lambda d: d.update(n_samples="ten"), r"campaign spec.n_samples: must be an integer \(got 'ten'\)"),
        (lambda d: d.update(success_rmse_m=float("inf")), "campaign spec.success_rmse_m: must be finite"),
        (lambda d: d["mismatch"].update(mass_rel=1.5), "campaign spec.mismatch.mass_rel: must be < 1"),
        (lambda d: d["mismatch"].update(thrust_gain=[0.0, 1.0]), "campaign spec.mismatch.thrust_gain\\[0\\]: must be > 0"),
        (lambda d: d["mismatch"].update(input_delay_s=[0.0015]), "must be a multiple of plant_dt"),
        (lambda d: d["disturbance"].update(omega=[3.0, 1.0]), "campaign spec.disturbance: omega must have lo <= hi"),
        (lambda d: d.update(controllers=["pid"]), r"campaign spec.controllers\[0\]: must be one of .*\(got 'pid'\)"),
        (lambda d: d.update(base="scenario9"), "unknown scenario 'scenario9'"),
        (lambda d: d.update(fast="yes"), "campaign spec.fast: must be true or false"),
        (lambda d: d.pop("seed"), "missing field 'seed'"),
    ],
)
def test_bad_campaign_spec_is_one_line_exit_2(edit, match, tmp_path, capsys):
    d = json.loads(json.dumps(SPEC))
    edit(d)
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(d))
    rc, _, err = _main(["campaign", str(path), "--out", str(tmp_path / "o"), "--serial"], capsys)
    assert rc == 2 and err.count("\n") == 1 and err.startswith("dampc: error: spec.yaml: "), err
    assert re.search(match, err), err
    assert not (tmp_path / "o").exists()


def test_example_files_load():
    root = os.path.join(os.path.dirname(__file__), "..", "scenarios", "examples")
    s = load_scenario_file(os.path.join(root, "weak_motor_wind.yaml"))
    assert s.plant_mismatch is not None and min(s.plant_mismatch.thrust_gain) < 1
    spec = campaign.load_spec(os.path.join(root, "campaign_scenario2.yaml"))
    assert spec.n_samples >= 100 and spec.base.duration == 10.0 and len(spec.controllers) == 3
    assert spec.mismatch == {"mass_rel": 0.2, "inertia_rel": 0.2}


def test_input_delay_is_a_drake_delay_line_filled_with_hover():
    from dampc_drake.closed_loop import build_diagram, simulate

    base = campaign.with_duration(bs.SCENARIO1.fast(), 0.3)
    s = base.replace(plant_mismatch={"input_delay_s": 0.003})
    loop = build_diagram(s, "vanilla-mpc")
    delay = loop.diagram.GetSubsystemByName("input_delay")
    assert type(delay).__name__ == "DiscreteTimeDelay"
    assert not build_diagram(base, "vanilla-mpc").diagram.HasSubsystemNamed("input_delay")
    a, b = simulate(base, "vanilla-mpc"), simulate(s, "vanilla-mpc")
    # the delay line starts full of hover thrust: for its 3 steps only the disturbance (3 N down)
    # accelerates the vehicle, z = z0 - (3 / m) t^2 / 2, while without a delay the MPC's initial
    # plan acts from the first step
    from dampc_drake.core.model.params import QuadrotorParams

    t = b["t"][:4]
    z_free = b["x_real"][0, 2] - 0.5 * (3.0 / QuadrotorParams().mass) * t ** 2
    np.testing.assert_allclose(b["x_real"][:4, 2], z_free, rtol=0, atol=1e-9,
                               err_msg="first steps: hover thrust from the delay line")
    assert np.max(np.abs(a["x_real"][3, 7:] - b["x_real"][3, 7:])) > 1e-6, "no delay: the plan acts at once"
    gap = np.max(np.abs(a["x_real"][:, :3] - b["x_real"][:, :3]))
    assert 1e-6 < gap < 0.05, f"a 3 ms delay changes the trajectory a little, got {gap:.2e} m"


def test_running_scheduler_is_used_unchanged(serial_run, tmp_path):
    from dask.distributed import LocalCluster

    spec = campaign.CampaignSpec.from_dict({**SPEC, "n_samples": 2})
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        res = campaign.run_campaign(spec, tmp_path, scheduler=cl.scheduler_address, progress=False, figures=False)
        assert cl.scheduler.status.name == "running"
    assert res.executed == 4 and campaign.compare_tables(serial_run.rows[:4], res.rows) == []


def test_noise_levels_cycle_with_their_own_sensor_seeds():
    """``noise_levels``: sample i flies level i % n of the realistic preset with its own seed."""
    from dampc_drake.campaign import CampaignSpec
    from dampc_drake.realism import REALISTIC

    spec = CampaignSpec.from_dict({"base": "scenario2", "n_samples": 6, "seed": 3, "duration": 0.2,
                                   "noise_levels": [0.3, 1.0, 3.0]})
    scen = [spec.sample_scenario(i) for i in range(6)]
    assert [s.realism.noise_scale for s in scen] == [0.3, 1.0, 3.0, 0.3, 1.0, 3.0]
    assert len({s.realism.seed for s in scen}) == 6, "every sample has its own sensor seed"
    assert scen[0].realism.model_copy(update={"noise_scale": 1.0, "seed": REALISTIC.seed}) == REALISTIC
    again = CampaignSpec.from_dict({"base": "scenario2", "n_samples": 6, "seed": 3, "duration": 0.2,
                                    "noise_levels": [0.3, 1.0, 3.0]})
    assert [again.sample_scenario(i).realism.seed for i in range(6)] == [s.realism.seed for s in scen]
