"""References and disturbances from users' own data (``core/profiles/``: WaypointReference,
SumWrench, DrydenGust; files and schema: ``scenario.py``, ``schema.py``)."""
import json
import math
import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from dampc_drake import builtin_scenarios as bs, cli  # noqa: E402
from dampc_drake.closed_loop import mpc_settings_for  # noqa: E402
from dampc_drake.core import profiles as P  # noqa: E402
from dampc_drake.core.control.mpc import MpcController  # noqa: E402
from dampc_drake.core.model.lie import quat_conj, quat_log, quat_mul, state_integrate  # noqa: E402
from dampc_drake.core.model.params import hover_state  # noqa: E402
from dampc_drake.core.model.quadrotor import QuadrotorModel  # noqa: E402
from dampc_drake.core.solver.ocp import QuadrotorCostWeights, QuadrotorOcp  # noqa: E402
from dampc_drake.metrics import yaw_of  # noqa: E402
from dampc_drake.scenario import Scenario, load_scenario_file  # noqa: E402

EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "scenarios", "examples", "waypoints_wind_gusts.yaml")


def _waypoints(seed, n=6):
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.3, 2.0, n)) - 0.2
    return times, rng.normal(0.0, 1.0, (n, 3)), rng.uniform(-3.0, 3.0, n)


# ------------------------------------------------------------------ waypoint reference
@pytest.mark.parametrize("seed", [1, 2])
def test_spline_passes_through_waypoints_and_holds_outside(seed):
    times, pos, yaw = _waypoints(seed)
    ref = P.WaypointReference(times=tuple(times), positions=tuple(map(tuple, pos)), yaw=tuple(yaw))
    np.testing.assert_allclose(ref.values(times), pos, atol=1e-12)
    np.testing.assert_allclose(ref.yaws(times), yaw, atol=1e-12)
    before, after = times[0] - np.array([5.0, 0.1]), times[-1] + np.array([0.1, 100.0])
    np.testing.assert_array_equal(ref.values(before), np.tile(pos[0], (2, 1)))
    np.testing.assert_array_equal(ref.values(after), np.tile(pos[-1], (2, 1)))
    assert np.all(ref.velocities(np.concatenate([before, after])) == 0.0)
    np.testing.assert_array_equal(ref.yaws(after), [yaw[-1]] * 2)
    # clamped ends: the velocity reaches zero continuously at the first and last waypoint
    np.testing.assert_allclose(ref.velocities([times[0], times[-1]]), 0.0, atol=1e-12)


@pytest.mark.parametrize("seed", [1, 2])
def test_velocity_feedforward_is_the_derivative_of_the_position(seed):
    times, pos, _ = _waypoints(seed)
    ref = P.WaypointReference(times=tuple(times), positions=tuple(map(tuple, pos)))
    ts = np.linspace(times[0] + 1e-3, times[-1] - 1e-3, 400)
    h = 1e-6
    fd = (ref.values(ts + h) - ref.values(ts - h)) / (2 * h)
    np.testing.assert_allclose(ref.velocities(ts), fd, rtol=1e-6, atol=1e-6)
    assert np.max(np.abs(ref.velocities(ts))) > 0.1  # the check is not on a constant


def test_yaw_reference_attitudes():
    times, pos, yaw = _waypoints(3)
    ref = P.WaypointReference(times=tuple(times), positions=tuple(map(tuple, pos)), yaw=tuple(yaw))
    ts = np.linspace(times[0] - 1, times[-1] + 1, 300)
    q = ref.attitudes(ts)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert np.all(q[:, 1:3] == 0.0), "the reference attitude is hover turned about world z"
    wrapped = (ref.yaws(ts) + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(np.cos(yaw_of(q) - wrapped), 1.0, atol=1e-12)
    const = P.WaypointReference(times=(0.0, 1.0), positions=((0, 0, 1), (1, 0, 1)), yaw=0.7)
    np.testing.assert_allclose(const.yaws(ts), 0.7)
    assert not P.WaypointReference().has_yaw and const.has_yaw


def test_ocp_attitude_reference_cost_and_exact_gradient():
    rng = np.random.default_rng(5)
    N = 5
    X = np.zeros((N + 1, 13))
    X[:, :3] = rng.normal(size=(N + 1, 3))
    q = rng.normal(size=(N + 1, 4))
    q[:, 0] = np.abs(q[:, 0]) + 0.3
    X[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    X[:, 7:] = rng.normal(size=(N + 1, 6))
    U = rng.uniform(0.0, 20.0, (N, 4))
    qr = rng.normal(size=(N + 1, 4))
    qr /= np.linalg.norm(qr, axis=1, keepdims=True)
    w = QuadrotorCostWeights(Watt=(0.3, 0.7, 2.0))  # anisotropic: the Jr^-1 of the gradient matters
    ocp = QuadrotorOcp(x0=X[0], p_ref=np.zeros(3), N=N, weights=w, q_ref=qr)
    np.testing.assert_allclose(ocp.cost(X, U), ocp.total_cost(X, U), rtol=1e-12)
    assert abs(ocp.cost(X, U) - QuadrotorOcp(x0=X[0], p_ref=np.zeros(3), N=N, weights=w).cost(X, U)) > 1e-3
    d = ocp.derivatives(X, U)
    h = 1e-6
    for k in range(N):
        g = np.empty(12)
        for j in range(12):
            e = np.zeros(12)
            e[j] = h
            Xp, Xm = X.copy(), X.copy()
            Xp[k], Xm[k] = state_integrate(X[k], e), state_integrate(X[k], -e)
            g[j] = (ocp.cost(Xp, U) - ocp.cost(Xm, U)) / (2 * h)
        np.testing.assert_allclose(d.lx[k], g, rtol=1e-6, atol=1e-6, err_msg=f"knot {k}")
    # identity reference attitude: the paper's Log(q) term, to round-off
    ident = QuadrotorOcp(x0=X[0], p_ref=np.zeros(3), N=N, weights=w, q_ref=np.array([1.0, 0, 0, 0]))
    plain = QuadrotorOcp(x0=X[0], p_ref=np.zeros(3), N=N, weights=w)
    np.testing.assert_allclose(ident.cost(X, U), plain.cost(X, U), rtol=1e-12)


def _yaw_scenario(yaw):
    ref = P.WaypointReference(times=(0.0, 1.0), positions=((0.0, 0.0, 1.0), (0.0, 0.0, 1.0)), yaw=yaw)
    return Scenario(name="yaw", description="", duration=3.0, p0=(0.0, 0.0, 1.0), reference=ref,
                    disturbance=P.SinusoidalWrench(), controllers=("vanilla-mpc",), mpc_dt=0.01)


def _fly(sc, seconds):
    """The MPC on its own model (no Drake, no plant mismatch), one model step per MPC period."""
    params = sc.vehicle
    ctrl = MpcController(mpc_settings_for(sc, "vanilla-mpc", params), sc.reference, params)
    model = QuadrotorModel(params)
    x = hover_state(sc.p0)
    step = ctrl.initial_plan(x)
    warm = step.warm
    for i in range(int(round(seconds / sc.mpc_dt))):
        step = ctrl.step(x, i * sc.mpc_dt, warm, step.u)
        warm = step.warm
        x = model.step(x, step.u, sc.mpc_dt)
    return x


def test_yaw_reaches_the_reference_quaternion():
    sc = _yaw_scenario(0.8)
    x = _fly(sc, 3.0)
    q_ref = sc.reference.attitudes([3.0])[0]
    err = np.linalg.norm(quat_log(quat_mul(quat_conj(q_ref), x[3:7])))
    assert err < 0.05, f"attitude error {err:.3g} rad after 3 s (reference yaw 0.8 rad from hover at yaw 0)"
    assert np.linalg.norm(x[:3] - sc.p0) < 0.02, "the yaw turn keeps the position"


# ------------------------------------------------------------------ disturbances
def test_sum_is_the_sum_of_its_parts():
    parts = (P.SinusoidalWrench(offset=(1.0, 0, 0, 0, 0, 0), amplitude=(0.2, 0.3, 0, 0.01, 0, 0), omega=(1, 2, 0, 3, 0, 0)),
             P.PiecewiseConstantWrench(),
             P.DrydenGust(mean_wind=(2.0, 0.0, 0.0), seed=3))
    total = P.SumWrench(sum=parts)
    ts = np.linspace(0.0, 20.0, 777)
    np.testing.assert_allclose(total.values(ts), sum(p.values(ts) for p in parts), rtol=0, atol=1e-12)
    np.testing.assert_allclose(total.value(4.5), sum(p.value(4.5) for p in parts), atol=1e-12)
    with pytest.raises(ValueError):
        P.SumWrench(sum=(total,))


def test_dryden_is_reproducible_by_seed():
    a, b = P.DrydenGust(seed=11), P.DrydenGust(seed=11)
    ts = np.linspace(0.0, 30.0, 3001)
    np.testing.assert_array_equal(a.values(ts), b.values(ts))
    np.testing.assert_array_equal(a.values(ts[::-1])[::-1], a.values(ts))  # a function of t alone
    assert np.max(np.abs(P.DrydenGust(seed=12).values(ts) - a.values(ts))) > 0.05


def test_dryden_statistics_match_the_model():
    """Over the whole 600 s grid with tau = L / V = 0.1 s: the sample standard deviation of each gust
    axis is within 4 standard errors of the intensity. Standard error of s / sigma for a stationary
    Gaussian process over T: sqrt(I / (2 T)), I the integral of rho(s)^2 over the real line: tau for
    u (first order), 0.625 tau for v, w (the Dryden second-order form), so sqrt(tau / (2 T)) bounds
    all three. The lag-tau autocorrelation of u is exp(-1) (first-order filter; a generous 8
    standard errors)."""
    sigma, L, V = (1.2, 0.8, 0.5), (1.0, 1.0, 1.0), 10.0
    g = P.DrydenGust(mean_wind=(0.0, 3.0, 0.0), intensity=sigma, length_scale=L, airspeed=V,
                     drag=(0.5, 0.5, 0.5), seed=2)
    T, tau = P.GUST_HORIZON_S, L[0] / V
    ts = np.arange(0.0, T, P.GUST_DT)
    gust = g.gust(ts)
    se = math.sqrt(tau / (2 * T))
    np.testing.assert_allclose(gust.std(axis=0) / np.array(sigma), 1.0, atol=4 * se)
    lag = int(round(tau / P.GUST_DT))
    u = gust[:, 0] - gust[:, 0].mean()
    rho = float(np.mean(u[:-lag] * u[lag:]) / np.mean(u * u))
    assert abs(rho - math.exp(-1.0)) < 8 * se, rho
    # the u axis lies along the mean wind (world y): a u-only gust has no force along world x
    f = P.DrydenGust(mean_wind=(0.0, 3.0, 0.0), intensity=(sigma[0], 0.0, 0.0), length_scale=L, airspeed=V,
                     drag=(0.5, 0.5, 0.5), seed=2).values(ts[:20000])[:, :3]
    assert np.max(np.abs(f[:, [0, 2]])) < 1e-12
    np.testing.assert_allclose(f[:, 1], 0.5 * (3.0 + gust[:20000, 0]), atol=1e-12)


# ------------------------------------------------------------------ files, schema, CLI
def test_example_file_round_trip_keeps_the_waypoints():
    sc = load_scenario_file(EXAMPLE)
    assert isinstance(sc.reference, P.WaypointReference) and sc.reference.has_yaw
    assert isinstance(sc.disturbance, P.SumWrench)
    assert {type(p).__name__ for p in sc.disturbance.sum} == {"SinusoidalWrench", "DrydenGust"}
    doc = sc.to_dict()
    assert "file" not in doc["reference"] and len(doc["reference"]["times"]) == 5
    assert Scenario.from_dict(json.loads(json.dumps(doc))) == sc


def _run_doc(tmp_path, doc, capsys, csv=None):
    if csv is not None:
        (tmp_path / "wp.csv").write_text(csv)
    import yaml

    path = tmp_path / "doc.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    rc = cli.main(["run", str(path), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    return rc, err, out


WP = {"type": "WaypointReference", "times": [0.0, 1.0, 2.0], "positions": [[0, 0, 1], [1, 0, 1], [1, 1, 1]]}
DRY = {"type": "DrydenGust", "mean_wind": [2.0, 0.0, 0.0], "intensity": [1.0, 1.0, 0.5],
       "length_scale": [20.0, 20.0, 5.0], "airspeed": 2.0, "drag": [0.3, 0.3, 0.3], "seed": 1}
BAD = [
    ({"reference": {**WP, "times": [0.0, 2.0, 1.0]}}, None, "scenario.reference", "strictly increasing"),
    ({"reference": {**WP, "times": [0.0], "positions": [[0, 0, 1]]}}, None, "scenario.reference.times", "at least 2"),
    ({"reference": {**WP, "positions": [[0, 0, 1], [1, 0, float("nan")], [1, 1, 1]]}}, None, "scenario.reference.positions[1][2]", ""),
    ({"reference": {**WP, "yaw": [0.0, 1.0]}}, None, "scenario.reference", "yaw"),
    ({"reference": {**WP, "yaw": 10 ** 400}}, None, "scenario.reference", "yaw"),
    ({"reference": {"type": "WaypointReference", "file": "missing.csv"}}, None, "scenario.reference.file", "missing.csv"),
    ({"reference": {"type": "WaypointReference", "file": "wp.csv"}}, "t,x,y,z\n0,0,0,1\n1,0,0\n", "scenario.reference.file", "line 3"),
    ({"reference": {"type": "WaypointReference", "file": "wp.csv"}}, "t,x,y,z\n0,0,0,1\n1,nan,0,1\n", "scenario.reference.file", "finite"),
    ({"reference": {"type": "WaypointReference", "file": "wp.csv"}}, "t,x,y,z\n1,0,0,1\n0,1,0,1\n", "scenario.reference", "strictly increasing"),
    ({"reference": {"type": "WaypointReference", "file": "wp.csv"}}, "t,x,y,z\n0,0,0,1\n", "scenario.reference.file", "at least 2"),
    ({"reference": {"type": "WaypointReference", "file": "wp.csv"}}, "t,x,q,z\n0,0,0,1\n1,0,0,1\n", "scenario.reference.file", "header"),
    ({"disturbance": {"sum": []}}, None, "scenario.disturbance.sum", "at least 1"),
    ({"disturbance": {"sum": [{"type": "SumWrench", "sum": [DRY]}]}}, None, "scenario.disturbance.sum[0]", "type"),
    ({"disturbance": {"sum": [{**DRY, "intensity": [1.0, -1.0, 0.5]}]}}, None, "scenario.disturbance.sum[0].intensity[1]", ""),
    ({"disturbance": {**DRY, "seed": 1.5}}, None, "scenario.disturbance.seed", ""),
    ({"disturbance": {**DRY, "airspeed": 0.0}}, None, "scenario.disturbance.airspeed", ""),
]


@pytest.mark.parametrize("change,csv,field,words", BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_bad_user_profiles_exit_2_naming_the_field(tmp_path, capsys, change, csv, field, words):
    doc = {**bs.SCENARIO1.fast().to_dict(), **change}
    rc, err, out = _run_doc(tmp_path, doc, capsys, csv)
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("dampc: error: doc.yaml: "), repr(err)
    assert f" {field}:" in err and words in err, err
    assert not out.exists() or list(out.iterdir()) == []


def test_valid_user_profiles_from_csv_and_inline(tmp_path):
    (tmp_path / "wp.csv").write_text("# comment\n0,0,0,1\n2,1,0,1\n\n4,1,1,1\n")
    sc = Scenario.from_dict({**bs.SCENARIO1.fast().to_dict(), "reference": {"type": "WaypointReference",
                             "file": "wp.csv", "yaw": 0.5}, "disturbance": {"sum": [DRY]}}, base_dir=tmp_path)
    assert sc.reference.times == (0.0, 2.0, 4.0) and sc.reference.yaw == 0.5
    inline = Scenario.from_dict({**sc.to_dict(), "reference": {**WP, "times": [0.0, 2.0, 4.0], "yaw": 0.5}})
    assert inline.reference == sc.reference


def test_campaign_spec_reads_waypoints_beside_it(tmp_path, monkeypatch):
    import yaml

    from dampc_drake.campaign.spec import load_spec

    (tmp_path / "wp.csv").write_text("t,x,y,z,yaw\n0,0,0,1,0\n2,1,0,1,0.5\n")
    scen = {**bs.SCENARIO1.fast().to_dict(), "reference": {"type": "WaypointReference", "file": "wp.csv"}}
    (tmp_path / "spec.yaml").write_text(yaml.safe_dump({"scenario": scen, "n_samples": 2, "seed": 1}))
    monkeypatch.chdir(os.path.dirname(__file__))  # not the spec's folder
    spec = load_spec(tmp_path / "spec.yaml")
    assert spec.base.reference.yaw == (0.0, 0.5)



def test_campaign_samples_fly_their_own_dryden_gusts(tmp_path):
    """A campaign over a base with Dryden turbulence (here a sum of constant wind and Dryden) draws
    a gust seed per sample: two samples fly different gusts, one sample drawn twice the same."""
    from dampc_drake.campaign.sampling import sample_params, sample_scenario
    from dampc_drake.campaign.spec import CampaignSpec

    scen = {**bs.SCENARIO1.fast().to_dict(),
            "disturbance": {"sum": [{"type": "PiecewiseConstantWrench", "times": [0.0],
                                     "wrenches": [[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]}, DRY]}}
    spec = CampaignSpec.from_dict({"scenario": scen, "n_samples": 2, "seed": 4})
    a, b, a2 = sample_scenario(spec, 0), sample_scenario(spec, 1), sample_scenario(spec, 0)
    seeds = [next(p.seed for p in s.disturbance.sum if isinstance(p, P.DrydenGust)) for s in (a, b, a2)]
    assert seeds[0] != seeds[1] and seeds[0] == seeds[2], seeds
    assert sample_params(spec, 0)["gust_seed"] + 1 == seeds[0]  # the Dryden term is the sum's second
    ts = np.linspace(0.0, 1.0, 50)
    assert np.max(np.abs(a.disturbance.values(ts) - b.disturbance.values(ts))) > 1e-3
    np.testing.assert_array_equal(a.disturbance.values(ts), a2.disturbance.values(ts))

# ------------------------------------------------------------------ adversarial inputs (regressions)
GAPS = [
    ({"reference": {**WP, "times": [0.0, 1e-300, 2.0]}}, None, "scenario.reference", "at least 0.001 s apart"),
    ({"reference": {"type": "WaypointReference", "file": "wp.csv"}}, "0,0,0,1\n0.0005,1,0,1\n", "scenario.reference",
     "got 0.0005 s between times[0]"),
]


@pytest.mark.parametrize("change,csv,field,words", GAPS, ids=["inline_1e-300", "csv_half_ms"])
def test_waypoints_closer_than_a_knot_exit_2(tmp_path, capsys, change, csv, field, words):
    """Times 1e-300 s apart made the spline's slopes overflow (RuntimeWarnings on stderr, exit 0);
    0.5 ms apart gave a 1.9 km overshoot between two waypoints 1 m apart."""
    doc = {**bs.SCENARIO1.fast().to_dict(), **change}
    rc, err, out = _run_doc(tmp_path, doc, capsys, csv)
    assert rc == 2 and err.count("\n") == 1 and f" {field}:" in err and words in err, err
    assert not out.exists() or list(out.iterdir()) == []


def test_waypoints_on_a_one_millisecond_grid_are_accepted():
    """Decimal times on the 1 ms limit pass although some differences round below 1e-3 (0.006 - 0.005)."""
    times = [i / 1000 for i in range(60)]
    assert min(b - a for a, b in zip(times, times[1:])) < 1e-3
    sc = Scenario.from_dict({**bs.SCENARIO1.fast().to_dict(), "reference": {
        "type": "WaypointReference", "times": times, "positions": [[0.01 * i, 0.0, 1.0] for i in range(60)]}})
    assert sc.reference.times == tuple(times)


def _special_file(kind, tmp_path):
    if kind == "directory":
        (tmp_path / "wp").mkdir()
        return "wp"
    if kind == "fifo":
        os.mkfifo(tmp_path / "wp")
        return "wp"
    return "/dev/zero"


@pytest.mark.parametrize("kind", ["directory", "fifo", "device"])
def test_waypoint_file_that_is_not_a_regular_file_exit_2(tmp_path, capsys, kind):
    """A FIFO blocked the reader for ever (a hang), a directory was exit 1 with a traceback's
    message; each is now bad input. A writer thread opens the FIFO after 10 s, so that a reader
    that blocks fails this test instead of hanging it."""
    import threading

    name = _special_file(kind, tmp_path)
    if kind == "fifo":
        def unblock():
            import time

            time.sleep(10.0)
            try:
                os.close(os.open(tmp_path / name, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:  # no reader: nothing to unblock
                pass
        threading.Thread(target=unblock, daemon=True).start()
    doc = {**bs.SCENARIO1.fast().to_dict(), "reference": {"type": "WaypointReference", "file": name}}
    rc, err, out = _run_doc(tmp_path, doc, capsys)
    assert rc == 2 and err.count("\n") == 1, err
    assert " scenario.reference.file: cannot read waypoint file " in err and "not a regular file" in err, err
    assert not out.exists() or list(out.iterdir()) == []


def test_a_sum_of_many_dryden_terms_computes_each_grid_once(monkeypatch):
    """With more distinct Dryden terms than the module cache holds (16), every evaluation of the sum
    recomputed the grids (about 1 s per evaluation for 20 terms: a run of hours). Each profile now
    keeps its grid; a pickled copy (a worker process) recomputes it and gives the same values."""
    import pickle

    from dampc_drake import schema

    calls = []
    from dampc_drake.core.profiles import dryden

    real = dryden._exact_discretization
    monkeypatch.setattr(dryden, "_exact_discretization", lambda *a: calls.append(1) or real(*a))
    monkeypatch.setattr(dryden, "_GUST_CACHE", {})
    terms = tuple(P.DrydenGust(seed=100 + i) for i in range(schema.MAX_SUM_TERMS))
    total = P.SumWrench(sum=terms)
    first = total.values(np.array([0.0, 1.0]))
    for t in (2.0, 3.0, 4.0):
        total.value(t)
    assert len(calls) == 3 * len(terms), len(calls)
    again = pickle.loads(pickle.dumps(total))
    assert len(pickle.dumps(total)) < 100_000, "the grids are not pickled"
    np.testing.assert_array_equal(again.values(np.array([0.0, 1.0])), first)
    assert again == total
