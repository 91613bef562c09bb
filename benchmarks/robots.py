"""Generic-robot benchmark: derivative options, warm MPC step, closed loop vs real time, and the
quadrotor through the generic path against the analytic path.

    python benchmarks/robots.py [--json PATH] [--quick]

* derivatives: us per continuous-dynamics Jacobian (x_dot, Fx, Fu) at one state: the analytic
  Jacobian generated from Drake's symbolic derivatives (``models.mbp_model.euclidean_jacobian_source``,
  what the MPC uses), the complex step through the generated f, central finite differences of
  Drake float evaluations, Drake ``AutoDiffXd`` (M and h only).
* warm MPC step (``core.control.robot_mpc.RobotMpc``, 100 Hz, a 1 s horizon as the robot scenarios:
  N = 20, 25, 50 knots of 1/N s; N = 25 is the scenarios' 25 x 0.04 s): median / p95 solve time,
  mean iterations and time per iteration over 300 ticks of the model's own 1 kHz RK4 loop,
  with the analytic Jacobians and with the complex-step ones, the two interleaved tick by tick
  in this process (same states: the first model's plan is applied, the second solves the same
  problem from its own warm start).
* closed loop: wall / simulated time of the robot scenarios (MPC 100 Hz, plant 1 kHz, DA-MPC's
  NDOB 1 kHz) with ``robot_closed_loop.simulate_robot``, compilation excluded.

Wall times depend on the load of the machine: the JSON records it (``_meta``).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _meta import run_meta, start as _run_start  # noqa: E402


def _t(fn, n):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e6


def derivative_options(spec, n=2000):
    """us per continuous-dynamics Jacobian at the robot's x0 (module docstring)."""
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

    return {"analytic_codegen_us": _t(lambda: m.continuous_jacobians(x, u, d), n),
            "complex_step_codegen_us": _t(lambda: m.complex_step_jacobians(x, u, d), n),
            "drake_central_fd_us": _t(fd, n // 10), "drake_autodiff_M_h_only_us": _t(ad, n // 10)}


def warm_mpc_ab(spec, model_cs, N, horizon=1.0, period=0.01, ticks=300):
    """Warm MPC step with the analytic (A) and the complex-step (B) Jacobians, interleaved."""
    from dampc_drake.core.control.robot_mpc import RobotMpc, RobotMpcSettings
    S = RobotMpcSettings(N=N, knot_dt=horizon / N, period=period)
    mpcs = {"analytic": RobotMpc(spec.model, S, spec.x_ref, spec.Q, spec.R, spec.QN),
            "complex_step": RobotMpc(model_cs, S, spec.x_ref, spec.Q, spec.R, spec.QN)}
    x = spec.x0.copy()
    warm = {k: None for k in mpcs}
    last = {k: np.zeros(spec.model.nu) for k in mpcs}
    times = {k: [] for k in mpcs}
    iters = {k: [] for k in mpcs}
    du = 0.0
    for k in range(ticks):
        order = list(mpcs) if k % 2 == 0 else list(mpcs)[::-1]
        for name in order:
            last[name], warm[name], code, it, st = mpcs[name].step(x, warm[name], last[name])
            if k > 0:
                times[name].append(st * 1e3)
                iters[name].append(it)
        du = max(du, float(np.max(np.abs(last["analytic"] - last["complex_step"]))))
        for _ in range(int(round(period / 1e-3))):
            x = spec.model.step(x, last["analytic"], 1e-3)
    out = {"N": N, "knot_dt": S.knot_dt}
    for name in mpcs:
        out[name] = {"median_ms": float(np.median(times[name])), "p95_ms": float(np.percentile(times[name], 95)),
                     "mean_iterations": float(np.mean(iters[name])),
                     "ms_per_iteration": float(np.sum(times[name]) / max(1, np.sum(iters[name])))}
    out["ratio_complex_step_over_analytic"] = out["complex_step"]["median_ms"] / out["analytic"]["median_ms"]
    out["max_input_difference"] = du
    return out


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
    ts = {"analytic": [], "generic": []}
    res = {}
    for name, ocp in (("analytic", qo), ("generic", go)):
        res[name] = s.solve(ocp)
    for _ in range(5):  # interleaved
        for name, ocp in (("analytic", qo), ("generic", go)):
            ts[name].append(s.solve(ocp).solve_time_s)
    return {name: {"cold_B1_solve_ms": float(np.median(ts[name]) * 1e3), "iterations": res[name].iterations,
                   "cost": res[name].cost} for name in ts}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", metavar="PATH", help="write the results here (e.g. benchmarks/results/robots.json)")
    ap.add_argument("--quick", action="store_true", help="fewer ticks, 1 s closed loops (a smoke run)")
    args = ap.parse_args()
    started = _run_start()
    from dampc_drake import builtin_scenarios
    from dampc_drake.models.mbp_model import euclidean_model
    from dampc_drake.robot_closed_loop import simulate_robot
    from dampc_drake.robots.catalog import BUILTIN_DEFAULTS
    from dampc_drake.robots.robot_spec import resolve
    ticks = 60 if args.quick else 300
    res = {}
    for name in ("cart_pole", "acrobot"):
        sc = builtin_scenarios.get(f"{name}_constant")
        spec = resolve(sc.robot)
        model_cs = euclidean_model(spec.plant, spec.model.u_lo, spec.model.u_hi,
                                   BUILTIN_DEFAULTS[name]["actuated_joints"], name=name, jacobians="complex_step")
        row = {"derivatives": derivative_options(spec, 500 if args.quick else 2000)}
        warm_mpc_ab(spec, model_cs, 20, ticks=20)  # compile
        row["warm_mpc"] = [warm_mpc_ab(spec, model_cs, N, ticks=ticks) for N in (20, 25, 50)]
        dur = 1.0 if args.quick else sc.duration
        for c in ("vanilla-mpc", "da-mpc"):
            simulate_robot(sc.with_duration(0.2), c, spec)  # compile
            log = simulate_robot(sc.with_duration(dur), c, spec)
            row[f"closed_loop_{c}_wall_over_sim"] = log["wall_time_s"] / dur
        row["closed_loop_rates_hz"] = {"mpc": 1.0 / sc.mpc_dt, "plant": 1.0 / sc.plant_dt, "ndob": 1.0 / sc.ndob_dt}
        res[name] = row
        print(name, json.dumps(row, indent=1), flush=True)
    res["quadrotor"] = quadrotor_paths()
    print("quadrotor", json.dumps(res["quadrotor"], indent=1))
    print(f"load average {os.getloadavg()}")
    if args.json:
        p = Path(args.json)
        p.write_text(json.dumps({"_meta": run_meta(started), **res}, indent=2) + "\n")
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
