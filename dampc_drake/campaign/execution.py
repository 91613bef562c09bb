"""Campaign execution: one task per (sample, controller), serial or on Dask distributed; the
campaign driver (journal appends, resume, summary and figures once the table is complete)."""
from __future__ import annotations

import csv
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dampc_drake.scenario import Scenario

from .spec import CampaignSpec
from .summary import summarize, summarize_by_noise, summary_markdown
from .table import (CSV_NAME, FAILED_SOLVE_CODE, HASH_COLUMN, METRIC_COLUMNS, RESULT_COLUMNS, _cell,
                    _write_table, check_table)


def run_task(task: dict) -> dict:
    """Simulate one (sample, controller); never raises: failures become ``status = failed`` rows.

    ``task``: sample, controller, scenario (``Scenario.to_dict()``), fail (bool), log_path (str or
    None), max_solver_failure_frac, success_rmse_m. Returns the row's result and metric fields.
    """
    row = {"status": "failed", "error": ""}
    try:
        from dampc_drake.lifecycle import silence_mujoco_log

        silence_mujoco_log()  # no MUJOCO_LOG.TXT in the worker's working directory
        if task.get("fail"):
            raise RuntimeError(f"injected failure (fail_samples) in sample {task['sample']}")
        from dampc_drake.closed_loop import simulate
        from dampc_drake.metrics import compute_metrics, normalize_log

        scenario = Scenario.from_dict(task["scenario"])
        t0 = time.perf_counter()
        log = normalize_log(dict(simulate(scenario, task["controller"])))
        if not np.isfinite(log["wall_time_s"]):
            log["wall_time_s"] = time.perf_counter() - t0
        m = compute_metrics(scenario, log)
        codes = np.asarray(log.get("solver_status", np.zeros(0)), dtype=int)
        nfail = int(np.sum(codes >= FAILED_SOLVE_CODE))
        st = m["solve_time_ms"] or {}
        rm = m["position_rmse_m"]
        row.update({
            "position_rmse_m": rm["norm"], "position_rmse_x_m": rm["x"], "position_rmse_y_m": rm["y"],
            "position_rmse_z_m": rm["z"], "min_obstacle_clearance_m": m["min_obstacle_clearance_m"],
            "collided": m["collided"], "estimate_rmse_N": m["estimate_rmse_N"],
            "mean_total_thrust_N": m["mean_total_thrust_N"], "bound_max_ratio": m["bound_max_ratio"],
            "solves": int(codes.size), "solver_failures": nfail, "solve_time_median_ms": st.get("median"),
            "solve_time_max_ms": st.get("max"), "wall_time_s": m["wall_time_s"],
            "realtime_factor": m["realtime_factor"], "fallback_fraction": m.get("fallback_fraction"),
            "cold_restarts": m.get("cold_restarts"), "time_inside_margin_s": m.get("time_inside_margin_s"),
            "vehicle_radius_m": m.get("vehicle_radius_m"),
        })
        if codes.size and nfail / codes.size > task["max_solver_failure_frac"]:
            row["status"] = "solver_failed"
            row["error"] = f"MPC solve failed in {nfail} of {codes.size} solves"
        else:
            row["status"] = "ok"
        if task.get("log_path"):
            path = Path(task["log_path"])
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".tmp.npz")
            np.savez_compressed(tmp, **log, controller=task["controller"], scenario_json=json.dumps(task["scenario"]))
            os.replace(tmp, path)
    except (Exception, SystemExit) as exc:  # recorded, the campaign goes on (SystemExit: Drake internals)
        text = str(exc).strip().splitlines()
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {text[0] if text else ''}".strip()
    row["success"] = bool(row["status"] == "ok" and not row.get("collided", False)
                          and row.get("position_rmse_m") is not None
                          and row["position_rmse_m"] <= task["success_rmse_m"])
    return row


# ----------------------------------------------------------------------------------------------
# Table
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CampaignResult:
    out_dir: Path
    table: Path
    rows: list  # final rows (dicts of strings), sorted by (sample, controller order)
    executed: int  # tasks computed by this invocation
    skipped: int  # tasks found already done in campaign.csv
    summary: dict
    files: tuple
    wall_s: float


class _Bar:
    def __init__(self, total_samples, enabled, stream=None):
        self.total, self.enabled, self.stream = total_samples, enabled, stream or sys.stderr
        self.t0 = time.perf_counter()

    def show(self, samples_done, tasks_done, tasks_total, failed, final=False):
        if not self.enabled:
            return
        width = 30
        frac = samples_done / self.total if self.total else 1.0
        bar = "#" * int(round(width * frac)) + "." * (width - int(round(width * frac)))
        self.stream.write(f"\r[campaign] [{bar}] {samples_done}/{self.total} samples  tasks {tasks_done}/{tasks_total}"
                          f"  failed {failed}  {time.perf_counter() - self.t0:7.1f} s")
        if final:
            self.stream.write("\n")
        self.stream.flush()


def _check_out_dir(spec: CampaignSpec, out: Path) -> None:
    from dampc_drake.runner import prepare_out_dir

    prepare_out_dir(out)
    saved = out / "spec.json"
    mine = {k: v for k, v in spec.raw.items() if k != "n_samples"}
    if saved.exists():
        try:
            theirs = json.loads(saved.read_text())
            theirs = {k: v for k, v in theirs.items() if k != "n_samples"} if isinstance(theirs, dict) else None
        except (OSError, ValueError):
            theirs = None
        if theirs is not None and json.loads(json.dumps(mine)) != theirs:
            diff = sorted(k for k in set(mine) | set(theirs) if json.loads(json.dumps(mine.get(k))) != theirs.get(k))
            raise ValueError(f"{out} holds a campaign with a different spec (field {diff[0]!r} differs); "
                             "use another --out to start a new one")


def run_campaign(spec: CampaignSpec, out_dir, workers: int | None = None, scheduler: str | None = None,
                 serial: bool = False, progress: bool = True, max_tasks: int | None = None,
                 figures: bool = True) -> CampaignResult:
    """Run (or resume) ``spec`` into ``out_dir``; see the module docstring.

    ``workers``: LocalCluster process workers (default ``os.cpu_count()``, one thread each);
    ``scheduler``: address of a running Dask scheduler (used unchanged; its workers must have
    ``dampc_drake`` installed); ``serial``: no Dask, tasks in this process, in order;
    ``max_tasks``: stop after submitting this many new tasks (an interrupted campaign, for tests).
    """
    wall0 = time.perf_counter()
    out = Path(out_dir)
    _check_out_dir(spec, out)
    table = out / CSV_NAME
    columns = spec.columns()
    if table.exists():
        with table.open(newline="", errors="replace") as fh:
            header = next(csv.reader(fh), None)
        if header is not None and header != list(columns):
            raise ValueError(f"{table.name} in {out} has other columns than this spec's (another campaign); "
                             "use another --out")
    existing, problems = check_table(table, spec)  # ValueError (bad input) before anything is written
    for problem in problems:
        print(f"dampc: warning: {table.name} {problem}; the row is redone", file=sys.stderr)
    (out / "spec.json").write_text(json.dumps(spec.raw, indent=2) + "\n")
    done = {}
    for r in existing:
        done.setdefault((int(r["sample"]), r["controller"]), r)
    _write_table(table, columns, list(done.values()))  # drops partial / corrupt lines before appending
    todo = [(i, c) for i in range(spec.n_samples) for c in spec.controllers if (i, c) not in done]
    skipped = spec.n_samples * len(spec.controllers) - len(todo)
    if max_tasks is not None:
        todo = todo[:max(0, int(max_tasks))]
    params = {i: spec.sample_params(i) for i in sorted({i for i, _ in todo})}
    scen = {i: spec.sample_scenario(i).to_dict() for i in params}

    def task(i, c):
        return {"sample": i, "controller": c, "scenario": scen[i], "fail": i in spec.fail_samples,
                "log_path": str((out / "samples" / f"{i:05d}_{c}.npz").resolve()) if spec.save_logs else None,
                "max_solver_failure_frac": spec.max_solver_failure_frac, "success_rmse_m": spec.success_rmse_m}

    rows = dict(done)
    per_sample = {}
    for (i, c) in rows:
        per_sample[i] = per_sample.get(i, 0) + 1
    n_ctrl = len(spec.controllers)
    bar = _Bar(spec.n_samples, progress)
    counts = {"tasks": 0, "failed": sum(r["status"] == "failed" for r in existing)}

    f = table.open("a", newline="")
    writer = csv.writer(f, lineterminator="\n")

    def record(i, c, result):
        row = {"sample": str(i), "controller": c, **{k: _cell(v) for k, v in params[i].items()},
               HASH_COLUMN: spec.row_hash(i, c, params[i]),
               **{k: _cell(result.get(k)) for k in RESULT_COLUMNS + METRIC_COLUMNS}}
        writer.writerow([row.get(k, "") for k in columns])
        f.flush()
        os.fsync(f.fileno())
        rows[(i, c)] = row
        per_sample[i] = per_sample.get(i, 0) + 1
        counts["tasks"] += 1
        counts["failed"] += row["status"] == "failed"
        bar.show(sum(1 for v in per_sample.values() if v >= n_ctrl), skipped + counts["tasks"],
                 spec.n_samples * n_ctrl, counts["failed"])

    try:
        bar.show(sum(1 for v in per_sample.values() if v >= n_ctrl), skipped, spec.n_samples * n_ctrl,
                 counts["failed"])
        if todo and serial:
            for i, c in todo:
                record(i, c, run_task(task(i, c)))
        elif todo:
            _run_dask(todo, task, record, workers, scheduler)
    finally:
        f.close()
        bar.show(sum(1 for v in per_sample.values() if v >= n_ctrl), skipped + counts["tasks"],
                 spec.n_samples * n_ctrl, counts["failed"], final=True)
    order = {c: k for k, c in enumerate(spec.controllers)}
    final = sorted((r for (i, c), r in rows.items() if i < spec.n_samples and c in order),
                   key=lambda r: (int(r["sample"]), order[r["controller"]]))
    _write_table(table, columns, final)
    summary = summarize(spec, final)
    by_noise = summarize_by_noise(spec, final)
    wall = time.perf_counter() - wall0
    files = [table, out / "spec.json", out / "summary.json", out / "summary.md"]
    doc = {"spec": spec.raw, "controllers": summary, "executed_tasks": counts["tasks"], "skipped_tasks": skipped,
           "wall_time_s": wall, "runs_per_hour": 3600.0 * counts["tasks"] / wall if counts["tasks"] else None}
    if by_noise is not None:
        doc["by_noise_level"] = by_noise
    (out / "summary.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "summary.md").write_text(summary_markdown(spec, summary, wall, by_noise))
    if figures and final:
        from dampc_drake.plotting import campaign_figures

        files += campaign_figures(spec, final, out)
    return CampaignResult(out_dir=out, table=table, rows=final, executed=counts["tasks"], skipped=skipped,
                          summary=summary, files=tuple(files), wall_s=wall)


def _run_dask(todo, task, record, workers, scheduler) -> None:
    import logging

    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        n = int(workers or os.cpu_count() or 1)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
        client = Client(cluster)
        # our own workers die with this process, also when it is killed (SIGKILL): on Linux each
        # asks for SIGTERM when its parent goes (lifecycle.die_with_parent)
        from dampc_drake.lifecycle import die_with_parent

        client.run(die_with_parent)
    try:
        futures = {}
        for i, c in todo:
            fut = client.submit(run_task, task(i, c), pure=False, key=f"dampc-task-{i}-{c}-{os.urandom(4).hex()}")
            futures[fut] = (i, c)
        for fut in as_completed(futures):
            i, c = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:  # a worker died (KilledWorker), a cancelled task, ...
                text = str(exc).strip().splitlines()
                result = {"status": "failed", "error": f"{type(exc).__name__}: {text[0] if text else ''}",
                          "success": False}
            record(i, c, result)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
