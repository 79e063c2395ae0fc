//! Captured scenes: a simulated frame is degraded like a real one (lens distortion, depth noise,
//! invalid pixels), written as PNGs + a ROS camera_info YAML, imported with no ground truth, and
//! checked against the simulation; bad input is a clear error.

use crate::common;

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
                ((d + 0.002 * sport_viz::util::standard_normal(&mut rng)) * 1000.0).round() as u16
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
        let dir = common::tempdir().unwrap();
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
    let dir = common::tempdir().unwrap();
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
    let dir = common::tempdir().unwrap();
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
    let dir = common::tempdir().unwrap();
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
                // Temporal fusion (the realsense bag has three frames, the kinect one).
                "--frames",
                "3",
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
            // The product's default sampler: x_T and 10 DPM-Solver++ steps.
            assert_eq!(d["rows"]["denoise_step"], 11);
        }
        for e in [
            "/capture",
            "/world/capture/plane",
            "/world/capture/clusters/0",
            "/world/objects/1/cloud",
            // A captured object is judged by its fitted shape: drawn for the researcher.
            "/world/objects/1/collision",
            "/physics/objects/1/collision",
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
    let dir = common::tempdir().unwrap();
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
            // A run that gets going saves here, not into the repository's recordings/.
            .arg("--save")
            .arg(dir.path().join("ambiguous.rrd"))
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
    let dir = common::tempdir().unwrap();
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

// ---- Frames as hard as a real cluttered desk (issue: a real desk failed end to end). ----

use sport_viz::capture::{scene_from_frame, CaptureReport};
use sport_viz::sim::{cluttered_frame, Artefacts, ClutteredFrame, SceneConfig};

fn cluttered(
    seed: u64,
    w: u32,
    h: u32,
    artefacts: Artefacts,
) -> (ClutteredFrame, Scene, CaptureReport) {
    let frame = cluttered_frame(
        &SceneConfig::default()
            .seed(seed)
            .object_count(4)
            .image_size(w, h),
        artefacts,
    )
    .unwrap();
    let k = frame.truth.camera.intrinsics;
    let (got, report) =
        scene_from_frame("cluttered", k, frame.rgb.clone(), frame.depth_m.clone(), 0).unwrap();
    (frame, got, report)
}

/// Axis-aligned extents of an object in the truth scene's world frame (x, y, height).
fn truth_extents(o: &sport_viz::scene::SceneObject) -> Vec3 {
    o.mesh.world_aabb(&o.world_from_object).size()
}

/// The imported object's hull in the truth scene's world frame (the import's world is the
/// fitted plane's): axis-aligned extents there, and its base centre.
fn imported_in_truth(
    truth: &Scene,
    got: &Scene,
    o: &sport_viz::scene::SceneObject,
) -> (Vec3, Vec3) {
    let truth_from_got = truth.camera.world_from_camera * got.camera.world_from_camera.inverse();
    let pts: Vec<Vec3> = o
        .mesh
        .vertices
        .iter()
        .map(|v| truth_from_got * (o.world_from_object * *v))
        .collect();
    let bb = sport_viz::geometry::Aabb::from_points(pts.iter().copied()).unwrap();
    (bb.size(), truth_from_got * o.world_from_object.translation)
}

/// Each truth object's imported match (the nearest non-fixed object within 4 cm).
fn matches<'a>(
    truth: &Scene,
    got: &'a Scene,
) -> Vec<(u16, Option<&'a sport_viz::scene::SceneObject>)> {
    truth
        .objects
        .iter()
        .map(|t| {
            let best = got
                .objects
                .iter()
                .filter(|g| !g.fixed)
                .map(|g| {
                    (
                        g,
                        imported_in_truth(truth, got, g)
                            .1
                            .truncate()
                            .distance(t.world_from_object.translation.truncate()),
                    )
                })
                .filter(|(_, d)| *d < 0.04)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(g, _)| g);
            (t.id, best)
        })
        .collect()
}

#[test]
fn cluttered_desk_frames_find_every_object_and_nothing_in_the_background() {
    let (mut found, mut colour_right, mut total) = (0, 0, 0);
    for seed in [1u64, 2, 3, 4, 5, 6] {
        let (frame, got, report) = cluttered(seed, 320, 240, Artefacts::ALL);
        let truth = &frame.truth;
        let ctx = format!("seed {seed}: {}", reasons(&report));
        assert!(report.flying_pixels_removed > 0, "{ctx}");
        let m = matches(truth, &got);
        for (id, g) in &m {
            let t = truth.object(*id).unwrap();
            total += 1;
            if let Some(g) = g {
                found += 1;
                colour_right += (g.color_name == t.color_name) as usize;
            } else {
                panic!("{}: not found as a movable object; {ctx}", t.display_name());
            }
        }
        // Nothing in the background became a movable object: every movable one is a truth object.
        for g in got.objects.iter().filter(|g| !g.fixed) {
            assert!(
                m.iter().any(|(_, x)| x.is_some_and(|x| x.id == g.id)),
                "{} is not an object on the table; {ctx}",
                g.display_name()
            );
        }
        // The monitor on the table is kept as a static obstacle, not dropped, not movable.
        let monitor = &frame.background[3];
        let mc = monitor.mesh.world_aabb(&monitor.world_from_object).center();
        assert!(
            got.objects.iter().filter(|g| g.fixed).any(|g| {
                imported_in_truth(truth, &got, g)
                    .1
                    .truncate()
                    .distance(mc.truncate())
                    < 0.2
            }),
            "the monitor is not a static obstacle; {ctx}"
        );
    }
    assert_eq!(found, total);
    assert_eq!(
        colour_right, total,
        "colours right for {colour_right} of {total}"
    );
}

/// Regression: real cubes came out 6-8 cm wide but 11-17 cm deep (flying pixels joined to the
/// clusters). Width across the view and height are seen whole: within 1 cm. Depth along the
/// view: within 1 cm for boxes facing the camera (their top face shows the whole footprint), and
/// never more than 1 cm over the truth for the others (the far half of a round object and the
/// far corner of a turned box are barely seen).
#[test]
fn cluttered_frame_object_extents_are_within_a_centimetre_of_the_truth() {
    let mut worst = [0.0f32; 3];
    for seed in [1u64, 2, 3, 4] {
        // VGA, the smallest colour resolution of current RGB-D cameras (at 320x240 a pixel is
        // 3.5 mm on the table, and three of them are the whole tolerance).
        let (frame, got, _) = cluttered(seed, 640, 480, Artefacts::ALL);
        let truth = &frame.truth;
        for (id, g) in matches(truth, &got) {
            let t = truth.object(id).unwrap();
            let Some(g) = g else {
                panic!("{} not found", t.display_name())
            };
            let want = truth_extents(t);
            let (have, _) = imported_in_truth(truth, &got, g);
            // A box facing the camera (yaw within 10° of a face): its top face shows the whole
            // footprint. A turned box's far corner is a thin wedge a few pixels wide.
            let yaw = t
                .world_from_object
                .rotation
                .to_euler(glamx::EulerRot::ZYX)
                .0;
            let off_face =
                (yaw.rem_euclid(std::f32::consts::FRAC_PI_2) - std::f32::consts::FRAC_PI_4).abs();
            let boxy = matches!(t.shape, sport_viz::assets::Shape::Box { .. })
                && off_face > std::f32::consts::FRAC_PI_4 - 10f32.to_radians();
            let err = have - want;
            worst = [
                worst[0].max(err.x.abs()),
                worst[1].max(err.y),
                worst[2].max(err.z.abs()),
            ];
            let ctx = format!(
                "seed {seed}: {} truth {want:?} imported {have:?}",
                t.display_name()
            );
            assert!(err.x.abs() <= 0.01, "width: {ctx}");
            assert!(err.z.abs() <= 0.01, "height: {ctx}");
            assert!(err.y <= 0.01, "depth inflated: {ctx}");
            if boxy {
                assert!(err.y.abs() <= 0.01, "box depth: {ctx}");
            }
        }
    }
    eprintln!("worst extent errors (width, depth over, height): {worst:?} m");
}

/// On every instruction that is feasible on the true scene (the region baseline finds a valid
/// placement there: the generated objects and the monitor on the table), the region baseline
/// also succeeds on the imported one (pose accuracy and realism, in the imported geometry).
#[test]
fn region_baseline_places_validly_on_cluttered_frames() {
    use sport_viz::relation::Relation;
    let (mut ok, mut feasible, mut infeasible) = (0, 0, 0);
    let mut failures = Vec::new();
    let opts = |seed| sport_viz::pipeline::RunOptions {
        sampler: sport_viz::pipeline::SamplerKind::Region,
        seed,
        ..Default::default()
    };
    let valid = |scene: &Scene, cmd: &str, seed| {
        sport_viz::pipeline::run(scene, cmd, &opts(seed), &mut ())
            .map(|r| (r.verdict.holds && r.realism.realistic, r.realism.failures()))
            .map_err(|e| e.to_string())
    };
    // Six small frames and one full-HD one.
    let sizes = [1u64, 2, 3, 4, 5, 6]
        .map(|s| (s, 320, 240))
        .into_iter()
        .chain([(7, 1920, 1080)]);
    for (seed, w, h) in sizes {
        let (frame, got, _) = cluttered(seed, w, h, Artefacts::ALL);
        let mut truth = frame.truth.clone();
        truth.objects.push(frame.background[3].clone()); // the monitor stands on the table
        let pairs: Vec<_> = matches(&frame.truth, &got)
            .into_iter()
            .filter_map(|(id, g)| Some((truth.object(id)?.clone(), g?.clone())))
            .collect();
        let name = |o: &sport_viz::scene::SceneObject| format!("the {} {}", o.color_name, o.label);
        for (tm, gm) in &pairs {
            for (tr, gr) in &pairs {
                if tm.id == tr.id {
                    continue;
                }
                for rel in [
                    Relation::LeftOf,
                    Relation::RightOf,
                    Relation::InFrontOf,
                    Relation::Behind,
                ] {
                    let cmd = format!("put {} {} {}", name(gm), rel.phrase(), name(gr));
                    if sport_viz::language::ground(&got, &cmd).is_err() {
                        continue; // two objects of one colour and shape: not nameable this way
                    }
                    let truth_cmd = format!("put {} {} {}", name(tm), rel.phrase(), name(tr));
                    if !matches!(valid(&truth, &truth_cmd, seed), Ok((true, _))) {
                        infeasible += 1;
                        continue;
                    }
                    feasible += 1;
                    match valid(&got, &cmd, seed) {
                        Ok((true, _)) => ok += 1,
                        other => failures.push(format!("seed {seed} ({w}x{h}): {cmd}: {other:?}")),
                    }
                }
            }
        }
    }
    eprintln!("region baseline: {ok} of {feasible} feasible instructions valid ({infeasible} infeasible on the true scene)");
    assert!(feasible >= 100, "only {feasible} feasible instructions");
    assert!(
        ok * 100 >= feasible * 98,
        "region baseline valid on {ok} of {feasible}:\n{}",
        failures.join("\n")
    );
}

#[test]
fn a_full_hd_cluttered_frame_imports_cleanly() {
    let started = std::time::Instant::now();
    let (frame, got, report) = cluttered(7, 1920, 1080, Artefacts::ALL);
    let truth = &frame.truth;
    let m = matches(truth, &got);
    let ctx = reasons(&report);
    // The 16:9 view crops the table's front: objects cut by the image border are obstacles;
    // every object wholly in view is found with its colour.
    let img = truth.images.as_ref().unwrap();
    let (w, h) = (img.width as usize, img.height as usize);
    let mask = img.instance_mask.as_ref().unwrap();
    let cut = |id: u16| {
        mask.iter().enumerate().any(|(i, m)| {
            let (u, v) = (i % w, i / w);
            *m == id && (u < 3 || v < 3 || u + 3 >= w || v + 3 >= h)
        })
    };
    for (id, g) in &m {
        let t = truth.object(*id).unwrap();
        match g {
            Some(g) => assert_eq!(g.color_name, t.color_name, "{ctx}"),
            None => assert!(
                cut(*id),
                "{} is wholly in view but not found; {ctx}",
                t.display_name()
            ),
        }
    }
    assert!(m.iter().filter(|(_, g)| g.is_some()).count() >= 3, "{ctx}");
    for g in got.objects.iter().filter(|g| !g.fixed) {
        assert!(
            m.iter().any(|(_, x)| x.is_some_and(|x| x.id == g.id)),
            "{} is background; {ctx}",
            g.display_name()
        );
    }
    eprintln!(
        "1080p cluttered frame: render + import {:.1} s",
        started.elapsed().as_secs_f64()
    );
}

/// `objects` on a table, rendered at 640x480 (no artefacts) and imported with no ground truth.
fn import_rendered(objects: &[sport_viz::scene::SceneObject]) -> (Scene, CaptureReport) {
    let base = sport_viz::sim::generate(
        &SceneConfig::default()
            .seed(3)
            .object_count(1)
            .image_size(640, 480),
    )
    .unwrap();
    let img = sport_viz::sim::render::Renderer::new(&base.table, objects)
        .unwrap()
        .render(&base.camera);
    scene_from_frame(
        "touching",
        base.camera.intrinsics,
        img.color_rgb,
        img.depth_m,
        0,
    )
    .unwrap()
}

/// The colour names of the scene's movable (not fixed) objects.
fn movable_colours(scene: &Scene) -> Vec<&str> {
    scene
        .objects
        .iter()
        .filter(|o| !o.fixed)
        .map(|o| o.color_name.as_str())
        .collect()
}

/// Every cluster's verdict, for assertion messages.
fn reasons(report: &CaptureReport) -> String {
    format!(
        "{:#?}",
        report
            .clusters
            .iter()
            .map(|c| &c.reason)
            .collect::<Vec<_>>()
    )
}

/// Two boxes of different colours touching side by side merge into one cluster; the import
/// splits them by colour, names both and says so in the Capture verdict.
#[test]
fn touching_objects_of_two_colours_are_split_and_the_split_is_reported() {
    let boxed = |id: u16, color: &str, x: f32| {
        let mut o = common::object(
            id,
            "box",
            &[],
            color,
            sport_viz::assets::Shape::Box {
                size_m: [0.06, 0.06, 0.06],
            },
            x,
            0.0,
        );
        o.color_rgb = sport_viz::assets::color_rgb(color).unwrap();
        o
    };
    // 2 mm apart: one cluster on a 1 cm grid.
    let objects = vec![boxed(1, "red", -0.031), boxed(2, "blue", 0.031)];
    let (got, report) = import_rendered(&objects);
    let names = movable_colours(&got);
    let ctx = reasons(&report);
    assert_eq!(names.len(), 2, "{ctx}");
    assert!(names.contains(&"red") && names.contains(&"blue"), "{ctx}");
    assert!(
        report
            .clusters
            .iter()
            .filter(|c| c.reason.contains("split from one cluster"))
            .count()
            == 2,
        "{ctx}"
    );
    // Widths: each about one box (6 cm, not 12).
    for o in got.objects.iter().filter(|o| !o.fixed) {
        assert!(
            o.size_m().x < 0.08,
            "{} is {:?} wide; {ctx}",
            o.display_name(),
            o.size_m()
        );
    }
}

/// Two cans of one colour touching: no colour tells them apart, the waist of their footprint
/// does. A single bowl and a single mug next to them are not split.
#[test]
fn touching_objects_of_one_colour_are_split_at_the_waist_of_their_footprint() {
    let obj =
        |id: u16, label: &str, shape: sport_viz::assets::Shape, color: &str, x: f32, y: f32| {
            common::object(id, label, &[], color, shape, x, y)
        };
    let can = |r: f32| sport_viz::assets::Shape::Cylinder {
        radius_m: r,
        height_m: 0.1,
    };
    let objects = vec![
        obj(1, "can", can(0.035), "red", -0.0352, 0.0),
        obj(2, "can", can(0.035), "red", 0.0352, 0.0),
        obj(
            3,
            "bowl",
            sport_viz::assets::Shape::Bowl {
                radius_m: 0.08,
                height_m: 0.05,
            },
            "blue",
            0.0,
            0.2,
        ),
        obj(
            4,
            "mug",
            sport_viz::assets::Shape::Cup {
                radius_m: 0.04,
                height_m: 0.09,
            },
            "green",
            0.25,
            -0.05,
        ),
    ];
    let (got, report) = import_rendered(&objects);
    let ctx = reasons(&report);
    let colours = movable_colours(&got);
    assert_eq!(colours.iter().filter(|c| **c == "red").count(), 2, "{ctx}");
    assert_eq!(colours.iter().filter(|c| **c == "blue").count(), 1, "{ctx}");
    assert_eq!(
        colours.iter().filter(|c| **c == "green").count(),
        1,
        "{ctx}"
    );
    assert_eq!(
        report
            .clusters
            .iter()
            .filter(|c| c.reason.contains("split from one cluster"))
            .count(),
        2,
        "{ctx}"
    );
}

/// Static obstacles survive the scene file: an imported cluttered frame written and read back
/// keeps which objects are fixed, and a fixed object cannot be the one to move.
#[test]
fn static_obstacles_round_trip_through_the_scene_file_and_cannot_be_moved() {
    let (_, got, _) = cluttered(2, 320, 240, Artefacts::ALL);
    let fixed: Vec<u16> = got
        .objects
        .iter()
        .filter(|o| o.fixed)
        .map(|o| o.id)
        .collect();
    assert!(!fixed.is_empty(), "the monitor is a static obstacle");
    let dir = common::tempdir().unwrap();
    let path = dir.path().join("cluttered.mcap");
    sport_viz::scene::write_scene(&got, &path).unwrap();
    let back = read_scene(&path).unwrap();
    let back_fixed: Vec<u16> = back
        .objects
        .iter()
        .filter(|o| o.fixed)
        .map(|o| o.id)
        .collect();
    assert_eq!(back_fixed, fixed);
    let obstacle = back.object(fixed[0]).unwrap();
    let other = back.objects.iter().find(|o| !o.fixed).unwrap();
    let cmd = format!(
        "put the {} obstacle to the left of the {} {}",
        obstacle.color_name, other.color_name, other.label
    );
    let err = sport_viz::language::ground(&back, &cmd).unwrap_err();
    assert!(err.to_string().contains("static obstacle"), "{err}");
}

// ---- Captured objects settle as the real ones would (issue: a captured cube tipped 15° and
// sank into the table in the settle, and a 5.8 cm cube was measured 8 cm). ----

use sport_viz::assets::Shape;
use sport_viz::geometry::Pose3;
use sport_viz::physics::{check_placement, BodySpec, RealismThresholds};

/// The fitted size of a captured object: footprint sides (smaller first) and height.
fn fitted_size(o: &sport_viz::scene::SceneObject) -> [f32; 3] {
    if let Shape::Cylinder { radius_m, height_m } = o.shape {
        return [2.0 * radius_m, 2.0 * radius_m, height_m];
    }
    let xy: Vec<[f32; 2]> = o.mesh.vertices.iter().map(|v| [v.x, v.y]).collect();
    let r = sport_viz::geometry::min_area_rectangle(&xy);
    let side = |a: [f32; 2], b: [f32; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let (a, b) = (side(r[0], r[1]), side(r[1], r[2]));
    let h = o.mesh.vertices.iter().map(|v| v.z).fold(0.0, f32::max);
    [a.min(b), a.max(b), h]
}

/// How one captured object settles when put down at `pose`: (drift m, turn rad, lowest point of
/// its collision shape after settling, m; negative = sunk into the table).
fn settle_at(scene: &Scene, o: &sport_viz::scene::SceneObject, pose: Pose3) -> (f32, f32, f32) {
    let others = BodySpec::all_except(&scene.objects, o.id);
    let r = check_placement(
        &scene.table,
        &others,
        &BodySpec::at(o, pose),
        &RealismThresholds::default(),
        &mut (),
    )
    .unwrap();
    let end = r.settle.final_pose(o.id).unwrap_or(pose);
    let collision = sport_viz::physics::collision_mesh(o.id, &o.shape).unwrap();
    let lowest = collision
        .vertices
        .iter()
        .map(|v| (end * *v).z)
        .fold(f32::INFINITY, f32::min);
    (r.movable_drift_m, r.movable_turn_rad, lowest)
}

/// Eight free spots of the table for `o` (clear of every other object by 2 cm), on a grid.
fn free_spots(scene: &Scene, o: &sport_viz::scene::SceneObject) -> Vec<Pose3> {
    let [hx, hy] = scene.table.size_m.map(|s| s / 2.0);
    let radius = o.mesh.footprint_radius(&Pose3::IDENTITY);
    let mut spots = Vec::new();
    for j in 1..8 {
        for i in 1..10 {
            let at = Vec3::new(
                -hx + (i as f32 / 10.0) * 2.0 * hx,
                -hy + (j as f32 / 8.0) * 2.0 * hy,
                0.0,
            );
            let inside = at.x.abs() + radius < hx - 0.02 && at.y.abs() + radius < hy - 0.02;
            let clear = scene.objects.iter().filter(|p| p.id != o.id).all(|p| {
                (p.world_from_object.translation - at).truncate().length()
                    > p.mesh.footprint_radius(&p.world_from_object) + radius + 0.02
            });
            if inside && clear {
                spots.push(Pose3::from_translation(at));
            }
        }
    }
    // Spread over the table: every k-th of the free grid points.
    let k = (spots.len() / 8).max(1);
    spots.into_iter().step_by(k).take(8).collect()
}

#[test]
fn captured_objects_rest_where_put_at_any_yaw_and_anywhere_free() {
    let mut scenes: Vec<(String, Scene)> = Vec::new();
    for seed in [1u64, 2, 3, 4] {
        let (_, got, _) = cluttered(seed, 640, 480, Artefacts::ALL);
        scenes.push((format!("cluttered frame {seed}"), got));
    }
    // Re-rendered simulated scenes (truth known), imported as captures.
    for seed in [11u64, 12, 13, 14] {
        let truth = sport_viz::sim::generate(
            &SceneConfig::default()
                .seed(seed)
                .object_count(5)
                .image_size(640, 480),
        )
        .unwrap();
        let images = truth.images.clone().unwrap();
        let (got, _) = scene_from_frame(
            "rerendered",
            truth.camera.intrinsics,
            images.color_rgb,
            images.depth_m,
            0,
        )
        .unwrap();
        scenes.push((format!("simulated scene {seed}"), got));
    }
    let (mut worst_drift, mut worst_turn, mut worst_sink) = (0.0f32, 0.0f32, 0.0f32);
    let (mut placements, mut failures) = (0, Vec::new());
    for (name, scene) in &scenes {
        for o in scene.objects.iter().filter(|o| !o.fixed) {
            let own = o.world_from_object;
            let mut poses: Vec<Pose3> = (0..8)
                .map(|i| {
                    let yaw = i as f32 * std::f32::consts::TAU / 8.0;
                    Pose3::from_parts(own.translation, glamx::Quat::from_rotation_z(yaw))
                })
                .collect();
            let spots = free_spots(scene, o);
            assert!(
                spots.len() >= 4,
                "{name}: {} has no free spots",
                o.display_name()
            );
            poses.extend(spots);
            for pose in poses {
                let (drift, turn, lowest) = settle_at(scene, o, pose);
                placements += 1;
                worst_drift = worst_drift.max(drift);
                worst_turn = worst_turn.max(turn);
                worst_sink = worst_sink.max(-lowest);
                if !(drift <= 0.002 && turn <= 2f32.to_radians() && lowest >= -0.001) {
                    failures.push(format!(
                        "{name}: {} ({:?}) at {:?}: drift {:.1} mm, turn {:.1}°, lowest {:.1} mm",
                        o.display_name(),
                        fitted_size(o),
                        pose.translation,
                        drift * 1e3,
                        turn.to_degrees(),
                        lowest * 1e3
                    ));
                }
            }
        }
    }
    eprintln!(
        "{placements} placements of captured objects: worst drift {:.2} mm, turn {:.2}°, sinking {:.2} mm",
        worst_drift * 1e3,
        worst_turn.to_degrees(),
        worst_sink * 1e3
    );
    assert!(placements >= 300, "only {placements} placements");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A frame of one object as an RGB-D sensor 0.6-1.0 m away gives it: the noise of
/// `segmentation::depth_noise_m`, flying pixels at its edges, 1% dropouts and holes, and a dark
/// or glossy patch on the object itself (no depth there).
fn sensor_frame(
    object: &sport_viz::scene::SceneObject,
    distance_m: f32,
    near_border: bool,
    seed: u64,
) -> (Scene, Vec<u8>, Vec<f32>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let fov = 69f32.to_radians(); // a RealSense D435's colour camera
    let k = sport_viz::scene::Intrinsics::from_fov(640, 480, fov);
    let elevation = rng.random_range(40f32..60.0).to_radians();
    let azimuth = rng.random_range(-0.6f32..0.6);
    // Near the border: the camera looks past the object, which is seen at the image's side.
    let right = Vec3::new(azimuth.cos(), azimuth.sin(), 0.0);
    let radius = object.mesh.footprint_radius(&Pose3::IDENTITY);
    let look_offset = if near_border {
        right * (0.87 * distance_m * (fov / 2.0).tan() - radius)
    } else {
        Vec3::ZERO
    };
    let target = object.world_from_object.translation + look_offset;
    let eye = target
        + distance_m
            * Vec3::new(
                azimuth.sin() * elevation.cos(),
                -azimuth.cos() * elevation.cos(),
                elevation.sin(),
            );
    let camera = sport_viz::scene::Camera::looking_at(k, eye, target);
    let table = sport_viz::scene::Table {
        size_m: [1.6, 1.2],
        color_rgb: [180, 150, 110],
    };
    let img = sport_viz::sim::render::Renderer::new(&table, std::slice::from_ref(object))
        .unwrap()
        .render(&camera);
    let mut depth = img.depth_m.clone();
    sport_viz::sim::degrade(&k, &mut depth, Artefacts::ALL, &mut rng);
    // A dark or glossy patch on the object: a disc of its pixels with no depth.
    let mask = img.instance_mask.as_ref().unwrap();
    let on_object: Vec<usize> = (0..mask.len()).filter(|&i| mask[i] == object.id).collect();
    let columns = on_object.iter().map(|&p| p % 640);
    let gap_px = columns
        .clone()
        .min()
        .unwrap_or(0)
        .min(639 - columns.max().unwrap_or(639));
    if near_border {
        // In view (the import keeps objects touching the border as obstacles), near its edge.
        assert!((3..60).contains(&gap_px), "{gap_px} px from the border");
    }
    if let Some(&c) = on_object.get(rng.random_range(0..on_object.len().max(1))) {
        let (cu, cv) = ((c % 640) as i64, (c / 640) as i64);
        let r = rng.random_range(3i64..7);
        for &p in &on_object {
            let (u, v) = ((p % 640) as i64, (p / 640) as i64);
            if (u - cu).pow(2) + (v - cv).pow(2) <= r * r {
                depth[p] = f32::NAN;
            }
        }
    }
    let scene = Scene {
        name: "sensor".into(),
        seed: None,
        table,
        camera,
        objects: vec![object.clone()],
        instructions: vec![],
        images: None,
    };
    (scene, img.color_rgb, depth)
}

#[test]
fn captured_box_and_cylinder_sizes_are_within_5_mm_at_kinect_noise() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let (mut worst, mut worst_hull) = (0.0f32, 0.0f32);
    let mut cases = 0;
    let mut failures = Vec::new();
    let colours = ["red", "blue", "green", "yellow", "orange", "purple"];
    for case in 0..36u64 {
        let round = case % 2 == 1;
        let side = rng.random_range(0.04f32..0.10);
        let (shape, want) = if round {
            let h = rng.random_range(0.04f32..0.10);
            (
                Shape::Cylinder {
                    radius_m: side / 2.0,
                    height_m: h,
                },
                [side, side, h],
            )
        } else {
            (Shape::Box { size_m: [side; 3] }, [side, side, side])
        };
        let mut o = common::object(
            1,
            if round { "can" } else { "cube" },
            &[],
            colours[case as usize % colours.len()],
            shape,
            rng.random_range(-0.2f32..0.2),
            rng.random_range(-0.1f32..0.1),
        );
        let yaw = rng.random_range(0f32..std::f32::consts::FRAC_PI_2);
        o.world_from_object = sport_viz::geometry::yaw_pose(o.world_from_object.translation, yaw);
        let distance = [0.6f32, 0.8, 1.0][(case / 2 % 3) as usize];
        // A third of the frames see the object near the image border.
        let (truth, rgb, depth) = sensor_frame(&o, distance, case % 3 == 2, case);
        let (got, report) = match scene_from_frame("sensor", truth.camera.intrinsics, rgb, depth, 0)
        {
            Ok(x) => x,
            Err(e) => {
                failures.push(format!("case {case}: import failed: {e}"));
                continue;
            }
        };
        let Some(g) = got.objects.iter().find(|g| !g.fixed) else {
            failures.push(format!("case {case}: no object; {}", reasons(&report)));
            continue;
        };
        let have = fitted_size(g);
        let err = (0..3)
            .map(|i| (have[i] - want[i]).abs())
            .fold(0.0f32, f32::max);
        let kind_right = matches!(g.shape, Shape::Cylinder { .. }) == round;
        worst = worst.max(err);
        // The previous rule (the cloud's hull on a base inside its shadow), for comparison.
        if let Some(points) = report.clusters.iter().find(|c| c.kept && !c.fixed) {
            let frame = Pose3::from_translation(g.world_from_object.translation);
            if let Some(old) =
                sport_viz::cloud::observed::hull_from_cloud(&frame, &points.points_world_m, true)
            {
                let mut o = g.clone();
                o.mesh = old.to_mesh().unwrap();
                o.shape = old;
                let h = fitted_size(&o);
                worst_hull =
                    worst_hull.max((0..3).map(|i| (h[i] - want[i]).abs()).fold(0.0, f32::max));
            }
        }
        cases += 1;
        if err > 0.005 || !kind_right {
            failures.push(format!(
                "case {case}: {} {} at {distance} m, yaw {:.0}°: fitted {have:?} vs {want:?} ({})",
                if round { "cylinder" } else { "cube" },
                side,
                yaw.to_degrees(),
                reasons(&report)
            ));
        }
    }
    eprintln!(
        "{cases} captured boxes and cylinders: worst size error {:.1} mm (the cloud's hull: {:.1} mm)",
        worst * 1e3,
        worst_hull * 1e3
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Which completion of the unseen back fits better, measured: boxes of random proportions and
/// cylinders at random yaws, seen by the sensor of `sensor_frame`; the depth along the view of
/// each completion's hull against the truth's. The default (`Completion::Auto`) must be the
/// better one on these frames.
#[test]
fn completing_the_unseen_back_mirror_against_extrusion() {
    use sport_viz::cloud::fit::{completed_hull, Completion};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(77);
    let rules = [Completion::Mirror, Completion::Extrude, Completion::Auto];
    let mut errors = [0.0f32; 3];
    let mut n = 0;
    for case in 0..24u64 {
        let (a, b, h) = (
            rng.random_range(0.04f32..0.12),
            rng.random_range(0.04f32..0.12),
            rng.random_range(0.04f32..0.10),
        );
        let shape = if case % 3 == 0 {
            Shape::Cylinder {
                radius_m: a / 2.0,
                height_m: h,
            }
        } else {
            Shape::Box { size_m: [a, b, h] }
        };
        let mut o = common::object(1, "thing", &[], "red", shape, 0.0, 0.0);
        o.world_from_object =
            sport_viz::geometry::yaw_pose(Vec3::ZERO, rng.random_range(0f32..std::f32::consts::PI));
        let distance = [0.6f32, 0.8, 1.0][(case % 3) as usize];
        let (truth, rgb, depth) = sensor_frame(&o, distance, false, 500 + case);
        let Ok((got, report)) = scene_from_frame("s", truth.camera.intrinsics, rgb, depth, 0)
        else {
            continue;
        };
        let Some(cluster) = report.clusters.iter().find(|c| c.kept && !c.fixed) else {
            continue;
        };
        let along = |points: &[Vec3], eye: Vec3, centre: Vec3| {
            let v = (centre - eye).with_z(0.0).normalize();
            let s: Vec<f32> = points.iter().map(|p| p.dot(v)).collect();
            s.iter().copied().fold(f32::MIN, f32::max) - s.iter().copied().fold(f32::MAX, f32::min)
        };
        let truth_points: Vec<Vec3> = o
            .mesh
            .vertices
            .iter()
            .map(|v| o.world_from_object * *v)
            .collect();
        let want = along(
            &truth_points,
            truth.camera.world_from_camera.translation,
            o.world_from_object.translation,
        );
        let eye = got.camera.world_from_camera.translation;
        for (k, rule) in rules.iter().enumerate() {
            let f = completed_hull(&cluster.points_world_m, eye, *rule).unwrap();
            let mesh = f.shape.to_mesh().unwrap();
            let pts: Vec<Vec3> = mesh
                .vertices
                .iter()
                .map(|v| f.world_from_object * *v)
                .collect();
            errors[k] += (along(&pts, eye, f.world_from_object.translation) - want).abs();
        }
        n += 1;
    }
    let mean_mm = errors.map(|e| e / n as f32 * 1e3);
    eprintln!(
        "depth along the view, mean error over {n} objects: mirror {:.1} mm, extrusion {:.1} mm, default {:.1} mm",
        mean_mm[0], mean_mm[1], mean_mm[2]
    );
    assert!(n >= 20, "only {n} objects imported");
    assert!(
        mean_mm[2] <= mean_mm[0].min(mean_mm[1]) + 0.5,
        "the default is not the better completion: {mean_mm:?}"
    );
}
