"""The README's result tables are generated from committed result files (dampc_drake/report.py)."""
import copy
import json
from pathlib import Path

from dampc_drake import report

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_tables_match_the_committed_results():
    text = README.read_text()
    made = report.blocks()
    for name in made:
        assert f"<!-- generated: {name} -->" in text, f"README has no generated block {name!r}"
    assert report.render(text, made) == text, \
        "README tables differ from docs/results (run: python -m dampc_drake.report README.md)"


def test_claims_follow_the_numbers():
    """The verdict of a claim is computed, not typed: flipping a collision flips C6."""
    results = {k: report.load(folder) for k, folder, *_ in report.SETTINGS}
    base = next((r for r in results.values() if "scenario3" in r), None)
    assert base is not None, "no committed scenario-3 results"
    r = copy.deepcopy(base)
    c6 = dict((cid, fn) for cid, _, fn in report.CLAIMS)["C6"]
    r["scenario3"]["controllers"]["vanilla-mpc"]["collided"] = True
    r["scenario3"]["controllers"]["da-mpc"]["collided"] = False
    assert c6(r)[1] is True
    r["scenario3"]["controllers"]["da-mpc"]["collided"] = True
    assert c6(r)[1] is False
    assert json.loads(json.dumps(report.claims_table(results)))  # plain text, no objects


def test_benchmark_table_follows_the_json(tmp_path):
    """The benchmark block is made from benchmarks/results/*.json: a changed figure and a recorded
    load average show up in it."""
    src = report.BENCH
    for name in ("solver", "closed_loop", "ndob"):
        assert (src / f"{name}.json").is_file(), f"no committed benchmarks/results/{name}.json"
        (tmp_path / f"{name}.json").write_text((src / f"{name}.json").read_text())
    sol = json.loads((tmp_path / "solver.json").read_text())
    sol["B4"]["ours"]["time_ms"]["median"] = 123.456
    sol["_meta"] = {"commit": "0123456789abcdef", "machine": {"cpu_count": 2}, "loadavg_start": [3.25, 2.0, 1.0],
                    "loadavg_end": [4.5, 2.0, 1.0], "date_utc": "2026-01-01T00:00:00Z"}
    (tmp_path / "solver.json").write_text(json.dumps(sol))
    table = report.benchmarks_table(tmp_path)
    assert "| B4 | 123.46 /" in table
    assert "commit `0123456789ab`" in table and "3.2/2.0/1.0 at the start" in table and "4.5/2.0/1.0 at the end" in table
    assert table != report.benchmarks_table(src)
