"""dampc run on generic robots: one --fast end-to-end run (the others behind -m slow), and bad
robot input (missing URDF, unknown joint, wrong actuation matrix, nonexistent disturbance
channel, a floating base with a joint, L1-NMPC on a robot) as one stderr line naming it, exit 2,
nothing written."""
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from dampc_drake.cli import main
from dampc_drake.robots.scenarios import ROBOT_SCENARIOS

FLOATING_ARM = str(Path(__file__).with_name("data") / "robots" / "floating_arm.urdf")


def _file(tmp_path, **robot):
    doc = ROBOT_SCENARIOS["cart_pole_constant"].to_dict()
    doc["robot"] = {"name": "cart_pole", **robot}
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


@pytest.mark.parametrize("robot,word", [
    ({"name": "custom", "model": "/nonexistent/robot.urdf"}, "robot.model: file '/nonexistent/robot.urdf' does not exist"),
    ({"actuated_joints": ["NoSuchJoint"]}, "unknown joint 'NoSuchJoint'"),
    ({"actuation_matrix": [[1.0], [0.0], [0.0]]}, "robot.actuation_matrix: must be 2 rows"),
    ({"disturbance": [{"kind": "dof", "joint": "Nope"}]}, "robot.disturbance[0].joint: unknown joint 'Nope'"),
    ({"disturbance": [{"kind": "force", "body": "Nope", "axis": [1, 0, 0]}]}, "robot.disturbance[0].body: unknown body 'Nope'"),
    ({"u_min": [-1.0, -1.0]}, "robot.u_min: must have 1 numbers"),
    ({"name": "custom", "model": FLOATING_ARM},
     "robot.model: robot 'custom' (floating_arm.urdf) has a floating base (body 'base', 6 DoF) with 1 joint(s): "
     "not supported"),
])
def test_bad_robot_input_exit_2(tmp_path, capsys, robot, word):
    out = tmp_path / "out"
    rc = main(["run", str(_file(tmp_path, **robot)), "--out", str(out), "--quiet", "--fast"])
    err = capsys.readouterr().err.strip()
    assert rc == 2, (rc, err)
    assert len(err.splitlines()) == 1 and word in err, err
    assert not (out / "cart_pole_constant").exists()


def test_l1_nmpc_rejected_for_robots(tmp_path, capsys):
    rc = main(["run", "cart_pole_constant", "--controllers", "l1-nmpc", "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "L1-NMPC is quadrotor-specific" in err, err


def _e2e(name, tmp_path):
    rc = main(["run", name, "--fast", "--out", str(tmp_path), "--quiet", "--jobs", "1"])
    assert rc == 0
    d = tmp_path / name
    for f in ("metrics.json", "summary.md", "state_input.png", "estimate.png", "vanilla-mpc.npz", "da-mpc.npz"):
        assert (d / f).is_file(), f
    m = json.loads((d / "metrics.json").read_text())["controllers"]
    assert set(m) == {"vanilla-mpc", "da-mpc"} and m["da-mpc"]["solver_failed"] == 0
    with np.load(d / "da-mpc.npz") as z:
        assert np.all(np.isfinite(z["d_hat"])) and z["d_hat"].shape == z["tau_d"].shape
        err = z["x"][:, :2] - np.asarray(z["x_ref"]).reshape(-1, z["x"].shape[1])[:, :2]
    if name.startswith("acrobot"):
        # the 1.2 s of --fast end inside the acrobot's transient after the disturbance starts
        # (measured: shoulder up to 0.54 rad, elbow 1.3 rad; the full runs in docs/results/robots
        # settle to 0.08 / 0.16 rad): the check is that it has not fallen past horizontal
        assert np.abs(err[:, 0]).max() < np.pi / 2, np.abs(err).max(0)
    else:
        # the cart-pole stays balanced near the upright during the short run
        assert all(abs(e) < 0.3 for e in m["da-mpc"]["final_error"][:2]), m["da-mpc"]["final_error"]


def test_e2e_fast_cart_pole_constant(tmp_path):
    _e2e("cart_pole_constant", tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cart_pole_sine", "acrobot_constant", "acrobot_sine"])
def test_e2e_fast_other_robot_scenarios(name, tmp_path):
    _e2e(name, tmp_path)
