//! Loading ONNX Runtime (dynamically: `ort`'s `load-dynamic`) and opening sessions with checks.
//!
//! The library comes from `ORT_DYLIB_PATH` or the `onnxruntime` wheel in the project's `.venv`
//! (`onnxruntime/capi/libonnxruntime.so.*`). `ort::init()` panics when no library is found, so we
//! always go through [`environment`], which turns every failure into a [`ModelError`].

use super::ModelError;
use ort::environment::Environment;
use ort::session::Session;
use ort::value::{TensorElementType, ValueType};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The oldest ONNX Runtime `ort` 2.0.0-rc.15 (API 31) accepts.
pub const MIN_ORT_VERSION: &str = "1.31";

/// The ONNX Runtime shared library to load.
pub fn library_path() -> Result<PathBuf, ModelError> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(ModelError::RuntimeMissing {
                searched: format!("ORT_DYLIB_PATH={}", p.display()),
            })
        };
    }
    let capi =
        crate::util::find_in_venv("onnxruntime/capi").map_err(|e| ModelError::RuntimeMissing {
            searched: e.searched,
        })?;
    let mut libs: Vec<PathBuf> = std::fs::read_dir(&capi)
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("libonnxruntime.so"))
                })
                .collect()
        })
        .unwrap_or_default();
    libs.sort();
    // The versioned file (libonnxruntime.so.1.32.0) sorts last; either works.
    libs.pop().ok_or_else(|| ModelError::RuntimeMissing {
        searched: capi.display().to_string(),
    })
}

/// The process-wide ONNX Runtime environment, created on first use.
pub fn environment() -> Result<&'static Environment, ModelError> {
    static ENV: OnceLock<Result<Environment, ModelError>> = OnceLock::new();
    ENV.get_or_init(|| {
        let path = library_path()?;
        // ort checks the library's API version inside init_from and reports it as an error.
        let builder = ort::init_from(&path).map_err(|e| ModelError::RuntimeLoad {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        builder
            .with_name("sport-viz")
            .build()
            .map_err(|e| ModelError::RuntimeLoad {
                path: path.display().to_string(),
                detail: e.to_string(),
            })
    })
    .as_ref()
    .map_err(Clone::clone)
}

/// Opens an ONNX graph for single-threaded inference (evaluation parallelises over scenes).
pub fn open_session(path: &Path, threads: usize) -> Result<Session, ModelError> {
    if !path.is_file() {
        return Err(ModelError::FileMissing {
            path: path.display().to_string(),
        });
    }
    let env = environment()?;
    let bad = |e: String| ModelError::BadModel {
        path: path.display().to_string(),
        detail: e,
    };
    Session::builder(env)
        .map_err(|e| bad(e.to_string()))?
        .with_intra_threads(threads.max(1))
        .map_err(|e| bad(e.to_string()))?
        .with_inter_threads(1)
        .map_err(|e| bad(e.to_string()))?
        .commit_from_file(path)
        .map_err(|e| bad(e.to_string()))
}

/// What a graph input or output must look like.
#[derive(Debug, Clone, Copy)]
pub struct Port {
    pub name: &'static str,
    pub ty: TensorElementType,
    pub rank: usize,
}

/// The optional ports of `specs` that `session`'s graph declares as inputs.
pub fn declared_inputs(
    session: &Session,
    specs: &[super::interface::PortSpec],
) -> Vec<super::interface::PortSpec> {
    specs
        .iter()
        .filter(|p| session.inputs().iter().any(|i| i.name() == p.name))
        .copied()
        .collect()
}

pub const fn port(name: &'static str, ty: TensorElementType, rank: usize) -> Port {
    Port { name, ty, rank }
}

/// Checks a session's inputs and outputs by name, element type and rank.
pub fn check_ports(
    session: &Session,
    path: &Path,
    inputs: &[Port],
    outputs: &[Port],
) -> Result<(), ModelError> {
    let check = |kind: &str, have: &[ort::value::Outlet], want: &[Port]| {
        for w in want {
            let Some(o) = have.iter().find(|o| o.name() == w.name) else {
                return Err(ModelError::BadModel {
                    path: path.display().to_string(),
                    detail: format!(
                        "it has no {kind} '{}' (its {kind}s: {}); is it a sport-viz model graph?",
                        w.name,
                        have.iter().map(|o| o.name()).collect::<Vec<_>>().join(", ")
                    ),
                });
            };
            match o.dtype() {
                ValueType::Tensor { ty, shape, .. } if *ty == w.ty && shape.len() == w.rank => {}
                other => {
                    return Err(ModelError::BadModel {
                        path: path.display().to_string(),
                        detail: format!(
                            "{kind} '{}' is {other}, expected a rank-{} {} tensor",
                            w.name, w.rank, w.ty
                        ),
                    })
                }
            }
        }
        Ok(())
    };
    check("input", session.inputs(), inputs)?;
    check("output", session.outputs(), outputs)
}
