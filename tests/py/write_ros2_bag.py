"""Writes a ROS 2 bag (.mcap) as `ros2 bag record` would, with the independent Python MCAP +
ROS 2 writer, from a raw captured frame (tests/capture.rs).

usage: write_ros2_bag.py FRAME_DIR OUT.mcap VARIANT
FRAME_DIR holds rgb.raw (rgb8), depth_mm.raw (uint16 little-endian) and cam.json (width, height,
fx, fy, cx, cy, d = plumb_bob k1 k2 p1 p2 k3). VARIANT: realsense (raw Image bgr8 + 16UC1,
RealSense topic names, three frames), kinect (CompressedImage PNG colour, Azure Kinect names,
rational_polynomial), ambiguous (two unnamed colour streams), no-images (camera_info only).
"""
import json
import struct
import sys
import zlib
from pathlib import Path

from mcap_ros2.writer import Writer

SEP = "=" * 80 + "\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
IMAGE = ("std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
         "uint32 step\nuint8[] data\n" + SEP + HEADER + SEP + TIME)
COMPRESSED = "std_msgs/Header header\nstring format\nuint8[] data\n" + SEP + HEADER + SEP + TIME
INFO = ("std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n"
        "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n"
        "sensor_msgs/RegionOfInterest roi\n" + SEP + HEADER + SEP + TIME + SEP +
        "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n")


def png_rgb(w, h, rgb):
    raw = b"".join(b"\x00" + rgb[y * w * 3:(y + 1) * w * 3] for y in range(h))
    chunk = lambda kind, data: struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def main(frame_dir, out, variant):
    d = Path(frame_dir)
    cam = json.loads((d / "cam.json").read_text())
    w, h = cam["width"], cam["height"]
    rgb = (d / "rgb.raw").read_bytes()
    depth = (d / "depth_mm.raw").read_bytes()
    bgr = bytes(b for i in range(0, len(rgb), 3) for b in (rgb[i + 2], rgb[i + 1], rgb[i]))
    k = [cam["fx"], 0, cam["cx"], 0, cam["fy"], cam["cy"], 0, 0, 1]
    p = [cam["fx"], 0, cam["cx"], 0, 0, cam["fy"], cam["cy"], 0, 0, 0, 1, 0]
    model, dist = ("plumb_bob", cam["d"]) if variant != "kinect" else ("rational_polynomial", cam["d"] + [0.0, 0.0, 0.0])
    with open(out, "wb") as f:
        wr = Writer(f)
        img = wr.register_msgdef("sensor_msgs/msg/Image", IMAGE)
        comp = wr.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED)
        info = wr.register_msgdef("sensor_msgs/msg/CameraInfo", INFO)
        prefix = {"realsense": "/camera/camera/", "kinect": "/", "ambiguous": "/", "no-images": "/camera/camera/"}[variant]
        frames = 3 if variant == "realsense" else 1
        for i in range(frames):
            t = 1_700_000_000 * 10**9 + i * 500_000_000
            hdr = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "camera_color_optical_frame"}
            info_topic = prefix + ("rgb/camera_info" if variant == "kinect" else "color/camera_info")
            wr.write_message(info_topic, info, {
                "header": hdr, "height": h, "width": w, "distortion_model": model, "d": dist, "k": k,
                "r": [1.0, 0, 0, 0, 1, 0, 0, 0, 1], "p": p, "binning_x": 0, "binning_y": 0,
                "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}},
                log_time=t, publish_time=t)
            if variant == "no-images":
                continue
            depth_msg = {"header": hdr, "height": h, "width": w, "encoding": "16UC1", "is_bigendian": 0,
                         "step": w * 2, "data": depth}
            color_msg = {"header": hdr, "height": h, "width": w, "encoding": "bgr8", "is_bigendian": 0,
                         "step": w * 3, "data": bgr}
            if variant == "realsense":
                wr.write_message(prefix + "color/image_raw", img, color_msg, log_time=t, publish_time=t)
                wr.write_message(prefix + "aligned_depth_to_color/image_raw", img, depth_msg, log_time=t, publish_time=t)
                wr.write_message(prefix + "depth/image_rect_raw", img, depth_msg, log_time=t, publish_time=t)
            elif variant == "kinect":
                wr.write_message("/rgb/image_raw/compressed", comp, {"header": hdr, "format": "rgb8; png compressed bgr8",
                                                                   "data": png_rgb(w, h, rgb)}, log_time=t, publish_time=t)
                wr.write_message("/depth_to_rgb/image_raw", img, depth_msg, log_time=t, publish_time=t)
            else:
                wr.write_message("/cam_a/image", img, color_msg, log_time=t, publish_time=t)
                wr.write_message("/cam_b/image", img, color_msg, log_time=t, publish_time=t)
                wr.write_message("/depth/image_raw", img, depth_msg, log_time=t, publish_time=t)
        wr.finish()


if __name__ == "__main__":
    main(*sys.argv[1:4])
