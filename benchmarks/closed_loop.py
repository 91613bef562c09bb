"""Wall seconds per simulated second of the full closed-loop Diagram, per controller, with a split.

Runs scenario 1 (MuJoCo 1 kHz, NDOB 1 kHz, MPC 500 Hz: the paper's default rates) for each
controller and reports:

* ``rtf``: wall / simulated seconds of the whole Diagram (target for DA-MPC: <= 1.0);
* ``solver``: the IP-DDP wall time summed over all MPC solves (from the solver_stats log);
* ``plant``, ``observer``, ``l1``: the same plant / NDOB / L1 system alone in a Simulator with
  constant inputs, at the same rate, for the same simulated time;
* ``framework``: the rest (Drake event dispatch, port evaluation, the MPC system's Python code
  around the solve, logging).

With ``--realistic`` every run uses the realistic loop (``dampc_drake/realism.py`` defaults:
sensors, Kalman estimator, rotor lag, 2 ms latency) and the table gains an ``estimator`` column:
motion capture + IMU + state estimator alone (constant plant state) at the same rates, also given
per estimator tick in microseconds.

Usage: python benchmarks/closed_loop.py [--duration S] [--realistic] [--json PATH]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402
from pydrake.systems.primitives import ConstantVectorSource  # noqa: E402

from dampc_drake.builtin_scenarios import SCENARIO1  # noqa: E402
from dampc_drake.closed_loop import ndob_params_for, simulate  # noqa: E402
from dampc_drake.core.control.l1 import L1Params  # noqa: E402
from dampc_drake.core.model.params import QuadrotorParams, hover_state  # noqa: E402
from dampc_drake.realism import REALISTIC  # noqa: E402
from dampc_drake.systems.l1_system import L1AugmentationSystem  # noqa: E402
from dampc_drake.systems.mujoco_plant import MujocoQuadrotor  # noqa: E402
from dampc_drake.systems.ndob_system import NdobSystem  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _meta  # noqa: E402


def _alone(system_factory, inputs, duration):
    _alone_once(system_factory, inputs, 0.02)  # compile numba kernels / warm caches first
    return _alone_once(system_factory, inputs, duration)


def _alone_once(system_factory, inputs, duration):
    b = DiagramBuilder()
    sys_ = b.AddSystem(system_factory())
    for name, value in inputs.items():
        src = b.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        b.Connect(src.get_output_port(0), sys_.GetInputPort(name))
    sim = Simulator(b.Build())
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(duration)
    return time.perf_counter() - t0


def _estimation_alone(sc, P, x0, duration):
    """Wall time of the sensors and the estimator alone on a constant plant state."""
    from dampc_drake.closed_loop import make_estimator, sensor_figures
    from dampc_drake.systems.realism_systems import ImuSensor, MocapSensor, StateEstimatorSystem

    def once(T):
        r, dt = sc.realism, sc.plant_dt
        f = sensor_figures(r)
        b = DiagramBuilder()
        src = b.AddSystem(ConstantVectorSource(np.asarray(x0, float)))
        mocap = b.AddSystem(MocapSensor(r.seed, f["mocap_period"], f["position_std"], f["attitude_std"], 0.05 * dt))
        imu = b.AddSystem(ImuSensor(r.seed, dt, f, P.gravity, 0.05 * dt))
        est = b.AddSystem(StateEstimatorSystem(make_estimator(r, dt, P), 0.1 * dt))
        b.Connect(src.get_output_port(0), mocap.GetInputPort("plant_state"))
        b.Connect(src.get_output_port(0), imu.GetInputPort("plant_state"))
        b.Connect(imu.GetOutputPort("imu"), est.GetInputPort("imu"))
        b.Connect(mocap.GetOutputPort("pose"), est.GetInputPort("pose"))
        d = b.Build()
        sim = Simulator(d)
        ctx = sim.get_mutable_context()
        pose = mocap.set_initial(mocap.GetMyMutableContextFromRoot(ctx), x0)
        first = imu.set_initial(imu.GetMyMutableContextFromRoot(ctx), x0)
        est.set_initial(est.GetMyMutableContextFromRoot(ctx), pose, first)
        sim.Initialize()
        t0 = time.perf_counter()
        sim.AdvanceTo(T)
        return time.perf_counter() - t0

    once(0.02)
    return once(duration)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=8.0, help="simulated seconds per run (default 8)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--realistic", action="store_true", help="realistic loop (sensors, estimator, lag, latency)")
    args = ap.parse_args(argv)
    if not (np.isfinite(args.duration) and args.duration > 0):
        print(f"closed_loop.py: --duration must be > 0, got {args.duration}", file=sys.stderr)
        return 2
    started = _meta.start()
    D = args.duration
    sc = SCENARIO1.with_duration(D)
    if args.realistic:
        sc = sc.replace(realism=REALISTIC)
    P = QuadrotorParams()
    x0 = hover_state(sc.p0)
    hover = np.full(4, P.hover_thrust)
    plant_s = _alone(lambda: MujocoQuadrotor(P, sc.plant_dt, x0), {"rotor_thrust": hover, "disturbance_wrench": np.zeros(6)}, D)
    est_s = _estimation_alone(sc, P, x0, D) if args.realistic else 0.0
    ndob_s = _alone(lambda: NdobSystem(P, ndob_params_for(sc), initialize_from_plant=True, offset=0.25 * sc.plant_dt),
                    {"plant_state": x0, "applied_input": hover}, D)
    l1_s = _alone(lambda: L1AugmentationSystem(P, L1Params(), initial_state=x0, offset=0.75 * sc.plant_dt),
                  {"plant_state": x0, "mpc_input": hover}, D)
    simulate(sc.replace(duration=0.05, disturbance_intervals=()), "da-mpc")  # warm numba caches
    report = {"scenario": sc.name, "realistic": bool(args.realistic), "simulated_s": D,
              "estimator_us_per_tick": est_s / (D / sc.plant_dt) * 1e6, "rates_hz": {"plant": 1 / sc.plant_dt, "ndob": 1 / sc.ndob_dt,
                                                                  "mpc": 1 / sc.mpc_dt}, "controllers": {}}
    print(f"{'controller':12s} {'wall/sim':>9s} {'solver':>8s} {'plant':>8s} {'observer':>9s} {'L1':>7s} "
          f"{'framework':>10s}   solve ms median/p95/max")
    for ctrl in ("vanilla-mpc", "l1-nmpc", "da-mpc"):
        log = simulate(sc, ctrl)
        wall = log["wall_time_s"]
        solver = float(np.sum(log["solve_time_s"]))
        obs = ndob_s if ctrl == "da-mpc" else 0.0
        l1 = l1_s if ctrl == "l1-nmpc" else 0.0
        frame = wall - solver - plant_s - obs - l1 - est_s
        st = np.asarray(log["solve_time_s"]) * 1e3
        row = {"rtf": wall / D, "wall_s": wall,
               "split_wall_per_sim_s": {"solver": solver / D, "plant": plant_s / D, "observer": obs / D,
                                        "l1": l1 / D, "estimator": est_s / D, "framework": frame / D},
               "solve_time_ms": {"median": float(np.median(st)), "p95": float(np.percentile(st, 95)),
                                 "max": float(np.max(st))},
               "solves": int(st.size)}
        report["controllers"][ctrl] = row
        sp = row["split_wall_per_sim_s"]
        print(f"{ctrl:12s} {row['rtf']:9.3f} {sp['solver']:8.3f} {sp['plant']:8.3f} {sp['observer']:9.3f} "
              f"{sp['l1']:7.3f} {sp['framework']:10.3f}   {row['solve_time_ms']['median']:.2f}/"
              f"{row['solve_time_ms']['p95']:.2f}/{row['solve_time_ms']['max']:.2f}")
    if args.realistic:
        print(f"estimator (mocap + IMU + Kalman, alone): {est_s / D:.3f} wall s per simulated s, "
              f"{report['estimator_us_per_tick']:.1f} us per {sc.plant_dt * 1e3:g} ms tick")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        report["_meta"] = _meta.run_meta(started)
        args.json.write_text(json.dumps(report, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
