#!/usr/bin/env bash
# Reproduces the committed model (models/sport-minilm) from nothing: generates the 40K-instance
# training set, trains, exports and checks the ONNX graphs. Every stage resumes: run it again
# after an interruption and it goes on where it stopped (complete shards are kept, training
# resumes from $RUN/checkpoint.pt).
#
# The recipe, two stages (the model card's "Training" and its ablation and probe tables measure
# each lever): stage 1 is the recipe of 2026-12-14 (canonical scene frame, x0 prediction, EMA
# weights with decay 0.995, the training-only auxiliary relation loss x 0.1, the movable z
# absolute; Adam 3e-4 for 1,750 steps, then 1e-4 to 2,000); stage 2 goes on from stage 1's EMA
# weights for 750 steps at 1e-4 with the movable z as its height above the seen support
# (`--height above-support`, support.py), the lever that lifted "on top of" from 27% to 78% on
# the dev seed. (The same recipe from scratch for 5,000 steps was measured and is worse: model
# card, "Fine-tuning probes".) Since 2026-12-22 both stages also fine-tune the text encoder's
# top two layers (`--train-text-layers 2`, over cached states of the frozen lower four): held-out
# wording read as written went from 70.6 to 81.3% on the dev seed, training wording equal; the
# export ships that encoder as text_encoder.onnx (int8). About 50 minutes on the 2 cores
# (2026-12-22: data 1.5 min, text cache 2.5 min, stage 1 34 min, stage 2 13 min).
#
#   bash training/reproduce.sh                 # CPU, 2 threads (what made the committed model)
#   THREADS=16 bash training/reproduce.sh      # more cores
#   torchrun --nproc_per_node 4 -m sport_train.train ...   # several GPUs (see train.py)
#   OUT=runs/reproduced bash training/reproduce.sh          # check a reproduction, keep the committed model
#   EXTRA="--layers 6" STAGE1=runs/layers6-stage1 RUN=runs/layers6-stage2 OUT=runs/layers6-model \
#     bash training/reproduce.sh                            # the recipe with other training flags (a probe)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-data/train}
STAGE1=${STAGE1:-runs/sport-minilm-stage1}
RUN=${RUN:-runs/sport-minilm-stage2}
THREADS=${THREADS:-2}
EXTRA=${EXTRA:-}  # more training flags for both stages (capacity probes; empty: the committed recipe)
OUT=${OUT:-models/sport-minilm}
bash .ci/setup
cargo run --release -- gen --split train --instances 40000 --out "$DATA"
train() { (cd training && ../.venv/bin/python -m sport_train.train --data "../$DATA" --batch 64 --draws 8 \
  --threads "$THREADS" --train-text-layers 2 $EXTRA "$@"); }
train --out "../$STAGE1" --height absolute --steps 1750 --lr 3e-4
train --out "../$STAGE1" --height absolute --steps 2000 --lr 1e-4
# Stage 1's export only carries its weights to stage 2 (model.pt): its text encoder stays fp32
# (2026-12-22: the int8 check refused stage 1's encoder, worst-token cosine 0.978).
[ -s "$STAGE1/model/model.pt" ] || (cd training && ../.venv/bin/python -m sport_train.export \
  --checkpoint "../$STAGE1/checkpoint.pt" --out "../$STAGE1/model" --text-encoder fp32)
train --out "../$RUN" --height above-support --steps 750 --lr 1e-4 --init-from "../$STAGE1/model/model.pt"
# --guidance 1: the Rust sampler's default physics guidance (model card: with and without).
# --decode-height above-columns: the height decoded over each object's whole seen footprint
# (support.py; 2026-12-21, model card): the targets of --height above-support wherever an
# object's inside was seen, its rim where it was not (a basket's floor).
(cd training && ../.venv/bin/python -m sport_train.export --checkpoint "../$RUN/checkpoint.pt" \
  --out "../$OUT" --guidance 1 --decode-height above-columns)
cp "$RUN/log.jsonl" "$OUT/training-log.jsonl"
cp "$RUN/config.json" "$OUT/training-config.json"
cp "$STAGE1/log.jsonl" "$OUT/training-log-stage1.jsonl"
cp "$STAGE1/config.json" "$OUT/training-config-stage1.json"
echo "done: $OUT (evaluate with: cargo run --release -- eval --instances 1200 --model $OUT)"
