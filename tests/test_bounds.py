"""Bounds of the NDOB and DA-MPC (paper eq. 20-30, 38-45)."""
from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dampc_drake.core.bounds import (disturbance_bounds, ndob_bound, ndob_bound_unapproximated,
                                     ndob_matrices, prediction_bound, quadrotor_coriolis,
                                     riccati_residual, sigma_bar, tightening_radius)
from dampc_drake.core.model.lie import hat
from dampc_drake.core.estimation.ndob import NdobParams
from dampc_drake.core.model.params import QuadrotorParams
from dampc_drake.core.profiles import scenario3_disturbance
from dampc_drake.core.model.quadrotor import QuadrotorModel

P = QuadrotorParams()
M = P.mass_matrix
GAINS = [NdobParams(), NdobParams(kp=1.0), NdobParams(K=(3, 4, 5, 6, 7, 8), kp=7.0, gamma2=0.1)]


@pytest.mark.parametrize("nd", GAINS)
def test_P_positive_definite_and_eq24(nd):
    mats = ndob_matrices(nd, M)
    lam = np.linalg.eigvalsh(mats.P)
    assert np.all(lam > 0), f"P not PD for {nd}: {lam}"
    assert np.all(np.linalg.eigvalsh(mats.K_bar) > 0), "K_bar not PD"
    # eq. 24: d_hat = -R^-1 B^T P x_nr equals eq. 18
    rng = np.random.default_rng(0)
    x = rng.normal(size=12)
    d24 = -np.linalg.inv(mats.R) @ mats.B.T @ mats.P @ x
    d18 = -nd.K_gamma * (x[6:] + nd.kp * x[:6])
    assert_allclose(d24, d18, rtol=1e-10, err_msg=f"eq. 24 vs eq. 18 for {nd}")


@pytest.mark.parametrize("nd", GAINS)
def test_riccati_residual_zero_velocity(nd):
    r = riccati_residual(nd, M)
    assert_allclose(r, 0.0, atol=1e-9 * np.max(np.abs(ndob_matrices(nd, M).P)),
                    err_msg=f"eq. 25 residual at C_n = 0 for {nd}")


def test_riccati_residual_nonzero_angular_velocity():
    nd = NdobParams()
    w = np.array([1.5, -2.0, 0.7])
    v = np.array([0.3, 0.1, -0.4])
    C = quadrotor_coriolis(P, w)
    # C xi reproduces the velocity terms of eq. 46 (with m w x v): compare with the model
    xi = np.r_[v, w]
    x = np.zeros(13)
    x[3], x[7:10], x[10:] = 1.0, v, w
    P0 = P.with_(gravity=0.0)
    xd = QuadrotorModel(P0).continuous(x, np.zeros(4))
    assert_allclose(M @ xd[7:], -C @ xi, atol=1e-12, err_msg="C xi = (m w x v, w x J w)")
    assert_allclose(C + C.T, 0.0, atol=1e-12, err_msg="skew C")
    assert_allclose(riccati_residual(nd, M, C), 0.0, atol=1e-9, err_msg="eq. 25 with skew C, M_dot = 0")
    # the non-skew factorisation of the same terms, blockdiag(m[w]x, [w]x J), violates M_dot = C + C^T
    C_ns = C.copy()
    C_ns[3:, 3:] = hat(w) @ P.J
    assert_allclose(C_ns @ xi, C @ xi, atol=1e-12)
    assert np.max(np.abs(riccati_residual(nd, M, C_ns))) > 1e-3


def test_ndob_bound_formulas():
    nd = NdobParams()
    lam = np.min(np.linalg.eigvalsh(ndob_matrices(nd, M).K_bar))
    assert_allclose(ndob_bound(nd, M, 2.0), np.sqrt(3 * 0.02 / lam) * 2.0, rtol=1e-12)
    assert_allclose(ndob_bound(nd, M, 2.0, lam="K"), np.sqrt(3 * 0.02 / 10.0) * 2.0, rtol=1e-12)
    # kp = 1: lambda_min(K_bar) = lambda_min(K), so eq. 30 and eq. 44 as printed agree
    nd1 = NdobParams(kp=1.0)
    assert_allclose(ndob_bound(nd1, M, 1.0), ndob_bound(nd1, M, 1.0, lam="K"), rtol=1e-9)
    # eq. 34 (no approximation 28) is larger, and infinite when gamma is not small enough
    assert ndob_bound_unapproximated(nd, M, 1.0) > ndob_bound(nd, M, 1.0)
    assert ndob_bound_unapproximated(NdobParams(kp=20.0), M, 1.0) == np.inf
    # smaller gamma -> smaller bound
    b = [ndob_bound(NdobParams(gamma2=g), M, 1.0) for g in (0.08, 0.04, 0.02)]
    assert b[0] > b[1] > b[2], b


def test_scenario3_bounds_and_radius():
    prof = scenario3_disturbance().value
    d_bar, r_d_bar = disturbance_bounds(prof, np.arange(0.0, 10.0 + 1e-9, 1e-3), dt=0.005)
    amp = np.linalg.norm([0.5, 0.5, -0.5, 0.1, 0.1, 0.1])
    assert_allclose(d_bar, amp, rtol=1e-6, err_msg="d_bar = max ||d|| (at t = 3.5 s)")
    assert_allclose(r_d_bar, amp * np.pi / 7 * 0.005, rtol=1e-3, err_msg="r_d_bar ~ max slope * dt")
    nd = NdobParams()
    assert_allclose(sigma_bar(M), 1 / 0.0406, rtol=1e-12)
    pb = prediction_bound(nd, M, d_bar, r_d_bar, 0.005)
    assert_allclose(pb, ndob_bound(nd, M, d_bar) + r_d_bar * 0.005 / 0.0406, rtol=1e-12)
    assert_allclose(tightening_radius(nd, M, d_bar, r_d_bar, 0.005), pb, rtol=0)
    _, r_vec = disturbance_bounds(prof, np.arange(0.0, 10.0, 1e-3), mode="vector")
    assert r_vec >= r_d_bar - 1e-15


def test_position_part_of_se3_log_is_bounded_by_it():
    """||dp|| <= ||v|| for the translational part v of log(g0^-1 g1): the radius projection."""
    from dampc_drake.core.model.lie import config_error, quat_exp
    rng = np.random.default_rng(3)
    for _ in range(200):
        p0, p1 = rng.normal(size=3), rng.normal(size=3)
        q0, q1 = quat_exp(rng.normal(size=3)), quat_exp(rng.normal(size=3) * 2)
        e = config_error(p1, q1, p0, q0)
        assert np.linalg.norm(p1 - p0) <= np.linalg.norm(e[:3]) * (1 + 1e-9) + 1e-12


def test_bad_inputs():
    nd = NdobParams()
    with pytest.raises(ValueError, match="M_n must be 6x6"):
        ndob_matrices(nd, np.eye(3))
    with pytest.raises(ValueError, match="positive definite"):
        ndob_matrices(nd, -np.eye(6))
    with pytest.raises(ValueError, match="d_bar"):
        ndob_bound(nd, M, -1.0)
    with pytest.raises(ValueError, match="lam"):
        ndob_bound(nd, M, 1.0, lam="Q")
    with pytest.raises(ValueError, match="dt"):
        disturbance_bounds(lambda t: np.zeros(6), [0.0, 1.0], dt=0.0)
