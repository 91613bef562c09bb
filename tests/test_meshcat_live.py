"""The live Meshcat view (``dampc_drake/systems/meshcat_live.py``): a MeshcatVisualizer inside the
closed-loop Diagram that reads the plant's state only, records the run and publishes it. No
browser: the recording is read back from Meshcat's self-contained page."""
import base64
import re

import msgpack
import numpy as np
import pytest
from pydrake.geometry import Meshcat

from dampc_drake.builtin_scenarios import SCENARIO3
from dampc_drake.closed_loop import build_diagram, simulate
from dampc_drake.cli import build_parser

SC = SCENARIO3.fast().with_duration(0.3)


def _commands(html):
    for b64 in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html):
        try:
            c = msgpack.unpackb(base64.b64decode(b64), raw=False, strict_map_key=False)
        except Exception:  # an asset, not a command
            continue
        if isinstance(c, dict):
            yield c


@pytest.fixture(scope="module")
def runs():
    meshcat = Meshcat()
    plain = simulate(SC, "da-mpc")
    live = simulate(SC, "da-mpc", meshcat=meshcat)
    return plain, live, meshcat.StaticHtml()


def test_live_view_changes_nothing_in_the_loop(runs):
    plain, live, _ = runs
    for k in ("x_real", "u", "d_hat_world", "x_pred", "solver_iterations"):
        np.testing.assert_array_equal(plain[k], live[k], err_msg=f"{k} differs with the live view")


def test_recording_follows_the_plant_state(runs):
    _, log, html = runs
    cmds = list(_commands(html))
    drawn = {c["path"] for c in cmds if c.get("type") == "set_object"}
    assert {f"/drake/live/obstacle/{j}" for j in range(len(SC.obstacles))} <= drawn, drawn
    assert any(p.endswith("/body") for p in drawn) and sum(p.rsplit("/", 1)[-1].startswith("rotor") for p in drawn) == 4, drawn
    anims = [a for c in cmds if c.get("type") == "set_animation" for a in c["animations"]]
    track = next(a for a in anims if a["path"] == "/drake/live/quadrotor")
    clip = track["clip"]
    keys = next(t for t in clip["tracks"] if t["name"] == ".position")["keys"]
    assert len(keys) >= 0.3 * clip["fps"] - 1, f"{len(keys)} frames for 0.3 s at {clip['fps']} fps"
    t = log["t"]
    for k in keys:
        i = int(np.searchsorted(t, k["time"] / clip["fps"] - 1e-12))
        np.testing.assert_allclose(k["value"], log["x_real"][i, :3], rtol=0, atol=1e-9,
                                   err_msg=f"frame {k['time']}")


def test_without_meshcat_no_view_is_built():
    loop = build_diagram(SC, "vanilla-mpc")
    assert loop.visualizer is None and not loop.diagram.HasSubsystemNamed("scene_graph")


def test_cli_flag_is_off_by_default():
    p = build_parser()
    assert p.parse_args(["run", "scenario1"]).meshcat is False
    assert p.parse_args(["run", "scenario1", "--meshcat"]).meshcat is True


def test_runner_writes_the_live_page(tmp_path):
    from dampc_drake.runner import run_scenario

    res = run_scenario(SC, ["da-mpc"], tmp_path, progress=False, replay=False, meshcat=True)
    page = res.out_dir / "meshcat_da-mpc.html"
    assert page in res.files and page.is_file()
    assert any(c.get("type") == "set_animation" for c in _commands(page.read_text()))
