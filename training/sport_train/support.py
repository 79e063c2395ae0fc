"""The "above support" height target: the Python twin of `src/geometry/support.rs`.

A model trained with `--height above-support` predicts the movable object's z as its height
above where it would rest on the seen clouds under it, so "on top of" needs no learned stacking
height. The rule (the module docs of support.rs state it; tests/test_support.py and the Rust unit
tests pin the same fixture): every other object stands as a prism at its seen top (its highest
point above the table) over the `CELL_M` cells its points fall in (a bowl is a support at its
rim, not at its seen inside); the movable cloud and its shadow on its base
(z = 0 of its frame), rotated as the pose says and moved to its xy, covers some cells; the object
rests at max(height of the covered cells, 0) - (lowest rotated point).

`columns=True` (metadata `sport.height = above-columns`) adds each other object's whole
footprint, the convex hull of its points' xy, at its seen top (a basket's unseen floor holds
what rests on it at its rim, not at the table).

Computed in float32, in the model's frame (canonical or world), from the same points the graphs
see (the first `points` of each cloud), as the Rust sampler does when it decodes a sample.
"""
import numpy as np

from .data import MOVABLE, TABLE
from .pose import gram_schmidt

CELL_M = 0.005  # see SUPPORT_CELL_M in support.rs for why
HEIGHTS = ("absolute", "above-support", "above-columns")  # ModelConfig.height; metadata sport.height
_OFFSET = 1 << 20  # cell indices are shifted to be non-negative before packing into one key


def _keys(instance, xy):
    cell = np.floor(xy.astype(np.float32) / np.float32(CELL_M)).astype(np.int64) + _OFFSET
    return (instance.astype(np.int64) << 42) | (cell[..., 0] << 21) | cell[..., 1]


def hull_2d(xy):
    """The convex hull of points (K, 2), counter-clockwise, without collinear points (Andrew's
    monotone chain, as `convex_hull_2d` in support.rs): (H, 2), H < 3 when it spans no area."""
    pts = sorted(set(map(tuple, np.asarray(xy, np.float32).tolist())))
    if len(pts) < 3:
        return np.asarray(pts, np.float32).reshape(-1, 2)

    def half(points):
        out = []
        for p in points:
            while len(out) >= 2 and _cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.asarray(half(pts) + half(pts[::-1]), np.float32).reshape(-1, 2)


def _cross(o, a, b):
    return (np.float32(a[0]) - np.float32(o[0])) * (np.float32(b[1]) - np.float32(o[1])) - \
        (np.float32(a[1]) - np.float32(o[1])) * (np.float32(b[0]) - np.float32(o[0]))


def inside_hull(hull, xy):
    """Whether each point of xy (M, 2) lies in the counter-clockwise hull (H, 2), edges
    included (float32, as `SupportMap::column_top` computes it)."""
    xy = np.asarray(xy, np.float32)
    if len(hull) < 3:
        return np.zeros(len(xy), bool)
    a, b = hull, np.roll(hull, -1, 0)
    cross = (b[None, :, 0] - a[None, :, 0]) * (xy[:, None, 1] - a[None, :, 1]) - \
        (b[None, :, 1] - a[None, :, 1]) * (xy[:, None, 0] - a[None, :, 0])
    return np.all(cross >= 0, 1)


def resting_z(clouds, poses, types, columns=False):
    """clouds (N, O, P, 3) in object frames, poses (N, O, 9) frame_from_object (the movable
    slot: the pose to rest, of which only xy and rotation count), types (N, O) ->
    (N,) float32: the z at which each movable object's frame rests.

    `columns` (`--height above-columns`): each other object also stands at its seen top over
    every cell whose centre is inside the convex hull of its points' xy, so a basket whose floor
    the camera did not see holds what rests on it at its rim, not at the table."""
    clouds = np.asarray(clouds, dtype=np.float32)
    poses = np.asarray(poses, dtype=np.float64)
    types = np.asarray(types)
    n, o, p, _ = clouds.shape
    mov = types == MOVABLE
    if not np.all(mov.sum(1) == 1):
        raise ValueError("every instance needs exactly one movable object")
    real = np.abs(poses[..., 3:]).sum(-1) > 0
    rot = np.broadcast_to(np.eye(3, dtype=np.float32), (n, o, 3, 3)).copy()
    rot[real] = gram_schmidt(poses[real][:, 3:6], poses[real][:, 6:9])
    trans = poses[..., :3].astype(np.float32)
    # The other objects' points in the model frame, above the table.
    world = np.einsum("noij,nopj->nopi", rot, clouds) + trans[:, :, None]
    other = (types != MOVABLE) & (types != 0) & (types != TABLE)  # the table is z = 0 already
    inst = np.broadcast_to(np.arange(n)[:, None, None], (n, o, p))
    keep = other[:, :, None] & (world[..., 2] > 0) & np.all(np.isfinite(world), -1)
    keys = _keys(inst[keep], world[keep][:, :2])
    # Each seen cell of an object stands at the object's seen top (a prism per object): a bowl's
    # or basket's inside is seen low, but what rests on it rests on its rim.
    top = np.where(keep, world[..., 2], -np.inf).max(2)  # (N, O)
    heights = np.broadcast_to(top[:, :, None], (n, o, p))[keep]
    # The movable cloud and its base shadow, turned and moved to its xy.
    m_cloud = clouds[mov]  # (N, P, 3)
    shadow = m_cloud.copy()
    shadow[..., 2] = 0.0
    pts = np.concatenate([m_cloud, shadow], 1)
    turned = np.einsum("nij,npj->npi", rot[mov], pts)
    lowest = turned[..., 2].min(1)
    xy = turned[..., :2] + trans[mov][:, None, :2]
    q = _keys(np.broadcast_to(np.arange(n)[:, None], xy.shape[:2]), xy).ravel()
    under = np.zeros(q.shape, np.float32)
    if len(keys):  # one height per seen cell, looked up for every covered cell
        order = np.argsort(keys, kind="stable")
        keys, heights = keys[order], heights[order]
        starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
        cell_keys, cell_top = keys[starts], np.maximum.reduceat(heights, starts)
        at = np.minimum(np.searchsorted(cell_keys, q), len(cell_keys) - 1)
        under = np.where(cell_keys[at] == q, cell_top[at], 0.0)
    under = under.reshape(xy.shape[:2])
    if columns:
        centres = (np.floor(xy / np.float32(CELL_M)) + np.float32(0.5)) * np.float32(CELL_M)
        lo, hi = centres.min(1), centres.max(1)  # (N, 2): where the movable could stand
        for i, j in zip(*np.nonzero(other)):
            pts = world[i, j][keep[i, j]]
            if len(pts) < 3:
                continue
            a, b = pts[:, :2].min(0), pts[:, :2].max(0)
            if np.any(b < lo[i]) or np.any(a > hi[i]):
                continue  # its footprint's bounds miss the movable's: nothing to look up
            inside = inside_hull(hull_2d(pts[:, :2]), centres[i])
            under[i] = np.where(inside, np.maximum(under[i], top[i, j]), under[i])
    surface = np.maximum(under.max(1), 0.0)
    return (surface - lowest).astype(np.float32)
