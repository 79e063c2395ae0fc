import numpy as np
import pytest

from sport_train.pose import gram_schmidt, matrix_to_pose9, pose9_to_matrix


def test_same_vectors_as_the_rust_tests():
    # src/geometry/pose.rs::gram_schmidt_orthonormalises_skewed_vectors uses these vectors.
    r = gram_schmidt([2.0, 0.0, 0.0], [1.0, 3.0, 0.0])
    np.testing.assert_allclose(r, np.eye(3), atol=1e-9)
    r = gram_schmidt([1.0, 1.0, 0.0], [0.0, 0.0, 5.0])
    s = 1 / np.sqrt(2)
    np.testing.assert_allclose(r[:, 0], [s, s, 0], atol=1e-9)
    np.testing.assert_allclose(r[:, 1], [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(r[:, 2], [s, -s, 0], atol=1e-9)
    assert abs(np.linalg.det(r) - 1) < 1e-9


def test_rejects_parallel_zero_and_nan():
    with pytest.raises(ValueError):
        gram_schmidt([1, 0, 0], [3, 0, 0])
    with pytest.raises(ValueError):
        gram_schmidt([0, 0, 0], [0, 1, 0])
    with pytest.raises(ValueError):
        pose9_to_matrix([0, 0, np.nan, 1, 0, 0, 0, 1, 0])


def test_round_trip_batch():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(5, 9))
    m = pose9_to_matrix(v)
    back = pose9_to_matrix(matrix_to_pose9(m))
    np.testing.assert_allclose(back, m, atol=1e-9)
