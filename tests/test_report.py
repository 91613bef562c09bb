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
