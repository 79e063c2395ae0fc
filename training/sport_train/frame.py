"""The canonical scene frame: the Python twin of `relation::canonical_frame` (src/relation.rs).

Every relation is defined relative to the reference(s) and the viewer, so the model sees poses
in a frame centred on the references (their mean on the table: the reference itself, or the
midpoint for "between"; z stays the table's, so resting heights keep their meaning) and turned
about z so that the viewer's right is +x and the viewer's forward ("behind") is +y. "left of" is
then one direction in every scene. Clouds are in each object's own frame and do not change.

`world_from_canonical` is a yaw about z at the origin above; the Rust sampler computes the same
transform from the same inputs (tests/model.rs compares the trajectories, tests/test_frame.py
pins the numbers shared with the Rust unit test).
"""
import numpy as np

from .data import REFERENCE
from .model import FRAMES  # noqa: F401 (the options, defined once with the model config)
from .pose import gram_schmidt


def view_forward(camera_pose):
    """camera_pose (..., 9) `world_from_camera` -> the viewer's forward on the table (..., 2),
    unit. The optical axis (+z) projected on the table; looking straight down, image up (-y)."""
    r = gram_schmidt(camera_pose[..., 3:6], camera_pose[..., 6:9])
    f = r[..., :2, 2]
    up = -r[..., :2, 1]
    n = np.linalg.norm(f, axis=-1, keepdims=True)
    f = np.where(n < 1e-6, up, f)
    return f / np.linalg.norm(f, axis=-1, keepdims=True)


def world_from_canonical(poses, types, camera_pose):
    """poses (N, O, 9) world, types (N, O), camera_pose (N, 9) -> (rotation (N, 3, 3),
    origin (N, 3)) of `world_from_canonical`. Origin: the mean reference position on the table
    (z = 0); scenes without a reference keep the world origin."""
    refs = (types == REFERENCE).astype(np.float64)
    count = refs.sum(-1, keepdims=True)
    mean_xy = (poses[..., :2].astype(np.float64) * refs[..., None]).sum(1) / np.maximum(count, 1.0)
    origin = np.zeros(poses.shape[:1] + (3,))
    origin[:, :2] = np.where(count > 0, mean_xy, 0.0)
    f = view_forward(camera_pose.astype(np.float64))
    # Columns: canonical +x = viewer's right (f.y, -f.x), +y = forward, +z = up.
    rot = np.zeros(poses.shape[:1] + (3, 3))
    rot[:, 0, 0], rot[:, 1, 0] = f[:, 1], -f[:, 0]
    rot[:, 0, 1], rot[:, 1, 1] = f[:, 0], f[:, 1]
    rot[:, 2, 2] = 1.0
    return rot, origin


def transform_poses(poses, rot, origin, inverse=False):
    """Poses (N, O, 9) from world to canonical (`canonical_from_world * world_from_object`), or
    back with `inverse`. Empty slots (all zeros) stay zero."""
    poses = np.asarray(poses, dtype=np.float64)
    real = np.abs(poses).sum(-1) > 0
    out = np.empty_like(poses)
    if inverse:
        out[..., :3] = np.einsum("nij,noj->noi", rot, poses[..., :3]) + origin[:, None]
        out[..., 3:6] = np.einsum("nij,noj->noi", rot, poses[..., 3:6])
        out[..., 6:9] = np.einsum("nij,noj->noi", rot, poses[..., 6:9])
    else:
        out[..., :3] = np.einsum("nji,noj->noi", rot, poses[..., :3] - origin[:, None])
        out[..., 3:6] = np.einsum("nji,noj->noi", rot, poses[..., 3:6])
        out[..., 6:9] = np.einsum("nji,noj->noi", rot, poses[..., 6:9])
    return np.where(real[..., None], out, 0.0)


def to_canonical(poses, types, camera_pose):
    """World poses (N, O, 9) and camera (N, 9) -> the same in the canonical frame (float32)."""
    rot, origin = world_from_canonical(poses, types, camera_pose)
    p = transform_poses(poses, rot, origin)
    c = transform_poses(np.asarray(camera_pose, dtype=np.float64)[:, None], rot, origin)[:, 0]
    return p.astype(np.float32), c.astype(np.float32)
