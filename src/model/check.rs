//! `sport-viz model check DIR`: a model folder against the interface ([`super::interface`]),
//! every problem found at once, each naming the part (file, port, dimension or metadata key)
//! and what to do. The loader stops at the first problem; a researcher exporting their own
//! model wants the whole list.

use super::interface::{
    Dim, PortSpec, DENOISER_INPUTS, DENOISER_OPTIONAL_INPUTS, DENOISER_OUTPUTS, ENCODER_INPUTS,
    ENCODER_OUTPUTS, METADATA,
};
use super::sport::{ModelMeta, DENOISER_FILE, ENCODER_FILE};
use super::{runtime, ModelError};
use ort::value::ValueType;
use std::collections::BTreeMap;
use std::path::Path;

/// One thing wrong with a model folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// What is wrong: "denoiser.onnx input 'poses'", "encoder.onnx metadata 'sport.betas'".
    pub part: String,
    pub problem: String,
    pub fix: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}\n    fix: {}", self.part, self.problem, self.fix)
    }
}

/// What [`check_folder`] found: the problems, and each graph's ports and metadata as read.
#[derive(Debug, Clone, Default)]
pub struct FolderCheck {
    pub problems: Vec<Problem>,
    /// "encoder.onnx input 'clouds': float32 [-1, -1, -1, 3]" per port found.
    pub ports: Vec<String>,
    /// The `sport.*` metadata of the encoder graph.
    pub metadata: BTreeMap<String, String>,
}

const EXPORT: &str =
    "export it with training/sport_train/export.py, or match docs/model-interface.md";

/// Checks `dir`'s two graphs: files, ports (name, type, rank, fixed and dynamic dimensions),
/// metadata (every required key, each value, the same in both graphs).
pub fn check_folder(dir: &Path) -> Result<FolderCheck, ModelError> {
    let mut out = FolderCheck::default();
    let mut metas: Vec<BTreeMap<String, String>> = Vec::new();
    for (file, inputs, outputs) in [
        (ENCODER_FILE, ENCODER_INPUTS, ENCODER_OUTPUTS),
        (DENOISER_FILE, DENOISER_INPUTS, DENOISER_OUTPUTS),
    ] {
        let path = dir.join(file);
        let session = match runtime::open_session(&path, 1) {
            Ok(s) => s,
            // No runtime is not the folder's problem: say so as the error it is.
            Err(e @ (ModelError::RuntimeMissing { .. } | ModelError::RuntimeLoad { .. })) => {
                return Err(e)
            }
            Err(ModelError::FileMissing { .. }) => {
                out.problems.push(Problem {
                    part: file.into(),
                    problem: format!("{} does not exist", path.display()),
                    fix: EXPORT.into(),
                });
                continue;
            }
            Err(e) => {
                out.problems.push(Problem {
                    part: file.into(),
                    problem: format!("ONNX Runtime cannot open it: {e}"),
                    fix: "re-export it (opset 17 or later); check it opens in Python's onnxruntime"
                        .into(),
                });
                continue;
            }
        };
        let md = session.metadata().ok();
        let mut meta = BTreeMap::new();
        if let Some(md) = &md {
            for m in METADATA {
                if let Some(v) = md.custom(m.key) {
                    meta.insert(m.key.to_string(), v);
                }
            }
        }
        for m in METADATA
            .iter()
            .filter(|m| m.required && !meta.contains_key(m.key))
        {
            out.problems.push(Problem {
                part: format!("{file} metadata '{}'", m.key),
                problem: "missing".into(),
                fix: format!("add it to the graph's metadata_props: {}", m.meaning),
            });
        }
        for (kind, have, want) in [
            ("input", session.inputs(), inputs),
            ("output", session.outputs(), outputs),
        ] {
            for w in want {
                check_port(file, kind, have, w, &meta, &mut out);
            }
        }
        if file == DENOISER_FILE {
            for w in runtime::declared_inputs(&session, DENOISER_OPTIONAL_INPUTS) {
                check_port(file, "input", session.inputs(), &w, &meta, &mut out);
            }
        }
        metas.push(meta);
    }
    if let Some(first) = metas.first() {
        if METADATA
            .iter()
            .all(|m| !m.required || first.contains_key(m.key))
        {
            if let Err(e) =
                ModelMeta::from_metadata(&|k| first.get(k).cloned(), &dir.join(ENCODER_FILE))
            {
                out.problems.push(Problem {
                    part: format!("{ENCODER_FILE} metadata"),
                    problem: e.to_string(),
                    fix: "see the metadata table of docs/model-interface.md".into(),
                });
            }
        }
        if metas.len() == 2 && metas[0] != metas[1] {
            let differ: Vec<&str> = METADATA
                .iter()
                .map(|m| m.key)
                .filter(|k| metas[0].get(*k) != metas[1].get(*k))
                .collect();
            out.problems.push(Problem {
                part: format!("{DENOISER_FILE} metadata"),
                problem: format!("differs from {ENCODER_FILE}'s in {}", differ.join(", ")),
                fix: "export both graphs from the same checkpoint in one run".into(),
            });
        }
        out.metadata = first.clone();
    }
    Ok(out)
}

fn check_port(
    file: &str,
    kind: &str,
    have: &[ort::value::Outlet],
    want: &PortSpec,
    meta: &BTreeMap<String, String>,
    out: &mut FolderCheck,
) {
    let part = format!("{file} {kind} '{}'", want.name);
    let Some(o) = have.iter().find(|o| o.name() == want.name) else {
        out.problems.push(Problem {
            part,
            problem: format!(
                "missing (the graph's {kind}s: {})",
                have.iter().map(|o| o.name()).collect::<Vec<_>>().join(", ")
            ),
            fix: format!("name the {kind} '{}' when exporting", want.name),
        });
        return;
    };
    let ValueType::Tensor { ty, shape, .. } = o.dtype() else {
        out.problems.push(Problem {
            part,
            problem: format!("is {}, not a tensor", o.dtype()),
            fix: format!("make it a {} tensor", want.elem_name()),
        });
        return;
    };
    let dims: Vec<i64> = shape.iter().copied().collect();
    out.ports.push(format!("{part}: {ty} {dims:?}"));
    if *ty != want.elem {
        out.problems.push(Problem {
            part: part.clone(),
            problem: format!("element type {ty}, expected {}", want.elem_name()),
            fix: format!("cast it to {} in the graph", want.elem_name()),
        });
    }
    if dims.len() != want.dims.len() {
        let expected: Vec<String> = want.dims.iter().map(Dim::describe).collect();
        out.problems.push(Problem {
            part,
            problem: format!(
                "rank {}, expected {} ([{}])",
                dims.len(),
                want.dims.len(),
                expected.join(", ")
            ),
            fix: "reshape it in the exported module's forward".into(),
        });
        return;
    }
    for (k, (got, spec)) in dims.iter().zip(want.dims).enumerate() {
        let fixed = match spec {
            Dim::Batch | Dim::Dynamic(_) => {
                if *got >= 0 {
                    out.problems.push(Problem {
                        part: part.clone(),
                        problem: format!(
                            "dimension {k} ({}) is fixed at {got}; the sampler sends any size there",
                            spec.describe()
                        ),
                        fix: "export with that axis dynamic (torch.export.Dim / dynamic_axes)".into(),
                    });
                }
                continue;
            }
            Dim::Fixed(n) => Some(*n as i64),
            Dim::Meta(key) => meta.get(*key).and_then(|v| v.parse::<i64>().ok()),
        };
        if let Some(n) = fixed {
            if *got >= 0 && *got != n {
                out.problems.push(Problem {
                    part: part.clone(),
                    problem: format!("dimension {k} is {got}, expected {n} ({})", spec.describe()),
                    fix: match spec {
                        Dim::Meta(key) => format!("make the graph and metadata '{key}' agree"),
                        _ => format!("the interface fixes it at {n}"),
                    },
                });
            }
        }
    }
}
