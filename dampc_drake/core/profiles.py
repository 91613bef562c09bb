"""Disturbance and reference profiles: frozen, validated, pure functions of time (plain numpy).

Shapes: ``value(t)`` -> (6,) for wrenches (world force [N], world torque [N m] at the CoM), (3,) for
position references [m]; references also give ``velocity(t)`` (3,) [m/s]; ``values(ts)`` is the
vectorised ``value`` -> (len(ts), n).

Users' own data: :class:`WaypointReference` (spline through time-stamped waypoints, optional yaw),
:class:`SumWrench` (a sum of wrench profiles), :class:`DrydenGust` (mean wind plus Dryden turbulence).

Scenario profiles of the paper (Sec. V): :func:`scenario1_disturbance`, :func:`scenario2_disturbance`,
:func:`scenario3_disturbance` and the matching references.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


def _arr(name, value, shape=None, ndim=None) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape} ({value!r})")
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-dimensional, got shape {arr.shape} ({value!r})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def _pos_finite(name, v):
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")


def _tup(a: np.ndarray):
    return tuple(map(tuple, a.tolist())) if a.ndim == 2 else tuple(a.tolist())


class _Profile:
    """Common vectorised evaluation; subclasses implement ``_values(ts)`` for a 1-D array."""

    size: int

    def values(self, ts) -> np.ndarray:
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        if ts.ndim != 1 or not np.all(np.isfinite(ts)):
            raise ValueError(f"times must be a finite 1-D array, got {ts!r}")
        return self._values(ts)

    def value(self, t: float) -> np.ndarray:
        return self.values(np.array([t]))[0]


class _Reference(_Profile):
    size = 3

    def velocities(self, ts) -> np.ndarray:
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        if ts.ndim != 1 or not np.all(np.isfinite(ts)):
            raise ValueError(f"times must be a finite 1-D array, got {ts!r}")
        return self._velocities(ts)

    def velocity(self, t: float) -> np.ndarray:
        return self.velocities(np.array([t]))[0]


def _piece_index(times: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """Index i with times[i] <= t < times[i+1]; t < times[0] -> 0, t >= times[-1] -> last."""
    return np.clip(np.searchsorted(times, ts, side="right") - 1, 0, len(times) - 1)


def _check_times(times: np.ndarray, name="times"):
    if times.size < 1 or np.any(np.diff(times) <= 0):
        raise ValueError(f"{name} must be non-empty and strictly increasing, got {times.tolist()}")


@dataclass(frozen=True)
class PiecewiseConstantWrench(_Profile):
    """Wrench i (``wrenches[i]``) holds for t in [times[i], times[i+1]) (the last one for t >= times[-1];
    values[0] also for t < times[0]). World wrench (f [N], tau [N m]) at the CoM."""

    times: tuple = (0.0, 4.0)  # s, strictly increasing
    wrenches: tuple = ((0.0, 0.0, -3.0, 0.0, 0.0, 0.0), (3.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # (n, 6)
    size = 6

    def __post_init__(self):
        t = _arr("times", self.times, ndim=1)
        _check_times(t)
        v = _arr("wrenches", self.wrenches, shape=(t.size, 6))
        object.__setattr__(self, "times", _tup(t))
        object.__setattr__(self, "wrenches", _tup(v))

    def _values(self, ts):
        return np.array(self.wrenches)[_piece_index(np.array(self.times), ts)]


@dataclass(frozen=True)
class SinusoidalWrench(_Profile):
    """d_i(t) = offset_i + amplitude_i sin(omega_i t + phase_i), world wrench (f [N], tau [N m])."""

    offset: tuple = (0.0,) * 6  # N, N m
    amplitude: tuple = (0.0,) * 6  # N, N m
    omega: tuple = (0.0,) * 6  # rad/s
    phase: tuple = (0.0,) * 6  # rad
    size = 6

    def __post_init__(self):
        for name in ("offset", "amplitude", "omega", "phase"):
            object.__setattr__(self, name, _tup(_arr(name, getattr(self, name), shape=(6,))))

    def _values(self, ts):
        a = np.array(self.amplitude)
        return np.array(self.offset) + a * np.sin(np.outer(ts, self.omega) + np.array(self.phase))


@dataclass(frozen=True)
class PiecewiseConstantReference(_Reference):
    """Position setpoint i [m] for t in [times[i], times[i+1]); velocity reference zero."""

    times: tuple = (0.0, 4.0)  # s
    positions: tuple = ((0.0, 0.0, 0.5), (1.0, 0.0, 1.0))  # m, (n, 3)

    def __post_init__(self):
        t = _arr("times", self.times, ndim=1)
        _check_times(t)
        p = _arr("positions", self.positions, shape=(t.size, 3))
        object.__setattr__(self, "times", _tup(t))
        object.__setattr__(self, "positions", _tup(p))

    def _values(self, ts):
        return np.array(self.positions)[_piece_index(np.array(self.times), ts)]

    def _velocities(self, ts):
        return np.zeros((ts.size, 3))


@dataclass(frozen=True)
class CircleReference(_Reference):
    """Horizontal circle: p(t) = center + radius (cos a, sin a, 0), a = +-2 pi t / period
    (+ counter-clockwise seen from above), at height z; p(0) = (cx + radius, cy, z)."""

    center: tuple = (0.0, 0.0)  # m, (x, y)
    radius: float = 1.0  # m
    period: float = 10.0  # s per turn
    z: float = 1.0  # m
    ccw: bool = True

    def __post_init__(self):
        object.__setattr__(self, "center", _tup(_arr("center", self.center, shape=(2,))))
        _pos_finite("radius", self.radius)
        _pos_finite("period", self.period)
        if not np.isfinite(self.z):
            raise ValueError(f"z must be finite, got {self.z!r}")

    def _rate(self):
        return (1.0 if self.ccw else -1.0) * 2.0 * np.pi / self.period

    def _values(self, ts):
        a = self._rate() * ts
        out = np.empty((ts.size, 3))
        out[:, 0] = self.center[0] + self.radius * np.cos(a)
        out[:, 1] = self.center[1] + self.radius * np.sin(a)
        out[:, 2] = self.z
        return out

    def _velocities(self, ts):
        w = self._rate()
        a = w * ts
        out = np.zeros((ts.size, 3))
        out[:, 0] = -self.radius * w * np.sin(a)
        out[:, 1] = self.radius * w * np.cos(a)
        return out


@dataclass(frozen=True)
class LinearReference(_Reference):
    """p(t) = p0 + (p1 - p0) t / duration for 0 <= t <= duration; p0 before, p1 after [m]."""

    p0: tuple = (0.0, 0.0, 2.0)  # m
    p1: tuple = (5.0, 0.0, 2.0)  # m
    duration: float = 10.0  # s

    def __post_init__(self):
        object.__setattr__(self, "p0", _tup(_arr("p0", self.p0, shape=(3,))))
        object.__setattr__(self, "p1", _tup(_arr("p1", self.p1, shape=(3,))))
        _pos_finite("duration", self.duration)

    def _values(self, ts):
        s = np.clip(ts / self.duration, 0.0, 1.0)[:, None]
        return np.array(self.p0) + s * (np.array(self.p1) - np.array(self.p0))

    def _velocities(self, ts):
        inside = ((ts >= 0.0) & (ts < self.duration)).astype(float)[:, None]
        return inside * (np.array(self.p1) - np.array(self.p0)) / self.duration


# --- scenario profiles of the paper (Sec. V-B, V-C) ------------------------------------------

def scenario1_disturbance() -> PiecewiseConstantWrench:
    """3 N along world -z for t < 4 s, then 3 N along world +x."""
    return PiecewiseConstantWrench()


def scenario1_reference() -> PiecewiseConstantReference:
    return PiecewiseConstantReference()


def scenario2_disturbance() -> SinusoidalWrench:
    """d(t) = [1.2 + 0.15 sin(0.4 pi t), 0.5 + 0.2 sin(2 pi t), 2 + 0.4 sin(pi t), 0, 0, 0]."""
    return SinusoidalWrench(offset=(1.2, 0.5, 2.0, 0, 0, 0), amplitude=(0.15, 0.2, 0.4, 0, 0, 0),
                            omega=(0.4 * np.pi, 2 * np.pi, np.pi, 0, 0, 0))


def scenario2_reference() -> CircleReference:
    """Radius 1 m, two turns in 20 s, z = 1 m, centred at the origin, from (1, 0, 1), CCW."""
    return CircleReference(center=(0.0, 0.0), radius=1.0, period=10.0, z=1.0, ccw=True)


def scenario3_disturbance() -> SinusoidalWrench:
    """d(t) = sin(pi t / 7) [0.5, 0.5, -0.5, 0.1, 0.1, 0.1]."""
    return SinusoidalWrench(amplitude=(0.5, 0.5, -0.5, 0.1, 0.1, 0.1), omega=(np.pi / 7,) * 6)


def scenario3_reference() -> LinearReference:
    """(0, 0, 2) to (5, 0, 2) over 10 s."""
    return LinearReference()


# --- users' own references and disturbances -----------------------------------------------------

def _clamped_spline(times: np.ndarray, values: np.ndarray):
    """C^2 cubic spline through (times[i], values[i]) with zero first derivative at both ends
    (``bc_type="clamped"``), so that it joins the held end points (zero velocity) with a
    continuous velocity."""
    from scipy.interpolate import CubicSpline

    return CubicSpline(times, values, axis=0, bc_type="clamped")


@dataclass(frozen=True)
class WaypointReference(_Reference):
    """Time-stamped waypoints: p(t) a cubic spline through (times[i], positions[i]) [s, m],
    ``scipy.interpolate.CubicSpline`` with the clamped boundary condition (zero velocity at the
    first and last waypoint); the velocity feed-forward is the spline's derivative. Outside
    [times[0], times[-1]] the reference holds the first / last waypoint with zero velocity.

    ``yaw`` [rad]: None (no yaw reference: the OCP's attitude term is unchanged), one number (a
    constant yaw) or one angle per waypoint, interpolated by a clamped cubic spline as well and held
    outside the time range. Angles are used as given (not unwrapped): a full turn is written
    0 -> 6.2832. The reference attitude is hover rotated by the yaw about world z
    (``attitudes(ts)``, quaternions (w, x, y, z) as in ``core.model.lie``).
    """

    times: tuple = (0.0, 1.0)  # s, strictly increasing, at least 2
    positions: tuple = ((0.0, 0.0, 1.0), (1.0, 0.0, 1.0))  # m, (n, 3)
    yaw: object = None  # None | float | (n,) rad

    def __post_init__(self):
        t = _arr("times", self.times, ndim=1)
        if t.size < 2:
            raise ValueError(f"times must have at least 2 waypoints, got {t.tolist()}")
        _check_times(t)
        p = _arr("positions", self.positions, shape=(t.size, 3))
        object.__setattr__(self, "times", _tup(t))
        object.__setattr__(self, "positions", _tup(p))
        if self.yaw is not None:
            y = _arr("yaw", self.yaw)
            if y.ndim == 0:
                object.__setattr__(self, "yaw", float(y))
            elif y.shape == (t.size,):
                object.__setattr__(self, "yaw", _tup(y))
            else:
                raise ValueError(f"yaw must be one number or one angle per waypoint ({t.size}), got shape {y.shape}")

    @property
    def has_yaw(self) -> bool:
        return self.yaw is not None

    def _spline(self):
        s = self.__dict__.get("_spl")
        if s is None:
            s = _clamped_spline(np.array(self.times), np.array(self.positions))
            object.__setattr__(self, "_spl", s)
        return s

    def _clipped(self, ts):
        t0, t1 = self.times[0], self.times[-1]
        return np.clip(ts, t0, t1), (ts >= t0) & (ts <= t1)

    def _held(self, ts, out, data):
        """The end values exactly (not the spline's round-off) at and beyond the end points."""
        out[ts <= self.times[0]] = data[0]
        out[ts >= self.times[-1]] = data[-1]
        return out

    def _values(self, ts):
        tc, _ = self._clipped(ts)
        return self._held(ts, self._spline()(tc), self.positions)

    def _velocities(self, ts):
        tc, inside = self._clipped(ts)
        return self._spline()(tc, 1) * inside[:, None]

    def yaws(self, ts) -> np.ndarray:
        """Yaw reference [rad] at times ts, (len(ts),); zeros without a yaw reference."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        if self.yaw is None:
            return np.zeros(ts.size)
        if isinstance(self.yaw, float):
            return np.full(ts.size, self.yaw)
        s = self.__dict__.get("_yaw_spl")
        if s is None:
            s = _clamped_spline(np.array(self.times), np.array(self.yaw))
            object.__setattr__(self, "_yaw_spl", s)
        return self._held(ts, s(self._clipped(ts)[0]), self.yaw)

    def attitudes(self, ts) -> np.ndarray:
        """Reference attitudes (len(ts), 4): hover rotated by yaw(t) about world z, (w, x, y, z)."""
        half = 0.5 * self.yaws(ts)
        q = np.zeros((half.size, 4))
        q[:, 0] = np.cos(half)
        q[:, 3] = np.sin(half)
        return q


@dataclass(frozen=True)
class SumWrench(_Profile):
    """The sum of wrench profiles (``sum``: a tuple of profiles of this module with size 6), e.g.
    a constant wind force plus sinusoidal gusts plus Dryden turbulence. World wrench (f [N],
    tau [N m]) at the CoM."""

    sum: tuple = ()
    size = 6

    def __post_init__(self):
        terms = tuple(self.sum)
        if not terms:
            raise ValueError("sum must have at least one wrench profile")
        for i, p in enumerate(terms):
            if not (hasattr(p, "values") and getattr(p, "size", None) == 6) or isinstance(p, SumWrench):
                raise ValueError(f"sum[{i}] must be a wrench profile (not a sum), got {p!r}")
        object.__setattr__(self, "sum", terms)

    def _values(self, ts):
        out = np.zeros((ts.size, 6))
        for p in self.sum:
            out += p.values(ts)
        return out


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


@njit(cache=True)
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


# --- scalar evaluation in the loop ------------------------------------------------------------

def evaluator(profile):
    """A function ``t -> profile.value(t)`` for one finite time, bit for bit the same numbers, without
    the vectorised path's validation and temporaries: the closed loop's disturbance source calls it
    at every plant step and ``closed_loop.disturbance_bound_terms`` on its whole time grid.
    Piecewise-constant profiles look the piece up with ``bisect`` (the same piece as
    ``np.searchsorted(..., side="right")``), sinusoids evaluate the same elementwise numpy
    operations on the 6-vectors; any other profile falls back to ``profile.value``."""
    import bisect

    kind = type(profile)
    if kind in (PiecewiseConstantWrench, PiecewiseConstantReference):
        times = [float(t) for t in profile.times]
        table = np.array(profile.wrenches if kind is PiecewiseConstantWrench else profile.positions, dtype=float)
        last = len(times) - 1

        def piecewise(t):
            i = bisect.bisect_right(times, t) - 1
            return table[0 if i < 0 else (last if i > last else i)].copy()

        return piecewise
    if kind is SinusoidalWrench:
        off, amp = np.array(profile.offset), np.array(profile.amplitude)
        om, ph = np.array(profile.omega, dtype=float), np.array(profile.phase)

        def sinusoid(t):
            return off + amp * np.sin(t * om + ph)

        return sinusoid
    return profile.value
