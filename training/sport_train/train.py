"""Train the SPORT model on generated shards. Resumable, logs loss curves, shows progress.

    python -m sport_train.train --data DATA_DIR --out runs/NAME [--minutes M] [--steps N]

Each step encodes `--batch` scenes once and reuses the encoding for `--draws` noise draws
(timesteps); the point encoder only sees real objects. A checkpoint (`checkpoint.pt`: model,
optimiser, RNG states, step) is written every `--checkpoint-every` steps and when `--minutes`
runs out, atomically; running the same command again resumes from it. `log.jsonl` holds one
line per logged step (train loss) and per validation (loss on a held-out split at fixed noise).
Runs unchanged on a GPU, and on several (`torchrun --nproc_per_node K -m sport_train.train ...`:
gradients averaged across ranks, each rank draws its own batches).

Ablations (the paper's Table 1 rows): `--free-references` noises the reference poses too,
`--fraction F` trains on the first F of the data, `--train-text-encoder` fine-tunes a PyTorch
copy of the text encoder (fp32 MiniLM, `bert.py`) instead of reading frozen cached states, and
`--train-text-layers K` only its top K layers, reading the frozen lower layers' states from a
cache (so a step costs K layers, not six); either export then carries its own
`text_encoder.onnx` (the whole encoder), which the Rust sampler uses.
"""
import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from .bert import MiniLM
from .dataset import PlacementData, split_indices
from .support import HEIGHTS
from .model import (FRAMES, IRRELEVANT, POINT_ENCODERS, PREDICTIONS, RELATION_COUNT, TABLE, ModelConfig, SportModel,
                    diffusion_loss)


# The layers a config option adds (their last layer starts at zero): a run --init-from a model
# without them loads without them, and --feature-lr-scale trains them.
FEATURE_LAYERS = {"relative_poses": "denoiser.relative_mlp.", "clearance": "denoiser.clearance_mlp."}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="folder of shard-*.safetensors (sport-viz gen)")
    p.add_argument("--out", required=True, help="run folder: checkpoint.pt, log.jsonl, config.json")
    p.add_argument("--steps", type=int, default=100000, help="stop after this many optimiser steps")
    p.add_argument("--minutes", type=float, default=None, help="stop (with a checkpoint) after this long")
    p.add_argument("--batch", type=int, default=64, help="scenes per step")
    p.add_argument("--draws", type=int, default=8, help="noise draws per encoded scene")
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--points", type=int, default=128, help="points per object cloud")
    p.add_argument("--d-model", type=int, default=128)
    p.add_argument("--layers", type=int, default=4)
    p.add_argument("--point-encoder", choices=sorted(POINT_ENCODERS), default="pointnet",
                   help="per-object cloud encoder: PointNet (default) or Point Cloud Transformer")
    p.add_argument("--val-fraction", type=float, default=0.05)
    p.add_argument("--val-every", type=int, default=250)
    p.add_argument("--log-every", type=int, default=25)
    p.add_argument("--checkpoint-every", type=int, default=250)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--free-references", action="store_true", help="ablation: noise reference poses too")
    p.add_argument("--fraction", type=float, default=1.0, help="ablation: fraction of the data used")
    p.add_argument("--train-text-encoder", action="store_true", help="ablation: fine-tune the text encoder")
    p.add_argument("--train-text-layers", type=int, default=None,
                   help="fine-tune only the text encoder's top K of its 6 layers over cached states of the frozen "
                        "lower ones (6: the whole encoder but its embeddings)")
    # Levers for learning more per CPU hour (model card: ablation table). The defaults are the
    # committed recipe; --paper-faithful restores the paper's (world frame, epsilon, no EMA,
    # no auxiliary loss).
    p.add_argument("--frame", choices=list(FRAMES), default="canonical",
                   help="pose frame: canonical (reference-centred, view-aligned; frame.py) or world")
    p.add_argument("--prediction", choices=list(PREDICTIONS), default="x0",
                   help="what the head predicts: x0 (the clean pose) or eps (the noise, the paper)")
    p.add_argument("--height", choices=list(HEIGHTS), default="above-support",
                   help="the movable z target: its height above where it would rest on the other objects' "
                        "seen clouds (support.py; decoded by the Rust sampler; above-columns: over each "
                        "object's whole convex footprint), or absolute (the paper)")
    p.add_argument("--ema-decay", type=float, default=0.995,
                   help="exponential moving average of the weights, exported and validated (0: off)")
    p.add_argument("--relation-loss", type=float, default=0.1,
                   help="weight of the training-only auxiliary loss: the movable token predicts the relation (0: off)")
    p.add_argument("--physics-loss", type=float, default=0.0,
                   help="weight of the training-only realism loss on the predicted x0 (metres): penetration of "
                        "the table and the other objects' observed boxes, and distance from the support under it, "
                        "at timesteps <= --physics-max-t (0: off; x0 prediction only; with a height above the "
                        "support, only on goals that rest on the table, every relation but on top of)")
    p.add_argument("--physics-max-t", type=int, default=50)
    p.add_argument("--paraphrases", type=int, default=0,
                   help="K rewordings of each training instruction (paraphrase.py: other relation phrases, "
                        "verbs and frames, never the held-out ones); each batch reads one of the K + 1 at random")
    p.add_argument("--relative-poses", action="store_true",
                   help="each other object's token also reads the noisy movable pose in that object's frame "
                        "(model.py, Denoiser.relative_features); a run --init-from a model without it starts "
                        "from that model unchanged (the feature's last layer is zero)")
    p.add_argument("--table-token", action="store_true",
                   help="one more slot holds the fitted table (its outline and the table frame; dataset.py "
                        "with_table_slot), so the network knows where the table ends; a run --init-from a "
                        "model without it starts the table's type row as the irrelevant objects' row")
    p.add_argument("--clearance", action="store_true",
                   help="each other object's token also reads how the movable's cloud at the noisy pose meets "
                        "that object's cloud in the table plane (model.py, Denoiser.clearance_features; the "
                        "exported denoiser then takes the clouds); a run --init-from a model without it starts "
                        "from that model unchanged (the feature's last layer is zero)")
    p.add_argument("--scale-augment", type=float, default=0.0,
                   help="scale each training scene about the model frame's origin by a factor drawn from "
                        "[1 - A, 1 + A] (clouds, positions, heights and camera alike: a valid scene stays valid), "
                        "so the network meets other object sizes than the generator's (0: off)")
    p.add_argument("--feature-lr-scale", type=float, default=1.0,
                   help="learning rate of the --relative-poses and --clearance layers, as a multiple of --lr "
                        "(their last layer starts at zero: a fine-tune that gains them may need them to learn "
                        "faster than the weights that already have)")
    p.add_argument("--init-from", default=None,
                   help="start a new run from these weights (a model folder's model.pt or a checkpoint.pt); "
                        "ignored when the run resumes")
    p.add_argument("--paper-faithful", action="store_true",
                   help="the paper's recipe: --frame world --prediction eps --ema-decay 0 --relation-loss 0 "
                        "--height absolute")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    if args.paper_faithful:
        args.frame, args.prediction, args.ema_decay, args.relation_loss = "world", "eps", 0.0, 0.0
        args.height = "absolute"
    if not 0.0 <= args.scale_augment < 1.0:
        p.error(f"--scale-augment {args.scale_augment}: expected a number in [0, 1)")
    if not args.feature_lr_scale > 0:
        p.error(f"--feature-lr-scale {args.feature_lr_scale}: expected a number > 0")
    if not 0.0 <= args.ema_decay < 1.0:
        p.error(f"--ema-decay {args.ema_decay}: expected a number in [0, 1)")
    if args.train_text_layers is not None:
        if args.train_text_encoder:
            p.error("--train-text-layers K trains the top K layers; --train-text-encoder all of it: give one")
        if not 1 <= args.train_text_layers <= TEXT_LAYERS:
            p.error(f"--train-text-layers {args.train_text_layers}: expected 1 to {TEXT_LAYERS}")
    return args


TEXT_LAYERS = 6  # all-MiniLM-L6-v2


def first_trained_text_layer(args):
    """The text encoder's first trained layer when only its top layers learn, else None."""
    return None if args.train_text_layers is None else TEXT_LAYERS - args.train_text_layers


def atomic_save(obj, path):
    tmp = Path(str(path) + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def with_text(batch, text_encoder, first_trained=None):
    """Fills `text_hidden` from token ids when the text encoder is trained, or runs its trained
    top layers (from `first_trained`) on the cached states of the frozen lower ones."""
    if text_encoder is not None:
        mask = batch["text_mask"]
        if first_trained is None:
            ids = batch.pop("text_ids")
            hidden = text_encoder(ids, mask.to(torch.int64), torch.zeros_like(ids))
        else:
            hidden = text_encoder.upper(batch["text_hidden"], mask, first_trained)
        batch["text_hidden"] = hidden * mask[..., None]
    return batch


class Ema:
    """Exponential moving average of a model's weights (DDPM samples from such an average).
    The decay ramps up as (1 + n) / (10 + n) so early averages are not dominated by the
    random initialisation."""

    def __init__(self, model, decay):
        self.decay = decay
        self.updates = 0
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model):
        self.updates += 1
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        for k, v in model.state_dict().items():
            if v.dtype.is_floating_point:
                self.shadow[k].mul_(d).add_(v.detach(), alpha=1 - d)
            else:
                self.shadow[k].copy_(v)

    def state_dict(self):
        return {"decay": self.decay, "updates": self.updates, "shadow": self.shadow}

    def load_state_dict(self, state):
        self.updates = state["updates"]
        self.shadow = state["shadow"]


def swap_weights(model, state):
    """Loads `state` into `model` and returns the weights it had (to swap back)."""
    saved = {k: v.detach().clone() for k, v in model.state_dict().items()}
    model.load_state_dict(state)
    return saved


@torch.no_grad()
def validation_loss(model, data, val_idx, args, device, batches=8, text_encoder=None):
    """Mean diffusion loss (the pose term) over fixed validation batches and fixed noise:
    comparable across steps of one run (x0 and epsilon runs have different scales)."""
    model.eval()
    g = torch.Generator(device="cpu").manual_seed(1234)
    total, count = 0.0, 0
    for b in range(batches):
        idx = val_idx[b * args.batch : (b + 1) * args.batch]
        if len(idx) == 0:
            break
        loss = diffusion_loss(model, with_text(data.batch(idx, device), text_encoder, first_trained_text_layer(args)),
                              args.draws, generator=g,
                              free_references=args.free_references)
        total += float(loss)
        count += 1
    model.train()
    return total / max(count, 1)


def main(argv=None):
    args = parse_args(argv)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if world > 1:
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    device = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}" if torch.cuda.is_available() else "cpu")
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = PlacementData(args.data, points=args.points, fraction=args.fraction,
                         progress=rank == 0 and not args.no_progress, tokens=args.train_text_encoder,
                         frame=args.frame, height=args.height, paraphrases=args.paraphrases,
                         text_below_layer=first_trained_text_layer(args), table=args.table_token)
    train_idx, val_idx = split_indices(data.n, args.val_fraction, seed=args.seed)

    cfg = ModelConfig(d_model=args.d_model, shape_dim=args.d_model // 2, layers=args.layers,
                      point_encoder=args.point_encoder, frame=args.frame, prediction=args.prediction,
                      height=args.height, relative_poses=args.relative_poses, table_token=args.table_token,
                      clearance=args.clearance)
    model = SportModel(cfg).to(device)
    text_encoder = None
    feature = lambda name: name.startswith(tuple(FEATURE_LAYERS.values()))
    params = [w for n, w in model.named_parameters() if not feature(n)]
    feature_params = [w for n, w in model.named_parameters() if feature(n)]
    # Training only: never exported; the graphs read the text as before.
    relation_head = torch.nn.Linear(cfg.d_model, RELATION_COUNT).to(device) if args.relation_loss > 0 else None
    if relation_head is not None:
        params += list(relation_head.parameters())
    if args.train_text_encoder or args.train_text_layers is not None:
        text_encoder = MiniLM.pretrained().to(device)
        if args.train_text_layers is None:
            params += list(text_encoder.parameters())
        else:  # the frozen lower layers are in the cache; Adam holds only the trained ones
            params += text_encoder.freeze_below(first_trained_text_layer(args))
    # Param groups carry their multiple of --lr ("lr_scale"), so a resumed run keeps it.
    groups = [{"params": params, "lr_scale": 1.0}]
    if feature_params:
        groups.append({"params": feature_params, "lr_scale": args.feature_lr_scale})
    opt = torch.optim.Adam([dict(g, lr=args.lr * g["lr_scale"]) for g in groups], lr=args.lr)
    ema = Ema(model, args.ema_decay) if args.ema_decay > 0 else None
    step = 0
    ckpt_path = out / "checkpoint.pt"
    rng = np.random.default_rng(args.seed + 1000 * rank)
    torch.manual_seed(args.seed + 1000 * rank)
    if args.init_from and not ckpt_path.exists():
        init = torch.load(args.init_from, map_location=device, weights_only=False)
        # The height target is a reading of the same output: a model may start from either.
        # A model may gain the relative-pose feature (its new layers start at zero output) or
        # the table's slot (no new weights: its type row starts as the irrelevant objects').
        init_cfg = ModelConfig.from_dict(init["config"])
        gained = {k for k in ("relative_poses", "table_token", "clearance")
                  if getattr(cfg, k) and not getattr(init_cfg, k)}
        same = lambda c: {k: v for k, v in c.items() if k != "height" and k not in gained}
        if same(init_cfg.to_dict()) != same(cfg.to_dict()):
            raise SystemExit(f"{args.init_from} has config {init['config']}, not {cfg.to_dict()}")
        new_layers = tuple(FEATURE_LAYERS[k] for k in gained if k in FEATURE_LAYERS)
        missing, unexpected = model.load_state_dict(init["model"], strict=not new_layers)
        if unexpected or any(not k.startswith(new_layers) for k in missing):
            raise SystemExit(f"{args.init_from}: weights do not fit (missing {missing}, unexpected {unexpected})")
        if "table_token" in gained:
            with torch.no_grad():
                emb = model.denoiser.type_emb.weight
                emb[TABLE] = emb[IRRELEVANT]
        if text_encoder is not None and "text_encoder" in init:  # stage 2 of the BERT-train ablation
            # model.pt keeps only the tensors that learned; the rest are the pretrained ones.
            text_encoder.load_state_dict(MiniLM.pretrained_with(init["text_encoder"]).state_dict())
        if relation_head is not None and "relation_head" in init:
            relation_head.load_state_dict(init["relation_head"])
        if ema is not None:
            ema = Ema(model, args.ema_decay)
            ema.updates = 1000  # start the average at the given weights, not at a ramp
        if rank == 0:
            print(f"initialised from {args.init_from} (step {init.get('step', '?')})")
    if ckpt_path.exists():
        ckpt = torch.load(ckpt_path, map_location=device, weights_only=False)
        if ModelConfig.from_dict(ckpt["config"]).to_dict() != cfg.to_dict():
            raise SystemExit(f"{ckpt_path} was trained with {ckpt['config']}, not {cfg.to_dict()}: use another --out")
        if ("text_encoder" in ckpt) != (text_encoder is not None):
            raise SystemExit(f"{ckpt_path} was trained with{'' if 'text_encoder' in ckpt else 'out'} a trainable text "
                             "encoder; resume it with the same --train-text-layers / --train-text-encoder, or use another --out")
        if ckpt.get("args", {}).get("train_text_layers") != args.train_text_layers:
            raise SystemExit(f"{ckpt_path} was trained with --train-text-layers "
                             f"{ckpt.get('args', {}).get('train_text_layers')}, not {args.train_text_layers}: use another --out")
        model.load_state_dict(ckpt["model"])
        if text_encoder is not None:
            text_encoder.load_state_dict(ckpt["text_encoder"])
        if relation_head is not None:
            if "relation_head" not in ckpt:
                raise SystemExit(f"{ckpt_path} was trained without --relation-loss: use another --out")
            relation_head.load_state_dict(ckpt["relation_head"])
        if ema is not None:
            if "ema" not in ckpt:
                raise SystemExit(f"{ckpt_path} was trained without --ema-decay: use another --out")
            ema.load_state_dict(ckpt["ema"])
        opt.load_state_dict(ckpt["optimizer"])
        # load_state_dict restores the checkpoint's learning rate: --lr wins, so a resumed run can
        # lower it (a step schedule) and the flag never silently does nothing.
        previous_lr = opt.param_groups[0]["lr"]
        for group, made in zip(opt.param_groups, groups):
            group["lr_scale"] = made["lr_scale"]  # the flags win here too
            group["lr"] = args.lr * made["lr_scale"]
        step = ckpt["step"]
        rng.bit_generator.state = ckpt["numpy_rng"]
        torch.set_rng_state(ckpt["torch_rng"])
        if rank == 0:
            print(f"resumed from {ckpt_path} at step {step}"
                  + (f" (learning rate {previous_lr:g} -> {args.lr:g})" if previous_lr != args.lr else ""))
    run_info = {"config": cfg.to_dict(), "args": vars(args), "train_instances": int(len(train_idx)),
                "val_instances": int(len(val_idx)), "world_size": world, "device": str(device),
                "torch": torch.__version__, "threads": torch.get_num_threads()}
    if rank == 0:
        (out / "config.json").write_text(json.dumps(run_info, indent=2))
    def save():
        if rank == 0:
            atomic_save({"model": model.state_dict(), "optimizer": opt.state_dict(), "step": step,
                         "config": cfg.to_dict(), "numpy_rng": rng.bit_generator.state,
                         "torch_rng": torch.get_rng_state(), "args": vars(args),
                         **({"text_encoder": text_encoder.state_dict()} if text_encoder is not None else {}),
                         **({"relation_head": relation_head.state_dict()} if relation_head is not None else {}),
                         **({"ema": ema.state_dict()} if ema is not None else {})},
                        ckpt_path)

    log = open(out / "log.jsonl", "a") if rank == 0 else None
    started = time.time()
    bar = None
    if rank == 0 and not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.steps, initial=step, desc="training", unit="step")
    running, running_relation, running_physics = [], [], []
    while step < args.steps:
        if args.minutes is not None and out_of_time(time.time() - started > args.minutes * 60, world, device):
            break
        idx = rng.choice(train_idx, size=min(args.batch, len(train_idx)), replace=False)
        scale = rng.uniform(1.0 - args.scale_augment, 1.0 + args.scale_augment, len(idx)) if args.scale_augment else None
        batch = with_text(data.batch(idx, device, rng=rng if args.paraphrases else None, scale=scale), text_encoder,
                          first_trained_text_layer(args))
        parts = {}
        loss = diffusion_loss(model, batch, args.draws, free_references=args.free_references,
                              relation_head=relation_head, relation_weight=args.relation_loss, parts=parts,
                              physics_weight=args.physics_loss, physics_max_t=args.physics_max_t,
                              # A height above the support is absolute where the goal rests on the table.
                              physics_on_table_only=args.height != "absolute")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if world > 1:  # data parallel: average the gradients of all ranks (what DDP does)
            for p in params:
                if p.grad is not None:
                    torch.distributed.all_reduce(p.grad)
                    p.grad /= world
        opt.step()
        if ema is not None:
            ema.update(model)
        step += 1
        running.append(loss.item())
        running_relation.append(parts.get("relation", 0.0))
        running_physics.append(parts.get("physics_m", 0.0))
        if bar:
            bar.update(1)
            bar.set_postfix(loss=f"{np.mean(running[-50:]):.4f}")
        if log and step % args.log_every == 0:
            entry = {"step": step, "train_loss": float(np.mean(running[-args.log_every:])),
                     "elapsed_s": round(time.time() - started, 1), "lr": args.lr}
            if relation_head is not None:
                entry["relation_loss"] = float(np.mean(running_relation[-args.log_every:]))
            if args.physics_loss > 0:
                entry["physics_m"] = float(np.mean(running_physics[-args.log_every:]))
            log.write(json.dumps(entry) + "\n")
            log.flush()
        if log and (step % args.val_every == 0 or step == args.steps):
            # The weights that are exported: the EMA's when there is one.
            saved = swap_weights(model, ema.shadow) if ema is not None else None
            v = validation_loss(model, data, val_idx, args, device, text_encoder=text_encoder)
            if saved is not None:
                model.load_state_dict(saved)
            log.write(json.dumps({"step": step, "val_loss": v}) + "\n")
            log.flush()
            if bar:
                bar.write(f"step {step}: validation loss {v:.4f}")
        if step % args.checkpoint_every == 0:
            save()
    save()
    if bar:
        bar.close()
    if log:
        log.close()
    if world > 1:
        # Rank 0 validates and saves after the last step while the others are already done: a rank
        # that tore gloo down first aborted ("terminate called without an active exception").
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return step


def out_of_time(mine, world, device):
    """Whether any rank ran out of --minutes: all ranks stop at the same step, or the one still
    training would wait forever in its next all_reduce."""
    if world == 1:
        return mine
    flag = torch.tensor([1.0 if mine else 0.0], device=device)
    torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
    return bool(flag.item() > 0)


if __name__ == "__main__":
    main()
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        # A gloo worker thread can still be joinable when the interpreter's C++ statics are torn
        # down, and std::thread's destructor then aborts the rank ("terminate called without an
        # active exception", exit -6) after everything was saved: leave without that teardown.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
