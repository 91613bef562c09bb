"""Benchmark: nominal model step / Jacobians, and plant simulation speed.

    python benchmarks/model.py [--json PATH] [--sim-seconds 10]

Rows: microseconds per RK4 step (QuadrotorModel.step, Python wrapper, and the raw compiled kernel),
per step Jacobian (step_jac per knot; linearize batched over 20 knots, per call and per knot), and
wall seconds per simulated second for MujocoQuadrotor / DrakeQuadrotor (discrete 1 ms and
continuous) alone in a Drake Simulator with a constant hover-thrust source.
"""
from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dampc_drake.core.model import quadrotor as qm
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.systems.plants import make_plant, set_plant_state


def _time_us(fn, n, repeat=5):
    fn()  # warm-up / JIT
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def bench_model():
    params = QuadrotorParams()
    model = qm.QuadrotorModel(params)
    arr = model.arrays
    rng = np.random.default_rng(0)
    x = hover_state((0.0, 0.0, 1.0))
    x[10:] = [0.3, -0.2, 0.1]
    u = rng.uniform(4.0, 7.0, 4)
    z6 = np.zeros(6)
    dt, N = 0.05, 20
    U = rng.uniform(4.0, 7.0, (N, 4))
    X = model.rollout(x, U, dt)
    rows = {}
    rows["step (QuadrotorModel.step) [us]"] = _time_us(lambda: model.step(x, u, dt), 20000)
    rows["step (raw kernel) [us]"] = _time_us(lambda: qm.step(x, u, z6, z6, dt, *arr), 20000)
    rows["step_jac per knot (QuadrotorModel) [us]"] = _time_us(lambda: model.step_jac(x, u, dt), 5000)
    rows["step_jac per knot (raw kernel) [us]"] = _time_us(lambda: qm.step_jac(x, u, z6, z6, dt, *arr), 5000)
    t_lin = _time_us(lambda: qm.linearize(X, U, z6, z6, dt, *arr), 2000)
    rows["linearize, 20 knots batched [us]"] = t_lin
    rows["linearize, per knot [us]"] = t_lin / N
    rows["rollout, 20 knots [us]"] = _time_us(lambda: qm.rollout(x, U, z6, z6, dt, *arr), 5000)
    return rows


def bench_plant(kind, time_step, sim_seconds):
    params = QuadrotorParams()
    b = DiagramBuilder()
    plant = b.AddSystem(make_plant(kind, params, time_step))
    src = b.AddSystem(ConstantVectorSource(np.full(4, params.hover_thrust)))
    b.Connect(src.get_output_port(), plant.GetInputPort("rotor_thrust"))
    diagram = b.Build()
    sim = Simulator(diagram)
    set_plant_state(plant, sim.get_mutable_context(), hover_state((0.0, 0.0, 1.0)))
    sim.Initialize()
    sim.AdvanceTo(0.01)  # warm-up
    t0 = time.perf_counter()
    sim.AdvanceTo(0.01 + sim_seconds)
    return (time.perf_counter() - t0) / sim_seconds


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", metavar="PATH", help="write results as JSON")
    ap.add_argument("--sim-seconds", type=float, default=10.0, help="simulated seconds per plant run")
    args = ap.parse_args(argv)
    rows = bench_model()
    plants = {
        "MujocoQuadrotor 1 kHz [wall s / sim s]": ("mujoco", 1e-3),
        "DrakeQuadrotor discrete 1 kHz [wall s / sim s]": ("drake", 1e-3),
        "DrakeQuadrotor continuous (RK3 default) [wall s / sim s]": ("drake", 0.0),
    }
    for name, (kind, ts) in plants.items():
        rows[name] = bench_plant(kind, ts, args.sim_seconds)
    width = max(map(len, rows))
    print(f"{'quantity':<{width}}  value")
    print("-" * (width + 12))
    for k, v in rows.items():
        print(f"{k:<{width}}  {v:10.4g}")
    if args.json:
        meta = {"python": platform.python_version(), "machine": platform.machine(),
                "processor": platform.processor(), "sim_seconds": args.sim_seconds}
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "results": rows}, f, indent=2)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
