"""Training-step time of each point encoder on real shards: the model card's step-time column.

    python -m sport_train.bench --data DATA_DIR [--threads 2] [--steps 6]

One step = encoder pass + `--draws` denoiser draws, backward, Adam (what `train.py` does), on
batches drawn from the training split; prints the median over the steps after the first.
"""
import argparse
import time

import numpy as np
import torch

from .dataset import PlacementData, split_indices
from .model import POINT_ENCODERS, ModelConfig, SportModel, diffusion_loss


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--draws", type=int, default=8)
    p.add_argument("--points", type=int, default=128)
    args = p.parse_args(argv)
    if args.steps < 2:
        p.error("--steps must be at least 2 (the first step is warm-up and not timed)")
    torch.set_num_threads(args.threads)
    data = PlacementData(args.data, points=args.points, progress=False)
    train_idx, _ = split_indices(data.n, 0.05, seed=0)
    rng = np.random.default_rng(0)
    print(f"{args.batch} scenes x {args.draws} draws, {args.points} points, {args.threads} threads")
    rows = {}
    for name in sorted(POINT_ENCODERS):
        torch.manual_seed(0)
        model = SportModel(ModelConfig(point_encoder=name))
        opt = torch.optim.Adam(model.parameters(), lr=3e-4)
        times = []
        for _ in range(args.steps):
            batch = data.batch(rng.choice(train_idx, args.batch, replace=False), "cpu")
            start = time.perf_counter()
            loss = diffusion_loss(model, batch, args.draws)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            times.append(time.perf_counter() - start)
        rows[name] = float(np.median(times[1:]))
        params = sum(t.numel() for t in model.parameters())
        print(f"{name:9s} {params / 1e3:6.0f}K parameters  {rows[name]:.2f} s/step")
    if "pointnet" in rows and "pct" in rows:
        print(f"pct / pointnet: {rows['pct'] / rows['pointnet']:.2f}x per step")
    return rows


if __name__ == "__main__":
    main()
