"""Warm MPC step time against the horizon N and against the number of obstacles.

Each configuration is the B4 problem of ``benchmarks/solver.py`` (hover at (1, 0, 1) to the set
point (0, 0, 0.5), RK4 knots of 50 ms, the MPC cost ``core.control.mpc.MPC_WEIGHTS``) run as a receding
horizon on the nominal model: one converged cold solve, then ``--steps`` warm steps at 100 Hz
(shift + solve, as ``benchmarks/solver.py`` times B4), each warm-started from the shifted previous
solution (``core.solver.warmstart.shifted_warm_start``, tol 1e-4, barrier floor 1e-4, at most 30
iterations).

* horizon: N in {10, 20, 40, 80, 160} at a fixed knot spacing (the horizon grows with N), no
  obstacles;
* obstacles: N = 20 and 0, 1, 4, 12, 50 spheres (radius 0.1 m) on a ring of radius 0.6 m about
  the path's midpoint, with the MPC's default constraints between knots
  (``core.solver.ocp``, "Between knots": two rows per obstacle and stage), so nc = 8 + 2 n_obstacles;
* state size: N = 20 knots of 50 ms through the generic robot path (``core.solver.generic_ocp.
  ManifoldOcp``, complex-step derivatives of the models in ``dampc_drake/robots``): the cart-pole
  and the acrobot (ndx = 4, nu = 1, their built-in set points and weights, started at their
  built-in x0, ``core.control.robot_mpc.RobotMpc`` with at most 30 warm iterations), the free-body
  quadrotor read from ``robots/quadrotor.urdf`` (ndx = 12, nu = 4, the B4 problem) and, for
  reference, the analytic quadrotor (``QuadrotorOcp``, hand-written kernels) on the same problem.

The configurations are run interleaved in ``--rounds`` rounds (each round a fresh receding
horizon of steps / rounds steps per configuration). Reported per configuration: the median and p95 warm step [ms], the median iterations, and the
time per iteration (total time / total iterations over the steps that iterated). Fits: least
squares t = a + b x of the step time and of the time per iteration, with R^2; linear growth is
expected (one backward and forward sweep over the knots; each stage's work is linear in its
constraint rows, plus the 12x12 / 4x4 algebra that does not depend on them). Against the state
size only the time per iteration and its log-log slope against ndx are reported (two sizes;
the dense stage algebra of the backward pass grows as ndx^3, the derivatives as ndx^2 or more).

Usage: python benchmarks/scaling.py [--steps S] [--json PATH] [--figure PATH]
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver  # noqa: E402
from dampc_drake.core.control.mpc import MPC_WEIGHTS  # noqa: E402
from dampc_drake.core.solver.ocp import ObstacleConstraint, QuadrotorOcp  # noqa: E402
from dampc_drake.core.model.params import QuadrotorParams, hover_state  # noqa: E402
from dampc_drake.core.model.quadrotor import QuadrotorModel  # noqa: E402
from dampc_drake.core.solver.warmstart import shifted_warm_start  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _meta  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
HORIZONS = (10, 20, 40, 80, 160)
OBSTACLE_COUNTS = (0, 1, 4, 12, 50)
DT, MPC_DT = 0.05, 0.01
X0, P_REF = (1.0, 0.0, 1.0), (0.0, 0.0, 0.5)
COLD = IpddpOptions(tol=1e-7)
WARM = IpddpOptions(tol=1e-4, max_iter=30, fail_on_violation=False)


def ring(n: int) -> tuple:
    """n spheres of radius 0.1 m on a ring of radius 0.6 m about the path's midpoint (in the
    plane y = const), off the straight path: constraints present but mostly inactive."""
    mid = 0.5 * (np.array(X0) + np.array(P_REF))
    out = []
    for i in range(n):
        a = 2 * np.pi * (i + 0.5) / max(n, 1)
        out.append(ObstacleConstraint("sphere", tuple(mid + 0.6 * np.array([np.cos(a), 0.4, np.sin(a)])), 0.1))
    return tuple(out)


def run(N: int, obstacles: tuple, steps: int) -> tuple:
    """(step times [s], iterations) of ``steps`` warm steps after a cold solve."""
    P = QuadrotorParams()
    mdl = QuadrotorModel(P)
    make = lambda x: QuadrotorOcp(x0=x, p_ref=np.array(P_REF), N=N, dt=DT, params=P, weights=MPC_WEIGHTS,
                                  obstacles=obstacles, intersample=bool(obstacles))
    return _receding(make, hover_state(X0), lambda x, u: mdl.step(x, np.clip(u, P.u_min, P.u_max), MPC_DT), steps)


def _receding(make, x, advance, steps: int) -> tuple:
    """(step times [s], iterations) of ``steps`` warm IP-DDP steps after a cold solve: ``make(x)``
    builds the problem at state x, ``advance(x, u0)`` moves the plant one MPC period."""
    res = IpddpSolver(COLD).solve(make(x))
    warm = IpddpSolver(WARM)
    times, its = [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        ws = shifted_warm_start(res, MPC_DT, DT, mu_floor=1e-4)
        res = warm.solve(make(x), warm=ws)
        times.append(time.perf_counter() - t0)
        its.append(res.iterations)
        x = advance(x, res.U[0])
    return np.array(times), np.array(its)


def run_robot(name: str, steps: int) -> tuple:
    """(step times [s], iterations, ndx, nu) of ``steps`` warm steps of the generic robot ``name``
    ("cart_pole", "acrobot" or "quadrotor_generic"; module docstring) after a cold solve."""
    from dampc_drake.core.solver.generic_ocp import ManifoldOcp, QuadrotorTrackingCost
    N = 20
    if name == "quadrotor_generic":
        from dampc_drake.core.model.params import QuadrotorParams
        from dampc_drake.models.mbp_model import free_body_model, load_plant
        from dampc_drake.robots.catalog import QUADROTOR_URDF
        P = QuadrotorParams()
        m = _ROBOTS.get(name) or free_body_model(load_plant(QUADROTOR_URDF), P.allocation, np.full(4, P.u_min),
                                                 np.full(4, P.u_max))
        _ROBOTS[name] = m
        qo = QuadrotorOcp(x0=hover_state(X0), p_ref=np.array(P_REF), N=N, dt=DT, params=P, weights=MPC_WEIGHTS)
        cost = QuadrotorTrackingCost(qo.p_ref, qo.v_ref, qo.u_ref, qo.weights, N, DT)
        make = lambda x: ManifoldOcp(m, x, N, DT, cost, u_guess=qo.hover_guess())
        def advance(x, u):
            u = np.clip(u, P.u_min, P.u_max)
            for _ in range(10):
                x = m.step(x, u, MPC_DT / 10)
            return x

        times, its = _receding(make, qo.x0.copy(), advance, steps)
        return times, its, m.ndx, m.nu
    from dampc_drake import builtin_scenarios
    from dampc_drake.core.control.robot_mpc import RobotMpc, RobotMpcSettings
    from dampc_drake.robots.robot_spec import resolve
    spec = _ROBOTS.get(name) or resolve(builtin_scenarios.get(f"{name}_constant").robot)
    _ROBOTS[name] = spec
    mpc = RobotMpc(spec.model, RobotMpcSettings(N=N, knot_dt=DT, period=MPC_DT, max_iter=WARM.max_iter),
                   spec.x_ref, spec.Q, spec.R, spec.QN)
    x, warm, u = np.array(spec.x0, float), None, np.zeros(spec.model.nu)
    u, warm, *_ = mpc.step(x, None, u)
    times, its = [], []
    for _ in range(steps):
        for _ in range(10):
            x = spec.model.step(x, u, MPC_DT / 10)
        t0 = time.perf_counter()
        u, warm, _code, it, _st = mpc.step(x, warm, u)
        times.append(time.perf_counter() - t0)
        its.append(it)
    return np.array(times), np.array(its), spec.model.ndx, spec.model.nu


_ROBOTS: dict = {}
ROBOTS = ("cart_pole", "acrobot", "quadrotor_generic", "quadrotor_analytic")


def summarise(N: int, n_obstacles: int, t: np.ndarray, it: np.ndarray) -> dict:
    steps = int(t.size)
    iterating = it > 0
    per_it = float(t[iterating].sum() / it[iterating].sum() * 1e3) if iterating.any() else float("nan")
    zero = float(np.median(t[~iterating]) * 1e3) if (~iterating).any() else float("nan")
    return {"N": N, "obstacles": n_obstacles, "nc": 8 + 2 * n_obstacles, "steps": steps,
            "step_ms": {"median": float(np.median(t) * 1e3), "p95": float(np.percentile(t, 95) * 1e3)},
            "iterations_median": float(np.median(it)), "zero_iteration_solves": int((~iterating).sum()),
            "ms_per_iteration": per_it, "zero_iteration_step_ms": zero}


def fit(x, y) -> dict:
    """Least squares y = a + b x, R^2, and the log-log slope (1 for linear growth at large x)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    b, a = np.polyfit(x, y, 1)
    r2 = 1.0 - np.sum((y - (a + b * x)) ** 2) / max(np.sum((y - y.mean()) ** 2), 1e-300)
    pos = x > 0
    slope = float(np.polyfit(np.log(x[pos]), np.log(y[pos]), 1)[0]) if pos.sum() >= 2 else float("nan")
    return {"intercept_ms": float(a), "slope_ms_per_unit": float(b), "r2": float(r2), "loglog_slope": slope}


def figure(out: dict):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 3.8))
    for ax, key, xs, label in ((fig.add_subplot(1, 3, 1), "horizon", "N", "horizon N (knots)"),
                               (fig.add_subplot(1, 3, 2), "obstacles", "obstacles", "obstacles (N = 20)")):
        rows = out[key]["rows"]
        x = np.array([r[xs] for r in rows], float)
        for what, style, name in (("step", "o-", "warm step, median"), ("iter", "s--", "per iteration")):
            y = np.array([r["step_ms"]["median"] if what == "step" else r["ms_per_iteration"] for r in rows])
            f = out[key]["fit_step" if what == "step" else "fit_iteration"]
            ax.plot(x, y, style, label=f"{name} (fit {f['intercept_ms']:.3f} + {f['slope_ms_per_unit']:.4f} x, "
                                       f"R$^2$ {f['r2']:.3f})")
        ax.set_xlabel(label)
        ax.set_ylabel("ms")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    if "state_size" in out:
        ax = fig.add_subplot(1, 3, 3)
        rows = out["state_size"]["rows"]
        names = [f"{r['model']}\n(ndx {r['ndx']}, nu {r['nu']})" for r in rows]
        pos = np.arange(len(rows))
        ax.bar(pos - 0.2, [r["step_ms"]["median"] for r in rows], 0.4, label="warm step, median")
        ax.bar(pos + 0.2, [r["ms_per_iteration"] for r in rows], 0.4, label="per iteration")
        ax.set_xticks(pos)
        ax.set_xticklabels(names, fontsize=6)
        ax.set_ylabel("ms")
        ax.set_title(f"state size, N = 20 (generic path: per-iteration log-log slope "
                     f"{out['state_size']['loglog_slope_per_iteration_vs_ndx']:.2f} in ndx)", fontsize=7)
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=7)
    load = out["_meta"].get("loadavg_start", [])
    fig.suptitle(f"IP-DDP warm MPC step (B4), load average {load[0] if load else '?'} on "
                 f"{out['_meta']['machine']['cpu_count']} CPUs", fontsize=9)
    fig.tight_layout()
    return fig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=60, help="warm steps per configuration (default 60)")
    ap.add_argument("--rounds", type=int, default=4, help="interleaved rounds (steps are split over them)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--figure", type=Path, default=None, help="PNG path (e.g. docs/figures/scaling.png)")
    args = ap.parse_args(argv)
    if args.steps < 2 or args.rounds < 1:
        ap.error("--steps must be >= 2 and --rounds >= 1")
    started = _meta.start()
    run(10, ring(1), 3)  # compile / warm the kernels (not timed)
    # the configurations are interleaved in rounds, so that a change of the machine's load
    # during the run falls on all of them alike
    configs = [("horizon", N, 0) for N in HORIZONS] + [("obstacles", 20, n) for n in OBSTACLE_COUNTS]
    raw = {c: ([], []) for c in configs}
    raw_robot = {r: ([], []) for r in ROBOTS}
    sizes = {"quadrotor_analytic": (12, 4)}
    for r in ROBOTS[:3]:
        sizes[r] = run_robot(r, 3)[2:]  # build / compile (not timed)
    per_round = max(2, args.steps // args.rounds)
    for _ in range(args.rounds):
        for c in configs:
            t, it = run(c[1], ring(c[2]), per_round)
            raw[c][0].append(t)
            raw[c][1].append(it)
        for r in ROBOTS:
            t, it = run(20, (), per_round) if r == "quadrotor_analytic" else run_robot(r, per_round)[:2]
            raw_robot[r][0].append(t)
            raw_robot[r][1].append(it)
    out = {key: {"rows": [summarise(c[1], c[2], np.concatenate(raw[c][0]), np.concatenate(raw[c][1]))
                          for c in configs if c[0] == key]} for key in ("horizon", "obstacles")}
    for key, xs in (("horizon", "N"), ("obstacles", "obstacles")):
        rows = out[key]["rows"]
        x = [r[xs] for r in rows]
        out[key]["fit_step"] = fit(x, [r["step_ms"]["median"] for r in rows])
        out[key]["fit_iteration"] = fit(x, [r["ms_per_iteration"] for r in rows])
    rows = []
    for r in ROBOTS:
        row = summarise(20, 0, np.concatenate(raw_robot[r][0]), np.concatenate(raw_robot[r][1]))
        row.update({"model": r, "ndx": int(sizes[r][0]), "nu": int(sizes[r][1]), "nc": 2 * int(sizes[r][1])})
        rows.append(row)
    generic = [r for r in rows if r["model"] != "quadrotor_analytic"]
    x = np.log([r["ndx"] for r in generic])
    y = np.log([r["ms_per_iteration"] for r in generic])
    out["state_size"] = {"rows": rows, "loglog_slope_per_iteration_vs_ndx":
                         float(np.polyfit(x, y, 1)[0]) if np.ptp(x) > 0 and np.all(np.isfinite(y)) else float("nan")}
    out["_meta"] = _meta.run_meta(started, steps=args.steps, rounds=args.rounds)
    print(f"{'N':>4s} {'obst':>5s} {'nc':>4s} {'step ms med':>12s} {'p95':>7s} {'iters':>6s} {'0-it':>5s} {'ms/iter':>8s}")
    for key in ("horizon", "obstacles"):
        for r in out[key]["rows"]:
            print(f"{r['N']:4d} {r['obstacles']:5d} {r['nc']:4d} {r['step_ms']['median']:12.3f} {r['step_ms']['p95']:7.3f} "
                  f"{r['iterations_median']:6.1f} {r['zero_iteration_solves']:5d} {r['ms_per_iteration']:8.3f}")
        for f in ("fit_step", "fit_iteration"):
            v = out[key][f]
            print(f"  {key} {f}: {v['intercept_ms']:.4f} + {v['slope_ms_per_unit']:.5f} x ms, R^2 {v['r2']:.4f}, "
                  f"log-log slope {v['loglog_slope']:.2f}")
    print(f"{'model':>20s} {'ndx':>4s} {'nu':>3s} {'step ms med':>12s} {'p95':>7s} {'iters':>6s} {'ms/iter':>8s}")
    for r in out["state_size"]["rows"]:
        print(f"{r['model']:>20s} {r['ndx']:4d} {r['nu']:3d} {r['step_ms']['median']:12.3f} {r['step_ms']['p95']:7.3f} "
              f"{r['iterations_median']:6.1f} {r['ms_per_iteration']:8.3f}")
    print(f"  generic path: log-log slope of the time per iteration against ndx "
          f"{out['state_size']['loglog_slope_per_iteration_vs_ndx']:.2f}")
    print("load average (1/5/15 min):", out["_meta"].get("loadavg_start"), "->", out["_meta"]["loadavg_end"])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")
    if args.figure:
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        figure(out).savefig(args.figure, dpi=150, bbox_inches="tight")
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
