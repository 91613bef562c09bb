"""Obstacle safety with a real airframe: between-knot constraints, infeasible starts, recovery from
failed solves (``core.solver.ocp``, ``core.solver.ipddp``, ``core.control.mpc``, ``core.control.fallback``)."""
import numpy as np
import pytest

from dampc_drake import builtin_scenarios as bs
from dampc_drake.cli import main
from dampc_drake.closed_loop import simulate
from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver
from dampc_drake.core.control.mpc import MPC_WEIGHTS, MpcController, MpcSettings
from dampc_drake.core.solver.ocp import ObstacleConstraint, QuadrotorOcp, segment_distance
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.profiles import LinearReference
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.metrics import compute_metrics
from dampc_drake.scenario import Obstacle


def _random_violating_start(rng):
    """An obstacle (sphere or pillar, radius incl. a vehicle radius) and a start state inside its
    margin or inside the obstacle itself (up to 10 % of its radius deep), with a random velocity,
    and a reference that leads across the obstacle."""
    kind = "sphere" if rng.random() < 0.5 else "cylinder"
    c = np.array([0.0, 0.0, 2.0])
    R = rng.uniform(0.2, 0.6) + rng.uniform(0.0, 0.35)
    margin = rng.uniform(0.0, 0.1)
    o = ObstacleConstraint(kind, tuple(c), R, margin)
    depth = rng.uniform(-0.1 * R, margin)  # distance to the surface: < 0 inside the obstacle
    n = rng.normal(size=3)
    if kind == "cylinder":
        n[2] = 0.0
    n /= np.linalg.norm(n)
    p0 = c + n * (R + depth)
    if kind == "cylinder":
        p0[2] = 2.0 + rng.uniform(-0.5, 0.5)
    x0 = hover_state(p0)
    x0[7:10] = rng.normal(0.0, 0.3, 3)
    goal = c + np.array([2.0, rng.uniform(-0.3, 0.3), 0.0])
    return o, depth, x0, np.linspace(p0, goal, 21)


def test_infeasible_starts_recover():
    """200 seeded starts inside the (tightened) margin of random obstacles, 45 % of them inside
    the obstacle itself: the cold solve returns a finite plan inside the input box whose violation
    stays inside the monotonically shrinking relaxation envelope and is zero at the end of the
    horizon; the status is not ``failed`` in >= 99 % of them."""
    rng = np.random.default_rng(0)
    P = QuadrotorParams()
    solver = IpddpSolver(IpddpOptions(tol=1e-4, max_iter=200))
    n, failed, inside = 200, 0, 0
    for i in range(n):
        o, depth, x0, p_ref = _random_violating_start(rng)
        inside += depth < 0
        ocp = QuadrotorOcp(x0=x0, p_ref=p_ref, weights=MPC_WEIGHTS, obstacles=(o,), intersample=True)
        relax = ocp.relax[:, 0]
        assert relax[0] > 0 and np.all(np.diff(relax) <= 1e-12) and relax[-1] == 0.0, f"sample {i}: envelope"
        res = solver.solve(ocp)
        failed += res.status == "failed"
        assert np.all(np.isfinite(res.X)) and np.all(np.isfinite(res.U)), f"sample {i}: non-finite plan"
        assert np.all(res.U >= P.u_min) and np.all(res.U <= P.u_max), f"sample {i}: plan outside the input box"
        viol = np.maximum(-(o.signed_distance(res.X[:, :3]) - o.margin), 0.0)
        if res.status != "failed":
            assert np.all(viol[1:] <= relax + 1e-4), f"sample {i}: violation {viol} above the envelope {relax}"
            assert viol[-1] <= 1e-4, f"sample {i}: still violating at the end of the horizon ({viol[-1]:.3g} m)"
    assert inside >= 0.3 * n, f"only {inside} starts inside the obstacle itself"
    assert failed <= 0.01 * n, f"{failed} of {n} infeasible-start solves failed"


def test_closed_loop_leaves_the_obstacle():
    """MPC closed loop (plain numpy plant, the MPC's own model) started inside the obstacle grown by
    the vehicle radius: the vehicle gets out and stays out. Ticks without an acceptable plan
    (``core.control.mpc``, "Recovery": capped solves must reach the acceptable optimality error)
    fly the fallback and say so; once out, every tick has a valid plan. Measured: 10 of 150 ticks,
    between t = 0.09 and 0.2 s, with capped solves at optimality errors 0.011-6 (8 ticks, 0.1-0.18 s,
    0.01-0.08 before the optimality test E7 of ``core.solver.ipddp``)."""
    P = QuadrotorParams()
    model = QuadrotorModel(P)
    o = ObstacleConstraint("sphere", (1.0, 0.0, 2.0), 0.4 + P.collision_radius)
    p0 = np.array([1.0 - o.radius + 0.05, 0.0, 2.0])  # 5 cm inside, reference leads through it
    ref = LinearReference(p0=tuple(p0), p1=(3.0, 0.0, 2.0), duration=4.0)
    ctl = MpcController(MpcSettings(period=0.01, obstacles=(o,)), ref, P)
    x = hover_state(p0)
    step = ctl.initial_plan(x)
    warm, u = step.warm, step.u
    clear, statuses, fallback = [], [], []
    for k in range(150):  # 1.5 s at 100 Hz, plant at 1 ms
        t = 0.01 * k
        step = ctl.step(x, t, warm, last_u=u)
        warm, u = step.warm, step.u
        statuses.append(step.status)
        fallback.append(step.fallback)
        for _ in range(10):
            x = model.step(x, u, 1e-3)
            clear.append(float(o.signed_distance(x[:3])))
    clear = np.array(clear)
    assert clear[0] < 0, "starts inside"
    out = np.flatnonzero(clear >= 0)
    # the relaxation asks to be out after t_d + sqrt(6 * 0.05 / 1) = 0.65 s; within one horizon (1 s)
    assert out.size and out[0] < 1000, f"still inside after {out[0] if out.size else clear.size} ms"
    assert np.all(clear[out[0]:] >= -1e-3), f"went back in: min clearance after leaving {clear[out[0]:].min():.4f} m"
    assert all(f == (st == "failed") for f, st in zip(fallback, statuses)), "a tick without a plan flies the fallback"
    k_out = out[0] // 10  # the MPC tick at which the vehicle is out
    assert "failed" not in statuses[k_out:], f"failed solves after leaving: {statuses[k_out:].count('failed')}"


def _between_knots(obstacle, method):
    """Solve a fast line (2 m in 1 s: knots 10 cm apart) past ``obstacle`` with knot constraints
    only and with ``method``; return {mode: (min knot clearance, min chord clearance, min
    clearance of the flown 1 ms RK4 path)}."""
    x0 = hover_state((0.0, 0.0, 1.0))
    x0[7] = 2.0
    p_ref = np.stack([np.linspace(0.0, 2.0, 21), np.zeros(21), np.ones(21)], axis=1)
    o = obstacle
    model = QuadrotorModel(QuadrotorParams())
    out = {}
    for inter in (False, True):
        ocp = QuadrotorOcp(x0=x0, p_ref=p_ref, weights=MPC_WEIGHTS, obstacles=(o,), intersample=inter,
                           intersample_method=method)
        res = IpddpSolver(IpddpOptions(tol=1e-6, max_iter=300)).solve(ocp)
        assert res.status == "converged", f"{method}, intersample={inter}: {res.status} {res.message}"
        knots = o.signed_distance(res.X[:, :3])
        chords = segment_distance(res.X[:-1, :3], res.X[1:, :3], o.center, o.kind == "cylinder") - o.radius
        x, path = res.X[0].copy(), []
        for k in range(20):
            for _ in range(50):
                x = model.step(x, res.U[k], 1e-3)
                path.append(float(o.signed_distance(x[:3])))
        out[inter] = (knots.min(), chords.min(), min(path))
        if inter:
            out["L"] = float(np.max(np.linalg.norm(np.diff(res.X[:, :3], axis=0), axis=1)))
            out["mid"] = float(np.min(o.signed_distance(0.5 * (res.X[:-1, :3] + res.X[1:, :3]))))
    return out


def test_between_knots_cut_is_repaired_by_segments():
    """A 3 cm sphere centred between two knots of the straight plan: knots-only plans pass it
    between the knots; the segment constraint keeps the chords and the flown path clear."""
    out = _between_knots(ObstacleConstraint("sphere", (1.05, 0.0, 1.0), 0.03), "segment")
    k0, c0, p0 = out[False]
    assert k0 >= -1e-4, f"knots-only plan: knots must be clear ({k0:.4f})"
    assert c0 < -0.005 and p0 < -0.005, f"knots-only plan should cut between knots: chord {c0:.4f}, path {p0:.4f}"
    k1, c1, p1 = out[True]
    assert k1 >= -1e-4 and c1 >= -1e-4, f"segment plan: knots {k1:.4f}, chords {c1:.4f}"
    assert p1 >= -1e-3, f"segment plan: flown path cuts the sphere by {-p1:.4f} m"


def test_between_knots_cut_is_bounded_by_midpoints():
    """A pillar of the airframe's grown size (0.4 + 0.353 m) whose surface the straight line just
    touches: the knots-only plan cuts it between its 10 cm knots; with the midpoint rows (the
    default method) the knots and the chords' midpoints are clear and every chord point is at most
    R - sqrt(R^2 - (L/4)^2) inside (core/solver/ocp.py), L the plan's longest chord."""
    R = 0.4 + QuadrotorParams().collision_radius
    o = ObstacleConstraint("cylinder", (1.05, R - 0.002, 0.0), R)
    out = _between_knots(o, "midpoint")
    k0, c0, _ = out[False]
    assert k0 >= -1e-4 and c0 < -1e-4, f"knots-only plan: knots {k0:.5f} clear, chord cut {c0:.5f} expected"
    k1, c1, p1, L = out[True][:3] + (out["L"],)
    bound = R - np.sqrt(R ** 2 - (L / 4) ** 2)
    assert k1 >= -1e-4 and c1 >= -bound - 1e-5, f"midpoint plan: knots {k1:.5f}, chords {c1:.5f} (bound {bound:.5f})"
    assert out["mid"] >= -1e-4, f"midpoint plan: a chord midpoint is {-out['mid']:.5f} m inside"


def test_fault_injection_falls_back_and_resumes():
    """Solves forced to fail for 0.2 s mid-flight (DA-MPC on 3 s of scenario 2 at the --fast MPC
    rate): the closed-loop fallback keeps the vehicle within 0.1 m of its reference, and MPC
    resumes when the fault clears (valid plans, fallback off)."""
    sc = bs.SCENARIO2.fast().with_duration(3.0)
    fault = (2.0, 2.2)
    log = simulate(sc, "da-mpc", fault_windows=(fault,))
    m = compute_metrics(sc, log)
    t_mpc = np.arange(log["fallback"].size) * sc.mpc_dt
    in_fault = (t_mpc >= fault[0]) & (t_mpc < fault[1])
    assert np.all(log["fallback"][in_fault]), "every faulted tick must use the fallback"
    after = t_mpc >= fault[1] + 0.05
    assert not np.any(log["fallback"][after]), "MPC must resume after the fault"
    assert np.all(log["solver_status"][after] <= 1), "valid plans after the fault"
    assert m["cold_restarts"] >= 1 and m["fallback_fraction"] == pytest.approx(in_fault.mean(), abs=0.02)
    err = np.linalg.norm(log["x_real"][:, :3] - log["p_ref"], axis=1)
    window = log["t"] >= fault[0]
    assert err[window].max() <= 0.1, f"max distance to the reference {err[window].max():.3f} m during/after the fault"


@pytest.mark.parametrize("radius, match", [
    (-0.1, "vehicle_radius"),
    (".nan", "vehicle_radius"),
    (1.2, "no free space at the start"),
])
def test_bad_vehicle_radius_is_rejected(tmp_path, capsys, radius, match):
    doc = bs.SCENARIO3.to_dict()
    doc["vehicle_radius"] = radius
    import yaml

    text = yaml.safe_dump({k: v for k, v in doc.items() if k != "vehicle_radius"}, sort_keys=False)
    text += f"vehicle_radius: {radius}\n"
    f = tmp_path / "s.yaml"
    f.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err
    assert not out.exists() or not any(out.iterdir()), "nothing written on bad input"


def test_point_vehicle_knots_only_variant_is_the_papers_setting():
    """``vehicle_radius: 0`` + ``intersample: false`` reproduces the paper's point vehicle with
    constraints at the knots: the OCP's obstacles are the bare obstacles."""
    from dampc_drake.closed_loop import mpc_settings_for

    P = QuadrotorParams()
    paper = bs.SCENARIO3.replace(vehicle_radius=0.0, intersample=False)
    s = mpc_settings_for(paper, "vanilla-mpc", P)
    assert not s.intersample and [o.radius for o in s.obstacles] == [0.4, 0.4]
    s = mpc_settings_for(bs.SCENARIO3, "da-mpc", P)
    assert s.intersample and s.tightening > 0
    np.testing.assert_allclose([o.radius for o in s.obstacles], 0.4 + P.collision_radius)
    assert Obstacle("sphere", (0, 0, 0), 0.4).signed_distance((1.0, 0, 0)) == pytest.approx(0.6)


def test_relaxation_is_never_negative():
    """Regression: a profile re-anchored mid-episode evaluated at tau = 1 gave -1.5e-19 (campaign
    sample crash 'relax must be ... >= 0'); every value must be >= 0 and vanish after the end."""
    from dampc_drake.core.solver.ocp import relaxation_from_profile

    prof = np.array([[0.0, 0.0, 0.0, 0.0], [0.0005956, 0.00069561, 0.3, 0.065]])
    for t in np.linspace(0.0, 1.5, 3001):
        r = relaxation_from_profile(prof, t, 20, 0.05, True)
        assert np.all(r >= 0.0), f"negative relaxation at t = {t}"
    assert np.all(relaxation_from_profile(prof, 0.165, 20, 0.05, True)[4:] == 0.0)


def test_fallback_law_is_built_at_first_use_and_is_the_same_law():
    """The MPC builds its HoverLqr only when it first falls back (its construction compiles a kernel
    nothing else uses); the lazily built law is the one built directly."""
    from dampc_drake.core.control.fallback import HoverLqr

    P = QuadrotorParams()
    S = MpcSettings(mode="vanilla")
    ctl = MpcController(S, LinearReference(), P)
    assert ctl._fallback is None, "no fallback law before it is needed"
    step = ctl.step(hover_state((0.0, 0.0, 2.0)), 0.0, None)
    assert step.status in ("converged", "iteration_cap") and ctl._fallback is None, "a valid solve needs no fallback"
    x = hover_state((0.2, -0.1, 2.1))
    u = ctl.fallback_input(x, 0.0)
    direct = HoverLqr(P, S.weights, S.period)
    np.testing.assert_array_equal(ctl.fallback.K, direct.K)
    np.testing.assert_array_equal(u, direct.input(x, LinearReference().value(0.0), LinearReference().velocity(0.0)))
