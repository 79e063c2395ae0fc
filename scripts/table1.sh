#!/usr/bin/env bash
# Measures every Table 1 row into reports/table1/<row>.json (resumable: a row whose report
# exists is skipped; delete it to measure again), then regenerates the tables in README.md and
# the model card from the reports. Reported seed: 7000001 (fixed before measuring; choose
# settings on the dev seed 99, never here; one row checks a seed nobody evaluated before,
# 20261217). About 20 minutes on 2 cores.
#
#   bash scripts/table1.sh            every row
#   bash scripts/table1.sh default    only the named rows
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$HOME/.cache/sport-viz-target}
BIN=${SPORT_VIZ:-$CARGO_TARGET_DIR/release/sport-viz}
N=${INSTANCES:-1200}
SEED=7000001
OUT=reports/table1
mkdir -p "$OUT"
# The paper's sampler spelled out: the product's default is 8 samples of 10-step DPM-Solver++.
paper=(--text raw --guidance 0 --samples 1 --steps 200)
# The model committed before 2026-12-15, for the comparison rows: taken from git.
PREVIOUS_COMMIT=620060d
PREVIOUS=runs/previous-model
if [ ! -s "$PREVIOUS/denoiser.onnx" ]; then
  mkdir -p "$PREVIOUS.tmp"
  git archive "$PREVIOUS_COMMIT" models/sport-minilm | tar -x -C "$PREVIOUS.tmp" --strip-components=2
  rm -rf "$PREVIOUS" && mv "$PREVIOUS.tmp" "$PREVIOUS"
fi
# The model committed until 2026-12-22 (text encoder frozen), for its comparison rows.
FROZEN_COMMIT=0bb7dd1
FROZEN=runs/frozen-encoder-model
if [ ! -s "$FROZEN/denoiser.onnx" ]; then
  mkdir -p "$FROZEN.tmp"
  git archive "$FROZEN_COMMIT" models/sport-minilm | tar -x -C "$FROZEN.tmp" --strip-components=2
  rm -rf "$FROZEN" && mv "$FROZEN.tmp" "$FROZEN"
fi
declare -A ROWS=(
  [paper-protocol]="${paper[*]}"
  [paper-protocol-segmented]="${paper[*]} --masks segmented"
  [novel-paper-protocol]="${paper[*]} --categories novel"
  [default]=""
  [default-without-room-seek]="--seek-room-mm 0"
  [default-without-nudges]="--nudge-mm 0"
  [default-rules-before-2026-12-22]="--planar-height seen --object-clearance-mm 1 --prefer-room-mm 0 --nudge-mm 0 --seek-room-mm 0"
  [novel-default]="--categories novel"
  [default-oracle-parse]="--oracle-parse"
  [default-oracle-geometry]="--oracle-geometry"
  [paper-protocol-oracle-frames]="${paper[*]} --oracle-frames"
  [held-out]="--phrasing held-out"
  [held-out-raw]="--phrasing held-out --text raw"
  [held-out-paper-protocol]="${paper[*]} --phrasing held-out"
  [paper-protocol-fresh-seed]="${paper[*]} --seed 20261217"
  [one-sample-ddpm]="--samples 1 --steps 200"
  [previous-model-paper-protocol]="${paper[*]} --model $PREVIOUS"
  [previous-model-default]="--model $PREVIOUS"
  [frozen-encoder-paper-protocol]="${paper[*]} --model $FROZEN"
  [frozen-encoder-held-out-paper-protocol]="${paper[*]} --phrasing held-out --model $FROZEN"
  [frozen-encoder-default]="--model $FROZEN"
  [region]="--sampler region"
)
ORDER=(paper-protocol default default-without-room-seek default-without-nudges default-rules-before-2026-12-22 paper-protocol-segmented novel-paper-protocol default-oracle-geometry default-oracle-parse paper-protocol-oracle-frames novel-default held-out held-out-raw held-out-paper-protocol paper-protocol-fresh-seed one-sample-ddpm previous-model-paper-protocol previous-model-default frozen-encoder-paper-protocol frozen-encoder-held-out-paper-protocol frozen-encoder-default region)
[ $# -gt 0 ] && ORDER=("$@")
for row in "${ORDER[@]}"; do
  [ -n "${ROWS[$row]+x}" ] || { echo "unknown row: $row (rows: ${!ROWS[*]})" >&2; exit 2; }
  if [ -f "$OUT/$row.json" ]; then
    echo "$row: kept (delete $OUT/$row.json to measure again)"
    continue
  fi
  echo "$row: measuring"
  args=${ROWS[$row]}
  # A row may name its own seed; every other row is on the reported seed.
  [[ " $args " == *" --seed "* ]] || args="--seed $SEED $args"
  # shellcheck disable=SC2086
  "$BIN" eval --instances "$N" $args --report "$OUT/$row.json" | head -20
done
"$BIN" table1
