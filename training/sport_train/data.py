"""Reading sport-viz dataset shards (safetensors; layout in src/datagen/mod.rs) into numpy."""
import json
from pathlib import Path

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file

FORMAT = "sport-viz-shard"
RELATIONS = ["left_of", "right_of", "in_front_of", "behind", "on_top_of", "between"]
TENSORS = ["clouds", "object_type", "object_id", "initial_pose", "goal_pose", "camera_pose", "relation"]
MOVABLE, REFERENCE, IRRELEVANT, TABLE = 1, 2, 3, 4
# The generator's table (src/sim/mod.rs, SceneConfig::default): every generated scene has it,
# so the shards do not store it.
TABLE_SIZE_M = (0.9, 0.7)


class ShardFormatError(ValueError):
    pass


def load_shard(path):
    """Tensors (dict of arrays) and the list of instance metadata of one shard."""
    path = Path(path)
    with safe_open(str(path), framework="numpy") as f:
        meta = f.metadata() or {}
    if meta.get("format") != FORMAT:
        raise ShardFormatError(f"{path} is not a sport-viz shard (metadata 'format' is {meta.get('format')!r})")
    tensors = load_file(str(path))
    missing = [t for t in TENSORS if t not in tensors]
    if missing:
        raise ShardFormatError(f"{path} lacks tensors {missing}")
    instances = json.loads(meta["instances"])
    if len(instances) != tensors["goal_pose"].shape[0]:
        raise ShardFormatError(f"{path}: {len(instances)} instances in metadata, {tensors['goal_pose'].shape[0]} in tensors")
    return tensors, instances


def load_dataset(folder):
    """All shards of a folder, concatenated along the instance axis, and their metadata."""
    paths = sorted(Path(folder).glob("shard-*.safetensors"))
    if not paths:
        raise FileNotFoundError(f"no shard-*.safetensors in {folder}; generate one with `sport-viz gen`")
    parts = [load_shard(p) for p in paths]
    tensors = {k: np.concatenate([t[k] for t, _ in parts]) for k in TENSORS}
    instances = [m for _, ms in parts for m in ms]
    return tensors, instances
