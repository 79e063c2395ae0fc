"""Opens a scene file with Rerun's own MCAP importer (`rerun mcap convert`, the code behind
`rerun scene.mcap`) and prints, per entity, the archetype columns Rerun made of it, as JSON.

usage: rerun_reads_scene.py SCENE.mcap OUT.rrd
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import rerun
from rerun.experimental import RrdReader


def main(scene, out):
    cli = Path(rerun.__file__).resolve().parent.parent / "rerun_cli" / "rerun"
    env = dict(os.environ, RERUN_ANALYTICS="0")
    subprocess.run([str(cli), "mcap", "convert", scene, "-o", out], check=True, capture_output=True, env=env, timeout=300)
    schema = RrdReader(out).stream().collect().schema()
    columns = {}
    for name in schema.column_names():
        if ":" in name and name.startswith("/"):
            entity, rest = name.split(":", 1)
            columns.setdefault(entity, []).append(rest)
    print(json.dumps(columns))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
