"""Writes a scene file with the independent Python MCAP + ROS 2 writer (mcap, mcap-ros2-support),
so the Rust reader is tested against bytes it did not write.

usage: write_ros2_scene.py OUT.mcap
A 4x3 image: colour ramp, depth 0.5 m (one NaN), and object 1 in the mask's left half.
"""
import json
import struct
import sys

from mcap_ros2.writer import Writer

SEP = "=" * 80 + "\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
IMAGE = ("std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
         "uint32 step\nuint8[] data\n" + SEP + HEADER + SEP + TIME)
INFO = ("std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n"
        "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n"
        "sensor_msgs/RegionOfInterest roi\n" + SEP + HEADER + SEP + TIME + SEP +
        "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n")
TF = ("geometry_msgs/TransformStamped[] transforms\n" + SEP +
      "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\nTransform transform\n" +
      SEP + HEADER + SEP + TIME + SEP + "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n" +
      SEP + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n" +
      SEP + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n")

W, H = 4, 3
FRAME = "camera_color_optical_frame"


def header():
    return {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": FRAME}


def main(out):
    with open(out, "wb") as f:
        w = Writer(f)
        img = w.register_msgdef("sensor_msgs/msg/Image", IMAGE)
        info = w.register_msgdef("sensor_msgs/msg/CameraInfo", INFO)
        tf = w.register_msgdef("tf2_msgs/msg/TFMessage", TF)
        color = bytes((10 * i) % 256 for i in range(W * H * 3))
        depth = b"".join(struct.pack("<f", float("nan") if i == 0 else 0.5) for i in range(W * H))
        mask = b"".join(struct.pack("<H", 1 if (i % W) < W // 2 else 0) for i in range(W * H))
        for topic, enc, step, data in [
            ("/camera/color/image_raw", "rgb8", W * 3, color),
            ("/camera/aligned_depth_to_color/image_raw", "32FC1", W * 4, depth),
            ("/camera/instance_mask", "mono16", W * 2, mask),
        ]:
            w.write_message(topic, img, {"header": header(), "height": H, "width": W, "encoding": enc,
                                         "is_bigendian": 0, "step": step, "data": data})
        w.write_message("/camera/color/camera_info", info, {
            "header": header(), "height": H, "width": W, "distortion_model": "plumb_bob", "d": [0.0] * 5,
            "k": [3.0, 0, 2.0, 0, 3.0, 1.5, 0, 0, 1], "r": [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
            "p": [3.0, 0, 2.0, 0, 0, 3.0, 1.5, 0, 0, 0, 1, 0], "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}})
        w.write_message("/tf_static", tf, {"transforms": [{
            "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "table"}, "child_frame_id": FRAME,
            "transform": {"translation": {"x": 0.0, "y": -0.5, "z": 0.5},
                          "rotation": {"x": -0.9238795, "y": 0.0, "z": 0.0, "w": 0.3826834}}}]})
        # The JSON scene description through the plain MCAP writer underneath.
        raw = w._writer
        schema = raw.register_schema("sport_viz/SceneDescription", "jsonschema", b"{}")
        channel = raw.register_channel("/sport/scene", "json", schema)
        desc = {"format_version": 1, "name": "python-written", "table": {"size_m": [0.8, 0.6], "color_rgb": [170, 140, 100]},
                "objects": [{"id": 1, "asset_id": "proc/can", "label": "can", "category": "can", "synonyms": ["tin"],
                             "color_name": "red", "color_rgb": [200, 40, 40], "size_m": [0.066, 0.066, 0.12],
                             "shape": {"kind": "cylinder", "radius_m": 0.033, "height_m": 0.12},
                             "world_from_object": {"translation_m": [0.1, 0.0, 0.0], "rotation_xyzw": [0, 0, 0, 1]}}],
                "instructions": []}
        raw.add_message(channel, 0, json.dumps(desc).encode(), 0)
        w.finish()


if __name__ == "__main__":
    main(sys.argv[1])
