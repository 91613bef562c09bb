"""Microseconds per NDOB update: quadrotor (core, validated / unchecked, inside a Drake Simulator)
and the generic Euler-Lagrange version on Drake MultibodyPlants (cart-pole, acrobot).

Usage: python benchmarks/ndob.py [--n N] [--json PATH]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _meta  # noqa: E402

from dampc_drake.core.estimation.ndob import NdobParams, QuadrotorNdob, ndob_update_kernel
from dampc_drake.core.model.params import QuadrotorParams, hover_state


def _time(fn, n, repeats=5):
    fn()  # warm-up / JIT
    best = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(best)), float(np.min(best))


def bench_quadrotor(n):
    P = QuadrotorParams()
    obs = QuadrotorNdob(P, NdobParams())
    x_r = hover_state((0, 0, 1))
    x_r[7:] = [0.1, -0.2, 0.05, 0.3, -0.1, 0.2]
    x_n, d = obs.initial(x_r)
    u = np.full(4, P.hover_thrust)
    Kg, kp, dt = obs._Kg, obs._kp, obs.dt
    rows = [
        ("quadrotor: raw numba kernel", _time(lambda: ndob_update_kernel(x_n, d, x_r, u, dt, Kg, kp, *obs.arrays), n)),
        ("quadrotor: update_unchecked", _time(lambda: obs.update_unchecked(x_n, d, x_r, u), n)),
        ("quadrotor: update (validated)", _time(lambda: obs.update(x_n, d, x_r, u), n)),
    ]
    try:  # the Drake system's single compiled call per tick (checks, normalisation, update in place)
        from dampc_drake.core.estimation.ndob import ndob_tick_kernel
        s0 = np.concatenate([x_n, d])
        rows.append(("quadrotor: ndob_tick_kernel (one call per tick)",
                     _time(lambda: ndob_tick_kernel(s0.copy(), x_r.copy(), u, 1.0, *obs.kernel_args), n)))
    except ImportError:  # an older tree without it
        pass
    # inside a Drake Simulator (NdobSystem alone, inputs fixed): wall time per periodic update
    from pydrake.systems.analysis import Simulator

    from dampc_drake.systems.ndob_system import NdobSystem
    sys_ = NdobSystem(P, NdobParams(), initialize_from_plant=False)
    sim = Simulator(sys_)
    ctx = sim.get_mutable_context()
    sys_.set_initial_state(ctx, x_r)
    sys_.GetInputPort("plant_state").FixValue(ctx, x_r)
    sys_.GetInputPort("applied_input").FixValue(ctx, u)
    sim.AdvanceTo(0.01)
    steps = max(n // 5, 200)
    t0 = time.perf_counter()
    sim.AdvanceTo(0.01 + steps * 1e-3)
    us = (time.perf_counter() - t0) / steps * 1e6
    rows.append(("quadrotor: NdobSystem in Simulator (per tick)", (us, us)))
    return rows


def bench_generic(n):
    from pydrake.all import FindResourceOrThrow, MultibodyPlant, Parser

    from dampc_drake.core.estimation.ndob_generic import EulerLagrangeNdob
    from dampc_drake.systems.mbp_dynamics import MultibodyDynamics
    rows = []
    for name, res, K in [("cart-pole", "drake/examples/multibody/cart_pole/cart_pole.sdf", (100.0, 50.0)),
                         ("acrobot", "drake/examples/acrobot/Acrobot.urdf", (20.0, 20.0))]:
        plant = MultibodyPlant(0.0)
        Parser(plant).AddModels(FindResourceOrThrow(res))
        plant.Finalize()
        dyn = MultibodyDynamics(plant)
        for integ in ("euler", "rk4"):
            obs = EulerLagrangeNdob(dyn, NdobParams(K=K, kp=5.0), integrator=integ)
            x = np.array([0.1, 0.2, 0.3, -0.1])
            xn, d = obs.initial(x)
            u = np.zeros(obs.nu)
            rows.append((f"generic MBP {name} ({integ})", _time(lambda: obs.update(xn, d, x, u), max(n // 10, 200))))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=20000, help="updates per timing repeat")
    ap.add_argument("--json", type=str, default=None, help="write results to this JSON file")
    a = ap.parse_args()
    started = _meta.start()
    rows = bench_quadrotor(a.n) + bench_generic(a.n)
    print(f"{'case':48s} {'median us':>10s} {'min us':>10s}")
    for name, (med, mn) in rows:
        print(f"{name:48s} {med:10.2f} {mn:10.2f}")
    print("target: NdobSystem per tick in the Simulator <= 10 us (1 kHz at <= 1 % of real time)")
    if a.json:
        out = {"machine": platform.platform(), "python": platform.python_version(),
               "results": [{"case": nme, "median_us": med, "min_us": mn} for nme, (med, mn) in rows],
               "_meta": _meta.run_meta(started)}
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
