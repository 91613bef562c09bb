"""Disturbance and reference profiles: frozen, validated, pure functions of time (plain numpy).

Shapes: ``value(t)`` -> (6,) for wrenches (world force [N], world torque [N m] at the CoM), (3,) for
position references [m]; references also give ``velocity(t)`` (3,) [m/s]; ``values(ts)`` is the
vectorised ``value`` -> (len(ts), n).

Scenario profiles of SPEC.md: :func:`scenario1_disturbance`, :func:`scenario2_disturbance`,
:func:`scenario3_disturbance` and the matching references.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


# --- scenario profiles of SPEC.md -------------------------------------------------------------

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
