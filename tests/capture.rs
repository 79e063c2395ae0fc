//! Captured scenes: a simulated frame is degraded like a real one (lens distortion, depth noise,
//! invalid pixels), written as PNGs + a ROS camera_info YAML, imported with no ground truth, and
//! checked against the simulation; bad input is a clear error.

mod common;

use rand::{Rng, SeedableRng};
use sport_viz::capture::{CameraModel, Distortion};
use sport_viz::geometry::Vec3;
use sport_viz::scene::{read_scene, Scene};
use std::path::Path;

const DIST: Distortion = Distortion {
    k: [-0.12, 0.05, 0.0, 0.0, 0.0, 0.0],
    p: [0.001, -0.0005],
};

fn write_png(
    path: &Path,
    w: u32,
    h: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) {
    let f = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    enc.set_color(color);
    enc.set_depth(depth);
    enc.write_header().unwrap().write_image_data(data).unwrap();
}

/// Renders the distorted view a real lens would give of the simulated frame.
fn distort<T: Copy>(cam: &CameraModel, ideal: &[T], channels: usize, fill: T) -> Vec<T> {
    let k = &cam.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut out = vec![fill; ideal.len()];
    for v in 0..h {
        for u in 0..w {
            let xd = ((u as f64 + 0.5) - k.cx as f64) / k.fx as f64;
            let yd = ((v as f64 + 0.5) - k.cy as f64) / k.fy as f64;
            let (x, y) = cam.distortion.undistort(xd, yd);
            let (su, sv) = (x * k.fx as f64 + k.cx as f64, y * k.fy as f64 + k.cy as f64);
            if su >= 0.0 && sv >= 0.0 && (su as usize) < w && (sv as usize) < h {
                let (s, d) = (
                    ((sv as usize) * w + su as usize) * channels,
                    (v * w + u) * channels,
                );
                out[d..d + channels].copy_from_slice(&ideal[s..s + channels]);
            }
        }
    }
    out
}

/// Writes a degraded capture of a simulated scene; returns the scene (ground truth).
fn capture(dir: &Path, seed: u64) -> Scene {
    let truth = sport_viz::sim::generate(
        &sport_viz::sim::SceneConfig::default()
            .seed(seed)
            .object_count(3)
            .image_size(320, 240),
    )
    .unwrap();
    let img = truth.images.as_ref().unwrap();
    let k = truth.camera.intrinsics;
    let cam = CameraModel {
        intrinsics: k,
        distortion: DIST,
    };
    let rgb = distort(&cam, &img.color_rgb, 3, 0u8);
    let depth = distort(&cam, &img.depth_m, 1, f32::NAN);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let depth_mm: Vec<u8> = depth
        .iter()
        .flat_map(|d| {
            let mm = if !d.is_finite() || rng.random::<f32>() < 0.03 {
                0 // invalid: no return, or a dropout
            } else {
                ((d + 0.002 * sport_viz::model::ddpm::standard_normal(&mut rng)) * 1000.0).round()
                    as u16
            };
            mm.to_be_bytes()
        })
        .collect();
    // An external segmenter's output: the (distorted) instance mask and its labels.
    let mask = distort(&cam, img.instance_mask.as_ref().unwrap(), 1, 0u16);
    let mask_be: Vec<u8> = mask.iter().flat_map(|v| v.to_be_bytes()).collect();
    write_png(
        &dir.join("mask.png"),
        k.width,
        k.height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &mask_be,
    );
    let labels: std::collections::BTreeMap<String, String> = truth
        .objects
        .iter()
        .map(|o| (o.id.to_string(), o.label.clone()))
        .collect();
    std::fs::write(
        dir.join("labels.json"),
        serde_json::to_string(&labels).unwrap(),
    )
    .unwrap();
    // The same frame raw, for the ROS 2 bag writer (tests/py/write_ros2_bag.py).
    std::fs::write(dir.join("rgb.raw"), &rgb).unwrap();
    let le: Vec<u8> = depth_mm
        .chunks_exact(2)
        .flat_map(|c| [c[1], c[0]])
        .collect();
    std::fs::write(dir.join("depth_mm.raw"), le).unwrap();
    std::fs::write(
        dir.join("cam.json"),
        serde_json::json!({"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
            "d": [DIST.k[0], DIST.k[1], DIST.p[0], DIST.p[1], 0.0]}).to_string(),
    )
    .unwrap();
    write_png(
        &dir.join("rgb.png"),
        k.width,
        k.height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &rgb,
    );
    write_png(
        &dir.join("depth.png"),
        k.width,
        k.height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &depth_mm,
    );
    std::fs::write(
        dir.join("camera_info.yaml"),
        format!(
            "image_width: {}\nimage_height: {}\ncamera_name: color\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}, 0.0, {}, 0.0, {}, {}, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{}, {}, {}, {}, 0.0]\n",
            k.width, k.height, k.fx, k.cx, k.fy, k.cy, DIST.k[0], DIST.k[1], DIST.p[0], DIST.p[1]
        ),
    )
    .unwrap();
    truth
}

/// `sport-viz scene import` of files in `dir` (named relative to it), writing `dir/out`.
fn import_command(
    dir: &Path,
    color: &str,
    depth: &str,
    intrinsics: &str,
    out: &str,
) -> std::process::Command {
    let mut cmd = common::sport_viz();
    cmd.args(["scene", "import", "--color"])
        .arg(dir.join(color))
        .arg("--depth")
        .arg(dir.join(depth))
        .arg("--intrinsics")
        .arg(dir.join(intrinsics))
        .arg("-o")
        .arg(dir.join(out));
    cmd
}

fn import(dir: &Path) -> std::process::Output {
    import_command(
        dir,
        "rgb.png",
        "depth.png",
        "camera_info.yaml",
        "captured.mcap",
    )
    .output()
    .unwrap()
}

#[test]
fn a_degraded_simulated_capture_recovers_plane_objects_and_places() {
    let mut placed = 0;
    for seed in [3u64, 5, 7, 11] {
        let dir = tempfile::tempdir().unwrap();
        let truth = capture(dir.path(), seed);
        let out = import(dir.path());
        assert!(out.status.success(), "{}", common::text(&out));
        let got = read_scene(&dir.path().join("captured.mcap")).unwrap();

        // The table plane, seen from the camera: normal within 2°, camera height within 1 cm.
        let up = |s: &Scene| s.camera.world_from_camera.rotation.inverse() * Vec3::Z;
        let angle = up(&truth).angle_between(up(&got)).to_degrees();
        assert!(angle < 2.0, "seed {seed}: plane normal off by {angle}°");
        let dz = (truth.camera.world_from_camera.translation.z
            - got.camera.world_from_camera.translation.z)
            .abs();
        assert!(dz < 0.01, "seed {seed}: camera height off by {dz} m");

        // One object per simulated object, each base centre within 4 cm (in the camera frame:
        // the imported world frame is the plane's, not the simulator's).
        assert_eq!(
            got.objects.len(),
            truth.objects.len(),
            "seed {seed}: {}",
            common::text(&out)
        );
        let in_cam = |s: &Scene, p: Vec3| s.camera.world_from_camera.inverse() * p;
        for o in &truth.objects {
            let t = in_cam(&truth, o.world_from_object.translation);
            let nearest = got
                .objects
                .iter()
                .map(|g| in_cam(&got, g.world_from_object.translation).distance(t))
                .fold(f32::INFINITY, f32::min);
            assert!(
                nearest < 0.04,
                "seed {seed}: object {} is {nearest} m from any cluster",
                o.id
            );
        }

        // An instruction on the captured scene grounds by colour and places validly.
        let colours: Vec<&str> = got.objects.iter().map(|o| o.color_name.as_str()).collect();
        let distinct: Vec<&str> = colours
            .iter()
            .copied()
            .filter(|c| colours.iter().filter(|d| *d == c).count() == 1)
            .collect();
        if distinct.len() >= 2 {
            placed += 1;
            let cmd = format!(
                "put the {} object to the left of the {} object",
                distinct[0], distinct[1]
            );
            let opts = sport_viz::pipeline::RunOptions {
                sampler: sport_viz::pipeline::SamplerKind::Region,
                ..Default::default()
            };
            let report = sport_viz::pipeline::run(&got, &cmd, &opts, &mut ()).unwrap();
            assert!(report.verdict.holds, "seed {seed}: {cmd}");
            assert!(
                report.realism.collision_free,
                "seed {seed}: {:?}",
                report.realism.failures()
            );
        }
    }
    assert!(
        placed >= 2,
        "at least two captured scenes had two distinctly coloured objects"
    );
}

#[test]
fn bad_captures_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    capture(dir.path(), 3);
    let p = dir.path();
    // Mismatched sizes.
    write_png(
        &p.join("small.png"),
        10,
        10,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &[0u8; 200],
    );
    let out = import_command(p, "rgb.png", "small.png", "camera_info.yaml", "x.mcap")
        .output()
        .unwrap();
    let log = common::text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(log.contains("registered") && log.contains("10x10"), "{log}");
    // Missing intrinsics; empty depth; corrupt colour.
    let zeros = vec![0u8; 320 * 240 * 2];
    write_png(
        &p.join("empty.png"),
        320,
        240,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &zeros,
    );
    std::fs::write(p.join("corrupt.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    for (color, depth, intr, want) in [
        ("rgb.png", "depth.png", "missing.yaml", "missing.yaml"),
        ("rgb.png", "empty.png", "camera_info.yaml", "no valid pixel"),
        (
            "corrupt.png",
            "depth.png",
            "camera_info.yaml",
            "not a readable PNG",
        ),
        ("depth.png", "depth.png", "camera_info.yaml", "16-bit"),
    ] {
        let out = import_command(p, color, depth, intr, "x.mcap")
            .output()
            .unwrap();
        let log = common::text(&out);
        assert_eq!(out.status.code(), Some(1), "{log}");
        assert!(
            log.contains(want) && !log.contains("panicked"),
            "want '{want}': {log}"
        );
    }
    assert!(!p.join("x.mcap").exists(), "nothing written on bad input");
}

#[test]
fn intrinsics_json_with_rational_polynomial_distortion_reads() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("cam.json");
    std::fs::write(&f, r#"{"width": 640, "height": 480, "K": [600, 0, 320, 0, 601, 240, 0, 0, 1], "distortion_model": "rational_polynomial", "D": [0.1, -0.2, 0.001, 0.002, 0.03, 0.4, -0.5, 0.06]}"#).unwrap();
    let cam = sport_viz::capture::read_intrinsics(&f).unwrap();
    assert_eq!(cam.intrinsics.fy, 601.0);
    assert_eq!(cam.distortion.k, [0.1, -0.2, 0.03, 0.4, -0.5, 0.06]);
    assert_eq!(cam.distortion.p, [0.001, 0.002]);
    let (x, y) = cam.distortion.distort(0.3, -0.2);
    let (u, v) = cam.distortion.undistort(x, y);
    assert!(
        (u - 0.3).abs() < 1e-9 && (v + 0.2).abs() < 1e-9,
        "undistort inverts distort"
    );
    std::fs::write(&f, r#"{"width": 640, "height": 480, "fx": 600, "fy": 600, "cx": 320, "cy": 240, "distortion_model": "fisheye", "D": [0.1, 0.1, 0.1, 0.1]}"#).unwrap();
    let e = sport_viz::capture::read_intrinsics(&f)
        .unwrap_err()
        .to_string();
    assert!(e.contains("fisheye"), "{e}");
}

fn bag(dir: &Path, variant: &str) -> std::path::PathBuf {
    let out = dir.join(format!("{variant}.mcap"));
    common::run_python("write_ros2_bag.py", &[dir, &out, Path::new(variant)]);
    out
}

#[test]
fn ros2_bags_written_by_python_are_read_and_recorded_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let truth = capture(dir.path(), 5);
    for variant in ["realsense", "kinect"] {
        let bag = bag(dir.path(), variant);
        // Ground by colour: pick two objects of distinct colours from a plain import.
        let rrd = dir.path().join(format!("{variant}.rrd"));
        let imported = import(dir.path());
        assert!(imported.status.success());
        let got = read_scene(&dir.path().join("captured.mcap")).unwrap();
        let c: Vec<&str> = got.objects.iter().map(|o| o.color_name.as_str()).collect();
        let cmd = format!("put the {} object behind the {} object", c[0], c[1]);
        assert_ne!(c[0], c[1], "seed 5 has distinct colours");
        let out = common::sport_viz()
            .arg(&bag)
            .args([
                "--cmd",
                &cmd,
                "--sampler",
                "region",
                "--at",
                "0.6",
                "--save",
            ])
            .arg(&rrd)
            .output()
            .unwrap();
        let log = common::text(&out);
        assert!(out.status.success(), "{variant}: {log}");
        assert!(
            log.contains(&format!("{} object(s) found", truth.objects.len())),
            "{variant}: {log}"
        );
        let want = if variant == "realsense" {
            "/camera/camera/aligned_depth_to_color/image_raw"
        } else {
            "/depth_to_rgb/image_raw"
        };
        assert!(log.contains(want), "{variant}: depth topic detected: {log}");
        let check = common::run_python("check_rrd.py", &[&rrd]);
        let v: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
        assert_eq!(v["verify_rc"], 0, "{variant}");
        let entities: Vec<String> = serde_json::from_value(v["entities"].clone()).unwrap();
        if variant == "realsense" {
            // The learned sampler runs on captured scenes too (whatever its verdict).
            let drrd = dir.path().join("diffusion.rrd");
            let out = common::sport_viz()
                .arg(&bag)
                .args(["--cmd", &cmd, "--save"])
                .arg(&drrd)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "diffusion on a bag: {}",
                common::text(&out)
            );
            let check = common::run_python("check_rrd.py", &[&drrd]);
            let d: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
            assert_eq!(d["rows"]["denoise_step"], 201);
        }
        for e in [
            "/capture",
            "/world/capture/plane",
            "/world/capture/clusters/0",
            "/world/objects/1/cloud",
        ] {
            assert!(
                entities.iter().any(|x| x == e),
                "{variant}: {e} missing from {entities:?}"
            );
        }
    }
}

#[test]
fn bags_with_unclear_or_missing_topics_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    capture(dir.path(), 5);
    let amb = bag(dir.path(), "ambiguous");
    let run = |extra: &[&str]| {
        common::sport_viz()
            .arg(&amb)
            .args([
                "--cmd",
                "put the red object left of the blue object",
                "--sampler",
                "region",
            ])
            .args(extra)
            .output()
            .unwrap()
    };
    let out = run(&[]);
    let log = common::text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("--color-topic")
            && log.contains("/cam_a/image")
            && log.contains("/cam_b/image"),
        "{log}"
    );
    // Naming the topics resolves it (the run itself may then fail to ground: exit 2, not 1).
    let out = run(&[
        "--color-topic",
        "/cam_a/image",
        "--depth-topic",
        "/depth/image_raw",
    ]);
    let log = common::text(&out);
    assert!(log.contains("object(s) found"), "{log}");
    let none = bag(dir.path(), "no-images");
    let out = common::sport_viz()
        .arg(&none)
        .args(["--cmd", "put it left of that"])
        .output()
        .unwrap();
    let log = common::text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("colour image") && log.contains("camera_info"),
        "{log}"
    );
}

#[test]
fn external_masks_with_labels_replace_the_clusters() {
    let grounded = [3u64, 5, 11, 13]
        .into_iter()
        .filter(|&s| masked_import(s))
        .count();
    assert!(
        grounded >= 1,
        "some scene had two distinctly labelled objects to ground"
    );
}

/// Imports with the mask; returns whether the scene had two unique labels to ground on.
fn masked_import(seed: u64) -> bool {
    let dir = tempfile::tempdir().unwrap();
    let truth = capture(dir.path(), seed);
    let p = dir.path();
    let out = import_command(p, "rgb.png", "depth.png", "camera_info.yaml", "masked.mcap")
        .arg("--mask")
        .arg(p.join("mask.png"))
        .arg("--labels")
        .arg(p.join("labels.json"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", common::text(&out));
    let got = read_scene(&p.join("masked.mcap")).unwrap();
    assert_eq!(got.objects.len(), truth.objects.len());
    let mut want: Vec<String> = truth.objects.iter().map(|o| o.label.clone()).collect();
    let mut have: Vec<String> = got.objects.iter().map(|o| o.label.clone()).collect();
    want.sort();
    have.sort();
    assert_eq!(have, want, "the segmenter's labels name the objects");
    let unique: Vec<&String> = have
        .iter()
        .filter(|l| have.iter().filter(|m| m == l).count() == 1)
        .collect();
    if unique.len() < 2 {
        return false;
    }
    let cmd = format!("put the {} behind the {}", unique[0], unique[1]);
    let g = sport_viz::language::ground(&got, &cmd).unwrap();
    let name = |id: u16| got.object(id).unwrap().label.clone();
    assert_eq!(
        (name(g.movable_id), name(g.reference_ids[0])),
        (unique[0].clone(), unique[1].clone())
    );
    true
}
