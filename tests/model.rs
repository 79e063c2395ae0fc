//! The learned sampler end to end: the committed ONNX model, Rust/PyTorch parity, bad model
//! files, a freshly trained export loaded from Rust, and the recording of every step.

use crate::common;

use sport_viz::geometry::{pose9_from_pose, Vec3};
use sport_viz::model::ddpm::{DenoiseObserver, NoiseSource, PoseVec, Schedule};
use sport_viz::model::sport::{default_model_dir, HeightTarget, SportModel};
use sport_viz::model::ModelError;
use sport_viz::pipeline::{self, RunOptions};
use sport_viz::sampler::diffusion::DiffusionSampler;
use sport_viz::scene::read_scene;
use std::path::Path;

fn demo() -> sport_viz::scene::Scene {
    read_scene(&common::repo().join("scenes/demo.mcap")).expect("demo scene reads")
}

const DEMO_CMD: &str = "put the orange can on the blue plate";

#[test]
fn committed_model_reads_its_ddpm_schedule_from_metadata() {
    let model = SportModel::load(&default_model_dir()).expect("committed model loads");
    assert_eq!(
        model.meta.schedule.steps(),
        200,
        "the paper's 200 DDPM steps"
    );
    let linear = Schedule::linear(200, 1e-4, 0.02).unwrap();
    for (a, b) in model.meta.schedule.betas.iter().zip(&linear.betas) {
        assert!((a - b).abs() < 1e-12, "betas {a} vs {b}");
    }
    assert!(model.meta.translation_scale_m.iter().all(|s| *s > 0.0));
    assert!(model.meta.points_per_object > 0);
}

/// Fixed standard normals from a table: x_T in row 0, the noise of step t in row t.
struct TableNoise(Vec<[f32; 9]>);

impl NoiseSource for TableNoise {
    fn normal(&mut self, step: usize, _sample: usize, k: usize) -> f32 {
        self.0[step][k]
    }
}

struct Trajectory(Vec<PoseVec>);

impl DenoiseObserver for Trajectory {
    fn on_step(&mut self, _t: usize, x: &[PoseVec]) {
        self.0.push(x[0]);
    }
}

#[test]
fn rust_and_pytorch_samplers_give_the_same_trajectory_for_the_same_noise() {
    let (worst, text_diff) = rust_and_pytorch_trajectories(&default_model_dir());
    eprintln!("max |Rust - PyTorch| over 201 steps: {worst:.2e}; text states: {text_diff:.2e}");
    assert!(
        worst < 1e-3,
        "Rust and PyTorch trajectories differ by {worst}"
    );
}

/// A model with the fitted table's slot (`--table-token`): Rust adds it after the objects
/// (type 4, the table frame's pose in the model frame, its outline as the cloud), and the same
/// noise gives PyTorch's trajectory, which moves the table's world pose into its own frame.
#[test]
fn a_model_with_the_table_slot_reads_the_table_after_the_objects_as_pytorch_does() {
    use sport_viz::model::sport::{table_outline, TYPE_TABLE};
    let (_dir, model) = train_and_export(&["--table-token", "--points", "32"]);
    let mut sampler = DiffusionSampler::load(&model).expect("table-slot export loads");
    assert!(sampler.model.meta.table_slot);
    let scene = demo();
    let inputs = scene_inputs(&mut sampler, "scenes/demo.mcap", DEMO_CMD);
    let o = inputs.objects();
    assert_eq!(o, scene.objects.len() + 1);
    assert_eq!(inputs.object_type[o - 1], TYPE_TABLE);
    assert!(inputs.object_type[..o - 1].iter().all(|t| *t != TYPE_TABLE));
    let p = inputs.points;
    let outline = table_outline(scene.table.size_m, p);
    for (k, q) in outline.iter().enumerate() {
        assert_eq!(&inputs.clouds[((o - 1) * p + k) * 3..][..3], &q.to_array());
    }
    let meta = &sampler.model.meta;
    let want = meta.normalise(&pose9_from_pose(&inputs.world_from_model.inverse()));
    let got = &inputs.poses[(o - 1) * 9..o * 9];
    assert!(
        got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-5),
        "{got:?} vs {want:?}"
    );
    let (worst, _) = rust_and_pytorch_trajectories(&model);
    assert!(
        worst < 1e-3,
        "Rust and PyTorch trajectories differ by {worst}"
    );
}

/// A clearance model's denoiser also takes the clouds (the interface's optional inputs): the
/// Rust sampler feeds them, `model check` accepts the folder, and the trajectory is PyTorch's
/// with the feature's layer drawn large enough to move it.
#[test]
fn a_clearance_model_reads_the_clouds_in_its_denoiser_as_pytorch_does() {
    let (_dir, model) = train_and_export(&["--clearance", "--points", "32"]);
    common::run_python("sharpen_clearance.py", &[&model]);
    let (out, log) = model_check(&model);
    assert!(out.status.success(), "{log}");
    let (worst, _) = rust_and_pytorch_trajectories(&model);
    assert!(
        worst < 1e-3,
        "Rust and PyTorch trajectories differ by {worst}"
    );
}

/// The largest difference between the Rust and PyTorch trajectories of the demo's movable pose
/// for the same noise (world frame, metres), and between the two sides' text states.
fn rust_and_pytorch_trajectories(model_dir: &Path) -> (f64, f64) {
    let scene = demo();
    let mut sampler = DiffusionSampler::load(model_dir).expect("model loads");
    let grounded = sport_viz::language::ground(&scene, DEMO_CMD).unwrap();
    let ids: Vec<u16> = scene.objects.iter().map(|o| o.id).collect();
    let clouds = sport_viz::cloud::object_clouds(
        &scene.camera,
        scene.images.as_ref(),
        &ids,
        sport_viz::cloud::DEFAULT_POINTS_PER_OBJECT,
    )
    .unwrap();
    let clouds = sport_viz::cloud::ObjectCloud::with_roles(clouds, &grounded);
    let inputs = sampler.inputs(&scene, DEMO_CMD, &clouds).unwrap();
    let steps = sampler.model.meta.schedule.steps();
    // Deterministic "normals" (any fixed numbers do: both sides read the same table).
    let noise: Vec<[f32; 9]> = (0..=steps)
        .map(|s| std::array::from_fn(|k| ((s * 9 + k) as f32 * 0.618).sin() * 1.3))
        .collect();
    let mut traj = Trajectory(vec![]);
    sampler
        .run_steps(&inputs, &mut TableNoise(noise.clone()), &mut traj, None)
        .unwrap();
    let meta = sampler.model.meta.clone();
    // In the world frame: the model frame's vectors moved back linearly (no Gram-Schmidt, so
    // the noisy early steps compare too); Python computes its own frame from the world poses.
    let m = inputs.world_from_model;
    let rust: Vec<[f32; 9]> = traj
        .0
        .iter()
        .map(|v| {
            let p = meta.denormalise(v);
            let t = m * Vec3::new(p[0], p[1], p[2]);
            let a = m.rotation * Vec3::new(p[3], p[4], p[5]);
            let b = m.rotation * Vec3::new(p[6], p[7], p[8]);
            [t.x, t.y, t.z, a.x, a.y, a.z, b.x, b.y, b.z]
        })
        .collect();
    assert_eq!(rust.len(), steps + 1);

    let dir = common::tempdir().unwrap();
    // The table's slot stands at the table frame, the world's.
    let poses: Vec<[f32; 9]> = inputs
        .ids
        .iter()
        .zip(&inputs.object_type)
        .map(|(id, ty)| match *ty {
            sport_viz::model::sport::TYPE_TABLE => {
                pose9_from_pose(&sport_viz::geometry::Pose3::IDENTITY)
            }
            _ => pose9_from_pose(&scene.object(*id).unwrap().world_from_object),
        })
        .collect();
    let p = inputs.points;
    let input = serde_json::json!({
        "model_dir": model_dir,
        "command": DEMO_CMD,
        "text_hidden": inputs.text.hidden.chunks(384).collect::<Vec<_>>(),
        "clouds": inputs.clouds.chunks(p * 3).map(|c| c.chunks(3).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "object_type": inputs.object_type,
        "poses": poses,
        "camera": pose9_from_pose(&scene.camera.world_from_camera),
        "movable_slot": inputs.movable_slot,
        "noise_init": noise[0],
        "noise_steps": noise[1..].to_vec(),
    });
    let (inp, outp) = (dir.path().join("in.json"), dir.path().join("out.json"));
    std::fs::write(&inp, serde_json::to_vec(&input).unwrap()).unwrap();
    common::run_python("torch_sampler.py", &[&inp, &outp]);
    let out: serde_json::Value = serde_json::from_slice(&std::fs::read(&outp).unwrap()).unwrap();
    // The same ONNX text encoder and tokenizer on both sides.
    assert_eq!(
        out["python_tokens"].as_u64().unwrap() as usize,
        inputs.text.tokens
    );
    let text_diff = out["text_hidden_max_abs_diff"].as_f64().unwrap();
    assert!(text_diff < 1e-4, "text states differ by {text_diff}");
    let torch: Vec<Vec<f64>> = serde_json::from_value(out["trajectory"].clone()).unwrap();
    assert_eq!(torch.len(), rust.len());
    let mut worst = 0.0f64;
    for (r, t) in rust.iter().zip(&torch) {
        for k in 0..9 {
            worst = worst.max((r[k] as f64 - t[k]).abs());
        }
    }
    (worst, text_diff)
}

/// Runs the demo command with `extra` options, saves the recording and checks it with the stock
/// Rerun tools (`check_rrd.py`): its summary, which verified.
fn record_demo(extra: &[&str]) -> serde_json::Value {
    let dir = common::tempdir().unwrap();
    let rrd = dir.path().join("demo.rrd");
    let out = common::sport_viz()
        .args(["scenes/demo.mcap", "--cmd", DEMO_CMD])
        .args(extra)
        .arg("--save")
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", common::text(&out));
    let check = common::run_python("check_rrd.py", &[&rrd]);
    let v: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
    assert_eq!(v["verify_rc"], 0);
    v
}

#[test]
fn a_diffusion_run_records_all_200_denoising_steps() {
    let v = record_demo(&["--samples", "1", "--steps", "200"]);
    assert_eq!(v["rows"]["denoise_step"], 201, "x_T and 200 steps: {v}");
    let entities: Vec<String> = serde_json::from_value(v["entities"].clone()).unwrap();
    for e in [
        "/world/denoise/0",
        "/world/denoise/0/cloud",
        "/world/denoise/0/axes",
        "/world/denoise_path/0",
        "/plots/denoise/margin_m/0",
        "/plots/denoise/inside/0",
        // The model's imagination: the predicted x0 at every step, and its margin.
        "/world/denoise_x0/0",
        "/world/denoise_x0/0/cloud",
        "/plots/denoise/x0_margin_m/0",
        // Physics guidance (the committed model's default) per step.
        "/plots/denoise/guidance_cost_m/0",
        "/plots/denoise/guidance_push_m/0",
    ] {
        assert!(entities.iter().any(|x| x == e), "{e} missing: {entities:?}");
    }
    assert!(
        v["rows"]["sim_time"].as_u64().unwrap() > 1,
        "the settle follows"
    );
}

/// The model's belief: with K samples every sample is a candidate (coloured by verdict) and the
/// recording holds a top-down density image of them over the table with the region outlined.
#[test]
fn k_samples_record_every_sample_and_their_density_over_the_table() {
    // No redraws: the K of one batch are what is recorded.
    let v = record_demo(&["--samples", "8", "--steps", "20", "--redraws", "0"]);
    assert_eq!(v["rows"]["candidate"], 8, "{v}");
    let entities: Vec<String> = serde_json::from_value(v["entities"].clone()).unwrap();
    assert!(entities.iter().any(|x| x == "/density"), "{entities:?}");
}

/// The density image: brightest where the samples are, the region in its colour.
#[test]
fn density_image_peaks_where_the_samples_are() {
    let scene = demo();
    let region = vec![
        sport_viz::geometry::Vec3::new(-0.1, -0.1, 0.0),
        sport_viz::geometry::Vec3::new(0.1, 0.1, 0.0),
    ];
    let samples = vec![([0.05, 0.05, 0.0], true); 5];
    let img = sport_viz::viz::report::density_image(&scene, 1, &region, &samples, 200, 0.02);
    let redness = |p: [u8; 3]| p[0] as i32 - p[1] as i32;
    let at = |x: f32, y: f32| {
        let (mut best, mut d) = (0, f32::INFINITY);
        for v in 0..img.height {
            for u in 0..img.width {
                let w = img.world_of(u, v);
                let e = (w[0] - x).powi(2) + (w[1] - y).powi(2);
                if e < d {
                    d = e;
                    best = v * img.width + u;
                }
            }
        }
        img.pixels[best]
    };
    assert!(redness(at(0.07, 0.05)) > redness(at(-0.25, -0.2)) + 60);
    assert!(img.pixels.contains(&sport_viz::viz::report::REGION_RGB));
}

#[test]
fn same_seed_same_placement_other_seed_other_placement() {
    let scene = demo();
    let run = |seed| {
        let mut s = DiffusionSampler::load(&default_model_dir())
            .unwrap()
            .seed(seed);
        pipeline::run_with(&scene, DEMO_CMD, &RunOptions::default(), &mut s, &mut ())
            .unwrap()
            .goal_pose
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
}

fn copy_model(to: &Path) {
    for f in ["encoder.onnx", "denoiser.onnx", "model.pt"] {
        std::fs::copy(default_model_dir().join(f), to.join(f)).unwrap();
    }
}

#[test]
fn bad_model_files_are_clear_errors() {
    let dir = common::tempdir().unwrap();
    // Missing folder / file.
    let e = SportModel::load(&dir.path().join("nope")).err().unwrap();
    assert!(matches!(e, ModelError::FileMissing { .. }), "{e}");
    assert!(e.to_string().contains("--model"), "{e}");
    // Not an ONNX file at all.
    copy_model(dir.path());
    std::fs::write(dir.path().join("denoiser.onnx"), b"not a model").unwrap();
    let e = SportModel::load(dir.path()).err().unwrap();
    assert!(matches!(e, ModelError::BadModel { .. }), "{e}");
    // A real ONNX graph of the wrong kind (the encoder where the denoiser should be).
    copy_model(dir.path());
    std::fs::copy(
        dir.path().join("encoder.onnx"),
        dir.path().join("denoiser.onnx"),
    )
    .unwrap();
    let e = SportModel::load(dir.path()).err().unwrap().to_string();
    assert!(
        e.contains("denoiser.onnx") && e.contains("has no input"),
        "{e}"
    );
    // Truncated graph.
    copy_model(dir.path());
    let bytes = std::fs::read(dir.path().join("encoder.onnx")).unwrap();
    std::fs::write(dir.path().join("encoder.onnx"), &bytes[..bytes.len() / 2]).unwrap();
    let e = SportModel::load(dir.path()).err().unwrap();
    assert!(matches!(e, ModelError::BadModel { .. }), "{e}");

    // The CLI says so and exits 1 without a panic or a recording.
    let rrd = dir.path().join("x.rrd");
    let out = common::sport_viz()
        .args(["scenes/demo.mcap", "--cmd", DEMO_CMD, "--model"])
        .arg(dir.path())
        .arg("--save")
        .arg(&rrd)
        .output()
        .unwrap();
    let log = common::text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("error:") && log.contains("encoder.onnx"),
        "{log}"
    );
    assert!(!log.contains("panicked"), "{log}");
    assert!(!rrd.exists());
}

#[test]
fn a_missing_onnx_runtime_is_a_clear_error() {
    let out = common::sport_viz()
        .args(["scenes/demo.mcap", "--cmd", DEMO_CMD])
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    let log = common::text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("ONNX Runtime") && log.contains("ORT_DYLIB_PATH"),
        "{log}"
    );
    assert!(!log.contains("panicked"), "{log}");
}

/// Trains a tiny model for 3 steps on the committed 12-instance sample and exports it.
fn train_and_export(extra: &[&str]) -> (common::TempDir, std::path::PathBuf) {
    let dir = common::tempdir().unwrap();
    let run = dir.path().join("run");
    let model = dir.path().join("model");
    let train = std::process::Command::new(common::python())
        .current_dir(common::repo().join("training"))
        .args([
            "-m",
            "sport_train.train",
            "--data",
            "../scenes/dataset-sample",
            "--steps",
            "3",
        ])
        .args([
            "--batch",
            "4",
            "--draws",
            "2",
            "--d-model",
            "32",
            "--layers",
            "1",
        ])
        .args([
            "--val-fraction",
            "0.25",
            "--val-every",
            "3",
            "--no-progress",
        ])
        .args(extra)
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    assert!(train.status.success(), "{}", common::text(&train));
    let export = std::process::Command::new(common::python())
        .current_dir(common::repo().join("training"))
        .args(["-m", "sport_train.export", "--checkpoint"])
        .arg(run.join("checkpoint.pt"))
        .arg("--out")
        .arg(&model)
        .output()
        .unwrap();
    assert!(export.status.success(), "{}", common::text(&export));
    (dir, model)
}

/// `sport-viz model check MODEL`: its output and its log.
fn model_check(model: impl AsRef<std::ffi::OsStr>) -> (std::process::Output, String) {
    let out = common::sport_viz()
        .args(["model", "check"])
        .arg(model)
        .output()
        .unwrap();
    let log = common::text(&out);
    (out, log)
}

/// The CI smoke test of the whole model path: train a few steps on the committed 12-instance
/// sample, export, and sample with the export from Rust.
#[test]
fn a_freshly_trained_export_loads_and_samples_from_rust() {
    let (_dir, model) = train_and_export(&[]);
    let mut s = DiffusionSampler::load(&model).expect("fresh export loads");
    assert_eq!(s.model.meta.d_model, 32);
    assert_eq!(s.model.meta.point_encoder, "pointnet");
    assert!(!s.model.meta.free_references);
    let report = pipeline::run_with(&demo(), DEMO_CMD, &RunOptions::default(), &mut s, &mut ())
        .expect("an untrained model still yields a pose");
    assert!(report.goal_pose.translation.is_finite());
    // Another width and depth than the committed model (d_model 32, one layer): the folder
    // matches the interface, and `model check` places with it.
    let (out, log) = model_check(&model);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("sport.d_model = 32") && log.contains("a placement on a generated scene"),
        "{log}"
    );
    assert!(log.contains("ok: the model matches the interface"), "{log}");
}

/// `sport-viz model check` on the committed model passes; on a folder broken three ways
/// (tests/py/break_model.py) it names each piece and what to do, and exits 1.
#[test]
fn model_check_passes_the_committed_model_and_names_each_broken_piece() {
    let (out, log) = model_check(default_model_dir());
    assert!(out.status.success(), "{log}");
    assert!(log.contains("denoiser.onnx input 'poses'"), "{log}");
    let dir = common::tempdir().unwrap();
    let broken = dir.path().join("broken");
    common::run_python("break_model.py", &[&default_model_dir(), &broken]);
    let (out, log) = model_check(&broken);
    assert_eq!(out.status.code(), Some(1), "{log}");
    for want in [
        "denoiser.onnx metadata 'sport.betas': missing",
        "denoiser.onnx input 'poses': dimension 0 (batch) is fixed at 2",
        "encoder.onnx output 'shape': dimension 2 is 64, expected 65 (sport.shape_dim)",
        "fix:",
    ] {
        assert!(log.contains(want), "{want} not in:\n{log}");
    }
    assert!(!log.contains("panicked"), "{log}");
    // A folder with nothing in it.
    let (out, log) = model_check(dir.path());
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("encoder.onnx") && log.contains("does not exist"),
        "{log}"
    );
}

/// The Point Cloud Transformer encoder (kNN + offset-attention) exports to ONNX ops that the
/// Rust runtime runs, at the 128 points per object Rust feeds it.
#[test]
fn a_point_cloud_transformer_export_samples_from_rust() {
    let (_dir, model) = train_and_export(&["--point-encoder", "pct", "--points", "128"]);
    let mut s = DiffusionSampler::load(&model).expect("PCT export loads");
    assert_eq!(s.model.meta.point_encoder, "pct");
    assert_eq!(s.model.meta.points_per_object, 128);
    let report = pipeline::run_with(&demo(), DEMO_CMD, &RunOptions::default(), &mut s, &mut ())
        .expect("samples");
    assert!(report.goal_pose.translation.is_finite());
}

/// The ablation hooks end to end: free reference poses, a fine-tuned text encoder (exported
/// beside the model and picked up by Rust), a fraction of the data.
#[test]
fn an_ablation_export_samples_from_rust() {
    let (_dir, model) = train_and_export(&[
        "--free-references",
        "--train-text-encoder",
        "--fraction",
        "0.5",
    ]);
    assert!(model.join("text_encoder.onnx").is_file());
    let mut s = DiffusionSampler::load(&model).expect("ablation export loads");
    assert!(s.model.meta.free_references);
    assert!(s.model.meta.text_encoder.contains("fine-tuned"));
    let scene = demo();
    let mut steps = StepCount(0, 0);
    let report = pipeline::run_with(&scene, DEMO_CMD, &RunOptions::default(), &mut s, &mut steps)
        .expect("samples");
    assert!(report.goal_pose.translation.is_finite());
    assert_eq!(steps.0, 201, "every step reported");
    assert_eq!(
        steps.1, 1,
        "one movable pose per step (references are denoised, not reported)"
    );
}

/// The world z a model-frame pose vector at (`x`, `y`, height 0), unturned, decodes to.
fn decoded_z(
    inputs: &sport_viz::model::sport::SceneInputs,
    meta: &sport_viz::model::sport::ModelMeta,
    x: f32,
    y: f32,
) -> f32 {
    let v: PoseVec = [x, y, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    inputs.world_from_object(meta, &v).unwrap().translation.z
}

/// The model-frame xy of the (first) reference object's pose.
fn reference_xy(inputs: &sport_viz::model::sport::SceneInputs) -> (f32, f32) {
    let k = (0..inputs.objects())
        .find(|&k| inputs.object_type[k] == sport_viz::model::sport::TYPE_REFERENCE)
        .unwrap();
    (inputs.poses[k * 9], inputs.poses[k * 9 + 1])
}

/// An above-support export (`--height above-support`, `geometry::support`): Rust reads
/// `sport.height` and decodes a sampled z as the height above the seen clouds under the sampled
/// xy, so the same vector rests on a reference over it and on the table away from everything.
#[test]
fn an_above_support_export_decodes_the_height_on_the_seen_clouds() {
    let (_dir, model) = train_and_export(&["--height", "above-support"]);
    let mut s = DiffusionSampler::load(&model).expect("above-support export loads");
    assert_eq!(s.model.meta.height, HeightTarget::AboveSupport);
    let inputs = scene_inputs(&mut s, "scenes/demo.mcap", DEMO_CMD);
    let (map, _) = inputs
        .support
        .as_ref()
        .expect("the model keeps a support map");
    assert!(
        !map.is_empty(),
        "the other objects' clouds fill the height map"
    );
    let meta = s.model.meta.clone();
    let at = |x: f32, y: f32| decoded_z(&inputs, &meta, x, y);
    let (px, py) = reference_xy(&inputs);
    let on_plate = at(px, py);
    assert!(
        on_plate > 0.005,
        "over the plate the goal rests on its seen top, not on the table: z = {on_plate}"
    );
    assert!(
        at(px + 4.0, py + 4.0).abs() < 1e-6,
        "1 m away it rests on the table"
    );
    let report = pipeline::run_with(&demo(), DEMO_CMD, &RunOptions::default(), &mut s, &mut ())
        .expect("samples");
    assert!(report.goal_pose.translation.is_finite());
}

/// An above-columns export (`--height above-columns`): Rust reads it and decodes over each
/// object's whole footprint, never lower than the above-support rule on the same clouds.
#[test]
fn an_above_columns_export_decodes_over_the_footprints_never_below_the_cells() {
    let (_dir, model) = train_and_export(&["--height", "above-columns"]);
    let mut s = DiffusionSampler::load(&model).expect("above-columns export loads");
    assert_eq!(s.model.meta.height, HeightTarget::AboveColumns);
    let columns = scene_inputs(&mut s, "scenes/demo.mcap", DEMO_CMD);
    let meta = s.model.meta.clone();
    s.model.meta.height = HeightTarget::AboveSupport;
    let cells = scene_inputs(&mut s, "scenes/demo.mcap", DEMO_CMD);
    let z = |inputs: &sport_viz::model::sport::SceneInputs, x: f32, y: f32| -> f32 {
        let v: PoseVec = [x, y, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        inputs.world_from_object(&meta, &v).unwrap().translation.z
    };
    let mut higher = 0;
    for i in -10..=10 {
        for j in -10..=10 {
            let (x, y) = (i as f32 * 0.1, j as f32 * 0.1);
            let (c, k) = (z(&columns, x, y), z(&cells, x, y));
            assert!(c >= k - 1e-6, "at ({x}, {y}): columns {c} below cells {k}");
            higher += usize::from(c > k + 1e-4);
        }
    }
    assert!(higher > 0, "the footprints' insides lift some goals");
    s.model.meta.height = HeightTarget::AboveColumns;
    let report = pipeline::run_with(&demo(), DEMO_CMD, &RunOptions::default(), &mut s, &mut ())
        .expect("samples");
    assert!(report.goal_pose.translation.is_finite());
}

struct StepCount(usize, usize);

impl sport_viz::sampler::SamplerObserver for StepCount {
    fn on_denoise_step(&mut self, step: &sport_viz::sampler::DenoiseStep) {
        self.0 += 1;
        self.1 = step.world_from_object.len();
    }
}
impl sport_viz::physics::SettleObserver for StepCount {
    fn on_step(&mut self, _: usize, _: f32, _: &[sport_viz::physics::BodyState]) {}
}
impl sport_viz::pipeline::RunObserver for StepCount {}

#[test]
fn interactive_mode_steps_prints_and_resamples() {
    let dir = common::tempdir().unwrap();
    let rrd = dir.path().join("i.rrd");
    let scene = demo();
    let mut sampler = DiffusionSampler::load(&default_model_dir()).unwrap();
    let mut rec = sport_viz::viz::Recording::start(
        "interactive",
        &sport_viz::viz::Sinks {
            save: Some(rrd.clone()),
            connect: None,
        },
    )
    .unwrap();
    let script = "n\np\nt 150\nbogus\ns 9\nq\n";
    let mut out = Vec::new();
    let results = sport_viz::viz::interactive::run(
        &scene,
        DEMO_CMD,
        &RunOptions::default(),
        &mut sampler,
        &mut rec,
        script.as_bytes(),
        &mut out,
    );
    rec.finish().unwrap();
    let out = String::from_utf8(out).unwrap();
    assert_eq!(results.len(), 2, "one run, then the resample:\n{out}");
    assert!(results.iter().all(|r| r.is_ok()));
    assert!(out.contains("step 0/200"), "{out}");
    assert!(out.contains("step 1/200"), "{out}");
    assert!(out.contains("sample 0: t = ("), "p prints the pose:\n{out}");
    assert!(
        out.contains("step 150/200"),
        "t 150 runs to step 150:\n{out}"
    );
    assert!(
        out.contains("commands:"),
        "an unknown command shows the help:\n{out}"
    );
    assert!(out.contains("resampling with seed 9"), "{out}");
    assert!(rrd.exists());
}

fn scene_inputs(
    sampler: &mut DiffusionSampler,
    file: &str,
    cmd: &str,
) -> sport_viz::model::sport::SceneInputs {
    let scene = read_scene(&common::repo().join(file)).unwrap();
    let grounded = sport_viz::language::ground(&scene, cmd).unwrap();
    let ids: Vec<u16> = scene.objects.iter().map(|o| o.id).collect();
    let clouds = sport_viz::cloud::ObjectCloud::with_roles(
        sport_viz::cloud::object_clouds(&scene.camera, scene.images.as_ref(), &ids, 512).unwrap(),
        &grounded,
    );
    sampler.inputs(&scene, cmd, &clouds).unwrap()
}

#[test]
fn several_scenes_in_one_denoiser_call_match_separate_calls() {
    let mut s = DiffusionSampler::load(&default_model_dir()).unwrap();
    let a = scene_inputs(&mut s, "scenes/demo.mcap", DEMO_CMD);
    let clutter = read_scene(&common::repo().join("scenes/clutter.mcap")).unwrap();
    let cmd_b = clutter.instructions[0].text.clone();
    let b = scene_inputs(&mut s, "scenes/clutter.mcap", &cmd_b);
    assert!(
        a.objects() != b.objects() || a.text.tokens != b.text.tokens,
        "the test needs padding"
    );
    let (ea, eb) = (s.model.encode(&a).unwrap(), s.model.encode(&b).unwrap());
    let xa: Vec<PoseVec> = (0..3)
        .map(|i| std::array::from_fn(|k| (i * 9 + k) as f32 * 0.1 - 1.0))
        .collect();
    let xb: Vec<PoseVec> = (0..2)
        .map(|i| std::array::from_fn(|k| 0.5 - (i + k) as f32 * 0.07))
        .collect();
    let alone_a = s.model.denoise(&a, &ea, &xa, 120).unwrap();
    let alone_b = s.model.denoise(&b, &eb, &xb, 120).unwrap();
    let both = s
        .model
        .denoise_scenes(&[(&a, &ea, &xa), (&b, &eb, &xb)], 120)
        .unwrap();
    for (one, batched) in [(&alone_a, &both[0]), (&alone_b, &both[1])] {
        assert_eq!(one.len(), batched.len());
        for (u, v) in one.iter().zip(batched.iter()) {
            for k in 0..9 {
                assert!((u[k] - v[k]).abs() < 1e-4, "{} vs {}", u[k], v[k]);
            }
        }
    }
}

/// Collects every candidate the sampler reports.
/// The candidates a sampler reports, and the observed scene it drew them on.
struct Candidates(
    Vec<sport_viz::sampler::Candidate>,
    Option<sport_viz::scene::Scene>,
);

impl sport_viz::sampler::SamplerObserver for Candidates {
    fn on_candidate(&mut self, c: &sport_viz::sampler::Candidate) {
        self.0.push(c.clone());
    }
}
impl sport_viz::physics::SettleObserver for Candidates {
    fn on_step(&mut self, _: usize, _: f32, _: &[sport_viz::physics::BodyState]) {}
}
impl sport_viz::pipeline::RunObserver for Candidates {
    fn on_observed_scene(&mut self, observed: &sport_viz::scene::Scene) {
        self.1 = Some(observed.clone());
    }
}

/// Whether candidate `c` passes every check a verified selection makes on the `observed` scene:
/// the rapier realism check and clear of the neighbours' hidden backs.
fn passes_on(
    observed: &sport_viz::scene::Scene,
    movable: &sport_viz::scene::SceneObject,
    c: &sport_viz::sampler::Candidate,
) -> bool {
    use sport_viz::physics::{check_placement, BodySpec, RealismThresholds};
    c.hidden_points == 0
        && check_placement(
            &observed.table,
            &BodySpec::all_except(&observed.objects, movable.id),
            &BodySpec::at(movable, c.world_from_object),
            &RealismThresholds::default(),
            &mut (),
        )
        .unwrap()
        .realistic
}

fn sampler_with(
    options: sport_viz::sampler::diffusion::DiffusionOptions,
) -> Result<DiffusionSampler, ModelError> {
    DiffusionSampler::load(&default_model_dir())
        .expect("model loads")
        .options(options)
}

/// Regression (2026-12-22): the least penetrating selection keeps no realism verdicts, and
/// with the product's sideways moves set the sampler indexed them anyway and panicked. Every
/// selection samples with every product option set.
#[test]
fn the_least_penetrating_selection_with_the_product_moves_set_samples_without_panicking() {
    use sport_viz::sampler::diffusion::{DiffusionOptions, Selection};
    let scene = demo();
    for select in [Selection::Penetration, Selection::Physics, Selection::Full] {
        let mut s = sampler_with(DiffusionOptions {
            select,
            ..DiffusionOptions::product()
        })
        .unwrap();
        let report = pipeline::run_with(&scene, DEMO_CMD, &RunOptions::default(), &mut s, &mut ())
            .expect("samples");
        assert!(report.candidates_tried >= 1);
    }
}

/// A huge `--nudge-mm` would be rings without end (24 realism checks each): it is refused with
/// the bound, as NaN and negative lengths are.
#[test]
fn an_unbounded_sideways_move_is_refused_not_run_for_ever() {
    use sport_viz::sampler::diffusion::{DiffusionOptions, MAX_NUDGE_M};
    for nudge_m in [1e6, MAX_NUDGE_M + 0.01, -0.01, f32::NAN] {
        let err = sampler_with(DiffusionOptions {
            nudge_m,
            ..DiffusionOptions::product()
        })
        .err()
        .expect("refused");
        assert!(err.to_string().contains("--nudge-mm"), "{err}");
    }
    assert!(sampler_with(DiffusionOptions {
        nudge_m: MAX_NUDGE_M,
        ..DiffusionOptions::product()
    })
    .is_ok());
}

/// `--select physics|full`: the returned sample is a verified one whenever any of the K is.
#[test]
fn verified_selection_never_returns_an_unverified_sample_when_a_verified_one_exists() {
    use sport_viz::physics::{check_placement, BodySpec, RealismThresholds};
    use sport_viz::sampler::diffusion::{DiffusionOptions, Selection};
    let scene = demo();
    for (select, cmd) in [
        (Selection::Physics, DEMO_CMD),
        (Selection::Full, DEMO_CMD),
        (
            Selection::Physics,
            "put the orange can behind the blue plate",
        ),
    ] {
        let mut s = sampler_with(DiffusionOptions {
            samples: 8,
            select,
            steps: Some(20),
            ..DiffusionOptions::default()
        })
        .unwrap();
        let mut seen = Candidates(vec![], None);
        let report = pipeline::run_with(&scene, cmd, &RunOptions::default(), &mut s, &mut seen)
            .expect("samples");
        assert_eq!(seen.0.len(), 8, "every candidate is reported");
        let accepted: Vec<_> = seen.0.iter().filter(|c| c.accepted).collect();
        assert_eq!(accepted.len(), 1, "exactly one candidate is accepted");
        // Selection verifies on the scene the sampler saw (the observed hulls, in their own
        // frames); the goal is the accepted pose applied to the real object.
        let observed = seen
            .1
            .clone()
            .expect("the pipeline reports the observed scene");
        let movable = observed.object(report.grounded.movable_id).unwrap();
        let truth = scene.object(movable.id).unwrap();
        let goal = accepted[0].world_from_object
            * movable.world_from_object.inverse()
            * truth.world_from_object;
        assert!((goal.translation - report.goal_pose.translation).length() < 1e-5);
        let others = BodySpec::all_except(&observed.objects, movable.id);
        let verified = |c: &sport_viz::sampler::Candidate| {
            let r = check_placement(
                &observed.table,
                &others,
                &BodySpec::at(movable, c.world_from_object),
                &RealismThresholds::default(),
                &mut (),
            )
            .unwrap();
            r.realistic && (select != Selection::Full || c.verdict.holds)
        };
        if seen.0.iter().any(verified) {
            assert!(
                verified(accepted[0]),
                "{select:?}: a verified candidate existed but an unverified one was returned"
            );
            // ... and the first verified one in the order drawn.
            let first = seen.0.iter().find(|c| verified(c)).unwrap();
            assert_eq!(first.index, accepted[0].index);
        }
    }
}

/// `--steps N` < T runs DDIM on the same model: N denoiser calls, deterministic in the seed.
#[test]
fn ddim_runs_the_requested_steps_on_the_same_model_deterministically() {
    use sport_viz::sampler::diffusion::DiffusionOptions;
    let scene = demo();
    let run = |seed: u64| {
        let mut s = sampler_with(DiffusionOptions {
            steps: Some(20),
            ..DiffusionOptions::default()
        })
        .unwrap()
        .seed(seed);
        let mut steps = StepCount(0, 0);
        let r = pipeline::run_with(&scene, DEMO_CMD, &RunOptions::default(), &mut s, &mut steps)
            .expect("samples");
        (r.goal_pose, steps.0)
    };
    let (a, reported) = run(3);
    assert_eq!(reported, 21, "x_T and each of the 20 steps");
    assert!(a.translation.is_finite());
    assert_eq!(a, run(3).0);
    assert_ne!(a, run(4).0);
    for bad in [0, 201] {
        let err = sampler_with(DiffusionOptions {
            steps: Some(bad),
            ..DiffusionOptions::default()
        })
        .err()
        .expect("out-of-range steps are refused");
        assert!(err.to_string().contains("--steps"), "{err}");
    }
    // A fast solver without fewer steps would silently be DDPM: refused, saying what to give.
    for steps in [None, Some(200)] {
        let err = sampler_with(DiffusionOptions {
            steps,
            solver: sport_viz::sampler::diffusion::Solver::DpmSolver,
            ..DiffusionOptions::default()
        })
        .err()
        .expect("dpm-solver at T steps is refused");
        assert!(err.to_string().contains("--steps N below 200"), "{err}");
    }
}

/// `--guidance`: physics guidance lowers the penetration it follows, on the same samples.
#[test]
fn physics_guidance_lowers_the_penetration_of_the_samples() {
    use sport_viz::sampler::diffusion::DiffusionOptions;
    let scene = demo();
    // "behind the plate" among the demo's objects: samples often touch something.
    let cmd = "put the orange can behind the blue plate";
    let penetration = |guidance: f32| {
        let mut s = sampler_with(DiffusionOptions {
            samples: 16,
            steps: Some(50),
            guidance: Some(guidance),
            ..DiffusionOptions::default()
        })
        .unwrap()
        .seed(11);
        let mut seen = Candidates(vec![], None);
        pipeline::run_with(&scene, cmd, &RunOptions::default(), &mut s, &mut seen)
            .expect("samples");
        assert_eq!(seen.0.len(), 16);
        seen.0.iter().map(|c| c.penetration_m).sum::<f32>()
    };
    let (off, on) = (penetration(0.0), penetration(1.0));
    eprintln!("total penetration of 16 samples: {off:.4} m unguided, {on:.4} m guided");
    assert!(on <= off, "guided {on} vs unguided {off}");
    assert!(on < 0.003 * 16.0, "guided samples still penetrate: {on}");
    let err = sampler_with(DiffusionOptions {
        guidance: Some(-1.0),
        ..DiffusionOptions::default()
    })
    .err()
    .expect("negative guidance is refused");
    assert!(err.to_string().contains("--guidance"), "{err}");
}

/// `eval --compare-model`: a barely trained model against the committed one on the same
/// instances: the differing instances are listed, each with a recording of both goals.
#[test]
fn compare_model_lists_the_differences_and_records_both_goals() {
    let (_dir, model_b) = train_and_export(&[]);
    let out_dir = common::tempdir().unwrap();
    let out = common::sport_viz()
        .args([
            "eval",
            "--instances",
            "6",
            "--steps",
            "10",
            "--json",
            "--compare-model",
        ])
        .arg(&model_b)
        .arg("--triage")
        .arg(out_dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", common::text(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let a: Vec<serde_json::Value> = serde_json::from_value(v["a"]["results"].clone()).unwrap();
    let b: Vec<serde_json::Value> = serde_json::from_value(v["b"]["results"].clone()).unwrap();
    let differ = a
        .iter()
        .zip(&b)
        .filter(|(x, y)| x["success"] != y["success"])
        .count();
    let diffs = v["differences"].as_array().unwrap();
    assert_eq!(diffs.len(), differ);
    assert!(
        differ >= 2,
        "a 3-step model differs from the committed one: {v}"
    );
    let first = diffs[0]["recording"].as_str().unwrap();
    let check = common::run_python("check_rrd.py", &[&out_dir.path().join(first)]);
    let c: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
    assert_eq!(c["verify_rc"], 0);
    let entities: Vec<String> = serde_json::from_value(c["entities"].clone()).unwrap();
    for e in [
        "/world/compare/goal/mesh",
        "/compare",
        "/world/sampler/pose/mesh",
    ] {
        assert!(entities.iter().any(|x| x == e), "{e} missing: {entities:?}");
    }
}

/// Evaluation's `()` observer skips the per-step poses and verdicts; the placement must not
/// depend on whether anyone watched the steps.
#[test]
fn an_unobserved_run_places_exactly_where_an_observed_one_does() {
    let scene = demo();
    let options = sport_viz::sampler::diffusion::DiffusionOptions {
        steps: Some(20),
        samples: 2,
        ..Default::default()
    };
    let run = |observer: &mut dyn sport_viz::pipeline::RunObserver| {
        let mut s = DiffusionSampler::load(&default_model_dir())
            .unwrap()
            .options(options)
            .unwrap()
            .seed(11);
        pipeline::run_with(&scene, DEMO_CMD, &RunOptions::default(), &mut s, observer)
            .expect("samples")
    };
    let mut steps = StepCount(0, 0);
    let watched = run(&mut steps);
    let unwatched = run(&mut ());
    assert_eq!(steps.0, 21, "the watched run reported every DDIM step");
    assert_eq!(watched.goal_pose, unwatched.goal_pose);
    assert_eq!(watched.verdict, unwatched.verdict);
}

/// `bench --diffusion` times every Table 1 sampler row with DDPM and each fast solver in one
/// run (the figures docs/benchmarks.md quotes); fewer steps must be faster whatever else runs beside it.
#[test]
fn diffusion_bench_times_every_sampler_row_with_each_solver() {
    let report = sport_viz::bench::diffusion_latency(&default_model_dir(), 1, &[], &()).unwrap();
    assert_eq!(report.placements.len(), 4, "{report}");
    assert_eq!(report.fast.len(), sport_viz::bench::FAST_SOLVERS.len());
    for p in &report.placements {
        assert_eq!(p.fast_ms.len(), report.fast.len());
        for ms in &p.fast_ms {
            assert!(*ms > 0.0 && *ms < p.ddpm_ms, "{report}");
        }
    }
    let text = report.to_string();
    for needle in [
        "dpm-solver 10 steps",
        "ddim 20 steps",
        "K = 8 (physics)",
        "bound for one sample",
    ] {
        assert!(text.contains(needle), "{needle} missing:\n{text}");
    }
}

/// `bench --diffusion` also times the placement the sideways moves exist for: with the committed
/// model every batch of it is blocked and the product default moves its goal; the moves cost
/// time only there, so with them the placement is slower.
#[test]
fn the_blocked_placement_bench_times_a_placement_that_is_blocked_and_moved() {
    let report = sport_viz::bench::blocked_placement(&default_model_dir(), 1, &()).unwrap();
    assert_eq!(report.drawn, 24, "{report}");
    let moved = report.nudge_m.expect("the product default moved the goal");
    assert!(moved > 0.0 && moved <= sport_viz::sampler::diffusion::PRODUCT_NUDGE_M + 1e-6);
    assert!(report.with_moves_ms > report.without_moves_ms, "{report}");
    assert!(report.to_string().contains("none passed"), "{report}");
}

/// A recording says how it was sampled: model, solver and steps, guidance and its clearance, K
/// and selection (and its sideways moves), where the height was decoded, in `/parse` as the
/// stock reader sees it.
#[test]
fn a_recording_says_which_solver_and_steps_sampled_it() {
    let v = record_demo(&[
        "--steps",
        "10",
        "--solver",
        "dpm-solver",
        "--samples",
        "2",
        "--select",
        "physics",
    ]);
    assert_parse_mentions(
        &v,
        &[
            "## How it sampled",
            "10 dpm-solver steps (the model was trained with 200)",
            "physics guidance 1, 15 mm clear of the other objects",
            "2 sample(s), selection `physics`, the pass with the most room to the neighbours (up to 40 mm)",
            "when every candidate is blocked, the least penetrating moved sideways by up to 40 mm",
            "relations other than \"on top of\" decode the height over the table",
            "sport-minilm",
        ],
    );
    // The paper's sampler says it decodes the model's own way, and moves nothing.
    let paper = record_demo(&["--guidance", "0", "--samples", "1", "--steps", "10"]);
    assert_parse_mentions(
        &paper,
        &["the height is decoded over the seen surfaces (the model's own rule)"],
    );
    assert!(
        !paper["parse"].as_str().unwrap_or("").contains("sideways"),
        "one sample is taken as drawn"
    );
    assert_eq!(v["rows"]["denoise_step"], 11, "x_T and 10 steps");
    assert_parse_mentions(&record_demo(&["--steps", "200"]), &["200 steps of DDPM"]);
}

/// Fails naming each of `needles` that a recording's `/parse` document (as `check_rrd.py`
/// read it) lacks.
fn assert_parse_mentions(v: &serde_json::Value, needles: &[&str]) {
    let parse = v["parse"].as_str().expect("a /parse document");
    for needle in needles {
        assert!(
            parse.contains(needle),
            "{needle} missing from /parse:\n{parse}"
        );
    }
}

/// The product's default sampler, as the recording says it sampled: 8 samples of 10-step
/// DPM-Solver++ and the first that passes the realism check (`DiffusionOptions::product`).
#[test]
fn the_default_run_samples_8_of_10_dpm_solver_steps_and_checks_physics() {
    let v = record_demo(&[]);
    assert_parse_mentions(
        &v,
        &[
            "10 dpm-solver steps (the model was trained with 200)",
            "8 sample(s), selection `physics`",
        ],
    );
    assert_eq!(v["rows"]["denoise_step"], 11, "x_T and 10 steps");
    // Each candidate with what the depth image hides of it, for triage.
    let entities: Vec<String> = serde_json::from_value(v["entities"].clone()).unwrap();
    assert!(
        entities
            .iter()
            .any(|e| e == "/plots/candidates/hidden_points"),
        "{entities:?}"
    );
    // One batch of 8, or up to two more while every candidate is blocked on the observed
    // scene; the verdict counts what the recording holds.
    let n = v["rows"]["candidate"].as_u64().unwrap();
    assert!(n % 8 == 0 && (8..=24).contains(&n), "{v}");
    assert!(
        v["verdict"]
            .as_str()
            .unwrap()
            .contains(&format!("{n} candidate(s) tried")),
        "{v}"
    );
    // A given --steps keeps its solver (DDIM below T) unless one is named.
    assert_parse_mentions(
        &record_demo(&["--steps", "20"]),
        &["20 ddim steps (the model was trained with 200)"],
    );
}

/// Text states are cached per command within a run: a repeated command (K samples, a
/// resample in `--interactive`, an evaluation's repeated command) is not encoded again, and
/// the cached states are exactly what the encoder gives.
#[test]
fn a_repeated_command_is_answered_from_the_text_cache() {
    let mut s = DiffusionSampler::load(&default_model_dir()).expect("committed model loads");
    let first = s.text.encode(DEMO_CMD).unwrap();
    assert_eq!(s.text.cache_hits(), 0);
    let again = s.text.encode(DEMO_CMD).unwrap();
    assert_eq!(s.text.cache_hits(), 1);
    assert_eq!(first, again);
    assert_eq!(s.text.encode_uncached(DEMO_CMD).unwrap(), first);
    let other = s
        .text
        .encode("put the orange can left of the blue plate")
        .unwrap();
    assert_eq!(s.text.cache_hits(), 1, "another command is encoded");
    assert_ne!(other, first);
    // Two placements of one command encode it once.
    let scene = demo();
    let opts = RunOptions::default();
    let hits = s.text.cache_hits();
    for _ in 0..2 {
        pipeline::run_with(&scene, DEMO_CMD, &opts, &mut s, &mut ()).unwrap();
    }
    assert_eq!(s.text.cache_hits(), hits + 1);
}

/// A model server (training/sport_train/serve.py) on an ephemeral loopback port, stopped when
/// dropped.
struct ModelServer {
    child: std::process::Child,
    url: String,
}

impl ModelServer {
    fn start(extra: &[&str]) -> ModelServer {
        use std::io::BufRead;
        let mut child = std::process::Command::new(common::python())
            .current_dir(common::repo().join("training"))
            .args(["-m", "sport_train.serve", "--checkpoint"])
            .arg(common::repo().join("models/sport-minilm/model.pt"))
            .args(["--port", "0", "--guidance", "1.0"])
            .args(extra)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let url = line
            .trim()
            .rsplit(' ')
            .next()
            .filter(|u| u.starts_with("tcp://"))
            .unwrap_or_else(|| panic!("the server did not start: {line:?}"))
            .to_string();
        ModelServer { child, url }
    }
}

impl Drop for ModelServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn goal_of(log: &str) -> [f64; 3] {
    let line = log
        .lines()
        .find(|l| l.starts_with("goal pose:"))
        .unwrap_or_else(|| panic!("no goal pose in:\n{log}"));
    let inside = line.split('(').nth(1).unwrap().split(')').next().unwrap();
    let v: Vec<f64> = inside
        .split(',')
        .map(|x| x.trim().parse().unwrap())
        .collect();
    [v[0], v[1], v[2]]
}

/// The committed model's PyTorch checkpoint served live (no export) samples the demo like its
/// ONNX export with the same seed and noise, and the recording says it came from the server.
#[test]
fn a_pytorch_checkpoint_served_live_samples_like_its_onnx_export() {
    let server = ModelServer::start(&[]);
    let dir = common::tempdir().unwrap();
    let run = |model: &str, rrd: &Path| {
        let out = common::sport_viz()
            .args([
                "scenes/demo.mcap",
                "--cmd",
                DEMO_CMD,
                "--steps",
                "10",
                // One sample: a selection among K could flip on float noise between the two.
                "--samples",
                "1",
                "--model",
                model,
            ])
            .arg("--save")
            .arg(rrd)
            .output()
            .unwrap();
        let log = common::text(&out);
        assert!(out.status.success(), "{model}: {log}");
        log
    };
    let served_rrd = dir.path().join("served.rrd");
    let served = run(&server.url, &served_rrd);
    let onnx = run(
        default_model_dir().to_str().unwrap(),
        &dir.path().join("onnx.rrd"),
    );
    let (a, b) = (goal_of(&served), goal_of(&onnx));
    for k in 0..3 {
        assert!((a[k] - b[k]).abs() <= 0.002, "served {a:?} vs ONNX {b:?}");
    }
    let check = common::run_python("check_rrd.py", &[&served_rrd]);
    let v: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
    assert_eq!(v["verify_rc"], 0);
    assert!(
        v.to_string().contains(&server.url),
        "the recording does not name the server: {v}"
    );
    // Evaluation on two threads (two connections), compared with the ONNX export on the same
    // instances and seeds.
    let out = common::sport_viz()
        .args([
            "eval",
            "--instances",
            "3",
            "--steps",
            "10",
            "--samples",
            "1",
            "--threads",
            "2",
            "--model",
        ])
        .arg(&server.url)
        .arg("--compare-model")
        .arg(common::repo().join("models/sport-minilm"))
        .output()
        .unwrap();
    let log = common::text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("0 instance(s) where A and B differ"), "{log}");
    // Triage of every instance with the served model.
    let triage = dir.path().join("triage");
    let out = common::sport_viz()
        .args([
            "eval",
            "--instances",
            "2",
            "--steps",
            "10",
            "--triage-all",
            "--model",
        ])
        .arg(&server.url)
        .arg("--triage")
        .arg(&triage)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", common::text(&out));
    assert!(triage.join("triage.rrd").is_file() && triage.join("index.html").is_file());
    // The interactive stepper on the served model: step, resample, quit.
    let out = common::output_with_stdin(
        common::sport_viz()
            .args([
                "scenes/demo.mcap",
                "--cmd",
                DEMO_CMD,
                "--steps",
                "10",
                "--interactive",
                "--model",
            ])
            .arg(&server.url)
            .arg("--save")
            .arg(dir.path().join("interactive.rrd")),
        b"n\ns 9\nq\n",
    );
    let log = common::text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("resampling with seed 9"), "{log}");
    // `model check` on the URL: the greeting and a placement.
    let (out, log) = model_check(&server.url);
    assert!(
        out.status.success() && log.contains("ok: the model matches"),
        "{log}"
    );
}

/// Servers that misbehave (wrong shapes, NaN, a crash mid-sample, no answer) or are not there:
/// clear errors naming the server and what went wrong; the run's recording is still written.
#[test]
fn a_misbehaving_or_absent_model_server_is_a_clear_error() {
    for (fault, want) in [
        ("wrong-shape", "expected [1, 4, 9]"),
        ("nan", "NaN or infinity"),
        ("disconnect", "closed the connection"),
        ("slow", "no answer to 'denoise' within 2 s"),
    ] {
        let server = ModelServer::start(&["--fault", fault]);
        let dir = common::tempdir().unwrap();
        let rrd = dir.path().join("run.rrd");
        let started = std::time::Instant::now();
        let out = common::sport_viz()
            .args([
                "scenes/demo.mcap",
                "--cmd",
                DEMO_CMD,
                "--steps",
                "10",
                "--samples",
                "1",
                "--model",
            ])
            .arg(&server.url)
            .arg("--save")
            .arg(&rrd)
            .env("SPORT_VIZ_SERVER_TIMEOUT_SECS", "2")
            .output()
            .unwrap();
        let log = common::text(&out);
        assert_eq!(out.status.code(), Some(2), "{fault}: {log}");
        assert!(
            log.contains(&server.url) && log.contains(want),
            "{fault}: {log}"
        );
        assert!(!log.contains("panicked"), "{fault}: {log}");
        assert!(rrd.exists(), "{fault}: no recording");
        assert!(
            started.elapsed().as_secs() < 30,
            "{fault}: {:?}",
            started.elapsed()
        );
    }
    let out = common::sport_viz()
        .args([
            "scenes/demo.mcap",
            "--cmd",
            DEMO_CMD,
            "--model",
            "tcp://127.0.0.1:9",
        ])
        .output()
        .unwrap();
    let log = common::text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("nothing is listening there") && log.contains("sport_train.serve"),
        "{log}"
    );
}

/// A served sampler (kind "sampler": whole samples with a score each, as a one-shot regressor
/// or a sample-and-score method would serve them): the run records every candidate with its
/// score and no denoising steps; a server whose scores are the wrong length is refused.
#[test]
fn a_served_sampler_returns_scored_candidates() {
    let server = ModelServer::start(&["--kind", "sampler"]);
    let dir = common::tempdir().unwrap();
    let rrd = dir.path().join("sampler.rrd");
    let out = common::sport_viz()
        .args([
            "scenes/demo.mcap",
            "--cmd",
            DEMO_CMD,
            "--samples",
            "4",
            "--redraws",
            "0",
            "--model",
        ])
        .arg(&server.url)
        .arg("--save")
        .arg(&rrd)
        .output()
        .unwrap();
    let log = common::text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("after 4 candidate(s)"), "{log}");
    let check = common::run_python("check_rrd.py", &[&rrd]);
    let v: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
    assert_eq!(v["verify_rc"], 0);
    let entities: Vec<String> = serde_json::from_value(v["entities"].clone()).unwrap();
    assert!(
        entities.iter().any(|e| e == "/plots/candidates/score"),
        "{entities:?}"
    );
    assert_eq!(v["rows"]["candidate"], 4, "{v}");
    // --steps means nothing to it.
    let out = common::sport_viz()
        .args([
            "scenes/demo.mcap",
            "--cmd",
            DEMO_CMD,
            "--steps",
            "10",
            "--model",
        ])
        .arg(&server.url)
        .output()
        .unwrap();
    let log = common::text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(log.contains("it takes no denoising steps"), "{log}");
    drop(server);
    let bad = ModelServer::start(&["--kind", "sampler", "--fault", "wrong-shape"]);
    let out = common::sport_viz()
        .args([
            "scenes/demo.mcap",
            "--cmd",
            DEMO_CMD,
            "--samples",
            "4",
            "--model",
        ])
        .arg(&bad.url)
        .arg("--save")
        .arg(dir.path().join("bad.rrd"))
        .output()
        .unwrap();
    let log = common::text(&out);
    assert_eq!(out.status.code(), Some(2), "{log}");
    assert!(log.contains("its 'scores' is [3]"), "{log}");
}

/// `redraws`: a verified selection draws another batch only while no candidate so far passes
/// (realistic on the observed scene and clear of the hidden backs), the first batch is the
/// batch it would draw without redraws, and the indices run on from batch to batch.
#[test]
fn redraws_draw_another_batch_only_while_every_candidate_is_blocked() {
    use sport_viz::sampler::diffusion::{DiffusionOptions, Selection};
    let scene = demo();
    let (samples, redraws) = (2, 3);
    // Two steps without guidance: rough samples, so some placements need a redraw.
    let options = DiffusionOptions {
        samples,
        steps: Some(2),
        guidance: Some(0.0),
        select: Selection::Physics,
        avoid_hidden: true,
        redraws,
        ..DiffusionOptions::default()
    };
    let run = |options: DiffusionOptions, cmd: &str, seed: u64| {
        let mut s = sampler_with(options).unwrap().seed(seed);
        let mut seen = Candidates(vec![], None);
        let report = pipeline::run_with(&scene, cmd, &RunOptions::default(), &mut s, &mut seen)
            .expect("samples");
        (report, seen)
    };
    let mut redrawn = 0;
    for (seed, cmd) in (0..6u64).flat_map(|seed| {
        [
            DEMO_CMD,
            "put the orange can behind the blue plate",
            "put the orange can left of the blue plate",
        ]
        .map(|cmd| (seed, cmd))
    }) {
        let (report, seen) = run(options, cmd, seed);
        let n = seen.0.len();
        assert_eq!(report.candidates_tried, n);
        assert!(n % samples == 0 && n >= samples && n <= samples * (1 + redraws));
        assert!(seen.0.iter().enumerate().all(|(i, c)| c.index == i));
        let observed = seen.1.clone().expect("the observed scene");
        let movable = observed.object(report.grounded.movable_id).unwrap();
        let passes = |c: &sport_viz::sampler::Candidate| passes_on(&observed, movable, c);
        let batches: Vec<_> = seen.0.chunks(samples).collect();
        for (b, batch) in batches.iter().enumerate() {
            let last = b + 1 == batches.len();
            if !last {
                assert!(
                    !batch.iter().any(passes),
                    "{cmd} seed {seed}: batch {b} passed yet was redrawn"
                );
            } else if batches.len() < 1 + redraws {
                assert!(
                    batch.iter().any(passes),
                    "{cmd} seed {seed}: stopped before a pass"
                );
            }
        }
        if n > samples {
            redrawn += 1;
            // The first batch is the batch drawn without redraws.
            let (_, alone) = run(
                DiffusionOptions {
                    redraws: 0,
                    ..options
                },
                cmd,
                seed,
            );
            assert_eq!(alone.0.len(), samples);
            for (a, b) in alone.0.iter().zip(&seen.0) {
                assert_eq!(a.world_from_object, b.world_from_object);
            }
        }
    }
    assert!(
        redrawn > 0,
        "no placement needed a redraw: the test checks nothing"
    );
    let err = sampler_with(DiffusionOptions {
        redraws: sport_viz::sampler::diffusion::MAX_REDRAWS + 1,
        ..options
    })
    .err()
    .expect("too many redraws are refused");
    assert!(err.to_string().contains("--redraws"), "{err}");
}

/// Regression (2026-12-22): with guidance on, a sample of a relation that rests the object on
/// the table ("left of") whose footprint overlapped a neighbour's seen footprint was decoded
/// standing on the neighbour's top, and tipped over in the settle: `rest_on_table` decodes it
/// on the table, as the product sampler does for such relations.
#[test]
fn a_goal_resting_on_the_table_is_decoded_on_the_table_even_over_a_neighbour() {
    let mut s = DiffusionSampler::load(&default_model_dir()).unwrap();
    let mut inputs = scene_inputs(&mut s, "scenes/demo.mcap", DEMO_CMD);
    let meta = s.model.meta.clone();
    let z = |inputs: &sport_viz::model::sport::SceneInputs, x: f32, y: f32| {
        decoded_z(inputs, &meta, x, y)
    };
    let (px, py) = reference_xy(&inputs);
    assert!(
        z(&inputs, px, py) > 0.005,
        "the model's own decode: on the plate's seen top"
    );
    inputs.rest_on_table();
    assert!(
        z(&inputs, px, py).abs() < 1e-6,
        "on the table, overlapping the plate"
    );
    assert!(z(&inputs, px + 4.0, py + 4.0).abs() < 1e-6);
}

/// The product's selection takes, among the candidates that pass, the one that leaves the
/// neighbours' columns the most room (up to 40 mm; 2026-12-22: collisions with their unseen
/// backs 56 -> 49 of 1,200 on the dev seed).
#[test]
fn the_product_sampler_takes_the_pass_that_leaves_the_neighbours_most_room() {
    use sport_viz::physics::collision_shape;
    use sport_viz::sampler::diffusion::{DiffusionOptions, PRODUCT_PREFER_ROOM_M};
    let scene = demo();
    let mut compared = 0;
    for (seed, cmd) in (0..4u64).flat_map(|seed| {
        [
            "put the orange can left of the blue plate",
            "put the orange can behind the blue plate",
        ]
        .map(|cmd| (seed, cmd))
    }) {
        let mut s = sampler_with(DiffusionOptions::product())
            .unwrap()
            .seed(seed);
        let mut seen = Candidates(vec![], None);
        let report = pipeline::run_with(&scene, cmd, &RunOptions::default(), &mut s, &mut seen)
            .expect("samples");
        let observed = seen.1.clone().expect("the observed scene");
        let movable = observed.object(report.grounded.movable_id).unwrap();
        // The room as the selection measures it: to the neighbours' columns.
        let obstacles =
            sport_viz::sampler::diffusion::column_obstacles(&observed, movable).unwrap();
        let own =
            sport_viz::cloud::observed::column_in_frame(&movable.mesh, &movable.world_from_object)
                .unwrap_or_else(|| movable.shape.clone());
        let own = collision_shape(movable.id, &own).unwrap();
        let passing: Vec<(usize, f32)> = seen
            .0
            .iter()
            .filter(|c| passes_on(&observed, movable, c))
            .map(|c| {
                let room = obstacles.object_gap_m(
                    own.as_ref(),
                    &c.world_from_object,
                    PRODUCT_PREFER_ROOM_M,
                );
                (c.index, room)
            })
            .collect();
        let Some(accepted) = seen.0.iter().find(|c| c.accepted) else {
            panic!("{cmd} seed {seed}: no candidate accepted");
        };
        if passing.len() >= 2 {
            let most = passing.iter().map(|p| p.1).fold(0.0f32, f32::max);
            let room = passing
                .iter()
                .find(|p| p.0 == accepted.index)
                .map(|p| p.1)
                .expect("a pass was drawn, so a pass is accepted");
            assert!(
                room >= most - 1e-4,
                "{cmd} seed {seed}: took room {room}, best {most}"
            );
            if passing.iter().any(|p| (p.1 - most).abs() > 1e-3) {
                compared += 1;
            }
        }
    }
    assert!(
        compared > 0,
        "no placement offered passes of different room: the test checks nothing"
    );
}
