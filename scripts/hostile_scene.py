"""Copies a scene file, made hostile: `objects N` adds small cubes in a grid beyond the table's
objects until it holds N (the table grows to hold them); `instruction N` makes instruction 0 a
sentence padded to N bytes; `nan-pose N`, `zero-size N` and `point-mesh N` give object N a NaN
position, a zero-height box or a mesh whose vertices are all one point. Inputs of the memory
measurements in docs/reliability.md (scripts/memory_bounds.sh) and of tests/hostile.rs;
the camera images are kept as they are.

usage: hostile_scene.py SCENE.mcap OUT.mcap objects|instruction|nan-pose|zero-size|point-mesh N
"""
import json
import math
import sys

from mcap.reader import make_reader
from mcap.writer import Writer

src, out, what, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
with open(src, "rb") as f:
    records = [(sc, ch, m) for sc, ch, m in make_reader(f).iter_messages()]
with open(out, "wb") as f:
    w = Writer(f)
    w.start()
    ids = {}
    for sc, ch, m in records:
        if ch.topic not in ids:
            sid = w.register_schema(sc.name, sc.encoding, sc.data) if sc else 0
            ids[ch.topic] = w.register_channel(ch.topic, ch.message_encoding, sid)
        data = m.data
        if ch.topic == "/sport/scene" and what == "instruction":
            d = json.loads(data)
            text = d["instructions"][0]["text"]
            d["instructions"][0]["text"] = (text + " " + "very " * n)[:n]
            data = json.dumps(d).encode()
        elif ch.topic == "/sport/scene" and what in ("nan-pose", "zero-size", "point-mesh"):
            d = json.loads(data)
            o = next(o for o in d["objects"] if o["id"] == n)
            if what == "nan-pose":
                o["world_from_object"]["translation_m"][0] = float("nan")
            elif what == "zero-size":
                o["shape"] = {"kind": "box", "size_m": [0.05, 0.05, 0.0]}
            else:
                o["shape"] = {"kind": "mesh", "vertices_m": [[0.01, 0.02, 0.0]] * 4,
                              "triangles": [[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]}
            # Python writes NaN as the token NaN, which is not JSON: what another tool might do.
            data = json.dumps(d).encode()
        elif ch.topic == "/sport/scene":
            d = json.loads(data)
            have = len(d["objects"])
            side = math.ceil(math.sqrt(n - have))
            pitch = 0.06
            for k in range(n - have):
                i, j = divmod(k, side)
                d["objects"].append({
                    "id": 1000 + k, "asset_id": "cube", "label": f"cube {k}", "category": "block",
                    "color_name": "grey", "color_rgb": [128, 128, 128], "size_m": [0.03, 0.03, 0.03],
                    "shape": {"kind": "box", "size_m": [0.03, 0.03, 0.03]},
                    "world_from_object": {"translation_m": [0.6 + i * pitch, -side * pitch / 2 + j * pitch, 0.0],
                                          "rotation_xyzw": [0.0, 0.0, 0.0, 1.0]}})
            d["table"]["size_m"] = [1.4 + 2 * side * pitch, max(d["table"]["size_m"][1], side * pitch + 0.2)]
            data = json.dumps(d).encode()
        w.add_message(ids[ch.topic], log_time=m.log_time, data=data, publish_time=m.publish_time, sequence=m.sequence)
    w.finish()
