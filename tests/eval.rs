//! `sport-viz eval`: Table 1 on the test split, with triage recordings.

mod common;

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
    // The region baseline knows the region: every pose is inside it.
    assert_eq!(v["overall"]["pose_accuracy"]["hits"], 12, "{v}");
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
    let dir = tempfile::tempdir().unwrap();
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
    let files: Vec<String> = std::fs::read_dir(&triage)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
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
