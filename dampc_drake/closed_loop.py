"""One builder for the closed loop (plant, disturbance, observer, controller) and its simulation.

``build_diagram(scenario, controller)`` assembles, by controller name:

* ``vanilla-mpc``: MPC (Problem 1, measured state, no disturbance model) -> plant;
* ``da-mpc``: NDOB (1 kHz) + MPC (Problem 2: starts from x_n, model includes d_hat, obstacles
  tightened by the eq. 45 radius) -> plant;
* ``l1-nmpc``: the vanilla MPC -> L1 adaptive augmentation (1 kHz) -> plant.

Every controller shares the cost (``core.mpc.MPC_WEIGHTS``), the solver and its settings, the
horizon and the MPC rate; they differ only in what the paper says they differ in.

Event timing. The plant steps at integer multiples of ``plant_dt``. Drake events at one tick read
the pre-tick Context, so the observer and controllers are offset inside a plant step:
NDOB at +0.25 dt, MPC at +0.5 dt, L1 at +0.75 dt. Each then reads the plant state of the same
physical instant, the NDOB reads the input the plant actually applied over its last step, the MPC
reads the NDOB's nominal state of that instant, and the plant applies a new input at its next
step (no extra delay beyond the zero-order hold).

Logs (VectorLogSink at ``plant_dt``; a publish at t sees the state of physical time t):
``t``, ``x_real``, ``x_nominal`` (NaN without observer), ``d_hat_world`` lags ``d_true_world`` by one
plant step (the estimate at t is computed from the state at t, i.e. of the wrench that acted up to t), ``x_pred`` (the MPC model's prediction
FOR time t made one MPC period earlier, eq. 40; only at the instants where such a prediction
exists, NaN elsewhere), ``u``, ``d_true_world``, ``d_hat_world`` (NaN without observer),
``p_ref``, ``solve_time_s``, ``solver_status``, ``solver_iterations`` (one per MPC solve),
``bound_eq45`` (eq. 45 bound for DA-MPC, NaN otherwise), ``tightening_m``, ``wall_time_s``,
``fallback`` and ``cold_restart`` (one per MPC tick: the closed-loop fallback was applied / the
tick solved cold after discarding its warm start, ``core.mpc``), ``vehicle_radius_m``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import DiscreteTimeDelay, LogVectorOutput

from .core import bounds
from .core.l1 import L1Params
from .core.mpc import MpcController, MpcSettings
from .core.ndob import NdobParams
from .core.ocp import ObstacleConstraint
from .core.params import QuadrotorParams, hover_state
from .core.profiles import PiecewiseConstantReference
from .systems.l1_system import L1AugmentationSystem
from .systems.mpc_system import MpcSystem
from .systems.ndob_system import NdobSystem
from .systems.plants import make_plant, set_plant_state
from .systems.sources import DisturbanceSource

CONTROLLERS = ("vanilla-mpc", "l1-nmpc", "da-mpc")


def ndob_params_for(scenario) -> NdobParams:
    return NdobParams(gamma2=scenario.ndob_gamma2, dt=scenario.ndob_dt)


def vehicle_radius(scenario, params: QuadrotorParams) -> float:
    """The vehicle's collision radius [m]: the scenario's ``vehicle_radius``, or by default the
    airframe's bounding sphere (``QuadrotorParams.collision_radius``). Used by every
    controller's obstacle constraints, by the metrics and by the figures."""
    return scenario.resolved_vehicle_radius(params)


def obstacle_constraints(scenario, params: QuadrotorParams) -> tuple:
    """The obstacles grown by the vehicle radius (every controller); DA-MPC's eq. 45 tightening
    is added on top by ``MpcSettings.tightening``."""
    rv = vehicle_radius(scenario, params)
    return tuple(ObstacleConstraint(o.kind, tuple(o.center), float(o.radius) + rv) for o in scenario.obstacles)


def disturbance_bound_terms(scenario):
    """(d_bar, r_d_bar) of eq. 26/41 from the scenario's disturbance over its duration."""
    ts = np.arange(0.0, scenario.duration + 1e-12, 1e-3)
    return bounds.disturbance_bounds(scenario.disturbance.value, ts, dt=bound_period(scenario))


def bound_period(scenario) -> float:
    """Delta t of eq. 41-45: SPEC's 0.005 s (``bound_dt``), the 200 Hz MPC period of scenarios 3-4;
    never shorter than the MPC period actually used (``--fast`` runs the MPC at 100 Hz, and the
    bound must cover the prediction it is compared with)."""
    return max(float(scenario.bound_dt), float(scenario.mpc_dt))


def eq45_bound(scenario, params: QuadrotorParams) -> float:
    d_bar, r_d_bar = disturbance_bound_terms(scenario)
    if d_bar <= 0:
        return 0.0
    return bounds.tightening_radius(ndob_params_for(scenario), params.mass_matrix, d_bar, max(r_d_bar, 0.0),
                                    bound_period(scenario))


def mpc_settings_for(scenario, controller: str, params: QuadrotorParams, tightening: float | None = None,
                     fault_windows=()) -> MpcSettings:
    """MPC settings of ``controller`` on ``scenario``. ``tightening`` [m] overrides the obstacle
    margin (default: eq. 45 radius for DA-MPC, 0 for the others, as in the paper); the ablation
    benchmark uses it to give vanilla MPC the DA-MPC's margin."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r} (known: {', '.join(CONTROLLERS)})")
    mode = "da" if controller == "da-mpc" else "vanilla"
    obstacles = obstacle_constraints(scenario, params)
    tight = eq45_bound(scenario, params) if (mode == "da" and obstacles) else 0.0
    if tightening is not None:
        if not (np.isfinite(tightening) and tightening >= 0):
            raise ValueError(f"tightening must be >= 0 [m], got {tightening!r}")
        tight = float(tightening)
    # Set points (piecewise-constant references) are not previewed: the paper's p_des changes at
    # t = 4 s without warning. Trajectories (circle, line) are previewed over the horizon.
    preview = not isinstance(scenario.reference, PiecewiseConstantReference)
    return MpcSettings(mode=mode, period=scenario.mpc_dt, N=scenario.horizon_steps, knot_dt=scenario.horizon_dt,
                       obstacles=obstacles, tightening=tight, preview=preview,
                       intersample=bool(getattr(scenario, "intersample", True)),
                       fault_windows=tuple(fault_windows))


@dataclass
class ClosedLoop:
    diagram: object
    plant: object
    loggers: dict
    controller: str
    settings: MpcSettings
    bound: float


def build_diagram(scenario, controller: str, params: QuadrotorParams | None = None,
                  l1: L1Params | None = None, tightening: float | None = None, fault_windows=()) -> ClosedLoop:
    """``fault_windows`` ((t0, t1), ...) [s]: MPC solves forced to fail there (fault injection)."""
    params = params or QuadrotorParams()
    settings = mpc_settings_for(scenario, controller, params, tightening, fault_windows)
    dtp = scenario.plant_dt
    b = DiagramBuilder()
    x0 = hover_state(scenario.p0)
    # Model mismatch (issue 7): only the plant gets the mismatched parameters; the controllers
    # below keep the nominal ``params``. An input delay sits between the controller's command and
    # the plant's rotor_thrust input (``u`` is logged before the delay: the commanded thrust).
    mm = getattr(scenario, "plant_mismatch", None)
    plant_params = params if mm is None else mm.plant_params(params)
    plant = b.AddNamedSystem("plant", make_plant(scenario.plant, plant_params, dtp, initial_state=x0,
                                                 com_offset=None if mm is None else mm.com,
                                                 thrust_gain=None if mm is None else mm.gain))
    n_delay = 0 if mm is None else mm.delay_steps(dtp)
    plant_u = plant.GetInputPort("rotor_thrust")
    if n_delay:
        delay = b.AddNamedSystem("input_delay", DiscreteTimeDelay(dtp, n_delay, 4))
        b.Connect(delay.get_output_port(), plant_u)
        plant_u = delay.get_input_port()
    dist = b.AddNamedSystem("disturbance", DisturbanceSource(scenario.disturbance))
    b.Connect(dist.get_output_port(0), plant.GetInputPort("disturbance_wrench"))
    mpc = b.AddNamedSystem("mpc", MpcSystem(MpcController(settings, scenario.reference, params),
                                                 offset=0.5 * dtp, state_time_shift=0.5 * dtp))
    b.Connect(plant.GetOutputPort("state"), mpc.GetInputPort("plant_state"))
    logs = {}
    ndob = None
    if controller == "da-mpc":
        ndob = b.AddNamedSystem("ndob", NdobSystem(params, ndob_params_for(scenario), offset=0.25 * dtp))
        b.Connect(plant.GetOutputPort("state"), ndob.GetInputPort("plant_state"))
        b.Connect(mpc.GetOutputPort("rotor_thrust"), ndob.GetInputPort("applied_input"))
        b.Connect(ndob.GetOutputPort("nominal_state"), mpc.GetInputPort("nominal_state"))
        b.Connect(ndob.GetOutputPort("disturbance_estimate"), mpc.GetInputPort("disturbance_estimate"))
        b.Connect(mpc.GetOutputPort("rotor_thrust"), plant_u)
        logs["x_nominal"] = LogVectorOutput(ndob.GetOutputPort("nominal_state"), b, dtp)
        logs["d_hat_world"] = LogVectorOutput(ndob.GetOutputPort("disturbance_estimate_world"), b, dtp)
        u_port = mpc.GetOutputPort("rotor_thrust")
    elif controller == "l1-nmpc":
        l1sys = b.AddNamedSystem("l1", L1AugmentationSystem(params, l1 or L1Params(), initial_state=x0,
                                                            offset=0.75 * dtp))
        b.Connect(plant.GetOutputPort("state"), l1sys.GetInputPort("plant_state"))
        b.Connect(mpc.GetOutputPort("rotor_thrust"), l1sys.GetInputPort("mpc_input"))
        b.Connect(l1sys.GetOutputPort("rotor_thrust"), plant_u)
        u_port = l1sys.GetOutputPort("rotor_thrust")
    else:
        b.Connect(mpc.GetOutputPort("rotor_thrust"), plant_u)
        u_port = mpc.GetOutputPort("rotor_thrust")
    logs["x_real"] = LogVectorOutput(plant.GetOutputPort("state"), b, dtp)
    logs["u"] = LogVectorOutput(u_port, b, dtp)
    logs["d_true_world"] = LogVectorOutput(dist.get_output_port(0), b, dtp)
    logs["x_pred_raw"] = LogVectorOutput(mpc.GetOutputPort("predicted_state"), b, dtp)
    logs["solver_stats"] = LogVectorOutput(mpc.GetOutputPort("solver_stats"), b, scenario.mpc_dt)
    diagram = b.Build()
    bound = eq45_bound(scenario, params) if controller == "da-mpc" else float("nan")
    return ClosedLoop(diagram, plant, logs, controller, settings, bound)


def simulate(scenario, controller: str, progress_cb=None, params: QuadrotorParams | None = None,
             chunk_s: float = 0.1, tightening: float | None = None, fault_windows=()) -> dict:
    """Simulate one controller on one scenario; return the log dict (module docstring)."""
    loop = build_diagram(scenario, controller, params, tightening=tightening, fault_windows=fault_windows)
    sim = Simulator(loop.diagram)
    ctx = sim.get_mutable_context()
    set_plant_state(loop.plant, loop.plant.GetMyMutableContextFromRoot(ctx), hover_state(scenario.p0))
    if loop.diagram.HasSubsystemNamed("input_delay"):  # the delay line starts full of nominal hover thrust
        delay = loop.diagram.GetSubsystemByName("input_delay")
        dctx = delay.GetMyMutableContextFromRoot(ctx)
        n = dctx.get_discrete_state(0).size()
        dctx.SetDiscreteState(0, np.full(n, (params or QuadrotorParams()).hover_thrust))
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
    return collect_logs(scenario, loop, ctx, wall, params)


def collect_logs(scenario, loop: ClosedLoop, ctx, wall: float, params: QuadrotorParams | None = None) -> dict:
    def get(name):
        lg = loop.loggers[name].FindLog(ctx)
        return lg.sample_times().copy(), lg.data().T.copy()

    t, x = get("x_real")
    n = t.size
    out = {"t": t, "x_real": x}
    for key in ("u", "d_true_world"):
        tt, v = get(key)
        out[key] = v[:n]
    for key, width in (("x_nominal", 13), ("d_hat_world", 6)):
        if key in loop.loggers:
            out[key] = get(key)[1][:n]
        else:
            out[key] = np.full((n, width), np.nan)
    # x_pred: prediction for time t_i made one MPC period earlier (see module docstring).
    _, xpr = get("x_pred_raw")
    dtp = scenario.plant_dt
    nper = int(round(scenario.mpc_dt / dtp))
    x_pred = np.full((n, 13), np.nan)
    idx = np.arange(n)
    valid = (idx - 1 - nper >= 0) & ((idx - 1) % nper == 0)
    x_pred[valid] = xpr[idx[valid] - nper][:, :13]
    out["x_pred"] = x_pred
    _, st = get("solver_stats")
    ticks = st[:, 0] >= 0  # every MPC tick (status -1: the sample before the first tick)
    out["solve_time_s"] = st[ticks, 2]  # 0 at unsafe-state ticks (no solve)
    out["solver_status"] = st[ticks, 0].astype(int)
    out["solver_iterations"] = st[ticks, 1].astype(int)
    out["fallback"] = st[ticks, 4].astype(bool)  # per MPC tick: fallback applied
    out["cold_restart"] = st[ticks, 5].astype(bool)
    out["vehicle_radius_m"] = float(vehicle_radius(scenario, params or QuadrotorParams()))
    out["p_ref"] = np.asarray(scenario.reference.values(t), float)
    out["bound_eq45"] = np.full(n, loop.bound)
    out["tightening_m"] = float(loop.settings.tightening)
    out["wall_time_s"] = float(wall)
    return out
