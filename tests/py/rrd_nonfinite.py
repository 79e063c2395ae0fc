"""Lists the columns of a recording that hold NaN or infinity, read with the stock Rerun reader
(every entity, every timeline). Prints JSON: {"columns": N, "nonfinite": ["entity:Archetype:field", ...]}.

usage: rrd_nonfinite.py FILE.rrd
"""
import json
import sys

import numpy as np
from rerun.experimental import RrdReader


def floats(v):
    """Every float in a cell (scalars, lists, nested arrays); nothing for other types."""
    if v is None or isinstance(v, (str, bytes, bool)):
        return []
    if isinstance(v, (float, np.floating)):
        return [float(v)]
    if isinstance(v, (list, tuple, np.ndarray)):
        a = np.asarray(v, dtype=object).ravel() if not isinstance(v, np.ndarray) or v.dtype == object else v.ravel()
        if isinstance(a, np.ndarray) and a.dtype.kind == "f":
            return a.tolist()
        out = []
        for x in a:
            out.extend(floats(x))
        return out
    return []


store = RrdReader(sys.argv[1]).stream().collect()
schema = store.schema()
timelines = [str(i).split("timeline:")[-1].rstrip(")") for i in schema.index_columns()]
bad, seen = set(), set()
# Static data (index None), then each timeline's rows. Component columns only
# ("entity:Archetype:field"): an index column reads as NaN on rows logged on other timelines.
for index in [None] + timelines:
    df = store.reader(index=index, contents="/**").to_pandas()
    for col in (c for c in df.columns if ":" in str(c)):
        seen.add(str(col))
        values = []
        for cell in df[col]:
            values.extend(floats(cell))
        if any(not np.isfinite(x) for x in values):
            bad.add(str(col))
print(json.dumps({"columns": len(seen), "nonfinite": sorted(bad)}))
