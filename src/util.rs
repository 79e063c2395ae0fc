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
/// On failure, says which `.venv` folders were searched (for the caller's error message).
pub fn find_in_venv(relative: &str) -> Result<std::path::PathBuf, NotInVenv> {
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
    Err(NotInVenv {
        searched: roots
            .iter()
            .map(|r| r.join(".venv").display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
    })
}

/// A file [`find_in_venv`] did not find: the `.venv` folders it searched.
#[derive(Debug, Clone, thiserror::Error)]
#[error("not installed in {searched}")]
pub struct NotInVenv {
    pub searched: String,
}

/// Today's date in UTC as YYYY-MM-DD (reports carry the day they were measured).
pub fn utc_date_today() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    civil_date(secs.div_euclid(86_400))
}

/// The proleptic Gregorian date of a day count since 1970-01-01 (Hinnant's algorithm).
fn civil_date(days: i64) -> String {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!("{y:04}-{m:02}-{d:02}")
}

/// A standard normal sample (Box–Muller; `rand` alone, so seeds stay portable).
pub fn standard_normal(rng: &mut impl rand::Rng) -> f32 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

#[cfg(test)]
mod date_tests {
    #[test]
    fn civil_dates() {
        assert_eq!(super::civil_date(0), "1970-01-01");
        assert_eq!(super::civil_date(20_802), "2026-12-15");
        assert_eq!(super::civil_date(11_016), "2000-02-29");
    }
}

/// An exclusive claim on an output folder by one process: an OS lock (`flock`) on `.lock` in
/// it, which also holds the owner's pid for the message. The kernel releases it when the
/// process ends, however it ends, so a killed run never leaves a stale claim, and two runs
/// racing for a folder cannot both get it.
#[derive(Debug)]
pub struct FolderLock {
    _file: std::fs::File,
}

/// Why a folder could not be claimed.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{dir} is being written by another sport-viz (pid {pid}): wait for it to finish or stop it, then run again")]
    Held { dir: String, pid: String },
    #[error("cannot lock {dir}: {source}")]
    Io { dir: String, source: std::io::Error },
}

impl FolderLock {
    pub fn acquire(dir: &Path) -> Result<FolderLock, LockError> {
        let path = dir.join(".lock");
        let io = |source| LockError::Io {
            dir: dir.display().to_string(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let pid = std::fs::read_to_string(&path).unwrap_or_default();
                return Err(LockError::Held {
                    dir: dir.display().to_string(),
                    pid: pid.trim().to_string(),
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
        }
        file.set_len(0).map_err(io)?;
        file.write_all(std::process::id().to_string().as_bytes())
            .map_err(io)?;
        Ok(FolderLock { _file: file })
    }
}

/// Removes the temporary files [`write_atomic`] leaves when killed mid-write (`.name.tmp-<pid>`)
/// from `dir`; call it only while holding the folder's [`FolderLock`]. Returns how many.
pub fn remove_stale_temps(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(Result::ok)
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.starts_with('.') && name.contains(".tmp-")
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

/// Ctrl-C as a request to stop at the next safe point: long runs (`gen`, `eval`) poll
/// [`interrupted`] between units of work, write nothing half-done, and say how to resume; a
/// second Ctrl-C quits at once (exit status 130). Without [`install_ctrl_c`] (the library, the
/// tests) SIGINT keeps its default.
pub mod interrupt {
    use std::sync::atomic::{AtomicBool, Ordering};

    static REQUESTED: AtomicBool = AtomicBool::new(false);

    extern "C" fn on_sigint(_: libc::c_int) {
        // Only async-signal-safe calls here: an atomic swap, write(2), _exit(2).
        if REQUESTED.swap(true, Ordering::SeqCst) {
            unsafe { libc::_exit(130) };
        }
        let msg = b"\nCtrl-C: stopping at the next safe point (press Ctrl-C again to quit now)\n";
        unsafe {
            libc::write(libc::STDERR_FILENO, msg.as_ptr().cast(), msg.len());
        }
    }

    /// Makes SIGINT a stop request (see the module docs). Call once, from the binary.
    pub fn install_ctrl_c() {
        let handler = on_sigint as extern "C" fn(libc::c_int);
        // SAFETY: the handler only touches an atomic and async-signal-safe libc calls.
        unsafe {
            libc::signal(libc::SIGINT, handler as libc::sighandler_t);
        }
    }

    /// Whether Ctrl-C was pressed since the start.
    pub fn interrupted() -> bool {
        REQUESTED.load(Ordering::Relaxed)
    }
}

/// How long-running work reports how far it got: the binary draws a progress bar from it, tests and
/// library callers pass `&()`. Kept here so no library module needs a terminal crate.
pub trait Progress: Sync {
    /// A stage of `len` units named `what` begins.
    fn start(&self, _what: &str, _len: u64) {}
    /// `n` more units of the stage are done.
    fn advance(&self, _n: u64) {}
    /// The stage is over (its bar can go).
    fn finish(&self) {}
}

impl Progress for () {}
