#!/usr/bin/env bash
# The point-encoder comparison of the model card: PointNet vs Point Cloud Transformer, trained
# from scratch on the same data with the same seed, schedule and number of steps (only
# --point-encoder differs), then the held-out validation loss (in each run's log.jsonl) and
# Table 1 on unseen objects. Resumable like any training run.
#
#   bash training/compare-point-encoders.sh          # 750 steps each (what the card reports)
#   STEPS=3000 bash training/compare-point-encoders.sh
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-data/train}
STEPS=${STEPS:-750}
THREADS=${THREADS:-2}
INSTANCES=${INSTANCES:-1200}
for enc in pointnet pct; do
  run="runs/compare-$enc"
  (cd training && ../.venv/bin/python -m sport_train.train --data "../$DATA" --out "../$run" \
    --steps "$STEPS" --batch 64 --draws 8 --lr 3e-4 --threads "$THREADS" --point-encoder "$enc")
  (cd training && ../.venv/bin/python -m sport_train.export --checkpoint "../$run/checkpoint.pt" \
    --out "../$run/model")
done
(cd training && ../.venv/bin/python -m sport_train.bench --data "../$DATA" --threads "$THREADS" --steps 11)
for enc in pointnet pct; do
  echo "== $enc: validation loss"
  grep val_loss "runs/compare-$enc/log.jsonl"
  echo "== $enc: Table 1 on unseen objects"
  cargo run --release -- eval --instances "$INSTANCES" --model "runs/compare-$enc/model"
done
