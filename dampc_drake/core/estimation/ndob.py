"""Nonlinear disturbance observer (NDOB) of paper Sec. III-A (eq. 13-18) for the quadrotor (Sec. V-A).

Structure (Fig. 3): a *nominal* copy of the robot, eq. 14, is integrated with the applied input u and
the current estimate d_hat; the estimate is a PD law on the nominal-minus-real error, eq. 18::

    d_hat = -(K + I / gamma^2) (e_dot + kp e),     e = q_n - q_r on the configuration manifold.

Conventions (quadrotor)
-----------------------
* ``d_hat`` (6,) is the body-frame generalized force of eq. 46 (force in body axes [N], torque in
  body axes [N m]); it is applied to the nominal model as ``d_B``. :func:`body_to_world` expresses
  it in the world frame with the attitude of the nominal body (the frame it acts in).
* e (6,) = ``config_error(p_n, q_n, p_r, q_r)`` = log(g_r^-1 g_n), the SE(3) *right* difference,
  twist order (v, w). The paper prints log(q1^-1 q0) for q1 - q0, which is the negative of this;
  with body velocities as generalized velocities only the right difference gives
  d/dt e ~= xi_n - xi_r, which eq. 15/18 assume (``tests/test_ndob.py`` checks the sign: with the
  printed sign the nominal runs away from the real state).
* e_dot (6,) = [v_n - v_r, w_n - w_r] (body velocities). This is the first-order form of the exact
  right-trivialised derivative  e_dot = J_r(e)^-1 (xi_n - Ad_{exp(-e)} xi_r); the neglected terms are
  O(|e| |xi_r|). They do not bias the estimate at equilibrium: d_hat is fixed by the velocity
  equation (nominal acceleration = real acceleration), the kinematic approximation only moves the
  equilibrium value of e.

Timing (one call of :meth:`QuadrotorNdob.update` at tick k)
-----------------------------------------------------------
Inputs: x_n(k-1), d_hat(k-1), the real state x_r(k) measured now and the input u applied over
[t_{k-1}, t_k). Order: **nominal step first, then the estimate from the error after the step**::

    x_n(k)   = RK4 step of eq. 14 from x_n(k-1) with u and d_hat(k-1) over dt
    d_hat(k) = -(K + I/gamma^2) (e_dot(x_n(k), x_r(k)) + kp e(x_n(k), x_r(k)))

so x_n(k) and x_r(k) are compared at the same instant and the returned nominal state is the
current one (the DA-MPC starts from it, eq. 37c). In a Drake diagram the input port read at tick k
holds the controller's pre-tick output, i.e. exactly the u applied over the last observer period.

Discrete stability
------------------
Per channel (mass M_i, C = 0) the explicit observer is the linear map on (e, e_dot) with
a = dt (K_i + 1/gamma^2) / M_i; it is stable iff its spectral radius is < 1, approximately
a < 2. For the quadrotor's smallest inertia (0.0406 kg m^2) at dt = 1 ms and gamma^2 = 0.02 this is
a = 1.23 + K_i / 40.6: K_rot < 31. :func:`discrete_spectral_radius` computes it and the observers
refuse unstable gains (ValueError naming the channel).

Default gains (documented choice): K = (3000, 3000, 3000, 10, 10, 10), kp = 3 1/s, gamma^2 = 0.02.
Per channel (C = 0) the error obeys M e'' = -(K + 1/gamma^2)(e' + kp e) - d: a fast mode of rate
(K + 1/gamma^2)/M and a slow mode of rate kp. The estimate error is M e'', i.e. the fast mode plus a
slow tail of relative size kp M / (K + 1/gamma^2) (paper's Remark 1: w contains M kp e_dot).
* Translational: K + 1/gamma^2 = 3050 N s/m: fast rate 3050 / 2.18 = 1400 rad/s (a = 1.40, inside
  the discrete limit a < 2), slow tail 3 * 2.18 / 3050 = 0.2 %. Why this large: DA-MPC regulates the
  *nominal* state (eq. 37c), and at steady state x_n sits e = d / ((K + 1/gamma^2) kp) away from x_r,
  so that offset is the DA-MPC's steady-state error: 0.33 mm for 3 N here, 1.8 mm with K = 500
  (where the L1-NMPC, 0.35 mm, would beat DA-MPC on a matched force). On a real, noisy vehicle a
  high observer gain amplifies measurement noise; our plant is noise-free.
* Rotational: K + 1/gamma^2 = 60 gives a = 1.48 / 1.44 / 0.74 (x / y / z), spectral radius 0.48:
  a decaying sign-alternating mode that dies within ~10 steps. K_rot = 10 is the smallest entry of
  K and sets lambda_min(K_bar) of Theorem 2 (for kp = 1 exactly lambda_min(K)), so larger is better
  for the bound; 10 keeps a margin of ~2x on the stability limit (K_rot < 31 at gamma^2 = 0.02).
* kp = 3: the steady nominal-real offset is e = -d / ((K + 1/gamma^2) kp) (0.33 mm for 3 N), while
  3 kp^2 c gamma^2 (c = m^2) = 2.6 stays well below lambda_min(K_bar) = 17.1, so the approximation
  (28) behind Theorem 2 is reasonable (eq. 34 is 8 % above eq. 30). A large kp (e.g. 17, critical
  damping) shrinks the offset but makes (28) false.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numba import njit

from ..model.lie import config_error, quat_to_rot
from ..model.params import FASTMATH, ND, NU, NX, QuadrotorParams
# FASTMATH (strict IEEE, core/model/params.py): a change of it must also change this file, since numba's
# cache checks only the kernel's own source file (an unchanged file would keep the old machine code).
from ..validation import finite_vector
from ..model.quadrotor import _step_into, model_arrays

DEFAULT_K = (3000.0, 3000.0, 3000.0, 10.0, 10.0, 10.0)


@dataclass(frozen=True)
class NdobParams:
    """Gains of eq. 18. ``K`` may be given as an n-vector or an n x n *diagonal* matrix."""

    K: tuple = DEFAULT_K  # diagonal of K > 0 [N s/m for forces, N m s/rad for torques]
    kp: float = 3.0  # K_p = kp I > 0 [1/s]
    gamma2: float = 0.02  # gamma^2 > 0 [same units as 1/K]; 0.02 (paper Fig. 9b)
    dt: float = 1e-3  # observer step [s] (1 kHz)

    def __post_init__(self):
        K = np.array(self.K, dtype=float)
        if K.ndim == 2:
            if K.shape[0] != K.shape[1]:
                raise ValueError(f"K must be a vector or a square diagonal matrix, got shape {K.shape}")
            off = K - np.diag(np.diag(K))
            if np.any(off != 0.0):
                raise ValueError(f"K must be diagonal (eq. 18), got off-diagonal entries in {self.K!r}")
            K = np.diag(K).copy()
        if K.ndim != 1 or K.size == 0:
            raise ValueError(f"K must be a non-empty vector of diagonal gains, got {self.K!r}")
        if not np.all(np.isfinite(K)) or np.any(K <= 0):
            raise ValueError(f"K must be positive definite: all diagonal gains finite and > 0, got {K.tolist()}")
        for name in ("kp", "gamma2", "dt"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        object.__setattr__(self, "K", tuple(K.tolist()))
        object.__setattr__(self, "kp", float(self.kp))
        object.__setattr__(self, "gamma2", float(self.gamma2))
        object.__setattr__(self, "dt", float(self.dt))

    @classmethod
    def from_gamma(cls, gamma: float, **kw) -> "NdobParams":
        """Build from gamma itself (not its square); gamma must be > 0."""
        if not (np.isfinite(gamma) and gamma > 0):
            raise ValueError(f"gamma must be a positive finite number, got {gamma!r}")
        return cls(gamma2=float(gamma) ** 2, **kw)

    @property
    def n(self) -> int:
        return len(self.K)

    @property
    def gamma(self) -> float:
        return float(np.sqrt(self.gamma2))

    @property
    def K_diag(self) -> np.ndarray:
        return np.array(self.K)

    @property
    def K_gamma(self) -> np.ndarray:
        """Diagonal of K + I / gamma^2 (the gain of eq. 18)."""
        return np.array(self.K) + 1.0 / self.gamma2


def discrete_spectral_radius(ndob: NdobParams, M_diag, scheme: str = "rk4") -> np.ndarray:
    """Per-channel spectral radius of the explicit observer on (e, e_dot) for masses M_diag, C = 0.

    ``scheme``: "rk4" (exact double integrator over dt) or "euler" (semi-implicit Euler).
    """
    M_diag = np.asarray(M_diag, dtype=float)
    dt, kp = ndob.dt, ndob.kp
    a = dt * ndob.K_gamma / M_diag
    rho = np.empty(a.size)
    for i, ai in enumerate(a):
        if scheme == "rk4":
            T = np.array([[1 - 0.5 * dt * ai * kp, dt * (1 - 0.5 * ai)], [-ai * kp, 1 - ai]])
        elif scheme == "euler":
            T = np.array([[1 - dt * ai * kp, dt * (1 - ai)], [-ai * kp, 1 - ai]])
        else:
            raise ValueError(f"scheme must be 'rk4' or 'euler', got {scheme!r}")
        rho[i] = np.max(np.abs(np.linalg.eigvals(T)))
    return rho


def check_discrete_stability(ndob: NdobParams, M_diag, scheme: str = "rk4") -> np.ndarray:
    """Raise ValueError naming the channel if the explicit observer step is unstable."""
    rho = discrete_spectral_radius(ndob, M_diag, scheme)
    bad = np.flatnonzero(rho >= 1.0)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"NDOB unstable at dt={ndob.dt}: channel {i} (M={float(np.asarray(M_diag)[i]):.4g}, "
            f"K+1/gamma^2={ndob.K_gamma[i]:.4g}) has spectral radius {rho[i]:.3g} >= 1; "
            f"need roughly dt (K_i + 1/gamma^2) / M_i < 2: lower K_i, raise gamma2 or shorten dt")
    return rho


# --- wrench frames ----------------------------------------------------------------------------

def body_to_world(d_B, q) -> np.ndarray:
    """Body-frame wrench (f_B, tau_B) -> world-frame (R f_B, R tau_B), R = R_WB(q)."""
    return body_to_world_unchecked(finite_vector("d_B", d_B, 6), finite_vector("q", q, 4))


def body_to_world_unchecked(d_B: np.ndarray, q: np.ndarray) -> np.ndarray:
    """:func:`body_to_world` on float64 arrays of sizes 6 and 4 without validation (a non-finite
    input gives non-finite output); the NDOB system's ``disturbance_estimate_world`` port.

    The arithmetic is written out, in Python floats, so that it does not depend on the host: the
    norm ``sqrt(((w^2 + x^2) + y^2) + z^2)``, the rotation formula of ``core/model/lie.py``
    ``quat_to_rot`` of q / norm, and each row of R times f summed in index order, every product
    rounded. numpy's ``np.linalg.norm`` and ``R @ f`` of a vector call BLAS, whose kernels (and so
    the rounding) depend on the CPU (on an AVX-512 host they round differently). :func:`body_to_world_rows`
    does the same operations on whole arrays, so the two agree bit for bit on every host. A zero or
    non-finite q, or one whose norm underflows to 0 or overflows (|q| above about 1e154), gives
    NaN (before, an overflowing norm gave R = I: the wrench unrotated)."""
    w, x, y, z = q.tolist()
    nq = math.sqrt(w * w + x * x + y * y + z * z)  # (Python floats: inf / nan propagate, nothing raises)
    if not (nq > 0.0 and math.isfinite(nq)):  # zero or non-finite q, or a norm that under- or overflows: NaN
        return np.full(6, np.nan)
    w, x, y, z = w / nq, x / nq, y / nq, z / nq
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    f0, f1, f2, t0, t1, t2 = d_B.tolist()
    return np.array([r00 * f0 + r01 * f1 + r02 * f2, r10 * f0 + r11 * f1 + r12 * f2, r20 * f0 + r21 * f1 + r22 * f2,
                     r00 * t0 + r01 * t1 + r02 * t2, r10 * t0 + r11 * t1 + r12 * t2, r20 * t0 + r21 * t1 + r22 * t2])


def body_to_world_rows(d_B: np.ndarray, q: np.ndarray) -> np.ndarray:
    """:func:`body_to_world_unchecked` of every row: d_B (n, 6) and q (n, 4) float64 -> (n, 6), in
    whole-array numpy operations with the same arithmetic per row, written out element-wise (no
    BLAS call, so the result does not depend on the host); ``closed_loop.collect_logs`` converts
    the NDOB's logged estimate with it. A row with a zero or non-finite q gives a non-finite row,
    without a warning."""
    d_B = np.asarray(d_B, dtype=float)
    q = np.asarray(q, dtype=float)
    if d_B.ndim != 2 or d_B.shape[1] != 6 or q.shape != (d_B.shape[0], 4):
        raise ValueError(f"body_to_world_rows: need d_B (n, 6) and q (n, 4), got {d_B.shape} and {q.shape}")
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        nq = np.sqrt(w * w + x * x + y * y + z * z)
        bad = ~((nq > 0.0) & np.isfinite(nq))
        w, x, y, z = w / nq, x / nq, y / nq, z / nq
        r = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
             (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
             (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
        out = np.empty((q.shape[0], 6))
        for i in range(3):
            out[:, i] = r[i][0] * d_B[:, 0] + r[i][1] * d_B[:, 1] + r[i][2] * d_B[:, 2]
            out[:, 3 + i] = r[i][0] * d_B[:, 3] + r[i][1] * d_B[:, 4] + r[i][2] * d_B[:, 5]
        out[bad] = np.nan
    return out


def world_to_body(d_W, q) -> np.ndarray:
    """World-frame wrench (f_W, tau_W) -> body-frame (R^T f_W, R^T tau_W) (eq. 46 coordinates)."""
    d_W = finite_vector("d_W", d_W, 6)
    R = quat_to_rot(finite_vector("q", q, 4) / np.linalg.norm(q))
    return np.concatenate([R.T @ d_W[:3], R.T @ d_W[3:]])


# --- compiled update ----------------------------------------------------------------------------

@njit(cache=True, no_cfunc_wrapper=True, fastmath=FASTMATH)
def ndob_update_kernel(xn, dhat, xr, u, dt, Kg, kp, m, g, J, Jinv, Bal):
    """One observer step (see module docstring): returns (x_n(k), d_hat(k))."""
    xn1 = np.empty(13)
    _step_into(xn, u, np.zeros(6), dhat, dt, m, g, J, Jinv, Bal, xn1, np.empty((5, 13)))
    e = config_error(xn1[0:3], xn1[3:7], xr[0:3], xr[3:7])
    d1 = np.empty(6)
    for i in range(6):
        d1[i] = -Kg[i] * ((xn1[7 + i] - xr[7 + i]) + kp * e[i])
    return xn1, d1


@njit(cache=True, no_cfunc_wrapper=True, error_model="numpy", fastmath=False)
def _divide_quaternion(xr, nq):
    # exact IEEE division, as numpy's ``x_r[3:7] /= norm`` (this function has no fastmath flags, so
    # no reciprocal multiplication even when inlined into a fastmath caller); a zero norm gives
    # inf / nan as in numpy (error_model), which the caller then rejects, instead of raising
    for i in range(3, 7):
        xr[i] = xr[i] / nq


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def quaternion_norm(xr):
    """||x_r[3:7]|| as ``sqrt(((q0^2 + q1^2) + q2^2) + q3^2)``: the four products summed in index
    order, each rounded, no fused multiply-add (no fastmath flags), so the same on every host.
    (``numpy.linalg.norm`` of a vector is ``sqrt(ddot(q, q))``, whose rounding depends on the CPU's
    BLAS kernel: the same as this on the hosts of rounds one to four, different on an AVX-512
    host; ``NdobSystem._clean`` divides by this norm, ``tests/test_ndob.py``.)"""
    acc = 0.0
    for i in range(3, 7):
        acc += xr[i] * xr[i]
    return np.sqrt(acc)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def ndob_tick_kernel(s, xr, u, nq, dt, Kg, kp, m, g, J, Jinv, Bal):
    """The Drake system's observer tick in one call, in place: ``s`` = [x_n (13), d_hat (6)].

    Checks that x_r (13) and u (4) are finite, divides x_r's quaternion by ``nq`` (its norm, so
    the numbers are those of :meth:`QuadrotorNdob.update_unchecked` on the normalised x_r), runs
    :func:`ndob_update_kernel` and writes the result into ``s``. ``nq < 0``: the norm is computed
    here (:func:`quaternion_norm`). Returns 0 (updated), 1
    (non-finite x_r or u: ``s`` and x_r untouched) or 2 (the step produced non-finite numbers:
    ``s`` untouched)."""
    for i in range(13):
        if not np.isfinite(xr[i]):
            return 1
    for i in range(4):
        if not np.isfinite(u[i]):
            return 1
    if nq < 0.0:
        nq = quaternion_norm(xr)
    _divide_quaternion(xr, nq)
    xn1, d1 = ndob_update_kernel(s[0:13], s[13:19], xr, u, dt, Kg, kp, m, g, J, Jinv, Bal)
    for i in range(13):
        if not np.isfinite(xn1[i]):
            return 2
    for i in range(6):
        if not np.isfinite(d1[i]):
            return 2
    for i in range(13):  # element copies: no array-to-slice assignment (see lie.state_difference)
        s[i] = xn1[i]
    for i in range(6):
        s[13 + i] = d1[i]
    return 0


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def ndob_error_kernel(xn, xr):
    """x_nr = (e, e_dot) (12,) with the observer's conventions."""
    out = np.empty(12)
    out[:6] = config_error(xn[0:3], xn[3:7], xr[0:3], xr[3:7])
    for i in range(6):
        out[6 + i] = xn[7 + i] - xr[7 + i]
    return out


def _check_state(name, x):
    x = finite_vector(name, x, NX)
    nq = np.sqrt(x[3] ** 2 + x[4] ** 2 + x[5] ** 2 + x[6] ** 2)
    if abs(nq - 1.0) > 1e-3:
        raise ValueError(f"{name} quaternion must be unit norm, got norm {nq:.6g}")
    return x


class QuadrotorNdob:
    """NDOB for the quadrotor of eq. 46. Stateless: :meth:`update` is a pure function.

    ``update(x_n, d_hat, x_r, u) -> (x_n_next, d_hat_next)``; shapes (13,), (6,), (13,), (4,).
    """

    def __init__(self, params: QuadrotorParams, ndob: NdobParams | None = None):
        self.params = params
        self.ndob = ndob or NdobParams()
        if self.ndob.n != ND:
            raise ValueError(f"quadrotor NDOB needs 6 diagonal gains K, got {self.ndob.n}: {self.ndob.K}")
        self.arrays = model_arrays(self.params)
        self.M_n = self.params.mass_matrix
        self.spectral_radius = check_discrete_stability(self.ndob, np.diag(self.M_n), "rk4")
        self._Kg = np.ascontiguousarray(self.ndob.K_gamma)
        self._kp = float(self.ndob.kp)
        self._dt = float(self.ndob.dt)
        # the constant arguments of ndob_update_kernel / ndob_tick_kernel after the state ones
        self.kernel_args = (self._dt, self._Kg, self._kp) + tuple(self.arrays)

    @property
    def dt(self) -> float:
        return self._dt

    def initial(self, x_r):
        """(x_n, d_hat) = (x_r, 0)."""
        x_r = _check_state("x_r", x_r)
        return x_r.copy(), np.zeros(ND)

    def update(self, x_n, d_hat, x_r, u):
        """Nominal step with (u, d_hat), then eq. 18 from the error to x_r (validated inputs)."""
        x_n = _check_state("x_n", x_n)
        x_r = _check_state("x_r", x_r)
        d_hat = finite_vector("d_hat", d_hat, ND)
        u = finite_vector("u", u, NU)
        return self.update_unchecked(x_n, d_hat, x_r, u)

    def update_unchecked(self, x_n, d_hat, x_r, u):
        """As :meth:`update` without validation (float64 contiguous arrays of the right size)."""
        return ndob_update_kernel(x_n, d_hat, x_r, u, self._dt, self._Kg, self._kp, *self.arrays)

    def error(self, x_n, x_r) -> np.ndarray:
        """x_nr = (e_nr, e_dot_nr) (12,), the quantity bounded by Theorem 2."""
        return ndob_error_kernel(_check_state("x_n", x_n), _check_state("x_r", x_r))

    def estimate_world(self, d_hat, x_n) -> np.ndarray:
        """d_hat expressed in the world frame with the nominal attitude."""
        x_n = _check_state("x_n", x_n)
        return body_to_world(d_hat, x_n[3:7])


# --- observer gain design -------------------------------------------------------------------------

@dataclass(frozen=True)
class GainDesign:
    """Result of :func:`design_gains` (per channel arrays of 6: forces x, y, z, torques x, y, z)."""

    ndob: NdobParams
    one_step_gain: np.ndarray  # g_i = dt (K_i + 1/gamma^2) / M_i, <= 1 by construction
    bandwidth_hz: np.ndarray  # -ln(1 - g_i) / (2 pi dt): the estimate's first-order bandwidth
    noise_std: np.ndarray  # predicted std of the estimate's noise [N, N m]


def one_step_gain(ndob: NdobParams, M_diag) -> np.ndarray:
    """g_i = dt (K_i + 1/gamma^2) / M_i: the fraction of a disturbance step the estimate takes in
    one observer step (per channel, C = 0). g > 1 overshoots and alternates in sign (g = 1.40 for
    the ideal loop's K = 3000 on the 2.18 kg body); g <= 1 approaches monotonically."""
    return ndob.dt * ndob.K_gamma / np.asarray(M_diag, float)


def estimate_noise_std(g, M_i, dt, level_std, increment_std):
    """Predicted std of the estimate noise for one channel of gain ``g``.

    Per channel (C = 0) eq. 14/18 with the measured velocity v_m = v + n give
    d_hat(k) = (1 - g) d_hat(k-1) + g d + Kg (n(k) - n(k-1)),  Kg = g M / dt.
    For white n of std ``level_std`` (the gyro) the variance is Kg^2 level^2 2 / (2 - g); for white
    increments n(k) - n(k-1) of std ``increment_std`` (the Kalman velocity: accelerometer noise plus
    the capture corrections, ``StateEstimator.steady_velocity_increment_std``) it is
    Kg^2 increment^2 / (g (2 - g)). Both grow monotonically with g."""
    g = np.asarray(g, float)
    Kg = g * M_i / dt
    var = Kg ** 2 * (level_std ** 2 * 2.0 / (2.0 - g) + increment_std ** 2 / np.maximum(g * (2.0 - g), 1e-300))
    return np.sqrt(var)


def design_gains(M_diag, dt: float, bandwidth_hz, level_std, increment_std, noise_budget,
                 kp_max: float = 3.0, gamma_split: float = 0.5) -> GainDesign:
    """Observer gains (K, kp, gamma^2 of eq. 18) from a requested bandwidth and the sensor noise.

    Rule, per channel i (M_i = M_n diagonal, C = 0):

    1. one-step gain from the bandwidth f_i: g_bw = 1 - exp(-2 pi f_i dt) (the discrete pole of a
       first-order estimate of bandwidth f_i; always < 1, so never the alternating overshoot of
       g > 1);
    2. noise limit: the largest g whose predicted estimate noise (:func:`estimate_noise_std`) stays
       within ``noise_budget[i]``; g_i = min(g_bw, g_noise, 1);
    3. K_i + 1/gamma^2 = g_i M_i / dt;
    4. gamma (the paper's gamma of eq. 18/45): 1/gamma^2 = ``gamma_split`` min_i (K_i + 1/gamma^2).
       K_i > 0 requires 1/gamma^2 below the smallest total gain; the split 1/2 maximises
       (1/gamma^2) lambda_min(K), i.e. minimises the Theorem 2 / eq. 45 factor
       sqrt(3 gamma^2 / lambda_min(K)) (= 2 sqrt(3) / min_i Kg_i for kp = 1);
    5. kp (the slow mode, eq. 18) = min(kp_max, fast rate / 10), fast rate = -ln(1 - g_min) / dt,
       keeping the slow tail kp M / Kg of the estimate small (module docstring).

    ``bandwidth_hz``, ``level_std``, ``increment_std``, ``noise_budget``: scalars or 6-vectors.
    With zero noise the bandwidth alone sets the gain. Raises ValueError for non-positive inputs.
    """
    M = np.asarray(M_diag, float).reshape(-1)
    n = M.size
    f = np.broadcast_to(np.asarray(bandwidth_hz, float), (n,)).copy()
    lv = np.broadcast_to(np.asarray(level_std, float), (n,)).copy()
    iv = np.broadcast_to(np.asarray(increment_std, float), (n,)).copy()
    bud = np.broadcast_to(np.asarray(noise_budget, float), (n,)).copy()
    for name, v in (("bandwidth_hz", f), ("noise_budget", bud)):
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ValueError(f"{name} must be > 0, got {v.tolist()}")
    for name, v in (("level_std", lv), ("increment_std", iv)):
        if not np.all(np.isfinite(v)) or np.any(v < 0):
            raise ValueError(f"{name} must be >= 0, got {v.tolist()}")
    if not (np.isfinite(dt) and dt > 0) or not (0 < gamma_split < 1):
        raise ValueError(f"need dt > 0 and 0 < gamma_split < 1, got {dt!r}, {gamma_split!r}")
    g = 1.0 - np.exp(-2.0 * np.pi * f * dt)
    for i in range(n):
        if estimate_noise_std(g[i], M[i], dt, lv[i], iv[i]) > bud[i]:
            lo, hi = 0.0, g[i]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if estimate_noise_std(mid, M[i], dt, lv[i], iv[i]) > bud[i]:
                    hi = mid
                else:
                    lo = mid
            g[i] = lo
    g = np.minimum(g, 1.0)
    if np.any(g <= 0):
        raise ValueError(f"noise budget {bud.tolist()} leaves no observer gain (one-step gains {g.tolist()})")
    Kg = g * M / dt
    inv_g2 = gamma_split * float(np.min(Kg))
    K = Kg - inv_g2
    fast = float(-np.log(max(1.0 - float(np.min(g)), 1e-300)) / dt)
    kp = float(min(kp_max, fast / 10.0))
    ndob = NdobParams(K=tuple(K.tolist()), kp=kp, gamma2=1.0 / inv_g2, dt=float(dt))
    g_chk = one_step_gain(ndob, M)
    return GainDesign(ndob=ndob, one_step_gain=g_chk,
                      bandwidth_hz=-np.log(np.maximum(1.0 - g_chk, 1e-300)) / (2 * np.pi * dt),
                      noise_std=estimate_noise_std(g_chk, M, dt, lv, iv))
