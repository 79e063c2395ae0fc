"""Training tensors from generated shards: object-frame clouds, poses, cached text states.

Clouds are stored in the table frame; the model sees each object's cloud in the object's own
frame (`object_from_world * p`), so the shape feature does not depend on where the object
stands, and the pose token carries where it is. The shard's clouds are farthest-point samples in
selection order, so the first `points` of them are themselves a farthest-point sample: the Rust
sampler takes the same `points` from the scene (src/model/onnx.rs).
"""
import hashlib
import json
from pathlib import Path

import numpy as np
import torch

from .data import load_dataset, MOVABLE, TABLE, TABLE_SIZE_M
from .pose import gram_schmidt
from .support import HEIGHTS, resting_z

CACHE_NAME = "text-cache-minilm-int8.npz"


def object_frame_clouds(clouds, poses):
    """clouds (N, O, P, 3) world, poses (N, O, 9) world_from_object -> clouds in object frames.
    Empty slots (all-zero poses) stay zero."""
    out = np.zeros_like(clouds)
    real = np.abs(poses[..., 3:]).sum(-1) > 0
    r = gram_schmidt(poses[real][:, 3:6], poses[real][:, 6:9]).astype(np.float32)
    t = poses[real][:, :3]
    # p_obj = R^T (p - t)
    out[real] = np.einsum("nji,npj->npi", r, clouds[real] - t[:, None, :])
    return out


def table_outline(size_m, points):
    """The fitted table as a cloud in its own frame (the table frame: centred, top at z = 0):
    `points` points evenly spaced along its rectangle's edge, counter-clockwise from the corner
    (-x, -y). The Python twin of `table_outline` in src/model/sport.rs (tests pin both)."""
    w, d = float(size_m[0]), float(size_m[1])
    corners = np.array([[-w / 2, -d / 2], [w / 2, -d / 2], [w / 2, d / 2], [-w / 2, d / 2]])
    lengths = np.array([w, d, w, d])
    s = np.arange(points) * (2 * (w + d) / points)
    edge = np.minimum(np.searchsorted(np.cumsum(lengths), s, side="right"), 3)
    along = s - np.concatenate([[0.0], np.cumsum(lengths)])[edge]
    direction = (corners[(edge + 1) % 4] - corners[edge]) / lengths[edge][:, None]
    xy = corners[edge] + direction * along[:, None]
    return np.concatenate([xy, np.zeros((points, 1))], 1).astype(np.float32)


def with_table_slot(clouds, types, poses, size_m):
    """One more slot per instance, right after its objects (empty slots stay last, as the
    batches trim them): the table (type TABLE), at the table frame's origin, its outline as the
    cloud. clouds (N, O, P, 3) object frames, types (N, O), poses (N, O, 9) world."""
    n, o, p, _ = clouds.shape
    k = (types != 0).sum(1)
    grow = lambda a: np.concatenate([a, np.zeros_like(a[:, :1])], 1)
    clouds, types, poses = grow(clouds), grow(types), grow(poses)
    rows = np.arange(n)
    clouds[rows, k] = table_outline(size_m, p)
    types[rows, k] = TABLE
    poses[rows, k] = np.array([0, 0, 0, 1, 0, 0, 0, 1, 0], dtype=poses.dtype)
    return clouds, types, poses


def text_cache(folder, sentences, encoder_factory, batch=256, progress=True, name=None):
    """Hidden states of each distinct instruction, cached beside the dataset."""
    folder = Path(folder)
    unique = sorted(set(sentences))
    key = hashlib.sha256("\n".join(unique).encode()).hexdigest()
    path = folder / (name or CACHE_NAME)
    if path.exists():
        data = np.load(path, allow_pickle=False)
        if str(data["key"]) == key:
            return unique, data["hidden"], data["lengths"]
    enc = encoder_factory()
    chunks, lengths = [], []
    it = range(0, len(unique), batch)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="text encoder", unit="batch")
    for s in it:
        h, m = enc.encode(unique[s : s + batch])
        chunks.append(h)
        lengths.extend(m.sum(1).astype(np.int32).tolist())
    width = max(c.shape[1] for c in chunks)
    hidden = np.zeros((len(unique), width, chunks[0].shape[2]), dtype=np.float16)
    row = 0
    for c in chunks:
        hidden[row : row + len(c), : c.shape[1]] = c
        row += len(c)
    lengths = np.asarray(lengths, dtype=np.int32)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, key=np.asarray(key), hidden=hidden, lengths=lengths)
    tmp.replace(path)
    return unique, hidden, lengths


class PlacementData:
    """All instances of a dataset folder, ready to batch."""

    def __init__(self, folder, points=128, encoder_factory=None, fraction=1.0, progress=True, tokens=False,
                 frame="world", height="absolute", paraphrases=0, text_below_layer=None, table=False):
        """`tokens`: keep token ids instead of cached frozen states (trainable text encoder).
        `frame`: "world" (the table frame of the shards) or "canonical" (`frame.py`): poses and
        camera moved into the reference-centred, view-aligned frame; clouds do not change.
        `height`: "absolute", "above-support" or "above-columns" (`support.py`): the movable goal's
        z becomes its height above where it would rest on the other objects' seen clouds (for
        "above-columns", over each object's whole convex footprint).
        `paraphrases`: K rewordings of each instruction besides its own (`paraphrase.py`), one of
        the K + 1 drawn per instance and batch when `batch` is given an rng (training only).
        `text_below_layer` L: cache the fp32 pretrained encoder's states entering layer L
        (`bert.LowerStates`) instead of the int8 graph's last states, for a run that trains the
        layers from L up (`--train-text-layers`).
        `table`: one more slot per instance for the fitted table (`with_table_slot`), so the
        network knows where the table's edges are (`--table-token`)."""
        tensors, instances = load_dataset(folder)
        n = len(instances)
        # The text cache holds every instruction of the folder, so a fraction run reads the full
        # run's cache instead of replacing it with its own (and the next full run re-encoding).
        folder_sentences = [i["instruction"] for i in instances]
        if fraction < 1.0:  # the "fraction of data" ablation: a deterministic prefix
            n = max(1, int(round(n * fraction)))
            tensors = {k: v[:n] for k, v in tensors.items()}
            instances = instances[:n]
        self.n = n
        self.points = points
        types = tensors["object_type"].astype(np.int64)
        poses = tensors["initial_pose"].astype(np.float32).copy()
        self.clouds = object_frame_clouds(tensors["clouds"][:, :, :points].astype(np.float32), poses)
        # The movable slot holds the goal (x_0); the other slots their (fixed) initial poses.
        mov = types == MOVABLE
        poses[mov] = tensors["goal_pose"].astype(np.float32)
        if table:
            self.clouds, types, poses = with_table_slot(self.clouds, types, poses, TABLE_SIZE_M)
            mov = types == MOVABLE
        self.types = types
        self.camera = tensors["camera_pose"].astype(np.float32)
        if frame == "canonical":
            from .frame import to_canonical

            poses, self.camera = to_canonical(poses, types, self.camera)
        elif frame != "world":
            raise ValueError(f"frame {frame!r}: expected 'world' or 'canonical'")
        self.frame = frame
        if height not in HEIGHTS:
            raise ValueError(f"height {height!r}: expected one of {list(HEIGHTS)}")
        if height != "absolute":
            poses[mov, 2] -= resting_z(self.clouds, poses, types, columns=height == "above-columns")
        self.height = height
        self.poses = poses
        self.relation = tensors["relation"].astype(np.int64)
        sentences = [i["instruction"] for i in instances]
        choices = [sentences]
        if paraphrases > 0:
            from .paraphrase import paraphrases as reword_all

            choices += [list(c) for c in zip(*reword_all(sentences, [i["relation"] for i in instances], paraphrases))]
        self.tokens = tokens
        if tokens:
            from .text import load_tokenizer

            unique = sorted(set(x for c in choices for x in c))
            encs = load_tokenizer().encode_batch(unique)
            self.lengths = np.asarray([len(e.ids) for e in encs], dtype=np.int32)
            self.token_ids = np.zeros((len(unique), int(self.lengths.max())), dtype=np.int64)
            for i, e in enumerate(encs):
                self.token_ids[i, : len(e.ids)] = e.ids
            self.hidden = self.token_ids  # one row per distinct instruction, as with the cache
        else:
            name = CACHE_NAME
            if text_below_layer is not None:
                from .bert import LowerStates

                encoder_factory = lambda: LowerStates(text_below_layer)
                name = f"text-cache-minilm-fp32-below-layer-{text_below_layer}.npz"
            elif encoder_factory is None:
                from .text import TextEncoder

                encoder_factory = TextEncoder
            # Its own cache file: a run with rewordings never evicts the plain one.
            unique, self.hidden, self.lengths = text_cache(
                folder, folder_sentences + [x for c in choices[1:] for x in c], encoder_factory, progress=progress,
                name=name if paraphrases == 0 else name.replace(".npz", f"-paraphrases-{paraphrases}.npz"))
        index = {s: i for i, s in enumerate(unique)}
        # Column 0 the instruction itself, then its rewordings.
        self.text_choices = np.asarray([[index[s] for s in c] for c in choices], dtype=np.int64).T
        self.text_index = self.text_choices[:, 0]
        self.instances = instances

    def batch(self, idx, device="cpu", rng=None, scale=None):
        """The instances `idx`; with an `rng`, each reads one of its wordings drawn at random.
        `scale` (one factor per instance, training only): each scene scaled about the model
        frame's origin, its clouds, positions, heights and camera alike, so a valid scene stays
        valid (nothing that was apart touches, what stood on a top still does)."""
        idx = np.asarray(idx)
        if rng is not None and self.text_choices.shape[1] > 1:
            ti = self.text_choices[idx, rng.integers(self.text_choices.shape[1], size=len(idx))]
        else:
            ti = self.text_index[idx]
        length = int(self.lengths[ti].max())
        mask = (np.arange(length)[None] < self.lengths[ti][:, None]).astype(np.float32)
        # Trim object slots no instance in the batch uses.
        o = int((self.types[idx] != 0).sum(1).max())
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(device)
        text = {"text_ids": t(self.token_ids[ti, :length])} if self.tokens else \
            {"text_hidden": t(self.hidden[ti, :length].astype(np.float32))}
        clouds, poses, camera = self.clouds[idx, :o], self.poses[idx, :o], self.camera[idx]
        if scale is not None:
            k = np.asarray(scale)
            clouds = (clouds * k[:, None, None, None]).astype(clouds.dtype)
            poses = np.concatenate([poses[..., :3] * k[:, None, None], poses[..., 3:]], -1).astype(poses.dtype)
            camera = np.concatenate([camera[:, :3] * k[:, None], camera[:, 3:]], -1).astype(camera.dtype)
        return {
            **text,
            "text_mask": t(mask),
            "clouds": t(clouds),
            "object_type": t(self.types[idx, :o]),
            "poses": t(poses),
            "camera_pose": t(camera),
            "relation": t(self.relation[idx]),
        }


def split_indices(n, val_fraction, seed=0):
    """A deterministic train/validation split of instance indices."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    n_val = max(1, int(round(n * val_fraction))) if val_fraction > 0 else 0
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def describe(data):
    return json.dumps({"instances": data.n, "points": data.points, "distinct_instructions": int(len(data.hidden))})
