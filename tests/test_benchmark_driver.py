"""The solver benchmark's pieces: problems defined once (``benchmarks/problems.py``), peers behind
one protocol (``benchmarks/peers/``), and the driver (``benchmarks/solver.py``) writing the fields
that ``dampc_drake/report.py`` reads from ``benchmarks/results/solver.json``. Nothing is timed."""
import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import problems
from benchmarks.peers import PEERS, Peer
from benchmarks.peers.base import PeerBase

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def driver():
    from benchmarks import solver

    return solver


def test_driver_uses_the_one_definition_of_the_problems(driver):
    assert driver.INSTANCES is problems.INSTANCES
    assert [i.name for i in problems.INSTANCES] == list(problems.PROBLEMS)
    with pytest.raises(KeyError, match="B9"):
        problems.problem("B9")


def test_b3_start_state_is_a_30_degree_roll_and_a_spin():
    x = problems.problem("B3").x0
    q = x[3:7]
    assert np.isclose(np.linalg.norm(q), 1.0, atol=1e-15)
    roll = 2.0 * np.arctan2(q[1], q[0])
    assert np.isclose(np.rad2deg(roll), 30.0, atol=1e-12) and q[2] == q[3] == 0.0, q
    np.testing.assert_array_equal(x[10:13], [1.0, -1.0, 0.5])


def test_ocp_overrides_make_variants_without_touching_the_problem():
    b1 = problems.problem("B1")
    v = b1.ocp(obstacles=(problems.SPHERE,), recover=False)
    assert v.obstacles == (problems.SPHERE,) and not v.recover
    assert b1.ocp().obstacles == () and b1.obstacles == ()


def test_every_peer_implements_the_protocol():
    assert set(PEERS) == {"ours", "ipopt", "crocoddyl", "csqp"}
    for name, cls in PEERS.items():
        assert cls.name == name
        for attr in ("available", "check", "skip_reason", "handles", "setup", "solve_cold", "start_mpc",
                     "solve_warm"):
            assert callable(getattr(cls, attr, None)), f"{name} has no {attr}"
        assert isinstance(cls.available(), bool)
    assert isinstance(PEERS["ours"](), Peer)


def test_unavailable_peer_names_its_missing_module():
    class Fake(PeerBase):
        name = "fake"
        requires = ("numpy", "no_such_module_dampc")

    assert not Fake.available() and Fake.missing() == ["no_such_module_dampc"]


def _keys(d):
    return {k for k, v in d.items() if not isinstance(v, dict)} | {
        f"{k}/{kk}" for k, v in d.items() if isinstance(v, dict) and k != "status_counts" for kk in v}


@pytest.mark.parametrize("name", ["B1", "B2", "B4"])
def test_driver_writes_the_committed_fields(driver, name):
    """One run of ``ours`` per kind of problem gives the fields of the committed JSON."""
    committed = json.loads((ROOT / "benchmarks/results/solver.json").read_text())[name]["ours"]
    inst = problems.problem(name)
    ours = PEERS["ours"]()
    run = (lambda: driver.run_mpc(ours, inst, 1)) if inst.mpc else (lambda: driver.run_cold(ours, inst, 1))
    one, two = run(), run()
    r = driver.merge_rounds([one, two])  # what main writes: the peers' runs of its rounds merged
    assert _keys(r) == _keys(committed), sorted(_keys(r) ^ _keys(committed))
    assert r["rounds"] == 2 and r["time_ms"]["n"] == one["time_ms"]["n"] + two["time_ms"]["n"]
    assert r["time_ms"]["max"] == max(one["time_ms"]["max"], two["time_ms"]["max"])
    if not inst.mpc:
        ref = problems.IPOPT_COST[f"B2-{r['side']}" if inst.obstacles else name]
        assert r["status"] == "converged" and r["max_violation"] <= 1e-6, r
        assert abs(r["cost"] - ref) <= 1e-3 * ref, (r["cost"], ref)
    else:
        assert r["final_position_error_m"] <= 0.02 and sum(r["status_counts"].values()) == 2 * problems.MPC_STEPS
        assert r["mpc_loops"] == 2


@pytest.mark.parametrize("name", ["B4-obs", "B4-obs-seg"])
def test_our_mpc_step_solves_the_problem_of_the_direct_build(name):
    """``ours`` builds each MPC step's problem as the MPC does (``QuadrotorOcpFactory``, the
    kernels handed back after the solve; a start inside a margin by ``QuadrotorOcp(recover=True)``); its plans equal those of a fresh, fully validated
    ``problem.ocp(x)`` per step bit for bit, over the 2 s receding horizon of B4-obs (which starts
    inside the sphere's margin at a few steps)."""
    from dampc_drake.core.model.params import QuadrotorParams
    from dampc_drake.core.model.quadrotor import QuadrotorModel
    from dampc_drake.core.solver.warmstart import shifted_warm_start
    from benchmarks.peers.ours import OURS_MU_FLOOR

    P = QuadrotorParams()
    mdl = QuadrotorModel(P)
    inst = problems.PROBLEMS[name]
    peer, ref = PEERS["ours"](), PEERS["ours"]()
    for p in (peer, ref):
        p.setup(inst)
        p.start_mpc()
    x = inst.x0.copy()
    relaxed = 0
    for _ in range(problems.MPC_STEPS):
        U = np.asarray(peer.solve_warm(x).U)
        ws = shifted_warm_start(ref.res, problems.MPC_DT, problems.DT, mu_floor=OURS_MU_FLOOR)
        ref.res = ref.mpc_solver.solve(inst.ocp(x), warm=ws)
        assert U.tobytes() == ref.res.U.tobytes()
        relaxed += peer._violated(x)
        u = np.clip(U[0], P.u_min, P.u_max)
        for _ in range(problems.MPC_SUBSTEPS):
            x = mdl.step(x, u, problems.MPC_DT / problems.MPC_SUBSTEPS)
    if name == "B4-obs":
        assert relaxed > 0  # the relaxed path was exercised


def test_merge_rounds_pools_times_and_keeps_differing_statuses(driver):
    """``merge_rounds`` on two synthetic cold rounds: times and iterations pooled (also those of
    the tight-tolerance re-solves), a status that differs between rounds kept as "a/b", and no
    private field left in the record."""
    def cold(times, status, tight_times):
        return {"cost": 1.0, "status": status, "time_ms": driver.stats_ms(times), "iterations": 3.0,
                "_times_s": times, "_iterations": [3] * len(times),
                "tight": {"th_stop": 1e-9, "cost": 1.0, "time_ms": driver.stats_ms(tight_times), "iterations": 5.0,
                          "_times_s": tight_times, "_iterations": [5] * len(tight_times)}}
    r = driver.merge_rounds([cold([0.001, 0.002], "converged", [0.004]),
                             cold([0.003], "max_iter", [0.005, 0.006])])
    assert r["time_ms"]["n"] == 3 and r["time_ms"]["max"] == 3.0 and r["time_ms"]["median"] == 2.0
    assert r["tight"]["time_ms"]["n"] == 3 and r["tight"]["time_ms"]["max"] == 6.0
    assert r["status"] == "converged/max_iter" and r["rounds"] == 2
    assert not [k for k in r if k.startswith("_")] and not [k for k in r["tight"] if k.startswith("_")]


def test_compare_results_finds_exactly_the_changed_field(tmp_path):
    """``benchmarks/compare_results.py`` (README "Across CPUs"): a tree against itself differs
    nowhere; a copy with one result changed and one timing changed differs in that result only; a
    missing scenario is exit 2."""
    from benchmarks import compare_results as cr

    src = ROOT / "docs/results/ideal"
    n, diffs = cr.compare(src, src)
    assert n > 500 and diffs == []
    for sc in ("scenario1", "scenario2", "scenario3", "scenario4"):
        (tmp_path / sc).mkdir()
        m = json.loads((src / sc / "metrics.json").read_text())
        if sc == "scenario2":
            m["controllers"]["da-mpc"]["position_rmse_m"]["norm"] *= 1.5
            m["controllers"]["da-mpc"]["realtime_factor"] *= 3.0
        (tmp_path / sc / "metrics.json").write_text(json.dumps(m))
    n2, diffs = cr.compare(src, tmp_path)
    assert n2 == n and [(d[1], d[2]) for d in diffs] == [("scenario2", "controllers.da-mpc.position_rmse_m.norm")]
    (tmp_path / "scenario4" / "metrics.json").unlink()
    assert cr.main([str(src), str(tmp_path)]) == 2
