"""Regression tests for the realistic-loop loss of the vehicle in scenario 3 (``core.control.mpc``,
"Recovery": a capped solve is applied only when acceptably converged).

Under realism (``dampc_drake/realism.py``) the eq. 45 radius is 0.65 m, the two tightened spheres of
scenario 3 overlap, and the held NDOB estimate (eq. 37b) changes from tick to tick by its noise, so
the warm start's rollout starts centimetres inside the tightened margin and the IP-DDP solve needs
50-200 iterations. With a 20-iteration cap the capped iterates (optimality error 10 to 1e6) were
applied as plans because they violated the constraints no more than their warm start did, and the
vehicle flipped and fell. ``tests/data/realistic_s3_tick.npz`` is one MPC tick of that run (t = 4.196 s,
before the flip): the DA-MPC's start state, measured state, estimate and warm start.
"""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from dampc_drake import builtin_scenarios as bs
from dampc_drake.closed_loop import mpc_settings_for, simulate
from dampc_drake.core import profiles
from dampc_drake.core.control.mpc import MpcController, MpcSettings
from dampc_drake.core.model.lie import quat_to_rot
from dampc_drake.core.solver.ipddp import WarmStart
from dampc_drake.metrics import compute_metrics
from dampc_drake.realism import REALISTIC

TICK = Path(__file__).parent / "data" / "realistic_s3_tick.npz"


def _realistic_s3():
    return bs.get("scenario3").replace(realism=REALISTIC)


def _tick():
    d = np.load(TICK)
    warm = WarmStart(U=d["U"], s=d["s"], y=d["y"], mu=float(d["mu"]), plan_X=d["plan_X"],
                     plan_t0=float(d["plan_t0"]), recovery=d["recovery"], recovery_t0=float(d["recovery_t0"]))
    return float(d["t"]), d["x_start"], d["x_meas"], d["d_hat"], warm


def test_capped_solve_far_from_kkt_is_rejected_and_recovered():
    s = _realistic_s3()
    settings = mpc_settings_for(s, "da-mpc", s.vehicle)
    assert settings.tightening > 0.6  # the overlapping tightened spheres of the realistic loop
    c = MpcController(settings, s.reference, s.vehicle)
    t, x_start, x_meas, d_hat, warm = _tick()
    rec, rt0 = c.recovery_profile(x_start, t, warm)
    res = c.solver.solve(c.build_ocp(x_start, t, d_hat, rec, rt0), warm=warm)
    assert res.status == "iteration_cap"
    # what the old rule checked: finite, inside the box, no more violating than the warm start
    assert res.max_violation <= res.initial_violation + c.solver.options.violation_tol
    # ... but far from any KKT point: it must not be applied
    assert res.kkt_error > 100 * settings.acceptable_kkt  # 127 against 0.01
    assert not c.valid(res)
    step = c.step(x_start, t, warm, d_hat_B=d_hat, x_meas=x_meas)
    assert step.cold_restart, "an unacceptable capped solve is followed by a cold restart"
    if step.fallback:
        assert step.status == "failed" and np.all(np.isfinite(step.u))
    else:  # the cold restart produced an acceptable plan
        assert step.status == "converged" or step.iterations > 0
    assert np.all(step.u >= s.vehicle.u_min) and np.all(step.u <= s.vehicle.u_max)


def test_accept_tol_is_validated_and_defaults_to_100_tol():
    assert MpcSettings().acceptable_kkt == pytest.approx(100 * MpcSettings().tol)
    assert MpcSettings(accept_tol=0.5).acceptable_kkt == 0.5
    with pytest.raises(ValueError, match="accept_tol"):
        MpcSettings(accept_tol=1e-9)
    with pytest.raises(ValueError, match="accept_tol"):
        MpcSettings(accept_tol=float("nan"))


def _tilt_deg(q):
    return float(np.degrees(np.arccos(np.clip(quat_to_rot(q / np.linalg.norm(q))[2, 2], -1.0, 1.0))))


def test_realistic_scenario3_window_in_the_crease_stays_bounded():
    """1 s of the realistic scenario 3 from hover where the vehicle was when it went wrong (in the
    crease between the two overlapping tightened spheres, t = 4 s of the full run), with the rest
    of the reference line. Before the fix the vehicle tilted to 63 deg and was 1.6 m away within
    this 1 s, falling (no fallback, every solve reported valid). Now it must stay upright and
    near its start, and the controller must report the unusable solves (cold restarts,
    fallback). Measured after the fix: tilt 7 deg, 0.19 m, 96 % of the ticks on the fallback
    (it hovers in the crease); with the opt-in feedback warm start and fallback safety filter
    (``core.control.mpc``, both on): tilt 11 deg, 0.34 m, 92 % on the fallback, 0.60 m clear."""
    full = _realistic_s3()
    tightening = mpc_settings_for(full, "da-mpc", full.vehicle).tightening  # of the whole run, not the window's
    p0 = (2.1, -0.05, 3.07)
    ref = profiles.LinearReference(p0=(2.0, 0.0, 2.0), p1=(5.0, 0.0, 2.0), duration=6.0)  # its part from t = 4 s
    dist = dataclasses.replace(full.disturbance, phase=tuple(4.0 * w for w in full.disturbance.omega))
    s = full.replace(p0=p0, reference=ref, disturbance=dist, duration=1.0,
                     disturbance_intervals=((0.0, 1.0, "sinusoidal wrench"),))
    log = simulate(s, "da-mpc", tightening=tightening)
    x = log["x_real"]
    assert np.all(np.isfinite(x))
    tilt = max(_tilt_deg(q) for q in x[:, 3:7])
    drift = float(np.max(np.linalg.norm(x[:, :3] - np.asarray(p0), axis=1)))
    m = compute_metrics(s, log)
    assert tilt < 60.0 and drift < 1.0, f"max tilt {tilt:.1f} deg, moved {drift:.2f} m from the start"
    assert not m["collided"]
    assert m["cold_restarts"] > 0 and m["fallback_fraction"] > 0.0
