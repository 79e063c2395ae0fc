"""The PyTorch side of the Rust/PyTorch sampler parity test (tests/model.rs).

usage: torch_sampler.py INPUT.json OUTPUT.json

INPUT (written by the Rust test): model_dir (with model.pt), command, text_hidden (tokens x 384,
as the Rust text encoder computed it), clouds (objects x points x 3, object frames),
object_type, poses (objects x 9, metres, world) and camera (9, world), movable_slot, noise_init (9)
and noise_steps (T x 9) for the movable slot. OUTPUT: the PyTorch trajectory of the movable pose
(T + 1 x 9, metres, world: a canonical-frame model's is moved back with the frame Python computes,
so the frame's definition is compared too) with the same noise, and the text states Python
computes for the command.
"""
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "training"))
from sport_train.frame import transform_poses, world_from_canonical  # noqa: E402
from sport_train.model import ModelConfig, SportModel, sample  # noqa: E402
from sport_train.text import TextEncoder  # noqa: E402


def main(inp, outp):
    d = json.loads(Path(inp).read_text())
    ckpt = torch.load(Path(d["model_dir"]) / "model.pt", map_location="cpu", weights_only=False)
    model = SportModel(ModelConfig.from_dict(ckpt["config"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    f = lambda k: torch.tensor(np.asarray(d[k], dtype=np.float32))[None]
    o = len(d["object_type"])
    hidden = f("text_hidden")
    types = np.asarray([d["object_type"]], dtype=np.int64)
    poses = np.asarray([d["poses"]], dtype=np.float64)
    camera = np.asarray([d["camera"]], dtype=np.float64)
    rot, origin = np.eye(3)[None], np.zeros((1, 3))
    if model.cfg.frame == "canonical":
        rot, origin = world_from_canonical(poses, types, camera)
    poses = transform_poses(poses, rot, origin)
    camera = transform_poses(camera[:, None], rot, origin)[:, 0]
    inputs = {
        "text_hidden": hidden,
        "text_mask": torch.ones(1, hidden.shape[1]),
        "clouds": f("clouds"),
        "object_type": torch.tensor([d["object_type"]], dtype=torch.int64),
        "camera_pose": torch.tensor(camera, dtype=torch.float32),
        "poses": torch.tensor(poses, dtype=torch.float32),
    }
    steps = model.cfg.steps
    slot = d["movable_slot"]
    noise_init = torch.zeros(1, o, 9)
    noise_init[0, slot] = torch.tensor(d["noise_init"], dtype=torch.float32)
    noise_steps = torch.zeros(steps, 1, o, 9)
    noise_steps[:, 0, slot] = torch.tensor(np.asarray(d["noise_steps"], dtype=np.float32))
    traj = sample(model, inputs, noise_init, noise_steps)[:, 0, slot].numpy()
    traj = transform_poses(traj[None], rot, origin, inverse=True)[0]
    # The folder's own text encoder when it has one, as the Rust sampler chooses.
    own = Path(d["model_dir"]) / "text_encoder.onnx"
    py_hidden, _ = TextEncoder(onnx=own if own.exists() else None).encode([d["command"]])
    out = {
        "trajectory": traj.astype(float).tolist(),
        "text_hidden_max_abs_diff": float(np.abs(py_hidden[0] - np.asarray(d["text_hidden"])).max())
        if py_hidden.shape[1] == len(d["text_hidden"]) else None,
        "python_tokens": int(py_hidden.shape[1]),
    }
    Path(outp).write_text(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
