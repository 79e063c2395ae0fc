//! Small helpers shared across modules.

use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so readers
/// never see a half-written file and a failure leaves any previous file intact.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = temp_sibling(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// `dir/.name.tmp-<pid>`: a temporary path beside `path`, on the same file system.
pub fn temp_sibling(path: &Path) -> std::path::PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Finds `relative` inside the `site-packages` of the project's `.venv` (made by `.ci/setup`),
/// looking from the current directory and from the repository this binary was built from.
/// On failure, returns the `.venv` folders searched (for the error message).
pub fn find_in_venv(relative: &str) -> Result<std::path::PathBuf, String> {
    let mut roots = vec![];
    if let Ok(cwd) = std::env::current_dir() {
        roots.push(cwd);
    }
    roots.push(std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    for root in &roots {
        let Ok(entries) = std::fs::read_dir(root.join(".venv/lib")) else {
            continue;
        };
        for e in entries.flatten() {
            let cand = e.path().join("site-packages").join(relative);
            if cand.exists() {
                return Ok(cand);
            }
        }
    }
    Err(roots
        .iter()
        .map(|r| r.join(".venv").display().to_string())
        .collect::<Vec<_>>()
        .join(", "))
}
