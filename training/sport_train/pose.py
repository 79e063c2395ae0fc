"""The 9-D pose vector (translation + first two rotation columns) and Gram-Schmidt: the Python
twin of `src/geometry/pose.rs`, tested against the same vectors (tests/test_pose.py)."""
import numpy as np


def gram_schmidt(a, b, eps=1e-6):
    """Rotation matrices (..., 3, 3) whose columns are a normalised, b made orthogonal to it and
    normalised, and their cross product. Raises ValueError on (near) parallel or zero inputs."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("pose vector holds a non-finite value")
    a_len = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(a_len < eps):
        raise ValueError("the first rotation vector is zero")
    c0 = a / a_len
    b_perp = b - c0 * np.sum(c0 * b, axis=-1, keepdims=True)
    b_len = np.linalg.norm(b_perp, axis=-1, keepdims=True)
    if np.any(b_len < eps * np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), eps)) or np.any(b_len < 1e-9):
        raise ValueError("the two rotation vectors are (nearly) parallel")
    c1 = b_perp / b_len
    return np.stack([c0, c1, np.cross(c0, c1)], axis=-1)


def pose9_to_matrix(v):
    """(..., 9) -> (..., 4, 4) homogeneous `world_from_object` matrices."""
    v = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise ValueError("pose vector holds a non-finite value")
    r = gram_schmidt(v[..., 3:6], v[..., 6:9])
    m = np.zeros(v.shape[:-1] + (4, 4))
    m[..., :3, :3] = r
    m[..., :3, 3] = v[..., :3]
    m[..., 3, 3] = 1.0
    return m


def matrix_to_pose9(m):
    """(..., 4, 4) -> (..., 9): translation, then the first two rotation columns."""
    m = np.asarray(m, dtype=np.float64)
    return np.concatenate([m[..., :3, 3], m[..., :3, 0], m[..., :3, 1]], axis=-1)
