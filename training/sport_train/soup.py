"""Average the weights of several runs that share one configuration (a "model soup") and export
the mean as a model folder, as export.py would the run itself.

    python -m sport_train.soup --out runs/soup models/sport-minilm/model.pt runs/a/checkpoint.pt ...

Each input is a checkpoint.pt (its EMA weights when it kept them) or a model folder's model.pt;
a fine-tuned text encoder is averaged too. Measured on 2026-12-25 (model card, "Fine-tuning
probes"): fine-tunes of one stage 1, or of the committed model, averaged place worse than each
alone, so the recipe does not use it; the tool stays for other runs.
"""
import argparse

import torch

from .export import export, sampling_weights
from .model import ModelConfig, SportModel


def run_weights(path):
    """(config dict, model weights, full text-encoder weights or None, the checkpoint)."""
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    weights = sampling_weights(ckpt)
    text = ckpt.get("text_encoder")
    if text is not None:
        from .bert import MiniLM

        text = MiniLM.pretrained_with(text).state_dict()  # model.pt keeps only the trained part
    return ckpt["config"], weights, text, ckpt


def mean_state(states):
    """The element-wise mean of state dicts with the same keys (integer tensors: the first's)."""
    keys = set(states[0])
    for s in states[1:]:
        if set(s) != keys:
            raise ValueError(f"weights do not fit: keys {sorted(keys ^ set(s))[:3]} are not in every run")
    out = {}
    for k, v in states[0].items():
        if v.dtype.is_floating_point:
            out[k] = (sum(s[k].double() for s in states) / len(states)).to(v.dtype)
        else:
            out[k] = v
    return out


def soup(paths):
    """The mean model of `paths` and a checkpoint dict for export.py."""
    runs = [run_weights(p) for p in paths]
    config = runs[0][0]
    for p, r in zip(paths, runs):
        if r[0] != config:
            raise ValueError(f"{p} has config {r[0]}, not {config}: only runs of one configuration average")
    texts = [r[2] for r in runs]
    if any(t is None for t in texts) and any(t is not None for t in texts):
        raise ValueError("some runs fine-tuned the text encoder and some did not")
    model = SportModel(ModelConfig.from_dict(config))
    model.load_state_dict(mean_state([r[1] for r in runs]))
    model.eval()
    first = runs[0][3]
    ckpt = {"config": config, "step": first.get("step", 0), "args": first.get("args", {}),
            **({"decode_height": first["decode_height"]} if first.get("decode_height") else {}),
            **({"text_encoder": mean_state(texts)} if texts[0] is not None else {}),
            **({"ema": {"decay": first["ema"]["decay"]}} if "ema" in first else {})}
    return model, ckpt


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--guidance", type=float, default=None, help="as export.py's")
    p.add_argument("--decode-height", choices=["above-columns"], default=None, help="as export.py's")
    p.add_argument("runs", nargs="+")
    args = p.parse_args(argv)
    try:
        model, ckpt = soup(args.runs)
    except (ValueError, KeyError) as e:
        p.error(str(e))
    if args.decode_height:
        ckpt["decode_height"] = args.decode_height
    extra = {"sport.guidance": repr(float(args.guidance))} if args.guidance is not None else {}
    export(model, ckpt, args.out, extra_meta=extra)
    print(f"exported the mean of {len(args.runs)} runs to {args.out}")


if __name__ == "__main__":
    main()
