#!/usr/bin/env bash
# Fine-tuning probes from the committed model (models/sport-minilm/model.pt) on data from the
# current generator: each arm trains STEPS more steps at 1e-4 with its flags, is exported and is
# evaluated on the dev seed (99, never a reported seed) under the paper's protocol (one sample,
# DDPM, the command as written, no guidance), so an arm is chosen before anything is measured on
# the reported seed. Resumable: finished runs and evaluations are kept.
#
#   bash training/finetune.sh                       # arms "committed", "continue", "physics", 750 steps
#   ARMS=height bash training/finetune.sh           # z as the height above the seen support
#   ARMS=physics STEPS=500 bash training/finetune.sh
#   ARMS="height paraphrases" PHRASINGS="train held-out" bash training/finetune.sh  # the wording lever and its control
#   ARMS="committed stage2 roomy" DEV_SEEDS="99 100" DEFAULT=1 bash training/finetune.sh  # 2026-12-25: roomy goals and their control
#
#   ARMS="relative" DEV_SEEDS="99 100" DEFAULT=1 bash training/finetune.sh  # 2026-12-25: relative poses
#
# Arms "stage2", "roomy" and "relative" go on with the committed recipe's stage 2 flags (`--height
# above-support --train-text-layers 2`, exported with `--decode-height above-columns`), "roomy"
# on a dataset whose goals are the roomiest of 8 valid samples (`gen --roomiest-goal-of 8`),
# "relative" with `--relative-poses` (each other object's token reads the noisy movable pose in
# its own frame; zero-initialised, so it starts as the committed model).
# DEV_SEEDS: the dev seeds each arm is evaluated on (dev.json for 99, dev<seed>.json for others);
# DEFAULT=1 also evaluates the product's default sampler on seed 99 (dev-default.json).
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-data/train}
STEPS=${STEPS:-750}
THREADS=${THREADS:-2}
INSTANCES=${INSTANCES:-1200}
ARMS=${ARMS:-"committed continue physics"}
# Which wordings each arm is evaluated on: the training phrasings (dev.json), and with
# PHRASINGS="train held-out" the held-out ones too (dev-held-out.json; the wording lever).
PHRASINGS=${PHRASINGS:-train}
DEV_SEEDS=${DEV_SEEDS:-99}
DEFAULT=${DEFAULT:-0}
ROOMY=${ROOMY:-data/train-roomy}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$HOME/.cache/sport-viz-target}
BIN=$CARGO_TARGET_DIR/release/sport-viz
flags() {
  case "$1" in
    committed) echo "" ;;                                  # no training: the baseline
    continue) echo "--height absolute" ;;                  # the same recipe, more steps (the control)
    physics) echo "--height absolute --physics-loss 10 --physics-max-t 50" ;; # + the realism loss on x0
    height) echo "--height above-support" ;;               # z above the seen support (support.py)
    paraphrases) echo "--height above-support --paraphrases 2" ;; # + 2 rewordings per instruction (paraphrase.py)
    stage2) echo "--height above-support --train-text-layers 2" ;; # the committed stage 2, more steps (the control)
    roomy) echo "--height above-support --train-text-layers 2" ;;  # the same on roomy goals ($ROOMY)
    relative) echo "--height above-support --train-text-layers 2 --relative-poses" ;; # + the movable pose in each object's frame
    *) echo "unknown arm '$1'" >&2; exit 2 ;;
  esac
}
bash .ci/setup
cargo build --release --locked
"$BIN" gen --split train --instances 40000 --out "$DATA"   # keeps complete shards
[[ " $ARMS " == *" roomy "* ]] && "$BIN" gen --split train --instances 40000 --out "$ROOMY" --roomiest-goal-of 8
for arm in $ARMS; do
  run="runs/finetune-$arm"
  f=$(flags "$arm")
  model="$run/model"
  [ "$arm" = committed ] && model=models/sport-minilm
  data=$DATA; decode=()
  [ "$arm" = roomy ] && data=$ROOMY
  case "$arm" in stage2|roomy|relative) decode=(--decode-height above-columns) ;; esac
  mkdir -p "$run"
  if [ ! -s "$run/model/denoiser.onnx" ] && [ "$arm" != committed ]; then
    # shellcheck disable=SC2086
    (cd training && ../.venv/bin/python -m sport_train.train --data "../$data" --out "../$run" \
      --init-from ../models/sport-minilm/model.pt --steps "$STEPS" --batch 64 --draws 8 --lr 1e-4 \
      --threads "$THREADS" --no-progress $f)
    (cd training && ../.venv/bin/python -m sport_train.export \
      --checkpoint "../$run/checkpoint.pt" --out "../$run/model" --guidance 1 "${decode[@]}")
  fi
  for seed in $DEV_SEEDS; do
    for phrasing in $PHRASINGS; do
      report="$run/dev.json"
      [ "$seed" = 99 ] || report="$run/dev$seed.json"
      [ "$phrasing" = train ] || report="${report%.json}-$phrasing.json"
      if [ ! -s "$report" ]; then
        "$BIN" eval --instances "$INSTANCES" --seed "$seed" --phrasing "$phrasing" --model "$model" --text raw \
          --guidance 0 --samples 1 --steps 200 --report "$report.tmp" | head -14
        mv "$report.tmp" "$report"
      fi
    done
  done
  if [ "$DEFAULT" = 1 ] && [ ! -s "$run/dev-default.json" ]; then
    "$BIN" eval --instances "$INSTANCES" --seed 99 --model "$model" --report "$run/dev-default.json.tmp" | head -14
    mv "$run/dev-default.json.tmp" "$run/dev-default.json"
  fi
done
