"""``core.estimation.ndob.body_to_world_rows`` (used by ``closed_loop.collect_logs`` for the logged
``d_hat_world``) against the per-sample ``body_to_world_unchecked`` (the NDOB system's world port):
the same arithmetic, written out without BLAS, so equal bit for bit on every host."""
import numpy as np
import pytest

from dampc_drake.core.estimation.ndob import body_to_world_rows, body_to_world_unchecked


def _per_row(D, Q):
    return np.array([body_to_world_unchecked(D[i], Q[i]) for i in range(D.shape[0])]).reshape(-1, 6)


def test_rows_equal_the_per_sample_conversion():
    rng = np.random.default_rng(7)
    n = 3000
    Q = rng.normal(size=(n, 4)) * rng.uniform(0.2, 3.0, size=(n, 1))  # not unit: the norm is part of it
    D = rng.normal(size=(n, 6)) * 10.0 ** rng.uniform(-4, 3, size=(n, 1))
    got = body_to_world_rows(D, Q)
    want = _per_row(D, Q)
    assert got.tobytes() == want.tobytes()
    # and it is the rotation: numpy's R(q / |q|) @ f (BLAS, whose rounding depends on the host) to round-off
    from dampc_drake.core.model.lie import quat_to_rot
    ref = np.array([np.r_[quat_to_rot(q / np.linalg.norm(q)) @ d[:3], quat_to_rot(q / np.linalg.norm(q)) @ d[3:]]
                    for d, q in zip(D, Q)])
    assert (np.abs(got - ref) <= 1e-14 * np.abs(D).max(axis=1, keepdims=True)).all()
    # a rotation keeps the force and torque norms
    np.testing.assert_allclose(np.linalg.norm(got[:, :3], axis=1), np.linalg.norm(D[:, :3], axis=1), rtol=1e-12)


def test_rows_of_a_logged_layout_and_non_finite_rows():
    # the collect_logs call: column slices of the NDOB's logged [x_n, d_hat] rows (not contiguous)
    rng = np.random.default_rng(3)
    s = rng.normal(size=(50, 19))
    s[10, 3:7] = 0.0          # zero quaternion: non-finite row, as the per-sample conversion
    s[20, 14] = np.nan        # non-finite estimate
    got = body_to_world_rows(s[:, 13:19], s[:, 3:7])
    with np.errstate(all="ignore"):
        want = _per_row(np.ascontiguousarray(s[:, 13:19]), np.ascontiguousarray(s[:, 3:7]))
    assert np.array_equal(np.isfinite(got), np.isfinite(want))
    assert not np.isfinite(got[10]).any() and not np.isfinite(got[20]).all()
    ok = np.isfinite(want).all(axis=1)
    assert got[ok].tobytes() == want[ok].tobytes()


def test_rows_reject_wrong_shapes():
    with pytest.raises(ValueError, match="d_B"):
        body_to_world_rows(np.zeros((3, 5)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="q"):
        body_to_world_rows(np.zeros((3, 6)), np.zeros((2, 4)))
