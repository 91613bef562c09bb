"""NDOB force-estimate RMSE against the translational one-step gain, for three sensor-noise levels.

Plant: the nominal model (RK4, 1 kHz) hovering open loop under scenario 2's world force
d(t) = [1.2 + 0.15 sin(0.4 pi t), 0.5 + 0.2 sin(2 pi t), 2 + 0.4 sin(pi t)] N. Sensors and the
estimator are those of the realistic loop (``dampc_drake/core/estimation/state_estimator.py``) with every noise
level scaled by 0.3, 1 (the defaults of ``dampc_drake/realism.py``) and 3. The NDOB runs on the
estimated state with rotational gains from ``core.estimation.ndob.design_gains`` and translational one-step
gains g = dt (K + 1/gamma^2) / m swept over [1e-3, 1]; RMSE of the world force estimate over
t in [1, 4] s. The gains the rule picks for each level are marked.

Usage: python benchmarks/observer_gain.py [--json PATH] [--figure PATH]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dampc_drake.closed_loop import _gain_design, make_estimator, sensor_figures
from dampc_drake.core.estimation import state_estimator as E
from dampc_drake.core.estimation.ndob import NdobParams, QuadrotorNdob
from dampc_drake.core.model.params import QuadrotorParams, hover_state
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.realism import Realism

DT = 1e-3
T_END, T_SKIP = 4.0, 1.0


def disturbance(t):
    return np.array([1.2 + 0.15 * np.sin(0.4 * np.pi * t), 0.5 + 0.2 * np.sin(2 * np.pi * t),
                     2.0 + 0.4 * np.sin(np.pi * t), 0.0, 0.0, 0.0])


def run(realism, ndob: NdobParams, seed=0):
    P = QuadrotorParams()
    f = sensor_figures(realism)
    est = make_estimator(realism, DT, P)
    model = QuadrotorModel(P)
    obs = QuadrotorNdob(P, ndob)
    x = hover_state((0, 0, 1.0))
    u = np.full(4, P.hover_thrust)
    b = E.normals(seed, E.STREAM_BIAS, 0, 6)
    bg, ba = f["gyro_bias_std"] * b[:3], f["accel_bias_std"] * b[3:]
    gs, as_ = f["gyro_noise_density"] / np.sqrt(DT), f["accel_noise_density"] / np.sqrt(DT)
    ncap = int(round(f["mocap_period"] / DT))
    p0, q0 = E.mocap_measure(x, f["position_std"], f["attitude_std"], E.normals(seed, E.STREAM_MOCAP, 0, 6))
    s = est.initial(p0, q0, x[10:13] + bg)
    xn, d = obs.initial(est.estimate(s))
    seq, mp, mq = 0, p0, q0
    err = []
    for k in range(1, int(T_END / DT) + 1):
        t = k * DT
        xp = x
        x = model.step(x, u, DT, d_W=disturbance(t - DT))
        gy, ac = E.imu_measure(xp, x, DT, P.gravity, bg, ba, gs, as_, E.normals(seed, E.STREAM_IMU, k, 6))
        if k % ncap == 0:
            seq += 1
            mp, mq = E.mocap_measure(x, f["position_std"], f["attitude_std"], E.normals(seed, E.STREAM_MOCAP, seq, 6))
        s = est.update(s, gy, ac, mp, mq, seq)
        xh = est.estimate(s)
        xh[3:7] /= np.linalg.norm(xh[3:7])
        xn, d = obs.update_unchecked(xn, d, xh, u)
        if t >= T_SKIP:
            err.append(obs.estimate_world(d, xn)[:3] - disturbance(t - DT)[:3])
    return float(np.sqrt(np.mean(np.sum(np.array(err) ** 2, axis=1))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/observer_gain.json"))
    ap.add_argument("--figure", type=Path, default=Path("docs/figures/ndob_gain_rmse.png"))
    args = ap.parse_args(argv)
    P = QuadrotorParams()
    m = P.mass
    gains = np.logspace(-3, 0, 13)
    out = {"gains": gains.tolist(), "levels": {}}
    for level in (0.3, 1.0, 3.0):
        r = Realism(noise_scale=level)
        design = _gain_design(r, DT, DT, P)
        base = design.ndob
        rows = []
        for g in gains:
            Kg = g * m / DT
            K = list(base.K)
            K[0:3] = [max(Kg - 1.0 / base.gamma2, 1e-6)] * 3
            rows.append(run(r, NdobParams(K=tuple(K), kp=base.kp, gamma2=base.gamma2, dt=DT)))
        rule = run(r, base)
        out["levels"][str(level)] = {"rmse_N": rows, "rule_gain": float(design.one_step_gain[0]), "rule_rmse_N": rule,
                                     "rule_bandwidth_hz": float(design.bandwidth_hz[0])}
        print(f"noise x{level:g}: rule g = {design.one_step_gain[0]:.4f} ({design.bandwidth_hz[0]:.1f} Hz), "
              f"RMSE {rule:.3f} N; sweep min {min(rows):.3f} N at g = {gains[int(np.argmin(rows))]:.4f}")
    # the ideal loop's K = 3000 (g = 1.40) is unstable-to-noise: report it too at the default level
    out["paper_gain_rmse_N_default_noise"] = run(Realism(), NdobParams(gamma2=0.02, dt=DT))
    print(f"paper gains (K = 3000, g = 1.40) at default noise: RMSE {out['paper_gain_rmse_N_default_noise']:.3f} N")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for level, row in out["levels"].items():
        line, = ax.loglog(gains, row["rmse_N"], "o-", label=f"noise x{level}")
        ax.loglog([row["rule_gain"]], [row["rule_rmse_N"]], "*", ms=14, color=line.get_color())
    ax.set_xlabel("translational one-step gain g = dt (K + 1/gamma^2) / m")
    ax.set_ylabel("force estimate RMSE [N]")
    ax.set_title("NDOB on the estimated state (stars: gain rule)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(args.figure, dpi=120)
    print(f"wrote {args.json}, {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
