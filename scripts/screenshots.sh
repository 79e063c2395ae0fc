#!/usr/bin/env bash
# Regenerates the documents' pictures (recordings/screenshots/*.png): a run's default layout in the
# stock Rerun web viewer and the triage report, both in headless Chromium, and a density image.
# Needs Debian's chromium (apt-get install chromium) and Playwright (pip, into .venv).
set -euo pipefail
cd "$(dirname "$0")/.."
command -v chromium >/dev/null || { echo "install chromium first: apt-get install -y chromium" >&2; exit 2; }
.venv/bin/python -c "import playwright" 2>/dev/null || .venv/bin/pip install -q playwright
cargo build --release --locked
work=$(mktemp -d)
target/release/sport-viz scenes/demo.mcap --cmd "put the orange can to the left of the yellow bowl" \
  --samples 8 --steps 20 --save "$work/run.rrd"
target/release/sport-viz eval --instances 60 --triage "$work/triage" > /dev/null
.venv/bin/python scripts/screenshots.py "$work/run.rrd" "$work/triage" "$(command -v chromium)"
rm -rf "$work"
