"""Disturbance and reference sources: stateless Drake systems whose outputs are pure functions
of the context time, evaluating a profile of ``dampc_drake.core.profiles``.

:func:`disturbance_source` is what the closed loop (``dampc_drake/closed_loop.py``) uses: a
piecewise-constant wrench (the paper's scenario 1) becomes a Drake ``TrajectorySource`` of a
zero-order-hold ``PiecewisePolynomial`` with the same pieces, evaluated in C++ (no Python call at
every plant step); any other profile a :class:`DisturbanceSource`. Both give the same d(t) bit
for bit (``tests/test_plants.py``).
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from ..core import profiles as _profiles

_WRENCH_TYPES = (_profiles.PiecewiseConstantWrench, _profiles.SinusoidalWrench)
_REFERENCE_TYPES = (_profiles.PiecewiseConstantReference, _profiles.CircleReference,
                    _profiles.LinearReference)


class DisturbanceSource(LeafSystem):
    """Output ``disturbance_wrench`` (6): world force [N] and world torque [N m] at the CoM, d(t)."""

    def __init__(self, profile):
        super().__init__()
        if not hasattr(profile, "value") or getattr(profile, "size", None) != 6:
            raise ValueError(f"profile must be a 6-D wrench profile (e.g. {_WRENCH_TYPES[0].__name__}), "
                             f"got {profile!r}")
        self._profile = profile  # frozen dataclass: immutable
        self.DeclareVectorOutputPort("disturbance_wrench", 6, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})

    @property
    def profile(self):
        return self._profile

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(self._profile.value(context.get_time()))


def disturbance_source(profile):
    """A system with one output (6), the world wrench d(t) of ``profile``: a ``TrajectorySource``
    for a :class:`~dampc_drake.core.profiles.PiecewiseConstantWrench` (module docstring), else a
    :class:`DisturbanceSource`.

    The zero-order hold's segment i is ``wrenches[i]`` on [times[i], times[i+1]), as the profile;
    t < times[0] evaluates the first segment and t beyond the last break the last one (Drake
    clamps t to the breaks), which an extra break after ``times[-1]`` makes ``wrenches[-1]``.
    A constant polynomial evaluates to its coefficient plus 0.0, which turns a -0.0 into +0.0:
    a profile with a negative zero keeps the Python source."""
    if type(profile) is not _profiles.PiecewiseConstantWrench:
        return DisturbanceSource(profile)
    W = np.array(profile.wrenches, float)
    if np.any((W == 0) & np.signbit(W)):
        return DisturbanceSource(profile)
    t = np.array(profile.times, float)
    breaks = np.r_[t, t[-1] + max(1.0, abs(t[-1]))]
    return TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, np.c_[W.T, W[-1]]))


class ReferenceSource(LeafSystem):
    """Outputs ``position_reference`` (3) [m] and ``velocity_reference`` (3) [m/s, world], at time t."""

    def __init__(self, profile):
        super().__init__()
        if not (hasattr(profile, "value") and hasattr(profile, "velocity")) or profile.size != 3:
            raise ValueError(f"profile must be a position reference (e.g. {_REFERENCE_TYPES[0].__name__}), "
                             f"got {profile!r}")
        self._profile = profile
        self.DeclareVectorOutputPort("position_reference", 3, self._calc_p,
                                     prerequisites_of_calc={self.time_ticket()})
        self.DeclareVectorOutputPort("velocity_reference", 3, self._calc_v,
                                     prerequisites_of_calc={self.time_ticket()})

    @property
    def profile(self):
        return self._profile

    def _calc_p(self, context, output: BasicVector):
        output.SetFromVector(self._profile.value(context.get_time()))

    def _calc_v(self, context, output: BasicVector):
        output.SetFromVector(self._profile.velocity(context.get_time()))
