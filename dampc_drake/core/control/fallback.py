"""Closed-loop fallback for the MPC: a discrete LQR about hover at the current reference.

While no valid MPC plan exists (a failed solve, a solve whose iterate is worse than its warm
start, a cold restart that failed too), the MPC applies this stabilising state feedback instead
of holding an input open loop. Open-loop hover thrust lets the vehicle drift and, under a
torque, tumble; this law holds the reference position (obstacles only through the safety filter
below) until the MPC has a plan again.

Law (tangent coordinates of ``core.model.lie.state_difference``)::

    x_ref = (p_ref(t), level attitude, v_B = v_ref(t), w_B = 0)
    u = clip(u_hover - K (x ⊖ x_ref), u_min, u_max)

K is the infinite-horizon discrete LQR gain of the quadrotor's RK4 step (eq. 46) linearised at
hover over the MPC period, with the state weights of the MPC's running cost (position, velocity,
angular velocity; ``core.solver.ocp.QuadrotorCostWeights``) plus a unit attitude weight (the MPC's cost
has none, but the Riccati equation needs the attitude to be observable in the cost) and the
MPC's input weight. It is computed once, at construction (SciPy's discrete algebraic Riccati
solver; the numeric core does not import Drake).

Obstacle safety filter (``HoverLqr(..., obstacles=...)``). The LQR does not know the obstacles; a
set point on the far side of one, or the vehicle lagging behind a plan that went round it, makes
it fly a straight chord through the obstacle. Before the law is evaluated its reference is passed
through a control-barrier-function filter for each obstacle (grown by the vehicle radius, i.e.
the MPC's un-tightened constraints) whose surface is within the braking distance
``D = max(BRAKE_MIN_DISTANCE, v_n^2 / (2 BRAKE_ACCEL))`` (v_n the approach speed). With h the
clearance to the grown surface and n its outward normal at the vehicle's position p:

* the position error ``e = p_ref - p`` loses its component towards the obstacle (``n.e < 0``),
  so the set point no longer pulls the vehicle inward;
* the reference velocity is the closed-form solution of the single-constraint CBF quadratic
  program ``min |v - v_ref|^2  s.t.  n.v >= -alpha h`` (the barrier condition dh/dt >= -alpha h
  of a velocity-commanded system, Ames et al., "Control Barrier Functions: Theory and
  Applications", ECC 2019): ``v = v_ref + max(0, -alpha h - n.v_ref) n``. The permitted approach
  speed shrinks to zero at the surface (and the reference pushes out, at speed alpha |h|, from
  inside it).

The LQR then tracks the filtered reference; since it tracks with a lag (the vehicle has to tilt),
the filter starts a braking distance out. It is the fallback's only obstacle knowledge: it keeps
the vehicle out of the obstacles, not on a path round them.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from ..model.lie import quat_to_rot, state_difference
from ..solver.ocp import QuadrotorCostWeights
from ..model.params import QuadrotorParams, hover_state
from ..model.quadrotor import QuadrotorModel

#: Attitude weight of the fallback LQR (the MPC cost's attitude weight may be 0).
ATTITUDE_WEIGHT = 1.0
#: Safety filter (module docstring): barrier rate alpha [1/s], braking deceleration [m/s^2] and
#: the smallest distance [m] from the grown obstacle surface at which the filter acts.
CBF_ALPHA = 1.0
BRAKE_ACCEL = 2.0
BRAKE_MIN_DISTANCE = 0.5


def cbf_reference(p, v, p_ref, v_ref, obstacles, alpha: float = CBF_ALPHA, brake_accel: float = BRAKE_ACCEL,
                  min_distance: float = BRAKE_MIN_DISTANCE):
    """The safety filter of the module docstring: (p_ref, v_ref) filtered for ``obstacles``
    (``core.solver.ocp.ObstacleConstraint``, their ``margin`` is part of the surface) at the
    vehicle's world position p and velocity v. Returns new arrays (p_ref (3,), v_ref (3,))."""
    p = np.asarray(p, float)
    v = np.asarray(v, float)
    e = np.asarray(p_ref, float) - p
    vr = np.zeros(3) if v_ref is None else np.array(v_ref, float)
    for o in sorted(obstacles, key=lambda o: float(o.signed_distance(p)) - o.margin):
        d = p - np.asarray(o.center, float)
        if o.kind == "cylinder":
            d[2] = 0.0
        nd = float(np.linalg.norm(d))
        if nd < 1e-9:
            continue  # at the centre: no normal
        n = d / nd
        h = float(o.signed_distance(p)) - o.margin
        v_n = max(0.0, -float(n @ v))  # approach speed
        if h > max(min_distance, v_n * v_n / (2.0 * brake_accel)):
            continue
        if n @ e < 0.0:
            e = e - (n @ e) * n
        vr = vr + max(0.0, -alpha * h - float(n @ vr)) * n
    return p + e, vr


class HoverLqr:
    """``input(x, p_ref, v_ref)`` -> (4,) rotor thrusts [N] inside the input box."""

    def __init__(self, params: QuadrotorParams, weights: QuadrotorCostWeights, dt: float, obstacles=()):
        self.obstacles = tuple(obstacles)  # filtered against (module docstring); () : the plain LQR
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
        q = x[3:7] / np.linalg.norm(x[3:7])
        if self.obstacles:
            p_ref, v_ref = cbf_reference(x[:3], quat_to_rot(q) @ x[7:10], p_ref, v_ref, self.obstacles)
        x_ref = hover_state(np.asarray(p_ref, float))
        if v_ref is not None:
            x_ref[7:10] = v_ref  # level attitude: body velocity = world velocity
        xx = x.copy()
        xx[3:7] = q
        e = state_difference(x_ref, xx)
        u = self.u_hover - self.K @ e
        return np.clip(u, self.params.u_min, self.params.u_max)
