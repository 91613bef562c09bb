"""What every benchmark JSON records about the run that produced it (``run_meta``): the commit,
the machine, the load average at the start and at the end of the run, and the versions.

The figures in ``benchmarks/results/`` are wall times, so they mean little without the load of
the machine they were taken on: a 2-core machine at a load average of 4 gives each process about
half a core. ``dampc_drake/report.py`` prints the load next to every table it makes from these
files.
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def commit() -> str:
    """``git describe``-like: the HEAD commit, with ``-dirty`` when the tree has changes."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def loadavg() -> list:
    """The 1, 5 and 15 minute load averages (empty where the platform has none)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (OSError, AttributeError):
        return []


def versions() -> dict:
    """Versions of Python and of the numerical packages that are installed."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for dist in ("numpy", "numba", "drake", "mujoco", "scipy", "casadi", "crocoddyl", "pin", "mim-solvers"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            pass
    return out


def machine() -> dict:
    return {"platform": platform.platform(), "machine": platform.machine(), "processor": platform.processor(),
            "cpu_count": os.cpu_count(), "threads": {k: os.environ.get(k) for k in (
                "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")}}


def run_meta(started: dict | None = None, **extra) -> dict:
    """The ``_meta`` record of a run. Call ``start()`` when the run begins and pass its result as
    ``started`` so that the load at both ends is recorded."""
    out = {"commit": commit(), "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "machine": machine(), "versions": versions(), "argv": sys.argv[1:]}
    if started:
        out["loadavg_start"] = started["loadavg"]
    out["loadavg_end"] = loadavg()
    out.update(extra)
    return out


def start() -> dict:
    """What ``run_meta`` needs from the beginning of the run (its load average)."""
    return {"loadavg": loadavg(), "t": time.time()}
