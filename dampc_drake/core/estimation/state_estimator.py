"""Sensors and state estimation of a realistic loop (plain numpy/numba, no Drake).

The controllers of the paper (Sec. IV-V) read the full state x = [p_W, q_WB, v_B, w_B] (13). On a
vehicle that state is estimated from sensors; this module holds the numerics of

* a motion-capture pose sensor (:func:`mocap_measure`): position and attitude with white noise at
  the capture rate;
* an IMU (:func:`imu_measure`): rate gyro and accelerometer in body axes, each with white noise
  (given as a noise *density*), a turn-on bias and a bias random walk;
* a state estimator (:class:`StateEstimator`) fusing them into the 13-state.

Default sensor figures (:class:`SensorDefaults`) are the datasheet range of the sensors of a 2 kg
research quadrotor: an optical motion-capture system (Vicon / OptiTrack class: ~0.1-1 mm position
and ~0.1-0.5 deg attitude jitter at 100-360 Hz; we take the pessimistic end, 1 mm / 0.5 deg at
100 Hz) and the flight controller's MEMS IMU (ICM-42688-P class, as on Pixhawk-6-class boards:
gyro noise density 2.8 mdps/sqrt(Hz) = 4.9e-5 rad/s/sqrt(Hz), accelerometer 70 ug/sqrt(Hz) =
6.9e-4 m/s^2/sqrt(Hz); residual biases after the usual pre-flight calibration ~0.1 deg/s and
~2 mg, i.e. 2e-3 rad/s and 0.02 m/s^2; in-run bias random walk 1e-5 rad/s/sqrt(s) and
1e-4 m/s^2/sqrt(s)). The IMU samples at the plant rate (1 kHz).

A white noise of density N sampled every dt has standard deviation N / sqrt(dt) per sample; a bias
random walk of density B moves by B sqrt(dt) per sample.

Randomness is counter-based: the normal deviates of sample ``tick`` of stream ``stream`` are a pure
function of (seed, stream, tick) (:func:`normals`), so a simulation that is cloned or restarted from
the same Context draws the same numbers (no generator state outside the Context).

Estimator (documented choice and tuning)
---------------------------------------
* Attitude: the quaternion is propagated with the bias-corrected gyro (mean of the last two
  samples, one exponential map per IMU sample) and corrected at every motion-capture sample by
  the complementary (steady-state Kalman) law  q <- q exp(k_q delta),  delta = log(q^-1 q_meas)
  (body axes), with a PI bias estimate  b_g <- b_g - k_i T delta.  Tuning: correction rate
  alpha = k_q / T = ``attitude_rate`` [1/s] (default 1 1/s: the gyro's turn-on bias is learnt in
  ~4 s; a faster rate lets the capture's attitude jitter into the bias estimate and the rates),
  critically damped PI: k_i = alpha^2 / 4.
* Position / velocity: a Kalman filter per world axis on (p, v, b_a) (b_a: accelerometer bias
  expressed in the world frame, a constant-plus-random-walk state; exact for a level vehicle,
  a first-order approximation under tilt), driven by the accelerometer rotated with the estimated
  attitude, a_W = R(q) f_B - g e_z - b_a, and corrected by the captured position. Its process
  noise comes from the accelerometer's noise density and bias random walk, its measurement noise
  from the capture's position noise, so it needs no hand tuning. The three axes share one
  covariance (same noise model, same measurements).
* Angular velocity: the bias-corrected gyro sample. Body velocity: R(q)^T v_W.

The estimate of tick k uses the IMU sample of tick k and every capture sample up to tick k. With
all noise levels zero and the estimator kind ``exact`` the loop sees the true state (the ideal
loop of the paper); the Kalman estimator with zero noise reproduces the state to ~1e-9.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

from ..model.lie import quat_exp, quat_log, quat_mul, quat_to_rot
from ..model.params import NX

NOISE_BLOCK = 1024  # samples per cached block of normal deviates

STREAM_MOCAP, STREAM_IMU, STREAM_BIAS = 1, 2, 3


@lru_cache(maxsize=64)
def _block(seed: int, stream: int, block: int, width: int) -> np.ndarray:
    rng = np.random.default_rng([int(seed), int(stream), int(block), int(width)])
    out = rng.standard_normal((NOISE_BLOCK, width))
    out.setflags(write=False)
    return out


def normals(seed: int, stream: int, tick: int, width: int) -> np.ndarray:
    """Standard normal deviates (width,) of sample ``tick`` of ``stream``: a pure function of its
    arguments (counter-based; blocks of NOISE_BLOCK samples are cached)."""
    tick = int(tick)
    if tick < 0:
        raise ValueError(f"tick must be >= 0, got {tick}")
    b, i = divmod(tick, NOISE_BLOCK)
    return _block(int(seed), int(stream), b, int(width))[i]


@dataclass(frozen=True)
class SensorDefaults:
    """Datasheet-range defaults (module docstring). SI units."""

    mocap_rate_hz: float = 100.0
    mocap_position_std_m: float = 1e-3
    mocap_attitude_std_rad: float = float(np.deg2rad(0.5))
    gyro_noise_density: float = 4.9e-5  # rad/s/sqrt(Hz)
    gyro_bias_std: float = 2e-3  # rad/s, turn-on (after calibration)
    gyro_bias_walk: float = 1e-5  # rad/s/sqrt(s)
    accel_noise_density: float = 6.9e-4  # m/s^2/sqrt(Hz)
    accel_bias_std: float = 2e-2  # m/s^2, turn-on (after calibration)
    accel_bias_walk: float = 1e-4  # m/s^2/sqrt(s)
    attitude_rate: float = 1.0  # 1/s, complementary-filter correction rate


# --- sensors ----------------------------------------------------------------------------------

def mocap_measure(x, position_std: float, attitude_std: float, n6) -> tuple:
    """(p_meas (3), q_meas (4)) of the true state x with normal deviates n6 (6,):
    p + sigma_p n[0:3], q exp(sigma_att n[3:6]) (attitude noise in body axes)."""
    x = np.asarray(x, float)
    p = x[0:3] + position_std * n6[0:3]
    q = quat_mul(x[3:7], quat_exp(attitude_std * np.asarray(n6[3:6], float)))
    return p, q / np.linalg.norm(q)


def specific_force_body(x_prev, x, dt: float, gravity: float) -> np.ndarray:
    """Accelerometer's true reading over a plant step: the mean world acceleration
    (v_W(k) - v_W(k-1)) / dt minus gravity, in the body axes of x (k)."""
    R0 = quat_to_rot(np.ascontiguousarray(x_prev[3:7]))
    R1 = quat_to_rot(np.ascontiguousarray(x[3:7]))
    a_W = (R1 @ x[7:10] - R0 @ x_prev[7:10]) / dt
    a_W[2] += gravity
    return R1.T @ a_W


def imu_measure(x_prev, x, dt, gravity, bias_g, bias_a, gyro_std, accel_std, n6) -> tuple:
    """(gyro (3), accel (3)): w_B + b_g + sigma_g n[0:3], f_B + b_a + sigma_a n[3:6]."""
    gyro = np.asarray(x[10:13], float) + bias_g + gyro_std * n6[0:3]
    accel = specific_force_body(np.asarray(x_prev, float), np.asarray(x, float), dt, gravity) + bias_a + accel_std * n6[3:6]
    return gyro, accel


# --- estimator ----------------------------------------------------------------------------------
# Estimator state vector (EST_SIZE): q (4) | b_g (3) | X (3 axes x [p, v, b_a], row-major 9) |
# P (3x3 shared covariance, 9) | last gyro (3) | last capture sequence number (1)
IQ, IBG, IX, IP, IGY, ISEQ = slice(0, 4), slice(4, 7), slice(7, 16), slice(16, 25), slice(25, 28), 28
EST_SIZE = 29


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _estimator_kernel(s, gyro, accel, mp, mq, new_capture, seq, dt, g, F, Qd, r_p, k_q, k_i, T_cap):
    out = s.copy()
    q = s[0:4].copy()
    bg = s[4:7].copy()
    X = s[7:16].copy().reshape(3, 3)
    P = s[16:25].copy().reshape(3, 3)
    gyro_prev = s[25:28]
    # attitude propagation with the mean of the last two bias-corrected gyro samples
    w = 0.5 * (gyro + gyro_prev) - bg
    q = quat_mul(q, quat_exp(w * dt))
    q = q / np.sqrt((q[0] * q[0]) + (q[1] * q[1]) + (q[2] * q[2]) + (q[3] * q[3]))
    R = quat_to_rot(q)
    a_W = R @ accel
    a_W[2] -= g
    # Kalman predict (per world axis; shared covariance)
    for i in range(3):
        p, v, b = X[i, 0], X[i, 1], X[i, 2]
        a = a_W[i] - b
        X[i, 0] = p + v * dt + 0.5 * a * dt * dt
        X[i, 1] = v + a * dt
    P = F @ P @ F.T + Qd
    if new_capture:
        # Kalman correction on position (H = [1, 0, 0])
        S = P[0, 0] + r_p
        L = P[:, 0] / S
        for i in range(3):
            innov = mp[i] - X[i, 0]
            for j in range(3):
                X[i, j] += L[j] * innov
        Pn = P - np.outer(L, P[0, :])
        P = 0.5 * (Pn + Pn.T)
        # complementary attitude correction + PI gyro-bias estimate
        qc = np.array([q[0], -q[1], -q[2], -q[3]])
        dq = quat_mul(qc, mq)
        delta = quat_log(dq)
        q = quat_mul(q, quat_exp(k_q * delta))
        q = q / np.sqrt((q[0] * q[0]) + (q[1] * q[1]) + (q[2] * q[2]) + (q[3] * q[3]))
        bg = bg - k_i * T_cap * delta
        out[28] = seq
    out[0:4] = q
    out[4:7] = bg
    out[7:16] = X.reshape(9)
    out[16:25] = P.reshape(9)
    out[25:28] = gyro
    return out


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _estimate_kernel(s, gyro):
    x = np.empty(13)
    q = s[0:4]
    R = quat_to_rot(q)
    X = s[7:16].reshape(3, 3)
    vW = np.array([X[0, 1], X[1, 1], X[2, 1]])
    x[0] = X[0, 0]
    x[1] = X[1, 0]
    x[2] = X[2, 0]
    x[3:7] = q
    x[7:10] = R.T @ vW
    x[10:13] = gyro - s[4:7]
    return x


class StateEstimator:
    """Kalman / complementary estimator of the module docstring. Stateless: the estimator state is
    a vector (EST_SIZE,) kept by the caller (the Drake system keeps it in its Context).

    ``dt``: IMU period [s]; ``capture_period``: motion-capture period [s]; noise figures as in
    :class:`SensorDefaults` (zero allowed: the filter then trusts the noise-free sensor)."""

    def __init__(self, dt: float, capture_period: float, position_std: float, accel_noise_density: float,
                 accel_bias_walk: float, attitude_rate: float = 1.0, gravity: float = 9.81,
                 accel_bias_std: float = 2e-2, attitude_std: float = 0.0):
        self.dt = float(dt)
        self.T_cap = float(capture_period)
        self.g = float(gravity)
        dt = self.dt
        self.F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
        sa2 = (accel_noise_density ** 2) / dt  # per-sample accel variance
        G = np.array([0.5 * dt * dt, dt, 0.0])
        self.k_q = min(1.0, float(attitude_rate) * self.T_cap)
        # Attitude-estimate error leaks gravity into a_W: an error of std sigma_th (capture jitter
        # through the complementary gain) correlated over 1/alpha acts like a bias walking with
        # density sqrt(2 alpha) g sigma_th; it is added to the bias state's random walk.
        sig_th = float(attitude_std) * np.sqrt(self.k_q / max(2.0 - self.k_q, 1e-12))
        self.tilt_walk = np.sqrt(2.0 * float(attitude_rate)) * float(gravity) * sig_th
        walk2 = accel_bias_walk ** 2 + self.tilt_walk ** 2
        self.Qd = sa2 * np.outer(G, G) + np.diag([0.0, 0.0, walk2 * dt])
        # a floor keeps the filter from locking when every noise is zero (the gain then tends to 1)
        self.r_p = max(float(position_std) ** 2, 1e-18)
        self.Qd = self.Qd + np.diag([1e-18, 1e-18, 0.0])
        self.k_i = (float(attitude_rate) ** 2) / 4.0
        self.P0 = np.diag([self.r_p, 1e-6, max(accel_bias_std, 1e-9) ** 2])

    def initial(self, p_meas, q_meas, gyro=None) -> np.ndarray:
        """Estimator state at rest at the first capture sample: v = 0, biases 0."""
        s = np.zeros(EST_SIZE)
        s[IQ] = np.asarray(q_meas, float) / np.linalg.norm(q_meas)
        X = np.zeros((3, 3))
        X[:, 0] = p_meas
        s[IX] = X.ravel()
        s[IP] = self.P0.ravel()
        s[IGY] = np.zeros(3) if gyro is None else gyro
        s[ISEQ] = 0.0
        return s

    def update(self, s, gyro, accel, p_meas, q_meas, seq: float) -> np.ndarray:
        """One IMU tick; a capture correction when ``seq`` differs from the last one used."""
        new = float(seq) != float(s[ISEQ])
        return _estimator_kernel(np.asarray(s, float), np.asarray(gyro, float), np.asarray(accel, float),
                                 np.asarray(p_meas, float), np.asarray(q_meas, float), new, float(seq),
                                 self.dt, self.g, self.F, self.Qd, self.r_p, self.k_q, self.k_i, self.T_cap)

    @staticmethod
    def estimate(s) -> np.ndarray:
        """The 13-state estimate [p_W, q_WB, v_B, w_B] from an estimator state."""
        s = np.asarray(s, float)
        return _estimate_kernel(s, s[IGY].copy())

    def steady_velocity_increment_std(self, n_iter: int = 20000) -> float:
        """Standard deviation per IMU sample of the velocity estimate's increments that are not
        the true velocity's (averaged over a capture period): accelerometer noise every sample plus
        the Kalman velocity correction at each capture sample. The observer gain rule
        (``core.estimation.ndob.design_gains``) uses it as the translational measurement noise."""
        P = self.P0.copy()
        n = max(1, int(round(self.T_cap / self.dt)))
        sa2 = self.Qd[1, 1]
        for _ in range(n_iter // n + 10):
            for _ in range(n):
                P = self.F @ P @ self.F.T + self.Qd
            S = P[0, 0] + self.r_p
            L = P[:, 0] / S
            P = P - np.outer(L, P[0, :])
        var = sa2 + (L[1] ** 2) * S / n
        return float(np.sqrt(var))


def state_error(x_hat, x) -> np.ndarray:
    """(position error [m] (3), attitude error [rad] (3, body), body-velocity error (3), rate error (3))."""
    x_hat = np.asarray(x_hat, float)
    x = np.asarray(x, float)
    qc = np.array([x[3], -x[4], -x[5], -x[6]])
    dth = quat_log(quat_mul(qc, np.ascontiguousarray(x_hat[3:7])))
    return np.concatenate([x_hat[0:3] - x[0:3], dth, x_hat[7:10] - x[7:10], x_hat[10:13] - x[10:13]])


assert NX == 13
