"""Meshcat replay of a closed-loop run as one self-contained HTML file (Drake's static Meshcat).

The animation is rebuilt from the run's log (not recorded live), so a replay can be made from any
``<controller>.npz`` later: the quadrotor (body, arms and rotor disks from ``QuadrotorParams``),
the obstacles, the reference path and the flown path. Open the file in a browser; it needs no
server. The replay opens with the camera framing the scene: ``scene_bounds`` (flown path,
reference and obstacles; pillars only over the heights flown) and ``camera_framing`` (the camera
back from the box's centre, far enough for the box's bounding sphere to fit the viewer's field of
view) give the pose ``write_replay`` sets with ``Meshcat.SetCameraPose``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatAnimation, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.common.eigen_geometry import Quaternion

from .core.model.params import QuadrotorParams

_MESHCAT = None

#: vertical field of view of Meshcat's default perspective camera [deg]
MESHCAT_FOV_DEG = 75.0
#: direction from the scene's centre to the camera (normalised): in front (-y), a little to the
#: side (-x) and above, so the x-z plane of the paper's figures is seen nearly face on
VIEW_DIRECTION = (-0.35, -1.0, 0.45)
#: z extent [m] drawn for a pillar (a vertical cylinder, from the floor up)
PILLAR_HEIGHT = 6.0


def _meshcat() -> Meshcat:
    global _MESHCAT  # one server per process, reused (it owns a port); cleared before each replay
    if _MESHCAT is None:
        _MESHCAT = Meshcat()
    return _MESHCAT


def quadrotor_parts(params: QuadrotorParams, color: Rgba = Rgba(0.85, 0.3, 0.1, 1)) -> list:
    """The drawn quadrotor, in its body frame: (name, shape, X_BG, colour) of the body, the arms
    and the rotor disks (``params.r``). Shared by the replay and the live view
    (``dampc_drake/systems/meshcat_live.py``)."""
    parts = [("body", Box(0.12, 0.12, 0.04), RigidTransform(), color)]
    for i, r in enumerate(params.r):
        r = np.asarray(r, float)
        parts.append((f"rotor{i}", Cylinder(0.08, 0.01), RigidTransform(r + np.array([0, 0, 0.02])),
                      Rgba(0.1, 0.1, 0.1, 0.6)))
        L = float(np.linalg.norm(r[:2]))
        yaw = float(np.arctan2(r[1], r[0]))
        parts.append((f"arm{i}", Box(L, 0.02, 0.02), RigidTransform(RotationMatrix.MakeZRotation(yaw), 0.5 * r), color))
    return parts


def obstacle_parts(obstacles) -> list:
    """(name, shape, X_WG, colour) of each obstacle: spheres, and pillars ``PILLAR_HEIGHT`` tall
    standing on the floor."""
    parts = []
    for j, o in enumerate(obstacles):
        c = np.asarray(o.center, float).copy()
        if o.kind == "sphere":
            shape = Sphere(o.radius)
        else:
            shape = Cylinder(o.radius, PILLAR_HEIGHT)
            c[2] = 0.5 * PILLAR_HEIGHT
        parts.append((str(j), shape, RigidTransform(c), Rgba(0.5, 0.5, 0.5, 0.8)))
    return parts


def scene_bounds(scenario, log: dict, pad: float = 0.25) -> tuple:
    """(lo, hi): the axis-aligned box [m] holding the flown path, the reference and the obstacles,
    grown by ``pad`` on every side. Pillars count with their footprint, over the heights of the
    paths only (they are drawn ``PILLAR_HEIGHT`` tall: framing all of that would shrink the flight)."""
    pts = [np.asarray(log["x_real"], float)[:, :3]]
    if "p_ref" in log:
        pts.append(np.asarray(log["p_ref"], float))
    pts = np.concatenate(pts)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        raise ValueError("x_real: no finite position to frame")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    zlo, zhi = lo[2], hi[2]
    for o in scenario.obstacles:
        c, r = np.asarray(o.center, float), float(o.radius)
        if o.kind == "sphere":
            lo, hi = np.minimum(lo, c - r), np.maximum(hi, c + r)
        else:
            lo[:2], hi[:2] = np.minimum(lo[:2], c[:2] - r), np.maximum(hi[:2], c[:2] + r)
    lo[2], hi[2] = min(lo[2], zlo), max(hi[2], zhi)
    return lo - pad, hi + pad


def camera_framing(lo, hi, fov_deg: float = MESHCAT_FOV_DEG, direction=VIEW_DIRECTION,
                   margin: float = 1.1) -> tuple:
    """(camera_in_world, target_in_world) [m] for a perspective camera that sees all of the box
    [lo, hi]: the target is the box's centre; the camera sits along ``direction`` from it at the
    distance where the box's bounding sphere (times ``margin``) fills the vertical field of view
    ``fov_deg``, r / sin(fov / 2)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) \
            or np.any(hi < lo):
        raise ValueError(f"bounds: need finite lo <= hi, 3 values each (got {lo}, {hi})")
    if not 0.0 < fov_deg < 180.0:
        raise ValueError(f"fov_deg: must be in (0, 180) (got {fov_deg})")
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    target = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.05) * margin
    return target + d * radius / np.sin(np.deg2rad(fov_deg) / 2.0), target


def write_replay(scenario, log: dict, path, fps: int = 50) -> Path:
    """Write ``path`` (HTML) replaying ``log`` of ``scenario`` (its nominal ``vehicle`` drawn); returns the path."""
    params = scenario.vehicle
    m = _meshcat()
    m.Delete()
    m.DeleteAddedControls()
    t = np.asarray(log["t"], float)
    x = np.asarray(log["x_real"], float)
    for name, shape, X, color in obstacle_parts(scenario.obstacles):
        m.SetObject(f"obstacles/{name}", shape, color)
        m.SetTransform(f"obstacles/{name}", X)
    if "p_ref" in log:
        m.SetLine("reference", np.asarray(log["p_ref"], float).T, 2.0, Rgba(0, 0, 0, 1))
    m.SetLine("flown", x[:, :3].T, 2.0, Rgba(0.1, 0.4, 0.9, 1))
    for name, shape, X, color in quadrotor_parts(params):
        m.SetObject(f"quad/{name}", shape, color)
        m.SetTransform(f"quad/{name}", X)
    anim = MeshcatAnimation(fps)
    n_frames = int(np.floor(t[-1] * fps)) + 1
    idx = np.searchsorted(t, np.arange(n_frames) / fps).clip(0, len(t) - 1)
    for f, i in enumerate(idx):
        q = x[i, 3:7] / np.linalg.norm(x[i, 3:7])
        anim.SetTransform(f, "quad", RigidTransform(Quaternion(q), x[i, :3]))
    m.SetAnimation(anim)
    camera, target = camera_framing(*scene_bounds(scenario, log))
    m.SetCameraPose(camera, target)
    path = Path(path)
    path.write_text(m.StaticHtml())
    return path
