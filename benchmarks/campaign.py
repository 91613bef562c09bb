"""Campaign throughput: runs per hour of 10 s closed loops at the paper's rates on Dask workers.

Runs ``scenarios/examples/campaign_scenario2.yaml`` (scenario 2, 10 s, MPC 500 Hz, NDOB and plant
1 kHz, the three controllers, mass and inertia mismatch) with ``--samples`` samples into a
temporary directory through ``dampc_drake.campaign.run_campaign`` on a ``LocalCluster`` of
``--workers`` processes (issue 15 item 7 asks for >= 2000 runs per hour on 2 workers), and
prints and writes:

* ``runs_per_hour``: tasks / wall time of the whole campaign (cluster start-up, kernel loading,
  the runs, the table; figures are off), the figure ``summary.json`` of every campaign records;
* per controller: the median wall time of one run and its wall / simulated ratio (each run's own
  ``wall_time_s``, measured inside the worker around the simulation);
* ``overhead_s``: campaign wall time minus the runs' wall time divided by the workers (what is
  not simulation: start-up, scheduling, metrics, the table).

Usage: python benchmarks/campaign.py [--samples N] [--workers W] [--spec PATH] [--json PATH]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _meta  # noqa: E402

from dampc_drake.campaign import load_spec, run_campaign  # noqa: E402

SPEC = _meta.ROOT / "scenarios" / "examples" / "campaign_scenario2.yaml"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=8, help="samples (each runs every controller; default 8)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--spec", type=Path, default=SPEC)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    started = _meta.start()
    spec = load_spec(args.spec)
    spec = dataclasses.replace(spec, n_samples=int(args.samples), raw={**spec.raw, "n_samples": int(args.samples)})
    with tempfile.TemporaryDirectory(prefix="dampc-campaign-bench-") as tmp:
        res = run_campaign(spec, Path(tmp) / "out", workers=args.workers, progress=False, figures=False)
    rows = res.rows
    per = {}
    for c in spec.controllers:
        mine = [r for r in rows if r["controller"] == c and r["status"] in ("ok", "solver_failed")]
        wall = np.array([float(r["wall_time_s"]) for r in mine])
        rtf = np.array([float(r["realtime_factor"]) for r in mine])
        per[c] = {"runs": len(mine), "run_wall_s_median": float(np.median(wall)) if wall.size else None,
                  "wall_per_sim_median": float(np.median(rtf)) if rtf.size else None,
                  "failed": sum(r["status"] == "failed" for r in rows if r["controller"] == c)}
    run_wall = sum(float(r["wall_time_s"]) for r in rows if r.get("wall_time_s") not in (None, ""))
    out = {"spec": str(args.spec.relative_to(_meta.ROOT)) if args.spec.is_relative_to(_meta.ROOT) else str(args.spec),
           "simulated_s_per_run": float(spec.base.duration), "samples": spec.n_samples, "workers": args.workers,
           "tasks": res.executed, "wall_s": res.wall_s, "runs_per_hour": 3600.0 * res.executed / res.wall_s,
           "overhead_s": res.wall_s - run_wall / args.workers, "controllers": per,
           "_meta": _meta.run_meta(started)}
    print(f"{res.executed} runs of {spec.base.duration:g} s on {args.workers} workers in {res.wall_s:.1f} s: "
          f"{out['runs_per_hour']:.0f} runs per hour (not simulation: {out['overhead_s']:.1f} s)")
    for c, r in per.items():
        print(f"  {c:12s} run wall median {r['run_wall_s_median']:.2f} s, wall/sim {r['wall_per_sim_median']:.3f}, "
              f"failed {r['failed']}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
