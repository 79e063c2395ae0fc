//! The trained SPORT graphs (`encoder.onnx`, `denoiser.onnx`, made by
//! `training/sport_train/export.py`) and the inputs they take.
//!
//! The encoder runs once per scene: text hidden states, every object's partial cloud in its own
//! frame, the object types and the camera pose -> context tokens and per-object shape features.
//! The denoiser runs once per diffusion step: context, shapes, types, every object's pose (the
//! movable one noisy, the others fixed) and t -> the noise on every pose. The graphs carry their
//! schedule and pose scaling as metadata (`sport.*` keys), read here, so Rust and PyTorch
//! cannot disagree.

use super::ddpm::{NoisePredictor, PoseVec, Schedule, POSE_DIM};
use super::runtime::{self, port};
use super::text::{TextStates, TEXT_DIM};
use super::ModelError;
use crate::cloud::ObjectCloud;
use crate::geometry::support::SupportMap;
use crate::geometry::{pose9_from_pose, pose_from_pose9, Pose3, Vec2, Vec3};
use crate::language::Role;
use crate::relation::ViewFrame;
use ort::session::Session;
use ort::value::TensorRef;
use std::path::{Path, PathBuf};

pub const MODEL_FORMAT: &str = "sport-viz-model";
pub const MODEL_FORMAT_VERSION: &str = "1";
pub const ENCODER_FILE: &str = "encoder.onnx";
pub const DENOISER_FILE: &str = "denoiser.onnx";
/// Object type codes of the graphs (as in the shards).
pub const TYPE_MOVABLE: i64 = 1;
pub const TYPE_REFERENCE: i64 = 2;
pub const TYPE_IRRELEVANT: i64 = 3;
/// The fitted table's slot, after the objects (models whose `sport.table` is `rectangle`).
pub const TYPE_TABLE: i64 = 4;

/// The fitted table as a cloud in its own frame (centred, top at z = 0): `points` points
/// evenly spaced along its rectangle's edge, counter-clockwise from the corner (-x, -y). The
/// twin of `table_outline` in training/sport_train/dataset.py (both tests pin the same numbers).
pub fn table_outline(size_m: [f32; 2], points: usize) -> Vec<Vec3> {
    let (w, d) = (size_m[0] as f64, size_m[1] as f64);
    let corners = [
        [-w / 2.0, -d / 2.0],
        [w / 2.0, -d / 2.0],
        [w / 2.0, d / 2.0],
        [-w / 2.0, d / 2.0],
    ];
    let lengths = [w, d, w, d];
    let perimeter = 2.0 * (w + d);
    (0..points)
        .map(|k| {
            let s = k as f64 * (perimeter / points as f64);
            // The edge this arc length falls on (the last one past the end), and how far along.
            let (mut edge, mut start) = (0, 0.0);
            while edge < 3 && s >= start + lengths[edge] {
                start += lengths[edge];
                edge += 1;
            }
            let (a, b) = (corners[edge], corners[(edge + 1) % 4]);
            let f = (s - start) / lengths[edge];
            Vec3::new(
                (a[0] + (b[0] - a[0]) * f) as f32,
                (a[1] + (b[1] - a[1]) * f) as f32,
                0.0,
            )
        })
        .collect()
}

/// What the graphs' metadata says.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelMeta {
    pub schedule: Schedule,
    /// Translations are divided by this (per axis) before they enter the model.
    pub translation_scale_m: [f32; 3],
    pub points_per_object: usize,
    pub d_model: usize,
    pub shape_dim: usize,
    pub train_step: u64,
    pub text_encoder: String,
    /// The per-object cloud encoder inside `encoder.onnx`: "pointnet" or "pct" (graphs exported
    /// before the option carry no key and are PointNets).
    pub point_encoder: String,
    /// Trained with the reference poses noised too (the "free reference poses" ablation).
    pub free_references: bool,
    /// The frame the graphs' poses are in (`sport.frame`; absent = world).
    pub frame: PoseFrame,
    /// What the network's head predicts (`sport.prediction`: "eps" or "x0"; absent = eps). A
    /// record only: the exported denoiser always outputs the noise.
    pub prediction: String,
    /// The physics guidance scale the sampler uses by default (`sport.guidance`; absent: none).
    pub guidance: Option<f32>,
    /// What the movable pose's z means (`sport.height`; absent = absolute).
    pub height: HeightTarget,
    /// The graphs read one more slot after the objects: the fitted table
    /// (`sport.table = rectangle`; absent or `none`: no such slot).
    pub table_slot: bool,
}

/// What the z of the movable object's pose vector means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeightTarget {
    /// The frame origin's height above the table (the paper).
    Absolute,
    /// The height above where the object would rest on the seen clouds under it
    /// ([`crate::geometry::support`]); decoded with the scene's clouds.
    AboveSupport,
    /// The same, with each object standing at its seen top over its whole footprint
    /// ([`SupportMap::from_columns`]).
    AboveColumns,
}

/// The frame of the poses the model reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseFrame {
    /// The table frame of the scene (the paper).
    World,
    /// [`crate::relation::ViewFrame::canonical_frame`]: reference-centred, view-aligned.
    Canonical,
}

/// One scene as the encoder takes it (batch 1).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneInputs {
    pub text: TextStates,
    /// `objects × points × 3`, each object's cloud in its own frame.
    pub clouds: Vec<f32>,
    pub points: usize,
    pub object_type: Vec<i64>,
    /// `objects × 9`, normalised (see [`ModelMeta::normalise`]); the movable slot is overwritten.
    pub poses: Vec<f32>,
    pub camera: [f32; POSE_DIM],
    pub movable_slot: usize,
    /// The slots the sampler denoises: the movable one first, then (free-reference models)
    /// the references.
    pub noised_slots: Vec<usize>,
    /// Scene object id of each slot.
    pub ids: Vec<u16>,
    /// Where the model's frame is: identity for world-frame models.
    pub world_from_model: Pose3,
    /// For above-support (and above-columns) models: the other objects' clouds as a height map in
    /// the model frame, and the movable cloud in its own frame (the graphs' points). Built from
    /// the observed poses, also for free-reference models (as their training targets were).
    pub support: Option<(SupportMap, Vec<Vec3>)>,
}

impl SceneInputs {
    pub fn objects(&self) -> usize {
        self.object_type.len()
    }

    /// From now on an above-support (or above-columns) height is decoded over the table
    /// alone, whatever the other objects' clouds: for a goal known to rest on the table
    /// ([`crate::relation::Relation::goal_on_table`]). A model of absolute heights is unchanged.
    pub fn rest_on_table(&mut self) {
        if let Some((map, _)) = &mut self.support {
            *map = SupportMap::default();
        }
    }

    /// A sampled (normalised) vector as the object's pose in the world; an above-support
    /// height is decoded on the seen surfaces under the sampled xy and rotation.
    pub fn world_from_object(
        &self,
        meta: &ModelMeta,
        v: &PoseVec,
    ) -> Result<Pose3, crate::geometry::Pose9Error> {
        let mut model_from_object = pose_from_pose9(&meta.denormalise(v))?;
        if let Some((map, cloud)) = &self.support {
            model_from_object.translation.z += map.resting_z_m(
                cloud,
                model_from_object.rotation,
                model_from_object.translation.truncate(),
            );
        }
        Ok(self.world_from_model * model_from_object)
    }
}

/// The encoder's output for one scene.
#[derive(Debug, Clone)]
pub struct Encoded {
    pub context: Vec<f32>,
    pub context_mask: Vec<f32>,
    pub context_len: usize,
    pub shape: Vec<f32>,
    /// For a served model: the scene's id on the server (which keeps its encoding; the
    /// vectors above are then empty).
    pub served_scene: Option<u64>,
}

pub struct SportModel {
    graphs: Graphs,
    pub meta: ModelMeta,
    /// The model folder, or the served model's `tcp://` URL.
    pub dir: PathBuf,
}

/// Where the two networks run: the folder's ONNX graphs, or a model server
/// ([`super::served`]) answering the same calls.
enum Graphs {
    Onnx {
        encoder: Session,
        denoiser: Session,
        /// The denoiser declares the optional `clouds` input (a clearance model).
        denoiser_reads_clouds: bool,
    },
    Served(Box<super::served::ServedModel>),
}

/// The committed model: `models/sport-minilm` in the repository (or the current directory).
pub fn default_model_dir() -> PathBuf {
    let rel = Path::new("models/sport-minilm");
    if rel.join(ENCODER_FILE).is_file() {
        return rel.to_path_buf();
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn meta_of(session: &Session, path: &Path) -> Result<ModelMeta, ModelError> {
    let md = session.metadata().map_err(|e| ModelError::BadModel {
        path: path.display().to_string(),
        detail: e.to_string(),
    })?;
    ModelMeta::from_metadata(&|key| md.custom(key), path)
}

impl ModelMeta {
    /// The model's settings from its graph's metadata (`custom` looks a key up), checked: every
    /// missing or malformed key is a [`ModelError::BadModel`] naming it.
    pub fn from_metadata(
        custom: &dyn Fn(&str) -> Option<String>,
        path: &Path,
    ) -> Result<ModelMeta, ModelError> {
        let bad = |detail: String| ModelError::BadModel {
            path: path.display().to_string(),
            detail,
        };
        let get = |key: &str| {
            custom(key).ok_or_else(|| {
                bad(format!(
                "metadata '{key}' is missing: not a graph written by training/sport_train/export.py"
            ))
            })
        };
        let format = get("sport.format")?;
        if format != MODEL_FORMAT {
            return Err(bad(format!(
                "metadata sport.format is '{format}', expected '{MODEL_FORMAT}'"
            )));
        }
        let version = get("sport.format_version")?;
        if version != MODEL_FORMAT_VERSION {
            return Err(bad(format!("model format version {version}; this sport-viz reads version {MODEL_FORMAT_VERSION}: re-export it with this checkout's training/")));
        }
        let betas: Vec<f64> = serde_json::from_str(&get("sport.betas")?)
            .map_err(|e| bad(format!("sport.betas: {e}")))?;
        let schedule = Schedule::from_betas(betas).map_err(|e| bad(format!("sport.betas: {e}")))?;
        let scale: Vec<f32> = serde_json::from_str(&get("sport.translation_scale_m")?)
            .map_err(|e| bad(format!("sport.translation_scale_m: {e}")))?;
        let translation_scale_m: [f32; 3] = scale
            .as_slice()
            .try_into()
            .ok()
            .filter(|s: &[f32; 3]| s.iter().all(|v| v.is_finite() && *v > 0.0))
            .ok_or_else(|| {
                bad(format!(
                    "sport.translation_scale_m is {scale:?}, expected 3 positive numbers"
                ))
            })?;
        let int = |key: &str| -> Result<u64, ModelError> {
            get(key)?
                .parse::<u64>()
                .map_err(|e| bad(format!("{key}: {e}")))
        };
        Ok(ModelMeta {
            schedule,
            translation_scale_m,
            points_per_object: int("sport.points_per_object")? as usize,
            d_model: int("sport.d_model")? as usize,
            shape_dim: int("sport.shape_dim")? as usize,
            train_step: int("sport.train_step")?,
            text_encoder: get("sport.text_encoder")?,
            point_encoder: custom("sport.point_encoder").unwrap_or_else(|| "pointnet".to_owned()),
            frame: match custom("sport.frame").as_deref() {
                None | Some("world") => PoseFrame::World,
                Some("canonical") => PoseFrame::Canonical,
                Some(other) => {
                    return Err(bad(format!(
                        "sport.frame is '{other}', expected 'world' or 'canonical'"
                    )))
                }
            },
            prediction: custom("sport.prediction").unwrap_or_else(|| "eps".to_owned()),
            guidance: match custom("sport.guidance") {
                None => None,
                Some(v) => Some(
                    v.parse::<f32>()
                        .ok()
                        .filter(|g| g.is_finite() && *g >= 0.0)
                        .ok_or_else(|| {
                            bad(format!("sport.guidance is '{v}', expected a number >= 0"))
                        })?,
                ),
            },
            height: match custom("sport.height").as_deref() {
                None | Some("absolute") => HeightTarget::Absolute,
                Some("above-support") => HeightTarget::AboveSupport,
                Some("above-columns") => HeightTarget::AboveColumns,
                Some(other) => {
                    return Err(bad(format!(
                        "sport.height is '{other}', expected 'absolute', 'above-support' or 'above-columns'"
                    )))
                }
            },
            table_slot: match custom("sport.table").as_deref() {
                None | Some("none") => false,
                Some("rectangle") => true,
                Some(other) => {
                    return Err(bad(format!(
                        "sport.table is '{other}', expected 'none' or 'rectangle'"
                    )))
                }
            },
            free_references: match get("sport.noised")?.as_str() {
                "movable" => false,
                "free-references" => true,
                other => {
                    return Err(bad(format!(
                        "sport.noised is '{other}', expected 'movable' or 'free-references'"
                    )))
                }
            },
        })
    }
}

impl ModelMeta {
    pub fn normalise(&self, pose: &[f32; POSE_DIM]) -> PoseVec {
        let mut v = *pose;
        for k in 0..3 {
            v[k] /= self.translation_scale_m[k];
        }
        v
    }
    pub fn denormalise(&self, v: &PoseVec) -> [f32; POSE_DIM] {
        let mut p = *v;
        for k in 0..3 {
            p[k] *= self.translation_scale_m[k];
        }
        p
    }
}

impl SportModel {
    /// Opens `dir/encoder.onnx` and `dir/denoiser.onnx` and checks their ports and metadata.
    pub fn load(dir: &Path) -> Result<SportModel, ModelError> {
        let url = dir.to_string_lossy();
        if super::served::is_url(&url) {
            let served = super::served::ServedModel::connect(&url)?;
            // A sampler server has no schedule or widths of its own: what only a denoiser
            // needs may be left out.
            let defaults: &[(&str, &str)] = if served.kind == super::served::ServedKind::Sampler {
                &[
                    ("sport.format", MODEL_FORMAT),
                    ("sport.format_version", MODEL_FORMAT_VERSION),
                    ("sport.betas", "[0.5]"),
                    ("sport.d_model", "0"),
                    ("sport.shape_dim", "0"),
                    ("sport.train_step", "0"),
                    ("sport.text_encoder", "all-MiniLM-L6-v2 (shared)"),
                    ("sport.noised", "movable"),
                ]
            } else {
                &[]
            };
            let get = |k: &str| {
                served.metadata.get(k).cloned().or_else(|| {
                    defaults
                        .iter()
                        .find(|(d, _)| *d == k)
                        .map(|(_, v)| v.to_string())
                })
            };
            let meta = ModelMeta::from_metadata(&get, dir)?;
            return Ok(SportModel {
                graphs: Graphs::Served(Box::new(served)),
                meta,
                dir: dir.to_path_buf(),
            });
        }
        // Names, element types and ranks from the one interface table (`model check` reads
        // the same table for every dimension too).
        let ports = |specs: &[super::interface::PortSpec]| -> Vec<runtime::Port> {
            specs
                .iter()
                .map(|p| port(p.name, p.elem, p.dims.len()))
                .collect()
        };
        use super::interface::{
            DENOISER_INPUTS, DENOISER_OPTIONAL_INPUTS, DENOISER_OUTPUTS, ENCODER_INPUTS,
            ENCODER_OUTPUTS,
        };
        let enc_path = dir.join(ENCODER_FILE);
        let den_path = dir.join(DENOISER_FILE);
        let encoder = runtime::open_session(&enc_path, 1)?;
        runtime::check_ports(
            &encoder,
            &enc_path,
            &ports(ENCODER_INPUTS),
            &ports(ENCODER_OUTPUTS),
        )?;
        let denoiser = runtime::open_session(&den_path, 1)?;
        runtime::check_ports(
            &denoiser,
            &den_path,
            &ports(DENOISER_INPUTS),
            &ports(DENOISER_OUTPUTS),
        )?;
        // A clearance model's denoiser also reads the clouds (interface: optional inputs).
        let declared = runtime::declared_inputs(&denoiser, DENOISER_OPTIONAL_INPUTS);
        runtime::check_ports(&denoiser, &den_path, &ports(&declared), &[])?;
        let denoiser_reads_clouds = declared.iter().any(|p| p.name == "clouds");
        let meta = meta_of(&encoder, &enc_path)?;
        let den_meta = meta_of(&denoiser, &den_path)?;
        if den_meta != meta {
            return Err(ModelError::BadModel {
                path: den_path.display().to_string(),
                detail: format!(
                    "its metadata differs from {}: the two graphs come from different exports",
                    enc_path.display()
                ),
            });
        }
        Ok(SportModel {
            graphs: Graphs::Onnx {
                encoder,
                denoiser,
                denoiser_reads_clouds,
            },
            meta,
            dir: dir.to_path_buf(),
        })
    }

    /// Builds the encoder inputs of a scene: slots in scene order, each object's cloud moved
    /// into its own frame (`object_from_world * p`) and cut to the model's point count (the
    /// clouds are farthest-point samples in selection order, so a prefix is one too). A model
    /// with a table slot gets one more after the objects: `table` (the fitted table, whose
    /// frame is the world frame) as [`table_outline`], id 0.
    pub fn scene_inputs(
        &self,
        text: TextStates,
        clouds: &[ObjectCloud],
        world_from_objects: &[(u16, Pose3)],
        world_from_camera: &Pose3,
        table: &crate::scene::Table,
    ) -> Result<SceneInputs, ModelError> {
        let p = self.meta.points_per_object;
        let pose_of = |id: &u16| {
            world_from_objects
                .iter()
                .find(|(i, _)| i == id)
                .map(|(_, p)| *p)
                .ok_or_else(|| ModelError::Inputs(format!("object {id} has no pose")))
        };
        let world_from_model = match self.meta.frame {
            PoseFrame::World => Pose3::IDENTITY,
            PoseFrame::Canonical => {
                let mut refs: Vec<Vec2> = Vec::new();
                for ObjectCloud { id, role, .. } in clouds {
                    if *role == Role::Reference {
                        refs.push(pose_of(id)?.translation.truncate());
                    }
                }
                ViewFrame::from_world_from_camera(world_from_camera).canonical_frame(&refs)
            }
        };
        let model_from_world = world_from_model.inverse();
        let mut out_clouds = Vec::with_capacity(clouds.len() * p * 3);
        let mut types = Vec::new();
        let mut poses = Vec::new();
        let mut ids = Vec::new();
        let mut movable_slot = None;
        let mut seen_in_model: Vec<Vec<Vec3>> = Vec::new();
        let mut movable_cloud = Vec::new();
        for (
            slot,
            ObjectCloud {
                id,
                role,
                points: pts,
            },
        ) in clouds.iter().enumerate()
        {
            if pts.is_empty() {
                return Err(ModelError::Inputs(format!(
                    "object {id} has an empty cloud: it is not visible to the camera"
                )));
            }
            let pose = pose_of(id)?;
            let object_from_world = pose.inverse();
            if *role != Role::Movable {
                seen_in_model.push(Vec::with_capacity(p));
            }
            // Repeat the last points when an object shows fewer than p (as the shards do).
            for k in 0..p {
                let point = pts[k.min(pts.len() - 1)];
                let q = object_from_world * point;
                out_clouds.extend_from_slice(&q.to_array());
                if *role == Role::Movable {
                    movable_cloud.push(q);
                } else if let Some(seen) = seen_in_model.last_mut() {
                    seen.push(model_from_world * point);
                }
            }
            types.push(match role {
                Role::Movable => TYPE_MOVABLE,
                Role::Reference => TYPE_REFERENCE,
                Role::Irrelevant => TYPE_IRRELEVANT,
            });
            if *role == Role::Movable {
                movable_slot = Some(slot);
            }
            poses.extend_from_slice(
                &self
                    .meta
                    .normalise(&pose9_from_pose(&(model_from_world * pose))),
            );
            ids.push(*id);
        }
        let movable_slot = movable_slot.ok_or_else(|| {
            ModelError::Inputs("the scene's clouds have no movable object".into())
        })?;
        if self.meta.table_slot {
            if !table.size_m.iter().all(|v| v.is_finite() && *v > 0.0) {
                return Err(ModelError::Inputs(format!(
                    "the scene's table is {:?} m: this model reads the fitted table's rectangle (sport.table = rectangle), so the scene needs a table with a positive size",
                    table.size_m
                )));
            }
            // Not a support: the table is z = 0, which every height decode stands on anyway.
            for q in table_outline(table.size_m, p) {
                out_clouds.extend_from_slice(&q.to_array());
            }
            types.push(TYPE_TABLE);
            // The table's frame is the world's: its pose in the model frame is model_from_world.
            poses.extend_from_slice(&self.meta.normalise(&pose9_from_pose(&model_from_world)));
            ids.push(0);
        }
        let mut noised_slots = vec![movable_slot];
        if self.meta.free_references {
            noised_slots.extend((0..types.len()).filter(|&s| types[s] == TYPE_REFERENCE));
        }
        if out_clouds.iter().chain(&poses).any(|v| !v.is_finite()) {
            return Err(ModelError::Inputs(
                "a cloud or pose holds NaN or infinity".into(),
            ));
        }
        Ok(SceneInputs {
            text,
            clouds: out_clouds,
            points: p,
            object_type: types,
            poses,
            camera: pose9_from_pose(&(model_from_world * *world_from_camera)),
            movable_slot,
            noised_slots,
            ids,
            world_from_model,
            support: match self.meta.height {
                HeightTarget::Absolute => None,
                HeightTarget::AboveSupport => Some((
                    SupportMap::from_objects(seen_in_model.iter().map(|c| &c[..])),
                    movable_cloud,
                )),
                HeightTarget::AboveColumns => Some((
                    SupportMap::from_columns(seen_in_model.iter().map(|c| &c[..])),
                    movable_cloud,
                )),
            },
        })
    }

    /// Whether this is a served sampler (whole scored samples, no denoising steps).
    pub fn is_served_sampler(&self) -> bool {
        matches!(&self.graphs, Graphs::Served(s) if s.kind == super::served::ServedKind::Sampler)
    }

    /// A served sampler's `samples` samples of the noised slots (`noised_slots.len()` poses
    /// each, normalised model frame, as the denoiser's x_0) and their scores.
    pub fn sample_served(
        &mut self,
        inputs: &SceneInputs,
        encoded: &Encoded,
        samples: usize,
        seed: u64,
    ) -> Result<(Vec<PoseVec>, Vec<f32>), ModelError> {
        let Graphs::Served(served) = &mut self.graphs else {
            return Err(ModelError::Inference("not a served sampler".into()));
        };
        let id = encoded.served_scene.ok_or_else(|| {
            ModelError::Inference("a scene encoded elsewhere sent to a model server".into())
        })?;
        let noised: Vec<i64> = inputs.noised_slots.iter().map(|&s| s as i64).collect();
        let (poses, scores) = served.sample(
            id,
            (&inputs.object_type, &inputs.poses, &noised),
            inputs.objects(),
            samples,
            seed,
        )?;
        if poses.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite {
                path: served.url().to_string(),
                output: "poses",
                at: String::new(),
            });
        }
        let out = poses
            .chunks_exact(POSE_DIM)
            .map(|c| std::array::from_fn(|k| c[k]))
            .collect();
        Ok((out, scores))
    }

    /// For a served model: the server's own compute time over its denoiser calls, and the
    /// calls (`bench --served` tells the transport's share from them).
    pub fn served_compute(&self) -> Option<(f64, u64)> {
        match &self.graphs {
            Graphs::Served(s) => Some((s.compute_secs, s.denoise_calls)),
            Graphs::Onnx { .. } => None,
        }
    }

    /// Runs the scene encoder (once per scene).
    pub fn encode(&mut self, inputs: &SceneInputs) -> Result<Encoded, ModelError> {
        let inf = |e: ort::Error| ModelError::Inference(format!("encoder: {e}"));
        let (l, o, p) = (inputs.text.tokens, inputs.objects(), inputs.points);
        let mask = vec![1f32; l];
        let encoder = match &mut self.graphs {
            Graphs::Onnx { encoder, .. } => encoder,
            Graphs::Served(served) => {
                use super::served::Array;
                let (id, n) = served.encode(&[
                    (
                        "text_hidden",
                        vec![1, l, TEXT_DIM],
                        Array::F32(inputs.text.hidden.clone()),
                    ),
                    ("text_mask", vec![1, l], Array::F32(mask)),
                    // For a server whose model fine-tuned its own text encoder; others ignore it.
                    (
                        "input_ids",
                        vec![1, l],
                        Array::I64(inputs.text.token_ids.clone()),
                    ),
                    (
                        "clouds",
                        vec![1, o, p, 3],
                        Array::F32(inputs.clouds.clone()),
                    ),
                    (
                        "object_type",
                        vec![1, o],
                        Array::I64(inputs.object_type.clone()),
                    ),
                    (
                        "camera_pose",
                        vec![1, POSE_DIM],
                        Array::F32(inputs.camera.to_vec()),
                    ),
                ])?;
                return Ok(Encoded {
                    context: Vec::new(),
                    context_mask: Vec::new(),
                    context_len: n,
                    shape: Vec::new(),
                    served_scene: Some(id),
                });
            }
        };
        let outputs = encoder
            .run(ort::inputs![
                "text_hidden" => TensorRef::from_array_view(([1, l, TEXT_DIM], &inputs.text.hidden[..])).map_err(inf)?,
                "text_mask" => TensorRef::from_array_view(([1, l], &mask[..])).map_err(inf)?,
                "clouds" => TensorRef::from_array_view(([1, o, p, 3], &inputs.clouds[..])).map_err(inf)?,
                "object_type" => TensorRef::from_array_view(([1, o], &inputs.object_type[..])).map_err(inf)?,
                "camera_pose" => TensorRef::from_array_view(([1, POSE_DIM], &inputs.camera[..])).map_err(inf)?,
            ])
            .map_err(inf)?;
        let take = |name: &'static str, want: &[usize]| -> Result<Vec<f32>, ModelError> {
            let (shape, data) = outputs[name].try_extract_tensor::<f32>().map_err(inf)?;
            let got: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
            if got != want {
                return Err(ModelError::Inference(format!(
                    "encoder output '{name}' has shape {got:?}, expected {want:?}"
                )));
            }
            if data.iter().any(|v| !v.is_finite()) {
                return Err(ModelError::NonFinite {
                    path: self.dir.join("encoder.onnx").display().to_string(),
                    output: name,
                    at: String::new(),
                });
            }
            Ok(data.to_vec())
        };
        let n = l + 1;
        Ok(Encoded {
            context: take("context", &[1, n, self.meta.d_model])?,
            context_mask: take("context_mask", &[1, n])?,
            context_len: n,
            shape: take("shape", &[1, o, self.meta.shape_dim])?,
            served_scene: None,
        })
    }

    /// One denoiser call for samples of the same scene: `x_t` holds `noised_slots.len()` noisy
    /// poses per sample (in that order); the other slots keep their fixed poses. Returns the
    /// predicted noise in the same layout.
    pub fn denoise(
        &mut self,
        inputs: &SceneInputs,
        encoded: &Encoded,
        x_t: &[PoseVec],
        t: usize,
    ) -> Result<Vec<PoseVec>, ModelError> {
        Ok(self
            .denoise_scenes(&[(inputs, encoded, x_t)], t)?
            .pop()
            .unwrap_or_default())
    }

    /// One denoiser call for several scenes at once (each with its samples, laid out as in
    /// [`SportModel::denoise`]): text and object slots are padded to the longest scene and
    /// masked, so every scene gets what it would get alone.
    pub fn denoise_scenes(
        &mut self,
        scenes: &[(&SceneInputs, &Encoded, &[PoseVec])],
        t: usize,
    ) -> Result<Vec<Vec<PoseVec>>, ModelError> {
        if let Graphs::Served(served) = &mut self.graphs {
            return denoise_served(served, scenes, t);
        }
        let inf = |e: ort::Error| ModelError::Inference(format!("denoiser: {e}"));
        let (d, sd) = (self.meta.d_model, self.meta.shape_dim);
        let n = scenes.iter().map(|s| s.1.context_len).max().unwrap_or(0);
        let o = scenes.iter().map(|s| s.0.objects()).max().unwrap_or(0);
        let mut rows = 0;
        for (inputs, _, x_t) in scenes {
            rows += samples_in(inputs, x_t)?;
        }
        if rows == 0 {
            return Ok(scenes.iter().map(|_| Vec::new()).collect());
        }
        let b = rows;
        let mut context = vec![0f32; b * n * d];
        let mut cmask = vec![0f32; b * n];
        let mut shape = vec![0f32; b * o * sd];
        let mut types = vec![0i64; b * o];
        let mut poses = vec![0f32; b * o * POSE_DIM];
        let reads_clouds = matches!(
            self.graphs,
            Graphs::Onnx {
                denoiser_reads_clouds: true,
                ..
            }
        );
        let p = scenes.first().map_or(0, |s| s.0.points);
        if reads_clouds && scenes.iter().any(|s| s.0.points != p) {
            return Err(ModelError::Inputs(
                "scenes with different point counts in one denoiser call".into(),
            ));
        }
        let mut clouds = vec![0f32; if reads_clouds { b * o * p * 3 } else { 0 }];
        let mut row = 0;
        for (inputs, enc, x_t) in scenes {
            let per = inputs.noised_slots.len();
            let (ns, os) = (enc.context_len, inputs.objects());
            for i in 0..x_t.len() / per {
                let r = row + i;
                context[r * n * d..r * n * d + ns * d].copy_from_slice(&enc.context);
                cmask[r * n..r * n + ns].copy_from_slice(&enc.context_mask);
                shape[r * o * sd..r * o * sd + os * sd].copy_from_slice(&enc.shape);
                types[r * o..r * o + os].copy_from_slice(&inputs.object_type);
                fill_pose_row(inputs, x_t, i, &mut poses[r * o * POSE_DIM..]);
                if reads_clouds {
                    let at = r * o * p * 3;
                    clouds[at..at + inputs.clouds.len()].copy_from_slice(&inputs.clouds);
                }
            }
            row += x_t.len() / per;
        }
        let ts = vec![t as i64; b];
        let Graphs::Onnx { denoiser, .. } = &mut self.graphs else {
            return Err(ModelError::Inference("no denoiser graph".into()));
        };
        let mut feeds = ort::inputs![
            "context" => TensorRef::from_array_view(([b, n, d], &context[..])).map_err(inf)?,
            "context_mask" => TensorRef::from_array_view(([b, n], &cmask[..])).map_err(inf)?,
            "shape" => TensorRef::from_array_view(([b, o, sd], &shape[..])).map_err(inf)?,
            "object_type" => TensorRef::from_array_view(([b, o], &types[..])).map_err(inf)?,
            "poses" => TensorRef::from_array_view(([b, o, POSE_DIM], &poses[..])).map_err(inf)?,
            "t" => TensorRef::from_array_view(([b], &ts[..])).map_err(inf)?,
        ];
        if reads_clouds {
            feeds.push((
                "clouds".into(),
                TensorRef::from_array_view(([b, o, p, 3], &clouds[..]))
                    .map_err(inf)?
                    .into(),
            ));
        }
        let outputs = denoiser.run(feeds).map_err(inf)?;
        let (shape_out, data) = outputs["eps"].try_extract_tensor::<f32>().map_err(inf)?;
        let got: Vec<usize> = shape_out.iter().map(|&d| d as usize).collect();
        if got != [b, o, POSE_DIM] {
            return Err(ModelError::Inference(format!(
                "denoiser output 'eps' has shape {got:?}, expected {:?}",
                [b, o, POSE_DIM]
            )));
        }
        if data.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite {
                path: self.dir.join("denoiser.onnx").display().to_string(),
                output: "eps",
                at: format!(" at diffusion step {t}"),
            });
        }
        let mut out = Vec::with_capacity(scenes.len());
        let mut row = 0;
        for (inputs, _, x_t) in scenes {
            out.push(noised_eps(
                inputs,
                x_t.len(),
                &data[row * o * POSE_DIM..],
                o,
            ));
            row += x_t.len() / inputs.noised_slots.len();
        }
        Ok(out)
    }
}

/// How many samples `x_t` holds for one scene (`noised_slots.len()` poses each).
fn samples_in(inputs: &SceneInputs, x_t: &[PoseVec]) -> Result<usize, ModelError> {
    let per = inputs.noised_slots.len();
    if per == 0 || x_t.len() % per != 0 {
        return Err(ModelError::Inputs(format!(
            "{} poses do not split into samples of {per}",
            x_t.len()
        )));
    }
    Ok(x_t.len() / per)
}

/// Sample `i`'s denoiser input row (from the start of `row`): every slot's fixed pose, the
/// noised slots at that sample's x_t.
fn fill_pose_row(inputs: &SceneInputs, x_t: &[PoseVec], i: usize, row: &mut [f32]) {
    let per = inputs.noised_slots.len();
    row[..inputs.poses.len()].copy_from_slice(&inputs.poses);
    for j in 0..per {
        let at = inputs.noised_slots[j] * POSE_DIM;
        row[at..at + POSE_DIM].copy_from_slice(&x_t[i * per + j]);
    }
}

/// The noised slots' predicted noise of one scene's `count` poses, from denoiser output rows of
/// `o` slots starting at the start of `data` (the inverse of [`fill_pose_row`]).
fn noised_eps(inputs: &SceneInputs, count: usize, data: &[f32], o: usize) -> Vec<PoseVec> {
    let per = inputs.noised_slots.len();
    (0..count)
        .map(|j| {
            let at = ((j / per) * o + inputs.noised_slots[j % per]) * POSE_DIM;
            std::array::from_fn(|k| data[at + k])
        })
        .collect()
}

/// [`SportModel::denoise_scenes`] on a model server: one `denoise` call per scene (the server
/// keeps each scene's encoding), the same pose layout and checks as the ONNX path.
fn denoise_served(
    served: &mut super::served::ServedModel,
    scenes: &[(&SceneInputs, &Encoded, &[PoseVec])],
    t: usize,
) -> Result<Vec<Vec<PoseVec>>, ModelError> {
    let mut out = Vec::with_capacity(scenes.len());
    for (inputs, enc, x_t) in scenes {
        let b = samples_in(inputs, x_t)?;
        let id = enc.served_scene.ok_or_else(|| {
            ModelError::Inference("a scene encoded elsewhere sent to a model server".into())
        })?;
        let o = inputs.objects();
        let mut poses = vec![0f32; b * o * POSE_DIM];
        for i in 0..b {
            fill_pose_row(inputs, x_t, i, &mut poses[i * o * POSE_DIM..]);
        }
        let types = inputs.object_type.repeat(b);
        let eps = served.denoise(id, &types, &poses, &vec![t as i64; b], (b, o))?;
        if eps.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite {
                path: served.url().to_string(),
                output: "eps",
                at: format!(" at diffusion step {t}"),
            });
        }
        out.push(noised_eps(inputs, x_t.len(), &eps, o));
    }
    Ok(out)
}

/// The denoiser of one encoded scene as a [`NoisePredictor`] for [`super::ddpm::sample`].
pub struct ScenePredictor<'a> {
    pub model: &'a mut SportModel,
    pub inputs: &'a SceneInputs,
    pub encoded: &'a Encoded,
}

impl NoisePredictor for ScenePredictor<'_> {
    type Error = ModelError;
    fn predict(&mut self, x_t: &[PoseVec], t: usize) -> Result<Vec<PoseVec>, ModelError> {
        self.model.denoise(self.inputs, self.encoded, x_t, t)
    }
}

/// Several encoded scenes sampled together: the batch is scene-major, `samples[i]` samples
/// (of `noised_slots.len()` poses each) for scene i, and every step is one denoiser call.
pub struct MultiScenePredictor<'a> {
    pub model: &'a mut SportModel,
    pub scenes: Vec<(&'a SceneInputs, &'a Encoded)>,
    pub samples: Vec<usize>,
}

impl NoisePredictor for MultiScenePredictor<'_> {
    type Error = ModelError;
    fn predict(&mut self, x_t: &[PoseVec], t: usize) -> Result<Vec<PoseVec>, ModelError> {
        let mut parts = Vec::with_capacity(self.scenes.len());
        let mut at = 0;
        for ((inputs, enc), &k) in self.scenes.iter().zip(&self.samples) {
            let len = k * inputs.noised_slots.len();
            let chunk = x_t.get(at..at + len).ok_or_else(|| {
                ModelError::Inputs(format!(
                    "batch of {} poses is too short for the scenes",
                    x_t.len()
                ))
            })?;
            parts.push((*inputs, *enc, chunk));
            at += len;
        }
        Ok(self
            .model
            .denoise_scenes(&parts, t)?
            .into_iter()
            .flatten()
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The numbers `test_table_outline_walks_the_rectangle_edge_counter_clockwise`
    /// (training/tests/test_model.py) pins for the Python twin.
    #[test]
    fn table_outline_matches_the_python_twin() {
        let want = [
            [-0.45, -0.35],
            [-0.05, -0.35],
            [0.35, -0.35],
            [0.45, -0.05],
            [0.45, 0.35],
            [0.05, 0.35],
            [-0.35, 0.35],
            [-0.45, 0.05],
        ];
        let got = table_outline([0.9, 0.7], 8);
        assert_eq!(got.len(), 8);
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g.x - w[0]).abs() < 1e-6 && (g.y - w[1]).abs() < 1e-6 && g.z == 0.0,
                "{g:?} vs {w:?}"
            );
        }
        // On the edge at any count.
        for q in table_outline([0.9, 0.7], 128) {
            let on_x = (q.x.abs() - 0.45).abs() < 1e-5;
            let on_y = (q.y.abs() - 0.35).abs() < 1e-5;
            assert!(
                (on_x || on_y) && q.x.abs() <= 0.45 + 1e-5 && q.y.abs() <= 0.35 + 1e-5,
                "{q:?}"
            );
        }
    }
}
