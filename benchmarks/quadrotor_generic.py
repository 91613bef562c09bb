"""Scenario 1 (paper Fig. 6-8) through the generic path against the analytic path, in one run:
the same closed loop (``closed_loop.simulate``) with the default ``core.control.mpc.MpcController``
(``core.solver.ocp.QuadrotorOcp``, hand-written quadrotor kernels) and with
``core.control.generic_quadrotor.GenericQuadrotorController`` (``ManifoldOcp`` of the free body read from
``robots/quadrotor.urdf``, written-out free-body Jacobians). Prints, per controller, the largest
position difference between the two runs and the median / mean MPC solve time of each path.

    python benchmarks/quadrotor_generic.py [--fast] [--controllers vanilla-mpc,da-mpc]
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from dampc_drake.builtin_scenarios import SCENARIO1
from dampc_drake.closed_loop import simulate
from dampc_drake.core.control.generic_quadrotor import GenericQuadrotorController


def compare(scenario, controller: str) -> dict:
    ana = simulate(scenario, controller)
    gen = simulate(scenario, controller, controller_cls=GenericQuadrotorController)
    n = min(len(ana["t"]), len(gen["t"]))
    dp = np.abs(ana["x_real"][:n, :3] - gen["x_real"][:n, :3])
    ta, tg = np.asarray(ana["solve_time_s"]), np.asarray(gen["solve_time_s"])
    return {"controller": controller, "duration_s": float(scenario.duration), "mpc_hz": 1.0 / scenario.mpc_dt,
            "max_position_difference_m": float(dp.max()), "solves": int(ta.size),
            "analytic_solve_ms_median": 1e3 * float(np.median(ta)), "analytic_solve_ms_mean": 1e3 * float(ta.mean()),
            "generic_solve_ms_median": 1e3 * float(np.median(tg)), "generic_solve_ms_mean": 1e3 * float(tg.mean())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fast", action="store_true")
    ap.add_argument("--controllers", default="vanilla-mpc,da-mpc")
    a = ap.parse_args(argv)
    sc = SCENARIO1.fast() if a.fast else SCENARIO1
    rows = [compare(sc, c) for c in a.controllers.split(",")]
    print(json.dumps(rows, indent=2))
    return rows


if __name__ == "__main__":
    main()
