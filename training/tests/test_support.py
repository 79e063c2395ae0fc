"""The above-support height rule: the fixture src/geometry/support.rs pins too."""
import numpy as np
import pytest

from sport_train.data import MOVABLE, REFERENCE, IRRELEVANT
from sport_train.support import resting_z


def fixture(xy, rotation=np.eye(3)):
    """A 6 cm box reference whose top was seen at 0.085 m (and side points at 0.03 m), a cube
    movable seen from 0.004 m to 0.05 m, placed at `xy` turned by `rotation`."""
    ref = []
    for i in range(6):
        for j in range(6):
            x, y = 0.1025 + 0.0105 * i, 0.2025 + 0.0105 * j
            ref += [[x, y, 0.085], [x, y - 0.0005, 0.03]]
    mov = [[-0.02, -0.02, 0.004], [0.02, -0.02, 0.004], [0.02, 0.02, 0.05], [-0.02, 0.02, 0.05], [0.0, 0.0, 0.05]]
    p = len(ref)
    clouds = np.zeros((1, 3, p, 3), np.float32)
    clouds[0, 0] = np.asarray(mov + [mov[-1]] * (p - len(mov)))  # padded by repeating, as shards are
    clouds[0, 1] = ref  # the reference's frame is the table's here: identity pose
    poses = np.zeros((1, 3, 9))
    poses[0, 0, :2] = xy
    poses[0, 0, 3:6], poses[0, 0, 6:9] = rotation[:, 0], rotation[:, 1]
    poses[0, 1, 3], poses[0, 1, 7] = 1.0, 1.0
    types = np.array([[MOVABLE, REFERENCE, 0]])
    return clouds, poses, types


def test_an_object_over_the_reference_rests_on_its_seen_top():
    assert resting_z(*fixture([0.13, 0.23]))[0] == pytest.approx(0.085, abs=1e-6)


def test_an_object_beside_everything_rests_on_the_table():
    assert resting_z(*fixture([-0.2, 0.0]))[0] == pytest.approx(0.0, abs=1e-6)


def test_a_turned_object_rests_on_its_lowest_turned_point():
    flip = np.diag([1.0, -1.0, -1.0])  # half a turn about x
    assert resting_z(*fixture([-0.2, 0.0], flip))[0] == pytest.approx(0.05, abs=1e-5)


def test_one_overlapping_corner_is_enough_to_stand_on():
    assert resting_z(*fixture([0.0830, 0.1830]))[0] == pytest.approx(0.085, abs=1e-6)


def test_instances_do_not_see_each_others_clouds():
    a = fixture([0.13, 0.23])
    b = fixture([0.13, 0.23])
    b[0][0, 1] = 0.0  # the second scene's reference was not seen
    b[2][0, 1] = IRRELEVANT
    z = resting_z(np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]]), np.concatenate([a[2], b[2]]))
    assert z[0] == pytest.approx(0.085, abs=1e-6) and z[1] == pytest.approx(0.0, abs=1e-6)


def test_a_bowl_holds_what_rests_on_it_at_its_rim():
    a = np.arange(8) * 2 * np.pi / 8
    rim = np.stack([0.0525 * np.cos(a), 0.0525 * np.sin(a), np.full(8, 0.06)], -1)
    inside = np.stack([0.0125 * np.cos(a), 0.0125 * np.sin(a), np.full(8, 0.01)], -1)
    clouds, poses, types = fixture([0.0126, 0.0001])
    bowl = np.concatenate([rim, inside])
    clouds[0, 1] = np.concatenate([bowl, np.repeat(bowl[-1:], clouds.shape[2] - len(bowl), 0)])
    assert resting_z(clouds, poses, types)[0] == pytest.approx(0.06, abs=1e-6)
