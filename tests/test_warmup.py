"""First-run compile lanes (dampc_drake/warmup.py): a lane compiles the signature the run uses, so a
warmed-up run compiles no lane kernel a second time; the cold-cache test and its fallbacks."""
import json
import os
import subprocess
import sys
from pathlib import Path

from dampc_drake import warmup

ROOT = Path(__file__).resolve().parents[1]

_SCRIPT = r"""
import json
from dampc_drake import builtin_scenarios, warmup
from dampc_drake.closed_loop import simulate
from dampc_drake.core.control import l1
from dampc_drake.core.estimation import ndob

kernels = [d for lane in range(warmup.LANES) for d in warmup._lane_dispatchers(lane)]
kernels += list(warmup._plant_dispatchers("mujoco"))
kernels += [ndob.ndob_tick_kernel, l1._l1_update]
for name in ("scenario1", "scenario3"):  # without and with obstacles
    s = builtin_scenarios.get(name).fast()
    warmup.warm_lane(0, s, s.controllers)
    warmup.warm_lane(1, s, s.controllers)
    short = s.with_duration(0.3)
    for c in s.controllers:
        simulate(short, c)
print(json.dumps({d.py_func.__name__: [str(sig) for sig in d.signatures] for d in kernels}))
"""


def test_warmed_up_run_compiles_no_lane_kernel_twice():
    """Each kernel the lanes compile is called by the closed loop of every controller (scenarios 1
    and 3) with the lanes' argument types: one signature each after the run (a lane that built an argument
    differently, e.g. a writable L1 state where Drake gives a read-only view, leaves two)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    sigs = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(sigs) >= {"linearize", "rollout", "backward_pass", "quad_forward", "ndob_tick_kernel", "_l1_update"}
    assert {k: v for k, v in sigs.items() if len(v) != 1} == {}


def test_cold_cache_for_an_empty_cache_dir(tmp_path):
    """An empty NUMBA_CACHE_DIR is cold (no kernel compiled: the test only reads the index)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_CACHE_DIR=str(tmp_path))
    code = "from dampc_drake import warmup; print(warmup.cold_cache())"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "True"


def test_no_lanes_when_the_cache_cannot_be_written(monkeypatch):
    """Without a writable cache every process compiles in memory: lanes would only add work."""
    monkeypatch.setattr(warmup.os, "access", lambda path, mode: False)
    assert warmup.cold_cache() is False


def test_no_lanes_when_numba_internals_differ(monkeypatch):
    """An unknown numba cache layout disables the warm-up instead of failing the run."""
    from dampc_drake.core.model import quadrotor

    monkeypatch.setattr(quadrotor.linearize, "_cache", None)
    assert warmup.cold_cache() is False


class _Future:
    def __init__(self, exc=None):
        self.exc = exc

    def result(self):
        if self.exc is not None:
            raise self.exc
        return None


class _Pool:
    """Records the tasks submitted; their futures raise ``exc`` (a worker that died)."""

    def __init__(self, exc=None):
        self.tasks, self.exc = [], exc

    def submit(self, fn, *args):
        self.tasks.append((fn, args))
        return _Future(self.exc)


def test_cold_cache_submits_one_task_per_lane_and_says_so_once(monkeypatch, capsys):
    from dampc_drake import builtin_scenarios, runner

    monkeypatch.setattr(warmup, "cold_cache", lambda plant="mujoco": True)
    s = builtin_scenarios.get("scenario1").fast()
    pool = _Pool()
    assert runner._warm_up(pool, 2, s, s.controllers, None, True) is True
    assert sorted(args[0] for fn, args in pool.tasks) == list(range(warmup.LANES))
    assert all(fn is warmup.try_warm_lane for fn, _ in pool.tasks)
    assert capsys.readouterr().err == warmup.MESSAGE + "\n"


def test_no_lanes_for_a_custom_simulation_one_worker_or_a_warm_cache(monkeypatch, capsys):
    from dampc_drake import builtin_scenarios, runner

    s = builtin_scenarios.get("scenario1").fast()
    monkeypatch.setattr(warmup, "cold_cache", lambda plant="mujoco": True)
    for workers, fn in ((2, lambda scenario, controller, cb: {}), (1, None)):
        pool = _Pool()
        assert runner._warm_up(pool, workers, s, s.controllers, fn, True) is True
        assert pool.tasks == []
    monkeypatch.setattr(warmup, "cold_cache", lambda plant="mujoco": False)
    pool = _Pool()
    assert runner._warm_up(pool, 2, s, s.controllers, None, True) is True and pool.tasks == []
    assert capsys.readouterr().err == ""


def test_a_worker_that_died_in_a_lane_asks_for_a_new_pool(monkeypatch):
    from concurrent.futures.process import BrokenProcessPool

    from dampc_drake import builtin_scenarios, runner

    monkeypatch.setattr(warmup, "cold_cache", lambda plant="mujoco": True)
    s = builtin_scenarios.get("scenario1").fast()
    assert runner._warm_up(_Pool(BrokenProcessPool("worker died")), 2, s, s.controllers, None, False) is False


def test_a_failing_lane_is_reported_not_raised(monkeypatch):
    monkeypatch.setattr(warmup, "warm_lane", lambda lane, scenario, controllers: 1 / 0)
    assert warmup.try_warm_lane(0, None, ()) == "ZeroDivisionError: division by zero"


class _FakeCache:
    """A numba cache stand-in: writable, with or without an index entry."""

    def __init__(self, path, has_entry):
        self._cache_path = str(path)
        self._cache_file = type("F", (), {"_load_index": staticmethod(lambda: {"sig": 1} if has_entry else {})})()


def test_cold_cache_asks_only_for_the_kernels_of_the_run_s_plant(monkeypatch, tmp_path):
    """A run on the Drake plant never compiles the MuJoCo plant's step helpers: with every other
    lane kernel cached, its cache is warm (it used to be cold at every run, re-running the lanes
    and printing the first-run message each time); a MuJoCo run's is cold without them."""
    for lane in range(warmup.LANES):
        for disp in warmup._lane_dispatchers(lane):
            monkeypatch.setattr(disp, "_cache", _FakeCache(tmp_path, True))
    mujoco_helpers = warmup._plant_dispatchers("mujoco")
    assert mujoco_helpers and warmup._plant_dispatchers("drake") == ()
    for disp in mujoco_helpers:
        monkeypatch.setattr(disp, "_cache", _FakeCache(tmp_path, False))
    assert warmup.cold_cache("drake") is False
    assert warmup.cold_cache("mujoco") is True
