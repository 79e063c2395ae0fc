#!/usr/bin/env bash
# Fuzzes every reader of outside input for SECS seconds each (default 600) under the limits of
# the reliability issue: no input over 2 s (-timeout), no allocation over 2 GiB. Resumable: each
# run starts from and grows fuzz/corpus/<target>; findings land in fuzz/artifacts/<target>
# (fix them, copy the minimised input to fuzz/regressions/<target>/<bug-name>, rerun).
# Appends one line per target to fuzz/stats.tsv: date, target, seconds run, executions, exit
# status (0: no finding).
# Needs the nightly toolchain and `cargo install cargo-fuzz`; not part of CI (CI replays the
# corpora on stable: `fuzzing::tests`). Run it alone: it takes a core for SECS x 6.
set -u
cd "$(dirname "$0")"
secs=${1:-600}
targets=${TARGETS:-"scene_file bag rgbd instruction shard model_metadata"}
mkdir -p logs
for t in $targets; do
  log="logs/$t-$(date -u +%Y%m%dT%H%M%SZ).log"
  started=$(date +%s)
  cargo +nightly fuzz run -O "$t" "corpus/$t" -- \
    -max_total_time="$secs" -timeout=2 -rss_limit_mb=2048 -malloc_limit_mb=2048 \
    -print_final_stats=1 > "$log" 2>&1
  rc=$?
  execs=$(grep -o 'stat::number_of_executed_units: [0-9]*' "$log" | awk '{print $2}' | tail -1)
  printf '%s\t%s\t%s\t%s\t%s\n' "$(date -u +%F)" "$t" "$(( $(date +%s) - started ))" "${execs:-0}" "$rc" | tee -a stats.tsv
done
