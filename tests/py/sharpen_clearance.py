"""Re-exports a clearance model (`--clearance`) with its feature's last layer drawn at random
(seeded), so a parity test sees the feature move the trajectory: a few training steps leave
that zero-started layer too small to tell a wrong clouds input from the right one.

usage: sharpen_clearance.py MODEL_DIR   (rewrites the folder's graphs and model.pt)
"""
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "training"))
from sport_train.export import export, load_checkpoint  # noqa: E402

folder = Path(sys.argv[1])
model, ckpt = load_checkpoint(folder / "model.pt")
if not model.cfg.clearance:
    raise SystemExit(f"{folder}: not a clearance model")
torch.manual_seed(0)
with torch.no_grad():
    torch.nn.init.normal_(model.denoiser.clearance_mlp[-1].weight, std=1.0)
export(model, ckpt, folder, check=True)
