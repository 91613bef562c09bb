"""The quadrotor MPC (``core.control.mpc.MpcController``: Problem 1 / Problem 2, eq. 37) solved through the
generic path: the OCP is a ``core.solver.generic_ocp.ManifoldOcp`` of the free-body model built from
``robots/quadrotor.urdf`` (``models.mbp_model.free_body_model``), with the analytic OCP's cost
(``QuadrotorTrackingCost``), input box, horizon and held disturbance. Everything else (reference,
warm start, validity checks, fallback) is the analytic controller's, so a closed loop run with this
controller differs from the default one only by the dynamics and derivative code. Obstacle
constraints and the infeasible-start relaxation are not supported by ``ManifoldOcp``: a scenario
with obstacles is rejected.

Use: ``closed_loop.simulate(scenario, controller, controller_cls=GenericQuadrotorController)``.
"""
from __future__ import annotations

import numpy as np

from ...models.mbp_model import free_body_model, load_plant
from ..solver.generic_ocp import ManifoldOcp, QuadrotorTrackingCost
from .mpc import MpcController

_MODELS: dict = {}


def quadrotor_models(params):
    """(world-wrench model, body-wrench model) of ``robots/quadrotor.urdf`` with ``params``'
    allocation and thrust box, compiled once per process and parameter set."""
    from ...robots.catalog import QUADROTOR_URDF

    key = (params.allocation.tobytes(), float(params.u_min), float(params.u_max))
    if key not in _MODELS:
        plant = load_plant(QUADROTOR_URDF)
        lo, hi = np.full(4, params.u_min), np.full(4, params.u_max)
        _MODELS[key] = (free_body_model(plant, params.allocation, lo, hi, name="quadrotor"),
                        free_body_model(plant, params.allocation, lo, hi, name="quadrotor", body_disturbance=True))
    return _MODELS[key]


class GenericQuadrotorController(MpcController):
    """``MpcController`` whose OCP is a ``ManifoldOcp`` of the URDF quadrotor (module docstring)."""

    def __init__(self, settings, reference, params):
        super().__init__(settings, reference, params)
        if self.obstacles:
            raise ValueError("generic quadrotor path: obstacle constraints are not supported by ManifoldOcp")
        self.world_model, self.body_model = quadrotor_models(params)
        urdf_mass = self.world_model.mass
        if abs(urdf_mass - params.mass) > 1e-12 or not np.allclose(self.world_model.J, params.J, rtol=0, atol=1e-12):
            raise ValueError(f"generic quadrotor path: robots/quadrotor.urdf (mass {urdf_mass}) does not match "
                             f"the scenario's vehicle (mass {params.mass})")

    def build_ocp(self, x_start, t, d_hat_B=None, recovery=None, recovery_t0: float = float("nan")):
        qo = super().build_ocp(x_start, t, d_hat_B, recovery, recovery_t0)
        if np.any(qo.d_W) and np.any(qo.d_B):
            raise ValueError("generic quadrotor path: one held disturbance frame at a time")
        body = bool(np.any(qo.d_B))
        model = self.body_model if body else self.world_model
        cost = QuadrotorTrackingCost(qo.p_ref, qo.v_ref, qo.u_ref, qo.weights, qo.N, qo.dt)
        go = ManifoldOcp(model, qo.x0, qo.N, qo.dt, cost, d=qo.d_B if body else qo.d_W, u_guess=qo.hover_guess())
        go.d_W, go.d_B = qo.d_W, qo.d_B  # read by MpcController.step for the one-period prediction
        return go
