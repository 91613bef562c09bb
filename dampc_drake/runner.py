"""One runner for every scenario: simulate each controller, then write logs, metrics, a summary
and the figures into ``out_dir/<scenario>/``.

Output is written into a temporary directory inside ``out_dir`` and moved into place by
``lifecycle.replace_dir`` (the previous result is kept until the new one is in place; leftovers of a
killed run are recovered or removed at the next start by ``lifecycle.clean_stale``).

Failures are results: a controller whose simulation raises (any ``Exception`` or ``SystemExit``
from Drake, MuJoCo or the solver, or a malformed log) is recorded under ``failed`` in
``metrics.json`` and ``summary.md`` with a one-line cause, the other controllers' results are
written as usual, and ``RunResult.failures`` names it. A run whose failed MPC solves exceed
``metrics.SOLVER_FAILED_FRACTION_LIMIT`` of its solves is listed there too.

The simulation is a callable ``simulate_fn(scenario, controller, progress_cb) -> dict`` (default
``dampc_drake.closed_loop.simulate``); ``progress_cb(t_sim)`` may be called with the simulated
time [s] as the run advances. The dict holds the arrays of ``metrics.LOG_SHAPES`` plus the scalars
``tightening_m`` and ``wall_time_s``. Independent controller runs go to a process pool (spawn
context, ``jobs`` workers): ``simulate_fn`` must then be a module-level (picklable) function.
With an empty numba cache the pool's workers first compile the kernels of ``closed_loop.simulate``
in two halves, one each (``dampc_drake/warmup.py``), and say so in one stderr line.
"""
from __future__ import annotations

import concurrent.futures as cf
from concurrent.futures.process import BrokenProcessPool
import json
import multiprocessing
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dampc_drake import lifecycle
from dampc_drake.metrics import SOLVER_FAILED_FRACTION_LIMIT, compute_metrics, normalize_log
from dampc_drake import controllers as registry
from dampc_drake.scenario import Scenario

PROGRESS_EVERY_S = 2.0  # s of wall time between two progress lines of one run


class Progress:
    """Picklable progress callback: one line on stderr at most every PROGRESS_EVERY_S wall seconds."""

    def __init__(self, scenario: str, controller: str, duration: float, enabled: bool = True, stream=None):
        self.scenario, self.controller, self.duration, self.enabled = scenario, controller, duration, enabled
        self.stream = stream
        self.start = time.perf_counter()
        self.last = -np.inf

    def line(self, t_sim: float, done: bool = False) -> str:
        wall = time.perf_counter() - self.start
        tag = "done" if done else "sim"
        return (
            f"[{self.scenario}] {self.controller:<11s} {tag} t = {t_sim:6.2f} / {self.duration:.2f} s"
            f"   wall {wall:7.1f} s"
        )

    def __call__(self, t_sim: float, done: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if done or now - self.last >= PROGRESS_EVERY_S:
            self.last = now
            print(self.line(float(t_sim), done), file=self.stream or sys.stderr, flush=True)


def default_simulate_fn():
    """``closed_loop.simulate``, as ``_closed_loop_simulate``: a module-level function that imports
    ``dampc_drake.closed_loop`` (and with it Drake) at its first call, so the process that only
    hands the runs to its pool workers (``_simulate_all``) never imports Drake for them."""
    return _closed_loop_simulate


def _closed_loop_simulate(scenario, controller, progress_cb=None):
    """``dampc_drake.closed_loop.simulate(scenario, controller, progress_cb)``, imported at the call."""
    from dampc_drake.closed_loop import simulate

    return simulate(scenario, controller, progress_cb)


def one_line(exc: BaseException) -> str:
    """``Type: first line of the message`` of an exception, at most 200 characters."""
    text = str(exc).strip().splitlines()
    line = f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
    return line if len(line) <= 200 else line[:197] + "..."


METRICS_KEY = "_metrics"  # the entry of a ``_run_one`` result that holds its metrics (not a log array)


def _run_one(simulate_fn, scenario: Scenario, controller: str, progress: bool) -> dict:
    """Worker: one controller's closed-loop run (also run in a child process).

    Returns the normalised log plus, under ``METRICS_KEY``, its ``compute_metrics`` (computed here,
    in parallel with the other workers' runs, instead of one after the other in the parent; None
    when it raised: the parent then computes them and raises as before), or
    ``{"failed": one-line cause}`` when the simulation raised (``SystemExit`` included: Drake
    reports some internal failures that way).
    """
    lifecycle.silence_mujoco_log()
    try:
        if simulate_fn is None:
            simulate_fn = default_simulate_fn()
        cb = Progress(scenario.name, controller, scenario.duration, progress)
        t0 = time.perf_counter()
        log = dict(simulate_fn(scenario, controller, cb))
        wall = time.perf_counter() - t0
        if "wall_time_s" not in log or log["wall_time_s"] is None or not np.isfinite(log["wall_time_s"]):
            log["wall_time_s"] = wall
        log = normalize_log(log)
        cb(float(log["t"][-1]), done=True)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a failure is a result
        return {"failed": one_line(exc)}
    try:
        log[METRICS_KEY] = compute_metrics(scenario, log)
    except Exception:  # noqa: BLE001 - not a failed run: run_scenario recomputes and raises
        log[METRICS_KEY] = None
    return log


@dataclass(frozen=True)
class RunResult:
    scenario: Scenario
    out_dir: Path  # the final out_dir/<scenario>
    metrics: dict  # controller -> metrics dict
    files: tuple  # every file written (final paths)
    failures: dict = None  # controller -> one-line cause (simulation raised, or too many failed solves)


def check_controllers(scenario: Scenario, controllers) -> tuple:
    out = _check_controllers(scenario, controllers)
    if getattr(scenario, "robot", None) is not None:  # bad robot input is bad input: checked before any run
        from dampc_drake.robot_closed_loop import mpc_settings
        from dampc_drake.robots.robot_spec import resolve

        resolve(scenario.robot)
        for c in out:
            mpc_settings(scenario, c)
    return out


def _check_controllers(scenario: Scenario, controllers) -> tuple:
    """The scenario's controllers, or ``controllers`` checked against the registry (``controllers.py``)."""
    if controllers is None:
        return scenario.controllers
    return registry.check_names(controllers)


def prepare_out_dir(out_dir) -> Path:
    """Create ``out_dir`` if needed and check that it is a writable directory (ValueError if not)."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"output directory {str(out_dir)!r} exists and is not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out_dir, prefix=".probe-", delete=True)
        probe.close()
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ValueError(f"output directory {str(out_dir)!r} is not writable: {reason}") from None
    return out_dir


def _uses_default_simulation(simulate_fn) -> bool:
    """``simulate_fn`` is ``closed_loop.simulate`` (None or ``_closed_loop_simulate``: the default),
    whose kernels ``warmup`` knows."""
    return simulate_fn is None or simulate_fn is _closed_loop_simulate or (
        getattr(simulate_fn, "__module__", None) == "dampc_drake.closed_loop"
        and getattr(simulate_fn, "__name__", None) == "simulate")


def _warm_up(pool, workers, scenario, controllers, simulate_fn, progress) -> bool:
    """With an empty numba cache, compile the kernels once, half in each of two pool workers
    (``dampc_drake/warmup.py``), before the controller runs start; they then load the other
    worker's half from the cache instead of compiling all of it in every worker. Only for the
    default simulation (``closed_loop.simulate``; a custom ``simulate_fn`` may not use these
    kernels). The lanes are ordinary tasks that never raise and the runs are submitted after
    both returned, so nothing waits on another worker; a lane that fails costs its time only.
    Returns False when the pool broke meanwhile (a worker died): the caller starts a new one."""
    if workers < 2 or not _uses_default_simulation(simulate_fn):
        return True
    from dampc_drake import warmup

    if not warmup.cold_cache(scenario.plant):
        return True
    if progress:
        print(warmup.MESSAGE, file=sys.stderr, flush=True)
    lanes = [pool.submit(warmup.try_warm_lane, lane, scenario, tuple(controllers)) for lane in range(warmup.LANES)]
    alive = True
    for f in lanes:
        try:
            f.result()
        except Exception:  # noqa: BLE001 - a worker died (BrokenProcessPool): the runs get a new pool
            alive = False
    return alive


def _simulate_all(scenario, controllers, simulate_fn, jobs, progress, finish=None):
    """The ``_run_one`` results (controller -> dict), or ``finish(results, submit)`` when given:
    called while the pool still runs, ``submit`` its ``submit`` (None without a pool), so that the
    post-processing can hand work to the idle workers (``_draw_figures``) and an interrupt stops
    those tasks like the runs."""
    if jobs <= 1 or len(controllers) == 1:
        if progress and _uses_default_simulation(simulate_fn):
            from dampc_drake import warmup

            if warmup.cold_cache(scenario.plant):  # compiled here at the first calls, one process: no lanes
                print(warmup.MESSAGE, file=sys.stderr, flush=True)
        out = {c: _run_one(simulate_fn, scenario, c, progress) for c in controllers}
        return out if finish is None else finish(out, None)
    ctx = multiprocessing.get_context("spawn")
    workers = min(jobs, len(controllers))
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=lifecycle.die_with_parent)
    try:
        if not _warm_up(pool, workers, scenario, controllers, simulate_fn, progress):
            pool.shutdown(wait=True)
            pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=lifecycle.die_with_parent)
        futures = {c: pool.submit(_run_one, simulate_fn, scenario, c, progress) for c in controllers}
        out = {}
        for c, f in futures.items():
            try:
                out[c] = f.result()
            except Exception as exc:  # noqa: BLE001 - a worker died (BrokenProcessPool, ...)
                out[c] = {"failed": one_line(exc)}
        if finish is not None:
            out = finish(out, pool.submit)
        pool.shutdown(wait=True)
        return out
    except BaseException:  # interrupted: do not wait for running simulations
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            proc.terminate()
        for proc in procs:  # gone before the caller removes the output folder a figure task writes into
            proc.join(timeout=5.0)
        pool.shutdown(wait=False, cancel_futures=True)
        raise


FIGURE_SHARES = 2  # pool tasks the figures are split into (each draws every FIGURE_SHARES-th of plotting.STEMS)


def _figures_task(scenario, logs: dict, out_dir, share: int, shares: int) -> list:
    """Worker: the figures ``share::shares`` of ``plotting.STEMS`` (``make_figures``), as
    ``(index in STEMS, paths)`` pairs, so the parent lists them in ``make_figures``' order."""
    from dampc_drake import plotting

    stems = list(plotting.STEMS.values())
    return [(i, plotting.make_figures(scenario, logs, out_dir, stems=(stems[i],)))
            for i in range(share, len(stems), shares)]


def _submit_figures(submit, scenario, logs, out_dir) -> list:
    """Start drawing the figures of ``logs`` in the pool (``_figures_task``): the futures, or []
    without a pool (``_collect_figures`` then draws them here)."""
    if submit is None:
        return []
    try:
        return [submit(_figures_task, scenario, logs, out_dir, k, FIGURE_SHARES) for k in range(FIGURE_SHARES)]
    except Exception:  # noqa: BLE001 - a broken pool (a worker died): drawn here instead
        return []


def _collect_figures(futures, scenario, logs, out_dir) -> list:
    """The figure paths in ``plotting.make_figures``' order: from the pool's ``futures``, or drawn
    here (``make_figures``) when there are none. Raises what drawing a figure raised."""
    if not futures:
        from dampc_drake.plotting import make_figures

        return make_figures(scenario, logs, out_dir)
    try:
        parts = [part for f in futures for part in f.result()]
    except BrokenProcessPool:  # a worker died (not a figure failure): drawn here instead
        return _collect_figures([], scenario, logs, out_dir)
    return [path for _, paths in sorted(parts, key=lambda part: part[0]) for path in paths]


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean_nan(o):
    if isinstance(o, float) and not np.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _clean_nan(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean_nan(v) for v in o]
    return o


def _fmt(v, spec=".4f"):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return format(v, spec)


def summary_markdown(scenario: Scenario, metrics: dict, figures, failures: dict | None = None) -> str:
    """Human-readable summary.md: scenario, one metrics table, steady-state errors, figures."""
    lines = [f"# {scenario.name}{' (--fast)' if scenario.is_fast else ''}", "", scenario.description, ""]
    lines += [
        f"- duration {scenario.duration:g} s, plant ({scenario.plant}) step {scenario.plant_dt * 1e3:g} ms, "
        f"NDOB {1 / scenario.ndob_dt:g} Hz, MPC {scenario.mpc_rate_hz:g} Hz, horizon "
        f"{scenario.horizon_steps} x {scenario.horizon_dt:g} s, gamma^2 = {scenario.ndob_gamma2:g}",
        f"- p(0) = {scenario.p0}",
    ]
    for ob in scenario.obstacles:
        lines.append(f"- obstacle: {ob.kind}, centre {ob.center} m, radius {ob.radius:g} m")
    lines += ["", "| metric | " + " | ".join(metrics) + " |", "|---|" + "---|" * len(metrics)]
    rows = [
        ("position RMSE norm [m]", lambda m: _fmt(m["position_rmse_m"]["norm"])),
        ("position RMSE x / y / z [m]", lambda m: " / ".join(_fmt(m["position_rmse_m"][a]) for a in "xyz")),
        ("mean total thrust [N]", lambda m: _fmt(m["mean_total_thrust_N"], ".3f")),
        ("min obstacle clearance [m]", lambda m: _fmt(m["min_obstacle_clearance_m"])),
        ("collided", lambda m: _fmt(m["collided"])),
        ("vehicle radius [m]", lambda m: _fmt(m.get("vehicle_radius_m"))),
        ("tightening [m]", lambda m: _fmt(m["tightening_m"])),
        ("time inside own margin / in collision [s]",
         lambda m: f"{_fmt(m.get('time_inside_margin_s'))} / {_fmt(m.get('time_in_collision_s'))}"),
        ("fallback fraction / cold restarts / failed solves",
         lambda m: f"{_fmt(m.get('fallback_fraction'), '.3f')} / {m.get('cold_restarts', 0)} / "
                   f"{m.get('solver_failed_count', 0)}"),
        ("max ||x_r - x_p|| / bound (eq. 45)", lambda m: _fmt(m["bound_max_ratio"], ".3f")),
        ("NDOB force estimate RMSE [N]", lambda m: _fmt(m["estimate_rmse_N"])),
        ("solve time median / p95 / max [ms]",
         lambda m: " / ".join(_fmt(m["solve_time_ms"][k], ".2f") for k in ("median", "p95", "max"))
         if m["solve_time_ms"] else "–"),
        ("wall / simulated time", lambda m: _fmt(m["realtime_factor"], ".2f")),
    ]
    rows.append(("failed MPC solves (fraction)", lambda m: f"{m['solver_failed_count']} of {m['solver_solves']}"
                 + ("" if m["solver_failed_fraction"] is None else f" ({m['solver_failed_fraction']:.1%})")))
    for title, fn in rows:
        lines.append(f"| {title} | " + " | ".join(fn(m) for m in metrics.values()) + " |")
    for k, (t0, t1, label) in enumerate(scenario.disturbance_intervals):
        cells = []
        for m in metrics.values():
            s = m["steady_state_error_m"][k]
            cells.append(" / ".join(_fmt(s[a]) for a in ("x", "y", "z", "norm")))
        lines.append(f"| steady-state error x / y / z / norm [m], {label} ({t0:g}-{t1:g} s) | " + " | ".join(cells) + " |")
    for c, cause in (failures or {}).items():
        lines.append(f"\n**{c} failed**: {cause}")
    lines += ["", f"A run fails when more than {SOLVER_FAILED_FRACTION_LIMIT:.0%} of its MPC solves fail "
              "(solver status failed or unsafe_state).", ""]
    lines += ["Figures: " + ", ".join(sorted({Path(f).name for f in figures})), ""]
    return "\n".join(lines)


def _write_replays(scenario, logs, tmp) -> list:
    """One Meshcat HTML replay per controller. A replay is an extra: if Meshcat cannot start
    (no free port, ...), say so on stderr and keep the rest of the result."""
    try:
        from dampc_drake.replay import write_replay

        return [write_replay(scenario, log, tmp / f"replay_{c}.html") for c, log in logs.items()]
    except Exception as exc:  # noqa: BLE001 - the figures and metrics are still valid
        print(f"dampc: warning: Meshcat replay skipped: {exc}", file=sys.stderr)
        return []


def _start_live_meshcat():
    """The process's live Meshcat view (``systems/meshcat_live.py``), or None with one warning line
    when it cannot start (no free port, ...): like a replay, the live view is an extra, and the
    run goes on without it."""
    try:
        from dampc_drake.systems.meshcat_live import live_meshcat

        return live_meshcat()
    except Exception as exc:  # noqa: BLE001 - the simulation and its results do not need the view
        print(f"dampc: warning: --meshcat: live view not started: {one_line(exc)}", file=sys.stderr)
        return None


def run_scenario(
    scenario: Scenario,
    controllers=None,
    out_dir="results",
    fast: bool = False,
    simulate_fn=None,
    jobs: int = 2,
    progress: bool = True,
    replay: bool = True,
    meshcat: bool = False,
) -> RunResult:
    """Simulate ``controllers`` (default: the scenario's) on ``scenario`` and write the results.

    Files in ``out_dir/<scenario.name>/``: ``<controller>.npz`` (the log, plus ``scenario_json``),
    ``metrics.json`` (``controllers``: metrics of the controllers that ran; ``failed``: controller ->
    one-line cause), ``summary.md``, figures (PNG + PDF) of the controllers that ran. Raises
    ValueError for bad input (unknown controller, unwritable out_dir) before anything is written.
    ``meshcat``: a live Meshcat view of each run (``systems/meshcat_live.py``): the controllers
    run one after the other in this process with ``closed_loop.simulate`` (``simulate_fn`` and
    ``jobs`` are not used), and each recording is also written as ``meshcat_<controller>.html``;
    when Meshcat cannot start, a warning and the run without it (``_start_live_meshcat``).
    """
    if fast:
        scenario = scenario.fast()
    controllers = check_controllers(scenario, controllers)
    out_dir = prepare_out_dir(out_dir)
    lifecycle.clean_stale(out_dir)
    if getattr(scenario, "robot", None) is not None:  # a generic robot: dampc_drake/robot_runner.py
        from dampc_drake.robot_runner import run_robot_scenario

        if meshcat:
            print("dampc: warning: --meshcat: live view of quadrotor scenarios only", file=sys.stderr)
        final, metrics, files, failures = run_robot_scenario(scenario, controllers, out_dir, replay=replay)
        return RunResult(scenario=scenario, out_dir=final, metrics=metrics, files=files, failures=failures)
    final = out_dir / scenario.name
    tmp = Path(tempfile.mkdtemp(prefix=f"{lifecycle.TMP_PREFIX}{scenario.name}-", dir=out_dir))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it 0700; the result is an ordinary folder
    live = _start_live_meshcat() if meshcat else None
    if live is not None:
        simulate_fn, jobs = live.simulate, 1
    try:
        def finish(raw, submit):
            # in the pool's lifetime (``_simulate_all``): the figures are drawn by the idle workers
            # while this process writes the logs and the replays
            logs, metrics, failures = {}, {}, {}
            for c in controllers:
                if "failed" in raw[c]:
                    failures[c] = raw[c]["failed"]
                    continue
                computed = raw[c].pop(METRICS_KEY, None)
                logs[c] = raw[c]
                metrics[c] = computed if computed is not None else compute_metrics(scenario, logs[c])
                if metrics[c]["solver_failed_over_limit"]:
                    failures[c] = (f"{metrics[c]['solver_failed_count']} of {metrics[c]['solver_solves']} MPC "
                                   f"solves failed (limit {SOLVER_FAILED_FRACTION_LIMIT:.0%})")
            drawing = _submit_figures(submit, scenario, logs, tmp) if logs else []
            scen_json = json.dumps(scenario.to_dict())
            files = []
            for c, log in logs.items():
                path = tmp / f"{c}.npz"
                np.savez_compressed(path, **log, controller=c, scenario_json=scen_json)
                files.append(path)
            replays = _write_replays(scenario, logs, tmp) if replay and logs else []
            figures = []
            if logs:
                try:
                    figures = _collect_figures(drawing, scenario, logs, tmp)
                except Exception as exc:  # noqa: BLE001 - the metrics are still written; the run failed
                    failures["figures"] = one_line(exc)
            return logs, metrics, failures, files + figures + replays, figures

        logs, metrics, failures, files, figures = _simulate_all(scenario, controllers, simulate_fn, jobs, progress,
                                                                finish)
        if live is not None:
            files += live.write_pages(tmp, logs)
        doc = {"scenario": scenario.to_dict(), "controllers": metrics,
               "failed": {c: failures[c] for c in (*controllers, "figures") if c in failures},
               "solver_failed_fraction_limit": SOLVER_FAILED_FRACTION_LIMIT}
        (tmp / "metrics.json").write_text(
            json.dumps(_clean_nan(doc), indent=2, default=_json_default, allow_nan=False) + "\n"
        )
        (tmp / "summary.md").write_text(summary_markdown(scenario, metrics, figures, failures))
        files += [tmp / "metrics.json", tmp / "summary.md"]
        lifecycle.raise_if_signalled()  # a SIGTERM that C++ code swallowed still stops the run
        lifecycle.replace_dir(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    files = tuple(final / Path(f).name for f in files)
    return RunResult(scenario=scenario, out_dir=final, metrics=metrics, files=files, failures=failures)


def load_log(path) -> dict:
    """Read a ``<controller>.npz`` back into a dict of arrays (scalars as floats)."""
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files}
    for k in ("tightening_m", "wall_time_s", "vehicle_radius_m"):
        if k in out:
            out[k] = float(out[k])
    for k in ("controller", "scenario_json"):
        if k in out:
            out[k] = str(out[k])
    return out
