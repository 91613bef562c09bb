"""Sensors, state estimator, compute latency and rotor dynamics of the realistic loop as thin Drake
LeafSystems around ``dampc_drake.core.estimation.state_estimator`` (configuration: ``dampc_drake/realism.py``).

Event offsets inside a plant step (the plant steps at integer multiples of dt; Drake events at one
time read the pre-tick Context; see ``dampc_drake/closed_loop.py``)::

    +0.05 dt  MocapSensor, ImuSensor   read the plant state of (k + 1) dt
    +0.10 dt  StateEstimatorSystem     fuses the samples of (k + 1) dt
    +0.25 dt  NDOB, +0.5 dt MPC, +0.75 dt L1 (read the estimate of (k + 1) dt)
    +0.60 dt  LatencyBuffer            releases the MPC input whose latency has elapsed
    +0.90 dt  RotorLag                 thrust the plant integrates over [(k + 1) dt, (k + 2) dt]

Every random number is ``core.estimation.normals(seed, stream, sample index)``: a pure function of
the Context's sample counters, so a cloned Context re-simulates identically.

Outputs read at every plant step (the IMU sample, the state estimate, the latency buffer's input)
are state output ports of a second discrete group that the system's update (and ``set_initial``)
writes next to its state: reading them runs no Python. That group is a function of the first.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..core.estimation import state_estimator as est
from ..core.model.actuation import latency_tick, rotor_lag_into
from ..core.model.params import NU, NX, QuadrotorParams
from ._context import own_context


class MocapSensor(LeafSystem):
    """Motion-capture pose: input ``plant_state`` (13); output ``pose`` (8) = [p (3), q (4), sample
    number (1)], held between samples (period ``1 / rate``)."""

    def __init__(self, seed: int, period: float, position_std: float, attitude_std: float, offset: float):
        super().__init__()
        self.seed, self.period = int(seed), float(period)
        self.position_std, self.attitude_std = float(position_std), float(attitude_std)
        self._x_in = self.DeclareVectorInputPort("plant_state", NX)
        self._i = self.DeclareDiscreteState(np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
        self.DeclareStateOutputPort("pose", self._i)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, float(offset), self._update)

    def measure(self, x, seq: int) -> np.ndarray:
        p, q = est.mocap_measure(x, self.position_std, self.attitude_std,
                                 est.normals(self.seed, est.STREAM_MOCAP, seq, 6))
        return np.concatenate([p, q, [float(seq)]])

    def _update(self, context, discrete_state):
        seq = int(discrete_state.get_value(self._i)[7]) + 1  # pre-filled with the Context's state
        x = np.asarray(self._x_in.Eval(context), float)
        discrete_state.get_mutable_vector(self._i).SetFromVector(self.measure(x, seq))

    def set_initial(self, context, x0) -> np.ndarray:
        """Sample number 0 of the initial state (the pose the vehicle sees before it starts)."""
        m = self.measure(np.asarray(x0, float), 0)
        own_context(self, context, True).SetDiscreteState(self._i, m)
        return m


class ImuSensor(LeafSystem):
    """IMU at period ``dt``: input ``plant_state`` (13); output ``imu`` (6) = [gyro (3) rad/s,
    accelerometer (3) m/s^2, body axes]. State: previous plant state (13), gyro and accelerometer
    biases (3 + 3, random walks), last sample (6), sample number (1)."""

    def __init__(self, seed: int, dt: float, s, gravity: float, offset: float):
        super().__init__()
        self.seed, self.dt, self.g = int(seed), float(dt), float(gravity)
        self.gyro_std = s["gyro_noise_density"] / math.sqrt(dt)
        self.accel_std = s["accel_noise_density"] / math.sqrt(dt)
        self.gwalk = s["gyro_bias_walk"] * math.sqrt(dt)
        self.awalk = s["accel_bias_walk"] * math.sqrt(dt)
        self.gbias0, self.abias0 = s["gyro_bias_std"], s["accel_bias_std"]
        self._x_in = self.DeclareVectorInputPort("plant_state", NX)
        self._i = self.DeclareDiscreteState(np.zeros(13 + 6 + 6 + 1))
        self._io = self.DeclareDiscreteState(np.zeros(6))  # group 1: the last sample, state[19:25]
        self.DeclareStateOutputPort("imu", self._io)
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, float(offset), self._update)

    def _update(self, context, discrete_state):
        s = np.array(discrete_state.get_value(self._i))  # pre-filled with the Context's state
        x = np.asarray(self._x_in.Eval(context), float)
        tick = int(s[25]) + 1
        n = est.normals(self.seed, est.STREAM_IMU, tick, 12)
        bg = s[13:16] + self.gwalk * n[6:9]
        ba = s[16:19] + self.awalk * n[9:12]
        gyro, acc = est.imu_measure(s[0:13], x, self.dt, self.g, bg, ba, self.gyro_std, self.accel_std, n[0:6])
        v = np.concatenate([x, bg, ba, gyro, acc, [tick]])
        discrete_state.set_value(self._i, v)
        discrete_state.set_value(self._io, v[19:25])

    def set_initial(self, context, x0) -> np.ndarray:
        """At rest on x0 with the turn-on biases; returns the first sample (6)."""
        x0 = np.asarray(x0, float)
        b = est.normals(self.seed, est.STREAM_BIAS, 0, 6)
        bg, ba = self.gbias0 * b[0:3], self.abias0 * b[3:6]
        gyro, acc = est.imu_measure(x0, x0, self.dt, self.g, bg, ba, self.gyro_std, self.accel_std,
                                    est.normals(self.seed, est.STREAM_IMU, 0, 12)[0:6])
        s = np.concatenate([x0, bg, ba, gyro, acc, [0.0]])
        context = own_context(self, context, True)
        context.SetDiscreteState(self._i, s)
        context.SetDiscreteState(self._io, s[19:25])
        return s[19:25]


class StateEstimatorSystem(LeafSystem):
    """Inputs ``imu`` (6), ``pose`` (8); output ``state_estimate`` (13) = [p_W, q_WB, v_B, w_B];
    state: the ``core.estimation.StateEstimator`` vector, one update per IMU period."""

    def __init__(self, estimator: est.StateEstimator, offset: float):
        super().__init__()
        self.estimator = estimator
        self._imu_in = self.DeclareVectorInputPort("imu", 6)
        self._pose_in = self.DeclareVectorInputPort("pose", 8)
        s0 = np.zeros(est.EST_SIZE)
        self._i = self.DeclareDiscreteState(s0)
        self._io = self.DeclareDiscreteState(estimator.estimate(s0))  # group 1: estimate(state)
        self.DeclareStateOutputPort("state_estimate", self._io)
        self.DeclarePeriodicDiscreteUpdateEvent(estimator.dt, float(offset), self._update)

    def _update(self, context, discrete_state):
        s = discrete_state.get_value(self._i)  # pre-filled with the Context's state (read-only)
        imu = self._imu_in.Eval(context)
        pose = self._pose_in.Eval(context)
        s1 = self.estimator.update(s, imu[0:3], imu[3:6], pose[0:3], pose[3:7], pose[7])
        if np.isfinite(s1).all():
            discrete_state.set_value(self._i, s1)
            discrete_state.set_value(self._io, self.estimator.estimate(s1))

    def set_initial(self, context, pose, imu) -> None:
        s = self.estimator.initial(pose[0:3], pose[3:7], imu[0:3])
        s[est.ISEQ] = pose[7]
        context = own_context(self, context, True)
        context.SetDiscreteState(self._i, s)
        context.SetDiscreteState(self._io, self.estimator.estimate(s))

    def get_estimator_state(self, context) -> np.ndarray:
        return np.array(own_context(self, context).get_discrete_state(self._i).get_value())


class LatencyBuffer(LeafSystem):
    """Compute latency: input ``u`` (4, the MPC output) and ``solver_stats`` (6, ``MpcSystem``); output ``u`` (4).

    The MPC solves at plant steps k = 0, nper, 2 nper, ... (period nper dt) from the state of
    (k + 1) dt. Without latency the plant applies that input from (k + 1) dt on. Here it is applied
    from (k + 1 + n) dt: n = ``fixed_steps``, or (``measured``) n = ceil(solve wall time / dt), the
    solve's own measured time rounded up to the plant step. The released input is the newest one
    whose latency has elapsed (an older, slower solve never overrides a newer one). Until the first
    release the output is ``u0`` (hover thrust). State: output (4), then ``capacity`` slots of
    (compute step, release step, u (4)); compute step -1 = empty."""

    def __init__(self, dt: float, nper: int, fixed_steps: int = 0, measured: bool = False,
                 u0=None, offset: float = 0.0, capacity: int = 64):
        super().__init__()
        self.dt, self.nper, self.n, self.measured, self.cap = float(dt), int(nper), int(fixed_steps), bool(measured), int(capacity)
        self._u_in = self.DeclareVectorInputPort("u_in", NU)
        self._stats_in = self.DeclareVectorInputPort("solver_stats", 6)
        init = np.full(4 + 6 * self.cap, -1.0)
        init[0:4] = np.zeros(4) if u0 is None else np.asarray(u0, float)
        self._i = self.DeclareDiscreteState(init)
        self._io = self.DeclareDiscreteState(init[0:4])  # group 1: the output, state[0:4]
        self._no_u = np.zeros(NU)  # latency_tick's u argument on ticks that store nothing
        self.DeclareStateOutputPort("u", self._io)
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, float(offset), self._update)

    def delay_steps(self, solve_time_s: float) -> int:
        if not self.measured:
            return self.n
        return max(0, int(math.ceil(float(solve_time_s) / self.dt - 1e-9)))

    def _update(self, context, discrete_state):
        # in place in the update's output (Drake fills it with the current state first); the slot
        # bookkeeping is one compiled call (core/model/actuation.py)
        s = discrete_state.get_mutable_value(self._i)
        k = int(round(context.get_time() / self.dt - 0.5))  # plant step of this event (offset < dt)
        if k % self.nper == 0:  # an MPC tick: store its input with its release step
            released = latency_tick(s, self.cap, k, True, self.delay_steps(self._stats_in.Eval(context)[2]),
                                    self._u_in.Eval(context))
        else:
            released = latency_tick(s, self.cap, k, False, 0, self._no_u)
        if released:
            discrete_state.set_value(self._io, s[0:4])


class RotorLag(LeafSystem):
    """First-order rotor-thrust lag with saturation, applied in the plant: input ``u_cmd`` (4),
    output ``thrust`` (4). Per plant step: T <- T + (1 - exp(-dt / tau)) (clip(u, u_min, u_max) - T),
    the exact zero-order-hold discretisation of tau T' = sat(u) - T; the plant integrates the new T
    over its next step. State: T (4), starting at ``u0`` (hover)."""

    def __init__(self, tau: float, dt: float, u_min: float, u_max: float, u0, offset: float):
        super().__init__()
        if not (np.isfinite(tau) and tau > 0):
            raise ValueError(f"rotor time constant must be > 0 [s], got {tau!r}")
        self.tau, self.dt = float(tau), float(dt)
        self.alpha = 1.0 - math.exp(-self.dt / self.tau)
        self.u_min, self.u_max = float(u_min), float(u_max)
        self._u_in = self.DeclareVectorInputPort("u_cmd", NU)
        self._i = self.DeclareDiscreteState(np.asarray(u0, float))
        self.DeclareStateOutputPort("thrust", self._i)
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, float(offset), self._update)

    def _update(self, context, discrete_state):
        # T and out are the same (pre-filled) vector: rotor_lag_into reads T[i] before writing out[i]
        rotor_lag_into(discrete_state.get_value(self._i), self._u_in.Eval(context), self.alpha,
                       self.u_min, self.u_max, discrete_state.get_mutable_value(self._i))


def hover(params: QuadrotorParams) -> np.ndarray:
    return np.full(4, params.hover_thrust)
