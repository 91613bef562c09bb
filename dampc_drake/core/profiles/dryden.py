"""Mean wind plus Dryden turbulence as a wrench profile: a deterministic function of time and seed."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .base import _Profile, _Reference, _arr, _check_times, _piece_index, _pos_finite, _tup


#: DrydenGust: grid step [s] and length [s] of the precomputed gust (held after GUST_HORIZON_S,
#: the schema's longest run).
GUST_DT = 5e-3


GUST_HORIZON_S = 600.0


def _dryden_filter(axis: int, tau: float):
    """(A, B, C) of the unit-gain Dryden shape filter of MIL-F-8785C with tau = L / V [s]:
    u (axis 0): 1 / (1 + tau s); v, w: (1 + sqrt(3) tau s) / (1 + tau s)^2."""
    if axis == 0:
        return np.array([[-1.0 / tau]]), np.array([[1.0 / tau]]), np.array([[1.0]])
    a = 1.0 / tau
    # controllable canonical form of (b1 s + b0) / (s^2 + 2 a s + a^2), b1 = sqrt(3) a, b0 = a^2
    A = np.array([[0.0, 1.0], [-a * a, -2.0 * a]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[a * a, np.sqrt(3.0) * a]])
    return A, B, C


def _exact_discretization(A, B, dt):
    """(Ad, Qd): x_{k+1} = Ad x_k + w_k, w_k ~ N(0, Qd), the exact sampling of dx = A x dt + B dW
    (unit-intensity white noise; Van Loan's method)."""
    from scipy.linalg import expm

    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    F = expm(M * dt)
    Ad = F[n:, n:].T
    Qd = Ad @ F[:n, n:]
    return Ad, 0.5 * (Qd + Qd.T)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _lti_states(Ad, x0, W):
    """States (n, m) of x_{k+1} = Ad x_k + W[k], x_0 = x0 (n = len(W) + 1)."""
    n, m = W.shape[0] + 1, x0.shape[0]
    X = np.empty((n, m))
    X[0] = x0
    for k in range(n - 1):
        for i in range(m):
            acc = W[k, i]
            for j in range(m):
                acc += Ad[i, j] * X[k, j]
            X[k + 1, i] = acc
    return X


_GUST_CACHE: dict = {}


def _dryden_grid(intensity: tuple, length_scale: tuple, airspeed: float, seed: int) -> np.ndarray:
    """Gust velocities (n, 3) [m/s] along (u, v, w) on the grid k GUST_DT, k = 0..GUST_HORIZON_S / GUST_DT:
    each axis an exactly sampled Dryden process, started in its stationary distribution (no
    start-up transient) and scaled to standard deviation ``intensity``. Deterministic in
    (intensity, length_scale, airspeed, seed); one independent numpy stream per axis."""
    from scipy.linalg import cholesky, solve_continuous_lyapunov

    key = (intensity, length_scale, airspeed, seed)
    if key in _GUST_CACHE:
        return _GUST_CACHE[key]
    n = int(round(GUST_HORIZON_S / GUST_DT)) + 1
    out = np.zeros((n, 3))
    streams = np.random.SeedSequence(seed).spawn(3)
    for ax in range(3):
        if intensity[ax] == 0.0:
            continue
        A, B, C = _dryden_filter(ax, length_scale[ax] / airspeed)
        P = solve_continuous_lyapunov(A, -B @ B.T)  # stationary covariance
        scale = intensity[ax] / np.sqrt(float((C @ P @ C.T)[0, 0]))
        Ad, Qd = _exact_discretization(A, B, GUST_DT)
        rng = np.random.default_rng(streams[ax])
        m = A.shape[0]
        z = rng.standard_normal((n, m))
        Lq = cholesky(Qd, lower=True)
        x = cholesky(P, lower=True) @ z[0]
        W = z[1:] @ Lq.T  # (n-1, m) process noise
        out[:, ax] = scale * (_lti_states(Ad, x, W) @ C.T)[:, 0]
    out.setflags(write=False)
    if len(_GUST_CACHE) > 16:
        _GUST_CACHE.clear()
    _GUST_CACHE[key] = out
    return out


@dataclass(frozen=True)
class DrydenGust(_Profile):
    """Wind force from a mean wind plus Dryden turbulence, a deterministic function of time.

    Turbulence: the Dryden form of MIL-F-8785C (also MIL-HDBK-1797), spectra
    Phi_u = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2) and
    Phi_{v,w} = sigma^2 (L / (pi V)) (1 + 3 (L w / V)^2) / (1 + (L w / V)^2)^2, i.e. the shape
    filters 1 / (1 + tau s) (u) and (1 + sqrt(3) tau s) / (1 + tau s)^2 (v, w), tau = L / V,
    driven by white noise. In the standard's low-altitude model (h < 1000 ft) the parameters
    follow from the height h [ft] and the 20 ft wind speed W20: L_w = h, L_u = L_v =
    h / (0.177 + 0.000823 h)^1.2, sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w / (0.177 +
    0.000823 h)^0.4 (:func:`dryden_low_altitude` converts them); here they are given directly.
    ``airspeed`` V [m/s] is the vehicle's speed relative to the air (about the mean wind speed for a
    hovering quadrotor).

    Reproducibility: the gust is computed once per parameter set on a fixed grid (step GUST_DT
    over GUST_HORIZON_S, exact discretisation, stationary from t = 0, seeded numpy streams) and
    linearly interpolated, so it is a pure function of t and ``seed``: no state outside the Drake
    Context, the same run for the same file. After GUST_HORIZON_S the last value is held.

    Axes: u along the horizontal direction of ``mean_wind`` (world x when it has none), v the
    horizontal axis to its left, w world up. Force: ``drag`` (N s/m per world axis, a linear
    drag coefficient) times the wind velocity (mean + gust, world) -- the force on a vehicle at
    rest. The velocity-dependent part of the drag (-drag v) is not included: a disturbance here is
    a function of time only, as the paper's are (its source has no state input). No torque.
    """

    mean_wind: tuple = (0.0, 0.0, 0.0)  # m/s, world
    intensity: tuple = (1.0, 1.0, 0.5)  # m/s, sigma_u, sigma_v, sigma_w
    length_scale: tuple = (10.0, 10.0, 5.0)  # m, L_u, L_v, L_w
    airspeed: float = 5.0  # m/s, V
    drag: tuple = (0.3, 0.3, 0.3)  # N s/m, per world axis
    seed: int = 0
    size = 6

    def __post_init__(self):
        object.__setattr__(self, "mean_wind", _tup(_arr("mean_wind", self.mean_wind, shape=(3,))))
        s = _arr("intensity", self.intensity, shape=(3,))
        if np.any(s < 0):
            raise ValueError(f"intensity must be >= 0 [m/s], got {self.intensity!r}")
        object.__setattr__(self, "intensity", _tup(s))
        L = _arr("length_scale", self.length_scale, shape=(3,))
        if np.any(L <= 0):
            raise ValueError(f"length_scale must be > 0 [m], got {self.length_scale!r}")
        object.__setattr__(self, "length_scale", _tup(L))
        _pos_finite("airspeed", self.airspeed)
        object.__setattr__(self, "airspeed", float(self.airspeed))
        tau = L / self.airspeed
        if np.any(tau < 1e-4) or np.any(tau > 1e6):
            raise ValueError(f"length_scale / airspeed must be within [1e-4, 1e6] s, got {tau.tolist()}")
        c = _arr("drag", self.drag, shape=(3,))
        if np.any(c < 0):
            raise ValueError(f"drag must be >= 0 [N s/m], got {self.drag!r}")
        object.__setattr__(self, "drag", _tup(c))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))

    def axes(self) -> np.ndarray:
        """(3, 3): columns the world directions of the gust axes u, v, w."""
        h = np.array([self.mean_wind[0], self.mean_wind[1], 0.0])
        nh = np.linalg.norm(h)
        u = h / nh if nh > 1e-9 else np.array([1.0, 0.0, 0.0])
        return np.column_stack([u, np.cross([0.0, 0.0, 1.0], u), [0.0, 0.0, 1.0]])

    def _grid(self) -> np.ndarray:
        """This profile's gust grid (``_dryden_grid``), kept by the profile itself: a sum of more
        Dryden terms than the module cache holds must not recompute them at every evaluation."""
        g = self.__dict__.get("_gust_grid")
        if g is None:
            g = _dryden_grid(self.intensity, self.length_scale, self.airspeed, self.seed)
            object.__setattr__(self, "_gust_grid", g)
        return g

    def __getstate__(self):
        """Pickled without the grid (2.9 MB; a worker process recomputes it from the fields)."""
        return {k: v for k, v in self.__dict__.items() if k != "_gust_grid"}

    def gust(self, ts) -> np.ndarray:
        """Gust velocity (len(ts), 3) [m/s] along (u, v, w), without the mean wind."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        g = self._grid()
        f = np.clip(ts, 0.0, GUST_HORIZON_S) / GUST_DT
        k = np.clip(np.floor(f).astype(int), 0, g.shape[0] - 2)
        a = (f - k)[:, None]
        return (1.0 - a) * g[k] + a * g[k + 1]

    def wind(self, ts) -> np.ndarray:
        """Wind velocity (len(ts), 3) [m/s, world]: mean + gust."""
        return np.array(self.mean_wind) + self.gust(ts) @ self.axes().T

    def _values(self, ts):
        out = np.zeros((ts.size, 6))
        out[:, :3] = np.array(self.drag) * self.wind(ts)
        return out


def dryden_low_altitude(height_m: float, w20_mps: float):
    """(intensity (3,), length_scale (3,)) [m/s, m] of the MIL-F-8785C low-altitude Dryden model at
    height h (converted to ft for the standard's formulas, valid for 10 ft < h < 1000 ft) for the
    wind speed W20 at 20 ft (``DrydenGust``)."""
    _pos_finite("height_m", height_m)
    if not (np.isfinite(w20_mps) and w20_mps >= 0):
        raise ValueError(f"w20_mps must be a finite number >= 0, got {w20_mps!r}")
    ft = 0.3048
    h = max(height_m / ft, 10.0)
    L_w = h
    L_u = h / (0.177 + 0.000823 * h) ** 1.2
    s_w = 0.1 * w20_mps
    s_u = s_w / (0.177 + 0.000823 * h) ** 0.4
    return (s_u, s_u, s_w), (L_u * ft, L_u * ft, L_w * ft)

