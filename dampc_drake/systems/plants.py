"""Swap the reference plant with one argument: ``make_plant("mujoco" | "drake", ...)``.

Both plants have input ports ``rotor_thrust`` (4) [N] and ``disturbance_wrench`` (6, world wrench at
the CoM) and output port ``state`` (13) = [p_W, q_WB (wxyz), v_B, w_B].
"""
from __future__ import annotations

from ..core.model.params import QuadrotorParams

PLANT_KINDS = ("mujoco", "drake")


def make_plant(kind: str, params: QuadrotorParams, time_step: float = 1e-3,
               initial_state=None, com_offset=None, thrust_gain=None):
    """A ``MujocoQuadrotor`` ("mujoco") or a ``DrakeQuadrotor`` ("drake").

    ``com_offset`` (3) [m, body frame] and ``thrust_gain`` (4) model a plant that differs from
    ``params`` (see ``dampc_drake.mismatch``); None = as ``params``. With a CoM offset the state
    output of both plants is the CoM frame's state.
    """
    if kind == "mujoco":
        from .mujoco_plant import MujocoQuadrotor

        return MujocoQuadrotor(params, time_step, initial_state, com_offset=com_offset, thrust_gain=thrust_gain)
    if kind == "drake":
        from .drake_plant import DrakeQuadrotor

        return DrakeQuadrotor(params, time_step, initial_state, com_offset=com_offset, thrust_gain=thrust_gain)
    raise ValueError(f"plant kind must be one of {PLANT_KINDS}, got {kind!r}")


def set_plant_state(plant, context, x=None) -> None:
    """Set the 13-vector state x (default: the plant's ``initial_state``) of either plant kind.

    ``context`` is the plant's own context or a root context containing it. Call this after
    creating the simulator's context: the Drake plant's default context has no initial velocity.
    """
    plant.set_initial_state(context, plant.initial_state if x is None else x)


def get_plant_state(plant, context):
    """The 13-vector state of either plant kind from its own or a root context."""
    return plant.get_state(context)
