"""The disturbance and reference profiles of the paper's scenarios (Sec. V-B, V-C)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .references import CircleReference, LinearReference, PiecewiseConstantReference
from .wrenches import PiecewiseConstantWrench, SinusoidalWrench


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

