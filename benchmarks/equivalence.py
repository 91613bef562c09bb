"""Bit-for-bit check of a performance change: the MPC outputs of this tree against a git ref.

Dumps, with the working tree and with ``--base`` (exported by ``git archive`` to a temporary
directory and imported from there), the results of:

* the cold instances B1, B2, B2-cross, B3 of ``benchmarks/solver.py`` (inputs, states, cost,
  iterations, KKT error, barrier parameter);
* B4, B4-obs, B4-obs-seg as 60-step receding horizons (every plan, cost and iteration count);
* ``core.control.mpc.MpcController`` ticks (vanilla and DA-MPC, body and world held frame, a sphere and a
  pillar, a start inside the tightened margin so that the infeasible-start relaxation is used):
  cost, iterations, fallback and cold-restart flags, input and prediction of every tick;
* with ``--closed``: the ``--fast`` closed loops of scenarios 1 and 3 (vanilla and DA-MPC): every
  logged signal except wall times (states, inputs, estimates, predictions, solver status and
  iterations);

and compares every array exactly (NaN equal to NaN). Exit status 1 when any array differs.

Usage: python benchmarks/equivalence.py [--base REF] [--closed]

Give the branch's merge base as ``REF`` (``git merge-base main HEAD``) when main has moved on,
so that only this branch's changes are compared.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def dump(out: str, closed: bool) -> None:
    sys.path.insert(0, os.environ.get("EQ_BENCH_DIR", str(Path(__file__).resolve().parent)))
    from solver import DT, INSTANCES, MPC_DT, OURS_COLD, OURS_MPC, OURS_MU_FLOOR

    from dampc_drake.core.solver.ipddp import IpddpSolver
    from dampc_drake.core.control.mpc import MpcController, MpcSettings
    from dampc_drake.core.solver.ocp import ObstacleConstraint
    from dampc_drake.core.model.params import QuadrotorParams, hover_state
    from dampc_drake.core.model.quadrotor import QuadrotorModel
    from dampc_drake.core.solver.warmstart import shifted_warm_start

    res_all = {}
    cold, mpc = IpddpSolver(OURS_COLD), IpddpSolver(OURS_MPC)
    P = QuadrotorParams()
    mdl = QuadrotorModel(P)
    for inst in INSTANCES:
        if not inst.mpc:
            r = cold.solve(inst.ocp())
            res_all[inst.name + "_U"], res_all[inst.name + "_X"] = r.U, r.X
            res_all[inst.name + "_meta"] = np.array([r.cost, r.iterations, r.kkt_error, r.mu])
            continue
        res, x, Us, meta = cold.solve(inst.ocp()), inst.x0.copy(), [], []
        for _ in range(60):
            res = mpc.solve(inst.ocp(x), warm=shifted_warm_start(res, MPC_DT, DT, mu_floor=OURS_MU_FLOOR))
            Us.append(res.U)
            meta.append([res.cost, res.iterations, res.kkt_error, res.mu])
            x = mdl.step(x, np.clip(res.U[0], P.u_min, P.u_max), MPC_DT)
        res_all[inst.name + "_U"], res_all[inst.name + "_meta"] = np.array(Us), np.array(meta)

    class Ref:
        def value(self, t):
            return np.array([1.5 * np.sin(t), 0.3 * t, 1.0])

        def velocity(self, t):
            return np.array([1.5 * np.cos(t), 0.3, 0.0])

    d = np.array([0.5, -0.3, 0.2, 0.01, -0.02, 0.0])
    for mode in ("vanilla", "da"):
        for frame in ("body", "world"):
            S = MpcSettings(mode=mode, held_frame=frame, tightening=0.05 if mode == "da" else 0.0,
                            obstacles=(ObstacleConstraint("sphere", (0.6, 0.05, 1.0), 0.3),
                                       ObstacleConstraint("cylinder", (1.5, 0.4, 0.0), 0.2)))
            c = MpcController(S, Ref(), P)
            x = hover_state((0.35, 0.0, 1.0))  # inside the tightened sphere
            st = c.initial_plan(x)
            w, rows = st.warm, []
            for k in range(80):
                st = c.step(x, 0.002 * k, w, last_u=st.u, d_hat_B=d if mode == "da" else None)
                w = st.warm
                rows.append([st.cost, st.iterations, float(st.fallback), float(st.cold_restart), *st.u, *st.x_pred])
                x = mdl.step(x, st.u, S.period)
            res_all[f"ctl_{mode}_{frame}"] = np.array(rows)
    if closed:
        from dampc_drake.builtin_scenarios import BUILTIN
        from dampc_drake.closed_loop import simulate

        for name in ("scenario1", "scenario3"):
            for ctl in ("vanilla-mpc", "da-mpc"):
                for key, v in simulate(BUILTIN[name].fast(), ctl).items():
                    a = None if isinstance(v, dict) else np.asarray(v)
                    if a is not None and a.dtype.kind in "fiub" and "solve_time" not in key and "wall" not in key:
                        res_all[f"cl_{name}_{ctl}_{key}"] = a
    np.savez(out, **res_all)


def compare(a_path, b_path) -> int:
    a, b = np.load(a_path), np.load(b_path)
    if set(a) != set(b):
        print("different keys:", sorted(set(a) ^ set(b)))
        return 1
    bad = [k for k in sorted(a) if a[k].shape != b[k].shape or not np.array_equal(a[k], b[k], equal_nan=True)]
    for k in bad:
        diff = np.nanmax(np.abs(a[k] - b[k])) if a[k].shape == b[k].shape else "shape"
        print(f"DIFF {k}: {diff}")
    print(f"{len(a) - len(bad)}/{len(a)} arrays bit-for-bit equal")
    return 1 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="main", help="git ref to compare with (default main)")
    ap.add_argument("--closed", action="store_true", help="also the --fast closed loops of scenarios 1 and 3")
    ap.add_argument("--dump", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.dump:
        dump(args.dump, args.closed)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        base.mkdir()
        archive = subprocess.run(["git", "archive", args.base], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
        extra = ["--closed"] if args.closed else []
        me = str(Path(__file__).resolve())
        for tag, root in (("base", base), ("ours", ROOT)):
            env = dict(os.environ, PYTHONPATH=str(root), EQ_BENCH_DIR=str(root / "benchmarks"))
            subprocess.run([sys.executable, me, "--dump", str(Path(tmp) / f"{tag}.npz"), *extra], env=env, check=True,
                           cwd=str(root))
        return compare(Path(tmp) / "base.npz", Path(tmp) / "ours.npz")


if __name__ == "__main__":
    sys.exit(main())
