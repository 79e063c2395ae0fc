#!/usr/bin/env bash
# The ablation table of the model card: every lever trained from scratch with the same steps on
# the same data with the same seed (batch 64 x 8), exported, and evaluated on the same 1,200
# unseen-object instances (`sport-viz eval --json`), then one table with exact McNemar tests
# against the baseline row. Resumable: finished runs and evaluations are kept.
#
# Two budgets (RECIPE):
# - one-stage (default): STEPS from scratch at Adam 3e-4, the lever arms of 2026-12-14, read as
#   written with EVAL_FLAGS (default `--text raw`), against the paper-faithful row;
# - final: the two stages of the recipe of 2026-12-18 (1,750 steps at 3e-4 and 250 at 1e-4 with
#   the absolute height, then 750 at 1e-4 above the seen support from stage 1's weights; the
#   text encoder frozen: since 2026-12-22 `reproduce.sh` adds `--train-text-layers 2`, which is
#   this recipe's arm text-top-2), with the arm's flag in both stages, evaluated on the paper's protocol
#   (seed 7000001, the command as written, no guidance, one sample) against the reproduction of
#   2026-12-18 (`reports/reproduction/2026-12-18-paper-protocol.json`, the same recipe with no
#   flag on the same data and instances). Each arm's report is kept in reports/ablation/.
#
#   bash training/ablate.sh                    # the lever arms, 500 steps each
#   ARMS="paper-faithful full" bash training/ablate.sh
#   RECIPE=final ARMS="free-references fraction-50" bash training/ablate.sh   # about 45 min an arm
#   STEPS=750 THREADS=1 bash training/ablate.sh
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-data/train}
RECIPE=${RECIPE:-one-stage}
STEPS=${STEPS:-500}
THREADS=${THREADS:-2}
INSTANCES=${INSTANCES:-1200}
ARMS=${ARMS:-"paper-faithful canonical canonical-x0 canonical-x0-ema full world-x0-ema-relation"}
# The model reads the command as written (the paper's setting), as when the first arms were
# measured, with the paper's sampler spelled out (one sample, 200-step DDPM), not the product's;
# `--text parsed` (the product's default) would hide how each lever copes with wording.
case "$RECIPE" in
  one-stage) EVAL_FLAGS=${EVAL_FLAGS:-"--text raw --samples 1 --steps 200"}; BASELINE=${BASELINE:-} ;;
  final) EVAL_FLAGS=${EVAL_FLAGS:-"--seed 7000001 --text raw --guidance 0 --samples 1 --steps 200"}
    BASELINE=${BASELINE:-reproduction=reports/reproduction/2026-12-18-paper-protocol.json} ;;
  *) echo "RECIPE is one-stage or final, not '$RECIPE'" >&2; exit 2 ;;
esac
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
    # Only the encoder's top K layers fine-tuned, over cached states of the frozen lower ones
    # (a step costs K of the six layers: BERT-train at about the frozen recipe's speed).
    text-top-[1-6]) echo "--train-text-layers ${1#text-top-}" ;;
    # The committed recipe (text-top-2) with the references noised too: the two levers that
    # raised pose accuracy at this budget, together.
    text-top-2-free-references) echo "--train-text-layers 2 --free-references" ;;
    fraction-50) echo "--fraction 0.5" ;;
    fraction-25) echo "--fraction 0.25" ;;
    fraction-10) echo "--fraction 0.1" ;;
    *) echo "unknown arm '$1'" >&2; exit 2 ;;
  esac
}
cargo build --release --locked
train() { # shellcheck disable=SC2086
  (cd training && ../.venv/bin/python -m sport_train.train --data "../$DATA" --batch 64 --draws 8 \
    --threads "$THREADS" "$@"); }
export_model() { (cd training && ../.venv/bin/python -m sport_train.export --checkpoint "../$1/checkpoint.pt" --out "../$2" "${@:3}"); }
reports=()
for arm in $ARMS; do
  f=$(flags "$arm")
  if [ "$RECIPE" = final ]; then
    run="runs/ablate-final-$arm"
    case " $f " in *" --height "*|*" --paper-faithful "*|*" --frame "*|*" --prediction "*)
      echo "arm '$arm' changes the recipe itself; RECIPE=final takes the paper's rows and support" >&2; exit 2 ;;
    esac
  else
    run="runs/ablate-$arm"
  fi
  if [ ! -s "$run/eval.json" ]; then
    if [ "$RECIPE" = final ]; then
      # shellcheck disable=SC2086
      train --out "../$run/stage1" --height absolute --steps 1750 --lr 3e-4 $f
      # shellcheck disable=SC2086
      train --out "../$run/stage1" --height absolute --steps 2000 --lr 1e-4 $f
      [ -s "$run/stage1/model/model.pt" ] || export_model "$run/stage1" "$run/stage1/model" --text-encoder fp32
      # shellcheck disable=SC2086
      train --out "../$run" --height above-support --steps 750 --lr 1e-4 \
        --init-from "../$run/stage1/model/model.pt" $f
    else
      # shellcheck disable=SC2086
      train --out "../$run" --steps "$STEPS" --lr 3e-4 $f
    fi
    # fp32: an arm that fine-tunes the text encoder is judged with the weights it learned, not
    # an int8 copy of them (the export's default, for the shipped model only).
    export_model "$run" "$run/model" --text-encoder fp32
    # shellcheck disable=SC2086
    target/release/sport-viz eval --instances "$INSTANCES" --model "$run/model" $EVAL_FLAGS --json > "$run/eval.json.tmp"
    mv "$run/eval.json.tmp" "$run/eval.json"
  fi
  if [ "$RECIPE" = final ]; then
    mkdir -p reports/ablation
    cp "$run/eval.json" "reports/ablation/final-$arm.json"
  fi
  reports+=("$arm=$run/eval.json")
done
against=()
if [ -n "$BASELINE" ]; then
  reports=("$BASELINE" "${reports[@]}")
  against=(--against "${BASELINE%%=*}")
else
  case " $ARMS " in *" paper-faithful "*) against=(--against paper-faithful) ;; esac
fi
# Relative paths are the repository's: the table is made from training/.
rel=()
for r in "${reports[@]}"; do rel+=("${r%%=*}=../${r#*=}"); done
(cd training && ../.venv/bin/python -m sport_train.ablation "${rel[@]}" "${against[@]}")
