"""``dampc run`` for a scenario with a generic robot (``robot:`` block): simulate vanilla MPC and
DA-MPC (``robot_closed_loop``), write ``<controller>.npz``, ``metrics.json``, ``summary.md``, the
figures (state and input against time, NDOB estimate against the applied generalized force) and a
Meshcat replay per controller from the robot's own geometry, into ``out_dir/<scenario>/``.

Metrics per controller: RMS and final tangent error to x_ref (per state and as a norm over the
configuration), the RMS of the input, NDOB estimate RMSE [N or N m] against the applied tau_d,
solve time median / p95 and wall / simulated time.
"""
from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from dampc_drake import lifecycle
from dampc_drake.robot_closed_loop import ROBOT_CONTROLLERS, simulate_robot
from dampc_drake.robots.robot_spec import resolve


def robot_metrics(log: dict, nq: int, duration: float) -> dict:
    e = log["x"] - log["x_ref"]
    rms = np.sqrt(np.mean(e ** 2, axis=0))
    est = log["d_hat"] - log["tau_d"]
    st = np.asarray(log["solve_time_s"]) * 1e3
    return {
        "rms_error": rms.tolist(),
        "configuration_rms_norm": float(np.sqrt(np.mean(np.sum(e[:, :nq] ** 2, axis=1)))),
        "final_error": e[-1].tolist(),
        "input_rms": float(np.sqrt(np.mean(log["u"] ** 2))),
        "estimate_rmse": None if np.all(np.isnan(est)) else float(np.sqrt(np.nanmean(est ** 2))),
        "solve_time_ms": {"median": float(np.median(st)), "p95": float(np.percentile(st, 95))} if st.size else None,
        "solver_failed": int(np.sum(np.asarray(log["solver_status"]) >= 3)),
        "realtime_factor": float(log["wall_time_s"] / duration),
    }


def robot_figures(scenario, logs: dict, nq: int, out: Path) -> list:
    """``state_input`` and (with an observer) ``estimate``, as PNG and PDF (``plotting``)."""
    from dampc_drake.plotting import fig_robot_estimate, fig_robot_state_input, save_figure

    files = save_figure(fig_robot_state_input(scenario, logs, nq), out, "state_input")
    fig = fig_robot_estimate(scenario, logs, nq)
    if fig is not None:
        files += save_figure(fig, out, "estimate")
    return files


def run_robot_scenario(scenario, controllers, out_dir, replay: bool = True):
    """Returns (final dir, metrics, files, failures)."""
    for c in controllers:
        if c not in ROBOT_CONTROLLERS:
            raise ValueError(f"controller {c!r} is not available for robot {scenario.robot.name!r} (L1-NMPC is "
                             f"quadrotor-specific; use {', '.join(ROBOT_CONTROLLERS)})")
    spec = resolve(scenario.robot)
    nq = spec.plant.num_positions()
    out_dir = Path(out_dir)
    final = out_dir / scenario.name
    tmp = Path(tempfile.mkdtemp(prefix=f"{lifecycle.TMP_PREFIX}{scenario.name}-", dir=out_dir))
    try:
        logs, metrics, failures, files = {}, {}, {}, []
        for c in controllers:
            mc = None
            if replay:
                try:
                    from dampc_drake.replay import _meshcat

                    mc = _meshcat()
                    mc.Delete()
                except Exception as exc:  # noqa: BLE001 - a replay is an extra
                    print(f"dampc: warning: Meshcat replay skipped: {exc}", file=sys.stderr)
            try:
                logs[c] = simulate_robot(scenario, c, spec, meshcat=mc)
            except (Exception, SystemExit) as exc:  # noqa: BLE001 - a failure is a result
                failures[c] = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
                continue
            metrics[c] = robot_metrics(logs[c], nq, scenario.duration)
            p = tmp / f"{c}.npz"
            np.savez_compressed(p, **logs[c], controller=c, scenario_json=json.dumps(scenario.to_dict()))
            files.append(p)
            if mc is not None:
                p = tmp / f"replay_{c}.html"
                p.write_text(mc.StaticHtml())
                files.append(p)
        if logs:
            files += robot_figures(scenario, logs, nq, tmp)
        doc = {"scenario": scenario.to_dict(), "controllers": metrics, "failed": failures}
        (tmp / "metrics.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")
        lines = [f"# {scenario.name}{' (--fast)' if scenario.is_fast else ''}", "", scenario.description, "",
                 f"robot {spec.name} ({Path(spec.path).name}), MPC {1 / scenario.mpc_dt:g} Hz, horizon "
                 f"{scenario.horizon_steps} x {scenario.horizon_dt:g} s", "",
                 "| metric | " + " | ".join(metrics) + " |", "|---|" + "---|" * len(metrics)]
        for key in ("configuration_rms_norm", "input_rms", "estimate_rmse", "solver_failed", "realtime_factor"):
            lines.append(f"| {key} | " + " | ".join("–" if m[key] is None else f"{m[key]:.4g}" for m in metrics.values()) + " |")
        lines.append("| final error | " + " | ".join(str(np.round(m["final_error"], 4).tolist()) for m in metrics.values()) + " |")
        for c, cause in failures.items():
            lines.append(f"\n**{c} failed**: {cause}")
        (tmp / "summary.md").write_text("\n".join(lines) + "\n")
        files += [tmp / "metrics.json", tmp / "summary.md"]
        lifecycle.replace_dir(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final, metrics, tuple(final / Path(f).name for f in files), failures
