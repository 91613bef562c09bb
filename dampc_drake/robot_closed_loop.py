"""Closed loop of a generic robot (a scenario with a ``robot:`` block) as one Drake Diagram:

    Drake MultibodyPlant (discrete, plant_dt; the robot's own URDF / SDF) -> state
    RobotDisturbance: channel magnitudes = the first components of the scenario's disturbance
      profile, mapped to a generalized force tau_d(q) (``robots.robot_spec``)
    RobotMpcSystem (``core.control.robot_mpc``): vanilla MPC (Problem 1) or DA-MPC (Problem 2, with the
      generic NDOB ``systems.ndob_system.EulerLagrangeNdobSystem`` at ndob_dt)
    plant input: applied generalized force B u + tau_d

Event offsets inside a plant step as ``closed_loop.py``: NDOB +0.25 dt, MPC +0.5 dt. L1-NMPC is
quadrotor-specific (``core.control.l1``) and is rejected for generic robots. Logs: t, x, u, tau_d, d_hat
(NaN without observer), solver status / iterations / solve time per MPC tick.
"""
from __future__ import annotations

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput, MatrixGain

from .core.estimation.ndob import NdobParams
from .core.control.robot_mpc import RobotMpc, RobotMpcSettings
from .models.mbp_model import load_plant
from .robots.robot_spec import generalized_disturbance
from .systems.ndob_system import EulerLagrangeNdobSystem

ROBOT_CONTROLLERS = ("vanilla-mpc", "da-mpc")


class RobotDisturbance(LeafSystem):
    def __init__(self, spec, plant, profile):
        super().__init__()
        self.spec, self.plant, self.profile = spec, plant, profile
        self.ctx = plant.CreateDefaultContext()
        nx = plant.num_positions() + plant.num_velocities()
        self.DeclareVectorInputPort("state", nx)
        self.DeclareVectorOutputPort("tau", plant.num_velocities(), self._calc)

    def _calc(self, context, out):
        self.plant.SetPositionsAndVelocities(self.ctx, self.get_input_port(0).Eval(context))
        vals = np.asarray(self.profile.value(context.get_time()), float)[: len(self.spec.channels)]
        out.SetFromVector(generalized_disturbance(self.spec, self.plant, self.ctx, vals))


class RobotMpcSystem(LeafSystem):
    def __init__(self, mpc: RobotMpc, nx: int, nv: int, offset: float):
        super().__init__()
        self.mpc = mpc
        self.is_da = mpc.settings.mode == "da"
        self.DeclareVectorInputPort("plant_state", nx)
        if self.is_da:
            self.DeclareVectorInputPort("nominal_state", nx)
            self.DeclareVectorInputPort("disturbance_estimate", nv)
        nu = mpc.model.nu
        self._iu = self.DeclareDiscreteState(np.zeros(nu))
        self._is = self.DeclareDiscreteState(np.array([-1.0, 0.0, 0.0]))
        self._iw = self.DeclareAbstractState(AbstractValue.Make(None))
        self.DeclareStateOutputPort("u", self._iu)
        self.DeclareStateOutputPort("solver_stats", self._is)
        self.DeclarePeriodicUnrestrictedUpdateEvent(mpc.settings.period, offset, self._update)

    def _update(self, context, state):
        x = self.get_input_port(0).Eval(context)
        d_hat = None
        if self.is_da:
            x = self.get_input_port(1).Eval(context)
            d_hat = self.get_input_port(2).Eval(context)
        warm = context.get_abstract_state(self._iw).get_value()
        last = context.get_discrete_state(self._iu).get_value()
        u, warm, code, iters, st = self.mpc.step(x, warm, last, d_hat)
        state.get_mutable_discrete_state(self._iu).set_value(u)
        state.get_mutable_discrete_state(self._is).set_value(np.array([code, iters, st], float))
        state.get_mutable_abstract_state(self._iw).set_value(warm)


def mpc_settings(scenario, controller: str) -> RobotMpcSettings:
    if controller not in ROBOT_CONTROLLERS:
        raise ValueError(f"controller {controller!r} is not available for robot {scenario.robot.name!r} "
                         f"(L1-NMPC is quadrotor-specific; use {', '.join(ROBOT_CONTROLLERS)})")
    return RobotMpcSettings(mode="da" if controller == "da-mpc" else "vanilla", period=scenario.mpc_dt,
                            N=scenario.horizon_steps, knot_dt=scenario.horizon_dt)


def simulate_robot(scenario, controller: str, spec, meshcat=None) -> dict:
    """One closed-loop run; returns the log dict (module docstring)."""
    settings = mpc_settings(scenario, controller)
    dtp = scenario.plant_dt
    plant, sg, b = load_plant(spec.path, time_step=dtp, scene_graph=True)
    nq, nv = plant.num_positions(), plant.num_velocities()
    nx = nq + nv
    mpc = RobotMpc(spec.model, settings, spec.x_ref, spec.Q, spec.R, spec.QN)
    msys = b.AddNamedSystem("mpc", RobotMpcSystem(mpc, nx, nv, 0.5 * dtp))
    dist = b.AddNamedSystem("disturbance", RobotDisturbance(spec, spec.plant, scenario.disturbance))
    gain = b.AddSystem(MatrixGain(spec.B))
    add = b.AddSystem(Adder(2, nv))
    b.Connect(plant.get_state_output_port(), msys.get_input_port(0))
    b.Connect(plant.get_state_output_port(), dist.get_input_port(0))
    b.Connect(msys.GetOutputPort("u"), gain.get_input_port())
    b.Connect(gain.get_output_port(), add.get_input_port(0))
    b.Connect(dist.get_output_port(0), add.get_input_port(1))
    b.Connect(add.get_output_port(), plant.get_applied_generalized_force_input_port())
    if plant.num_actuators():
        zero = b.AddSystem(ConstantVectorSource(np.zeros(plant.num_actuators())))
        b.Connect(zero.get_output_port(), plant.get_actuation_input_port())
    logs = {}
    if settings.mode == "da":
        ndob = b.AddNamedSystem("ndob", EulerLagrangeNdobSystem(
            spec.ndob_dynamics(), NdobParams(K=spec.ndob_K, kp=spec.ndob_kp, gamma2=scenario.ndob_gamma2,
                                             dt=scenario.ndob_dt), offset=0.25 * dtp))
        b.Connect(plant.get_state_output_port(), ndob.GetInputPort("plant_state"))
        b.Connect(msys.GetOutputPort("u"), ndob.GetInputPort("applied_input"))
        b.Connect(ndob.GetOutputPort("nominal_state"), msys.GetInputPort("nominal_state"))
        b.Connect(ndob.GetOutputPort("disturbance_estimate"), msys.GetInputPort("disturbance_estimate"))
        logs["d_hat"] = LogVectorOutput(ndob.GetOutputPort("disturbance_estimate"), b, dtp)
    logs["x"] = LogVectorOutput(plant.get_state_output_port(), b, dtp)
    logs["u"] = LogVectorOutput(msys.GetOutputPort("u"), b, dtp)
    logs["tau_d"] = LogVectorOutput(dist.get_output_port(0), b, dtp)
    logs["stats"] = LogVectorOutput(msys.GetOutputPort("solver_stats"), b, scenario.mpc_dt)
    vis = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        vis = MeshcatVisualizer.AddToBuilder(b, sg, meshcat)
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(ctx), spec.x0)
    if vis is not None:
        vis.StartRecording()
    wall0 = time.perf_counter()
    sim.AdvanceTo(float(scenario.duration))
    wall = time.perf_counter() - wall0
    if vis is not None:
        vis.StopRecording()
        vis.PublishRecording()

    def get(name):
        lg = logs[name].FindLog(ctx)
        return lg.sample_times().copy(), lg.data().T.copy()

    t, x = get("x")
    n = t.size
    out = {"t": t, "x": x, "u": get("u")[1][:n], "tau_d": get("tau_d")[1][:n],
           "d_hat": get("d_hat")[1][:n] if "d_hat" in logs else np.full((n, nv), np.nan)}
    _, st = get("stats")
    ticks = st[:, 0] >= 0
    out["solver_status"] = st[ticks, 0].astype(int)
    out["solver_iterations"] = st[ticks, 1].astype(int)
    out["solve_time_s"] = st[ticks, 2]
    out["x_ref"] = np.asarray(spec.x_ref, float)
    out["wall_time_s"] = float(wall)
    return out
