"""One builder for the closed loop (plant, disturbance, observer, controller) and its simulation.

``build_diagram(scenario, controller)`` assembles the loop every controller shares (plant,
disturbance, realism chain, MPC) and lets the controller's entry in ``dampc_drake/controllers.py``
add its own systems (vanilla MPC: none; DA-MPC: the NDOB; L1-NMPC: the L1 augmentation).
The nominal vehicle is the scenario's ``vehicle`` (``core.model.params.QuadrotorParams``), the gains
the scenario's controller config (``controllers.ControllerConfig``).

Realistic loop (``scenario.realism``, ``dampc_drake/realism.py``): motion capture + IMU + state
estimator (``systems/realism_systems.py``) between the plant and every controller (they all read
``state_estimate`` instead of the plant state; logged as ``x_est``), a compute-latency buffer
after the MPC (fixed, or the solve's measured wall time rounded up to the plant step) and a
first-order rotor lag with saturation before the plant (the rotors' thrust is logged as
``thrust_applied``). Latency: no controller predicts forward over it; each plans from the state it
was given, and the input it computes waits in the buffer (L1's inner loop runs after the buffer,
on fresh estimates, at 1 kHz). The NDOB reads the input after the buffer and, with a rotor lag,
the rotors' thrust (ESC rotor-speed telemetry). NDOB gains: ``core.estimation.ndob.design_gains`` from the
sensors (``observer.gains: rule``); the eq. 45 radius adds the eq. 26 modelling-error terms of
:func:`modelling_error_terms`. With zero noise, the ``exact`` estimator, no lag, no latency, the
paper's gains and the world frame (``Realism.ideal_equivalent()``) the logs equal the ideal loop's
bit for bit (``tests/test_realism.py``).

Every controller shares the cost (``core.control.mpc.MPC_WEIGHTS`` unless the scenario's controller config
overrides it), the solver and its settings, the horizon and the MPC rate; they differ only in what
the paper says they differ in.

Event timing. The plant steps at integer multiples of ``plant_dt``. Drake events at one tick read
the pre-tick Context, so the observer and controllers are offset inside a plant step:
NDOB at +0.25 dt, MPC at +0.5 dt, L1 at +0.75 dt. Each then reads the plant state of the same
physical instant, the NDOB reads the input the plant actually applied over its last step, the MPC
reads the NDOB's nominal state of that instant, and the plant applies a new input at its next
step (no extra delay beyond the zero-order hold).

Per-tick cost: every port read at the plant rate is a state output port or a Drake primitive, so
reading it runs no Python: the plant's ``state``, the MPC's outputs, L1's ``rotor_thrust``, the NDOB's
``observer_state`` (DA-MPC takes x_n and d_hat from it through a ``Demultiplexer``), the realistic
loop's IMU, estimate and latency outputs, and a piecewise-constant or sinusoidal disturbance
(``systems.sources.disturbance_source``: a ``TrajectorySource``, the same d(t) bit for bit at the
plant steps, where the loop reads it). The Python left per tick is the systems' update events
(``benchmarks/closed_loop.py`` splits the cost).

Logs (VectorLogSink at ``plant_dt``; a publish at t sees the state of physical time t; DA-MPC's
``x_nominal`` and ``d_hat_world`` are split from one log of the NDOB's ``observer_state`` port, the
world estimate computed per sample after the run exactly as the NDOB's world port would):
``t``, ``x_real``, ``x_nominal`` (NaN without observer), ``d_hat_world`` lags ``d_true_world`` by one
plant step (the estimate at t is computed from the state at t, i.e. of the wrench that acted up to t), ``x_pred`` (the MPC model's prediction
FOR time t made one MPC period earlier, eq. 40; only at the instants where such a prediction
exists, NaN elsewhere), ``u``, ``d_true_world``, ``d_hat_world`` (NaN without observer),
``p_ref``, ``solve_time_s``, ``solver_status``, ``solver_iterations`` (one per MPC solve),
``bound_eq45`` (eq. 45 bound for DA-MPC, NaN otherwise), ``tightening_m``, ``wall_time_s``,
``fallback`` and ``cold_restart`` (one per MPC tick: the closed-loop fallback was applied / the
tick solved cold after discarding its warm start, ``core.control.mpc``), ``vehicle_radius_m``.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import DiscreteTimeDelay, LogVectorOutput

from functools import lru_cache

from . import controllers as registry
from .core import bounds
from .core.estimation import state_estimator as est_core
from .core.control.mpc import MPC_WEIGHTS, MpcController, MpcSettings
from .core.estimation.ndob import NdobParams, body_to_world_rows, design_gains
from .core.model.params import QuadrotorParams, hover_state
from .core.profiles import PiecewiseConstantReference
from .systems.mpc_system import MpcSystem
from .systems.plants import make_plant, set_plant_state
from .systems.realism_systems import ImuSensor, LatencyBuffer, MocapSensor, RotorLag, StateEstimatorSystem
from .systems.sources import disturbance_source

CONTROLLERS = registry.NAMES


def realism_of(scenario):
    """The scenario's ``realism`` block (``dampc_drake.realism.Realism``) or None (ideal loop)."""
    return getattr(scenario, "realism", None)


def sensor_figures(realism) -> dict:
    """Sensor noise figures of a realism block in SI units, scaled by ``noise_scale``."""
    k = float(realism.noise_scale)
    m, i = realism.mocap, realism.imu
    return {
        "mocap_period": 1.0 / m.rate_hz,
        "position_std": k * m.position_std_m,
        "attitude_std": k * float(np.deg2rad(m.attitude_std_deg)),
        "gyro_noise_density": k * i.gyro_noise_density, "gyro_bias_std": k * i.gyro_bias_std,
        "gyro_bias_walk": k * i.gyro_bias_walk, "accel_noise_density": k * i.accel_noise_density,
        "accel_bias_std": k * i.accel_bias_std, "accel_bias_walk": k * i.accel_bias_walk,
    }


def make_estimator(realism, plant_dt: float, params: QuadrotorParams) -> est_core.StateEstimator:
    f = sensor_figures(realism)
    return est_core.StateEstimator(plant_dt, f["mocap_period"], f["position_std"], f["accel_noise_density"],
                                   f["accel_bias_walk"], realism.estimator.attitude_rate, params.gravity,
                                   f["accel_bias_std"], attitude_std=f["attitude_std"])


@lru_cache(maxsize=32)
def _gain_design(realism, plant_dt: float, ndob_dt: float, params: QuadrotorParams):
    """``core.estimation.ndob.design_gains`` for the sensors of ``realism``: translational channels see the
    Kalman velocity's increments, rotational ones the gyro's white noise (exact estimator: none)."""
    f = sensor_figures(realism)
    M = np.diag(params.mass_matrix)
    if realism.estimator.kind == "exact":
        level, incr = np.zeros(6), np.zeros(6)
    else:
        dv = make_estimator(realism, plant_dt, params).steady_velocity_increment_std()
        level = np.r_[np.zeros(3), np.full(3, f["gyro_noise_density"] / np.sqrt(plant_dt))]
        incr = np.r_[np.full(3, dv), np.zeros(3)]
    ob = realism.observer
    bw = np.r_[np.full(3, ob.bandwidth_hz[0]), np.full(3, ob.bandwidth_hz[1])]
    budget = np.r_[np.full(3, ob.force_noise_budget_N), np.full(3, ob.torque_noise_budget_Nm)]
    return design_gains(M, ndob_dt, bw, level, incr, budget)


def gain_design_for(scenario, params: QuadrotorParams):
    """The observer gain design of a realistic scenario (None for the ideal loop / ``gains: paper``)."""
    r = realism_of(scenario)
    if r is None or r.observer.gains != "rule":
        return None
    return _gain_design(r, float(scenario.plant_dt), float(scenario.ndob_dt), params)


def ndob_params_for(scenario, params: QuadrotorParams | None = None, controller: str = "da-mpc") -> NdobParams:
    """Ideal loop: the documented gains of ``core.estimation.ndob`` with the scenario's gamma^2. Realistic loop
    with ``observer.gains: rule``: K, kp and gamma^2 from ``core.estimation.ndob.design_gains``. Either way the
    ``ndob`` fields of ``controller``'s config (``scenario.controller_settings``) replace those.
    ``params``: the nominal vehicle (None: ``scenario.vehicle``)."""
    design = gain_design_for(scenario, scenario.vehicle if params is None else params)
    base = design.ndob if design is not None else NdobParams(gamma2=scenario.ndob_gamma2, dt=scenario.ndob_dt)
    return scenario.controller_config(controller).ndob_params(base)


def obstacle_constraints(scenario, params: QuadrotorParams) -> tuple:
    """The obstacles grown by the vehicle radius (``Scenario.resolved_vehicle_radius``, every
    controller; the metrics and figures use the same radius); DA-MPC's eq. 45 tightening is
    added on top by ``MpcSettings.tightening``."""
    rv = scenario.resolved_vehicle_radius(params)
    return tuple(o.constraint(rv) for o in scenario.obstacles)


def disturbance_bound_terms(scenario):
    """(d_bar, r_d_bar) of eq. 26/41 from the scenario's disturbance over its duration."""
    key = (scenario.disturbance, float(scenario.duration), bound_period(scenario))
    try:
        hash(key)
    except TypeError:  # a profile that is not a frozen dataclass: no cache
        return _disturbance_bound_terms.__wrapped__(*key)
    return _disturbance_bound_terms(*key)


@lru_cache(maxsize=64)
def _disturbance_bound_terms(disturbance, duration: float, dt: float):
    # one evaluation per (profile, duration, Delta t): a build asks for it up to four times, and a
    # campaign's controllers share it (``value`` takes the profiles' scalar path, core/profiles/base.py)
    ts = np.arange(0.0, duration + 1e-12, 1e-3)
    return bounds.disturbance_bounds(disturbance.value, ts, dt=dt)


def bound_period(scenario) -> float:
    """Delta t of eq. 41-45: 0.005 s (``bound_dt``), the 200 Hz MPC period of scenarios 3-4;
    never shorter than the MPC period actually used (``--fast`` runs the MPC at 100 Hz, and the
    bound must cover the prediction it is compared with)."""
    return max(float(scenario.bound_dt), float(scenario.mpc_dt))


def modelling_error_terms(scenario, params: QuadrotorParams) -> dict:
    """||w_me|| contributions of eq. 17/26 [N, N m] that the scenario declares:

    * ``plant_mismatch``: ``core.bounds.modelling_error_bound`` of the plant's mass matrix and
      allocation (thrust gains folded into B_r) against the nominal ones, with the external d_bar;
    * rotor lag (time constant tau): the lagged thrust trails the command by at most rho tau per
      rotor for commands changing at most rho N/s (``realism.rotor.assumed_thrust_rate_N_per_s``),
      so ||B (u - T)|| <= sigma_max(B) 2 rho tau (2: the four rotors, ||(1,1,1,1)|| = 2);
    * sensor noise: 3 x the norm of the estimate-noise std predicted by the gain rule
      (``core.estimation.ndob.estimate_noise_std``), the part of d_hat that is noise, not disturbance.

    Compute latency adds no term: the NDOB reads the input actually applied (after the latency)."""
    d_bar, _ = disturbance_bound_terms(scenario)
    out = {}
    mm = getattr(scenario, "plant_mismatch", None)
    if mm is not None and not mm.is_identity:
        pp = mm.plant_params(params)
        Br = pp.allocation * (np.ones(4) if mm.gain is None else mm.gain)[None, :]
        out["plant_mismatch"] = bounds.modelling_error_bound(params.mass_matrix, params.allocation, pp.mass_matrix,
                                                             Br, params.u_min, params.u_max, d_bar)
    r = realism_of(scenario)
    if r is not None:
        if r.has_rotor_lag:
            sB = float(np.linalg.norm(params.allocation, 2))
            out["rotor_lag"] = sB * 2.0 * r.rotor.assumed_thrust_rate_N_per_s * r.rotor.time_constant_s
        design = gain_design_for(scenario, params)
        if r.has_noise and design is not None:
            out["sensor_noise"] = 3.0 * float(np.linalg.norm(design.noise_std))
    return out


def eq45_bound(scenario, params: QuadrotorParams) -> float:
    """Eq. 45 radius with d_bar of eq. 26: sqrt(||d||^2 + ||w_me||^2), w_me from
    :func:`modelling_error_terms` (zero in the ideal loop, which then gives the paper's bound)."""
    d_bar, r_d_bar = disturbance_bound_terms(scenario)
    w = modelling_error_terms(scenario, params)
    d_eff = bounds.effective_disturbance_bound(d_bar, *w.values()) if w else d_bar
    if d_eff <= 0:
        return 0.0
    return bounds.tightening_radius(ndob_params_for(scenario, params), params.mass_matrix, d_eff, max(r_d_bar, 0.0),
                                    bound_period(scenario))


#: Attitude weight (roll, pitch, yaw of Log(q_ref^-1 q)) the MPC uses when the reference has a yaw
#: (``core.profiles.WaypointReference``) and the controller's settings give no ``Watt``: the yaw
#: alone is tracked; roll and pitch stay free for the position tracking, as in the paper's cost
#: (whose Watt is 0, ``core.control.mpc.MPC_WEIGHTS``).
YAW_TRACKING_WATT = (0.0, 0.0, 2.0)


def mpc_settings_for(scenario, controller: str, params: QuadrotorParams, tightening: float | None = None,
                     fault_windows=()) -> MpcSettings:
    """MPC settings of ``controller`` on ``scenario``. ``tightening`` [m] overrides the obstacle
    margin (default: eq. 45 radius for DA-MPC, 0 for the others, as in the paper); the ablation
    benchmark uses it to give vanilla MPC the DA-MPC's margin. Mode and tightening come from the
    controller's registry entry, solver settings and weights from the scenario's controller config."""
    entry = registry.get(controller)
    obstacles = obstacle_constraints(scenario, params)
    tight = eq45_bound(scenario, params) if (entry.tightened and obstacles) else 0.0
    if tightening is not None:
        if not (np.isfinite(tightening) and tightening >= 0):
            raise ValueError(f"tightening must be >= 0 [m], got {tightening!r}")
        tight = float(tightening)
    # Set points (piecewise-constant references) are not previewed: the paper's p_des changes at
    # t = 4 s without warning. Trajectories (circle, line) are previewed over the horizon.
    preview = not isinstance(scenario.reference, PiecewiseConstantReference)
    r = realism_of(scenario)
    held = scenario.held_estimate_frame if r is None or r.held_estimate_frame is None else r.held_estimate_frame
    cfg = scenario.controller_config(controller)
    fields = cfg.mpc_fields()
    if getattr(scenario.reference, "has_yaw", False) and "Watt" not in (cfg.mpc.get("weights") or {}):
        fields["weights"] = dataclasses.replace(fields.get("weights", MPC_WEIGHTS), Watt=YAW_TRACKING_WATT)
    return MpcSettings(mode=entry.mpc_mode, period=scenario.mpc_dt, N=scenario.horizon_steps, knot_dt=scenario.horizon_dt,
                       obstacles=obstacles, tightening=tight, preview=preview, held_frame=held,
                       intersample=bool(getattr(scenario, "intersample", True)),
                       fault_windows=tuple(fault_windows), **fields)


@dataclass
class ClosedLoop:
    diagram: object
    plant: object
    loggers: dict
    controller: str
    settings: MpcSettings
    bound: float
    visualizer: object = None  # MeshcatVisualizer of the live view (build_diagram(meshcat=...)), else None


def build_diagram(scenario, controller: str, tightening: float | None = None, fault_windows=(),
                  controller_cls=None, meshcat=None) -> ClosedLoop:
    """The closed loop of ``controller`` on ``scenario``. ``tightening``: see :func:`mpc_settings_for`;
    ``fault_windows`` ((t0, t1), ...) [s]: MPC solves forced to fail there (fault injection);
    ``controller_cls``: an ``MpcController`` subclass (e.g. ``core.control.generic_quadrotor``), default the analytic one;
    ``meshcat``: a ``pydrake.geometry.Meshcat`` for a live view of the plant's state
    (``systems/meshcat_live.py``; it reads the state only), default none."""
    entry = registry.get(controller)
    params = scenario.vehicle
    settings = mpc_settings_for(scenario, controller, params, tightening, fault_windows)
    dtp = scenario.plant_dt
    b = DiagramBuilder()
    x0 = hover_state(scenario.p0)
    realism = realism_of(scenario)
    # Model mismatch (dampc_drake/mismatch.py): only the plant gets the mismatched parameters; the
    # controllers keep the nominal ``params``. An input delay sits between the controller's command
    # and the plant's rotor_thrust input (``u`` is logged before the delay: the commanded thrust).
    mm = getattr(scenario, "plant_mismatch", None)
    plant_params = params if mm is None else mm.plant_params(params)
    plant = b.AddNamedSystem("plant", make_plant(scenario.plant, plant_params, dtp, initial_state=x0,
                                                 com_offset=None if mm is None else mm.com,
                                                 thrust_gain=None if mm is None else mm.gain))
    n_delay = 0 if mm is None else mm.delay_steps(dtp)
    plant_u = plant.GetInputPort("rotor_thrust")
    if n_delay:
        delay = b.AddNamedSystem("input_delay", DiscreteTimeDelay(dtp, n_delay, plant_u.size()))
        b.Connect(delay.get_output_port(), plant_u)
        plant_u = delay.get_input_port()
    logs = {}
    thrust_port = None  # the rotors' actual thrust when it differs from the command (rotor lag)
    # Realistic loop, plant side: rotor-thrust lag with saturation (realism_systems.RotorLag).
    if realism is not None and realism.has_rotor_lag:
        lag = b.AddNamedSystem("rotor_lag", RotorLag(realism.rotor.time_constant_s, dtp, params.u_min,
                                                     min(params.u_max, realism.rotor.thrust_max_N),
                                                     np.full(4, params.hover_thrust), offset=0.9 * dtp))
        b.Connect(lag.GetOutputPort("thrust"), plant_u)
        logs["thrust_applied"] = LogVectorOutput(lag.GetOutputPort("thrust"), b, dtp)
        plant_u = lag.GetInputPort("u_cmd")
        thrust_port = lag.GetOutputPort("thrust")
    dist = b.AddNamedSystem("disturbance", disturbance_source(scenario.disturbance, dtp, float(scenario.duration)))
    b.Connect(dist.get_output_port(0), plant.GetInputPort("disturbance_wrench"))
    # Realistic loop, sensor side: every controller reads the same state estimate.
    measured = plant.GetOutputPort("state")
    if realism is not None and realism.estimator.kind == "kalman":
        f = sensor_figures(realism)
        mocap = b.AddNamedSystem("mocap", MocapSensor(realism.seed, f["mocap_period"], f["position_std"],
                                                      f["attitude_std"], offset=0.05 * dtp))
        imu = b.AddNamedSystem("imu", ImuSensor(realism.seed, dtp, f, params.gravity, offset=0.05 * dtp))
        estimator = b.AddNamedSystem("estimator", StateEstimatorSystem(make_estimator(realism, dtp, params),
                                                                       offset=0.1 * dtp))
        b.Connect(plant.GetOutputPort("state"), mocap.GetInputPort("plant_state"))
        b.Connect(plant.GetOutputPort("state"), imu.GetInputPort("plant_state"))
        b.Connect(imu.GetOutputPort("imu"), estimator.GetInputPort("imu"))
        b.Connect(mocap.GetOutputPort("pose"), estimator.GetInputPort("pose"))
        measured = estimator.GetOutputPort("state_estimate")
        logs["x_est"] = LogVectorOutput(measured, b, dtp)
    mpc = b.AddNamedSystem("mpc", MpcSystem((controller_cls or MpcController)(settings, scenario.reference, params),
                                            offset=0.5 * dtp, state_time_shift=0.5 * dtp))
    b.Connect(measured, mpc.GetInputPort("plant_state"))
    # Compute latency between the MPC and whatever consumes its input (plant, NDOB, L1). No
    # controller predicts forward over the latency: each plans from the state it was given.
    mpc_u = mpc.GetOutputPort("rotor_thrust")
    n_lat = 0 if realism is None else realism.latency_steps(dtp)
    if realism is not None and (n_lat or realism.latency.mode == "measured"):
        nper = int(round(scenario.mpc_dt / dtp))
        lat = b.AddNamedSystem("latency", LatencyBuffer(dtp, nper, n_lat, realism.latency.mode == "measured",
                                                        u0=np.full(4, params.hover_thrust), offset=0.6 * dtp))
        b.Connect(mpc.GetOutputPort("rotor_thrust"), lat.GetInputPort("u_in"))
        b.Connect(mpc.GetOutputPort("solver_stats"), lat.GetInputPort("solver_stats"))
        mpc_u = lat.GetOutputPort("u")
    wiring = registry.Wiring(builder=b, scenario=scenario, params=params,
                             config=scenario.controller_config(controller), measured=measured, mpc=mpc,
                             mpc_u=mpc_u, plant_u=plant_u, thrust=thrust_port, x0=x0, logs=logs)
    u_port = entry.wire(wiring)
    logs["x_real"] = LogVectorOutput(plant.GetOutputPort("state"), b, dtp)
    logs["u"] = LogVectorOutput(u_port, b, dtp)
    logs["d_true_world"] = LogVectorOutput(dist.get_output_port(0), b, dtp)
    logs["x_pred_raw"] = LogVectorOutput(mpc.GetOutputPort("predicted_state"), b, dtp)
    logs["solver_stats"] = LogVectorOutput(mpc.GetOutputPort("solver_stats"), b, scenario.mpc_dt)
    visualizer = None
    if meshcat is not None:
        from .systems.meshcat_live import add_live_meshcat

        visualizer = add_live_meshcat(b, plant.GetOutputPort("state"), scenario, meshcat)
    diagram = b.Build()
    bound = eq45_bound(scenario, params) if entry.tightened else float("nan")
    return ClosedLoop(diagram, plant, logs, controller, settings, bound, visualizer)


def initialize_realism(loop: ClosedLoop, ctx, x0) -> None:
    """Sensor and estimator states at rest on x0 before ``Simulator.Initialize`` (the pose and IMU
    samples number 0; the estimator starts from them with zero velocity and biases), so the MPC's
    initial plan and the NDOB's initialisation already read the estimate, as on a vehicle."""
    d = loop.diagram
    if not d.HasSubsystemNamed("estimator"):
        return
    pose = d.GetSubsystemByName("mocap").set_initial(ctx, x0)
    imu = d.GetSubsystemByName("imu").set_initial(ctx, x0)
    d.GetSubsystemByName("estimator").set_initial(ctx, pose, imu)


def simulate(scenario, controller: str, progress_cb=None, chunk_s: float = 0.1, tightening: float | None = None,
             fault_windows=(), controller_cls=None, meshcat=None) -> dict:
    """Simulate one controller on one scenario; return the log dict (module docstring).
    ``controller_cls``, ``meshcat``: see :func:`build_diagram`; with ``meshcat`` the run is recorded
    and the recording published to it when the run ends."""
    loop = build_diagram(scenario, controller, tightening=tightening, fault_windows=fault_windows,
                         controller_cls=controller_cls, meshcat=meshcat)
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    set_plant_state(loop.plant, loop.plant.GetMyMutableContextFromRoot(ctx), hover_state(scenario.p0))
    if loop.diagram.HasSubsystemNamed("input_delay"):  # the delay line starts full of nominal hover thrust
        delay = loop.diagram.GetSubsystemByName("input_delay")
        dctx = delay.GetMyMutableContextFromRoot(ctx)
        n = dctx.get_discrete_state(0).size()
        dctx.SetDiscreteState(0, np.full(n, scenario.vehicle.hover_thrust))
    initialize_realism(loop, ctx, hover_state(scenario.p0))
    if loop.visualizer is not None:
        loop.visualizer.StartRecording()
    wall0 = time.perf_counter()
    sim.Initialize()
    T = float(scenario.duration)
    t = 0.0
    while t < T - 1e-12:
        t = min(T, t + chunk_s)
        sim.AdvanceTo(t)
        if progress_cb is not None:
            progress_cb(t)
    wall = time.perf_counter() - wall0
    if loop.visualizer is not None:
        loop.visualizer.StopRecording()
        loop.visualizer.PublishRecording()
    return collect_logs(scenario, loop, ctx, wall)


def collect_logs(scenario, loop: ClosedLoop, ctx, wall: float) -> dict:
    def get(name):
        lg = loop.loggers[name].FindLog(ctx)
        return lg.sample_times().copy(), lg.data().T.copy()

    t, x = get("x_real")
    n = t.size
    out = {"t": t, "x_real": x}
    for key in ("u", "d_true_world"):
        tt, v = get(key)
        out[key] = v[:n]
    for key in ("x_est", "thrust_applied"):  # realistic loop only
        if key in loop.loggers:
            out[key] = get(key)[1][:n]
    nx = loop.plant.GetOutputPort("state").size()
    nd = loop.plant.GetInputPort("disturbance_wrench").size()
    if "ndob_state" in loop.loggers:  # [x_n, d_hat] (systems/ndob_system.py, port observer_state)
        s = get("ndob_state")[1][:n]
        out["x_nominal"] = s[:, :nx].copy()
        # the NDOB's disturbance_estimate_world port, sample by sample (body_to_world with q_n)
        out["d_hat_world"] = body_to_world_rows(s[:, nx:nx + nd], s[:, 3:7])
    else:
        out["x_nominal"] = np.full((n, nx), np.nan)
        out["d_hat_world"] = np.full((n, nd), np.nan)
    # x_pred: prediction for time t_i made one MPC period earlier (see module docstring).
    _, xpr = get("x_pred_raw")
    dtp = scenario.plant_dt
    nper = int(round(scenario.mpc_dt / dtp))
    x_pred = np.full((n, nx), np.nan)
    idx = np.arange(n)
    valid = (idx - 1 - nper >= 0) & ((idx - 1) % nper == 0)
    x_pred[valid] = xpr[idx[valid] - nper][:, :nx]
    out["x_pred"] = x_pred
    _, st = get("solver_stats")
    ticks = st[:, 0] >= 0  # every MPC tick (status -1: the sample before the first tick)
    out["solve_time_s"] = st[ticks, 2]  # 0 at unsafe-state ticks (no solve)
    out["solver_status"] = st[ticks, 0].astype(int)
    out["solver_iterations"] = st[ticks, 1].astype(int)
    out["fallback"] = st[ticks, 4].astype(bool)  # per MPC tick: fallback applied
    out["cold_restart"] = st[ticks, 5].astype(bool)
    out["vehicle_radius_m"] = scenario.resolved_vehicle_radius()
    out["p_ref"] = np.asarray(scenario.reference.values(t), float)
    if getattr(scenario.reference, "has_yaw", False):
        out["yaw_ref"] = np.asarray(scenario.reference.yaws(t), float)
    out["bound_eq45"] = np.full(n, loop.bound)
    out["tightening_m"] = float(loop.settings.tightening)
    out["wall_time_s"] = float(wall)
    return out
