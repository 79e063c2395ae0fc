//! Runs the Python tests of `training/` (pose twin of geometry/pose.rs, shard reader) with the
//! project venv's pytest, so one `cargo test` runs everything.

use crate::common;

#[test]
fn python_training_tests_pass() {
    let out = std::process::Command::new(common::python())
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"])
        .current_dir(common::repo().join("training"))
        .output()
        .expect("python runs");
    let log = common::text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains(" passed"), "pytest ran no test: {log}");
}
