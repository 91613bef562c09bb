"""Meshcat replay of a closed-loop run as one self-contained HTML file (Drake's static Meshcat).

The animation is rebuilt from the run's log (not recorded live), so a replay can be made from any
``<controller>.npz`` later: the quadrotor (body, arms and rotor disks from ``QuadrotorParams``),
the obstacles, the reference path and the flown path. Open the file in a browser; it needs no
server.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatAnimation, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.common.eigen_geometry import Quaternion

from .core.model.params import QuadrotorParams

_MESHCAT = None


def _meshcat() -> Meshcat:
    global _MESHCAT  # one server per process, reused (it owns a port); cleared before each replay
    if _MESHCAT is None:
        _MESHCAT = Meshcat()
    return _MESHCAT


def _quadrotor(m: Meshcat, params: QuadrotorParams, color: Rgba):
    m.SetObject("quad/body", Box(0.12, 0.12, 0.04), color)
    for i, r in enumerate(params.r):
        m.SetObject(f"quad/rotor{i}", Cylinder(0.08, 0.01), Rgba(0.1, 0.1, 0.1, 0.6))
        m.SetTransform(f"quad/rotor{i}", RigidTransform(r + np.array([0, 0, 0.02])))
        L = float(np.linalg.norm(r[:2]))
        yaw = float(np.arctan2(r[1], r[0]))
        m.SetObject(f"quad/arm{i}", Box(L, 0.02, 0.02), color)
        m.SetTransform(f"quad/arm{i}", RigidTransform(RotationMatrix.MakeZRotation(yaw), 0.5 * r))


def write_replay(scenario, log: dict, path, fps: int = 50) -> Path:
    """Write ``path`` (HTML) replaying ``log`` of ``scenario`` (its nominal ``vehicle`` drawn); returns the path."""
    params = scenario.vehicle
    m = _meshcat()
    m.Delete()
    m.DeleteAddedControls()
    t = np.asarray(log["t"], float)
    x = np.asarray(log["x_real"], float)
    for j, o in enumerate(scenario.obstacles):
        if o.kind == "sphere":
            m.SetObject(f"obstacles/{j}", Sphere(o.radius), Rgba(0.5, 0.5, 0.5, 0.8))
            m.SetTransform(f"obstacles/{j}", RigidTransform(np.asarray(o.center, float)))
        else:
            h = 6.0
            m.SetObject(f"obstacles/{j}", Cylinder(o.radius, h), Rgba(0.5, 0.5, 0.5, 0.8))
            c = np.asarray(o.center, float).copy()
            c[2] = 0.5 * h
            m.SetTransform(f"obstacles/{j}", RigidTransform(c))
    if "p_ref" in log:
        m.SetLine("reference", np.asarray(log["p_ref"], float).T, 2.0, Rgba(0, 0, 0, 1))
    m.SetLine("flown", x[:, :3].T, 2.0, Rgba(0.1, 0.4, 0.9, 1))
    _quadrotor(m, params, Rgba(0.85, 0.3, 0.1, 1))
    anim = MeshcatAnimation(fps)
    n_frames = int(np.floor(t[-1] * fps)) + 1
    idx = np.searchsorted(t, np.arange(n_frames) / fps).clip(0, len(t) - 1)
    for f, i in enumerate(idx):
        q = x[i, 3:7] / np.linalg.norm(x[i, 3:7])
        anim.SetTransform(f, "quad", RigidTransform(Quaternion(q), x[i, :3]))
    m.SetAnimation(anim)
    path = Path(path)
    path.write_text(m.StaticHtml())
    return path
