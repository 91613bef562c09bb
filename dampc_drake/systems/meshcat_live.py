"""Live Meshcat view of the closed loop (``dampc run --meshcat``): a ``SceneGraph`` holding the
quadrotor and the obstacles (the shapes of the static replay, ``dampc_drake/replay.py``), driven by
the plant's ``state`` through ``QuadrotorGeometryPose``, and drawn by Drake's
``MeshcatVisualizer``, all inside the closed-loop Diagram of ``closed_loop.build_diagram``.
``closed_loop.simulate`` records the run (``MeshcatVisualizer.StartRecording``) and publishes the
recording when it ends (``PublishRecording``): the browser at the printed URL shows the flight
live and then replays it. Off by default: nothing here is built without ``meshcat=``.

The view only reads the plant's state; it changes no state or input of the loop.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.geometry import (FramePoseVector, GeometryFrame, GeometryInstance, MakePhongIllustrationProperties,
                              MeshcatVisualizer, MeshcatVisualizerParams, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from ..core.model.params import NX
from ..replay import camera_framing, obstacle_parts, quadrotor_parts

#: Meshcat path under which the live view draws (the static replay uses the root)
PREFIX = "live"


class QuadrotorGeometryPose(LeafSystem):
    """Input ``state`` (NX: p_W, q_WB, v_B, w_B); output ``geometry_pose``: the pose of the
    quadrotor's geometry frame, X_WB = (q_WB normalised, p_W)."""

    def __init__(self, frame_id):
        super().__init__()
        self._frame_id = frame_id
        self.DeclareVectorInputPort("state", NX)
        self.DeclareAbstractOutputPort("geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc)

    def _calc(self, context, output):
        x = self.get_input_port(0).Eval(context)
        q = np.asarray(x[3:7], float)
        n = np.linalg.norm(q)
        q = q / n if np.isfinite(n) and n > 0 else np.array([1.0, 0.0, 0.0, 0.0])
        p = np.asarray(x[:3], float)
        fpv = output.get_mutable_value()
        fpv.clear()
        fpv.set_value(self._frame_id, RigidTransform(Quaternion(q), p if np.all(np.isfinite(p)) else np.zeros(3)))


def add_live_meshcat(builder, state_port, scenario, meshcat, publish_period: float = 1.0 / 32):
    """Add to ``builder`` a SceneGraph with the scenario's vehicle and obstacles, the pose system
    fed by ``state_port``, and a ``MeshcatVisualizer`` on ``meshcat`` (prefix ``PREFIX``); set the
    camera to frame the obstacles and the reference. Returns the visualizer."""
    sg = builder.AddNamedSystem("scene_graph", SceneGraph())
    source = sg.RegisterSource("quadrotor")
    frame = sg.RegisterFrame(source, GeometryFrame("quadrotor"))
    for name, shape, X, color in quadrotor_parts(scenario.vehicle):
        gid = sg.RegisterGeometry(source, frame, GeometryInstance(X, shape, f"quadrotor/{name}"))
        sg.AssignRole(source, gid, MakePhongIllustrationProperties(color.rgba))
    for name, shape, X, color in obstacle_parts(scenario.obstacles):
        gid = sg.RegisterAnchoredGeometry(source, GeometryInstance(X, shape, f"obstacle/{name}"))
        sg.AssignRole(source, gid, MakePhongIllustrationProperties(color.rgba))
    pose = builder.AddNamedSystem("geometry_pose", QuadrotorGeometryPose(frame))
    builder.Connect(state_port, pose.get_input_port(0))
    builder.Connect(pose.get_output_port(0), sg.get_source_pose_port(source))
    vis = MeshcatVisualizer.AddToBuilder(builder, sg, meshcat,
                                         MeshcatVisualizerParams(publish_period=publish_period, prefix=PREFIX))
    meshcat.SetCameraPose(*camera_framing(*_reference_bounds(scenario)))
    return vis


def _reference_bounds(scenario, pad: float = 0.5) -> tuple:
    """The box of the reference over the run and of the obstacles (the flown path is not known
    before the run: the replay frames that one)."""
    from ..replay import scene_bounds

    t = np.linspace(0.0, float(scenario.duration), 200)
    p = np.asarray(scenario.reference.values(t), float)
    return scene_bounds(scenario, {"x_real": p, "p_ref": p}, pad=pad)


class LiveMeshcat:
    """One Meshcat server for a run (``runner.run_scenario(meshcat=True)``): ``simulate`` runs one
    controller with the live view and keeps the page of its recording; ``pages`` maps each
    controller to that page (self-contained HTML, written as ``meshcat_<controller>.html``)."""

    def __init__(self):
        from pydrake.geometry import Meshcat

        self.meshcat = Meshcat()
        self.pages = {}

    @property
    def url(self) -> str:
        return self.meshcat.web_url()

    def write_pages(self, out_dir, controllers) -> list:
        """Write ``meshcat_<controller>.html`` in ``out_dir`` for each of ``controllers`` recorded;
        return the paths (a controller's page is dropped once written)."""
        from pathlib import Path

        paths = []
        for c in controllers:
            if c in self.pages:
                path = Path(out_dir) / f"meshcat_{c}.html"
                path.write_text(self.pages.pop(c))
                paths.append(path)
        return paths

    def simulate(self, scenario, controller, progress_cb=None):
        from ..closed_loop import simulate

        self.meshcat.Delete()
        self.meshcat.DeleteRecording()
        log = simulate(scenario, controller, progress_cb, meshcat=self.meshcat)
        self.pages[controller] = self.meshcat.StaticHtml()
        return log


_LIVE = None


def live_meshcat() -> LiveMeshcat:
    """The process's ``LiveMeshcat`` (one server, one URL, for every scenario of a ``dampc run``)."""
    global _LIVE
    if _LIVE is None:
        _LIVE = LiveMeshcat()
        print(f"dampc: live Meshcat view at {_LIVE.url}", flush=True)
    return _LIVE
