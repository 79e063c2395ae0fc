//! The `sport-viz` command line, end to end: the demo writes a recording that the stock Rerun
//! tools verify and read back with every documented part; bad input is a clear error.

use crate::common;

use common::{run_python, sport_viz, text};

const DEMO: &str = "scenes/demo.mcap";
const DEMO_CMD: &str = "put the orange can on the blue plate";

#[test]
fn demo_recording_verifies_and_holds_every_part() {
    let dir = common::tempdir().unwrap();
    let rrd = dir.path().join("demo.rrd");
    // The region baseline: a known-valid placement whose candidates are in the recording too
    // (the default diffusion sampler's recording is checked in tests/model.rs).
    let out = sport_viz()
        .args([DEMO, "--cmd", DEMO_CMD, "--sampler", "region", "--save"])
        .arg(&rrd)
        .output()
        .unwrap();
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("overall yes"), "{log}");
    assert!(
        log.contains(&format!("recording: {}", rrd.display())),
        "{log}"
    );

    let checked = run_python("check_rrd.py", &[&rrd]);
    let v: serde_json::Value = serde_json::from_slice(&checked.stdout).unwrap();
    assert_eq!(v["verify_rc"], 0, "{}", v["verify_output"]);
    let entities: Vec<&str> = v["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_str().unwrap())
        .collect();
    let mut expected: Vec<String> = [
        "/camera",
        "/camera/image",
        "/camera/image/rgb",
        "/camera/image/depth",
        "/camera/image/mask",
        "/world/table",
        "/world/region",
        "/world/sampler/candidate",
        "/world/sampler/candidates",
        "/world/sampler/pose",
        "/world/sampler/pose/mesh",
        "/world/sampler/pose/cloud",
        "/plots/candidates/margin_m",
        "/parse",
        "/verdict",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for id in 1..=4 {
        for part in [
            "/world/objects/{id}/mesh",
            "/world/objects/{id}/cloud",
            // What the sampler saw: the hull of the cloud (read back by the stock reader).
            "/world/objects/{id}/observed",
            "/physics/objects/{id}",
            "/physics/objects/{id}/mesh",
            // What the settle collides: its own entity beside the mesh.
            "/world/objects/{id}/collision",
            "/physics/objects/{id}/collision",
        ] {
            expected.push(part.replace("{id}", &id.to_string()));
        }
        for plot in ["linear_speed_mps", "angular_speed_radps", "displacement_m"] {
            expected.push(format!("/physics/plots/{plot}/{id}"));
        }
    }
    for e in &expected {
        assert!(
            entities.contains(&e.as_str()),
            "recording lacks {e}; has {entities:?}"
        );
    }
    let timelines = v["timelines"].as_array().unwrap();
    assert!(
        timelines.contains(&"sim_time".into()) && timelines.contains(&"candidate".into()),
        "{timelines:?}"
    );
    assert!(
        v["blueprints"].as_u64().unwrap() >= 1,
        "default blueprint missing"
    );
    // The settle trajectory holds step 0 and every simulated step the verdict reports.
    let verdict = v["verdict"].as_str().unwrap();
    let steps: u64 = verdict
        .split(" steps)")
        .next()
        .unwrap()
        .rsplit('(')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(
        v["rows"]["sim_time"].as_u64().unwrap(),
        steps + 1,
        "{verdict}"
    );
    assert!(verdict.contains("overall success"), "{verdict}");
    assert!(v["parse"].as_str().unwrap().contains("orange can (id 1)"));
    assert!(v["parse"].as_str().unwrap().contains("**confidence:**"));
}

/// A command with two readings is never run on one of them silently: exit 2, the readings on
/// stderr and in the recording's Parse document.
#[test]
fn an_uncertain_command_exits_2_and_records_its_readings() {
    let dir = common::tempdir().unwrap();
    let rrd = dir.path().join("uncertain.rrd");
    let out = sport_viz()
        .args([
            DEMO,
            "--cmd",
            "put the orange can next to the yellow bowl",
            "--sampler",
            "region",
            "--save",
        ])
        .arg(&rrd)
        .output()
        .unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(2), "{log}");
    assert!(log.contains("more than one way"), "{log}");
    assert!(log.contains("left_of") && log.contains("right_of"), "{log}");
    let checked = run_python("check_rrd.py", &[&rrd]);
    let v: serde_json::Value = serde_json::from_slice(&checked.stdout).unwrap();
    assert_eq!(v["verify_rc"], 0, "{}", v["verify_output"]);
    let parse = v["parse"].as_str().unwrap();
    assert!(
        parse.contains("uncertain") && parse.contains("right_of"),
        "{parse}"
    );
}

#[test]
fn default_recording_path_is_under_recordings() {
    let out = sport_viz()
        .args([DEMO, "--instruction", "3"])
        .output()
        .unwrap();
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    let path = common::repo().join("recordings/demo-put-the-blue-plate-behind-the-orange-can.rrd");
    assert!(path.exists(), "{log}");
    std::fs::remove_file(path).unwrap();
}

#[test]
fn scene_new_is_deterministic() {
    let dir = common::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    for p in [&a, &b] {
        let out = sport_viz()
            .args([
                "scene",
                "new",
                "--seed",
                "42",
                "--objects",
                "3",
                "--width",
                "80",
                "--height",
                "60",
                "-o",
            ])
            .arg(p)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", text(&out));
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn corrupt_scene_is_a_clear_error_not_a_panic() {
    let dir = common::tempdir().unwrap();
    let bad = dir.path().join("bad.mcap");
    let demo = std::fs::read(common::repo().join(DEMO)).unwrap();
    std::fs::write(&bad, &demo[..demo.len() / 2]).unwrap();
    let out = sport_viz()
        .arg(&bad)
        .args(["--cmd", DEMO_CMD, "--save"])
        .arg(dir.path().join("x.rrd"))
        .output()
        .unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("bad.mcap") && (log.contains("truncated") || log.contains("no '")),
        "{log}"
    );
    assert!(!log.contains("panicked"), "{log}");
    assert!(
        !dir.path().join("x.rrd").exists(),
        "no recording for an unreadable scene"
    );
}

#[test]
fn missing_scene_file_is_a_clear_error() {
    let out = sport_viz()
        .args(["scenes/does-not-exist.mcap", "--cmd", DEMO_CMD])
        .output()
        .unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("cannot read scene file scenes/does-not-exist.mcap"),
        "{log}"
    );
}

#[test]
fn absent_object_lists_the_scene_and_still_records_the_failure() {
    let dir = common::tempdir().unwrap();
    let rrd = dir.path().join("fail.rrd");
    let out = sport_viz()
        .args([DEMO, "--cmd", "put the red mug left of the bowl", "--save"])
        .arg(&rrd)
        .output()
        .unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(2), "{log}");
    assert!(
        log.contains("no object in the scene matches \"the red mug\""),
        "{log}"
    );
    assert!(
        log.contains("orange can (id 1)") && log.contains("yellow bowl (id 4)"),
        "{log}"
    );
    let checked = run_python("check_rrd.py", &[&rrd]);
    let v: serde_json::Value = serde_json::from_slice(&checked.stdout).unwrap();
    assert!(
        v["verdict"].as_str().unwrap().contains("Run failed"),
        "{}",
        v["verdict"]
    );
}

#[test]
fn bad_instruction_index_and_bad_arguments_are_errors() {
    let out = sport_viz()
        .args([DEMO, "--instruction", "99"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(text(&out).contains("not 99"), "{}", text(&out));
    let out = sport_viz()
        .args([DEMO, "--sampler", "magic"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "clap usage error");
    assert!(text(&out).contains("invalid value 'magic'"));
    let out = sport_viz()
        .args(["scene", "new", "--objects", "0", "-o", "/tmp/never.mcap"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(text(&out).contains("1 to 8 objects"), "{}", text(&out));
}

#[test]
fn saving_into_a_missing_folder_is_a_clear_error() {
    let dir = common::tempdir().unwrap();
    let rrd = dir.path().join("missing-dir/x.rrd");
    let out = sport_viz()
        .args([DEMO, "--cmd", DEMO_CMD, "--save"])
        .arg(&rrd)
        .output()
        .unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(log.contains("missing-dir does not exist"), "{log}");
}

#[test]
fn a_new_recording_replaces_the_old_one_only_when_complete() {
    let dir = common::tempdir().unwrap();
    let rrd = dir.path().join("keep.rrd");
    std::fs::write(&rrd, b"previous recording").unwrap();
    // A scene that cannot be read: nothing is recorded, the old file stays.
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"junk").unwrap();
    let out = sport_viz()
        .arg(&bad)
        .args(["--cmd", DEMO_CMD, "--save"])
        .arg(&rrd)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(std::fs::read(&rrd).unwrap(), b"previous recording");
    // A good run replaces it, and leaves no temporary file behind.
    let out = sport_viz()
        .args([DEMO, "--cmd", DEMO_CMD, "--save"])
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert_ne!(std::fs::read(&rrd).unwrap(), b"previous recording");
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

#[test]
fn bench_prints_its_figures() {
    let out = sport_viz()
        .args(["bench", "--scenes", "2", "--checks", "10", "--threads", "2"])
        .output()
        .unwrap();
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("ms per frame") && log.contains("checks/s"),
        "{log}"
    );
}

/// Regression: `--interactive` with no viewer running streamed into a gRPC sink that dropped
/// everything silently. Now it says so and saves the recording instead; an explicit
/// `--connect` to an address where nothing listens is an error.
#[test]
fn interactive_without_a_viewer_saves_instead_of_streaming_nowhere() {
    if sport_viz::viz::viewer_reachable(sport_viz::viz::DEFAULT_VIEWER_URL).unwrap() {
        eprintln!("a Rerun viewer is listening on the default port: nothing to check here");
        return;
    }
    let cmd = "put the blue plate left of the orange can";
    let path = common::repo().join("recordings/demo-put-the-blue-plate-left-of-the-orange-can.rrd");
    let _ = std::fs::remove_file(&path);
    let out = common::output_with_stdin(
        sport_viz().args([DEMO, "--cmd", cmd, "--interactive"]),
        b"c\nq\n",
    );
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("no Rerun viewer is listening"), "{log}");
    assert!(path.is_file(), "{log}");
    std::fs::remove_file(&path).unwrap();

    let out = sport_viz()
        .args([
            DEMO,
            "--cmd",
            cmd,
            "--connect",
            "rerun+http://127.0.0.1:9/proxy",
        ])
        .output()
        .unwrap();
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains("no Rerun viewer is listening at rerun+http://127.0.0.1:9/proxy"),
        "{log}"
    );
    assert!(!log.contains("panicked"), "{log}");
}

/// Regression: `--samples 0` and `eval --instances 0` used to be accepted.
#[test]
fn zero_samples_zero_instances_and_out_of_range_steps_are_clear_errors() {
    let cases: [(&[&str], &str); 7] = [
        (&[DEMO, "--guidance", "-1"], "--guidance"),
        (&[DEMO, "--samples", "0"], "--samples"),
        (&[DEMO, "--samples", "1000000"], "at most 512 per placement"),
        (&[DEMO, "--steps", "0"], "--steps"),
        (
            &[DEMO, "--steps", "201"],
            "trained with 200 diffusion steps",
        ),
        (&["eval", "--instances", "0"], "--instances 0"),
        (&["eval", "--instances", "2", "--samples", "0"], "--samples"),
    ];
    for (args, want) in cases {
        let out = sport_viz().args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} was accepted");
        let t = text(&out);
        assert!(t.contains(want), "{args:?}: {t}");
        assert!(!t.contains("panicked"), "{args:?}: {t}");
    }
}
