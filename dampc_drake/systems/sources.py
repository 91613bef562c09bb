"""Disturbance and reference sources: stateless Drake LeafSystems whose outputs are pure functions
of the context time, evaluating a profile of ``dampc_drake.core.profiles``.
"""
from __future__ import annotations

from pydrake.systems.framework import BasicVector, LeafSystem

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
