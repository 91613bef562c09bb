#!/usr/bin/env python
"""Solver benchmark: our IP-DDP against IPOPT, Crocoddyl and CSQP on the problems B1-B4 of
``benchmarks/problems.py`` (reach p_ref; the same with a sphere, from the hover guess and from a
guess through it; recover from a roll and a spin; a 2 s receding horizon at 100 Hz, warm started).

This file is the driver: the problems are defined in ``benchmarks/problems.py``, each solver is an
adapter in ``benchmarks/peers/`` behind the ``Peer`` protocol (``benchmarks/peers/base.py``):

* ``ours``      IP-DDP of ``dampc_drake.core.solver.ipddp`` (``benchmarks/peers/ours.py``);
* ``ipopt``     CasADi + IPOPT, exact Hessian, multiple shooting with the same RK4 step
                (``benchmarks/peers/ipopt.py``);
* ``crocoddyl`` BoxFDDP on a pinocchio free-flyer with thrusters; problems without obstacles only
                (``benchmarks/peers/crocoddyl.py``);
* ``csqp``      mim-solvers CSQP on the same Crocoddyl model with the sphere as a residual
                constraint; obstacle problems only (``benchmarks/peers/csqp.py``).

Every ``cost`` is the benchmark cost of the solver's *inputs* re-simulated with our RK4
(``problems.score``), never a solver's own number; ``max_violation`` is measured on the same
rollout (input box and sphere). Times are wall-clock per solve (cold problems, ``--repeats``
repeats per round) or per MPC step (B4: shift + build + solve), in ms, over ``--rounds`` rounds in
which the peers take turns in an order rotated by one per round (so that a drift of the host's
speed shifts every peer alike, not only the one that happened to run then). ``merge_rounds`` pools
each peer's times and iterations over the rounds (also of Crocoddyl's tight-tolerance re-solves);
a cold problem's cost is the last round's (the rounds solve the same problem), an MPC problem's
the median closed-loop cost; a status or side that differs between rounds is kept as "a/b".

Usage::

    python benchmarks/solver.py [--json PATH] [--only ours ipopt crocoddyl csqp] [--repeats N] [--rounds R]

The peers (casadi, crocoddyl, pinocchio, mim_solvers) are imported lazily, so ``--only ours``
runs without them.
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS",
           "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from dampc_drake.core.model.params import QuadrotorParams  # noqa: E402
from dampc_drake.core.model.quadrotor import QuadrotorModel  # noqa: E402

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, _HERE)
if os.path.dirname(_HERE) not in sys.path:  # ``benchmarks`` as a package (appended: the
    sys.path.append(os.path.dirname(_HERE))  # dampc_drake on the path stays the one imported)
from _meta import run_meta, start as _run_start  # noqa: E402

# Re-exported for ``benchmarks/equivalence.py`` (``from solver import DT, INSTANCES, ...``).
from benchmarks.peers import PEERS  # noqa: E402
from benchmarks.peers.ours import OURS_COLD, OURS_MPC, OURS_MU_FLOOR  # noqa: E402,F401
from benchmarks.problems import (DT, INSTANCES, MPC_DT, MPC_STEPS, MPC_SUBSTEPS, N, SPHERE,  # noqa: E402,F401
                                 initial_guess, score, side)

SOLVERS = tuple(PEERS)


def stats_ms(times_s) -> dict:
    t = np.asarray(times_s) * 1e3
    return {"median": float(np.median(t)), "p95": float(np.percentile(t, 95)), "max": float(t.max()),
            "n": int(t.size)}


# ----------------------------------------------------------------------------- runners
def run_cold(peer, inst, repeats) -> dict:
    """A cold problem: ``repeats`` solves from the problem's guess; the last one is scored."""
    U0 = initial_guess(inst)
    peer.setup(inst)
    times, its, statuses, U = [], [], [], None
    for _ in range(repeats):
        r = peer.solve_cold(U0.copy())
        U = r.U
        times.append(r.seconds)
        its.append(r.iterations)
        statuses.append(r.status)
    out = score(inst, U)
    out.update({"time_ms": stats_ms(times), "iterations": float(np.median(its)), "status": statuses[-1],
                "guess": inst.guess, "_times_s": times, "_iterations": its})
    if getattr(peer, "tight_th_stop", None):
        out["th_stop"] = peer.th_stop
        tt, it2 = [], []
        for _ in range(repeats):
            r2 = peer.solve_cold_tight(U0.copy())
            tt.append(r2.seconds)
            it2.append(r2.iterations)
        out["tight"] = {"th_stop": peer.tight_th_stop, "cost": score(inst, r2.U)["cost"], "time_ms": stats_ms(tt),
                        "iterations": float(np.median(it2)), "_times_s": tt, "_iterations": it2}
    if inst.obstacles:
        out["guess_min_clearance_m"] = float(SPHERE.signed_distance(inst.ocp().rollout(U0)[1:, :3]).min())
    return out


def run_mpc(peer, inst, repeats) -> dict:
    """B4 / B4-obs: 2 s closed loop on the nominal model; time per MPC step (shift + solve)."""
    P = QuadrotorParams()
    mdl = QuadrotorModel(P)
    peer.setup(inst)
    times, its, statuses = [], [], {}
    worst_pred_viol, u_lo, u_hi, clear = 0.0, np.inf, -np.inf, np.inf
    closed_cost, sides = [], []
    x = None
    for _ in range(repeats):
        peer.start_mpc()
        x = inst.x0.copy()
        path = [x[:3].copy()]
        J = 0.0
        for _step in range(MPC_STEPS):
            t = time.perf_counter()
            r = peer.solve_warm(x)
            times.append(time.perf_counter() - t)
            its.append(r.iterations)
            statuses[r.status] = statuses.get(r.status, 0) + 1
            U = np.asarray(r.U)
            worst_pred_viol = max(worst_pred_viol, score(inst, U, x)["max_violation"])
            u = U[0]
            u_lo, u_hi = min(u_lo, u.min()), max(u_hi, u.max())
            ocp = inst.ocp(x)
            J += ocp.stage_cost(0, x, np.clip(u, P.u_min, P.u_max)) * (MPC_DT / DT)
            for _i in range(MPC_SUBSTEPS):
                x = mdl.step(x, np.clip(u, P.u_min, P.u_max), MPC_DT / MPC_SUBSTEPS)
                path.append(x[:3].copy())
                if inst.obstacles:
                    clear = min(clear, float(SPHERE.signed_distance(x[:3])))
        closed_cost.append(J)
        sides.append(side(np.array(path)))
    box_viol = max(0.0, P.u_min - u_lo, u_hi - P.u_max)
    out = {"cost": float(np.median(closed_cost)),
           "cost_definition": "closed-loop benchmark running cost integrated over the 2 s (rectangle rule at 100 Hz)",
           "_times_s": times, "_iterations": its, "_closed_cost": closed_cost,
           "time_ms": stats_ms(times), "iterations": float(np.median(its)), "iterations_max": int(max(its)),
           "status_counts": statuses,
           "max_violation": float(max(worst_pred_viol, box_viol)),
           "max_violation_definition": "max over MPC steps of the returned plan's violation (our rollout from the "
                                       "current state, box and sphere at knots 1..N) and of the applied input's box",
           "applied_u_range": [float(u_lo), float(u_hi)],
           "final_position_error_m": float(np.linalg.norm(x[:3] - np.array(inst.p_ref))),
           "mpc_loops": repeats}
    if inst.obstacles:
        out["side"] = sides[-1] if len(set(sides)) == 1 else "/".join(sides)
        # The sphere is imposed at the 50 ms knots only; the plant, sampled every 1 ms, can clip it between knots.
        out["closed_loop_min_clearance_m"] = clear
    return out


def compare(results: dict) -> dict:
    """Ratios ours / peer and the PASS / FAIL targets (B2: against IPOPT's optimum on the same side)."""
    out = {"ratios": {}, "targets": {}}
    ipopt_side = {}
    for name in ("B2", "B2-cross"):
        r = results.get(name, {}).get("ipopt")
        if r and "error" not in r:
            ipopt_side[r["side"]] = min(ipopt_side.get(r["side"], np.inf), r["cost"])
    for inst, row in results.items():
        o = row.get("ours")
        if not o or "error" in o:
            continue
        for name, r in row.items():
            if name == "ours" or "error" in r:
                continue
            out["ratios"][f"{inst}/{name}"] = {"time_median_ratio": o["time_ms"]["median"] / r["time_ms"]["median"],
                                               "cost_gap_rel": (o["cost"] - r["cost"]) / abs(r["cost"])}
        t = out["targets"]
        if inst in ("B1", "B3") and "ipopt" in row and "error" not in row["ipopt"]:
            gap = (o["cost"] - row["ipopt"]["cost"]) / row["ipopt"]["cost"]
            t[f"{inst}: cost within 0.1% of IPOPT"] = {"gap_rel": gap, "pass": bool(gap <= 1e-3)}
        if inst in ("B2", "B2-cross") and o.get("side") in ipopt_side:
            ref = ipopt_side[o["side"]]
            gap = (o["cost"] - ref) / ref
            t[f"{inst}: cost within 0.1% of IPOPT on the same side ({o['side']})"] = {
                "gap_rel": gap, "ipopt_same_side_cost": ref, "pass": bool(gap <= 1e-3)}
        if not inst.startswith("B4"):
            t[f"{inst}: violation <= 1e-6"] = {"value": o["max_violation"], "pass": bool(o["max_violation"] <= 1e-6)}
        tm = o["time_ms"]
        if inst == "B4":
            t["B4: warm median <= 2 ms"] = {"value": tm["median"], "pass": bool(tm["median"] <= 2.0)}
            t["B4: warm p95 <= 5 ms"] = {"value": tm["p95"], "pass": bool(tm["p95"] <= 5.0)}
            c = row.get("crocoddyl")
            if c and "error" not in c:
                t["B4: median no slower than Crocoddyl"] = {"ours": tm["median"], "crocoddyl": c["time_ms"]["median"],
                                                            "pass": bool(tm["median"] <= c["time_ms"]["median"])}
        if inst == "B4-obs":
            t["B4-obs: warm median <= 5 ms"] = {"value": tm["median"], "pass": bool(tm["median"] <= 5.0)}
            t["B4-obs: warm p95 <= 10 ms"] = {"value": tm["p95"], "pass": bool(tm["p95"] <= 10.0)}
        if inst == "B1" and "crocoddyl" in row and "error" not in row["crocoddyl"]:
            c = row["crocoddyl"]["time_ms"]["median"]
            t["B1: cold no slower than Crocoddyl (default th_stop)"] = {"ours": tm["median"], "crocoddyl": c,
                                                                        "pass": bool(tm["median"] <= c)}
            if "tight" in row["crocoddyl"]:
                c2 = row["crocoddyl"]["tight"]["time_ms"]["median"]
                t["B1: cold no slower than Crocoddyl (th_stop 1e-9)"] = {"ours": tm["median"], "crocoddyl": c2,
                                                                         "pass": bool(tm["median"] <= c2)}
    return out


def merge_rounds(rounds: list) -> dict:
    """One peer's result from its runs in the interleaved rounds (``main``): the last round's
    record, with the times, iterations (and, for an MPC problem, the status counts and the
    closed-loop cost) over all rounds."""
    out = dict(rounds[-1])
    times = [t for r in rounds for t in r["_times_s"]]
    its = [i for r in rounds for i in r["_iterations"]]
    out["time_ms"] = stats_ms(times)
    out["iterations"] = float(np.median(its))
    if "tight" in out:  # the tight-tolerance re-solves of a cold problem, pooled the same way
        tight = dict(out["tight"])
        tt = [t for r in rounds for t in r["tight"]["_times_s"]]
        tight["time_ms"] = stats_ms(tt)
        tight["iterations"] = float(np.median([i for r in rounds for i in r["tight"]["_iterations"]]))
        out["tight"] = {k: v for k, v in tight.items() if not k.startswith("_")}
    for key in ("status", "side"):  # values that differ between rounds are all kept ("a/b")
        vals = [r[key] for r in rounds if key in r]
        if vals and len(set(vals)) > 1:
            out[key] = "/".join(dict.fromkeys(vals))
    if "_closed_cost" in out:
        out["cost"] = float(np.median([c for r in rounds for c in r["_closed_cost"]]))
        out["iterations_max"] = int(max(its))
        counts = {}
        for r in rounds:
            for k, v in r["status_counts"].items():
                counts[k] = counts.get(k, 0) + v
        out["status_counts"] = counts
        out["mpc_loops"] = sum(r["mpc_loops"] for r in rounds)
        # the worst over the rounds (the loops are deterministic: every round flies the same one)
        out["max_violation"] = max(r["max_violation"] for r in rounds)
        out["applied_u_range"] = [min(r["applied_u_range"][0] for r in rounds),
                                  max(r["applied_u_range"][1] for r in rounds)]
        if "closed_loop_min_clearance_m" in out:
            out["closed_loop_min_clearance_m"] = min(r["closed_loop_min_clearance_m"] for r in rounds)
    out["rounds"] = len(rounds)
    return {k: v for k, v in out.items() if not k.startswith("_")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=str, default=None, help="write results to this JSON file")
    ap.add_argument("--only", nargs="+", choices=SOLVERS, default=list(SOLVERS), help="solvers to run")
    ap.add_argument("--repeats", type=int, default=3, help="repeats per cold instance and round (>= 1)")
    ap.add_argument("--mpc-repeats", type=int, default=1, help="closed loops per MPC instance and round (>= 1)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="rounds, the peers interleaved within each (>= 1; default 3): on a host whose speed "
                         "drifts, every peer then samples every phase of the run")
    ap.add_argument("--instances", nargs="+", default=[i.name for i in INSTANCES],
                    choices=[i.name for i in INSTANCES])
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.mpc_repeats < 1 or args.rounds < 1:
        ap.error(f"--repeats, --mpc-repeats and --rounds must be >= 1, got {args.repeats}, {args.mpc_repeats}, "
                 f"{args.rounds}")

    started = _run_start()
    meta = {"python": sys.version.split()[0], "machine": platform.machine(), "processor": platform.processor(),
            "threads": "1 (OMP/OPENBLAS/MKL/NUMBA_NUM_THREADS=1)", "repeats": args.repeats,
            "mpc_repeats": args.mpc_repeats, "rounds": args.rounds, "skipped": {}}
    solvers = {}
    for name in args.only:
        cls = PEERS[name]
        if not cls.available():
            meta["skipped"][name] = f"not installed: {', '.join(cls.missing())}"
            print(f"[skip] {name}: {meta['skipped'][name]}", file=sys.stderr)
            continue
        try:
            s = cls()
        except ImportError as e:
            meta["skipped"][name] = f"not installed: {e}"
            print(f"[skip] {name}: {e}", file=sys.stderr)
            continue
        meta.update(s.check() or {})
        reason = s.skip_reason()
        if reason:
            meta["skipped"][name] = reason
            print(f"[skip] {name}: {reason}", file=sys.stderr)
            continue
        solvers[name] = s
    meta["versions"] = _versions()

    results = {}
    for inst in INSTANCES:
        if inst.name not in args.instances:
            continue
        results[inst.name] = {}
        runs = {name: [] for name, s in solvers.items() if s.handles(inst)}
        for _round in range(args.rounds):  # the peers interleaved: each round runs every peer once,
            names = list(runs)  # in an order rotated by one per round (no peer always first)
            for name in names[_round % len(names):] + names[:_round % len(names)] if names else []:
                s = solvers[name]
                t0 = time.perf_counter()
                try:
                    r = run_mpc(s, inst, args.mpc_repeats) if inst.mpc else run_cold(s, inst, args.repeats)
                except Exception as e:  # a peer failing must not kill the whole run; record it
                    results[inst.name][name] = {"error": f"round {_round + 1}: {type(e).__name__}: {e}"}
                    del runs[name]
                    continue
                runs[name].append(r)
                print(f"  {inst.name:9s} {name:10s} round {_round + 1} done in {time.perf_counter() - t0:6.1f} s",
                      file=sys.stderr)
        for name, rs in runs.items():
            results[inst.name][name] = merge_rounds(rs)

    comp = compare(results)
    print_table(results, comp)
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            meta.update(run_meta(started, **{k: v for k, v in meta.items() if k not in ("python", "machine")}))
            json.dump({"_meta": meta, "_comparison": comp, **results}, f, indent=2, default=float)
        print(f"wrote {args.json}")
    return 0


def _versions() -> dict:
    out = {"numpy": np.__version__}
    for mod, attr in (("casadi", "__version__"), ("crocoddyl", "__version__"), ("pinocchio", "__version__"),
                      ("numba", "__version__")):
        if mod in sys.modules:
            out[mod] = getattr(sys.modules[mod], attr, "?")
    try:
        from importlib.metadata import version
        out["mim-solvers"] = version("mim-solvers")
    except Exception:
        pass
    return out


def print_table(results: dict, comp: dict) -> None:
    hdr = f"{'instance':9s} {'solver':10s} {'cost':>11s} {'med ms':>8s} {'p95 ms':>8s} {'max ms':>8s} " \
          f"{'iters':>6s} {'viol':>9s}  status / side"
    print(hdr)
    print("-" * len(hdr))
    for inst, row in results.items():
        for name, r in row.items():
            if "error" in r:
                print(f"{inst:9s} {name:10s} ERROR {r['error']}")
                continue
            t = r["time_ms"]
            extra = r.get("status", "")
            if "status_counts" in r:
                extra = ",".join(f"{k}:{v}" for k, v in r["status_counts"].items())
            if "side" in r:
                extra += f" side={r['side']}"
            if "closed_loop_min_clearance_m" in r:
                extra += f" clear={r['closed_loop_min_clearance_m']:+.1e}"
            if "final_position_error_m" in r:
                extra += f" |p_end-p_ref|={r['final_position_error_m']:.1e}"
            print(f"{inst:9s} {name:10s} {r['cost']:11.6f} {t['median']:8.2f} {t['p95']:8.2f} {t['max']:8.2f} "
                  f"{r['iterations']:6.1f} {r['max_violation']:9.2e}  {extra}")
            if "tight" in r:
                tt = r["tight"]
                print(f"{'':9s} {'  th1e-9':10s} {tt['cost']:11.6f} {tt['time_ms']['median']:8.2f} "
                      f"{tt['time_ms']['p95']:8.2f} {tt['time_ms']['max']:8.2f} {tt['iterations']:6.1f}")
    print()
    print("ours / peer: median time ratio (< 1: ours faster), cost gap (ours - peer) / peer")
    for key, v in comp["ratios"].items():
        print(f"  {key:22s} time {v['time_median_ratio']:7.3f}   cost {v['cost_gap_rel']:+.2e}")
    print()
    print("targets:")
    for key, v in comp["targets"].items():
        vals = ", ".join(f"{k}={x:.4g}" if isinstance(x, float) else f"{k}={x}" for k, x in v.items() if k != "pass")
        print(f"  [{'PASS' if v['pass'] else 'FAIL'}] {key}: {vals}")


if __name__ == "__main__":
    sys.exit(main())
