"""Fuzzing the input boundary (hypothesis): scenario and campaign documents, valid and broken.

Each generated document is written as YAML or JSON and given to the ``dampc`` CLI in-process.
The properties: exit 0 (valid) or 2 (input error); on 2 exactly one stderr line under 300
characters and nothing under ``--out``; a valid document never describes a run beyond the
schema's bound on plant steps (``schema.MAX_PLANT_STEPS``), and validation itself finishes
within the hypothesis deadline. The simulation is replaced by a recorder (valid documents are
only validated); the adversarial files of ``tests/data/adversarial`` are in test_failures.py.

The default profile runs a few hundred documents; ``-m slow`` runs the long profile.
"""
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

os.environ.setdefault("MPLBACKEND", "Agg")

from dampc_drake import builtin_scenarios as bs, campaign, cli, runner, schema  # noqa: E402

FAST = dict(deadline=5000, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
            derandomize=True)
COUNTS = {"scenario": 0, "campaign": 0, "bytes": 0, "accepted": 0, "rejected": 0}

from dampc_drake.scenario import load_scenario_file  # noqa: E402

# the last base carries the users' profiles (waypoints with yaw, a sum with Dryden gusts), inline
_USER = load_scenario_file(Path(__file__).parent.parent / "scenarios" / "examples" / "waypoints_wind_gusts.yaml")
BASES = [bs.SCENARIO1.fast().to_dict(), bs.SCENARIO2.fast().to_dict(), bs.SCENARIO4.fast().to_dict(),
         _USER.fast().to_dict()]
SPEC = {"base": "scenario2", "n_samples": 3, "seed": 1, "fast": True, "duration": 0.2,
        "controllers": ["vanilla-mpc", "da-mpc"], "disturbance": {"offset_scale": [0.5, 1.5]},
        "mismatch": {"mass_rel": 0.1, "thrust_gain": [0.9, 1.0]}}

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(min_value=10**300, max_value=10**420),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(min_value=-1e3, max_value=1e3),
    st.text(max_size=40), st.text(min_size=250, max_size=400), st.sampled_from(
        ["true", "false", "1e9", "da-mpc", "sphere", "CircleReference", "mujoco", "nan", "-inf"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=8),
                                                      st.dictionaries(st.text(max_size=10), inner, max_size=4)),
                      max_leaves=20)


def _paths(doc, prefix=()):
    """Every (path) into a nested document of dicts / lists."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated(draw, bases):
    doc = json.loads(json.dumps(draw(st.sampled_from(bases))))
    for _ in range(draw(st.integers(0, 3))):
        paths = [p for p in _paths(doc) if p]
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        action = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if action == "replace":
            parent[path[-1]] = draw(values)
        elif action == "delete" and isinstance(parent, dict):
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=12))] = draw(values)
    return doc


def _write(doc, tmp: Path, as_json: bool) -> Path:
    path = tmp / ("doc.json" if as_json else "doc.yaml")
    try:
        text = json.dumps(doc) if as_json else yaml.safe_dump(doc)
    except (ValueError, TypeError, OverflowError):
        text = yaml.safe_dump(doc)
        path = tmp / "doc.yaml"
    path.write_text(text)
    return path


def _check(argv, tmp: Path, capsys, recorded):
    out = tmp / "out"
    rc = cli.main(argv + ["--out", str(out)])
    err = capsys.readouterr().err
    assert rc in (0, 2), (rc, err)
    if rc == 2:
        COUNTS["rejected"] += 1
        assert err.count("\n") == 1 and len(err) < 300 and err.startswith("dampc: error: "), repr(err)
        assert not out.exists() or list(out.iterdir()) == [], "nothing written on an input error"
    else:
        COUNTS["accepted"] += 1
        for s in recorded:
            assert s.duration / s.plant_dt <= schema.MAX_PLANT_STEPS
            assert math.isfinite(s.duration) and s.horizon_steps <= schema.MAX_HORIZON_STEPS
    recorded.clear()


@pytest.fixture()
def recorder(monkeypatch):
    recorded = []

    def fake_run(scenario, controllers=None, out_dir="results", **kw):
        recorded.append(scenario)
        return runner.RunResult(scenario=scenario, out_dir=Path(out_dir) / scenario.name, metrics={}, files=(),
                                failures={})

    def fake_campaign(spec, out, **kw):
        recorded.append(spec.base)
        return campaign.CampaignResult(out_dir=Path(out), table=Path(out) / "campaign.csv", rows=[], executed=0,
                                       skipped=0, summary={}, files=(), wall_s=0.0)

    monkeypatch.setattr(runner, "run_scenario", fake_run)
    monkeypatch.setattr(campaign, "run_campaign", fake_campaign)
    return recorded


def _scenario_case(doc, as_json, capsys, recorded):
    COUNTS["scenario"] += 1
    tmp = Path(tempfile.mkdtemp(prefix="fuzz-"))
    try:
        _check(["run", str(_write(doc, tmp, as_json)), "--quiet"], tmp, capsys, recorded)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _campaign_case(doc, as_json, capsys, recorded):
    COUNTS["campaign"] += 1
    tmp = Path(tempfile.mkdtemp(prefix="fuzz-"))
    try:
        _check(["campaign", str(_write(doc, tmp, as_json)), "--serial", "--quiet"], tmp, capsys, recorded)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _bytes_case(data, capsys, recorded):
    COUNTS["bytes"] += 1
    tmp = Path(tempfile.mkdtemp(prefix="fuzz-"))
    try:
        (tmp / "doc.yaml").write_bytes(data)
        _check(["run", str(tmp / "doc.yaml"), "--quiet"], tmp, capsys, recorded)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


raw_docs = st.one_of(st.binary(max_size=300), st.text(max_size=300).map(str.encode),
                     st.sampled_from([b"a: &x 1\nb: *x\n", b"!!python/name:os.system\n", b"{a: 1, a: 2}\n",
                                      b"[" * 100, b"name: !custom x\n", b"\xff\xfe\x00"]))


@settings(max_examples=150, **FAST)
@given(doc=mutated(BASES), as_json=st.booleans())
def test_fuzz_scenario_documents(doc, as_json, capsys, recorder):
    _scenario_case(doc, as_json, capsys, recorder)


@settings(max_examples=100, **FAST)
@given(doc=mutated([SPEC, {**SPEC, "base": None, "scenario": BASES[0]}]), as_json=st.booleans())
def test_fuzz_campaign_documents(doc, as_json, capsys, recorder):
    if doc.get("base") is None:
        doc.pop("base", None)
    _campaign_case(doc, as_json, capsys, recorder)


@settings(max_examples=100, **FAST)
@given(data=raw_docs)
def test_fuzz_raw_bytes(data, capsys, recorder):
    _bytes_case(data, capsys, recorder)


cells = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-10**6, 10**6).map(str),
                  st.sampled_from(["", "t", "x", "yaw", "nan", "1e400", "-0", "1_0", " 1 ", "0x1p0", "\x00", "\u00e9"]),
                  st.text(max_size=6))
csv_lines = st.one_of(st.lists(cells, min_size=0, max_size=7).map(",".join),
                      st.sampled_from(["t,x,y,z", "t,x,y,z,yaw", "# comment", "", "0,0,0,1", "1,1,0,1,0.5"]))


@st.composite
def csv_texts(draw):
    """Valid waypoint rows (with or without a yaw column), then up to 3 lines replaced or inserted."""
    n, yaw = draw(st.integers(2, 8)), draw(st.booleans())
    xs = draw(st.lists(st.floats(-5, 5), min_size=n, max_size=n))
    lines = [f"{0.5 * i!r},{x!r},0.0,1.0" + (f",{0.3 * i!r}" if yaw else "") for i, x in enumerate(xs)]
    for _ in range(draw(st.integers(0, 3))):
        k = draw(st.integers(0, len(lines)))
        if draw(st.booleans()) and k < len(lines):
            lines[k] = draw(csv_lines)
        else:
            lines.insert(k, draw(csv_lines))
    return "\n".join(lines)


@settings(max_examples=100, **FAST)
@given(text=csv_texts(), header=st.booleans())
def test_fuzz_waypoint_csv(text, header, capsys, recorder):
    _csv_case(text, header, capsys, recorder)


@pytest.mark.slow
@settings(max_examples=2000, **dict(FAST, derandomize=False, deadline=10000))
@given(text=csv_texts(), header=st.booleans())
def test_fuzz_waypoint_csv_long(text, header, capsys, recorder):
    _csv_case(text, header, capsys, recorder)


def _csv_case(text, header, capsys, recorder):
    """A waypoint CSV of random lines (``scenario.read_waypoint_csv``): exit 0 or 2, one line, nothing
    written on 2; an accepted file gives a reference of finite, strictly increasing times."""
    COUNTS["csv"] = COUNTS.get("csv", 0) + 1
    tmp = Path(tempfile.mkdtemp(prefix="fuzz-"))
    try:
        head = ("t,x,y,z,yaw\n" if text.count(",", 0, text.find("\n")) == 4 else "t,x,y,z\n") if header else ""
        (tmp / "wp.csv").write_text(head + text, encoding="utf-8", errors="surrogatepass")
        doc = {**BASES[0], "reference": {"type": "WaypointReference", "file": "wp.csv"}}
        (tmp / "doc.yaml").write_text(yaml.safe_dump(doc))
        ok = COUNTS["accepted"]
        _check(["run", str(tmp / "doc.yaml"), "--quiet"], tmp, capsys, recorder)
        if COUNTS["accepted"] > ok:
            t = load_scenario_file(tmp / "doc.yaml").reference.times
            assert all(math.isfinite(v) for v in t) and min(b - a for a, b in zip(t, t[1:])) > 0.9e-3, t
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


SLOW = dict(FAST, derandomize=False, deadline=10000)


@pytest.mark.slow
@settings(max_examples=3000, **SLOW)
@given(doc=mutated(BASES), as_json=st.booleans())
def test_fuzz_scenario_documents_long(doc, as_json, capsys, recorder):
    _scenario_case(doc, as_json, capsys, recorder)


@pytest.mark.slow
@settings(max_examples=2000, **SLOW)
@given(doc=mutated([SPEC, {**SPEC, "base": None, "scenario": BASES[0]}]), as_json=st.booleans())
def test_fuzz_campaign_documents_long(doc, as_json, capsys, recorder):
    if doc.get("base") is None:
        doc.pop("base", None)
    _campaign_case(doc, as_json, capsys, recorder)


@pytest.mark.slow
@settings(max_examples=2000, **SLOW)
@given(data=raw_docs)
def test_fuzz_raw_bytes_long(data, capsys, recorder):
    _bytes_case(data, capsys, recorder)


def test_fuzz_accepts_and_rejects_both(capsys, recorder):
    """The generator reaches both outcomes (a fuzz that only ever rejects tests little)."""
    acc, rej = COUNTS["accepted"], COUNTS["rejected"]
    for base in BASES:
        _scenario_case(base, False, capsys, recorder)
    _scenario_case({**BASES[0], "duration": "1"}, True, capsys, recorder)
    assert COUNTS["accepted"] - acc == len(BASES) and COUNTS["rejected"] - rej == 1, COUNTS


def teardown_module(module):
    print(f"\nfuzz cases: {COUNTS}")
