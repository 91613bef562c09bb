"""Closed-loop fallback for the MPC: a discrete LQR about hover at the current reference.

While no valid MPC plan exists (a failed solve, a solve whose iterate is worse than its warm
start, a cold restart that failed too), the MPC applies this stabilising state feedback instead
of holding an input open loop. Open-loop hover thrust lets the vehicle drift and, under a
torque, tumble; this law holds the reference position (ignoring obstacles) until the MPC has a
plan again.

Law (tangent coordinates of ``core.model.lie.state_difference``)::

    x_ref = (p_ref(t), level attitude, v_B = v_ref(t), w_B = 0)
    u = clip(u_hover - K (x ⊖ x_ref), u_min, u_max)

K is the infinite-horizon discrete LQR gain of the quadrotor's RK4 step (eq. 46) linearised at
hover over the MPC period, with the state weights of the MPC's running cost (position, velocity,
angular velocity; ``core.solver.ocp.QuadrotorCostWeights``) plus a unit attitude weight (the MPC's cost
has none, but the Riccati equation needs the attitude to be observable in the cost) and the
MPC's input weight. It is computed once, at construction (SciPy's discrete algebraic Riccati
solver; the numeric core does not import Drake).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from ..model.lie import state_difference
from ..solver.ocp import QuadrotorCostWeights
from ..model.params import QuadrotorParams, hover_state
from ..model.quadrotor import QuadrotorModel

#: Attitude weight of the fallback LQR (the MPC cost's attitude weight may be 0).
ATTITUDE_WEIGHT = 1.0


class HoverLqr:
    """``input(x, p_ref, v_ref)`` -> (4,) rotor thrusts [N] inside the input box."""

    def __init__(self, params: QuadrotorParams, weights: QuadrotorCostWeights, dt: float):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"fallback LQR period must be > 0 [s], got {dt!r}")
        self.params = params
        self.u_hover = np.full(4, params.hover_thrust)
        _, A, B, _ = QuadrotorModel(params).step_jac(hover_state(), self.u_hover, dt)
        q_att = np.maximum(np.asarray(weights.Watt, float), ATTITUDE_WEIGHT)
        Q = np.diag(np.concatenate([weights.Wp, q_att, weights.Wv, np.maximum(weights.Ww, 1e-3)]))
        R = np.diag(np.maximum(np.asarray(weights.Wu, float), 1e-6))
        P = solve_discrete_are(A, B, Q, R)
        self.K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)  # (4, 12)
        self.closed_loop_radius = float(np.max(np.abs(np.linalg.eigvals(A - B @ self.K))))

    def input(self, x, p_ref, v_ref=None) -> np.ndarray:
        x = np.asarray(x, float)
        x_ref = hover_state(np.asarray(p_ref, float))
        if v_ref is not None:
            x_ref[7:10] = v_ref  # level attitude: body velocity = world velocity
        q = x[3:7] / np.linalg.norm(x[3:7])
        xx = x.copy()
        xx[3:7] = q
        e = state_difference(x_ref, xx)
        u = self.u_hover - self.K @ e
        return np.clip(u, self.params.u_min, self.params.u_max)
