"""Generic-robot benchmark: derivative options, warm MPC step, closed loop vs real time, and the
quadrotor through the generic path against the analytic path.

    python benchmarks/robots.py [--json]   (JSON into benchmarks/results/robots.json)
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def _t(fn, n):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e6


def derivative_options(spec):
    """us per continuous-dynamics Jacobian (x_dot, Fx, Fu) at one state: complex step through the
    generated code, central finite differences of Drake float evaluations, Drake AutoDiffXd."""
    from pydrake.autodiffutils import InitializeAutoDiff, ExtractGradient
    m, plant = spec.model, spec.plant
    nq = plant.num_positions()
    x, u, d = np.array(spec.x0, float), np.zeros(m.nu), np.zeros(m.nd)
    ctx = plant.CreateDefaultContext()
    B = spec.B

    def f_drake(xx, uu):
        plant.SetPositionsAndVelocities(ctx, xx)
        M = plant.CalcMassMatrix(ctx)
        h = B @ uu - plant.CalcBiasTerm(ctx) + plant.CalcGravityGeneralizedForces(ctx)
        return np.concatenate([xx[nq:], np.linalg.solve(M, h)])

    def fd():
        z = np.concatenate([x, u]); eps = 1e-6
        for j in range(z.size):
            e = np.zeros(z.size); e[j] = eps
            f_drake((z + e)[:m.nx], (z + e)[m.nx:]); f_drake((z - e)[:m.nx], (z - e)[m.nx:])

    pad = plant.ToAutoDiffXd()
    cad = pad.CreateDefaultContext()

    def ad():
        z = InitializeAutoDiff(np.concatenate([x, u]))
        pad.SetPositionsAndVelocities(cad, z[:m.nx, 0])
        M = pad.CalcMassMatrix(cad)
        h = B @ z[m.nx:, 0] - pad.CalcBiasTerm(cad) + pad.CalcGravityGeneralizedForces(cad)
        ExtractGradient(M.ravel()); ExtractGradient(h)  # the solve would follow in float arithmetic

    return {"complex_step_codegen_us": _t(lambda: m.continuous_jacobians(x, u, d), 2000),
            "drake_central_fd_us": _t(fd, 200), "drake_autodiff_M_h_only_us": _t(ad, 200)}


def warm_mpc(spec, N=25, dt=0.04, period=0.01, ticks=300):
    from dampc_drake.core.control.robot_mpc import RobotMpc, RobotMpcSettings
    mpc = RobotMpc(spec.model, RobotMpcSettings(N=N, knot_dt=dt, period=period), spec.x_ref, spec.Q, spec.R, spec.QN)
    x, warm, u = spec.x0.copy(), None, np.zeros(spec.model.nu)
    times = []
    for k in range(ticks):
        u, warm, code, it, st = mpc.step(x, warm, u)
        if k > 0:
            times.append(st * 1e3)
        for _ in range(int(round(period / 1e-3))):
            x = spec.model.step(x, u, 1e-3)
    return {"N": N, "median_ms": float(np.median(times)), "p95_ms": float(np.percentile(times, 95))}


def quadrotor_paths():
    from dampc_drake.core.solver.generic_ocp import ManifoldOcp, QuadrotorTrackingCost
    from dampc_drake.core.solver.ipddp import IpddpSolver
    from dampc_drake.core.solver.ocp import QuadrotorOcp
    from dampc_drake.core.model.params import QuadrotorParams, hover_state
    from dampc_drake.models.mbp_model import free_body_model, load_plant
    from dampc_drake.robots.catalog import QUADROTOR_URDF
    P = QuadrotorParams()
    m = free_body_model(load_plant(QUADROTOR_URDF), P.allocation, np.full(4, P.u_min), np.full(4, P.u_max))
    qo = QuadrotorOcp(x0=hover_state((1.0, 0.0, 1.0)), p_ref=np.array([0.0, 0.0, 0.5]))
    go = ManifoldOcp(m, qo.x0, qo.N, qo.dt, QuadrotorTrackingCost(qo.p_ref, qo.v_ref, qo.u_ref, qo.weights, qo.N, qo.dt),
                     u_guess=qo.hover_guess())
    s = IpddpSolver()
    out = {}
    for name, ocp in (("analytic", qo), ("generic", go)):
        s.solve(ocp)
        ts = [s.solve(ocp).solve_time_s for _ in range(5)]
        r = s.solve(ocp)
        out[name] = {"cold_B1_solve_ms": float(np.median(ts) * 1e3), "iterations": r.iterations, "cost": r.cost}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from dampc_drake import builtin_scenarios
    from dampc_drake.robot_closed_loop import simulate_robot
    from dampc_drake.robots.robot_spec import resolve
    res = {}
    for name in ("cart_pole", "acrobot"):
        sc = builtin_scenarios.get(f"{name}_constant")
        spec = resolve(sc.robot)
        row = {"derivatives": derivative_options(spec), "warm_mpc": warm_mpc(spec)}
        for c in ("vanilla-mpc", "da-mpc"):
            simulate_robot(sc.with_duration(0.2), c, spec)  # compile
            log = simulate_robot(sc, c, spec)
            row[f"closed_loop_{c}_wall_over_sim"] = log["wall_time_s"] / sc.duration
        res[name] = row
        print(name, json.dumps(row, indent=1))
    res["quadrotor"] = quadrotor_paths()
    print("quadrotor", json.dumps(res["quadrotor"], indent=1))
    if args.json:
        p = Path(__file__).with_name("results") / "robots.json"
        p.write_text(json.dumps(res, indent=2) + "\n")
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
