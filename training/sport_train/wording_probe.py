"""How much of a held-out phrasing's relation the frozen text encoder's states carry at all.

The denoiser reads the command only through the frozen MiniLM token states. A linear readout
trained on the training phrasings and tested on the held-out ones is a guide (not a proof: the
denoiser is not linear) to what a text path on those states can read from wording it never saw:

- `tokens`: the relation's logit is the max over the sentence's tokens of one linear map of the
  token states (what a single attention readout could pick out: one word decides);
- `pooled`: one linear map of the mean-pooled, normalised sentence embedding (the
  sentence-transformers reading of MiniLM).

Both are fitted on the instructions of one `sport-viz eval --json` report with training phrasings
(optionally widened with the training-only rewordings of `paraphrase.py`) and scored on a report
of held-out phrasings of the same split; deterministic (seed 0, full-batch Adam).

    cd training && ../.venv/bin/python -m sport_train.wording_probe
    cd training && ../.venv/bin/python -m sport_train.wording_probe --paraphrases 2
"""
import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from .data import RELATIONS
from .paraphrase import generator_relation_phrases, paraphrases, phrase_pattern

ROOT = Path(__file__).resolve().parents[2]


def read_report(path):
    """-> (instructions, relations) of an `eval --json` report."""
    try:
        results = json.loads(Path(path).read_text())["results"]
        return [r["instruction"] for r in results], [r["relation"] for r in results]
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"{path}: cannot read an eval --json report's results ({e})")


def fit_readout(features, mask, labels, classes, steps=400, lr=1e-2, weight_decay=1e-3, seed=0):
    """A linear readout of token features: the logit of each class is the max over the unmasked
    tokens of one linear map (mask=None: features are one vector per sentence). Returns a
    function features, mask -> predicted class index."""
    g = torch.Generator().manual_seed(seed)
    dim = features.shape[-1]
    # Standardised on the training set's real tokens, so one learning rate fits both readouts.
    rows = features.reshape(-1, dim) if mask is None else features[mask > 0]
    mean, std = rows.mean(0), rows.std(0).clamp(min=1e-6)
    w = (torch.randn(dim, classes, generator=g) * 0.01).requires_grad_()
    b = torch.zeros(classes, requires_grad=True)

    def logits(x, m):
        z = ((x - mean) / std) @ w + b
        if m is None:
            return z
        return z.masked_fill(m[..., None] == 0, -1e9).max(1).values

    opt = torch.optim.Adam([w, b], lr=lr)
    y = torch.as_tensor(labels)
    for _ in range(steps):
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(logits(features, mask), y) + weight_decay * (w**2).sum()
        loss.backward()
        opt.step()

    def predict(x, m):
        with torch.no_grad():
            return logits(x, m).argmax(-1)

    return predict


def encode(encoder, sentences, batch=128):
    """-> token states (N, L, 384) and mask (N, L) as float32 tensors, L the longest."""
    hs, ms = [], []
    for s in range(0, len(sentences), batch):
        h, m = encoder.encode(sentences[s : s + batch])
        hs.append(h.astype(np.float32))
        ms.append(m.astype(np.float32))
    width = max(h.shape[1] for h in hs)
    hidden = np.zeros((len(sentences), width, hs[0].shape[2]), dtype=np.float32)
    mask = np.zeros((len(sentences), width), dtype=np.float32)
    row = 0
    for h, m in zip(hs, ms):
        hidden[row : row + len(h), : h.shape[1]] = h
        mask[row : row + len(m), : m.shape[1]] = m
        row += len(h)
    return torch.from_numpy(hidden), torch.from_numpy(mask)


def pooled(hidden, mask):
    v = (hidden * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp(min=1)
    return v / v.norm(dim=1, keepdim=True).clamp(min=1e-9)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--train", default=str(ROOT / "reports/table1/paper-protocol.json"),
                   help="eval --json report with training phrasings (the readout's training set)")
    p.add_argument("--held-out", default=str(ROOT / "reports/table1/held-out-paper-protocol.json"),
                   help="eval --json report with held-out phrasings of the same split")
    p.add_argument("--paraphrases", type=int, default=0,
                   help="add K training-only rewordings of each training instruction (paraphrase.py)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    from .text import TextEncoder

    tr_s, tr_r = read_report(args.train)
    ho_s, ho_r = read_report(args.held_out)
    if args.paraphrases:
        extra = paraphrases(tr_s, tr_r, args.paraphrases, seed=0)
        for k in range(args.paraphrases):
            tr_s = tr_s + [e[k] for e in extra]
        tr_r = tr_r * (args.paraphrases + 1)
    y_tr = [RELATIONS.index(r) for r in tr_r]
    y_ho = torch.tensor([RELATIONS.index(r) for r in ho_r])
    enc = TextEncoder(threads=args.threads)
    h_tr, m_tr = encode(enc, tr_s)
    h_ho, m_ho = encode(enc, ho_s)
    phrases = generator_relation_phrases("HeldOut")
    print(f"readout fitted on {len(tr_s)} training-phrasing instructions ({args.paraphrases} rewordings each), "
          f"scored on {len(ho_s)} held-out ones")
    for name, (x_tr, mk_tr, x_ho, mk_ho) in {
        "tokens": (h_tr, m_tr, h_ho, m_ho),
        "pooled": (pooled(h_tr, m_tr), None, pooled(h_ho, m_ho), None),
    }.items():
        predict = fit_readout(x_tr, mk_tr, y_tr, len(RELATIONS))
        train_acc = (predict(x_tr, mk_tr) == torch.tensor(y_tr)).float().mean().item()
        pred = predict(x_ho, mk_ho)
        print(f"\n{name}: training phrasings {100 * train_acc:.1f}%, held-out "
              f"{100 * (pred == y_ho).float().mean().item():.1f}%")
        for i, rel in enumerate(RELATIONS):
            sel = y_ho == i
            if not bool(sel.any()):
                continue
            words = []
            for phrase in phrases.get(rel, []):
                found = phrase_pattern(phrase)
                idx = [j for j in range(len(ho_s)) if bool(sel[j]) and found.search(ho_s[j])]
                if idx:
                    got = Counter(RELATIONS[int(pred[j])] for j in idx)
                    words.append(f"'{phrase}' {100 * got[rel] / len(idx):.0f}% of {len(idx)}"
                                 f" (else {', '.join(f'{k} {v}' for k, v in got.most_common() if k != rel) or '-'})")
            acc = (pred[sel] == i).float().mean().item()
            print(f"  {rel:12s} {100 * acc:5.1f}%  " + "; ".join(words))


if __name__ == "__main__":
    main()
