"""Decodes a scene file written by sport-viz with the independent Python ROS 2 decoder and prints
what it found as JSON, so the Rust test can compare it with the scene it wrote.

usage: read_ros2_scene.py SCENE.mcap
"""
import json
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main(path):
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        factory = DecoderFactory()
        for schema, channel, message in reader.iter_messages():
            t = channel.topic
            decoded = None
            if channel.message_encoding == "cdr":
                decoded = factory.decoder_for(channel.message_encoding, schema)(message.data)
            if channel.message_encoding == "json":
                out[t] = {"schema": schema.name, "schema_encoding": schema.encoding,
                          "objects": len(json.loads(message.data)["objects"])}
            elif schema.name == "sensor_msgs/msg/Image":
                entry = {"schema": schema.name, "width": decoded.width, "height": decoded.height,
                         "encoding": decoded.encoding, "step": decoded.step, "bytes": len(decoded.data),
                         "frame_id": decoded.header.frame_id}
                if decoded.encoding == "32FC1":
                    vals = struct.unpack("<%df" % (decoded.width * decoded.height), bytes(decoded.data))
                    entry["centre"] = vals[(decoded.height // 2) * decoded.width + decoded.width // 2]
                    entry["nan_count"] = sum(1 for v in vals if v != v)
                elif decoded.encoding == "mono16":
                    vals = struct.unpack("<%dH" % (decoded.width * decoded.height), bytes(decoded.data))
                    entry["ids"] = sorted(set(vals))
                else:
                    entry["first"] = list(bytes(decoded.data[:3]))
                out[t] = entry
            elif schema.name == "sensor_msgs/msg/CameraInfo":
                out[t] = {"schema": schema.name, "k": list(decoded.k), "width": decoded.width, "height": decoded.height}
            elif schema.name == "tf2_msgs/msg/TFMessage":
                tr = decoded.transforms[0]
                out[t] = {"schema": schema.name, "parent": tr.header.frame_id, "child": tr.child_frame_id,
                          "translation": [tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z]}
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
