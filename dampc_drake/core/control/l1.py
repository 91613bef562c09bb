"""L1 adaptive augmentation of a baseline (N)MPC: the L1-NMPC comparison baseline.

The structure follows Hanover et al., "Performance, Precision, and Payloads: Adaptive Nonlinear
MPC for Quadrotors", RA-L 2022 (arXiv 2109.04210), which augments the NMPC's collective thrust and
body torques with the L1 controller of Wu et al., "L1 adaptive augmentation of geometric control
for agile quadrotors with performance guarantees" (arXiv 2302.07208, code `sigma-pi/L1Quad`).
Written from the equations; no code copied.

Model the adaptive law is built on (world linear velocity v_W = R v_B, body rates w_B)::

    m v_W_dot = R e3 T - m g e3 + R [e3 e1 e2] (sigma_m0, sigma_um0, sigma_um1)
    J w_dot   = -w x J w + tau + sigma_tau

with (T, tau) = A4 u the TOTAL applied collective thrust and torques (A4 = rows 2..5 of the
allocation B of eq. 47, invertible 4x4). Matched uncertainty sigma_m = (sigma_m0, sigma_tau) [N, N m]
enters like (T, tau); the unmatched part sigma_um [N] is the body x/y force. For a 3 N world -z
force on a level body sigma_m0 = -3 N, and u_ad = +3 N of extra collective thrust.

One update at t_k (sample time Ts), z = (v_W, w_B) measured:

1. prediction error       z_tilde = z_hat - z          (z_hat was predicted for t_k at t_{k-1})
2. adaptation law         sigma_hat = -B_bar^-1 Phi(Ts)^-1 e^{A_s Ts} z_tilde,
                          Phi(Ts) = A_s^-1 (e^{A_s Ts} - I), B_bar = blkdiag([R e3, R e1, R e2] / m, J^-1)
3. low-pass filter        y = a y + (1 - a) sigma_m,   a = exp(-omega_c Ts)  (first order, exact ZOH)
4. control                u_ad = -y;  u = clip(A4^-1 (A4 u_mpc + u_ad), u_min, u_max)
5. predictor to t_{k+1}   z_hat <- z_hat + Ts f(z, A4 u, sigma_hat) + (e^{A_s Ts} - I) z_tilde

The predictor integrates the nominal dynamics f (gravity, thrust, torques, gyroscopic term,
the estimate) with one forward-Euler step over the sample -- the same step the plant's velocity
takes under a constant force, so the large gravity and hover-thrust terms cancel exactly in the
error -- and its Hurwitz feedback term A_s z_tilde exactly (the factor e^{A_s Ts} - I), consistent
with Phi(Ts) in the law. The wrench used is the one the clipped rotor thrusts actually realise,
so input saturation does not show up as a spurious disturbance. Under a constant sigma the
estimate converges in one sample to e^{A_s Ts} sigma (0.5 % low for A_s = -5/s, Ts = 1 ms).

State (flat vector, ``L1_STATE_SIZE`` = 21)::

    [z_hat (6: v_W, w_B predicted for the next update), sigma_hat (6: matched T, tau_xyz; unmatched
     f_x, f_y body, N / N m), y (4: filtered matched estimate), u (4: last output rotor thrusts, N),
     skipped (1: consecutive updates skipped on a non-finite input)]

Non-finite plant state or MPC input: the update holds the whole state (hence the last output)
and counts the skipped update; the next finite update re-synchronises the predictor (z_hat = z,
sigma_hat held) instead of adapting on a stale prediction.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model.params import NU, NX, QuadrotorParams
from ..model.quadrotor import _rot

L1_STATE_SIZE = 21
IDX_ZHAT = slice(0, 6)
IDX_SIGMA = slice(6, 12)
IDX_FILT = slice(12, 16)
IDX_U = slice(16, 20)
IDX_SKIPPED = 20


def _diag3(name: str, value) -> tuple:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite scalar or 3 diagonal entries [1/s], got {value!r}")
    if np.any(arr >= 0.0):
        raise ValueError(f"{name} must be Hurwitz (every diagonal entry < 0) [1/s], got {value!r}")
    return tuple(arr.tolist())


@dataclass(frozen=True)
class L1Params:
    """Tuning of the L1 augmentation. Units in comments; validated on construction.

    Defaults and their sources:

    * ``Ts = 1 ms``: the sample time of the adaptation law. L1's estimation error bound shrinks
      with Ts, and the augmentation is an inner loop, so it runs as fast as the measurements come:
      1 kHz is the plant's step and the NDOB rate of the paper (Sec. V-A), which keeps the comparison with
      DA-MPC fair (same measurement rate for both estimators) and puts one fresh plant state in
      every sample. L1Quad runs it at 400 Hz (2.5 ms) only because that is ArduCopter's main loop;
      the Python ports use 5-10 ms for the same reason (their simulation step).
    * ``As_v = -5 /s``, ``As_w = -10 /s``: the L1Quad defaults (ASV, ASOMEGA; Wu et al.). With
      the piecewise-constant law the estimate converges in one sample whatever A_s is; A_s only
      sets the residual bias factor e^{A_s Ts} (0.995 / 0.990 here) and how fast the predictor
      forgets an initial error, so the authors' values are kept.
    * ``cutoff_thrust = cutoff_torque = 50 rad/s``: first-order filters, the bandwidth of the
      compensation (95 % of a step in 3 / 50 = 60 ms). L1Quad flies hardware at 10 rad/s (noisy
      IMU, second moment filter at 2 rad/s); its simulation ports use 35-50 rad/s ("for large
      uncertainties": 50). Our measurements are noise-free and sampled at 1 kHz, so the high
      end of the simulation values is taken: it rejects a step disturbance about as fast as the
      NDOB of DA-MPC, while staying far below the sampling limit (omega_c Ts = 0.05) so the
      time-delay margin of the loop stays large.
    * ``compensate = True``: apply u_ad. False keeps estimating but never compensates
      (L1Quad's L1ENABLE switch); useful for diagnostics.
    """

    Ts: float = 0.001  # s, adaptation / update sample time
    As_v: tuple = (-5.0, -5.0, -5.0)  # 1/s, diagonal Hurwitz predictor gain, velocity (world axes)
    As_w: tuple = (-10.0, -10.0, -10.0)  # 1/s, diagonal Hurwitz predictor gain, body rates
    cutoff_thrust: float = 50.0  # rad/s, low-pass cut-off of the collective-thrust channel
    cutoff_torque: float = 50.0  # rad/s, low-pass cut-off of the three torque channels
    compensate: bool = True  # apply u_ad (False: estimate only)

    def __post_init__(self):
        if not (isinstance(self.Ts, (int, float)) and np.isfinite(self.Ts) and self.Ts > 0):
            raise ValueError(f"Ts must be a positive finite sample time [s], got {self.Ts!r}")
        object.__setattr__(self, "Ts", float(self.Ts))
        object.__setattr__(self, "As_v", _diag3("As_v", self.As_v))
        object.__setattr__(self, "As_w", _diag3("As_w", self.As_w))
        nyquist = np.pi / self.Ts
        for name in ("cutoff_thrust", "cutoff_torque"):
            wc = getattr(self, name)
            if not (isinstance(wc, (int, float)) and np.isfinite(wc) and wc > 0):
                raise ValueError(f"{name} must be a positive finite cut-off [rad/s], got {wc!r}")
            if wc >= nyquist:
                raise ValueError(f"{name} = {wc!r} rad/s is not below the Nyquist rate pi/Ts = "
                                 f"{nyquist:.6g} rad/s of Ts = {self.Ts!r} s")
            object.__setattr__(self, name, float(wc))
        object.__setattr__(self, "compensate", bool(self.compensate))

    def with_(self, **changes) -> "L1Params":
        """Copy with fields replaced (validated)."""
        from dataclasses import replace

        return replace(self, **changes)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _l1_update(s, x, u_mpc, Ts, m, g, J, Jinv, A4, A4inv, ev, ew, kv, kw, aT, aM,
               u_min, u_max, compensate):
    """One L1 update; returns the new state (the output rotor thrusts are s_new[16:20])."""
    sn = s.copy()
    ok = True
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            ok = False
    for i in range(u_mpc.shape[0]):
        if not np.isfinite(u_mpc[i]):
            ok = False
    nq = np.sqrt((x[3] * x[3]) + (x[4] * x[4]) + (x[5] * x[5]) + (x[6] * x[6]))
    if not (nq > 0.5 and nq < 2.0):  # not a (near) unit quaternion: not a usable measurement
        ok = False
    if not ok:
        sn[20] = s[20] + 1.0
        return sn
    q = x[3:7] / nq
    R = np.empty((3, 3))
    _rot(q, R)
    z = np.empty(6)
    Rv = R @ x[7:10]
    for i in range(3):  # element copies: no array-to-slice assignment (see lie.state_difference)
        z[i] = Rv[i]
        z[3 + i] = x[10 + i]
    resync = s[20] > 0.0
    zhat = s[0:6].copy()
    sigma = s[6:12].copy()
    if resync:  # stale prediction after skipped updates: restart the predictor, keep the estimate
        for i in range(6):
            zhat[i] = z[i]
    zt = zhat - z
    if not resync:
        # sigma = -B_bar^-1 Phi^-1 e^{As Ts} z_tilde (As diagonal: elementwise gains kv, kw)
        mu_v = kv * zt[0:3]
        mu_w = kw * zt[3:6]
        # layout (T, tau_x, tau_y, tau_z, f_x, f_y); B_v^-1 = m [R e3, R e1, R e2]^T, B_w^-1 = J
        sigma[0] = -m * (R[0, 2] * mu_v[0] + R[1, 2] * mu_v[1] + R[2, 2] * mu_v[2])
        tau = -(J @ mu_w)
        for i in range(3):
            sigma[1 + i] = tau[i]
        sigma[4] = -m * (R[0, 0] * mu_v[0] + R[1, 0] * mu_v[1] + R[2, 0] * mu_v[2])
        sigma[5] = -m * (R[0, 1] * mu_v[0] + R[1, 1] * mu_v[1] + R[2, 1] * mu_v[2])
    filt = s[12:16].copy()
    filt[0] = aT * filt[0] + (1.0 - aT) * sigma[0]
    for i in range(1, 4):
        filt[i] = aM * filt[i] + (1.0 - aM) * sigma[i]
    wrench = A4 @ u_mpc
    if compensate:
        wrench = wrench - filt
    u = A4inv @ wrench
    for i in range(4):
        u[i] = min(max(u[i], u_min), u_max)
    wa = A4 @ u  # wrench the clipped rotor thrusts actually apply
    # predictor from t_k to t_{k+1}
    Fv = np.empty(3)
    for i in range(3):
        Fv[i] = (R[i, 2] * (wa[0] + sigma[0]) + R[i, 0] * sigma[4] + R[i, 1] * sigma[5]) / m
    Fv[2] -= g
    w = x[10:13]
    Jw = J @ w
    gyro = np.array([w[1] * Jw[2] - w[2] * Jw[1], w[2] * Jw[0] - w[0] * Jw[2], w[0] * Jw[1] - w[1] * Jw[0]])
    Fw = Jinv @ (wa[1:4] + sigma[1:4] - gyro)
    for i in range(3):
        sn[i] = zhat[i] + Ts * Fv[i] + (ev[i] - 1.0) * zt[i]
        sn[3 + i] = zhat[3 + i] + Ts * Fw[i] + (ew[i] - 1.0) * zt[3 + i]
    for i in range(6):
        if not (np.isfinite(sn[i]) and np.isfinite(sigma[i])):
            ok = False
    for i in range(4):
        if not (np.isfinite(u[i]) and np.isfinite(filt[i])):
            ok = False
    if not ok:  # overflow inside the update (absurd measurement): hold everything, count a skip
        sn = s.copy()
        sn[20] = s[20] + 1.0
        return sn
    for i in range(6):
        sn[6 + i] = sigma[i]
    for i in range(4):
        sn[12 + i] = filt[i]
        sn[16 + i] = u[i]
    sn[20] = 0.0
    return sn


class L1Augmentation:
    """L1 adaptive augmentation as pure functions (no mutable state on the object).

    ``initial(x)`` -> state (21,); ``update(state, x_r, u_mpc) -> (state_next, u_out)`` with
    ``x_r`` the measured plant state (13,) and ``u_mpc`` the MPC's rotor thrusts (4,) [N];
    ``u_out`` (4,) rotor thrusts within [u_min, u_max]. Helpers read the state:
    ``matched_estimate`` (filtered sigma_m, 4), ``sigma_hat`` (6), ``u_ad`` (4), ``output`` (4).
    """

    def __init__(self, params: QuadrotorParams, l1: L1Params | None = None):
        self.params = params
        self.l1 = l1 or L1Params()
        p, c = self.params, self.l1
        A4 = p.allocation[2:6, :].copy()
        As_v, As_w = np.array(c.As_v), np.array(c.As_w)
        ev, ew = np.exp(As_v * c.Ts), np.exp(As_w * c.Ts)
        # Phi(Ts)^-1 e^{As Ts} for diagonal As: a e^{a Ts} / (e^{a Ts} - 1) per entry [1/s]
        kv, kw = As_v * ev / (ev - 1.0), As_w * ew / (ew - 1.0)
        J = p.J
        self._args = (c.Ts, float(p.mass), float(p.gravity), J, np.linalg.inv(J), A4, np.linalg.inv(A4),
                      ev, ew, kv, kw, float(np.exp(-c.cutoff_thrust * c.Ts)),
                      float(np.exp(-c.cutoff_torque * c.Ts)), float(p.u_min), float(p.u_max),
                      bool(c.compensate))

    @property
    def A4(self) -> np.ndarray:
        """Rotor thrusts -> (collective thrust, torque xyz), rows 2..5 of eq. 47 (4x4)."""
        return self._args[5].copy()

    def initial(self, x, u0=None) -> np.ndarray:
        """State at rest on the measured x: z_hat = z(x), zero estimates, output u0 (default hover)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (NX,) or not np.all(np.isfinite(x)):
            raise ValueError(f"initial plant state must be a finite ({NX},) vector, got {x!r}")
        p = self.params
        u0 = np.full(NU, p.hover_thrust) if u0 is None else np.asarray(u0, dtype=float)
        if u0.shape != (NU,) or not np.all(np.isfinite(u0)):
            raise ValueError(f"initial rotor thrusts must be a finite (4,) vector, got {u0!r}")
        q = x[3:7] / np.linalg.norm(x[3:7])
        w, a, b, c = q
        R = np.array([[1 - 2 * (b * b + c * c), 2 * (a * b - w * c), 2 * (a * c + w * b)],
                      [2 * (a * b + w * c), 1 - 2 * (a * a + c * c), 2 * (b * c - w * a)],
                      [2 * (a * c - w * b), 2 * (b * c + w * a), 1 - 2 * (a * a + b * b)]])
        s = np.zeros(L1_STATE_SIZE)
        s[0:3] = R @ x[7:10]
        s[3:6] = x[10:13]
        s[IDX_U] = np.clip(u0, p.u_min, p.u_max)
        return s

    def update(self, l1_state, x_r, u_mpc_rotors):
        """One update at the L1 sample time; returns (state_next, rotor thrusts to apply)."""
        s = np.asarray(l1_state, dtype=float)
        if s.shape != (L1_STATE_SIZE,):
            raise ValueError(f"L1 state must have shape ({L1_STATE_SIZE},), got {s.shape}")
        x = np.asarray(x_r, dtype=float)
        if x.shape != (NX,):
            raise ValueError(f"plant state must have shape ({NX},), got {x.shape}")
        u = np.asarray(u_mpc_rotors, dtype=float)
        if u.shape != (NU,):
            raise ValueError(f"MPC input must be 4 rotor thrusts, got shape {u.shape}")
        sn = _l1_update(s, x, u, *self._args)
        return sn, sn[IDX_U].copy()

    def update_unchecked(self, l1_state, x_r, u_mpc_rotors) -> np.ndarray:
        """:meth:`update` without its shape and dtype checks, for float64 arrays of the right
        sizes (the Drake system's ports fix them; ``systems/l1_system.py``): the new state (21,),
        the same numbers."""
        return _l1_update(l1_state, x_r, u_mpc_rotors, *self._args)

    @staticmethod
    def output(l1_state) -> np.ndarray:
        """Rotor thrusts held since the last update [N] (4,)."""
        return np.asarray(l1_state)[IDX_U].copy()

    @staticmethod
    def matched_estimate(l1_state) -> np.ndarray:
        """Filtered matched estimate (collective thrust [N], body torques [N m]) (4,)."""
        return np.asarray(l1_state)[IDX_FILT].copy()

    @staticmethod
    def sigma_hat(l1_state) -> np.ndarray:
        """Raw estimate (matched T, tau_x, tau_y, tau_z; unmatched body f_x, f_y) (6,)."""
        return np.asarray(l1_state)[IDX_SIGMA].copy()

    def u_ad(self, l1_state) -> np.ndarray:
        """Adaptive thrust/torque correction -y (zeros when compensation is off) (4,)."""
        return -self.matched_estimate(l1_state) if self.l1.compensate else np.zeros(4)

    @staticmethod
    def skipped_updates(l1_state) -> int:
        """Consecutive updates skipped on non-finite input (0 when in sync)."""
        return int(np.asarray(l1_state)[IDX_SKIPPED])
