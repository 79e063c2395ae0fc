//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The project venv's Python (made by `.ci/setup`, which the README's test command runs).
pub fn python() -> PathBuf {
    let py = repo().join(".venv/bin/python");
    assert!(
        py.exists(),
        "{} is missing: run `bash .ci/setup` (the README's test command does)",
        py.display()
    );
    py
}

pub fn run_python(script: &str, args: &[&Path]) -> Output {
    let out = Command::new(python())
        .arg(repo().join("tests/py").join(script))
        .args(args)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{script} failed:\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

pub fn sport_viz() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sport-viz"));
    c.current_dir(repo());
    c
}

/// Runs `cmd` with `input` on its stdin (then closed), capturing stdout and stderr: how the
/// tests drive the interactive stepper.
pub fn output_with_stdin(cmd: &mut Command, input: &[u8]) -> Output {
    use std::io::Write;
    let mut child = cmd
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The pipe closes when its handle drops, at the end of this statement: the child reads
    // end of input after the script.
    child.stdin.take().unwrap().write_all(input).unwrap();
    child.wait_with_output().unwrap()
}

pub fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

use sport_viz::assets::Shape;
use sport_viz::geometry::{yaw_pose, Vec3};
use sport_viz::scene::{Camera, Intrinsics, Scene, SceneObject, Table};

/// An object of a hand-made scene.
pub fn object(
    id: u16,
    label: &str,
    synonyms: &[&str],
    color: &str,
    shape: Shape,
    x: f32,
    y: f32,
) -> SceneObject {
    SceneObject {
        id,
        asset_id: format!("proc/{label}"),
        label: label.into(),
        category: label.into(),
        synonyms: synonyms.iter().map(|s| s.to_string()).collect(),
        color_name: color.into(),
        color_rgb: sport_viz::assets::color_rgb(color).unwrap_or([128, 128, 128]),
        mesh: shape.to_mesh().unwrap(),
        shape,
        world_from_object: yaw_pose(Vec3::new(x, y, 0.0), 0.0),
        fixed: false,
    }
}

/// A hand-made scene (no images): two red mugs of different sizes, a blue bowl, a white plate.
pub fn kitchen_scene() -> Scene {
    let k = Intrinsics::from_fov(64, 48, 1.0);
    Scene {
        name: "kitchen".into(),
        seed: None,
        table: Table {
            size_m: [0.9, 0.7],
            color_rgb: [170, 140, 100],
        },
        camera: Camera::looking_at(k, Vec3::new(0.0, -0.6, 0.5), Vec3::ZERO),
        objects: vec![
            object(
                1,
                "mug",
                &["cup"],
                "red",
                Shape::Cup {
                    radius_m: 0.035,
                    height_m: 0.08,
                },
                -0.2,
                0.0,
            ),
            object(
                2,
                "mug",
                &["cup"],
                "red",
                Shape::Cup {
                    radius_m: 0.045,
                    height_m: 0.1,
                },
                0.2,
                0.1,
            ),
            object(
                3,
                "bowl",
                &[],
                "blue",
                Shape::Bowl {
                    radius_m: 0.08,
                    height_m: 0.05,
                },
                0.0,
                0.0,
            ),
            object(
                4,
                "plate",
                &["dish"],
                "white",
                Shape::Plate {
                    radius_m: 0.11,
                    height_m: 0.02,
                },
                0.1,
                -0.15,
            ),
        ],
        instructions: vec![],
        images: None,
    }
}

/// A fresh folder under the system temp dir, removed when dropped. Std-only on purpose: a
/// dev-dependency (tempfile) turned on other features of crates the binary shares, so the test
/// command rebuilt half the Rerun stack after the demo had built it.
pub struct TempDir(PathBuf);

impl TempDir {
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn tempdir() -> std::io::Result<TempDir> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let dir = std::env::temp_dir().join(format!(
        "sport-viz-test-{}-{nanos}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir)?;
    Ok(TempDir(dir))
}
