"""OCP description: parameter validation, reference broadcasting, obstacle distances and packing."""
import numpy as np
import pytest

from dampc_drake.core.solver.ocp import ObstacleConstraint, QuadrotorCostWeights, QuadrotorOcp, obstacle_array
from dampc_drake.core.model.params import QuadrotorParams, hover_state


def test_obstacle_validation():
    with pytest.raises(ValueError, match="obstacle kind must be one of"):
        ObstacleConstraint("box", (0, 0, 0), 1.0)
    with pytest.raises(ValueError, match="obstacle center must be 3 finite numbers"):
        ObstacleConstraint("sphere", (0, 0), 1.0)
    with pytest.raises(ValueError, match="obstacle center must be 3 finite numbers"):
        ObstacleConstraint("sphere", (0, np.nan, 0), 1.0)
    with pytest.raises(ValueError, match="obstacle radius must be > 0"):
        ObstacleConstraint("sphere", (0, 0, 0), 0.0)
    with pytest.raises(ValueError, match="obstacle margin must be >= 0"):
        ObstacleConstraint("sphere", (0, 0, 0), 1.0, margin=-0.1)


def test_signed_distance_and_margin():
    s = ObstacleConstraint("sphere", (1.0, 2.0, 3.0), 0.5)
    c = ObstacleConstraint("cylinder", (1.0, 2.0, 3.0), 0.5)
    p = np.array([[1.0, 2.0, 3.0], [4.0, 6.0, 3.0], [1.0, 2.0, 10.0]])
    np.testing.assert_allclose(s.signed_distance(p), [-0.5, 4.5, 6.5], rtol=0, atol=1e-15, err_msg="sphere")
    np.testing.assert_allclose(c.signed_distance(p), [-0.5, 4.5, -0.5], rtol=0, atol=1e-15,
                               err_msg="vertical cylinder ignores z")
    m = s.with_margin(0.2)
    assert m.margin == 0.2 and m.radius == 0.5 and s.margin == 0.0, "with_margin returns a copy"
    np.testing.assert_allclose(obstacle_array([m, c]),
                               [[1, 2, 3, 0.7, 0, 0], [1, 2, 3, 0.5, 1, 0]], rtol=0, atol=1e-15,
                               err_msg="packed obstacles: centre, radius + margin, is_cylinder")


def test_weights_validation_and_packing():
    with pytest.raises(ValueError, match="cost weight Wu must be 4 finite numbers >= 0"):
        QuadrotorCostWeights(Wu=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="cost weight Wp must be 3 finite numbers >= 0"):
        QuadrotorCostWeights(Wp=(1.0, -1.0, 1.0))
    W = QuadrotorCostWeights().packed()
    assert W.shape == (7, 4)
    np.testing.assert_array_equal(W[:, :3], [[10] * 3, [1] * 3, [0.1] * 3, [0] * 3, [0.01] * 3, [100] * 3, [10] * 3],
                                  err_msg="benchmark weights")
    np.testing.assert_array_equal(W[:, 3], [0, 0, 0, 0, 0.01, 0, 0], err_msg="padding")


def test_quadrotor_ocp_broadcasting_and_validation():
    x0 = hover_state((1.0, 0.0, 1.0))
    x0[3:7] *= 1.5  # near unit (0.5 < |q| < 2): normalised
    ocp = QuadrotorOcp(x0=x0, p_ref=(0.0, 0.0, 0.5), N=7)
    assert ocp.p_ref.shape == (8, 3) and ocp.v_ref.shape == (8, 3) and ocp.u_ref.shape == (7, 4)
    np.testing.assert_allclose(ocp.x0[3:7], [1, 0, 0, 0], rtol=0, atol=1e-15, err_msg="x0 quaternion normalised")
    np.testing.assert_allclose(ocp.u_ref, QuadrotorParams().hover_thrust, rtol=1e-15, err_msg="u_ref = hover")
    assert ocp.nc == 8 and ocp.n_box == 8
    with pytest.raises(ValueError, match="N must be a positive integer"):
        QuadrotorOcp(x0=x0, p_ref=(0, 0, 0), N=0)
    bad = x0.copy()
    bad[3:7] = 0.0  # not a rotation at all: an error, not a NaN solve
    with pytest.raises(ValueError, match="quaternion must be"):
        QuadrotorOcp(x0=bad, p_ref=(0, 0, 0))
    with pytest.raises(ValueError, match="dt must be > 0"):
        QuadrotorOcp(x0=x0, p_ref=(0, 0, 0), dt=-0.05)
    with pytest.raises(ValueError, match="d_W must be 6 finite numbers"):
        QuadrotorOcp(x0=x0, p_ref=(0, 0, 0), d_W=np.zeros(3))
    with pytest.raises(ValueError, match="obstacles must be ObstacleConstraint"):
        QuadrotorOcp(x0=x0, p_ref=(0, 0, 0), obstacles=((0.5, 0.0, 0.75, 0.2),))


def test_constraint_values_layout():
    sph = ObstacleConstraint("sphere", (0.0, 0.0, 0.0), 0.3, margin=0.1)
    ocp = QuadrotorOcp(x0=hover_state((1.0, 0.0, 0.0)), p_ref=(0, 0, 0), N=2, obstacles=(sph,))
    U = np.array([[0.0, 5.0, 20.0, 21.0], [1.0, 2.0, 3.0, -1.0]])
    X = np.zeros((3, 13))
    X[:, 3] = 1.0
    X[1, :3] = (0.2, 0.0, 0.0)
    X[2, :3] = (1.0, 0.0, 0.0)
    c = ocp.constraint_values(X, U)
    np.testing.assert_allclose(c[:, :4], U - 20.0, rtol=0, atol=0, err_msg="upper box rows")
    np.testing.assert_allclose(c[:, 4:8], 0.0 - U, rtol=0, atol=0, err_msg="lower box rows")
    np.testing.assert_allclose(c[:, 8], [0.4 - 0.2, 0.4 - 1.0], rtol=0, atol=1e-15,
                               err_msg="obstacle rows on x_{k+1}: r + margin - distance")
    assert ocp.max_violation(X, U) == pytest.approx(1.0), "max violation: u = 21 > 20 by 1"
