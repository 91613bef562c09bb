"""Metrics of one closed-loop run, computed only from its log (so anyone can recompute them
from ``<controller>.npz``).

A log is a dict of numpy arrays (see ``LOG_SHAPES`` and the README): ``t`` (T,) [s],
``x_real`` / ``x_nominal`` / ``x_pred`` (T, 13), ``u`` (T, 4) [N], ``d_true_world`` /
``d_hat_world`` (T, 6) [N, N m], ``p_ref`` (T, 3) [m], ``solve_time_s`` (M,) [s],
``bound_eq45`` (T,) [-, same units as ||x_r - x_p||], and the scalars ``tightening_m`` [m] and
``wall_time_s`` [s]. NaN marks "not computed" (no observer, no prediction yet).

Conventions:
- position error e = p_real - p_ref (world frame);
- yaw error (only for a reference with a yaw, whose log has ``yaw_ref`` (T,) [rad]): the vehicle's
  yaw (ZYX Euler angle of its attitude) minus the reference yaw, wrapped to [-pi, pi);
  ``yaw_rmse_rad`` its RMS over the run (the position metrics are unchanged by a yaw reference);
- obstacle clearance = distance from the vehicle's position to the obstacle surface minus the
  vehicle radius (the log's ``vehicle_radius_m``: the scenario's ``vehicle_radius``, by default
  the airframe's bounding sphere; a cylinder's distance is horizontal), over every plant sample
  (1 kHz), so cuts between MPC knots count; ``collided`` = clearance < 0 at any logged sample;
  ``time_inside_margin_s`` = time with clearance below the controller's own tightening
  (``tightening_m``: DA-MPC's eq. 45 radius, 0 for the others, where it equals the time in
  collision ``time_in_collision_s``);
- steady-state error of a disturbance interval [t0, t1): mean |e| over the half-open window
  [max(t0, t1 - 1 s), t1) (the sample at t1 already belongs to the next interval);
- recovery (``core.control.mpc``): ``fallback_fraction`` = fraction of MPC ticks at which the closed-loop
  fallback was applied, ``cold_restarts`` = ticks that solved cold after discarding the warm
  start; ``solver_failed_count`` / ``solver_failed_fraction`` = MPC ticks without a valid plan
  (status failed or unsafe_state, see ``solver_failure_metrics``);
- ||x_r - x_p|| is the norm of the 12-D tangent difference ``lie.state_difference(x_p, x_r)``
  (position [m], rotation [rad], body velocities [m/s, rad/s] mixed, as in eq. 45);
- estimate error: force part (first 3 components) of d_hat_world - d_true_world.
"""
from __future__ import annotations

import numpy as np

from dampc_drake.core.model.lie import state_difference

LOG_SHAPES = {
    "t": ("T",),
    "x_real": ("T", 13),
    "x_nominal": ("T", 13),
    "x_pred": ("T", 13),
    "u": ("T", 4),
    "d_true_world": ("T", 6),
    "d_hat_world": ("T", 6),
    "p_ref": ("T", 3),
    "solve_time_s": ("M",),
    "bound_eq45": ("T",),
}
#: keys simulate() must return; the others default to NaN (arrays), 0 (tightening_m), [] (solve times)
REQUIRED_KEYS = ("t", "x_real", "u", "d_true_world", "p_ref")
SCALAR_KEYS = ("tightening_m", "wall_time_s")
STEADY_STATE_WINDOW = 1.0  # s, steady-state error = mean |e| over the last second of an interval
#: ``solver_status`` codes that count as a failed MPC solve (core/control/mpc.py STATUS_CODES: 3 = failed,
#: 4 = unsafe_state); the other codes (converged, iteration or time cap) still give a usable plan.
SOLVER_FAILED_CODES = (3, 4)
#: A run whose failed solves exceed this fraction of all solves is itself a failure (exit 1 of
#: ``dampc run``): 5 % of the solves is 1 in 20 MPC periods without a usable plan, more than the
#: occasional hard solve at a disturbance step and far less than a vehicle just holding hover.
SOLVER_FAILED_FRACTION_LIMIT = 0.05


def normalize_log(log: dict) -> dict:
    """Copy of ``log`` as float arrays, with optional keys filled (NaN / 0 / empty); checks shapes.

    Raises ValueError naming the first missing or mis-shaped key.
    """
    out = {}
    for key in REQUIRED_KEYS:
        if key not in log:
            raise ValueError(f"simulation log is missing {key!r}")
    t = np.asarray(log["t"], dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError(f"log 't' must be a finite, strictly increasing 1-D array of >= 2 samples, got shape {t.shape}")
    T = t.size
    for key, shape in LOG_SHAPES.items():
        if key in log and log[key] is not None:
            arr = np.asarray(log[key], dtype=float)
        elif key == "solve_time_s":
            arr = np.zeros(0)
        else:
            arr = np.full((T,) + shape[1:], np.nan)
        want = tuple(T if s == "T" else s for s in shape)
        if key == "solve_time_s":
            arr = arr.reshape(-1)
        elif arr.shape != want:
            raise ValueError(f"log {key!r} must have shape {want}, got {arr.shape}")
        out[key] = arr
    for key in ("x_real", "u", "p_ref", "d_true_world"):
        if not np.all(np.isfinite(out[key])):
            raise ValueError(f"log {key!r} has non-finite entries (first at sample {int(np.argwhere(~np.isfinite(out[key]))[0, 0])})")
    out["tightening_m"] = float(log.get("tightening_m", 0.0) or 0.0)
    if log.get("vehicle_radius_m") is not None:
        out["vehicle_radius_m"] = float(log["vehicle_radius_m"])
    out["wall_time_s"] = float(log.get("wall_time_s", np.nan))
    for key, value in log.items():  # extra numeric arrays (e.g. solver iterations) are kept as they are
        if key not in out and isinstance(value, np.ndarray) and value.dtype.kind in "biuf":
            out[key] = value
    return out


def _none_if_nan(v):
    v = float(v)
    return v if np.isfinite(v) else None


def yaw_of(q) -> np.ndarray:
    """Yaw [rad] (ZYX Euler angle) of unit quaternions (T, 4), (w, x, y, z)."""
    q = np.asarray(q, float)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_error(q, yaw_ref) -> np.ndarray:
    """yaw(q) - yaw_ref wrapped to [-pi, pi) (T,)."""
    e = yaw_of(q) - np.asarray(yaw_ref, float).reshape(-1)
    return (e + np.pi) % (2.0 * np.pi) - np.pi


def position_rmse(t, p, p_ref) -> dict:
    """RMS position error [m]: per axis and of the norm, over all samples."""
    e = p - p_ref
    return {
        "x": float(np.sqrt(np.mean(e[:, 0] ** 2))),
        "y": float(np.sqrt(np.mean(e[:, 1] ** 2))),
        "z": float(np.sqrt(np.mean(e[:, 2] ** 2))),
        "norm": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
    }


def steady_state_errors(t, p, p_ref, intervals, window: float = STEADY_STATE_WINDOW) -> list:
    """Per interval (t0, t1, label): mean |e| per axis and mean ||e|| over the half-open window
    [max(t0, t1 - window), t1); the sample at t1 belongs to the next interval."""
    out = []
    e = p - p_ref
    for t0, t1, label in intervals:
        mask = (t >= max(t0, t1 - window) - 1e-12) & (t < t1 - 1e-12)
        if not np.any(mask):
            out.append({"label": label, "t0": t0, "t1": t1, "x": None, "y": None, "z": None, "norm": None})
            continue
        ae = np.abs(e[mask])
        out.append(
            {
                "label": label,
                "t0": float(t0),
                "t1": float(t1),
                "x": float(ae[:, 0].mean()),
                "y": float(ae[:, 1].mean()),
                "z": float(ae[:, 2].mean()),
                "norm": float(np.linalg.norm(e[mask], axis=1).mean()),
            }
        )
    return out


def clearance(p, obstacles, vehicle_radius: float = 0.0) -> np.ndarray:
    """(T,) smallest distance [m] from positions p (T, 3) to any obstacle surface, minus vehicle_radius."""
    p = np.atleast_2d(np.asarray(p, dtype=float))
    if not obstacles:
        return np.full(p.shape[0], np.inf)
    d = np.min([ob.signed_distance(p) for ob in obstacles], axis=0)
    return d - vehicle_radius


def tangent_error_norm(x_real, x_pred) -> np.ndarray:
    """(T,) ||state_difference(x_pred, x_real)|| (12-D tangent); NaN where x_pred is not finite."""
    out = np.full(x_real.shape[0], np.nan)
    ok = np.all(np.isfinite(x_pred), axis=1)
    for i in np.flatnonzero(ok):
        out[i] = np.linalg.norm(state_difference(np.ascontiguousarray(x_pred[i]), np.ascontiguousarray(x_real[i])))
    return out


def parameter_sets(scenario) -> tuple:
    """(nominal_params, plant_params) as JSON-safe dicts: the controllers' model (the scenario's
    ``vehicle``) and the plant's (nominal + ``scenario.plant_mismatch``, with com_offset,
    thrust_gain and input_delay_s)."""
    from dampc_drake.mismatch import params_dict

    nominal = scenario.vehicle
    mm = getattr(scenario, "plant_mismatch", None)
    plant = nominal if mm is None else mm.plant_params(nominal)
    return params_dict(nominal), params_dict(plant, mm)


def compute_metrics(scenario, log: dict) -> dict:
    """All per-controller metrics for one (normalised or raw) log. The controllers' nominal
    vehicle (``scenario.vehicle``) is recorded with the plant's parameter set under
    ``nominal_params`` / ``plant_params``.
    """
    log = normalize_log(log)
    t, x = log["t"], log["x_real"]
    p, p_ref = x[:, :3], log["p_ref"]
    sim_s = float(t[-1] - t[0])
    m = {
        "samples": int(t.size),
        "simulated_s": sim_s,
        "position_rmse_m": position_rmse(t, p, p_ref),
        "steady_state_error_m": steady_state_errors(t, p, p_ref, scenario.disturbance_intervals),
        "mean_total_thrust_N": float(np.mean(np.sum(log["u"], axis=1))),
    }
    if "yaw_ref" in log:
        m["yaw_rmse_rad"] = float(np.sqrt(np.mean(yaw_error(x[:, 3:7], log["yaw_ref"]) ** 2)))
    rv = log.get("vehicle_radius_m")
    rv = float(rv) if rv is not None and np.isfinite(rv) else scenario.resolved_vehicle_radius()
    m["vehicle_radius_m"] = rv
    m["intersample"] = bool(getattr(scenario, "intersample", True))
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    if scenario.obstacles:
        c = clearance(p, scenario.obstacles, rv)
        m["min_obstacle_clearance_m"] = float(c.min())
        m["collided"] = bool(c.min() < 0.0)
        m["first_collision_s"] = float(t[np.argmax(c < 0)]) if c.min() < 0 else None
        m["time_in_collision_s"] = float(np.sum(dt[c < 0.0]))
        m["time_inside_margin_s"] = float(np.sum(dt[c < log["tightening_m"]]))
    else:
        m["min_obstacle_clearance_m"] = None
        m["collided"] = False
        m["first_collision_s"] = None
        m["time_in_collision_s"] = None
        m["time_inside_margin_s"] = None
    m["tightening_m"] = log["tightening_m"]
    fb = np.asarray(log.get("fallback", np.zeros(0)), float).reshape(-1)
    m["fallback_fraction"] = float(np.mean(fb)) if fb.size else 0.0
    m["cold_restarts"] = int(np.sum(np.asarray(log.get("cold_restart", np.zeros(0)), float)))


    err = tangent_error_norm(x, log["x_pred"])
    bound = log["bound_eq45"]
    ok = np.isfinite(err) & np.isfinite(bound) & (bound > 0)
    m["bound_max_ratio"] = float(np.max(err[ok] / bound[ok])) if np.any(ok) else None
    m["pred_error_max"] = float(np.nanmax(err)) if np.any(np.isfinite(err)) else None

    f_err = log["d_hat_world"][:, :3] - log["d_true_world"][:, :3]
    okf = np.all(np.isfinite(f_err), axis=1)
    m["estimate_rmse_N"] = float(np.sqrt(np.mean(np.sum(f_err[okf] ** 2, axis=1)))) if np.any(okf) else None

    st = np.asarray(log["solve_time_s"], float).reshape(-1)
    codes = np.asarray(log.get("solver_status", np.zeros(0)), float).reshape(-1)
    its = np.asarray(log.get("solver_iterations", np.zeros(0)), float).reshape(-1)
    keep = np.ones(st.shape, bool)
    if codes.shape == st.shape:
        keep &= codes != 4  # unsafe-state ticks ran no solve
    keep &= np.isfinite(st)
    its = its[keep] if its.shape == st.shape else None
    st = st[keep] * 1e3
    if st.size:
        m["solve_time_ms"] = {
            "median": float(np.median(st)),
            "p95": float(np.percentile(st, 95)),
            "max": float(np.max(st)),
            "count": int(st.size),
        }
        if its is not None:
            # a solve that takes 0 iterations only checks the warm start's optimality (one
            # linearisation and backward pass): its time says little about the solver
            zero = its == 0
            m["solve_time_ms"]["zero_iteration_count"] = int(zero.sum())
            m["solve_time_ms"]["zero_iteration_fraction"] = float(zero.mean())
            m["solve_time_ms"]["median_iterating"] = float(np.median(st[~zero])) if (~zero).any() else None
            m["solve_time_ms"]["iterations_median"] = float(np.median(its))
    else:
        m["solve_time_ms"] = None
    m["wall_time_s"] = _none_if_nan(log["wall_time_s"])
    m["realtime_factor"] = _none_if_nan(log["wall_time_s"] / sim_s) if sim_s > 0 else None
    m["nominal_params"], m["plant_params"] = parameter_sets(scenario)
    m.update(solver_failure_metrics(log))
    return m


def solver_failure_metrics(log: dict, limit: float = SOLVER_FAILED_FRACTION_LIMIT) -> dict:
    """Failed MPC solves of a log, from its ``solver_status`` codes (one per solve, optional).

    Returns ``solver_solves`` (count), ``solver_failed_count`` (codes in SOLVER_FAILED_CODES),
    ``solver_failed_fraction`` (None without solves) and ``solver_failed_over_limit`` (fraction >
    ``limit``, see SOLVER_FAILED_FRACTION_LIMIT).
    """
    codes = np.asarray(log.get("solver_status", np.zeros(0)), dtype=float).reshape(-1)
    codes = codes[np.isfinite(codes)].astype(int)
    n_fail = int(np.isin(codes, SOLVER_FAILED_CODES).sum())
    frac = n_fail / codes.size if codes.size else None
    return {"solver_solves": int(codes.size), "solver_failed_count": n_fail, "solver_failed_fraction": frac,
            "solver_failed_over_limit": bool(frac is not None and frac > limit)}
