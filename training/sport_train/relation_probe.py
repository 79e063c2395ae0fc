"""Does the sentence encoder make a useful second opinion to the grammar on the relation?

Scores each hand-written instruction of `tests/data/instructions.tsv` against prototype
phrasings of the six relations (mean-pooled MiniLM states, cosine similarity to each relation's
mean prototype, object words replaced by "it" so only the relation wording counts) and prints
its accuracy beside the grammar's (the grammar's numbers come from `cargo test --test
parse_set`). A second opinion is worth keeping only if it is right where the grammar is not,
without doubting it where it is right.

    cd training && ../.venv/bin/python -m sport_train.relation_probe
    cd training && ../.venv/bin/python -m sport_train.relation_probe --fallback

`--fallback` measures it as a reader of last resort, asked only where the grammar found no
relation (`tests/data/parse-fallback-cases.tsv`): at each abstention margin, how many of the
grammar's first-run misses it would have rescued, how many it would have got wrong, and on how
many commands that must be refused it would have placed anyway.
"""
import sys
import re
from pathlib import Path

import numpy as np

from .data import RELATIONS
from .text import TextEncoder

PROTOTYPES = {
    "left_of": ["put it to the left of it", "put it on the left side of it", "place it left of it"],
    "right_of": ["put it to the right of it", "put it on the right side of it", "place it right of it"],
    "in_front_of": ["put it in front of it", "place it at the front of it", "put it before it"],
    "behind": ["put it behind it", "place it at the back of it", "put it in back of it"],
    "on_top_of": ["put it on top of it", "place it onto it", "put it on it"],
    "between": ["put it between it and it", "place it in between it and it"],
}
OBJECT_WORDS = {
    "mug", "cup", "coffee", "bowl", "plate", "dish", "juice", "carton", "box", "popcorn", "bag",
    "cheese", "block", "chips", "spicy", "crisps", "bottle", "water", "red", "blue", "white",
    "orange", "yellow", "green", "the",
}


def masked(text):
    words = re.findall(r"[a-z']+", text.lower())
    return " ".join("it" if w in OBJECT_WORDS else w for w in words)


def embed(enc, sentences):
    hidden, mask = enc.encode(sentences)
    v = hidden.sum(1) / np.maximum(mask.sum(1, keepdims=True), 1)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def fallback(enc, protos):
    path = Path(__file__).resolve().parents[2] / "tests" / "data" / "parse-fallback-cases.tsv"
    rows = [l.split("\t") for l in path.read_text().splitlines() if l and not l.startswith("#")]
    sims = embed(enc, [masked(r[3]) for r in rows]) @ protos.T
    top2 = np.sort(sims, 1)
    margin = top2[:, -1] - top2[:, -2]
    pred = [RELATIONS[i] for i in sims.argmax(1)]
    rescue = [i for i, r in enumerate(rows) if r[2] == "rescue"]
    refuse = [i for i, r in enumerate(rows) if r[2] == "refuse"]
    print(f"{len(rescue)} first-run misses to rescue, {len(refuse)} commands to refuse")
    print("| abstain below margin | rescued | wrong on a miss | placed where it must refuse |")
    print("|---|---|---|---|")
    for th in [0.0, 0.02, 0.05, 0.1, 0.15, 0.2]:
        answered = [i for i in range(len(rows)) if margin[i] >= th]
        ok = sum(1 for i in answered if i in rescue and pred[i] == rows[i][4].strip())
        bad = sum(1 for i in answered if i in rescue and pred[i] != rows[i][4].strip())
        placed = sum(1 for i in answered if i in refuse)
        print(f"| {th:.2f} | {ok} / {len(rescue)} | {bad} | {placed} / {len(refuse)} |")
    for i, r in enumerate(rows):
        print(f"  {r[2]}: {r[3]!r}: {pred[i]} (margin {margin[i]:.3f}; want {r[4].strip()})")


def main():
    enc = TextEncoder(threads=2)
    protos = np.stack([embed(enc, PROTOTYPES[r]).mean(0) for r in RELATIONS])
    protos /= np.linalg.norm(protos, axis=1, keepdims=True)
    if "--fallback" in sys.argv[1:]:
        fallback(enc, protos)
        return
    path = Path(__file__).resolve().parents[2] / "tests" / "data" / "instructions.tsv"
    rows = [
        line.split("\t")
        for line in path.read_text().splitlines()
        if line and not line.startswith("#")
    ]
    rows = [r for r in rows if r[3].strip() != "ambiguous"]
    texts = [masked(r[0]) for r in rows]
    sims = embed(enc, texts) @ protos.T
    pred = [RELATIONS[i] for i in sims.argmax(1)]
    right = sum(p == r[3].strip() for p, r in zip(pred, rows))
    top2 = np.sort(sims, 1)
    margin = top2[:, -1] - top2[:, -2]
    print(f"MiniLM nearest-prototype relation: {right} of {len(rows)} right ({100 * right / len(rows):.1f}%)")
    print(f"median margin between the best two relations: {np.median(margin):.3f}")
    wrong = [(r[0], r[3].strip(), p) for p, r in zip(pred, rows) if p != r[3].strip()]
    for text, want, got in wrong[:15]:
        print(f"  {text!r}: expected {want}, MiniLM says {got}")


if __name__ == "__main__":
    main()
