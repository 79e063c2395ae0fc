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


def ring(radius, z, n):
    a = np.arange(n) * 2 * np.pi / n
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)], -1)


def with_reference(xy, points):
    """The fixture with the reference's cloud replaced by `points` (padded by repeating)."""
    clouds, poses, types = fixture(xy)
    clouds[0, 1] = np.concatenate([points, np.repeat(points[-1:], clouds.shape[2] - len(points), 0)])
    return clouds, poses, types


def test_a_bowl_holds_what_rests_on_it_at_its_rim():
    bowl = np.concatenate([ring(0.0525, 0.06, 8), ring(0.0125, 0.01, 8)])
    assert resting_z(*with_reference([0.0126, 0.0001], bowl))[0] == pytest.approx(0.06, abs=1e-6)


def basket_fixture():
    """A 16 cm basket whose rim (at 0.1 m) and walls were seen but not its floor, and the
    fixture's cube movable standing in its middle."""
    return with_reference([0.0, 0.0], np.concatenate([ring(0.08, 0.1, 24), ring(0.079, 0.05, 24)]))


def test_an_unseen_basket_floor_is_the_table_to_the_cells_rule_and_the_rim_to_the_columns():
    clouds, poses, types = basket_fixture()
    assert resting_z(clouds, poses, types)[0] == pytest.approx(0.0, abs=1e-6)
    assert resting_z(clouds, poses, types, columns=True)[0] == pytest.approx(0.1, abs=1e-6)
    # Beside the basket, columns change nothing.
    poses[0, 0, :2] = [0.3, 0.0]
    assert resting_z(clouds, poses, types, columns=True)[0] == pytest.approx(0.0, abs=1e-6)


def test_columns_agree_with_cells_on_the_box_fixture():
    for xy in ([0.13, 0.23], [-0.2, 0.0], [0.0830, 0.1830]):
        assert resting_z(*fixture(xy), columns=True)[0] == pytest.approx(resting_z(*fixture(xy))[0], abs=1e-6)


def test_hull_2d_is_counter_clockwise_without_collinear_or_inner_points():
    from sport_train.support import hull_2d, inside_hull
    square = [[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0], [0.5, 0.5], [0, 0]]
    h = hull_2d(square)
    assert len(h) == 4 and {tuple(p) for p in h.tolist()} == {(0, 0), (1, 0), (1, 1), (0, 1)}
    area = 0.5 * sum(h[i - 1][0] * h[i][1] - h[i][0] * h[i - 1][1] for i in range(len(h)))
    assert area == pytest.approx(1.0)
    assert inside_hull(h, [[0.5, 0.5], [1.0, 0.5], [1.5, 0.5]]).tolist() == [True, True, False]
    assert len(hull_2d([[0, 0], [1, 1], [2, 2]])) < 3
