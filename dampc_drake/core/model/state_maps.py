"""Body-origin <-> CoM-frame state maps shared by both reference plants (numpy; one numba kernel).

The package state x = [p_W, q_WB, v_B, w_B] (``core/model/params.py``) is the state of the CoM frame.
A simulator's free joint sits at the body origin, which is the CoM unless a plant mismatch moves
the CoM by ``com`` (3) [m, body frame] (``dampc_drake/mismatch.py``). The two frames share the
attitude R_WB and the angular velocity w_B; positions and linear velocities differ by the lever arm:

    p_com_W = p_o_W + R_WB com,        v_com_B = v_o_B + w_B x com.

``systems/mujoco_plant.py`` (MuJoCo qpos/qvel) and ``systems/drake_plant.py`` (MultibodyPlant
free-body state) convert through these two functions only. ``com`` None: the frames coincide and
the maps are the identity (bit for bit: no arithmetic is done).

:func:`free_joint_state_into` is the compiled map of a free joint at the CoM (MuJoCo's qpos/qvel
to x), which the MuJoCo plant runs at every step.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .lie import quat_to_rot


def origin_from_com(p_W, R_WB, v_B, w_B, com=None):
    """(p_o_W (3), v_o_B (3)): the body origin's position and body-frame velocity from the CoM's."""
    if com is None:
        return np.asarray(p_W, float), np.asarray(v_B, float)
    return p_W - R_WB @ com, v_B - np.cross(w_B, com)


def com_from_origin(p_o_W, R_WB, v_o_B, w_B, com=None):
    """(p_W (3), v_B (3)) of the CoM frame from the body origin's position and body-frame velocity."""
    if com is None:
        return np.asarray(p_o_W, float), np.asarray(v_o_B, float)
    return p_o_W + R_WB @ com, v_o_B + np.cross(w_B, com)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def free_joint_state_into(qpos, qvel, out):
    """x (13) into ``out`` from a free joint at the CoM: qpos = [p_W, q_WB (w x y z)], qvel = [v_W
    (world), w_B (body)]; v_B = R_WB^T v_W, each entry summed in index order with every product
    rounded, so the same bits on every host (numpy's ``R.T @ v_W`` calls BLAS, whose rounding
    depends on the CPU; it agrees to round-off; ``tests/test_plants.py``)."""
    R = quat_to_rot(qpos[3:7])
    for i in range(7):
        out[i] = qpos[i]
    for i in range(3):
        out[7 + i] = R[0, i] * qvel[0] + R[1, i] * qvel[1] + R[2, i] * qvel[2]
        out[10 + i] = qvel[3 + i]
