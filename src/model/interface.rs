//! The model folder's interface, written once: every port of `encoder.onnx` and
//! `denoiser.onnx` (name, element type, dimensions, frame and units) and every `sport.*`
//! metadata key, with what the sampler does with it. The loader ([`super::sport::SportModel::load`]),
//! `sport-viz model check` ([`super::check`]) and docs/model-interface.md (a test keeps it in
//! step with these tables) all read from here.

use ort::value::TensorElementType;

/// One dimension of a port.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    /// Samples in one call (K samples, or several scenes): must be dynamic in the graph.
    Batch,
    /// Any size, named (text tokens, objects, points): must be dynamic in the graph.
    Dynamic(&'static str),
    /// Always this size.
    Fixed(usize),
    /// The value of this metadata key (e.g. `sport.d_model`).
    Meta(&'static str),
}

impl Dim {
    pub fn describe(&self) -> String {
        match self {
            Dim::Batch => "batch".into(),
            Dim::Dynamic(name) => (*name).into(),
            Dim::Fixed(n) => n.to_string(),
            Dim::Meta(key) => (*key).into(),
        }
    }
}

/// One input or output of a graph.
#[derive(Debug, Clone, Copy)]
pub struct PortSpec {
    pub name: &'static str,
    pub elem: TensorElementType,
    pub dims: &'static [Dim],
    /// Frame, units and what the sampler puts in or reads out.
    pub meaning: &'static str,
}

impl PortSpec {
    pub fn elem_name(&self) -> &'static str {
        match self.elem {
            TensorElementType::Float32 => "float32",
            TensorElementType::Int64 => "int64",
            _ => "other",
        }
    }
}

const F32: TensorElementType = TensorElementType::Float32;
const I64: TensorElementType = TensorElementType::Int64;

pub const ENCODER_INPUTS: &[PortSpec] = &[
    PortSpec {
        name: "text_hidden",
        elem: F32,
        dims: &[Dim::Batch, Dim::Dynamic("text_len"), Dim::Fixed(super::text::TEXT_DIM)],
        meaning: "the frozen text encoder's last hidden states of the instruction (all-MiniLM-L6-v2, or the folder's own text_encoder.onnx), one row per token, at most 64 tokens",
    },
    PortSpec {
        name: "text_mask",
        elem: F32,
        dims: &[Dim::Batch, Dim::Dynamic("text_len")],
        meaning: "1 for a token, 0 for padding",
    },
    PortSpec {
        name: "clouds",
        elem: F32,
        dims: &[Dim::Batch, Dim::Dynamic("objects"), Dim::Dynamic("points"), Dim::Fixed(3)],
        meaning: "each object's partial cloud (back-projected depth of its mask) in the object's own frame (object_from_world * p), metres; sport.points_per_object points (farthest-point order, the last point repeated when fewer are seen)",
    },
    PortSpec {
        name: "object_type",
        elem: I64,
        dims: &[Dim::Batch, Dim::Dynamic("objects")],
        meaning: "per object slot: 1 movable, 2 reference, 3 irrelevant, 4 the fitted table (one slot after the objects, for sport.table = rectangle), 0 empty (padding)",
    },
    PortSpec {
        name: "camera_pose",
        elem: F32,
        dims: &[Dim::Batch, Dim::Fixed(9)],
        meaning: "the camera's pose in the model frame as a 9-vector: translation (metres, not scaled) then the first two columns of its rotation matrix",
    },
];

pub const ENCODER_OUTPUTS: &[PortSpec] = &[
    PortSpec {
        name: "context",
        elem: F32,
        dims: &[
            Dim::Batch,
            Dim::Dynamic("context_len (text_len + 1)"),
            Dim::Meta("sport.d_model"),
        ],
        meaning:
            "context tokens (the text and the camera), passed to every denoiser call unchanged",
    },
    PortSpec {
        name: "context_mask",
        elem: F32,
        dims: &[Dim::Batch, Dim::Dynamic("context_len (text_len + 1)")],
        meaning: "1 for a context token, 0 for padding",
    },
    PortSpec {
        name: "shape",
        elem: F32,
        dims: &[
            Dim::Batch,
            Dim::Dynamic("objects"),
            Dim::Meta("sport.shape_dim"),
        ],
        meaning: "per-object shape features of the point-cloud encoder",
    },
];

pub const DENOISER_INPUTS: &[PortSpec] = &[
    PortSpec {
        name: "context",
        elem: F32,
        dims: &[Dim::Batch, Dim::Dynamic("context_len"), Dim::Meta("sport.d_model")],
        meaning: "the encoder's context, repeated per sample",
    },
    PortSpec {
        name: "context_mask",
        elem: F32,
        dims: &[Dim::Batch, Dim::Dynamic("context_len")],
        meaning: "the encoder's context mask, repeated per sample",
    },
    PortSpec {
        name: "shape",
        elem: F32,
        dims: &[Dim::Batch, Dim::Dynamic("objects"), Dim::Meta("sport.shape_dim")],
        meaning: "the encoder's shape features, repeated per sample",
    },
    PortSpec {
        name: "object_type",
        elem: I64,
        dims: &[Dim::Batch, Dim::Dynamic("objects")],
        meaning: "as the encoder's",
    },
    PortSpec {
        name: "poses",
        elem: F32,
        dims: &[Dim::Batch, Dim::Dynamic("objects"), Dim::Fixed(9)],
        meaning: "every object's pose in the model frame (sport.frame) as a 9-vector: translation divided by sport.translation_scale_m, then the first two rotation columns; the noised slots (the movable object, and the references for free-reference models) hold x_t, the others their observed pose",
    },
    PortSpec {
        name: "t",
        elem: I64,
        dims: &[Dim::Batch],
        meaning: "the diffusion timestep, 1..sport.steps (T is pure noise)",
    },
];

/// Inputs a denoiser may declare; the sampler feeds each one its graph has.
pub const DENOISER_OPTIONAL_INPUTS: &[PortSpec] = &[PortSpec {
    name: "clouds",
    elem: F32,
    dims: &[Dim::Batch, Dim::Dynamic("objects"), Dim::Dynamic("points"), Dim::Fixed(3)],
    meaning: "optional (a model trained with `--clearance` declares it): the encoder's clouds, repeated per sample, from which the graph measures how the movable's cloud at x_t meets each other object's (model.py `Denoiser.clearance_features`)",
}];

pub const DENOISER_OUTPUTS: &[PortSpec] = &[PortSpec {
    name: "eps",
    elem: F32,
    dims: &[Dim::Batch, Dim::Dynamic("objects"), Dim::Fixed(9)],
    meaning: "the predicted noise on every slot's pose (x0-predicting models convert inside the graph); the sampler reads the noised slots only; must be finite",
}];

/// One `sport.*` metadata key (each graph carries all of them, identical in both).
#[derive(Debug, Clone, Copy)]
pub struct MetaKey {
    pub key: &'static str,
    /// Required: a graph without it is refused. Optional keys have the default given.
    pub required: bool,
    pub meaning: &'static str,
}

pub const METADATA: &[MetaKey] = &[
    MetaKey { key: "sport.format", required: true, meaning: "`sport-viz-model`" },
    MetaKey { key: "sport.format_version", required: true, meaning: "`1`: the version of this interface" },
    MetaKey { key: "sport.betas", required: true, meaning: "JSON list of the T noise-schedule betas (DDPM); T is the model's step count" },
    MetaKey { key: "sport.translation_scale_m", required: true, meaning: "JSON list of 3 positive numbers: pose translations are divided by these (metres) before the denoiser and multiplied back after" },
    MetaKey { key: "sport.points_per_object", required: true, meaning: "points per object cloud the sampler sends" },
    MetaKey { key: "sport.d_model", required: true, meaning: "width of the context tokens" },
    MetaKey { key: "sport.shape_dim", required: true, meaning: "width of the per-object shape features" },
    MetaKey { key: "sport.train_step", required: true, meaning: "training step of the weights (shown in the recording)" },
    MetaKey { key: "sport.text_encoder", required: true, meaning: "which text encoder made text_hidden (shown; a folder with text_encoder.onnx + tokenizer uses its own)" },
    MetaKey { key: "sport.noised", required: true, meaning: "`movable` (only the movable pose is noised, the paper) or `free-references`" },
    MetaKey { key: "sport.frame", required: false, meaning: "`world` (default: the table frame) or `canonical` (a frame from the viewer and the references)" },
    MetaKey { key: "sport.height", required: false, meaning: "`absolute` (default), `above-support` or `above-columns`: the height is decoded onto the seen clouds below (`above-columns`: each object stands at its top over its points' convex footprint)" },
    MetaKey { key: "sport.table", required: false, meaning: "`none` (default) or `rectangle`: one more slot after the objects holds the fitted table, type 4, its pose the table frame's in the model frame and its cloud sport.points_per_object points evenly along its rectangle's edge (z = 0; dataset.py `table_outline`)" },
    MetaKey { key: "sport.point_encoder", required: false, meaning: "`pointnet` (default) or another name: shown only" },
    MetaKey { key: "sport.prediction", required: false, meaning: "`eps` (default) or `x0`: shown only (the graph always outputs eps)" },
    MetaKey { key: "sport.guidance", required: false, meaning: "default physics-guidance scale for this model (a number >= 0; `--guidance` overrides)" },
    MetaKey { key: "sport.steps", required: false, meaning: "T, informative (the betas rule)" },
];

/// The interface as a Markdown reference (docs/model-interface.md holds it between markers).
pub fn markdown_tables() -> String {
    let ports = |title: &str, specs: &[PortSpec]| {
        let mut s =
            format!("**{title}**\n\n| name | type | shape | meaning |\n|---|---|---|---|\n");
        for p in specs {
            let dims: Vec<String> = p.dims.iter().map(Dim::describe).collect();
            s += &format!(
                "| `{}` | {} | [{}] | {} |\n",
                p.name,
                p.elem_name(),
                dims.join(", "),
                p.meaning
            );
        }
        s + "\n"
    };
    let mut s = String::new();
    s += &ports("encoder.onnx inputs", ENCODER_INPUTS);
    s += &ports("encoder.onnx outputs", ENCODER_OUTPUTS);
    s += &ports("denoiser.onnx inputs", DENOISER_INPUTS);
    s += &ports("denoiser.onnx optional inputs", DENOISER_OPTIONAL_INPUTS);
    s += &ports("denoiser.onnx outputs", DENOISER_OUTPUTS);
    s += "**Metadata** (`metadata_props` of both graphs, identical)\n\n| key | required | meaning |\n|---|---|---|\n";
    for m in METADATA {
        s += &format!(
            "| `{}` | {} | {} |\n",
            m.key,
            if m.required { "yes" } else { "no" },
            m.meaning
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// docs/model-interface.md holds these tables between its markers (regenerate with
    /// `SPORT_VIZ_UPDATE_DOCS=1 cargo test --release --lib model::interface`).
    #[test]
    fn the_interface_page_holds_the_tables_of_this_module() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/model-interface.md");
        let text = std::fs::read_to_string(&path).unwrap();
        let begin = text.find("<!-- interface:begin").expect("begin marker");
        let begin = begin + text[begin..].find("-->").unwrap() + 3;
        let end = text.find("<!-- interface:end -->").expect("end marker");
        let want = format!("\n{}", markdown_tables());
        if std::env::var_os("SPORT_VIZ_UPDATE_DOCS").is_some() {
            let updated = format!("{}{want}{}", &text[..begin], &text[end..]);
            std::fs::write(&path, updated).unwrap();
            return;
        }
        assert!(
            text[begin..end] == want,
            "docs/model-interface.md is out of date: run SPORT_VIZ_UPDATE_DOCS=1 cargo test --release --lib model::interface"
        );
    }

    /// Every required key is one the loader reads.
    #[test]
    fn the_loader_refuses_a_graph_without_each_required_key() {
        let full: std::collections::BTreeMap<&str, &str> = [
            ("sport.format", "sport-viz-model"),
            ("sport.format_version", "1"),
            ("sport.betas", "[0.0001, 0.02]"),
            ("sport.translation_scale_m", "[0.5, 0.5, 0.2]"),
            ("sport.points_per_object", "128"),
            ("sport.d_model", "64"),
            ("sport.shape_dim", "32"),
            ("sport.train_step", "1"),
            ("sport.text_encoder", "x"),
            ("sport.noised", "movable"),
        ]
        .into_iter()
        .collect();
        let path = std::path::Path::new("m/encoder.onnx");
        let read = |skip: &str| {
            crate::model::sport::ModelMeta::from_metadata(
                &|k| {
                    (k != skip)
                        .then(|| full.get(k).map(|v| v.to_string()))
                        .flatten()
                },
                path,
            )
        };
        assert!(read("").is_ok());
        for m in METADATA.iter().filter(|m| m.required) {
            let e = read(m.key).unwrap_err().to_string();
            assert!(e.contains(m.key), "{}: {e}", m.key);
        }
        for m in METADATA.iter().filter(|m| !m.required) {
            assert!(read(m.key).is_ok(), "{} is optional", m.key);
        }
        // `sport.table`: absent and `none` add no slot, `rectangle` the table's, anything else
        // is refused naming the key and what it takes.
        let table = |value: &str| {
            let mut with = full.clone();
            with.insert("sport.table", value);
            crate::model::sport::ModelMeta::from_metadata(
                &|k| with.get(k).map(|v| v.to_string()),
                path,
            )
        };
        assert!(!read("").unwrap().table_slot);
        assert!(!table("none").unwrap().table_slot);
        assert!(table("rectangle").unwrap().table_slot);
        let e = table("round").unwrap_err().to_string();
        assert!(
            e.contains("sport.table is 'round'") && e.contains("'rectangle'"),
            "{e}"
        );
    }
}
