"""The Meshcat replay is a self-contained HTML file carrying the animation and the scene."""
import numpy as np

from dampc_drake.builtin_scenarios import SCENARIO3
from dampc_drake.replay import write_replay


def _log(duration):
    t = np.arange(0.0, duration, 0.01)
    x = np.zeros((t.size, 13))
    x[:, 0] = t
    x[:, 2] = 2.0
    x[:, 3] = 1.0
    return {"t": t, "x_real": x, "p_ref": x[:, :3].copy()}


def test_replay_html_has_animation_and_scene(tmp_path):
    html = write_replay(SCENARIO3, _log(1.0), tmp_path / "r.html").read_text()
    assert "<html" in html[:300], "not an HTML document"
    assert "set_animation" in html, "the animation is missing"
    assert len(html) > 100_000, "the viewer code should be embedded (self-contained)"
    # the scene and the animation are in the file: more obstacles / frames -> a bigger file
    bare = write_replay(SCENARIO3.replace(obstacles=()), _log(1.0), tmp_path / "bare.html").read_text()
    longer = write_replay(SCENARIO3, _log(3.0), tmp_path / "long.html").read_text()
    assert len(bare) < len(html) < len(longer)


# ---------------------------------------------------------------- camera framing
import base64  # noqa: E402
import re  # noqa: E402

import msgpack  # noqa: E402
import pytest  # noqa: E402

from dampc_drake.builtin_scenarios import BUILTIN  # noqa: E402
from dampc_drake.replay import MESHCAT_FOV_DEG, camera_framing, scene_bounds  # noqa: E402


def _corners(lo, hi):
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _half_angles(camera, target, pts):
    axis = (target - camera) / np.linalg.norm(target - camera)
    v = pts - camera
    return np.degrees(np.arccos(np.clip(v @ axis / np.linalg.norm(v, axis=1), -1.0, 1.0)))


@pytest.mark.parametrize("seed", range(5))
def test_camera_sees_the_whole_box_and_is_not_far_off(seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-5, 5, 3)
    hi = lo + rng.uniform(0.1, 8.0, 3)
    cam, tgt = camera_framing(lo, hi)
    np.testing.assert_allclose(tgt, 0.5 * (lo + hi), rtol=0, atol=1e-12)
    ang = _half_angles(cam, tgt, _corners(lo, hi))
    assert ang.max() < MESHCAT_FOV_DEG / 2, f"a corner is outside the view: {ang.max():.1f} deg"
    # the box's bounding sphere spans at least 80 % of the half field of view (not a distant dot)
    r = 0.5 * np.linalg.norm(hi - lo)
    seen = np.degrees(np.arcsin(r / np.linalg.norm(cam - tgt)))
    assert seen >= 0.8 * MESHCAT_FOV_DEG / 2, f"the scene fills only {seen:.1f} of {MESHCAT_FOV_DEG / 2} deg"
    assert cam[2] > tgt[2] and cam[1] < tgt[1], "the camera looks from the front (-y), from above"


def test_camera_framing_rejects_bad_bounds():
    with pytest.raises(ValueError, match="bounds"):
        camera_framing([0, 0, 1], [1, 1, 0])
    with pytest.raises(ValueError, match="bounds"):
        camera_framing([0, 0, np.nan], [1, 1, 1])


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_scene_bounds_hold_the_paths_and_obstacles(name):
    sc = BUILTIN[name]
    log = _log(4.0)
    lo, hi = scene_bounds(sc, log, pad=0.0)
    p = log["x_real"][:, :3]
    assert np.all(p >= lo - 1e-12) and np.all(p <= hi + 1e-12)
    for o in sc.obstacles:
        c = np.asarray(o.center, float)
        k = 3 if o.kind == "sphere" else 2  # pillars: footprint only
        assert np.all(c[:k] - o.radius >= lo[:k] - 1e-12) and np.all(c[:k] + o.radius <= hi[:k] + 1e-12), o


def test_pillars_frame_by_footprint_not_by_drawn_height():
    from dampc_drake.scenario import Obstacle

    sc = SCENARIO3.replace(obstacles=(Obstacle("cylinder", (2.0, 3.0, 0.0), 0.5),))
    log = _log(4.0)
    lo, hi = scene_bounds(sc, log, pad=0.0)
    np.testing.assert_allclose([lo[2], hi[2]], [2.0, 2.0], atol=1e-12)  # the flight's height only
    np.testing.assert_allclose([lo[1], hi[1]], [0.0, 3.5], atol=1e-12)  # path at y = 0, pillar to y = 3.5


def _commands(html):
    for b64 in re.findall(r'data:application/octet-binary;base64,([A-Za-z0-9+/=]+)', html):
        try:
            yield msgpack.unpackb(base64.b64decode(b64), raw=False, strict_map_key=False)
        except Exception:  # not a command (an asset)
            continue


def test_replay_opens_on_the_framed_camera(tmp_path):
    """The HTML carries the camera pose of ``camera_framing`` (in three.js's y-up frame: x, z, -y)."""
    log = _log(2.0)
    html = write_replay(SCENARIO3, log, tmp_path / "r.html").read_text()
    cam, tgt = camera_framing(*scene_bounds(SCENARIO3, log))
    cmds = [c for c in _commands(html) if isinstance(c, dict)]
    pos = [c["value"] for c in cmds if c.get("type") == "set_property" and c.get("property") == "position"
           and "Cameras/default/rotated" in c.get("path", "")]
    targets = [c["value"] for c in cmds if c.get("type") == "set_target"]
    assert pos and targets, "no camera command in the replay"
    three = lambda p: [p[0], p[2], -p[1]]  # noqa: E731
    np.testing.assert_allclose(pos[-1], three(cam), atol=1e-9)
    np.testing.assert_allclose(targets[-1], three(tgt), atol=1e-9)
