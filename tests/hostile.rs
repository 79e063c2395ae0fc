//! Hard stops and numerical faults (the reliability issue): runs killed or interrupted at random
//! moments leave nothing half-written under a final name, Ctrl-C stops a long run with a
//! message, and a model that produces NaN is a clear error naming its graph, never a NaN in a
//! recording. (`gen` killed and resumed is in tests/datagen.rs; the fuzz corpora replay in
//! `fuzzing::tests`.)
use crate::common;

use common::{sport_viz, text};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const DEMO: &str = "scenes/demo.mcap";
const DEMO_CMD: &str = "put the orange can on the blue plate";

/// Every file under `dir` (recursively) under a final name: not a `.name.tmp-<pid>` temporary.
fn final_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(final_files(&p));
        } else if !e.file_name().to_string_lossy().contains(".tmp-") {
            out.push(p);
        }
    }
    out.sort();
    out
}

/// Checks that every final-name file a killed run left is whole: PNGs decode, JSON parses, HTML
/// and Markdown are complete; recordings are copied to `rrds` for the stock verifier.
fn check_whole(files: &[PathBuf], rrds: &Path, tag: &str) {
    for (k, f) in files.iter().enumerate() {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let bytes = std::fs::read(f).unwrap();
        match f.extension().and_then(|e| e.to_str()) {
            Some("rrd") => {
                std::fs::copy(f, rrds.join(format!("{tag}-{k}-{name}"))).unwrap();
            }
            Some("png") => {
                let mut r = png::Decoder::new(std::io::Cursor::new(&bytes))
                    .read_info()
                    .unwrap_or_else(|e| panic!("{name} is not a whole PNG: {e}"));
                let mut buf = vec![0; r.output_buffer_size().unwrap()];
                r.next_frame(&mut buf)
                    .unwrap_or_else(|e| panic!("{name} is not a whole PNG: {e}"));
            }
            Some("json") => {
                serde_json::from_slice::<serde_json::Value>(&bytes)
                    .unwrap_or_else(|e| panic!("{name} is not whole JSON: {e}"));
            }
            Some("html") => assert!(
                String::from_utf8_lossy(&bytes)
                    .trim_end()
                    .ends_with("</html>"),
                "{name} is cut short"
            ),
            _ => assert!(!bytes.is_empty(), "{name} is empty"),
        }
    }
}

/// Runs `args` to the end once (for its duration), then `kills` more times, each SIGKILLed at a
/// random moment of that duration, checking after each that whatever is under a final name in
/// `dir` is whole (the recordings with `rerun rrd verify`).
fn kill_at_random_moments(args: &[String], dir: &Path, kills: usize, seed: u64) {
    let started = Instant::now();
    let out = sport_viz().args(args).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let full_secs = started.elapsed().as_secs_f64();
    let whole = final_files(dir);
    assert!(!whole.is_empty(), "the run wrote nothing to check");
    let rrds = common::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut killed = 0;
    let mut attempts = 0;
    while killed < kills && attempts < 4 * kills {
        attempts += 1;
        // Each run starts from an empty folder: what is there afterwards is this run's.
        let _ = std::fs::remove_dir_all(dir);
        std::fs::create_dir_all(dir).unwrap();
        let mut child = sport_viz()
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_secs_f64(
            rng.random_range(0.05..full_secs * 0.95),
        ));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            killed += 1;
        }
        child.wait().unwrap();
        check_whole(&final_files(dir), rrds.path(), &format!("kill{attempts}"));
    }
    assert_eq!(killed, kills, "the runs ended before they could be killed");
    let out = common::run_python("verify_rrds.py", &[rrds.path()]);
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));
}

/// A recording killed at any moment is never left truncated under its name (it is written to a
/// temporary file and renamed when complete).
#[test]
fn a_recording_killed_at_random_moments_is_whole_or_absent() {
    let dir = common::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    std::fs::create_dir_all(&out_dir).unwrap();
    let args: Vec<String> = [DEMO, "--cmd", DEMO_CMD, "--steps", "20", "--save"]
        .iter()
        .map(|s| s.to_string())
        .chain([out_dir.join("run.rrd").display().to_string()])
        .collect();
    kill_at_random_moments(&args, &out_dir, 6, 7);
}

/// `eval --triage DIR --report FILE` killed at any moment: every recording, thumbnail, page and
/// report under its final name is whole.
#[test]
fn eval_triage_killed_at_random_moments_leaves_only_whole_files() {
    let dir = common::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    std::fs::create_dir_all(&out_dir).unwrap();
    let args: Vec<String> = [
        "eval",
        "--instances",
        "8",
        "--sampler",
        "random",
        "--threads",
        "1",
        "--triage",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([
        out_dir.join("triage").display().to_string(),
        "--report".into(),
        out_dir.join("report.json").display().to_string(),
    ])
    .collect();
    kill_at_random_moments(&args, &out_dir, 8, 11);
}

fn sigint(child: &std::process::Child) {
    // SAFETY: sending a signal to our own child process.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
}

/// Ctrl-C in `gen` stops at a safe point with a message saying how to resume (exit status 130,
/// nothing half-written), and the same command then completes the dataset.
#[test]
fn ctrl_c_stops_gen_cleanly_and_the_same_command_resumes() {
    let dir = common::tempdir().unwrap();
    let args: Vec<String> = [
        "gen",
        "--split",
        "test",
        "--instances",
        "400",
        "--per-shard",
        "4",
        "--points",
        "32",
        "--threads",
        "1",
        "--seed",
        "5",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([dir.path().display().to_string()])
    .collect();
    let child = sport_viz()
        .args(&args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Once it is writing shards.
    let waited = Instant::now();
    while !final_files(dir.path())
        .iter()
        .any(|p| p.extension().is_some_and(|e| e == "safetensors"))
        && waited.elapsed().as_secs() < 60
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    sigint(&child);
    let out = child.wait_with_output().unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(130), "{log}");
    assert!(
        log.contains("Ctrl-C: stopping") && log.contains("run the same command again to resume"),
        "{log}"
    );
    assert!(!log.contains("panicked"), "{log}");
    let shards = final_files(dir.path()).len();
    assert!(shards < 100, "it stopped early: {shards} shards");
    // The rest, by the same command.
    let out = sport_viz().args(&args).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let contents = sport_viz_dataset(dir.path());
    assert_eq!(contents, 400);
}

fn sport_viz_dataset(dir: &Path) -> usize {
    sport_viz::datagen::read_dataset(dir)
        .unwrap()
        .iter()
        .map(|(_, c)| c.instances.len())
        .sum()
}

/// Ctrl-C in `eval` stops with a message and writes no report under its name.
#[test]
fn ctrl_c_stops_eval_cleanly_without_a_partial_report() {
    let dir = common::tempdir().unwrap();
    let report = dir.path().join("report.json");
    let child = sport_viz()
        .args(["eval", "--instances", "400", "--sampler", "random"])
        .args(["--threads", "1", "--report"])
        .arg(&report)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    sigint(&child);
    let out = child.wait_with_output().unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(130), "{log}");
    assert!(
        log.contains("Ctrl-C: stopping") && log.contains("interrupted after"),
        "{log}"
    );
    assert!(!report.exists());
}

/// A model folder whose graphs produce NaN or infinity: a clear error naming the graph and the
/// output; the run fails (exit status 2) and its recording, kept to show where it stopped, holds
/// no NaN or infinity anywhere (read with the stock Rerun reader).
#[test]
fn a_model_that_produces_nan_or_inf_is_a_clear_error_naming_the_graph() {
    for (graph, value, output) in [("encoder", "nan", "context"), ("denoiser", "inf", "eps")] {
        let dir = common::tempdir().unwrap();
        let model = dir.path().join("model");
        common::run_python(
            "poison_model.py",
            &[
                &common::repo().join("models/sport-minilm"),
                &model,
                Path::new(graph),
                Path::new(value),
            ],
        );
        let rrd = dir.path().join("run.rrd");
        let out = sport_viz()
            .args([DEMO, "--cmd", DEMO_CMD, "--steps", "10", "--model"])
            .arg(&model)
            .arg("--save")
            .arg(&rrd)
            .output()
            .unwrap();
        let log = text(&out);
        assert_eq!(out.status.code(), Some(2), "{graph}: {log}");
        assert!(
            log.contains(&format!("{graph}.onnx"))
                && log.contains("NaN or infinity")
                && log.contains(&format!("'{output}'")),
            "{graph}: {log}"
        );
        assert!(!log.contains("panicked"), "{log}");
        let check = common::run_python("rrd_nonfinite.py", &[&rrd]);
        let v: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
        assert!(v["columns"].as_u64().unwrap() > 20, "{graph}: {v}");
        assert_eq!(v["nonfinite"], serde_json::json!([]), "{graph}: {v}");
        // An evaluation scores such a model 0 and says why, with no NaN in its report.
        let out = sport_viz()
            .args([
                "eval",
                "--instances",
                "2",
                "--steps",
                "10",
                "--json",
                "--model",
            ])
            .arg(&model)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", text(&out));
        let report = String::from_utf8_lossy(&out.stdout);
        let v: serde_json::Value = serde_json::from_str(&report).unwrap();
        assert_eq!(v["overall"]["overall"]["hits"], 0);
        for r in v["results"].as_array().unwrap() {
            assert_eq!(r["outcome"], "sampler_failed", "{r}");
            assert!(r["detail"]
                .as_str()
                .unwrap()
                .contains(&format!("{graph}.onnx")));
        }
        // (It parsed as JSON, so it holds no NaN token; every rate is a number.)
        for rate in ["pose_accuracy", "physical_realism", "overall"] {
            assert!(v["overall"][rate]["rate"].is_f64(), "{rate}: {v}");
        }
    }
}

/// Runs `sport-viz ARGS` on a copy of the demo scene made hostile by scripts/hostile_scene.py.
fn on_hostile_scene(what: &str, n: &str, args: &[&str]) -> (std::process::Output, f64) {
    let dir = common::tempdir().unwrap();
    let scene = dir.path().join("hostile.mcap");
    let out = std::process::Command::new(common::python())
        .arg(common::repo().join("scripts/hostile_scene.py"))
        .arg(common::repo().join(DEMO))
        .arg(&scene)
        .args([what, n])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let started = Instant::now();
    let out = sport_viz()
        .arg(&scene)
        .args(args)
        .arg("--save")
        .arg(dir.path().join("run.rrd"))
        .output()
        .unwrap();
    (out, started.elapsed().as_secs_f64())
}

/// A scene of 5,000 objects is a clear error at once (one placement among them would take
/// minutes and gigabytes: docs/reliability.md).
#[test]
fn a_scene_of_5000_objects_is_a_clear_error() {
    let (out, secs) = on_hostile_scene("objects", "5000", &["--cmd", DEMO_CMD]);
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("holds 5000 objects") && log.contains("at most 1000"),
        "{log}"
    );
    assert!(secs < 10.0, "{secs:.1} s");
}

/// A megabyte-long instruction (stored in a scene: a command line cannot carry one) is a clear
/// error, not seconds of parsing or a megabyte quoted back.
#[test]
fn a_megabyte_instruction_is_a_clear_error() {
    let (out, secs) = on_hostile_scene("instruction", "1000000", &["--instruction", "0"]);
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains("1000000 bytes long") && log.contains("at most 2048 bytes"),
        "{log}"
    );
    assert!(log.len() < 20_000, "the error quotes {} bytes", log.len());
    assert!(secs < 10.0, "{secs:.1} s");
}

/// `--connect` with `--save` to a viewer that goes away mid-stream: the run still ends, soon,
/// with the recording saved whole (checked with `rerun rrd verify`) and a message, not a hang.
#[test]
fn a_viewer_closed_mid_stream_still_leaves_the_saved_recording() {
    let rerun = common::repo().join(".venv/lib/python3.11/site-packages/rerun_sdk/rerun_cli/rerun");
    let rerun = if rerun.exists() {
        rerun
    } else {
        // Another Python minor version: ask the venv where the package is.
        let out = std::process::Command::new(common::python())
            .args(["-c", "import rerun, pathlib; print(pathlib.Path(rerun.__file__).resolve().parent.parent / 'rerun_cli' / 'rerun')"])
            .output()
            .unwrap();
        PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
    };
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut viewer = std::process::Command::new(&rerun)
        .args(["--serve-grpc", "--port", &port.to_string()])
        .env("RERUN_ANALYTICS", "0")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let waited = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            waited.elapsed().as_secs() < 30,
            "the gRPC server did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let dir = common::tempdir().unwrap();
    let rrd = dir.path().join("run.rrd");
    // 24 samples of 200 DDPM steps: several seconds of streaming, so the viewer goes away
    // mid-run.
    let mut run = sport_viz()
        .args([
            DEMO,
            "--cmd",
            DEMO_CMD,
            "--samples",
            "24",
            "--steps",
            "200",
            "--connect",
        ])
        .arg(format!("rerun+http://127.0.0.1:{port}/proxy"))
        .arg("--save")
        .arg(&rrd)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        run.try_wait().unwrap().is_none(),
        "the run ended before the viewer closed"
    );
    viewer.kill().unwrap();
    viewer.wait().unwrap();
    let closed = Instant::now();
    let out = run.wait_with_output().unwrap();
    let after_secs = closed.elapsed().as_secs_f64();
    let log = text(&out);
    // The run alone takes about 6 s on the 2-core machine.
    assert!(
        after_secs < 60.0,
        "it ran {after_secs:.0} s after the viewer closed: {log}"
    );
    assert!(!log.contains("panicked"), "{log}");
    assert!(rrd.exists(), "no recording saved: {log}");
    let check = common::run_python("check_rrd.py", &[&rrd]);
    let v: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
    assert_eq!(v["verify_rc"], 0, "{v}");
    // Everything up to the end of the run: every denoising step and the settle.
    assert_eq!(v["rows"]["denoise_step"], 201, "{v}");
    assert!(v["rows"]["sim_time"].as_u64().unwrap() > 10, "{v}");
    assert!(
        log.contains("viewer stream was cut") && log.contains("saved whole"),
        "{log}"
    );
    eprintln!(
        "exit {:?} {after_secs:.1} s after the viewer closed:\n{log}",
        out.status.code()
    );
}

/// Numerical faults in a scene file (a NaN position, a zero-height box, a mesh collapsed to a
/// point) and an all-zero depth image: clear errors naming the part, never a panic or a settle
/// that runs on.
#[test]
fn numerical_faults_in_a_scene_are_clear_errors_naming_the_part() {
    // Exit 1: the file is refused; 2: the run stops at the part (its recording kept).
    for (what, want, code) in [
        ("nan-pose", "NaN", 1),
        ("zero-size", "object 3", 1),
        ("point-mesh", "object 3: cannot build a collision shape", 2),
    ] {
        let (out, secs) = on_hostile_scene(what, "3", &["--cmd", DEMO_CMD]);
        let log = text(&out);
        assert_eq!(out.status.code(), Some(code), "{what}: {log}");
        assert!(log.contains(want), "{what}: {log}");
        assert!(!log.contains("panicked"), "{what}: {log}");
        assert!(secs < 10.0, "{what}: {secs:.1} s");
    }
    // An all-zero depth image (nothing measured).
    let dir = common::tempdir().unwrap();
    let (w, h) = (64u32, 48u32);
    let png = |path: &Path, color: png::ColorType, depth: png::BitDepth, data: &[u8]| {
        let file = std::fs::File::create(path).unwrap();
        let mut enc = png::Encoder::new(file, w, h);
        enc.set_color(color);
        enc.set_depth(depth);
        enc.write_header().unwrap().write_image_data(data).unwrap();
    };
    let (color, depth) = (dir.path().join("c.png"), dir.path().join("d.png"));
    png(
        &color,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &vec![90; (w * h * 3) as usize],
    );
    png(
        &depth,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &vec![0; (w * h * 2) as usize],
    );
    let k = dir.path().join("k.json");
    std::fs::write(
        &k,
        r#"{"fx": 50, "fy": 50, "cx": 32, "cy": 24, "width": 64, "height": 48}"#,
    )
    .unwrap();
    let out = sport_viz()
        .args(["scene", "import", "--color"])
        .arg(&color)
        .arg("--depth")
        .arg(&depth)
        .arg("--intrinsics")
        .arg(&k)
        .arg("--out")
        .arg(dir.path().join("s.mcap"))
        .output()
        .unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(log.contains("d.png") || log.contains("depth"), "{log}");
    assert!(!log.contains("panicked"), "{log}");
    assert!(!dir.path().join("s.mcap").exists());
}
