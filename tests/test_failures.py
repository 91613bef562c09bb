"""Failures are results, clean shutdown, atomic replacement, campaign integrity, and every case of
the input-hardening list as a regression test (the adversarial corpus is in tests/data/)."""
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("MPLBACKEND", "Agg")

from dampc_drake import builtin_scenarios as bs, campaign, cli, lifecycle, runner  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import fake_sim  # noqa: E402

CORPUS = Path(__file__).parent / "data" / "adversarial"


def _main(argv, capsys):
    rc = cli.main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# --------------------------------------------------------------------------- failures are results
def test_system_exit_from_the_simulation_is_exit_1_with_a_failed_entry(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.sysexit_simulate)
    rc, _, err = _main(["run", "scenario3", "--fast", "--out", str(tmp_path), "--jobs", "1", "--quiet"], capsys)
    assert rc == 1, err
    assert err.count("\n") == 1 and "SystemExit" in err and "internal failure" in err, err
    doc = json.loads((tmp_path / "scenario3" / "metrics.json").read_text())
    assert set(doc["failed"]) == set(bs.SCENARIO3.controllers), doc["failed"]
    assert doc["controllers"] == {}


def test_system_exit_in_a_serial_campaign_is_a_failed_row(tmp_path, monkeypatch):
    import dampc_drake.closed_loop as cl

    monkeypatch.setattr(cl, "simulate", lambda s, c: fake_sim.sysexit_simulate(s, c, None))
    spec = campaign.CampaignSpec.from_dict({"base": "scenario3", "n_samples": 2, "seed": 3, "fast": True,
                                            "duration": 0.2, "controllers": ["vanilla-mpc"]})
    res = campaign.run_campaign(spec, tmp_path, serial=True, progress=False, figures=False)
    assert [r["status"] for r in res.rows] == ["failed", "failed"], res.rows
    assert all("SystemExit" in r["error"] for r in res.rows)
    assert (tmp_path / "summary.md").exists() and res.summary["vanilla-mpc"]["failed"] == 2


def test_all_solves_failed_is_exit_1_and_reported(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.solver_failing_simulate)
    rc, _, err = _main(["run", "scenario3", "--fast", "--out", str(tmp_path), "--jobs", "1", "--quiet"], capsys)
    assert rc == 1 and err.count("\n") == 1 and "MPC solves failed" in err, err
    doc = json.loads((tmp_path / "scenario3" / "metrics.json").read_text())
    da = doc["controllers"]["da-mpc"]
    assert da["solver_failed_count"] == da["solver_solves"] > 0 and da["solver_failed_fraction"] == 1.0
    assert doc["controllers"]["vanilla-mpc"]["solver_failed_count"] == 0
    assert "da-mpc" in doc["failed"]
    assert "failed MPC solves" in (tmp_path / "scenario3" / "summary.md").read_text()


def test_few_failed_solves_are_reported_but_not_a_failure(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.few_solver_failures_simulate)
    rc, _, err = _main(["run", "scenario3", "--fast", "--out", str(tmp_path), "--jobs", "1", "--quiet"], capsys)
    assert rc == 0, err
    doc = json.loads((tmp_path / "scenario3" / "metrics.json").read_text())
    m = doc["controllers"]["da-mpc"]
    assert 0 < m["solver_failed_fraction"] <= 0.05 and doc["failed"] == {}


# --------------------------------------------------------------------------- atomicity, stale folders
def test_stale_tmp_removed_and_interrupted_replace_recovered(tmp_path):
    runner.run_scenario(bs.SCENARIO1, out_dir=tmp_path, fast=True, simulate_fn=fake_sim.fake_simulate, jobs=1,
                        progress=False)
    (tmp_path / ".tmp-scenario1-killed").mkdir()
    (tmp_path / ".tmp-scenario1-killed" / "half.npz").write_text("x")
    # a crash between the two renames: the old result sits in .old-*/previous, no scenario1/
    old = tmp_path / ".old-scenario1-abc123"
    old.mkdir()
    os.replace(tmp_path / "scenario1", old / "previous")
    lifecycle.clean_stale(tmp_path)
    assert (tmp_path / "scenario1" / "metrics.json").exists(), "previous result put back"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenario1"]


def test_replace_keeps_old_result_until_new_is_in_place(tmp_path, monkeypatch):
    final, new = tmp_path / "res", tmp_path / ".tmp-res-x"
    final.mkdir()
    (final / "a.txt").write_text("old")
    new.mkdir()
    (new / "a.txt").write_text("new")
    real = os.replace
    calls = []

    def failing_second(src, dst):
        calls.append((Path(src).name, Path(dst).name))
        if len(calls) == 2:
            raise OSError("disk full (synthetic)")
        return real(src, dst)

    monkeypatch.setattr(lifecycle.os, "replace", failing_second)
    with pytest.raises(OSError, match="synthetic"):
        lifecycle.replace_dir(new, final)
    monkeypatch.setattr(lifecycle.os, "replace", real)
    assert (final / "a.txt").read_text() == "old", "old result restored when the new one cannot be moved"
    lifecycle.replace_dir(new, final)
    assert (final / "a.txt").read_text() == "new" and not any(p.name.startswith(".old-") for p in tmp_path.iterdir())


def test_no_mujoco_log_outside_out(tmp_path, monkeypatch):
    """A MuJoCo warning with the handler installed writes no MUJOCO_LOG.TXT in the working directory."""
    code = textwrap.dedent("""
        import numpy as np, mujoco
        from dampc_drake.lifecycle import silence_mujoco_log
        silence_mujoco_log()
        m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
        d = mujoco.MjData(m); d.qpos[0] = np.nan; mujoco.mj_step(m, d)
        assert d.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number == 1
    """)
    subprocess.run([sys.executable, "-c", code], cwd=tmp_path, check=True, capture_output=True, timeout=120)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert not (Path(__file__).parent.parent / "MUJOCO_LOG.TXT").exists(), "stale log at the repository root"


def test_sigterm_is_handled_like_sigint(tmp_path):
    code = textwrap.dedent("""
        import os, signal, sys, time
        sys.path.insert(0, %r)
        import fake_sim
        from dampc_drake import cli, runner
        def slow(scenario, controller, cb):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(30)
        runner.default_simulate_fn = lambda: slow
        sys.exit(cli.main(["run", "scenario1", "--fast", "--jobs", "1", "--quiet", "--out", %r]))
    """) % (str(Path(__file__).parent), str(tmp_path / "o"))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 143 and r.stderr.strip() == "dampc: interrupted", (r.returncode, r.stderr)
    assert [p.name for p in (tmp_path / "o").iterdir()] == [], "temporary folder removed"


def test_pool_workers_die_with_their_parent(tmp_path):
    """SIGKILL of a --jobs 2 run: the spawn-pool workers exit too (PR_SET_PDEATHSIG)."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux only")
    pids = tmp_path / "pids"
    code = textwrap.dedent("""
        import sys
        sys.path.insert(0, %r)
        from dampc_drake import builtin_scenarios as bs, runner
        import fake_sim_hang
        runner.run_scenario(bs.SCENARIO1, ["vanilla-mpc", "da-mpc"], out_dir=%r, fast=True,
                            simulate_fn=fake_sim_hang.hang, jobs=2, progress=False)
    """) % (str(tmp_path), str(tmp_path / "o"))
    (tmp_path / "fake_sim_hang.py").write_text(textwrap.dedent(f"""
        import os, time
        def hang(scenario, controller, cb):
            with open({str(pids)!r}, "a") as f:
                f.write(f"{{os.getpid()}}\\n")
            time.sleep(300)
    """))
    proc = subprocess.Popen([sys.executable, "-c", code])
    import time
    for _ in range(600):
        if pids.exists() and len(pids.read_text().split()) >= 2:
            break
        time.sleep(0.1)
    workers = [int(p) for p in pids.read_text().split()]
    alive = _kill_parent_and_wait(proc, workers, 10.0)
    assert alive == [], f"orphan workers {alive}"


def _kill_parent_and_wait(proc, workers, seconds: float) -> list:
    """SIGKILL ``proc``; the ``workers`` still alive after ``seconds`` (then killed, so that a
    failing test leaves no orphans behind)."""
    import time

    proc.kill()
    proc.wait(timeout=30)
    alive = workers
    for _ in range(int(seconds / 0.1)):
        alive = [p for p in workers if _alive(p)]
        if not alive:
            break
        time.sleep(0.1)
    for p in alive:
        os.kill(p, signal.SIGKILL)
    return alive


def _alive(pid) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


# --------------------------------------------------------------------------- campaign integrity
SPEC = {"base": "scenario3", "n_samples": 2, "seed": 5, "fast": True, "duration": 0.3,
        "controllers": ["vanilla-mpc"], "disturbance": {"amplitude_scale": [0.5, 1.5]}}


@pytest.fixture()
def fake_campaign_sim(monkeypatch):
    import dampc_drake.closed_loop as cl

    monkeypatch.setattr(cl, "simulate", lambda s, c: fake_sim.fake_simulate(s, c, lambda t: None))


def test_resume_with_another_seed_and_no_spec_json_is_refused(tmp_path, capsys, fake_campaign_sim):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(SPEC))
    out = tmp_path / "out"
    rc, _, err = _main(["campaign", str(path), "--out", str(out), "--serial", "--quiet"], capsys)
    assert rc == 0, err
    (out / "spec.json").unlink()
    before = (out / "summary.md").read_text()
    path.write_text(yaml.safe_dump({**SPEC, "seed": 6}))
    rc, _, err = _main(["campaign", str(path), "--out", str(out), "--serial", "--quiet"], capsys)
    assert rc == 2 and err.count("\n") == 1 and "input_hash differs" in err, err
    assert (out / "summary.md").read_text() == before, "summary untouched by a refused resume"


def test_corrupt_row_is_reported_and_redone(tmp_path, capsys, fake_campaign_sim):
    spec = campaign.CampaignSpec.from_dict(SPEC)
    first = campaign.run_campaign(spec, tmp_path, serial=True, progress=False, figures=False)
    lines = (tmp_path / "campaign.csv").read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[2].split(",")
    cells[header.index("position_rmse_m")] = "not-a-number"
    lines[2] = ",".join(cells)
    (tmp_path / "campaign.csv").write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    res = campaign.run_campaign(spec, tmp_path, serial=True, progress=False, figures=False)
    err = capsys.readouterr().err
    assert "line 3" in err and "position_rmse_m" in err, err
    assert res.executed == 1 and res.skipped == 1
    assert campaign.compare_tables(first.rows, res.rows) == []


# --------------------------------------------------------------------------- CLI input cases
def test_empty_out_rejected(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, _, err = _main(["run", "scenario1", "--fast", "--out", ""], capsys)
    assert rc == 2 and err.count("\n") == 1 and "--out" in err, err
    rc, _, err = _main(["campaign", str(CORPUS / "spec_seed_string.yaml"), "--out", ""], capsys)
    assert rc == 2 and "--out" in err, err
    assert list(tmp_path.iterdir()) == []


def test_repeated_controllers_rejected(tmp_path, capsys):
    rc, _, err = _main(["run", "scenario1", "--fast", "--out", str(tmp_path / "o"), "--controllers", "da-mpc",
                        "--controllers", "vanilla-mpc"], capsys)
    assert rc == 2 and err.count("\n") == 1 and "more than once" in err, err
    assert not (tmp_path / "o").exists()


CORPUS_EXPECT = {
    "alias_bomb.yaml": "anchors", "alias_in_field.yaml": "anchors", "duplicate_key.yaml": "duplicate key",
    "python_tag.yaml": "tag", "binary.yaml": "not a UTF-8", "nul_byte.yaml": "NUL", "huge_number.yaml": "finite",
    "digits_401.yaml": "must be a number", "digits_5000.yaml": "cannot parse", "name_300.yaml": "at most 64",
    "deep_nesting.yaml": "deeper than", "controllers_int.yaml": "controllers: must be a list",
    "controllers_mapping.yaml": "controller_settings.da-mpc: unknown field 'horizon_steps'", "horizon_list.yaml": "horizon_steps: must be an integer",
    "horizon_inf.yaml": "horizon_steps", "intervals_int.yaml": "disturbance_intervals: must be a list",
    "duration_1e9.yaml": "duration: must be <=", "plant_dt_1e-7.yaml": "plant_dt: must be >=",
    "delay_1e6.yaml": "input_delay_s: must be <=", "far_reference.yaml": "p1[0]: must be <=",
    "ccw_string.yaml": "ccw: must be true or false", "radius_bool.yaml": "radius: must be a number",
    "bool_string.yaml": "is_fast: must be true or false", "not_a_mapping.yaml": "must be a mapping",
    "empty.yaml": "must be a mapping", "syntax_error.yaml": "cannot parse", "json_nan.json": "not a number",
    "json_duplicate.json": "duplicate key", "timestamp.yaml": "tag",
    "spec_n_samples_1e9.yaml": "n_samples: must be <=", "spec_n_samples_float.yaml": "n_samples: must be an integer",
    "spec_seed_string.yaml": "seed: must be an integer", "spec_controllers_mapping.yaml": "mapping form",
    "spec_alias_bomb.yaml": "anchors", "spec_duplicate_key.yaml": "duplicate key",
}


def test_corpus_is_complete():
    assert sorted(p.name for p in CORPUS.iterdir()) == sorted(CORPUS_EXPECT)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", sorted(CORPUS_EXPECT))
def test_adversarial_file_is_one_line_exit_2(name, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.fake_simulate)
    monkeypatch.chdir(tmp_path)
    cmd = "campaign" if name.startswith("spec_") else "run"
    rc, _, err = _main([cmd, str(CORPUS / name), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2, err
    assert err.count("\n") == 1 and len(err) < 300 and err.startswith(f"dampc: error: {name}"), err
    assert CORPUS_EXPECT[name] in err, err
    assert not (tmp_path / "o").exists() and list(tmp_path.iterdir()) == []


def test_file_over_one_megabyte_rejected(tmp_path, capsys):
    path = tmp_path / "big.yaml"
    path.write_text("name: x\n#" + "x" * 1_100_000 + "\n")
    rc, _, err = _main(["run", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and err.count("\n") == 1 and "larger than 1000 kB" in err, err


def test_dask_workers_die_with_their_parent(tmp_path):
    """SIGKILL of a campaign on a LocalCluster: its worker processes exit too (they ask for
    PR_SET_PDEATHSIG at start-up, campaign._run_dask)."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux only")
    import time

    spec = tmp_path / "spec.yaml"
    spec.write_text("base: scenario1\nn_samples: 1\nseed: 1\nduration: 60.0\ncontrollers: [vanilla-mpc]\n")
    proc = subprocess.Popen([sys.executable, "-m", "dampc_drake.cli", "campaign", str(spec), "--out",
                             str(tmp_path / "o"), "--workers", "1", "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers = []
    for _ in range(600):  # wait for the worker process and for its task to start
        workers = [p for p in _children(proc.pid) if "spawn_main" in _cmdline(p)]
        if workers and (tmp_path / "o" / "spec.json").exists():
            break
        time.sleep(0.1)
    assert workers, "no Dask worker process started"
    time.sleep(1.0)
    alive = _kill_parent_and_wait(proc, workers, 15.0)
    assert alive == [], f"orphan Dask workers {alive}"


def _children(pid) -> list:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().split(")")[-1].split()[1]) == pid:
                        out.append(int(d))
            except (FileNotFoundError, ProcessLookupError, IndexError):
                pass
    return out


def _cmdline(pid) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except FileNotFoundError:
        return ""


def test_figure_failure_still_writes_metrics_and_fails_the_run(tmp_path, monkeypatch, capsys):
    """A crash while drawing the figures: metrics.json is written with the cause under 'failed'
    and the run exits 1."""
    import dampc_drake.plotting as plotting

    def boom(scenario, logs, out_dir):
        raise RuntimeError("synthetic figure failure")

    monkeypatch.setattr(plotting, "make_figures", boom)
    sys.path.insert(0, str(Path(__file__).parent))
    import fake_sim

    monkeypatch.setattr(runner, "default_simulate_fn", lambda: fake_sim.fake_simulate)
    rc = cli.main(["run", "scenario1", "--fast", "--jobs", "1", "--quiet", "--no-replay", "--out", str(tmp_path)])
    assert rc == 1
    doc = json.loads((tmp_path / "scenario1" / "metrics.json").read_text())
    assert "synthetic figure failure" in doc["failed"]["figures"] and doc["controllers"], doc["failed"]
    assert "figures" in capsys.readouterr().err


def test_a_sigterm_lost_inside_an_extra_still_stops_the_run(tmp_path, monkeypatch):
    """A SIGTERM whose KeyboardInterrupt an optional extra swallows (seen: Drake's Meshcat start-up
    turned it into RuntimeError("initialization failed"), the replay was skipped and the run wrote
    its result and exited 0) still interrupts the run before its result is moved into place."""
    def replay_that_loses_the_signal(scenario, logs, tmp):
        try:
            os.kill(os.getpid(), signal.SIGTERM)  # handled now, in this thread: KeyboardInterrupt
        except KeyboardInterrupt:
            pass  # lost, as inside the C++ start-up
        return []

    monkeypatch.setattr(runner, "_write_replays", replay_that_loses_the_signal)
    previous = lifecycle.handle_sigterm()
    try:
        with pytest.raises(KeyboardInterrupt, match="signal 15"):
            runner.run_scenario(bs.SCENARIO1, out_dir=tmp_path, fast=True, simulate_fn=fake_sim.fake_simulate,
                                jobs=1, progress=False)
        assert not (tmp_path / "scenario1").exists()
        assert [p.name for p in tmp_path.iterdir()] == []  # no temporary folder left either
        lifecycle.handle_sigterm()  # a new invocation starts clean: its run completes
        monkeypatch.setattr(runner, "_write_replays", lambda *a: [])
        runner.run_scenario(bs.SCENARIO1, out_dir=tmp_path, fast=True, simulate_fn=fake_sim.fake_simulate, jobs=1,
                            progress=False)
    finally:
        lifecycle.restore_sigterm(previous)
    assert (tmp_path / "scenario1" / "metrics.json").exists()
