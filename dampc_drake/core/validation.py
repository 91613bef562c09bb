"""Input validation shared by the core and the systems: one clear ValueError naming the value."""
from __future__ import annotations

import numpy as np


def finite_vector(name: str, value, n: int) -> np.ndarray:
    """Float copy of ``value`` with shape (n,) and only finite entries, else ValueError naming it."""
    arr = np.array(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite entries at indices "
                         f"{np.flatnonzero(~np.isfinite(arr)).tolist()}: {arr}")
    return arr


def check_input(name: str, value, size: int) -> np.ndarray:
    """Validated float copy of a plant input vector: right size and finite, else ValueError naming it."""
    return finite_vector(f"input '{name}'", np.ravel(value), size)


def check_plant_extras(com_offset, thrust_gain):
    """(com (3) or None, gain (4) or None) of a mismatched plant (``dampc_drake/mismatch.py``), checked."""
    com = None
    if com_offset is not None:
        com = np.asarray(com_offset, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise ValueError(f"com_offset must be 3 finite numbers [m], got {com_offset!r}")
    gain = None
    if thrust_gain is not None:
        gain = np.asarray(thrust_gain, dtype=float)
        if gain.shape != (4,) or not np.all(np.isfinite(gain)) or np.any(gain <= 0):
            raise ValueError(f"thrust_gain must be 4 positive finite numbers, got {thrust_gain!r}")
    return com, gain
