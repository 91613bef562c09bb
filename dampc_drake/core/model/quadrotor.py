"""Quadrotor dynamics of eq. 46 (with the m w x v term of body-frame velocities), RK4 step, analytic Jacobians.

Shapes: x (13,) = [p_W, q_WB (wxyz), v_B, w_B]; u (4,) rotor thrusts [N];
d_W (6,) world-frame wrench at the CoM [N, N m]; d_B (6,) body-frame generalized force of eq. 46
(what the NDOB estimates). Tangent of x is 12-D (see ``params``).

Continuous dynamics::

    p_dot = R v_B;  q_dot = 0.5 q ⊗ (0, w_B)
    m (v_dot + w x v) = (0, 0, sum u) + R^T (0, 0, -m g) + R^T f_W + f_B
    J w_dot = -w x J w + tau(u) + R^T tau_W + tau_B

The inner loops are numba-compiled scalar kernels (``cache=True``); the discrete step and its
Jacobians with respect to the tangent state, the input and the world wrench are computed by
chaining the four RK4 stages exactly (no finite differences). ``linearize`` is batched over
the horizon in one compiled call.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .params import FASTMATH, NDX, NU, NX, QuadrotorParams
# FASTMATH (strict IEEE, core/model/params.py): a change of it must also change this file, since numba's
# cache checks only the kernel's own source file (an unchanged file would keep the old machine code).


def model_arrays(params: QuadrotorParams):
    """Pack parameters into the flat arrays the compiled kernels take."""
    J = params.J
    return (float(params.mass), float(params.gravity), J.copy(), np.linalg.inv(J),
            params.allocation.copy())


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _write_dRv(F, r0, c0, qw, qx, qy, qz, vx, vy, vz, conj, scale):
    """F[r0:r0+3, c0:c0+4] = scale * d(R(q) v)/dq, or d(R(q)^T v)/dq when conj is True."""
    s = -1.0 if conj else 1.0
    ax, ay, az = s * qx, s * qy, s * qz
    # column 0: 2 (a x v)
    F[r0 + 0, c0] = scale * 2.0 * (ay * vz - az * vy)
    F[r0 + 1, c0] = scale * 2.0 * (az * vx - ax * vz)
    F[r0 + 2, c0] = scale * 2.0 * (ax * vy - ay * vx)
    # columns 1..3: s * (-2 w [v]x + 2 (a v^T + (a.v) I - 2 v a^T))
    av = ax * vx + ay * vy + az * vz
    a = (ax, ay, az)
    v = (vx, vy, vz)
    for i in range(3):
        for j in range(3):
            val = 2.0 * (a[i] * v[j] - 2.0 * v[i] * a[j])
            if i == j:
                val += 2.0 * av
            F[r0 + i, c0 + 1 + j] = scale * s * val
    # -2 w [v]x  (times s)
    F[r0 + 0, c0 + 2] += scale * s * (2.0 * qw * vz)
    F[r0 + 0, c0 + 3] += scale * s * (-2.0 * qw * vy)
    F[r0 + 1, c0 + 1] += scale * s * (-2.0 * qw * vz)
    F[r0 + 1, c0 + 3] += scale * s * (2.0 * qw * vx)
    F[r0 + 2, c0 + 1] += scale * s * (2.0 * qw * vy)
    F[r0 + 2, c0 + 2] += scale * s * (-2.0 * qw * vx)


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _rot(q, R):
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _cont_r(x, u, dW, dB, m, g, J, Jinv, Bal, xd):
    """x_dot into xd (13,); returns R(q) as 9 scalars (row major). No allocation."""
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    vx, vy, vz = x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    xd[0] = r00 * vx + r01 * vy + r02 * vz
    xd[1] = r10 * vx + r11 * vy + r12 * vz
    xd[2] = r20 * vx + r21 * vy + r22 * vz
    xd[3] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    xd[4] = 0.5 * (qw * wx + qy * wz - qz * wy)
    xd[5] = 0.5 * (qw * wy - qx * wz + qz * wx)
    xd[6] = 0.5 * (qw * wz + qx * wy - qy * wx)
    f0, f1, f2 = dW[0], dW[1], dW[2] - m * g
    t0, t1, t2 = dW[3], dW[4], dW[5]
    nu = u.shape[0]
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    w3 = 0.0
    w4 = 0.0
    w5 = 0.0
    for j in range(nu):
        uj = u[j]
        w0 += Bal[0, j] * uj
        w1 += Bal[1, j] * uj
        w2 += Bal[2, j] * uj
        w3 += Bal[3, j] * uj
        w4 += Bal[4, j] * uj
        w5 += Bal[5, j] * uj
    cx = wy * vz - wz * vy
    cy = wz * vx - wx * vz
    cz = wx * vy - wy * vx
    xd[7] = (w0 + r00 * f0 + r10 * f1 + r20 * f2 + dB[0]) / m - cx
    xd[8] = (w1 + r01 * f0 + r11 * f1 + r21 * f2 + dB[1]) / m - cy
    xd[9] = (w2 + r02 * f0 + r12 * f1 + r22 * f2 + dB[2]) / m - cz
    jw0 = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    jw1 = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    jw2 = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    tau0 = -(wy * jw2 - wz * jw1) + w3 + r00 * t0 + r10 * t1 + r20 * t2 + dB[3]
    tau1 = -(wz * jw0 - wx * jw2) + w4 + r01 * t0 + r11 * t1 + r21 * t2 + dB[4]
    tau2 = -(wx * jw1 - wy * jw0) + w5 + r02 * t0 + r12 * t1 + r22 * t2 + dB[5]
    for i in range(3):
        xd[10 + i] = Jinv[i, 0] * tau0 + Jinv[i, 1] * tau1 + Jinv[i, 2] * tau2
    return r00, r01, r02, r10, r11, r12, r20, r21, r22


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def _cont(x, u, dW, dB, m, g, J, Jinv, Bal, R, xd):
    """x_dot into xd (13,); R (3x3) is scratch and holds R(q) on return."""
    r = _cont_r(x, u, dW, dB, m, g, J, Jinv, Bal, xd)
    R[0, 0] = r[0]; R[0, 1] = r[1]; R[0, 2] = r[2]
    R[1, 0] = r[3]; R[1, 1] = r[4]; R[1, 2] = r[5]
    R[2, 0] = r[6]; R[2, 1] = r[7]; R[2, 2] = r[8]


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _cont_jac(x, u, dW, dB, m, g, J, Jinv, Bal, R, xd, F, D, tmp34, zero):
    """x_dot into xd, d/dx into F (13x13), d/d(dW) into D (13x6). The entries written are the same
    at every call (the sparsity pattern of eq. 46), so with ``zero`` False the others are left
    as they are: buffers zeroed once and reused (``_jac_workspace``) hold the full matrices."""
    _cont(x, u, dW, dB, m, g, J, Jinv, Bal, R, xd)
    if zero:
        F[:, :] = 0.0
        D[:, :] = 0.0
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    vx, vy, vz = x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    _write_dRv(F, 0, 3, qw, qx, qy, qz, vx, vy, vz, False, 1.0)
    for i in range(3):
        for j in range(3):
            F[i, 7 + j] = R[i, j]
    # quaternion kinematics
    F[3, 4] = -0.5 * wx; F[3, 5] = -0.5 * wy; F[3, 6] = -0.5 * wz
    F[4, 3] = 0.5 * wx; F[4, 5] = 0.5 * wz; F[4, 6] = -0.5 * wy
    F[5, 3] = 0.5 * wy; F[5, 4] = -0.5 * wz; F[5, 6] = 0.5 * wx
    F[6, 3] = 0.5 * wz; F[6, 4] = 0.5 * wy; F[6, 5] = -0.5 * wx
    F[3, 10] = -0.5 * qx; F[3, 11] = -0.5 * qy; F[3, 12] = -0.5 * qz
    F[4, 10] = 0.5 * qw; F[4, 11] = -0.5 * qz; F[4, 12] = 0.5 * qy
    F[5, 10] = 0.5 * qz; F[5, 11] = 0.5 * qw; F[5, 12] = -0.5 * qx
    F[6, 10] = -0.5 * qy; F[6, 11] = 0.5 * qx; F[6, 12] = 0.5 * qw
    # linear velocity
    _write_dRv(F, 7, 3, qw, qx, qy, qz, dW[0], dW[1], dW[2] - m * g, True, 1.0 / m)
    F[7, 8] = wz; F[7, 9] = -wy
    F[8, 7] = -wz; F[8, 9] = wx
    F[9, 7] = wy; F[9, 8] = -wx
    F[7, 11] = -vz; F[7, 12] = vy
    F[8, 10] = vz; F[8, 12] = -vx
    F[9, 10] = -vy; F[9, 11] = vx
    # angular velocity: Jinv (d(R^T tau_W)/dq) and Jinv ([Jw]x - [w]x J)
    _write_dRv(tmp34, 0, 0, qw, qx, qy, qz, dW[3], dW[4], dW[5], True, 1.0)
    for i in range(3):
        for j in range(4):
            F[10 + i, 3 + j] = Jinv[i, 0] * tmp34[0, j] + Jinv[i, 1] * tmp34[1, j] + Jinv[i, 2] * tmp34[2, j]
    jw0 = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    jw1 = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    jw2 = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    # M = [Jw]x - [w]x J  (3x3), stored in tmp34[:, :3]
    for j in range(3):
        c0 = wy * J[2, j] - wz * J[1, j]
        c1 = wz * J[0, j] - wx * J[2, j]
        c2 = wx * J[1, j] - wy * J[0, j]
        tmp34[0, j] = -c0
        tmp34[1, j] = -c1
        tmp34[2, j] = -c2
    tmp34[0, 1] += -jw2; tmp34[0, 2] += jw1
    tmp34[1, 0] += jw2; tmp34[1, 2] += -jw0
    tmp34[2, 0] += -jw1; tmp34[2, 1] += jw0
    for i in range(3):
        for j in range(3):
            F[10 + i, 10 + j] = Jinv[i, 0] * tmp34[0, j] + Jinv[i, 1] * tmp34[1, j] + Jinv[i, 2] * tmp34[2, j]
    for i in range(3):
        for j in range(3):
            D[7 + i, j] = R[j, i] / m
            D[10 + i, 3 + j] = Jinv[i, 0] * R[j, 0] + Jinv[i, 1] * R[j, 1] + Jinv[i, 2] * R[j, 2]


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _cont_vjp(x, Gk, nv, dW, m, g, J, Jinv, T, Out):
    """Out[r] (13,) = F^T Gk[r] for r < nv, F = d x_dot / dx (13x13) of ``_cont_jac`` at x, without
    forming F: its blocks transposed one by one (the three 3x4 quaternion blocks d(R v)/dq of
    ``_write_dRv`` into the scratch T (3, 3, 4), built once for the nv adjoints, the rest written
    out). Gk[r]: an adjoint of x_dot. F does not depend on u or d_B (eq. 46 is affine in both)."""
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    vx, vy, vz = x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    _write_dRv(T[0], 0, 0, qw, qx, qy, qz, vx, vy, vz, False, 1.0)  # p_dot = R v
    _write_dRv(T[1], 0, 0, qw, qx, qy, qz, dW[0], dW[1], dW[2] - m * g, True, 1.0 / m)  # v_dot: R^T f / m
    _write_dRv(T[2], 0, 0, qw, qx, qy, qz, dW[3], dW[4], dW[5], True, 1.0)  # w_dot: R^T tau_W
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    jw0 = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    jw1 = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    jw2 = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    for r in range(nv):
        gk = Gk[r]
        out = Out[r]
        g0, g1, g2 = gk[0], gk[1], gk[2]
        g3, g4, g5, g6 = gk[3], gk[4], gk[5], gk[6]
        g7, g8, g9 = gk[7], gk[8], gk[9]
        # h = Jinv^T gk[10:13]: the adjoint of the torque balance
        h0 = Jinv[0, 0] * gk[10] + Jinv[1, 0] * gk[11] + Jinv[2, 0] * gk[12]
        h1 = Jinv[0, 1] * gk[10] + Jinv[1, 1] * gk[11] + Jinv[2, 1] * gk[12]
        h2 = Jinv[0, 2] * gk[10] + Jinv[1, 2] * gk[11] + Jinv[2, 2] * gk[12]
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        # quaternion columns 3..6: quaternion kinematics, then the three d(R v)/dq blocks
        out[3] = 0.5 * (wx * g4 + wy * g5 + wz * g6)
        out[4] = 0.5 * (-wx * g3 - wz * g5 + wy * g6)
        out[5] = 0.5 * (-wy * g3 + wz * g4 - wx * g6)
        out[6] = 0.5 * (-wz * g3 - wy * g4 + wx * g5)
        for j in range(4):
            out[3 + j] += (T[0, 0, j] * g0 + T[0, 1, j] * g1 + T[0, 2, j] * g2
                           + T[1, 0, j] * g7 + T[1, 1, j] * g8 + T[1, 2, j] * g9
                           + T[2, 0, j] * h0 + T[2, 1, j] * h1 + T[2, 2, j] * h2)
        # velocity columns 7..9: R^T gk[0:3] (p_dot) and -[w]x transposed (v_dot)
        out[7] = r00 * g0 + r10 * g1 + r20 * g2 - wz * g8 + wy * g9
        out[8] = r01 * g0 + r11 * g1 + r21 * g2 + wz * g7 - wx * g9
        out[9] = r02 * g0 + r12 * g1 + r22 * g2 - wy * g7 + wx * g8
        # body-rate columns 10..12: quaternion kinematics, -(w x v) (v_dot), ([Jw]x - [w]x J) (w_dot, through h)
        out[10] = 0.5 * (-qx * g3 + qw * g4 + qz * g5 - qy * g6) + vz * g8 - vy * g9
        out[11] = 0.5 * (-qy * g3 - qz * g4 + qw * g5 + qx * g6) - vz * g7 + vx * g9
        out[12] = 0.5 * (-qz * g3 + qy * g4 - qx * g5 + qw * g6) + vy * g7 - vx * g8
        for j in range(3):  # M = [Jw]x - [w]x J, column j, as in _cont_jac
            m0 = -(wy * J[2, j] - wz * J[1, j])
            m1 = -(wz * J[0, j] - wx * J[2, j])
            m2 = -(wx * J[1, j] - wy * J[0, j])
            out[10 + j] += m0 * h0 + m1 * h1 + m2 * h2
        out[10] += jw2 * h1 - jw1 * h2
        out[11] += -jw2 * h0 + jw0 * h2
        out[12] += jw1 * h0 - jw0 * h1


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def continuous(x, u, dW, dB, m, g, J, Jinv, Bal):
    """x_dot (13,) of eq. 46."""
    xd = np.empty(13)
    _cont(x, u, dW, dB, m, g, J, Jinv, Bal, np.empty((3, 3)), xd)
    return xd


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def input_matrix(m, Jinv, Bal):
    """d x_dot / du (13x4): constant for this model."""
    G = np.zeros((13, Bal.shape[1]))
    # Element by element: the slice assignment and the matrix product Jinv @ Bal[3:] compile numba's
    # broadcast checks, its BLAS call and their error-message formatting (seconds of first-run
    # compile) for a constant 6x4 block; the values are the same (bit-identical for a diagonal J).
    for j in range(Bal.shape[1]):
        for i in range(3):
            G[7 + i, j] = Bal[i, j] / m
            G[10 + i, j] = Jinv[i, 0] * Bal[3, j] + Jinv[i, 1] * Bal[4, j] + Jinv[i, 2] * Bal[5, j]
    return G


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def continuous_jac(x, u, dW, dB, m, g, J, Jinv, Bal):
    """(x_dot, dxdot/dx (13x13), dxdot/du (13x4), dxdot/ddW (13x6))."""
    xd = np.empty(13)
    F = np.empty((13, 13))
    D = np.empty((13, 6))
    _cont_jac(x, u, dW, dB, m, g, J, Jinv, Bal, np.empty((3, 3)), xd, F, D, np.empty((3, 4)), True)
    return xd, F, input_matrix(m, Jinv, Bal), D


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def _step_into(x, u, dW, dB, dt, m, g, J, Jinv, Bal, out, w):
    """RK4 into out; w: (5, 13) scratch. No allocation."""
    k1 = w[0]; k2 = w[1]; k3 = w[2]; k4 = w[3]; xs = w[4]
    _cont_r(x, u, dW, dB, m, g, J, Jinv, Bal, k1)
    for i in range(13):
        xs[i] = x[i] + 0.5 * dt * k1[i]
    _cont_r(xs, u, dW, dB, m, g, J, Jinv, Bal, k2)
    for i in range(13):
        xs[i] = x[i] + 0.5 * dt * k2[i]
    _cont_r(xs, u, dW, dB, m, g, J, Jinv, Bal, k3)
    for i in range(13):
        xs[i] = x[i] + dt * k3[i]
    _cont_r(xs, u, dW, dB, m, g, J, Jinv, Bal, k4)
    for i in range(13):
        out[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    n = np.sqrt((out[3] * out[3]) + (out[4] * out[4]) + (out[5] * out[5]) + (out[6] * out[6]))
    if n > 0.0 and np.isfinite(n):
        for i in range(3, 7):
            out[i] /= n
    else:  # overflowed state: report NaN rather than dividing by zero
        for i in range(13):
            out[i] = np.nan


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def step(x, u, dW, dB, dt, m, g, J, Jinv, Bal):
    """One RK4 step of dt, quaternion renormalised."""
    out = np.empty(13)
    _step_into(x, u, dW, dB, dt, m, g, J, Jinv, Bal, out, np.empty((5, 13)))
    return out


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def tangent_maps(q):
    """E = d(q ⊗ Exp(dθ))/dθ (4x3) and its left inverse E+ (3x4) at unit q."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    E = 0.5 * np.array([[-qx, -qy, -qz], [qw, -qz, qy], [qz, qw, -qx], [-qy, qx, qw]])
    return E, 4.0 * E.T


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _tangent_into(q, E, Ep):
    """``tangent_maps`` into E (4x3) and Ep (3x4) (same arithmetic, no allocation)."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    E[0, 0] = 0.5 * -qx; E[0, 1] = 0.5 * -qy; E[0, 2] = 0.5 * -qz
    E[1, 0] = 0.5 * qw; E[1, 1] = 0.5 * -qz; E[1, 2] = 0.5 * qy
    E[2, 0] = 0.5 * qz; E[2, 1] = 0.5 * qw; E[2, 2] = 0.5 * -qx
    E[3, 0] = 0.5 * -qy; E[3, 1] = 0.5 * qx; E[3, 2] = 0.5 * qw
    for i in range(4):
        for j in range(3):
            Ep[j, i] = 4.0 * E[i, j]


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def _mm(A, B, out):
    """out = A B, the terms of zero entries of A skipped (each entry summed in order of the inner
    index); the 13 x 13 by 13 x 16 products of ``linearize`` by ``_mm13x16`` (the same bits)."""
    n, k = A.shape
    p = B.shape[1]
    if n == 13 and k == 13 and p == 16:
        _mm13x16(A, B, out)
        return
    for i in range(n):
        for j in range(p):
            out[i, j] = 0.0
        for l in range(k):
            a = A[i, l]
            if a != 0.0:
                for j in range(p):
                    out[i, j] += a * B[l, j]




@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _mm13x16(A, B, out):
    """``_mm`` for A (13x13) and B (13x16), the stage products of ``linearize`` (12 tangent
    directions and 4 inputs): each output row accumulated in 16 local variables (registers) and
    written once. ``_mm`` adds the same products in the same order (zero entries of A skipped), but
    keeps the row in memory: the arrays are rows of ``_jac_workspace``, which the compiler cannot
    prove distinct, so it stores and reloads the row at every term. The same bits
    (``tests/test_model.py``); timed alone, 0.89-0.90 of ``linearize``'s time at full speed, about 1.0
    in the slow phases of the round-five host (the closing note of issue 15)."""
    for i in range(13):
        v0 = v1 = v2 = v3 = v4 = v5 = v6 = v7 = 0.0
        v8 = v9 = v10 = v11 = v12 = v13 = v14 = v15 = 0.0
        for l in range(13):
            a = A[i, l]
            if a != 0.0:
                v0 += a * B[l, 0]; v1 += a * B[l, 1]; v2 += a * B[l, 2]; v3 += a * B[l, 3]
                v4 += a * B[l, 4]; v5 += a * B[l, 5]; v6 += a * B[l, 6]; v7 += a * B[l, 7]
                v8 += a * B[l, 8]; v9 += a * B[l, 9]; v10 += a * B[l, 10]; v11 += a * B[l, 11]
                v12 += a * B[l, 12]; v13 += a * B[l, 13]; v14 += a * B[l, 14]; v15 += a * B[l, 15]
        out[i, 0] = v0; out[i, 1] = v1; out[i, 2] = v2; out[i, 3] = v3; out[i, 4] = v4; out[i, 5] = v5
        out[i, 6] = v6; out[i, 7] = v7; out[i, 8] = v8; out[i, 9] = v9; out[i, 10] = v10; out[i, 11] = v11
        out[i, 12] = v12; out[i, 13] = v13; out[i, 14] = v14; out[i, 15] = v15


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _normalise_with_output_map(xn, nq, E0, Ep, P):
    """Normalise the quaternion of the raw RK4 result xn (13,) of norm nq in place and write the
    tangent output map's quaternion block P = E+(qn) (I - qn qn^T) / nq (3x4) (the other rows of
    the map are an identity selection); E0, Ep: scratch of ``_tangent_into``."""
    for i in range(3, 7):
        xn[i] /= nq
    _tangent_into(xn[3:7], E0, Ep)
    for i in range(3):
        for j in range(4):
            acc_ = 0.0
            for l in range(4):
                nl = (1.0 if l == j else 0.0) - xn[3 + l] * xn[3 + j]
                acc_ += Ep[i, l] * nl
            P[i, j] = acc_ / nq


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _jac_workspace(nu, want_d):
    ncol = 12 + nu + (6 if want_d else 0)
    Ein = np.zeros((13, 12))  # the tangent input map; its quaternion block is written per knot
    for i in range(3):
        Ein[i, i] = 1.0
    for i in range(6):
        Ein[7 + i, 6 + i] = 1.0
    return (np.empty((3, 3)), np.empty((3, 4)), np.empty((4, 13)), np.zeros((4, 13, 13)), np.zeros((4, 13, 6)),
            np.empty(13), np.zeros((13, ncol)), np.zeros((13, ncol)), np.zeros((13, ncol)), np.zeros((13, ncol)),
            np.empty((3, 4)), np.empty((4, 3)), np.empty((3, 4)), Ein, np.empty((12, ncol)))


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def _step_jac_into(x, u, dW, dB, dt, m, g, J, Jinv, Bal, G, xn, A, Bu, Bd, want_d, ws):
    """Exact Jacobians of the RK4 step in tangent coordinates, written into A (12x12), Bu (12x4),
    Bd (12x6, only if want_d). ``ws`` is scratch from ``_jac_workspace`` (reused across knots; no
    allocation here)."""
    h = dt
    nu = G.shape[1]
    R, tmp34, K, Fs, Ds, xs, S, dk, acc, T, P, E0, Ep, Ein, out = ws
    _cont_jac(x, u, dW, dB, m, g, J, Jinv, Bal, R, K[0], Fs[0], Ds[0], tmp34, False)
    for i in range(13):
        xs[i] = x[i] + 0.5 * h * K[0, i]
    _cont_jac(xs, u, dW, dB, m, g, J, Jinv, Bal, R, K[1], Fs[1], Ds[1], tmp34, False)
    for i in range(13):
        xs[i] = x[i] + 0.5 * h * K[1, i]
    _cont_jac(xs, u, dW, dB, m, g, J, Jinv, Bal, R, K[2], Fs[2], Ds[2], tmp34, False)
    for i in range(13):
        xs[i] = x[i] + h * K[2, i]
    _cont_jac(xs, u, dW, dB, m, g, J, Jinv, Bal, R, K[3], Fs[3], Ds[3], tmp34, False)
    # Tangent input map E (13x12) applied up front: propagate dk/d(dx_tangent) (13x12).
    _tangent_into(x[3:7], E0, Ep)
    for i in range(4):
        for j in range(3):
            Ein[3 + i, 3 + j] = E0[i, j]
    ncol = 12 + nu + (6 if want_d else 0)
    # S = [Ein | 0 | 0]: d(x)/d(dx, u, d)
    for i in range(13):
        for j in range(12):
            S[i, j] = Ein[i, j]
        for j in range(12, ncol):
            S[i, j] = 0.0
        for j in range(ncol):
            acc[i, j] = 0.0
    coef = (0.5 * h, 0.5 * h, h)
    wts = (1.0, 2.0, 2.0, 1.0)
    # stage 1: dk1 = F1 S + [0 | G | D1]
    for s in range(4):
        if s == 0:
            _mm(Fs[s], S, dk)
        else:
            c = coef[s - 1]
            for i in range(13):
                for j in range(ncol):
                    T[i, j] = S[i, j] + c * dk[i, j]
            _mm(Fs[s], T, dk)
        for i in range(13):
            for j in range(nu):
                dk[i, 12 + j] += G[i, j]
            if want_d:
                for j in range(6):
                    dk[i, 12 + nu + j] += Ds[s, i, j]
        w = wts[s]
        for i in range(13):
            for j in range(ncol):
                acc[i, j] += w * dk[i, j]
    # raw next state and Jacobian X = S + h/6 acc
    for i in range(13):
        xn[i] = x[i] + (h / 6.0) * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
        for j in range(ncol):
            T[i, j] = S[i, j] + (h / 6.0) * acc[i, j]
    nq = np.sqrt((xn[3] * xn[3]) + (xn[4] * xn[4]) + (xn[5] * xn[5]) + (xn[6] * xn[6]))
    if not (nq > 0.0 and np.isfinite(nq)):
        xn[:] = np.nan
        A[:, :] = np.nan
        Bu[:, :] = np.nan
        if want_d:
            Bd[:, :] = np.nan
        return
    _normalise_with_output_map(xn, nq, E0, Ep, P)

    for j in range(ncol):
        for i in range(3):
            out[i, j] = T[i, j]
            out[3 + i, j] = P[i, 0] * T[3, j] + P[i, 1] * T[4, j] + P[i, 2] * T[5, j] + P[i, 3] * T[6, j]
        for i in range(6):
            out[6 + i, j] = T[7 + i, j]
    for i in range(12):
        for j in range(12):
            A[i, j] = out[i, j]
        for j in range(nu):
            Bu[i, j] = out[i, 12 + j]
        if want_d:
            for j in range(6):
                Bd[i, j] = out[i, 12 + nu + j]


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def step_jac(x, u, dW, dB, dt, m, g, J, Jinv, Bal):
    """x_next (13,), A (12x12), Bu (12x4), Bd (12x6): exact Jacobians of ``step`` in tangent coords."""
    G = input_matrix(m, Jinv, Bal)
    xn = np.empty(13)
    A = np.empty((12, 12))
    Bu = np.empty((12, Bal.shape[1]))
    Bd = np.empty((12, 6))
    _step_jac_into(x, u, dW, dB, dt, m, g, J, Jinv, Bal, G, xn, A, Bu, Bd, True, _jac_workspace(Bal.shape[1], True))
    return xn, A, Bu, Bd


@njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True, fastmath=FASTMATH)
def _vjp_workspace(nu, nv):
    """Scratch of ``_step_vjp_into`` for up to nv vectors: T (3, 3, 4), stage rates K (4x13), stage
    states Xs (4x13), next state, E0, Ep, P, adjoints bar_x, bar_k, sum bar_k, mu, F^T bar_k (nv, 13)."""
    return (np.empty((3, 3, 4)), np.empty((4, 13)), np.empty((4, 13)), np.empty(13), np.empty((4, 3)),
            np.empty((3, 4)), np.empty((3, 4)), np.empty((nv, 13)), np.empty((nv, 13)), np.empty((nv, 13)),
            np.empty((nv, 13)), np.empty((nv, 13)))


@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def _step_vjp_into(x, u, dW, dB, dt, m, g, J, Jinv, Bal, G, Wv, nv, ATw, BTw, ws):
    """Reverse-mode vector-Jacobian products of the RK4 step (``_step_into``) in tangent
    coordinates, without forming A, B: for each of the first ``nv`` rows w of Wv (., 12), the row
    of ATw (., 12) gets A^T w and the row of BTw (., nu) gets B^T w, with A, B those of
    ``_step_jac_into`` (equal up to round-off). ``ws``: ``_vjp_workspace(nu, >= nv)``.

    The chain of ``_step_jac_into`` transposed: mu = P^T w (P the 12x13 output map of the
    normalised quaternion), a_s = (h / 6) (1, 2, 2, 1)_s mu; stage 4 bar_k4 = a_4,
    bar_x4 = F4^T bar_k4; bar_k3 = a_3 + h bar_x4, bar_x3 = F3^T bar_k3; bar_k2 = a_2 + h/2 bar_x3;
    bar_k1 = a_1 + h/2 bar_x2; bar_x = mu + sum_s bar_x_s; A^T w = Ein^T bar_x and, f being affine
    in u with the constant G (``input_matrix``), B^T w = G^T sum_s bar_k_s. F_s^T bar_k_s at the
    stage states by ``_cont_vjp`` (F_s never formed): per knot four ``_cont_r`` calls and four
    ``_cont_vjp`` (shared by the nv vectors). A non-finite step writes NaN."""
    h = dt
    nu = G.shape[1]
    T, K, Xs, xn, E0, Ep, P, bx, bk, sk, mu, tv = ws
    for i in range(13):
        Xs[0, i] = x[i]
    _cont_r(x, u, dW, dB, m, g, J, Jinv, Bal, K[0])
    for i in range(13):
        Xs[1, i] = x[i] + 0.5 * h * K[0, i]
    _cont_r(Xs[1], u, dW, dB, m, g, J, Jinv, Bal, K[1])
    for i in range(13):
        Xs[2, i] = x[i] + 0.5 * h * K[1, i]
    _cont_r(Xs[2], u, dW, dB, m, g, J, Jinv, Bal, K[2])
    for i in range(13):
        Xs[3, i] = x[i] + h * K[2, i]
    _cont_r(Xs[3], u, dW, dB, m, g, J, Jinv, Bal, K[3])
    for i in range(13):  # raw next state
        xn[i] = x[i] + (h / 6.0) * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
    nq = np.sqrt((xn[3] * xn[3]) + (xn[4] * xn[4]) + (xn[5] * xn[5]) + (xn[6] * xn[6]))
    if not (nq > 0.0 and np.isfinite(nq)):
        for r in range(nv):
            for i in range(12):
                ATw[r, i] = np.nan
            for i in range(nu):
                BTw[r, i] = np.nan
        return
    _normalise_with_output_map(xn, nq, E0, Ep, P)
    _tangent_into(x[3:7], E0, Ep)  # the input map's quaternion block (E0 at x)
    for r in range(nv):
        w = Wv[r]
        for i in range(3):  # mu = P^T w (13,)
            mu[r, i] = w[i]
        for j in range(4):
            mu[r, 3 + j] = P[0, j] * w[3] + P[1, j] * w[4] + P[2, j] * w[5]
        for i in range(6):
            mu[r, 7 + i] = w[6 + i]
        for i in range(13):
            bx[r, i] = mu[r, i]
            sk[r, i] = 0.0
            tv[r, i] = 0.0  # bar_x of the later stage (0 after stage 4)
    coef = (0.5 * h, 0.5 * h, h)  # stage s + 1's state is x + coef[s] k_s
    wts = (1.0, 2.0, 2.0, 1.0)
    for s in range(3, -1, -1):
        c = coef[s] if s < 3 else 0.0
        a = (h / 6.0) * wts[s]
        for r in range(nv):
            for i in range(13):
                b = a * mu[r, i] + c * tv[r, i]
                bk[r, i] = b
                sk[r, i] += b
        _cont_vjp(Xs[s], bk, nv, dW, m, g, J, Jinv, T, tv)  # tv = F_s^T bar_k_s
        for r in range(nv):
            for i in range(13):
                bx[r, i] += tv[r, i]
    for r in range(nv):
        for i in range(3):  # A^T w = Ein^T bar_x
            ATw[r, i] = bx[r, i]
        for j in range(3):
            ATw[r, 3 + j] = E0[0, j] * bx[r, 3] + E0[1, j] * bx[r, 4] + E0[2, j] * bx[r, 5] + E0[3, j] * bx[r, 6]
        for i in range(6):
            ATw[r, 6 + i] = bx[r, 7 + i]
        for j in range(nu):  # B^T w = G^T sum_s bar_k_s
            acc = 0.0
            for i in range(13):
                acc += G[i, j] * sk[r, i]
            BTw[r, j] = acc


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def step_vjp(x, u, dW, dB, dt, m, g, J, Jinv, Bal, w):
    """(A^T w (12,), B^T w (nu,)) of ``step`` in tangent coordinates (``_step_vjp_into``), w (12,)."""
    nu = Bal.shape[1]
    ATw = np.empty((1, 12))
    BTw = np.empty((1, nu))
    Wv = np.empty((1, 12))
    Wv[0] = w
    _step_vjp_into(x, u, dW, dB, dt, m, g, J, Jinv, Bal, input_matrix(m, Jinv, Bal), Wv, 1, ATw, BTw,
                   _vjp_workspace(nu, 1))
    return ATw[0], BTw[0]


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def rollout(x0, U, dW, dB, dt, m, g, J, Jinv, Bal):
    N = U.shape[0]
    X = np.empty((N + 1, 13))
    for i in range(13):  # element by element: a row assignment compiles numba's shape-error formatting
        X[0, i] = x0[i]
    w = np.empty((5, 13))
    for k in range(N):
        _step_into(X[k], U[k], dW, dB, dt, m, g, J, Jinv, Bal, X[k + 1], w)
    return X


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def linearize(X, U, dW, dB, dt, m, g, J, Jinv, Bal):
    """Batched Jacobians over the horizon: A (N,12,12), B (N,12,4)."""
    N = U.shape[0]
    A = np.empty((N, 12, 12))
    B = np.empty((N, 12, U.shape[1]))
    G = input_matrix(m, Jinv, Bal)
    xn = np.empty(13)
    Bd = np.empty((12, 6))
    ws = _jac_workspace(U.shape[1], False)
    for k in range(N):
        _step_jac_into(X[k], U[k], dW, dB, dt, m, g, J, Jinv, Bal, G, xn, A[k], B[k], Bd, False, ws)
    return A, B


class QuadrotorModel:
    """Convenience wrapper (plain numpy in, numpy out) around the compiled kernels.

    ``d_W`` is a world-frame wrench, ``d_B`` a body-frame generalized force (eq. 46); both default
    to zero and are held constant over a step.
    """

    nx = NX
    ndx = NDX
    nu = NU

    def __init__(self, params: QuadrotorParams):
        self.params = params
        self.arrays = model_arrays(self.params)

    @staticmethod
    def _d(d):
        if d is None:
            return np.zeros(6)
        arr = np.asarray(d, dtype=float)
        if arr.shape != (6,):
            raise ValueError(f"disturbance wrench must have shape (6,), got {arr.shape}")
        return arr

    def _check_u(self, u):
        arr = np.asarray(u, dtype=float)
        if arr.shape != (NU,):
            raise ValueError(f"input must be 4 rotor thrusts, got shape {arr.shape}")
        return arr

    @staticmethod
    def _x(x):
        arr = np.asarray(x, dtype=float)
        if arr.shape != (NX,):
            raise ValueError(f"state must have shape ({NX},) [p, q(wxyz), v_B, w_B], got shape {arr.shape}")
        return arr

    @staticmethod
    def _U(U):
        arr = np.ascontiguousarray(U, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != NU:
            raise ValueError(f"input sequence must have shape (N, {NU}), got shape {arr.shape}")
        return arr

    def continuous(self, x, u, d_W=None, d_B=None):
        return continuous(self._x(x), self._check_u(u), self._d(d_W), self._d(d_B), *self.arrays)

    def step(self, x, u, dt, d_W=None, d_B=None):
        return step(self._x(x), self._check_u(u), self._d(d_W), self._d(d_B), float(dt), *self.arrays)

    def step_jac(self, x, u, dt, d_W=None, d_B=None):
        return step_jac(self._x(x), self._check_u(u), self._d(d_W), self._d(d_B), float(dt),
                        *self.arrays)

    def rollout(self, x0, U, dt, d_W=None, d_B=None):
        return rollout(self._x(x0), self._U(U), self._d(d_W),
                       self._d(d_B), float(dt), *self.arrays)

    def linearize(self, X, U, dt, d_W=None, d_B=None):
        U = self._U(U)
        X = np.ascontiguousarray(X, float)
        if X.shape != (U.shape[0] + 1, NX):
            raise ValueError(f"state trajectory must have shape ({U.shape[0] + 1}, {NX}), got {X.shape}")
        return linearize(X, U, self._d(d_W),
                         self._d(d_B), float(dt), *self.arrays)
