"""SO(3) / SE(3) and unit-quaternion helpers (numba-compiled, no Drake).

Conventions
-----------
* Quaternions are ``(w, x, y, z)``, Hamilton product, ``q_WB`` maps body to world.
* Right (body-frame) perturbations: ``q ⊕ dtheta = q ⊗ Exp(dtheta)``,
  ``q1 ⊖ q0 = Log(q0^-1 ⊗ q1)``.
* Configuration error on SE(3) (paper Sec. V-A): we use the *right difference*
  ``e(g1, g0) = log(g0^-1 g1)`` with twist order ``(v, w)`` (linear first, matching eq. 46).
  The paper prints ``q1 - q0 = log(q1^-1 q0)``, which is the negative of this to first order;
  with body velocities as generalized velocities only the right difference satisfies
  ``d/dt e(g_n, g_r) ≈ xi_n - xi_r`` (a test checks the sign), which eq. 15/18 need.

Compile flags: every helper states its own, so none inherits those of whichever kernel numba
compiles first (``tests/test_compile_order.py``): the ones the solver and observer kernels inline
(``quat_mul``, ``quat_conj``, ``quat_log``, ``hat``, ``so3_left_jacobian_inv``, ``config_error``)
take the kernels' ``FASTMATH`` (``core/model/params.py``; strict IEEE, False, since performance
round four), the ones called from Python (``quat_to_rot``, ``quat_exp``, ``state_difference``, ...)
``False``. Arrays are copied into slices
element by element (no ``out[:3] = v``), which keeps numba's shape-error formatting out of the
compiled code (``dampc_drake/warmup.py``).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .params import FASTMATH

_EPS = 1e-9


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def quat_mul(a, b):
    return np.array([
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ])


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def quat_conj(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def quat_to_rot(q):
    """Rotation matrix of q (formula valid for unit q; polynomial in q)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def rot_to_quat(R):
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    q = np.empty(4)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q[0] = 0.25 * s
        q[1] = (R[2, 1] - R[1, 2]) / s
        q[2] = (R[0, 2] - R[2, 0]) / s
        q[3] = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q[0] = (R[2, 1] - R[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (R[0, 1] + R[1, 0]) / s
        q[3] = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q[0] = (R[0, 2] - R[2, 0]) / s
        q[1] = (R[0, 1] + R[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (R[1, 2] + R[2, 1]) / s
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q[0] = (R[1, 0] - R[0, 1]) / s
        q[1] = (R[0, 2] + R[2, 0]) / s
        q[2] = (R[1, 2] + R[2, 1]) / s
        q[3] = 0.25 * s
    if q[0] < 0:
        q = -q
    return q / np.linalg.norm(q)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def quat_exp(w):
    """Exp: rotation vector -> unit quaternion."""
    th = np.sqrt((w[0] * w[0]) + (w[1] * w[1]) + (w[2] * w[2]))
    q = np.empty(4)
    if th < _EPS:
        q[0] = 1.0
        q[1:] = 0.5 * w
        return q / np.linalg.norm(q)
    s = np.sin(0.5 * th) / th
    q[0] = np.cos(0.5 * th)
    q[1:] = s * w
    return q


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def quat_log(q):
    """Log: unit quaternion -> rotation vector in [-pi, pi] (shortest)."""
    w = q[0]
    v = q[1:].copy()
    if w < 0:
        w = -w
        v = -v
    n = np.sqrt((v[0] * v[0]) + (v[1] * v[1]) + (v[2] * v[2]))
    if n < _EPS:
        return 2.0 * v / max(w, _EPS)
    return 2.0 * np.arctan2(n, w) * v / n


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def so3_exp(w):
    return quat_to_rot(quat_exp(w))


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def so3_log(R):
    return quat_log(rot_to_quat(R))


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def so3_left_jacobian_inv(phi):
    """Inverse left Jacobian of SO(3) (used by the SE(3) log)."""
    th = np.sqrt((phi[0] * phi[0]) + (phi[1] * phi[1]) + (phi[2] * phi[2]))
    P = hat(phi)
    if th < 1e-6:
        return np.eye(3) - 0.5 * P + P @ P / 12.0
    a = (1.0 / (th * th)) * (1.0 - (th * np.sin(th)) / (2.0 * (1.0 - np.cos(th))))
    return np.eye(3) - 0.5 * P + a * (P @ P)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def so3_left_jacobian(phi):
    th = np.sqrt((phi[0] * phi[0]) + (phi[1] * phi[1]) + (phi[2] * phi[2]))
    P = hat(phi)
    if th < 1e-6:
        return np.eye(3) + 0.5 * P + P @ P / 6.0
    return (np.eye(3) + (1 - np.cos(th)) / (th * th) * P + (th - np.sin(th)) / (th * (th * th)) * (P @ P))


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def se3_log(R, p):
    """log of g = (R, p) as a twist (v, w) (6,)."""
    w = so3_log(R)
    v = so3_left_jacobian_inv(w) @ p
    out = np.empty(6)
    out[:3] = v
    out[3:] = w
    return out


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def se3_exp(xi):
    """exp of a twist (v, w) -> (R, p)."""
    w = xi[3:]
    R = so3_exp(w)
    p = so3_left_jacobian(w) @ xi[:3]
    return R, p


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def config_error(p1, q1, p0, q0):
    """SE(3) right difference e = log(g0^-1 g1) (6,), twist order (v, w).

    g = (R(q), p). To first order e = (R0^T (p1 - p0), Log(q0^-1 q1)).
    """
    R0 = quat_to_rot(q0)
    dq = quat_mul(quat_conj(q0), q1)
    prel = R0.T @ (p1 - p0)
    w = quat_log(dq)
    v = so3_left_jacobian_inv(w) @ prel
    out = np.empty(6)
    for i in range(3):  # element copies: no array-to-slice assignment (see state_difference)
        out[i] = v[i]
        out[3 + i] = w[i]
    return out


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def state_integrate(x, dx):
    """x ⊕ dx for the quadrotor state: p + dp, q ⊗ Exp(dtheta), v + dv, w + dw."""
    out = np.empty(13)
    out[:3] = x[:3] + dx[:3]
    out[3:7] = quat_mul(x[3:7], quat_exp(dx[3:6]))
    out[7:] = x[7:] + dx[6:]
    return out


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def state_difference(x0, x1):
    """x1 ⊖ x0 (12,): p1 - p0, Log(q0^-1 q1), v1 - v0, w1 - w0."""
    out = np.empty(12)
    r = quat_log(quat_mul(quat_conj(x0[3:7]), x1[3:7]))
    for i in range(3):
        out[i] = x1[i] - x0[i]
        out[3 + i] = r[i]
    for i in range(6):
        out[6 + i] = x1[7 + i] - x0[7 + i]
    return out
