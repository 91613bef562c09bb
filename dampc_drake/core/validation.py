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
