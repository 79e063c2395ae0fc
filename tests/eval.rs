//! `sport-viz eval`: Table 1 on the test split, with triage recordings.

use crate::common;

use serde_json::Value;

fn eval(args: &[&str]) -> Value {
    let out = common::sport_viz()
        .args(["eval", "--json", "--threads", "2"])
        .args(args)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", common::text(&out));
    serde_json::from_slice(&out.stdout).expect("--json prints JSON")
}

#[test]
fn eval_reports_table1_per_relation_with_intervals() {
    let v = eval(&["--instances", "12", "--sampler", "region"]);
    assert_eq!(v["split"], "test");
    assert_eq!(v["overall"]["overall"]["n"], 12);
    let rel: Vec<Value> = serde_json::from_value(v["per_relation"].clone()).unwrap();
    assert_eq!(rel.len(), 6);
    assert!(
        rel.iter().all(|r| r["overall"]["n"] == 2),
        "balanced relations: {rel:?}"
    );
    // The region baseline knows the region of the observed shapes (hulls of partial clouds):
    // nearly every pose is inside the true region too.
    let sampled = v["overall"]["sampled_pose_accuracy"]["hits"]
        .as_u64()
        .unwrap();
    assert!(sampled >= 10, "{sampled}/12 in the true region: {v}");
    let r = &v["overall"]["physical_realism"];
    let (lo, p, hi) = (
        r["ci95_low"].as_f64().unwrap(),
        r["rate"].as_f64().unwrap(),
        r["ci95_high"].as_f64().unwrap(),
    );
    assert!(lo <= p && p <= hi && hi <= 1.0 && lo >= 0.0);
    let results: Vec<Value> = serde_json::from_value(v["results"].clone()).unwrap();
    assert_eq!(results.len(), 12);
    assert!(
        results
            .windows(2)
            .all(|w| w[0]["index"].as_u64() < w[1]["index"].as_u64()),
        "in order"
    );
}

#[test]
fn eval_is_deterministic_and_the_random_baseline_is_worse_than_the_region_one() {
    let a = eval(&["--instances", "12", "--sampler", "random"]);
    let b = eval(&["--instances", "12", "--sampler", "random"]);
    assert_eq!(a["results"], b["results"], "same seed, same outcomes");
    let region = eval(&["--instances", "12", "--sampler", "region"]);
    assert!(
        a["overall"]["pose_accuracy"]["hits"].as_u64()
            < region["overall"]["pose_accuracy"]["hits"].as_u64()
    );
}

#[test]
fn eval_diffusion_on_held_out_phrasings_writes_triage_recordings_by_failure_kind() {
    let dir = common::tempdir().unwrap();
    let triage = dir.path().join("triage");
    let v = eval(&[
        "--instances",
        "6",
        "--phrasing",
        "held-out",
        "--triage",
        triage.to_str().unwrap(),
    ]);
    assert_eq!(v["sampler"], "diffusion");
    assert_eq!(v["phrasing"], "held-out");
    let results: Vec<Value> = serde_json::from_value(v["results"].clone()).unwrap();
    let failures: Vec<&Value> = results
        .iter()
        .filter(|r| r["outcome"] != "success")
        .collect();
    // One recording per failure (the report files beside them are checked below).
    let files: Vec<String> = std::fs::read_dir(&triage)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".rrd") && f != "triage.rrd")
        .collect();
    assert_eq!(files.len(), failures.len(), "{files:?}");
    for f in &failures {
        let kind = f["outcome"].as_str().unwrap().replace('_', "-");
        let name = format!("{:05}-{kind}.rrd", f["index"].as_u64().unwrap());
        assert!(files.contains(&name), "{name} not in {files:?}");
    }
    if let Some(first) = files.first() {
        let check = common::run_python("check_rrd.py", &[&triage.join(first)]);
        let c: Value = serde_json::from_slice(&check.stdout).unwrap();
        assert_eq!(c["verify_rc"], 0);
    }
}

#[test]
fn eval_with_a_missing_model_is_a_clear_error() {
    let out = common::sport_viz()
        .args(["eval", "--instances", "2", "--model", "/nonexistent/model"])
        .output()
        .unwrap();
    let log = common::text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("does not exist") && !log.contains("panicked"),
        "{log}"
    );
}

/// `--triage DIR` writes, beside one recording per failure, the triage recording (one
/// `instance` tick per failure, checked with the stock Rerun tools), a static HTML report whose
/// links all resolve and whose thumbnails show the region and both poses, and a summary for CI.
#[test]
fn triage_writes_one_recording_a_report_and_a_summary() {
    let dir = common::tempdir().unwrap();
    let v = eval(&[
        "--instances",
        "24",
        "--sampler",
        "random",
        "--triage",
        dir.path().to_str().unwrap(),
    ]);
    let failures = v["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["outcome"] != "success")
        .count();
    assert!(
        failures >= 10,
        "random placement fails most instances: {failures}"
    );
    let rrd = dir.path().join("triage.rrd");
    let checked = common::run_python("check_rrd.py", &[&rrd]);
    let c: Value = serde_json::from_slice(&checked.stdout).unwrap();
    assert_eq!(c["verify_rc"], 0, "{}", c["verify_output"]);
    assert_eq!(
        c["rows"]["instance"], failures as u64,
        "one tick per failure: {c}"
    );
    let entities: Vec<String> = serde_json::from_value(c["entities"].clone()).unwrap();
    for e in [
        "/triage/world/goal",
        "/triage/world/truth_goal",
        "/triage/world/region",
        "/triage/world/label",
        "/triage/case",
    ] {
        assert!(entities.iter().any(|x| x == e), "{e} missing: {entities:?}");
    }
    assert!(
        entities
            .iter()
            .any(|x| x.starts_with("/triage/plots/success_rate/")),
        "{entities:?}"
    );

    let html = std::fs::read_to_string(dir.path().join("index.html")).unwrap();
    let mut links = 0;
    for attr in ["href=\"", "src=\""] {
        for part in html.split(attr).skip(1) {
            let target = part.split('"').next().unwrap();
            assert!(
                dir.path().join(target).is_file(),
                "index.html links to missing {target}"
            );
            links += 1;
        }
    }
    assert!(
        links >= 2 * failures,
        "{links} links for {failures} failures"
    );
    // Thumbnails: the region (yellow), the sampled pose (red) and the dataset's goal (green).
    let mut complete = 0;
    for entry in std::fs::read_dir(dir.path().join("thumbs")).unwrap() {
        let bytes = std::fs::read(entry.unwrap().path()).unwrap();
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        let px: Vec<[u8; 3]> = buf[..info.buffer_size()]
            .chunks(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        let has = |rgb: [u8; 3]| px.contains(&rgb);
        if has(sport_viz::viz::report::REGION_RGB)
            && has(sport_viz::viz::report::GOAL_RGB)
            && has(sport_viz::viz::report::TRUTH_RGB)
        {
            complete += 1;
        }
    }
    assert!(
        complete * 10 >= failures * 8,
        "{complete} of {failures} thumbnails show region and both poses"
    );
    let summary = std::fs::read_to_string(dir.path().join("summary.md")).unwrap();
    assert!(
        summary.contains("| relation |") && summary.contains("wrong-region"),
        "{summary}"
    );
}

/// Rows of Table 1 are told apart by script: the JSON carries every sampler setting.
#[test]
fn eval_json_carries_the_sampler_settings() {
    let v = eval(&[
        "--instances",
        "2",
        "--samples",
        "2",
        "--steps",
        "8",
        "--solver",
        "dpm-solver",
        "--select",
        "physics",
        "--guidance",
        "0.5",
    ]);
    assert_eq!(v["samples"], 2, "{v}");
    assert_eq!(v["steps"], 8);
    assert_eq!(v["solver"], "dpm-solver");
    assert_eq!(v["select"], "physics");
    assert_eq!(v["guidance"], 0.5);
    assert_eq!(v["text"], "parsed");
    let results: Vec<Value> = serde_json::from_value(v["results"].clone()).unwrap();
    assert_eq!(results.len(), 2);
}

/// Regression (2026-12-25): at the model's T the sampler runs DDPM (the paper's sampler), but
/// reports and their table line named the solver meant for fewer steps ("200 steps (ddim)").
#[test]
fn a_run_at_the_models_steps_is_reported_as_ddpm() {
    let v = eval(&[
        "--instances",
        "1",
        "--samples",
        "1",
        "--steps",
        "200",
        "--guidance",
        "0",
    ]);
    assert_eq!(v["steps"], 200, "{v}");
    assert_eq!(v["solver"], "ddpm", "{v}");
    let fewer = eval(&["--instances", "1", "--samples", "1", "--steps", "8"]);
    assert_eq!(fewer["solver"], "ddim", "{fewer}");
}

/// The protocol is in the report: masks, categories, sampler geometry, parse and the command,
/// and `--report` writes the same report to a file.
#[test]
fn eval_json_carries_the_protocol_and_writes_its_report() {
    let dir = common::tempdir().unwrap();
    let path = dir.path().join("row.json");
    let v = eval(&[
        "--instances",
        "6",
        "--sampler",
        "region",
        "--categories",
        "novel",
        "--masks",
        "segmented",
        "--oracle-geometry",
        "--report",
        path.to_str().unwrap(),
    ]);
    assert_eq!(v["masks"], "segmented", "{v}");
    assert_eq!(v["categories"], "novel");
    assert_eq!(v["geometry"], "truth");
    assert_eq!(v["parse"], "parser");
    assert!(v["command"].as_str().unwrap().contains("--masks segmented"));
    assert_eq!(v["date"].as_str().unwrap().len(), 10);
    let results = v["results"].as_array().unwrap();
    assert!(results.iter().all(|r| r["novel"] == true), "{results:?}");
    assert_eq!(v["novel_subset"]["overall"]["n"], 6);
    let training: Vec<Value> = serde_json::from_value(v["novel_categories"].clone()).unwrap();
    assert!(!training.is_empty());
    let written: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(written, v);
}

/// Our segmentation of a noisy rendering finds the objects of a simulated instance and names
/// each segment after a real object.
#[test]
fn segmented_masks_cover_the_objects_and_use_their_ids() {
    use sport_viz::sim::{generate, SceneConfig};
    let mut covered_total = 0;
    let mut objects_total = 0;
    for seed in 0..4 {
        let scene = generate(
            &SceneConfig::default()
                .seed(seed)
                .object_count(4)
                .image_size(160, 120),
        )
        .unwrap();
        let (seen, covered) = sport_viz::eval::segmented_view(&scene, seed).unwrap();
        let ids: Vec<u16> = scene.objects.iter().map(|o| o.id).collect();
        assert!(covered.iter().all(|c| ids.contains(c)));
        let mask = seen.images.unwrap().instance_mask.unwrap();
        assert!(mask.iter().all(|m| *m == 0 || covered.contains(m)));
        covered_total += covered.len();
        objects_total += ids.len();
    }
    assert!(
        covered_total * 4 >= objects_total * 3,
        "{covered_total}/{objects_total} objects covered"
    );
}

/// The same evaluation with 1 and 2 threads, and a second time, gives the same JSON, timings aside (the learned
/// sampler: each instance's seed is its own, whatever thread runs it).
#[test]
fn eval_gives_the_same_json_with_one_and_two_threads() {
    fn without_timings(v: &mut Value) {
        match v {
            Value::Object(m) => {
                // Timings, and the command line itself (it names the thread count).
                m.retain(|k, _| {
                    !(k.contains("secs")
                        || k.contains("seconds")
                        || k.ends_with("_ms")
                        || k == "command")
                });
                m.values_mut().for_each(without_timings);
            }
            Value::Array(a) => a.iter_mut().for_each(without_timings),
            _ => {}
        }
    }
    let run = |threads: &str| {
        let out = common::sport_viz()
            .args([
                "eval",
                "--json",
                "--instances",
                "6",
                "--steps",
                "10",
                "--threads",
                threads,
            ])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", common::text(&out));
        let mut v: Value = serde_json::from_slice(&out.stdout).unwrap();
        without_timings(&mut v);
        v
    };
    let (one, two, again) = (run("1"), run("2"), run("2"));
    assert_eq!(one, two);
    // And a second run: the same bytes.
    assert_eq!(
        serde_json::to_string(&two).unwrap(),
        serde_json::to_string(&again).unwrap()
    );
}

/// Regression (dev seed 98, instance 54, "left of", 2026-12-22): all 24 samples were blocked on
/// the observed scene and the least penetrating one, taken as drawn, tipped in the judge's
/// settle. The product moves the least penetrating candidates sideways instead and takes the
/// nearest ring of moves that passes; placements with a sample that passes are untouched.
#[test]
fn a_placement_whose_every_sample_is_blocked_is_moved_sideways_not_taken_as_drawn() {
    use sport_viz::sampler::diffusion::PRODUCT_NUDGE_M;
    let args = ["--instances", "55", "--seed", "98"];
    let moved = eval(&args);
    let taken = eval(&[&args[..], &["--nudge-mm", "0"]].concat());
    assert!((moved["nudge_m"].as_f64().unwrap() - PRODUCT_NUDGE_M as f64).abs() < 1e-6);
    assert_eq!(taken["nudge_m"].as_f64(), Some(0.0));
    let at = |v: &Value, i: u64| -> Value {
        v["results"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["index"] == i)
            .cloned()
            .unwrap()
    };
    let (before, after) = (at(&taken, 54), at(&moved, 54));
    assert_eq!(before["candidates_tried"], 24, "{before}");
    assert!(
        before["nudge_m"].is_null() && before["success"] == false,
        "{before}"
    );
    let nudge_m = after["nudge_m"].as_f64().expect("moved");
    assert!(nudge_m > 0.0 && nudge_m <= PRODUCT_NUDGE_M as f64 + 1e-6);
    assert_eq!(after["success"], true, "{after}");
    for i in 0..55 {
        let (a, b) = (at(&moved, i), at(&taken, i));
        if a["nudge_m"].is_null() {
            assert_eq!(a["outcome"], b["outcome"], "instance {i} was not moved");
        }
    }
}

/// Regression (2026-12-22): a placement whose sample lay outside the region and that the settle
/// brought into it is a success (the judge scores the final poses), yet its outcome read
/// "wrong region", so the outcome counts and the success rate disagreed (1,107 against 1,111 on
/// the reported seed). Instance 369 of the reported seed is one such, with the region baseline.
#[test]
fn a_success_is_never_named_by_a_failure_outcome() {
    let v = eval(&[
        "--sampler",
        "region",
        "--instances",
        "370",
        "--seed",
        "7000001",
    ]);
    let results = v["results"].as_array().unwrap();
    let settled_in = results
        .iter()
        .find(|r| r["index"] == 369)
        .expect("instance 369");
    assert_eq!(settled_in["sampled_pose_accurate"], false, "{settled_in}");
    assert_eq!(settled_in["success"], true, "{settled_in}");
    for r in results {
        assert_eq!(r["outcome"] == "success", r["success"] == true, "{r}");
    }
    let counted = v["outcomes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o[0] == "success")
        .and_then(|o| o[1].as_u64());
    assert_eq!(counted, v["overall"]["overall"]["hits"].as_u64());
}
