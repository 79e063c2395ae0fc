"""The canonical scene frame (frame.py): the numbers the Rust unit test
`relation::tests::canonical_frame_is_reference_centred_and_view_aligned` pins too."""
import numpy as np

from sport_train.data import IRRELEVANT, MOVABLE, REFERENCE
from sport_train.frame import to_canonical, transform_poses, view_forward, world_from_canonical


def looking_at(eye, target):
    """`Camera::looking_at`: optical frame columns right, down, forward; as a 9-vector."""
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.concatenate([eye, right, down])


def pose(x, y, z, yaw=0.0):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([x, y, z, c, s, 0.0, -s, c, 0.0])


CAMERA = looking_at([0.6, -0.8, 0.7], [0.0, 0.0, 0.0])


def test_frame_is_reference_centred_and_view_aligned():
    poses = np.stack([pose(0.2 + 0.8, 0.05 + 0.6, 0.1), pose(0.1, 0.2, 0.0), pose(0.3, -0.1, 0.0), pose(-0.3, 0.3, 0.0)])
    types = np.array([MOVABLE, REFERENCE, REFERENCE, IRRELEVANT])
    assert np.allclose(view_forward(CAMERA[None])[0], [-0.6, 0.8])
    p, c = to_canonical(poses[None], types[None], CAMERA[None])
    # The viewer's right of the references' midpoint is +x; z is kept.
    assert np.allclose(p[0, 0, :3], [1.0, 0.0, 0.1], atol=1e-6)
    # World x turns with the yaw: (right . x, forward . x, 0).
    assert np.allclose(p[0, 0, 3:6], [0.8, -0.6, 0.0], atol=1e-6)
    # The camera looks along +y in the canonical frame.
    r = c[0, 3:9].reshape(2, 3)
    assert np.allclose(np.cross(r[0], r[1])[:2] / np.linalg.norm(np.cross(r[0], r[1])[:2]), [0.0, 1.0], atol=1e-6)


def test_one_reference_is_the_origin_and_the_transform_inverts():
    rng = np.random.default_rng(3)
    n, o = 5, 4
    poses = np.stack([[pose(*rng.uniform(-0.3, 0.3, 2), 0.02, rng.uniform(-3, 3)) for _ in range(o)] for _ in range(n)])
    types = np.tile([MOVABLE, REFERENCE, IRRELEVANT, 0], (n, 1))
    poses[:, 3] = 0.0  # an empty slot
    cams = np.stack([looking_at([*rng.uniform(-1, 1, 2), 0.8], [0, 0, 0]) for _ in range(n)])
    rot, origin = world_from_canonical(poses, types, cams)
    canon = transform_poses(poses, rot, origin)
    assert np.allclose(canon[:, 1, :2], 0.0, atol=1e-9)  # the reference at the origin
    assert np.allclose(canon[:, 3], 0.0)  # empty slots stay empty
    assert np.allclose(transform_poses(canon, rot, origin, inverse=True), poses, atol=1e-9)
    # Rotating the whole scene (camera too) about z changes nothing in the canonical frame.
    yaw = 0.7
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1.0]])
    turned = transform_poses(poses, np.tile(rz, (n, 1, 1)), np.zeros((n, 3)), inverse=True)
    turned_cams = transform_poses(cams[:, None], np.tile(rz, (n, 1, 1)), np.zeros((n, 3)), inverse=True)[:, 0]
    a, _ = to_canonical(poses, types, cams)
    b, _ = to_canonical(turned, types, turned_cams)
    assert np.allclose(a, b, atol=1e-5)
