"""Synthetic closed-loop logs for runner/CLI tests (module-level, so a spawn pool can pickle them).

``fake_simulate`` returns, at 100 Hz, the reference plus a constant position offset
OFFSETS[controller] [m], hover thrust, the scenario's true disturbance, an estimate with a constant
0.1 N error in x (da-mpc only), a prediction 0.01 m off in x and a constant eq. 45 bound 0.02.
"""
import numpy as np

from dampc_drake.core.model.params import QuadrotorParams

OFFSETS = {"vanilla-mpc": (0.3, 0.0, -0.4), "l1-nmpc": (0.1, 0.0, 0.0), "da-mpc": (0.0, 0.02, 0.0)}
DT = 0.01


def fake_simulate(scenario, controller, progress_cb):
    t = np.arange(0.0, scenario.duration + 1e-9, DT)
    T = t.size
    p_ref = scenario.reference.values(t)
    x = np.zeros((T, 13))
    x[:, :3] = p_ref + np.asarray(OFFSETS[controller])
    x[:, 3] = 1.0
    u = np.full((T, 4), QuadrotorParams().hover_thrust)
    d_true = scenario.disturbance.values(t)
    nan = np.full((T, 13), np.nan)
    out = dict(t=t, x_real=x, u=u, d_true_world=d_true, p_ref=p_ref, x_nominal=nan.copy(), x_pred=nan.copy(),
               d_hat_world=np.full((T, 6), np.nan), bound_eq45=np.full(T, np.nan),
               solve_time_s=np.full(T // 2, 1e-3), tightening_m=0.0)
    if controller == "da-mpc":
        out["d_hat_world"] = d_true + np.array([0.1, 0, 0, 0, 0, 0])
        out["x_nominal"] = x.copy()
        xp = x.copy()
        xp[:, 0] -= 0.01
        xp[0] = np.nan
        out["x_pred"] = xp
        out["bound_eq45"] = np.full(T, 0.02)
        out["tightening_m"] = 0.05 if scenario.obstacles else 0.0
    for k in range(0, T, 50):
        progress_cb(t[k])
    return out


def failing_simulate(scenario, controller, progress_cb):
    if controller == "da-mpc":
        raise RuntimeError("solver diverged (synthetic failure)")
    return fake_simulate(scenario, controller, progress_cb)


def bad_shape_simulate(scenario, controller, progress_cb):
    out = fake_simulate(scenario, controller, progress_cb)
    out["u"] = out["u"][:, :3]
    return out


def sysexit_simulate(scenario, controller, progress_cb):
    """Drake reports some internal failures by raising SystemExit (e.g. a 1e6 s input delay)."""
    raise SystemExit("drake: internal failure (synthetic)")


def solver_failing_simulate(scenario, controller, progress_cb):
    """Every MPC solve of da-mpc failed (status 3), as when the vehicle just holds hover."""
    out = fake_simulate(scenario, controller, progress_cb)
    n = out["solve_time_s"].size
    out["solver_status"] = np.full(n, 3 if controller == "da-mpc" else 0, dtype=int)
    return out


def few_solver_failures_simulate(scenario, controller, progress_cb):
    """2 % of the solves failed (one in 50): below the limit."""
    out = fake_simulate(scenario, controller, progress_cb)
    st = np.zeros(out["solve_time_s"].size, dtype=int)
    st[::50] = 3
    out["solver_status"] = st
    return out
