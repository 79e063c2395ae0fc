"""Runs the stock `rerun rrd verify` (the real CLI binary shipped in rerun-sdk) on every .rrd in
a folder; prints the files that do not verify and exits non-zero if any. For the kill tests:
whatever a killed run left under a final name must be a whole recording.

usage: verify_rrds.py DIR
"""
import os
import subprocess
import sys
from pathlib import Path

import rerun

cli = Path(rerun.__file__).resolve().parent.parent / "rerun_cli" / "rerun"
env = dict(os.environ, RERUN_ANALYTICS="0")
files = sorted(Path(sys.argv[1]).glob("*.rrd"))
bad = []
for f in files:
    r = subprocess.run([str(cli), "rrd", "verify", str(f)], capture_output=True, text=True, env=env, timeout=300)
    if r.returncode != 0:
        bad.append(f"{f.name}: {(r.stdout + r.stderr).strip()[-400:]}")
print(f"{len(files)} recordings verified, {len(bad)} failed")
for b in bad:
    print(b)
sys.exit(1 if bad else 0)
