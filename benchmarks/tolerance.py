"""Closed loops at several IP-DDP tolerances: tracking, constraint violation and solve time.

For each built-in scenario (``--fast`` variants by default: at most ``scenario.FAST_DURATION``
simulated seconds, MPC at 100 Hz) and each controller of the scenario, the closed loop is run with
the MPC's KKT tolerance ``tol`` (``core.control.mpc.MpcSettings.tol``) in ``--tols`` (default 1e-4, 1e-6,
1e-8); everything else keeps its default, including the warm start's barrier floor
``mu_floor`` = 1e-4 (so below tol = 1e-4 every warm solve has to take the barrier down itself).
Reported per run (``dampc_drake.metrics.compute_metrics``): position RMSE, minimum obstacle
clearance and collisions, the solve time (median, p95, median over the solves that iterated),
the share of solves that took 0 iterations (the warm start already met the tolerance), the
median iterations and the number of solves at the iteration cap or failed.

Usage: python benchmarks/tolerance.py [--tols 1e-4 1e-6 1e-8] [--scenarios ...] [--full] [--json PATH]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dampc_drake.builtin_scenarios import BUILTIN
from dampc_drake.closed_loop import simulate
from dampc_drake.controllers import ControllerConfig
from dampc_drake.core.control.mpc import STATUS_CODES
from dampc_drake.metrics import compute_metrics

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _meta  # noqa: E402


def run_one(scenario, controller: str, tol: float) -> dict:
    base = dict(scenario.controller_settings or {})
    cfg = base.get(controller) or ControllerConfig()
    cfg = ControllerConfig(mpc={**cfg.mpc, "tol": float(tol)}, ndob=dict(cfg.ndob), l1=dict(cfg.l1))
    sc = scenario.replace(controller_settings={**base, controller: cfg})
    log = simulate(sc, controller)
    m = compute_metrics(sc, log)
    status = np.asarray(log["solver_status"])
    st = m["solve_time_ms"] or {}
    return {"scenario": scenario.name, "controller": controller, "tol": tol,
            "position_rmse_m": m["position_rmse_m"]["norm"],
            "min_obstacle_clearance_m": m.get("min_obstacle_clearance_m"), "collided": m.get("collided"),
            "solve_time_ms": st, "iteration_cap": int(np.sum(status == STATUS_CODES["iteration_cap"])),
            "failed": int(np.sum(status == STATUS_CODES["failed"])), "solves": int(status.size),
            "wall_time_s": float(log["wall_time_s"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tols", type=float, nargs="+", default=[1e-4, 1e-6, 1e-8])
    ap.add_argument("--scenarios", nargs="+", default=list(BUILTIN), choices=list(BUILTIN))
    ap.add_argument("--controllers", nargs="+", default=None, help="default: each scenario's")
    ap.add_argument("--full", action="store_true", help="full-length scenarios instead of --fast ones")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if any(not (np.isfinite(t) and t > 0) for t in args.tols):
        ap.error("--tols must be > 0")
    started = _meta.start()
    rows = []
    print(f"{'scenario':10s} {'controller':12s} {'tol':>7s} {'RMSE mm':>8s} {'clear mm':>9s} {'solve ms':>9s} "
          f"{'iter. ms':>9s} {'0-it %':>7s} {'its':>5s} {'cap':>5s} {'fail':>5s}")
    for name in args.scenarios:
        sc = BUILTIN[name] if args.full else BUILTIN[name].fast()
        for ctrl in (args.controllers or [c for c in sc.controllers if c.endswith("mpc")]):
            for tol in args.tols:
                r = run_one(sc, ctrl, tol)
                rows.append(r)
                st = r["solve_time_ms"]
                clear = r["min_obstacle_clearance_m"]
                mi = st.get("median_iterating")
                print(f"{name:10s} {ctrl:12s} {tol:7.0e} {1e3 * r['position_rmse_m']:8.1f} "
                      f"{'-' if clear is None else f'{1e3 * clear:.1f}':>9s} {st.get('median', float('nan')):9.3f} "
                      f"{'-' if mi is None else f'{mi:.3f}':>9s} {100 * st.get('zero_iteration_fraction', float('nan')):7.1f} "
                      f"{st.get('iterations_median', float('nan')):5.1f} {r['iteration_cap']:5d} {r['failed']:5d}",
                      flush=True)
    out = {"rows": rows, "fast": not args.full, "_meta": _meta.run_meta(started)}
    print("load average (1/5/15 min):", out["_meta"].get("loadavg_start"), "->", out["_meta"]["loadavg_end"])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2, default=float))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
