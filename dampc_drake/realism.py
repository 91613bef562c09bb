"""The ``realism:`` block of a scenario: sensors, state estimator, observer gains, rotor dynamics
and compute latency of a realistic closed loop (``dampc run all --realistic``).

Without it (``Scenario.realism = None``) the loop is the paper's ideal one: the controllers read
the exact plant state, the rotors produce the commanded thrust at once and each MPC input is
applied at the instant of the state it was computed from. With it, ``closed_loop.build_diagram``
inserts, between the plant and *every* controller (the same measurements for all three), a
motion-capture pose sensor, an IMU and a state estimator, and between the controllers and the
plant a compute-latency buffer and a first-order rotor-thrust lag with saturation (see
``dampc_drake/systems/realism_systems.py`` and ``dampc_drake/core/estimation/state_estimator.py``).

Scenario file form (every key optional; the defaults are the realistic preset)::

    realism:
      seed: 0
      noise_scale: 1.0                # multiplies every sensor noise and bias level
      mocap: {rate_hz: 100, position_std_m: 0.001, attitude_std_deg: 0.5}
      imu: {gyro_noise_density: 4.9e-5, gyro_bias_std: 0.002, gyro_bias_walk: 1.0e-5,
            accel_noise_density: 6.9e-4, accel_bias_std: 0.02, accel_bias_walk: 1.0e-4}
      estimator: {kind: kalman, attitude_rate: 1.0}     # kind: kalman | exact
      observer: {gains: rule, bandwidth_hz: [5.0, 30.0], force_noise_budget_N: 0.1,
                 torque_noise_budget_Nm: 0.02}          # gains: rule | paper
      rotor: {time_constant_s: 0.03, thrust_max_N: 20.0, assumed_thrust_rate_N_per_s: 10.0}
      latency: {mode: fixed, fixed_s: 0.002}            # mode: none | fixed | measured
      held_estimate_frame: null                         # body (eq. 37b) | world | null: the scenario's

Physical limits (bad values raise ``ValueError("realism.<field>: <what> (got <value>)")``):
noise levels >= 0 and at most 10x beyond any datasheet figure (position std <= 0.05 m, attitude
std <= 10 deg, densities <= 1e-2 in SI); capture rate 1-1000 Hz; rotor time constant > 0 and
<= 0.5 s; thrust_max in (0, 100] N; latency in [0, 0.1] s (a multiple of the plant step, checked
by ``Scenario``); observer bandwidths in (0, 500] Hz; estimator attitude rate in (0, 50] 1/s.
"""
from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError

_CFG = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)


class Mocap(BaseModel):
    """Motion-capture pose sensor (Vicon / OptiTrack class; ``core.estimation.SensorDefaults``)."""

    model_config = _CFG
    rate_hz: float = Field(100.0, ge=1.0, le=1000.0)
    position_std_m: float = Field(1e-3, ge=0.0, le=0.05)
    attitude_std_deg: float = Field(0.5, ge=0.0, le=10.0)


class Imu(BaseModel):
    """MEMS IMU at the plant rate (ICM-42688-P class). Densities in SI per sqrt(Hz)."""

    model_config = _CFG
    gyro_noise_density: float = Field(4.9e-5, ge=0.0, le=1e-2)  # rad/s/sqrt(Hz)
    gyro_bias_std: float = Field(2e-3, ge=0.0, le=0.1)  # rad/s
    gyro_bias_walk: float = Field(1e-5, ge=0.0, le=1e-2)  # rad/s/sqrt(s)
    accel_noise_density: float = Field(6.9e-4, ge=0.0, le=1e-2)  # m/s^2/sqrt(Hz)
    accel_bias_std: float = Field(2e-2, ge=0.0, le=1.0)  # m/s^2
    accel_bias_walk: float = Field(1e-4, ge=0.0, le=1e-2)  # m/s^2/sqrt(s)


class Estimator(BaseModel):
    model_config = _CFG
    kind: Literal["kalman", "exact"] = "kalman"  # exact: the controllers read the true state
    attitude_rate: float = Field(1.0, gt=0.0, le=50.0)  # 1/s, complementary-filter rate


class Observer(BaseModel):
    """NDOB gains: ``rule`` = ``core.estimation.ndob.design_gains`` from the bandwidths and the sensor noise;
    ``paper`` = the ideal loop's K, kp and the scenario's gamma^2."""

    model_config = _CFG
    gains: Literal["rule", "paper"] = "rule"
    bandwidth_hz: tuple[float, float] = (5.0, 30.0)  # requested (translational, rotational)
    force_noise_budget_N: float = Field(0.1, gt=0.0, le=10.0)
    torque_noise_budget_Nm: float = Field(0.02, gt=0.0, le=1.0)

    def model_post_init(self, _ctx):
        for b in self.bandwidth_hz:
            if not (0.0 < b <= 500.0):
                raise ValueError(f"bandwidth_hz must be in (0, 500] Hz, got {list(self.bandwidth_hz)}")


class Rotor(BaseModel):
    model_config = _CFG
    time_constant_s: Optional[float] = Field(0.03, gt=0.0, le=0.5)  # None: no lag
    thrust_max_N: float = Field(20.0, gt=0.0, le=100.0)  # per rotor, saturation in the plant
    assumed_thrust_rate_N_per_s: float = Field(10.0, ge=0.0, le=1e4)  # for the eq. 26 lag term


class Latency(BaseModel):
    model_config = _CFG
    mode: Literal["none", "fixed", "measured"] = "fixed"
    fixed_s: float = Field(2e-3, ge=0.0, le=0.1)


class Realism(BaseModel):
    """The ``realism:`` block (module docstring). Frozen, strict, no unknown keys, no inf/nan."""

    model_config = _CFG
    seed: int = Field(0, ge=0, le=2 ** 32 - 1)
    noise_scale: float = Field(1.0, ge=0.0, le=100.0)
    mocap: Mocap = Mocap()
    imu: Imu = Imu()
    estimator: Estimator = Estimator()
    observer: Observer = Observer()
    rotor: Rotor = Rotor()
    latency: Latency = Latency()
    held_estimate_frame: Literal["body", "world"] | None = None  # None: the scenario's held_estimate_frame

    # ------------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data) -> "Realism":
        """Validated construction; ValueError with one line ``realism.field: what (got ...)``."""
        if isinstance(data, Realism):
            return data
        if not isinstance(data, dict):
            raise ValueError(f"realism: must be a mapping of fields (got {data!r})")
        try:
            return cls.model_validate(_lists_to_tuples(data))
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(p) for p in err["loc"])
            msg = err["msg"].replace("\n", " ")
            where = f"realism.{loc}" if loc else "realism"
            raise ValueError(f"{where}: {msg} (got {err.get('input')!r})") from None

    def to_dict(self) -> dict:
        out = self.model_dump()
        out["observer"]["bandwidth_hz"] = list(self.observer.bandwidth_hz)
        return out

    def latency_steps(self, plant_dt: float) -> int:
        """Fixed latency in plant steps (0 for mode none/measured); ValueError if not a multiple."""
        if self.latency.mode != "fixed" or self.latency.fixed_s == 0.0:
            return 0
        ratio = self.latency.fixed_s / plant_dt
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"realism.latency.fixed_s: must be a multiple of plant_dt = {plant_dt!r} "
                             f"(got {self.latency.fixed_s!r})")
        return int(round(ratio))

    @property
    def has_noise(self) -> bool:
        m, i = self.mocap, self.imu
        levels = (m.position_std_m, m.attitude_std_deg, i.gyro_noise_density, i.gyro_bias_std, i.gyro_bias_walk,
                  i.accel_noise_density, i.accel_bias_std, i.accel_bias_walk)
        return self.noise_scale > 0 and any(v > 0 for v in levels)

    @property
    def has_rotor_lag(self) -> bool:
        return self.rotor.time_constant_s is not None

    @classmethod
    def ideal_equivalent(cls) -> "Realism":
        """Zero noise, exact estimator, no lag, no latency, the ideal loop's gains (and its frame:
        the scenario's ``held_estimate_frame``)."""
        return cls(noise_scale=0.0, estimator=Estimator(kind="exact"), observer=Observer(gains="paper"),
                   rotor=Rotor(time_constant_s=None), latency=Latency(mode="none"))


def _lists_to_tuples(d):
    if isinstance(d, dict):
        return {k: _lists_to_tuples(v) for k, v in d.items()}
    if isinstance(d, list):
        return tuple(_lists_to_tuples(v) for v in d)
    return d


REALISTIC = Realism()
