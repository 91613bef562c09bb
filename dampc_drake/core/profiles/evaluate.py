"""Scalar evaluation of a profile in the closed loop."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .references import PiecewiseConstantReference
from .wrenches import PiecewiseConstantWrench, SinusoidalWrench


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

