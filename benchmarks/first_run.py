"""First run on a fresh install: ``dampc run scenario1 --fast`` with an empty numba cache.

Issue 15 item 4 asks for <= 20 s in total. The kernels are compiled by numba at first use and
cached on disk (``cache=True``); a fresh install has no cache. This script runs the command in a
subprocess three times, each with its own ``NUMBA_CACHE_DIR``:

* ``cold``: an empty cache directory (what a fresh install sees);
* ``warm``: the cache the cold run left behind (every later run).

It records the wall time and the CPU time of the process tree (user + system of the children, so
the controller worker processes are included) of each, and the command's exit code.

Usage: python benchmarks/first_run.py [--scenario scenario1] [--repeats 1] [--json PATH]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _meta  # noqa: E402


def _run(cmd, env) -> dict:
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "returncode": proc.returncode,
            "stderr_tail": proc.stderr.strip().splitlines()[-3:]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="scenario1")
    ap.add_argument("--repeats", type=int, default=1, help="cold + warm pairs (default 1)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    started = _meta.start()
    rows = []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix="dampc-first-run-") as tmp:
            env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba")}
            cmd = [sys.executable, "-m", "dampc_drake.cli", "run", args.scenario, "--fast", "--quiet",
                   "--out", str(Path(tmp) / "out")]
            cold = _run(cmd, env)
            cmd[-1] = str(Path(tmp) / "out2")
            warm = _run(cmd, env)
        rows.append({"cold": cold, "warm": warm})
        print(f"{args.scenario} --fast: empty cache {cold['wall_s']:.1f} s wall ({cold['cpu_s']:.1f} s CPU, "
              f"exit {cold['returncode']}); warm cache {warm['wall_s']:.1f} s wall ({warm['cpu_s']:.1f} s CPU, "
              f"exit {warm['returncode']})")
    out = {"command": f"dampc run {args.scenario} --fast", "runs": rows,
           "cold_wall_s_median": sorted(r["cold"]["wall_s"] for r in rows)[len(rows) // 2],
           "warm_wall_s_median": sorted(r["warm"]["wall_s"] for r in rows)[len(rows) // 2],
           "_meta": _meta.run_meta(started)}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0 if all(r["cold"]["returncode"] == 0 and r["warm"]["returncode"] == 0 for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
