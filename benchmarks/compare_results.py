#!/usr/bin/env python
"""Compare the ``metrics.json`` files of two ``dampc run`` output trees, field by field.

Every numeric field of ``<A>/<scenario>/metrics.json`` is compared with the same field of
``<B>/<scenario>/metrics.json``; wall-time fields (real-time factor, solve times) are left out,
since they measure the host, not the result. Prints the number of fields compared and differing,
then the differing ones, largest relative difference first (``--top K``, default 25), and with
``--json PATH`` writes them. Used for ``docs/results/host_check/`` (README.md, "Across CPUs").

Usage: python benchmarks/compare_results.py A B [--top K] [--json PATH]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

#: substrings of field paths that are timings of the host, not results
TIMING = ("realtime_factor", "wall", "solve_time", "time_s")


def flat(d, prefix=""):
    """(path, value) of every leaf of a JSON value."""
    if isinstance(d, dict):
        for k, v in d.items():
            yield from flat(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from flat(v, f"{prefix}[{i}]")
    else:
        yield prefix, d


def _load(path: Path):
    """The JSON of ``path``; a file that is not JSON is a ValueError naming it."""
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON ({e})") from None


def compare(a_root: Path, b_root: Path) -> tuple[int, list]:
    """(number of numeric fields compared, [(relative difference, scenario, field, a, b)] of those
    that differ, largest first). A scenario missing from B is an error."""
    compared, diffs = 0, []
    files = sorted(a_root.glob("*/metrics.json"))
    if not files:
        raise FileNotFoundError(f"no <scenario>/metrics.json under {a_root}")
    for f in files:
        g = b_root / f.parent.name / "metrics.json"
        if not g.is_file():
            raise FileNotFoundError(f"{g} is missing")
        A, B = (dict(flat(_load(h))) for h in (f, g))
        for k, v in A.items():
            w = B.get(k)
            if any(t in k for t in TIMING) or isinstance(v, bool) or not isinstance(v, (int, float)) \
                    or isinstance(w, bool) or not isinstance(w, (int, float)):
                continue
            compared += 1
            if v == w or (isinstance(v, float) and isinstance(w, float) and math.isnan(v) and math.isnan(w)):
                continue
            rel = abs(v - w) / max(abs(v), abs(w), 1e-300)
            diffs.append((rel, f.parent.name, k, v, w))
    diffs.sort(key=lambda r: -r[0] if math.isfinite(r[0]) else -math.inf)
    return compared, diffs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    try:
        n, diffs = compare(args.a, args.b)
    except (FileNotFoundError, ValueError) as e:
        print(f"compare_results.py: {e}", file=sys.stderr)
        return 2
    print(f"{n} numeric fields compared, {len(diffs)} differ")
    for rel, sc, k, v, w in diffs[:args.top]:
        print(f"  {rel:.2e}  {sc}  {k}  {v!r}  {w!r}")
    if args.json:
        args.json.write_text(json.dumps({"compared": n, "differ": [
            {"relative": r, "scenario": sc, "field": k, "a": v, "b": w} for r, sc, k, v, w in diffs]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
