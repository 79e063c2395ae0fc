#!/usr/bin/env bash
# The ablation table of the model card: every lever trained from scratch for the same steps on
# the same data with the same seed (batch 64 x 8, Adam 3e-4), exported, and evaluated on the same
# 1,200 unseen-object instances (`sport-viz eval --json`), then one table with exact McNemar
# tests against the paper-faithful row. Resumable: finished runs and evaluations are kept.
#
#   bash training/ablate.sh                    # the lever arms, 500 steps each
#   ARMS="paper-faithful full" bash training/ablate.sh
#   ARMS="support free-references train-text-encoder fraction-50 fraction-25 fraction-10" \
#     STEPS=5000 bash training/ablate.sh       # the paper's ablation rows at the final budget
#   STEPS=750 THREADS=1 bash training/ablate.sh
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-data/train}
STEPS=${STEPS:-500}
THREADS=${THREADS:-2}
INSTANCES=${INSTANCES:-1200}
ARMS=${ARMS:-"paper-faithful canonical canonical-x0 canonical-x0-ema full world-x0-ema-relation"}
# The model reads the command as written (the paper's setting), as when the first arms were
# measured; `--text parsed` (the product's default) would hide how each lever copes with wording.
EVAL_FLAGS=${EVAL_FLAGS:-"--text raw"}
flags() {
  case "$1" in
    paper-faithful) echo "--paper-faithful" ;;                      # world frame, epsilon, no EMA, no aux loss, absolute z
    canonical) echo "--frame canonical --prediction eps --ema-decay 0 --relation-loss 0 --height absolute" ;;
    canonical-x0) echo "--frame canonical --prediction x0 --ema-decay 0 --relation-loss 0 --height absolute" ;;
    canonical-x0-ema) echo "--frame canonical --prediction x0 --relation-loss 0 --height absolute" ;;
    full) echo "--height absolute" ;;                                # the recipe before the height target
    world-x0-ema-relation) echo "--frame world --height absolute" ;; # that recipe without the frame
    support) echo "" ;;                                              # today's recipe (train.py defaults)
    # The paper's own ablation rows, on today's recipe:
    free-references) echo "--free-references" ;;                    # "Poses-train": references noised too
    train-text-encoder) echo "--train-text-encoder" ;;              # "BERT-train": the text encoder fine-tuned
    fraction-50) echo "--fraction 0.5" ;;
    fraction-25) echo "--fraction 0.25" ;;
    fraction-10) echo "--fraction 0.1" ;;
    *) echo "unknown arm '$1'" >&2; exit 2 ;;
  esac
}
cargo build --release --locked
reports=()
for arm in $ARMS; do
  run="runs/ablate-$arm"
  f=$(flags "$arm")
  if [ ! -s "$run/eval.json" ]; then
    # shellcheck disable=SC2086
    (cd training && ../.venv/bin/python -m sport_train.train --data "../$DATA" --out "../$run" \
      --steps "$STEPS" --batch 64 --draws 8 --lr 3e-4 --threads "$THREADS" $f)
    (cd training && ../.venv/bin/python -m sport_train.export \
      --checkpoint "../$run/checkpoint.pt" --out "../$run/model")
    # shellcheck disable=SC2086
    target/release/sport-viz eval --instances "$INSTANCES" --model "$run/model" $EVAL_FLAGS --json > "$run/eval.json.tmp"
    mv "$run/eval.json.tmp" "$run/eval.json"
  fi
  reports+=("$arm=$run/eval.json")
done
against=()
case " $ARMS " in *" paper-faithful "*) against=(--against paper-faithful) ;; esac
(cd training && ../.venv/bin/python -m sport_train.ablation "${reports[@]/=/=../}" "${against[@]}")
