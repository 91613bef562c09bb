"""The parts of ``runner.run_scenario`` that keep the first (and every) run short
(``benchmarks/first_run.py``): Drake imported only where a simulation runs, the metrics computed
in the workers, the figures drawn by the pool in two shares; the result must be the one the
one-process path (``--jobs 1``) writes."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from dampc_drake import builtin_scenarios, runner

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))
import fake_sim  # noqa: E402


def test_default_simulation_does_not_import_drake_in_the_parent():
    """``default_simulate_fn`` hands out the lazy ``_closed_loop_simulate`` (the warm-up knows it
    as the default simulation); Drake is imported at its first call, in the worker."""
    code = ("import sys; from dampc_drake import runner; fn = runner.default_simulate_fn(); "
            "print(int('pydrake' in sys.modules), int(runner._uses_default_simulation(fn)))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["0", "1"]


def test_worker_result_carries_the_metrics_of_its_log():
    s = builtin_scenarios.get("scenario1").fast()
    out = runner._run_one(fake_sim.fake_simulate, s, "da-mpc", False)
    metrics = out.pop(runner.METRICS_KEY)
    expected = runner.compute_metrics(s, out)
    assert json.dumps(runner._clean_nan(metrics), default=runner._json_default) == \
        json.dumps(runner._clean_nan(expected), default=runner._json_default)


TIMING = ("wall_time_s", "realtime_factor")  # wall-clock measurements: differ between any two runs


def _files_and_metrics(res):
    doc = json.loads((res.out_dir / "metrics.json").read_text())
    for m in doc["controllers"].values():
        for k in TIMING:
            m.pop(k)
    return [f.name for f in res.files], doc


def test_pool_run_writes_what_the_one_process_run_writes(tmp_path):
    """``--jobs 2`` (metrics from the workers, figures drawn in two pool tasks) writes the same
    files, in the same order, and the same metrics and logs as ``--jobs 1``."""
    s = builtin_scenarios.get("scenario3")  # obstacles: all seven figures
    one = runner.run_scenario(s, out_dir=tmp_path / "one", fast=True, simulate_fn=fake_sim.fake_simulate, jobs=1,
                              progress=False, replay=False)
    two = runner.run_scenario(s, out_dir=tmp_path / "two", fast=True, simulate_fn=fake_sim.fake_simulate, jobs=2,
                              progress=False, replay=False)
    files1, doc1 = _files_and_metrics(one)
    files2, doc2 = _files_and_metrics(two)
    assert files1 == files2
    assert sum(f.endswith(".png") for f in files2) == 7
    assert all((two.out_dir / f).is_file() and (two.out_dir / f).stat().st_size > 0 for f in files2)
    assert doc1 == doc2 and not doc2["failed"] and sorted(doc2["controllers"]) == sorted(s.controllers)
    for c in s.controllers:
        a, b = runner.load_log(one.out_dir / f"{c}.npz"), runner.load_log(two.out_dir / f"{c}.npz")
        assert sorted(a) == sorted(b) and runner.METRICS_KEY not in b
        for k in a:
            if isinstance(a[k], np.ndarray):
                np.testing.assert_array_equal(a[k], b[k])
    assert not any(p.name.startswith(".") for p in (tmp_path / "two").iterdir())
