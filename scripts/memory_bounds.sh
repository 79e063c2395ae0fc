#!/usr/bin/env bash
# Measures what sport-viz does with inputs far larger than usual (docs/reliability.md): for each
# case, the outcome (exit status and the first line of any error), the peak resident memory
# (/usr/bin/time's maximum RSS) and the wall time. Writes its inputs under WORK (default
# /tmp/sport-viz-memory; the long bag needs about 3.3 GB of disk there) and prints one table.
# Needs a release build (cargo build --release) and the venv (.ci/setup). Not part of CI.
set -u
cd "$(dirname "$0")/.."
work=${WORK:-/tmp/sport-viz-memory}
mkdir -p "$work"
bin=target/release/sport-viz
py=.venv/bin/python
cmd="put the orange can on the blue plate"

# Inputs (made once).
[ -f "$work/tb.mcap" ] || tail -c +2 fuzz/regressions/scene_file/mcap-record-claiming-exabytes > "$work/tb.mcap"
[ -f "$work/depth16k.png" ] || $py - "$work" <<'EOF'
import struct, sys, zlib
from pathlib import Path
def png(path, w, h, bit_depth, color_type, bpp):
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    z = zlib.compressobj(9)
    row = b"\x00" + b"\x00" * (w * bpp)
    body = b"".join(z.compress(row) for _ in range(h)) + z.flush()
    Path(path).write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bit_depth, color_type, 0, 0, 0))
                           + chunk(b"IDAT", body) + chunk(b"IEND", b""))
d = Path(sys.argv[1])
png(d / "depth16k.png", 16384, 16384, 16, 0, 2)
png(d / "color16k.png", 16384, 16384, 8, 2, 3)
(d / "k16k.json").write_text('{"fx": 12000, "fy": 12000, "cx": 8192, "cy": 8192, "width": 16384, "height": 16384}')
EOF
[ -f "$work/objects5000.mcap" ] || $py scripts/hostile_scene.py scenes/demo.mcap "$work/objects5000.mcap" objects 5000
[ -f "$work/objects1000.mcap" ] || $py scripts/hostile_scene.py scenes/demo.mcap "$work/objects1000.mcap" objects 1000
[ -f "$work/instruction1mb.mcap" ] || $py scripts/hostile_scene.py scenes/demo.mcap "$work/instruction1mb.mcap" instruction 1000000
[ -f "$work/bag5.mcap" ] || $py scripts/big_bag.py scenes/demo.mcap "$work/bag5.mcap" 5
[ -f "$work/bag6000.mcap" ] || $py scripts/big_bag.py scenes/demo.mcap "$work/bag6000.mcap" 6000

measure() {
  local name=$1; shift
  local log="$work/$name.log"
  /usr/bin/time -o "$work/$name.time" -f "%M %e" "$@" > "$log" 2>&1
  local rc=$?
  read -r rss_kb secs < <(tail -1 "$work/$name.time")
  local what
  what=$(grep -m1 '^error:' "$log" | cut -c1-110)
  [ -z "$what" ] && what=$(grep -m1 '^verdict:' "$log" | cut -c1-110)
  printf '| %s | %s | %s MB | %s s | %s |\n' "$name" "$rc" "$((rss_kb / 1024))" "$secs" "${what:-ok}"
}

echo "| case | exit | peak RSS | wall | outcome |"
echo "|---|---|---|---|---|"
measure "mcap record claiming 4e17 bytes" $bin "$work/tb.mcap" --cmd "$cmd" --save "$work/out.rrd"
measure "16384x16384 colour + depth PNG" $bin scene import --color "$work/color16k.png" --depth "$work/depth16k.png" --intrinsics "$work/k16k.json" --out "$work/out.mcap"
measure "scene of 5,000 objects" $bin "$work/objects5000.mcap" --cmd "$cmd" --sampler region --save "$work/out.rrd"
measure "scene of 1,000 objects" $bin "$work/objects1000.mcap" --cmd "$cmd" --sampler region --save "$work/out.rrd"
measure "1 MB instruction (stored in the scene)" $bin "$work/instruction1mb.mcap" --instruction 0 --save "$work/out.rrd"
measure "bag of 5 frames ($(du -h "$work/bag5.mcap" | cut -f1))" $bin "$work/bag5.mcap" --cmd "$cmd" --sampler region --save "$work/out.rrd"
measure "bag of 6,000 frames ($(du -h "$work/bag6000.mcap" | cut -f1)), --at 150" $bin "$work/bag6000.mcap" --cmd "$cmd" --sampler region --at 150 --save "$work/out.rrd"
measure "--samples 1000000" $bin scenes/demo.mcap --cmd "$cmd" --samples 1000000 --save "$work/out.rrd"
measure "--samples 512 (200 steps)" $bin scenes/demo.mcap --cmd "$cmd" --samples 512 --save "$work/out.rrd"
measure "--samples 1 (200 steps)" $bin scenes/demo.mcap --cmd "$cmd" --save "$work/out.rrd"
