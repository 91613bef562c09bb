"""Position references: piecewise constant, circle and line (the paper's Sec. V-B, V-C), and a
spline through users' time-stamped waypoints with an optional yaw. ``value(t)`` -> (3,) [m],
``velocity(t)`` -> (3,) [m/s]."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import _Profile, _Reference, _arr, _check_times, _piece_at, _piece_index, _pos_finite, _tup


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

    def _value(self, t):
        return np.array(self.positions[_piece_at(self.times, t)])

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

