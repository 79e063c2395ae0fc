"""Reads a sport-viz dataset shard with the stock `safetensors` package, as a PyTorch trainer
would (no sport-viz code), and prints shapes, dtypes and the first instance as JSON.

usage: read_shard.py SHARD.safetensors
"""
import json
import sys

from safetensors import safe_open
from safetensors.numpy import load_file


def main(path):
    tensors = load_file(path)
    with safe_open(path, framework="numpy") as f:
        meta = f.metadata()
    instances = json.loads(meta["instances"])
    first = instances[0]
    types = tensors["object_type"][0].tolist()
    print(json.dumps({
        "shapes": {k: list(v.shape) for k, v in tensors.items()},
        "dtypes": {k: str(v.dtype) for k, v in tensors.items()},
        "format": meta["format"],
        "count": len(instances),
        "first_instruction": first["instruction"],
        "first_relation": first["relation"],
        "first_types": types,
        "first_goal": tensors["goal_pose"][0].tolist(),
        "first_cloud_point": tensors["clouds"][0, 0, 0].tolist(),
    }))


if __name__ == "__main__":
    main(sys.argv[1])
