"""Profile base classes and validation helpers (plain numpy): frozen, validated, pure functions of
time with ``value(t)`` and the vectorised ``values(ts)`` -> (len(ts), n)."""
from __future__ import annotations

import bisect
import math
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
        """``values`` at one time, the same numbers bit for bit. A finite float goes to ``_value``,
        which subclasses with a cheap scalar form override (the closed loop calls it at every plant
        step, and the eq. 45 bound on its whole time grid); anything else takes the checked
        vectorised path."""
        if isinstance(t, float) and math.isfinite(t):
            return self._value(t)
        return self.values(np.array([t]))[0]

    def _value(self, t: float) -> np.ndarray:
        return self._values(np.array([t]))[0]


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


def _piece_at(times: tuple, t: float) -> int:
    """``_piece_index`` for one time: the same piece, found with ``bisect`` on the times tuple."""
    return min(max(bisect.bisect_right(times, t) - 1, 0), len(times) - 1)


def _check_times(times: np.ndarray, name="times"):
    if times.size < 1 or np.any(np.diff(times) <= 0):
        raise ValueError(f"{name} must be non-empty and strictly increasing, got {times.tolist()}")

