"""Checks a sport-viz recording with the stock Rerun tools, not our code: `rerun rrd verify`
(the real CLI binary shipped in rerun-sdk) and the Python reader. Prints a JSON summary for the
Rust test to assert on; exits non-zero when the file does not verify.

usage: check_rrd.py FILE.rrd
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import rerun
from rerun.experimental import RrdReader


def rerun_cli():
    # The real binary (the venv/bin/rerun wrapper can leave it running when killed).
    return Path(rerun.__file__).resolve().parent.parent / "rerun_cli" / "rerun"


def first_text(store, entity):
    df = store.reader(index=None, contents=entity).to_pandas()
    col = f"{entity}:TextDocument:text"
    if col not in df.columns or df.empty:
        return None
    v = df.iloc[0][col]
    return str(v[0]) if hasattr(v, "__len__") and not isinstance(v, str) else str(v)


def main(path):
    env = dict(os.environ, RERUN_ANALYTICS="0")
    verify = subprocess.run([str(rerun_cli()), "rrd", "verify", path], capture_output=True, text=True, env=env, timeout=300)
    reader = RrdReader(path)
    store = reader.stream().collect()
    schema = store.schema()
    entities = sorted(str(e) for e in schema.entity_paths())
    timelines = sorted(str(i).split("timeline:")[-1].rstrip(")") for i in schema.index_columns())
    rows = {}
    for timeline, contents in [("sim_time", "/physics/objects/**"), ("candidate", "/world/sampler/candidate"),
                               ("denoise_step", "/world/denoise/0"), ("instance", "/triage/case")]:
        if timeline in timelines:
            rows[timeline] = int(store.reader(index=timeline, contents=contents).to_pandas().shape[0])
    blueprints = reader.blueprints()
    out = {
        "verify_rc": verify.returncode,
        "verify_output": (verify.stdout + verify.stderr)[-2000:],
        "entities": entities,
        "timelines": timelines,
        "rows": rows,
        "blueprints": len(list(blueprints)) if blueprints is not None else 0,
        "parse": first_text(store, "/parse"),
        "verdict": first_text(store, "/verdict"),
    }
    print(json.dumps(out))
    sys.exit(0 if verify.returncode == 0 else 1)


if __name__ == "__main__":
    main(sys.argv[1])
