"""Disturbance and reference sources: stateless Drake systems whose outputs are pure functions
of the context time, evaluating a profile of ``dampc_drake.core.profiles``.

:func:`disturbance_source` is what the closed loop (``dampc_drake/closed_loop.py``) uses: a
piecewise-constant wrench (the paper's scenario 1) becomes a Drake ``TrajectorySource`` of a
zero-order-hold ``PiecewisePolynomial`` with the same pieces, evaluated in C++ (no Python call at
every plant step); any other profile a :class:`DisturbanceSource`. Both give the same d(t) bit
for bit (``tests/test_plants.py``).

Given the plant's step and the run's duration, a :class:`~dampc_drake.core.profiles.SinusoidalWrench`
(scenarios 2-4) also becomes a ``TrajectorySource``: the zero-order hold of the profile sampled at
the plant's steps t_k = k dt, i.e. the wrench the plant applies over [t_k, t_{k+1})
(``systems/mujoco_plant.py`` holds its input over a step). At the t_k themselves -- the only times
the closed loop reads it: the plant's update and the ``d_true_world`` logger, both periodic at dt
from 0, which Drake schedules at exactly k * dt -- it is the profile's own numpy evaluation
``values(t_k)`` (``value`` gives the same bits), bit for bit. Drake's C++ ``Sine`` primitive
is not: its sine differs from numpy's (libm's here) by up to 2.8e-16 at 81 % (scenario 2) and
74 % (scenarios 3-4) of the loop's 1 ms times over 20 s, so it is not used.
"""
from __future__ import annotations

import math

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


def disturbance_source(profile, sample_period: float | None = None, duration: float | None = None):
    """A system with one output (6), the world wrench d(t) of ``profile``: a ``TrajectorySource``
    for a :class:`~dampc_drake.core.profiles.PiecewiseConstantWrench` (module docstring), else a
    :class:`DisturbanceSource`.

    The zero-order hold's segment i is ``wrenches[i]`` on [times[i], times[i+1]), as the profile;
    t < times[0] evaluates the first segment and t beyond the last break the last one (Drake
    clamps t to the breaks), which an extra break after ``times[-1]`` makes ``wrenches[-1]``.
    A constant polynomial evaluates to its coefficient plus 0.0, which turns a -0.0 into +0.0:
    a profile with a negative zero keeps the Python source.

    ``sample_period`` dt and ``duration`` T [s] (both or neither): a
    :class:`~dampc_drake.core.profiles.SinusoidalWrench` becomes the zero-order hold of its samples
    at t_k = k dt, k = 0 .. ceil(T / dt) + 1 (module docstring): d(t_k) exactly at those times,
    d(t_k) held between them, and the last sample after them (a run of duration T reads none
    of those). Past :data:`MAX_SAMPLES` samples the Python source is kept."""
    if sample_period is not None and duration is not None and type(profile) is _profiles.SinusoidalWrench:
        src = _sampled_source(profile, float(sample_period), float(duration))
        if src is not None:
            return src
    if type(profile) is not _profiles.PiecewiseConstantWrench:
        return DisturbanceSource(profile)
    t = np.array(profile.times, float)
    src = _held(t, np.array(profile.wrenches, float), t[-1] + max(1.0, abs(t[-1])))
    return DisturbanceSource(profile) if src is None else src


def _held(ts, W, t_end):
    """The ``TrajectorySource`` holding W[i] (6,) on [ts[i], ts[i+1]) and the last row up to
    ``t_end`` and beyond, or None when W has a negative zero (a constant polynomial evaluates to
    its coefficient plus 0.0, which would turn it into +0.0)."""
    if np.any((W == 0) & np.signbit(W)):
        return None
    return TrajectorySource(PiecewisePolynomial.ZeroOrderHold(np.r_[ts, t_end], np.c_[W.T, W[-1]]))


MAX_SAMPLES = 100_000
"""Most samples :func:`disturbance_source` tabulates (100 s at 1 kHz). The table costs about
1.6 kB and 2 us to build per sample (20 000 samples: 32 MB, 40 ms, measured); a longer run keeps
the Python source, whose memory does not grow with the duration."""


def _sampled_source(profile, dt: float, duration: float):
    """The zero-order hold of ``profile`` at t_k = k dt (see :func:`disturbance_source`), or None
    (a negative zero among the samples, which the polynomial would turn into +0.0, or more than
    :data:`MAX_SAMPLES` samples)."""
    if not (math.isfinite(dt) and dt > 0 and math.isfinite(duration) and duration >= 0):
        raise ValueError(f"sample_period must be > 0 and duration >= 0 [s], got {dt!r}, {duration!r}")
    n = int(math.ceil(duration / dt)) + 2  # t_0 .. past T: k dt as Drake's periodic events compute it
    if n > MAX_SAMPLES:
        return None
    ts = np.arange(n, dtype=float) * dt
    return _held(ts, profile.values(ts), ts[-1] + dt)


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
