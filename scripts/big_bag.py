"""Writes a long ROS 2 bag (.mcap, uncompressed, like `ros2 bag record` at 30 fps) by repeating a
scene file's camera messages (colour, registered depth, camera_info) FRAMES times: the input of the
huge-bag memory measurement in docs/reliability.md (scripts/memory_bounds.sh).

usage: big_bag.py SCENE.mcap OUT.mcap FRAMES
"""
import sys

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

KEEP = ["/camera/color/camera_info", "/camera/color/image_raw", "/camera/aligned_depth_to_color/image_raw"]

src, out, frames = sys.argv[1], sys.argv[2], int(sys.argv[3])
with open(src, "rb") as f:
    msgs = {ch.topic: (sc, ch, m.data) for sc, ch, m in make_reader(f).iter_messages() if ch.topic in KEEP}
missing = [t for t in KEEP if t not in msgs]
if missing:
    sys.exit(f"{src} lacks {missing}")
with open(out, "wb") as f:
    w = Writer(f, compression=CompressionType.NONE)
    w.start(profile="ros2", library="sport-viz big_bag.py")
    ids = {}
    for topic in KEEP:
        sc, ch, _ = msgs[topic]
        sid = w.register_schema(sc.name, sc.encoding, sc.data)
        ids[topic] = w.register_channel(topic, ch.message_encoding, sid)
    for i in range(frames):
        t = 1_700_000_000 * 10**9 + i * 33_333_333
        for topic in KEEP:
            w.add_message(ids[topic], log_time=t, data=msgs[topic][2], publish_time=t, sequence=i)
    w.finish()
