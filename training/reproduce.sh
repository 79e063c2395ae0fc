#!/usr/bin/env bash
# Reproduces the committed model (models/sport-minilm) from nothing: generates the 40K-instance
# training set, trains, exports and checks the ONNX graphs. Every stage resumes: run it again
# after an interruption and it goes on where it stopped (complete shards are kept, training
# resumes from runs/sport-minilm/checkpoint.pt).
#
# The recipe (train.py's defaults; the model card's ablation table measures each lever):
# canonical scene frame, x0 prediction, EMA weights (decay 0.995), the training-only auxiliary
# relation loss (x 0.1); Adam at 3e-4 for WARMUP_STEPS, then 1e-4 to STEPS (a step schedule).
# The paper-faithful recipe is `--paper-faithful` (see training/ablate.sh).
#
#   bash training/reproduce.sh                 # CPU, 2 threads (what made the committed model)
#   THREADS=16 bash training/reproduce.sh      # more cores
#   torchrun --nproc_per_node 4 -m sport_train.train ...   # several GPUs (see train.py)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-data/train}
RUN=${RUN:-runs/sport-minilm}
WARMUP_STEPS=${WARMUP_STEPS:-1750}  # the committed model: 1,750 steps at lr 3e-4 ...
STEPS=${STEPS:-2000}                # ... then on to 2,000 at 1e-4
THREADS=${THREADS:-2}
bash .ci/setup
cargo run --release -- gen --split train --instances 40000 --out "$DATA"
(cd training && ../.venv/bin/python -m sport_train.train --data "../$DATA" --out "../$RUN" \
  --steps "$WARMUP_STEPS" --batch 64 --draws 8 --lr 3e-4 --threads "$THREADS")
(cd training && ../.venv/bin/python -m sport_train.train --data "../$DATA" --out "../$RUN" \
  --steps "$STEPS" --batch 64 --draws 8 --lr 1e-4 --threads "$THREADS")
# --guidance 1: the Rust sampler's default physics guidance (model card: with and without).
(cd training && ../.venv/bin/python -m sport_train.export --checkpoint "../$RUN/checkpoint.pt" \
  --out ../models/sport-minilm --guidance 1)
cp "$RUN/log.jsonl" models/sport-minilm/training-log.jsonl
cp "$RUN/config.json" models/sport-minilm/training-config.json
echo "done: models/sport-minilm (evaluate with: cargo run --release -- eval --instances 1200)"
