"""Runner (with a fake simulate_fn) and the ``dampc`` command line: files written atomically,
figures non-empty, metrics recomputable from the npz logs, one-line errors with exit code 2."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

os.environ.setdefault("MPLBACKEND", "Agg")

from dampc_drake import __version__, builtin_scenarios as bs, cli, runner  # noqa: E402
from dampc_drake.metrics import compute_metrics  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import fake_sim  # noqa: E402

NPZ_KEYS = {"t", "x_real", "x_nominal", "x_pred", "u", "d_true_world", "d_hat_world", "p_ref", "solve_time_s",
            "bound_eq45", "tightening_m", "wall_time_s", "controller", "scenario_json"}
METRIC_KEYS = {"position_rmse_m", "steady_state_error_m", "mean_total_thrust_N", "min_obstacle_clearance_m",
               "collided", "bound_max_ratio", "estimate_rmse_N", "solve_time_ms", "realtime_factor"}


def _leftovers(out):
    return [p.name for p in Path(out).iterdir() if p.name.startswith(".")]


@pytest.fixture(scope="module")
def scenario3_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("res")
    # the synthetic logs fly 0.3-0.4 m off the reference: a point vehicle keeps them clear
    res = runner.run_scenario(bs.SCENARIO3.replace(vehicle_radius=0.0), out_dir=out, fast=True,
                              simulate_fn=fake_sim.fake_simulate, jobs=1,
                              progress=False)
    return out, res


def test_runner_writes_all_files(scenario3_run):
    out, res = scenario3_run
    d = out / "scenario3"
    assert res.out_dir == d and _leftovers(out) == [], "no temporary directories left"
    names = {p.name for p in d.iterdir()}
    for stem in ("fig7_position_xz", "fig8_total_thrust", "fig9a_tracking", "fig9b_disturbance_estimate",
                 "fig10b_xz_tube", "fig10c_bound", "fig1_scene_3d"):
        for ext in ("png", "pdf"):
            assert f"{stem}.{ext}" in names, f"{stem}.{ext} missing"
            assert (d / f"{stem}.{ext}").stat().st_size > 5000, f"{stem}.{ext} is (nearly) empty"
    assert {"vanilla-mpc.npz", "da-mpc.npz", "metrics.json", "summary.md"} <= names
    assert all(f.exists() for f in res.files)
    summary = (d / "summary.md").read_text()
    assert "| collided | no | no |" in summary and "sphere, centre (1.5, 0.0, 1.8)" in summary


def test_metrics_json_schema_and_recompute(scenario3_run):
    out, res = scenario3_run
    doc = json.loads((out / "scenario3" / "metrics.json").read_text())
    assert doc["scenario"]["name"] == "scenario3" and doc["scenario"]["is_fast"] is True
    assert set(doc["controllers"]) == {"vanilla-mpc", "da-mpc"}
    for c, m in doc["controllers"].items():
        assert METRIC_KEYS <= set(m), f"{c}: missing {METRIC_KEYS - set(m)}"
    da, va = doc["controllers"]["da-mpc"], doc["controllers"]["vanilla-mpc"]
    assert da["bound_max_ratio"] == pytest.approx(0.5) and va["bound_max_ratio"] is None
    assert da["estimate_rmse_N"] == pytest.approx(0.1) and va["estimate_rmse_N"] is None
    assert va["position_rmse_m"]["norm"] == pytest.approx(0.5)
    assert da["solve_time_ms"]["median"] == pytest.approx(1.0)
    assert da["tightening_m"] == pytest.approx(0.05)
    # every metric can be recomputed from the npz alone
    log = runner.load_log(out / "scenario3" / "da-mpc.npz")
    assert NPZ_KEYS <= set(log)
    again = json.loads(json.dumps(runner._clean_nan(compute_metrics(res.scenario, log))))
    assert again == da


def test_runner_process_pool(tmp_path, capfd):
    """jobs=2 uses a spawn process pool; progress lines name scenario, controller, times."""
    res = runner.run_scenario(bs.SCENARIO1, ["vanilla-mpc", "da-mpc"], out_dir=tmp_path, fast=True,
                              simulate_fn=fake_sim.fake_simulate, jobs=2, progress=True)
    assert set(res.metrics) == {"vanilla-mpc", "da-mpc"}
    err = capfd.readouterr().err
    assert "[scenario1] da-mpc" in err and "wall" in err and "/ 1.20 s" in err, err


def test_failing_simulation_is_a_result(tmp_path):
    """A controller whose simulation raises (here RuntimeError; SystemExit in test_failures.py) is a
    ``failed`` entry of metrics.json and summary.md; the other controller's result is complete."""
    res = runner.run_scenario(bs.SCENARIO1, out_dir=tmp_path, fast=True, simulate_fn=fake_sim.failing_simulate,
                              jobs=1, progress=False)
    assert set(res.failures) == {"da-mpc"} and "synthetic failure" in res.failures["da-mpc"]
    doc = json.loads((tmp_path / "scenario1" / "metrics.json").read_text())
    assert set(doc["controllers"]) == set(bs.SCENARIO1.controllers) - {"da-mpc"} and "synthetic failure" in doc["failed"]["da-mpc"]
    assert "da-mpc failed" in (tmp_path / "scenario1" / "summary.md").read_text()
    assert _leftovers(tmp_path) == []
    res = runner.run_scenario(bs.SCENARIO2, out_dir=tmp_path, fast=True, simulate_fn=fake_sim.bad_shape_simulate,
                              jobs=1, progress=False)
    assert all("log 'u' must have shape" in cause for cause in res.failures.values()), res.failures
    assert not list((tmp_path / "scenario2").glob("*.npz")) and _leftovers(tmp_path) == []


def _main(argv, capsys):
    rc = cli.main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_version_and_help(capsys):
    rc, out, _ = _main(["--version"], capsys)
    assert rc == 0 and out.strip() == f"dampc {__version__}"
    rc, out, _ = _main(["--help"], capsys)
    assert rc == 0 and "run" in out and "list" in out
    rc, out, _ = _main(["list"], capsys)
    assert rc == 0 and all(f"scenario{n}" in out for n in range(1, 5))


def test_console_script_version():
    exe = Path(sys.executable).with_name("dampc")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "dampc_drake.cli"]
    r = subprocess.run(cmd + ["--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == f"dampc {__version__}", r


@pytest.mark.parametrize(
    "argv, match",
    [
        (["run", "scenario9"], "unknown scenario 'scenario9'"),
        (["run", "scenario1", "--controllers", "pid"], "unknown controller 'pid'"),
        (["run", "scenario1", "--controllers", "da-mpc,mpc2"], "unknown controller 'mpc2'"),
        (["run", "scenario1", "--jobs", "0"], "--jobs must be >= 1"),
        (["run", "scenario1", "--plant", "bullet"], "invalid choice: 'bullet'"),
        (["run"], "required: target"),
        (["frobnicate"], "invalid choice"),
        (["run", "nofile.yaml"], "scenario file 'nofile.yaml' does not exist"),
    ],
)
def test_bad_input_exit_2(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.fake_simulate)
    rc, _, err = _main(argv + ["--out", str(tmp_path / "o")] if argv[0] == "run" and len(argv) > 1 else argv, capsys)
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("dampc: error: "), repr(err)
    import re
    assert re.search(match, err), err
    assert not (tmp_path / "o").exists() or list((tmp_path / "o").iterdir()) == []


def test_unwritable_out_dir(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.fake_simulate)
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a directory")
    rc, _, err = _main(["run", "scenario1", "--fast", "--out", str(blocker / "sub")], capsys)
    assert rc == 2 and err.count("\n") == 1 and "is not writable" in err, err


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d.pop("p0"), "missing field 'p0'"),
        (lambda d: d.update(duration=float("inf")), "scenario.duration: must be finite"),
        (lambda d: d["reference"].update(duration=float("nan")), "scenario.reference.duration: must be finite"),
        (lambda d: d.update(wind=1.0), "unknown field 'wind'"),
    ],
)
def test_bad_scenario_file_exit_2(edit, match, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.fake_simulate)
    d = bs.SCENARIO3.to_dict()
    edit(d)
    path = tmp_path / "scen.yaml"
    path.write_text(yaml.safe_dump(d))
    rc, _, err = _main(["run", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and err.count("\n") == 1 and match in err, err
    assert not (tmp_path / "o").exists()


def test_cli_run_builtin_and_yaml(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.fake_simulate)
    rc, out, err = _main(["run", "scenario1", "--fast", "--out", str(tmp_path), "--jobs", "1",
                          "--controllers", "vanilla-mpc", "da-mpc", "--plant", "drake"], capsys)
    assert rc == 0, err
    doc = json.loads((tmp_path / "scenario1" / "metrics.json").read_text())
    assert set(doc["controllers"]) == {"vanilla-mpc", "da-mpc"} and doc["scenario"]["plant"] == "drake"
    assert "[scenario1] da-mpc" in err
    d = bs.SCENARIO2.fast().to_dict()
    d["name"] = "my_circle"
    path = tmp_path / "circle.yaml"
    path.write_text(yaml.safe_dump(d))
    rc, out, err = _main(["run", str(path), "--out", str(tmp_path), "--jobs", "1", "--quiet"], capsys)
    assert rc == 0 and err == "", err
    assert (tmp_path / "my_circle" / "fig9a_tracking.png").stat().st_size > 5000


def test_cli_run_failure_exit_1(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.failing_simulate)
    rc, _, err = _main(["run", "scenario3", "--fast", "--out", str(tmp_path), "--jobs", "1", "--quiet"], capsys)
    assert rc == 1 and err.count("\n") == 1 and "synthetic failure" in err, err
    doc = json.loads((tmp_path / "scenario3" / "metrics.json").read_text())
    assert "synthetic failure" in doc["failed"]["da-mpc"], doc["failed"]


def test_out_that_is_a_file_exit_2_and_file_kept(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.fake_simulate)
    blocker = tmp_path / "results"
    blocker.write_text("keep me")
    rc, _, err = _main(["run", "scenario1", "--fast", "--out", str(blocker)], capsys)
    assert rc == 2 and err.count("\n") == 1 and "exists and is not a directory" in err, err
    assert blocker.read_text() == "keep me" and sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def test_scenario_target_that_is_a_directory_exit_2(tmp_path, capsys, monkeypatch):
    (tmp_path / "scen.yaml").mkdir()
    rc, _, err = _main(["run", str(tmp_path / "scen.yaml"), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and err.count("\n") == 1 and "is not a regular file" in err, err
    assert not (tmp_path / "o").exists()


def test_meshcat_that_cannot_start_is_a_warning_and_the_run_goes_on(tmp_path, capfd, monkeypatch):
    """``--meshcat`` whose server cannot start (here: raises): one warning line, the results written
    by the usual simulation, no temporary folder left (it leaked before, and the run was exit 1
    without a result)."""
    from dampc_drake.systems import meshcat_live

    def no_server():
        raise RuntimeError("no free port (synthetic)")

    monkeypatch.setattr(meshcat_live, "live_meshcat", no_server)
    res = runner.run_scenario(bs.SCENARIO1, ["vanilla-mpc"], out_dir=tmp_path, fast=True,
                              simulate_fn=fake_sim.fake_simulate, jobs=1, progress=False, replay=False, meshcat=True)
    err = capfd.readouterr().err
    assert err.count("--meshcat: live view not started") == 1 and "synthetic" in err, err
    assert res.failures == {} and (tmp_path / "scenario1" / "metrics.json").exists()
    assert not list((tmp_path / "scenario1").glob("meshcat_*.html")) and _leftovers(tmp_path) == []
