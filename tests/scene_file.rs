//! Scene files: round trip, interoperability with the Python MCAP/ROS 2 packages, bad files.

use crate::common;

use sport_viz::scene::{
    read_scene, read_scene_bytes, write_scene, write_scene_bytes, SceneFileError,
};
use sport_viz::sim::{generate, SceneConfig};

fn small_scene(seed: u64) -> sport_viz::scene::Scene {
    generate(
        &SceneConfig::default()
            .seed(seed)
            .object_count(3)
            .image_size(64, 48),
    )
    .unwrap()
}

#[test]
fn round_trip_preserves_the_scene() {
    let scene = small_scene(5);
    let dir = common::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    write_scene(&scene, &path).unwrap();
    let back = read_scene(&path).unwrap();
    assert_eq!(back.objects, scene.objects);
    let (a, b) = (
        back.images.as_ref().unwrap(),
        scene.images.as_ref().unwrap(),
    );
    // Field by field, without printing megabytes on failure; depth bitwise (NaN background).
    assert!((a.width, a.height) == (b.width, b.height));
    assert!(a.color_rgb == b.color_rgb, "colour differs");
    assert!(a.instance_mask == b.instance_mask, "mask differs");
    assert!(
        a.depth_m
            .iter()
            .zip(&b.depth_m)
            .all(|(x, y)| x.to_bits() == y.to_bits()),
        "depth differs"
    );
    assert_eq!(back.instructions, scene.instructions);
    assert_eq!(back.camera.intrinsics, scene.camera.intrinsics);
    let (a, b) = (
        back.camera.world_from_camera,
        scene.camera.world_from_camera,
    );
    assert!(
        (a.translation - b.translation).length() < 1e-6
            && a.rotation.angle_between(b.rotation) < 1e-5
    );
}

#[test]
fn same_scene_same_bytes() {
    assert_eq!(
        write_scene_bytes(&small_scene(9)).unwrap(),
        write_scene_bytes(&small_scene(9)).unwrap()
    );
}

#[test]
fn python_ros2_decoder_reads_our_messages() {
    let scene = small_scene(6);
    let dir = common::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    write_scene(&scene, &path).unwrap();
    let out = common::run_python("read_ros2_scene.py", &[&path]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let color = &v["/camera/color/image_raw"];
    assert_eq!(color["encoding"], "rgb8");
    assert_eq!(color["width"], 64);
    assert_eq!(color["bytes"], 64 * 48 * 3);
    let img = scene.images.as_ref().unwrap();
    assert_eq!(color["first"], serde_json::json!(img.color_rgb[..3]));
    let depth = &v["/camera/aligned_depth_to_color/image_raw"];
    assert_eq!(depth["encoding"], "32FC1");
    let centre = img.depth_m[24 * 64 + 32];
    assert!(centre.is_finite(), "the table is in the middle of the view");
    assert!((depth["centre"].as_f64().unwrap() - centre as f64).abs() < 1e-6);
    assert_eq!(
        depth["nan_count"],
        img.depth_m.iter().filter(|d| d.is_nan()).count()
    );
    let mut ids: Vec<u16> = scene.objects.iter().map(|o| o.id).collect();
    ids.insert(0, 0);
    assert_eq!(v["/camera/instance_mask"]["ids"], serde_json::json!(ids));
    assert_eq!(
        v["/camera/color/camera_info"]["k"][0].as_f64().unwrap() as f32,
        scene.camera.intrinsics.fx
    );
    assert_eq!(v["/tf_static"]["parent"], "table");
    assert_eq!(v["/tf_static"]["child"], "camera_color_optical_frame");
    assert_eq!(v["/sport/scene"]["schema_encoding"], "jsonschema");
    assert_eq!(v["/sport/scene"]["objects"], 3);
}

#[test]
fn reads_a_scene_written_by_the_python_ros2_writer() {
    let dir = common::tempdir().unwrap();
    let path = dir.path().join("py.mcap");
    common::run_python("write_ros2_scene.py", &[&path]);
    let scene = read_scene(&path).unwrap();
    assert_eq!(scene.name, "python-written");
    let img = scene.images.unwrap();
    assert_eq!((img.width, img.height), (4, 3));
    assert_eq!(&img.color_rgb[..4], &[0, 10, 20, 30]);
    assert!(img.depth_m[0].is_nan() && img.depth_m[1] == 0.5);
    assert_eq!(img.instance_mask.unwrap()[..4], [1, 1, 0, 0]);
    assert_eq!(scene.camera.intrinsics.cx, 2.0);
    assert!((scene.camera.world_from_camera.translation.z - 0.5).abs() < 1e-6);
    assert_eq!(scene.objects[0].label, "can");
}

#[test]
fn truncated_file_is_a_clear_error() {
    let bytes = write_scene_bytes(&small_scene(1)).unwrap();
    for cut in [10, bytes.len() / 2, bytes.len() - 20] {
        let err = read_scene_bytes(&bytes[..cut], "cut.mcap").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("cut.mcap"), "{msg}");
        assert!(
            matches!(
                err,
                SceneFileError::Mcap { .. } | SceneFileError::MissingChannel { .. }
            ),
            "{msg}"
        );
    }
}

#[test]
fn garbage_is_not_an_mcap() {
    let err = read_scene_bytes(b"this is not a scene file at all", "junk.mcap").unwrap_err();
    assert!(
        err.to_string().contains("not a readable MCAP file"),
        "{err}"
    );
}

#[test]
fn missing_description_channel_names_it_and_lists_the_present_ones() {
    // An MCAP with only a camera info channel.
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::Writer::new(&mut buf).unwrap();
        let s = w
            .add_schema("sensor_msgs/msg/CameraInfo", "ros2msg", b"")
            .unwrap();
        let c = w
            .add_channel(s, "/camera/color/camera_info", "cdr", &Default::default())
            .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: c,
                sequence: 0,
                log_time: 0,
                publish_time: 0,
            },
            &[0, 1, 0, 0],
        )
        .unwrap();
        w.finish().unwrap();
    }
    let err = read_scene_bytes(buf.get_ref(), "partial.mcap")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("/sport/scene") && err.contains("/camera/color/camera_info"),
        "{err}"
    );
}

#[test]
fn corrupt_description_is_a_clear_error() {
    let mut scene = small_scene(2);
    scene.name = "x".into();
    let mut bytes = write_scene_bytes(&scene).unwrap();
    // Flip bytes inside the file: either the MCAP layer or a decoder must complain, by name.
    let mid = bytes.len() / 3;
    for b in &mut bytes[mid..mid + 64] {
        *b ^= 0x5a;
    }
    let err = read_scene_bytes(&bytes, "flipped.mcap")
        .unwrap_err()
        .to_string();
    assert!(err.contains("flipped.mcap"), "{err}");
}

#[test]
fn failed_write_keeps_the_old_file() {
    let dir = common::tempdir().unwrap();
    let path = dir.path().join("keep.mcap");
    write_scene(&small_scene(3), &path).unwrap();
    let before = std::fs::read(&path).unwrap();
    let mut bad = small_scene(4);
    bad.images.as_mut().unwrap().depth_m.pop(); // no longer matches the image size
    assert!(write_scene(&bad, &path).is_err());
    assert_eq!(std::fs::read(&path).unwrap(), before);
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "no temporary file left behind"
    );
}

#[test]
fn rerun_turns_a_scene_file_into_images_camera_and_pose() {
    let dir = common::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    write_scene(&small_scene(8), &path).unwrap();
    let out = common::run_python("rerun_reads_scene.py", &[&path, &dir.path().join("s.rrd")]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let has = |entity: &str, column: &str| {
        v[entity]
            .as_array()
            .is_some_and(|cols| cols.iter().any(|c| c.as_str() == Some(column)))
    };
    assert!(has("/camera/color/image_raw", "Image:buffer"), "{v}");
    assert!(
        has(
            "/camera/aligned_depth_to_color/image_raw",
            "DepthImage:buffer"
        ),
        "{v}"
    );
    assert!(
        has("/camera/color/camera_info", "Pinhole:image_from_camera"),
        "{v}"
    );
    assert!(has("/tf_static", "Transform3D:translation"), "{v}");
}
