"""Whether a fine-tuned text encoder's token states collapsed (the BERT-train arm's failure).

For the instructions of one `sport-viz eval --json` report, run a model folder's text encoder
(its `model.pt`'s fine-tuned part over the pretrained all-MiniLM-L6-v2; `pretrained` for the
encoder as shipped) in PyTorch and print, per encoder:

- how alike the tokens of one sentence are (mean over sentences of the least pairwise cosine
  between its token states: 1.0 when every token carries the same vector, so word order and
  object names are gone);
- how many distinct sentence states there are (mean-pooled states grouped at cosine > 0.9999);
- for each pair of relations, the mean cosine between their sentences' pooled states (1.0: the
  denoiser cannot tell the two relations apart from the text).

    cd training && ../.venv/bin/python -m sport_train.collapse ../reports/table1/paper-protocol.json \\
        pretrained ../models/sport-minilm ../runs/ablate-final-train-text-encoder/model
"""
import argparse
from pathlib import Path

import numpy as np
import torch

from .bert import MiniLM
from .data import RELATIONS
from .text import load_tokenizer, tokenize
from .wording_probe import read_report


def load_encoder(spec):
    """`pretrained`, or a model folder whose model.pt carries a fine-tuned text encoder."""
    if spec == "pretrained":
        return MiniLM.pretrained().eval()
    path = Path(spec) / "model.pt"
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except OSError as e:
        raise SystemExit(f"{path}: cannot read the model ({e})")
    if "text_encoder" not in ckpt:
        raise SystemExit(f"{path}: this model keeps the text encoder frozen (give `pretrained` for it)")
    return MiniLM.pretrained_with(ckpt["text_encoder"]).eval()


@torch.no_grad()
def states(encoder, sentences, batch=128):
    """-> each sentence's token states (L, 384), padding dropped."""
    tok = load_tokenizer()
    out = []
    for i in range(0, len(sentences), batch):
        ids, mask = tokenize(tok, sentences[i:i + batch])
        ids, mask_t = torch.from_numpy(ids), torch.from_numpy(mask)
        h = encoder(ids, mask_t, torch.zeros_like(ids)).numpy()
        out += [h[j, : mask[j].sum()] for j in range(len(h))]
    return out


def unit(x):
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def summary(per_sentence, relations):
    """-> (mean least within-sentence token cosine, distinct pooled states, {(a, b): mean cosine})."""
    least = [float((u @ u.T).min()) for u in map(unit, per_sentence)]
    pooled = unit(np.stack([s.mean(0) for s in per_sentence]))
    distinct = []
    for p in pooled:
        if not any(float(p @ q) > 0.9999 for q in distinct):
            distinct.append(p)
    by = {r: pooled[[i for i, x in enumerate(relations) if x == r]] for r in RELATIONS if r in relations}
    pairs = {(a, b): float((by[a] @ by[b].T).mean()) for i, a in enumerate(by) for b in list(by)[i + 1:]}
    return float(np.mean(least)), len(distinct), pairs


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("report", help="an eval --json report (its instructions and relations)")
    p.add_argument("encoders", nargs="+", help="`pretrained` or model folders")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    sentences, relations = read_report(args.report)
    rows = [(spec, *summary(states(load_encoder(spec), sentences), relations)) for spec in args.encoders]
    pair_names = list(rows[0][3])
    print(f"{len(sentences)} instructions of {args.report}")
    print("| encoder | least token cosine in a sentence (mean) | distinct sentence states | "
          + " | ".join(f"{a} ~ {b}" for a, b in pair_names) + " |")
    print("|---|---|---|" + "---|" * len(pair_names))
    for spec, least, distinct, pairs in rows:
        print(f"| {spec} | {least:.3f} | {distinct} | " + " | ".join(f"{pairs[k]:.3f}" for k in pair_names) + " |")


if __name__ == "__main__":
    main()
