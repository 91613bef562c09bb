"""Wrench (disturbance) profiles: piecewise constant and sinusoidal (the paper's Sec. V-B, V-C) and
a sum of profiles. ``value(t)`` -> (6,): world force [N], world torque [N m] at the CoM."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import _Profile, _Reference, _arr, _check_times, _piece_at, _piece_index, _pos_finite, _tup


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

    def _value(self, t):
        return np.array(self.wrenches[_piece_at(self.times, t)])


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
        # the four 6-vectors as arrays, built once (not fields: equality, repr and to_dict ignore them)
        object.__setattr__(self, "_arrays", tuple(np.array(getattr(self, n)) for n in ("offset", "amplitude", "omega", "phase")))

    def _values(self, ts):
        off, amp, om, ph = self._arrays
        return off + amp * np.sin(np.outer(ts, om) + ph)

    def _value(self, t):
        off, amp, om, ph = self._arrays
        return off + amp * np.sin(t * om + ph)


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

