"""Disturbance and reference profiles: frozen, validated, pure functions of time (plain numpy).

Shapes: ``value(t)`` -> (6,) for wrenches (world force [N], world torque [N m] at the CoM), (3,) for
position references [m]; references also give ``velocity(t)`` (3,) [m/s]; ``values(ts)`` is the
vectorised ``value`` -> (len(ts), n).

Users' own data: :class:`WaypointReference` (spline through time-stamped waypoints, optional yaw),
:class:`SumWrench` (a sum of wrench profiles), :class:`DrydenGust` (mean wind plus Dryden turbulence).

Scenario profiles of the paper (Sec. V): :func:`scenario1_disturbance`, :func:`scenario2_disturbance`,
:func:`scenario3_disturbance` and the matching references.

Modules: ``base`` (base classes, validation), ``wrenches``, ``references``, ``dryden``,
``scenarios`` (the paper's)."""
from .base import _Profile, _Reference
from .dryden import GUST_DT, GUST_HORIZON_S, DrydenGust, dryden_low_altitude
from .references import CircleReference, LinearReference, PiecewiseConstantReference, WaypointReference
from .scenarios import (scenario1_disturbance, scenario1_reference, scenario2_disturbance, scenario2_reference,
                        scenario3_disturbance, scenario3_reference)
from .wrenches import PiecewiseConstantWrench, SinusoidalWrench, SumWrench

__all__ = ["CircleReference", "DrydenGust", "GUST_DT", "GUST_HORIZON_S", "LinearReference",
           "PiecewiseConstantReference", "PiecewiseConstantWrench", "SinusoidalWrench", "SumWrench",
           "WaypointReference", "dryden_low_altitude", "scenario1_disturbance",
           "scenario1_reference", "scenario2_disturbance", "scenario2_reference", "scenario3_disturbance",
           "scenario3_reference"]
