//! Dataset generation (the paper's section III-C, in Rust with rapier): physically valid
//! placements with instructions, written as shards a PyTorch trainer reads without our code.
//!
//! Each instance: objects from the split's library (one movable, one reference, two for
//! "between", and 0–4 irrelevant ones) dropped and settled; an instruction from the grammar
//! ([`grammar`], which proves its object names unambiguous and never consults the parser: the
//! instance's objects and relation are the truth of its sentence); a goal pose for the movable
//! object sampled inside the relation's region (the same predicate code evaluation uses); kept only if the placement is physically valid
//! (collision-free, stable, nothing else displaced) and the relation still holds once settled.
//! Relations are balanced: instance `i` has relation `i mod 6`. Everything is a function of
//! (seed, instance index): shards can be made on many machines (`--shard k/n`) and resumed.
//!
//! # Shard layout (`shard-NNNNN.safetensors`)
//!
//! With `n` instances, `O` = [`MAX_OBJECTS`] object slots and `P` points per object:
//!
//! | tensor | dtype | shape | meaning |
//! |---|---|---|---|
//! | `clouds` | F32 | n×O×P×3 | partial clouds from the rendered depth, table frame, metres (zeros in empty slots) |
//! | `object_type` | U8 | n×O | 0 empty slot, 1 movable, 2 reference, 3 irrelevant |
//! | `object_id` | I32 | n×O | scene object id (0 for an empty slot) |
//! | `initial_pose` | F32 | n×O×9 | `world_from_object`: translation, then the first two rotation columns |
//! | `goal_pose` | F32 | n×9 | the movable object's goal, same 9-D layout |
//! | `camera_pose` | F32 | n×9 | `world_from_camera` (optical frame), same layout |
//! | `relation` | U8 | n | index into left_of, right_of, in_front_of, behind, on_top_of, between |
//!
//! `__metadata__` holds `format` (`sport-viz-shard`), `format_version`, `split`, `phrasing`,
//! `seed`, `shard_index`, `points_per_object`, `instances` (a JSON list: index, scene seed,
//! instruction, template id, relation, movable and reference ids, and per object its asset id,
//! label, colour and shape), `stats` (attempts and rejections per relation in this shard) and,
//! where the goal is not the first valid sample, `roomiest_goal_of`
//! ([`GenConfig::roomiest_goal_of`]).

pub mod grammar;
pub mod shard;

use crate::assets::{self, Split};
use crate::cloud::ObjectCloud;
use crate::geometry::{pose9_from_pose, Pose3};
use crate::language::Role;
use crate::pipeline::{self, RunError, RunOptions, SamplingGeometry};
use crate::relation::Relation;
use crate::sampler::SamplerError;
use crate::scene::{Instruction, Scene};
use crate::sim::{self, SceneConfig};
use grammar::Phrasing;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use shard::Tensor;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Object slots per instance in a shard.
pub const MAX_OBJECTS: usize = 6;
pub const SHARD_FORMAT: &str = "sport-viz-shard";
pub const SHARD_FORMAT_VERSION: &str = "1";
/// Attempts (fresh scenes) per instance before generation gives up on it.
const MAX_ATTEMPTS: u32 = 200;

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenConfig {
    pub split: Split,
    pub phrasing: Phrasing,
    pub seed: u64,
    pub points_per_object: usize,
    pub image_width: u32,
    pub image_height: u32,
    pub per_shard: usize,
    /// Only movable and reference objects of categories the training split never has (the
    /// novel-category evaluation; irrelevant objects may be of any test category).
    pub novel_only: bool,
    /// The stored goal is the roomiest ([`crate::sampler::room_m`]) of this many valid region
    /// samples; 1 (evaluation's instances): the first. A training-data choice: goals that keep
    /// clear of neighbours and inside the relation teach an imprecise model a safer place.
    pub roomiest_goal_of: usize,
}

impl Default for GenConfig {
    fn default() -> Self {
        GenConfig {
            split: Split::Train,
            phrasing: Phrasing::Train,
            seed: 0,
            points_per_object: 256,
            image_width: 160,
            image_height: 120,
            per_shard: 500,
            novel_only: false,
            roomiest_goal_of: 1,
        }
    }
}

/// Attempts and rejections for one relation.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RelationStats {
    pub attempts: u64,
    pub accepted: u64,
    pub unnameable: u64,
    pub not_visible: u64,
    pub no_pose: u64,
    pub collision: u64,
    pub unstable: u64,
    pub others_displaced: u64,
    pub relation_lost_in_settle: u64,
    pub other: u64,
}

impl RelationStats {
    fn add(&mut self, o: &RelationStats) {
        self.attempts += o.attempts;
        self.accepted += o.accepted;
        self.unnameable += o.unnameable;
        self.not_visible += o.not_visible;
        self.no_pose += o.no_pose;
        self.collision += o.collision;
        self.unstable += o.unstable;
        self.others_displaced += o.others_displaced;
        self.relation_lost_in_settle += o.relation_lost_in_settle;
        self.other += o.other;
    }
    /// Fraction of attempts rejected.
    pub fn rejection_rate(&self) -> f64 {
        if self.attempts == 0 {
            0.0
        } else {
            1.0 - self.accepted as f64 / self.attempts as f64
        }
    }
}

pub type Stats = BTreeMap<Relation, RelationStats>;

/// Adds `from`'s counts into `into`.
pub fn merge_stats(into: &mut Stats, from: &Stats) {
    for (r, s) in from {
        into.entry(*r).or_default().add(s);
    }
}

/// One object as the shard metadata describes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectMeta {
    pub id: u16,
    pub asset_id: String,
    pub label: String,
    pub color_name: String,
    pub shape: crate::assets::Shape,
}

/// One instance as the shard metadata describes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceMeta {
    pub index: u64,
    pub scene_seed: u64,
    pub object_count: usize,
    pub instruction: String,
    pub template_id: u16,
    pub relation: Relation,
    pub movable_id: u16,
    pub reference_ids: Vec<u16>,
    pub objects: Vec<ObjectMeta>,
}

/// A generated instance.
#[derive(Debug, Clone)]
pub struct Instance {
    pub meta: InstanceMeta,
    pub scene: Scene,
    pub goal: Pose3,
    pub clouds: Vec<ObjectCloud>,
}

#[derive(Debug, thiserror::Error)]
pub enum GenError {
    #[error("{0}")]
    Split(crate::assets::registry::RegistryError),
    #[error("instance {index}: no valid placement after {MAX_ATTEMPTS} scenes")]
    GaveUp { index: u64 },
    #[error("scene generation: {0}")]
    Sim(#[from] sim::SimError),
    #[error("{path}: {detail}")]
    Io { path: String, detail: String },
    #[error("{path}: {detail}; delete it to regenerate")]
    BadShard { path: String, detail: String },
    #[error("--shard must be k/n with 0 <= k < n (got {0})")]
    ShardSpec(String),
    #[error("instance {0} is not in this dataset (it has {1} instances)")]
    NoSuchInstance(u64, u64),
    #[error("interrupted: {done} of {total} shards in {path} are complete (nothing half-written); run the same command again to resume")]
    Interrupted {
        path: String,
        done: usize,
        total: usize,
    },
}

/// SplitMix64: decorrelates (seed, index, attempt) into independent scene seeds.
fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

fn scene_seed(cfg: &GenConfig, index: u64, attempt: u32) -> u64 {
    mix(mix(cfg.seed ^ mix(index)) ^ attempt as u64)
}

fn scene_config(cfg: &GenConfig, seed: u64, object_count: usize) -> SceneConfig {
    SceneConfig::default()
        .seed(seed)
        .object_count(object_count)
        .image_size(cfg.image_width, cfg.image_height)
}

/// Rebuilds the scene of an instance from its metadata (generation is deterministic).
pub fn instance_scene(cfg: &GenConfig, meta: &InstanceMeta) -> Result<Scene, GenError> {
    let library = assets::library(cfg.split).map_err(GenError::Split)?;
    let mut scene = sim::generate_from(
        &scene_config(cfg, meta.scene_seed, meta.object_count),
        library,
    )?;
    scene.instructions = vec![Instruction {
        text: meta.instruction.clone(),
        movable_id: meta.movable_id,
        reference_ids: meta.reference_ids.clone(),
        relation: meta.relation,
        goal: None,
    }];
    scene.name = format!("{}-instance-{}", cfg.split.as_str(), meta.index);
    Ok(scene)
}

/// Generates instance `index`, with the attempts and rejections it took.
pub fn generate_instance(cfg: &GenConfig, index: u64) -> (Result<Instance, GenError>, Stats) {
    let relation = Relation::ALL[(index % 6) as usize];
    let mut stats = Stats::new();
    let library = match assets::library(cfg.split) {
        Ok(l) => l,
        Err(e) => return (Err(GenError::Split(e)), stats),
    };
    let supports: Vec<&str> = library
        .iter()
        .filter(|a| a.supports_objects)
        .map(|a| a.asset_id)
        .collect();
    for attempt in 0..MAX_ATTEMPTS {
        let s = stats.entry(relation).or_default();
        s.attempts += 1;
        let seed = scene_seed(cfg, index, attempt);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let refs = relation.reference_count();
        let object_count = (1 + refs + rng.random_range(0..=4usize)).min(MAX_OBJECTS);
        let mut scene = match sim::generate_from(&scene_config(cfg, seed, object_count), library) {
            Ok(sc) => sc,
            Err(sim::SimError::NoRoom(_)) => {
                s.other += 1;
                continue;
            }
            Err(e) => return (Err(e.into()), stats),
        };
        scene.instructions.clear();
        // Movable and references: "on top of" needs a reference that can carry objects.
        let mut ids: Vec<u16> = scene.objects.iter().map(|o| o.id).collect();
        ids.shuffle(&mut rng);
        if cfg.novel_only {
            let training = match assets::training_categories() {
                Ok(c) => c,
                Err(e) => return (Err(GenError::Split(e)), stats),
            };
            ids.retain(|&id| {
                scene
                    .object(id)
                    .is_some_and(|o| !training.contains(&o.category))
            });
            if ids.len() < 1 + refs {
                s.other += 1;
                continue;
            }
        }
        let (movable_id, reference_ids) = if relation == Relation::OnTopOf {
            let Some(&r) = ids.iter().find(|&&id| {
                scene
                    .object(id)
                    .is_some_and(|o| supports.contains(&o.asset_id.as_str()))
            }) else {
                s.other += 1;
                continue;
            };
            let Some(&m) = ids.iter().find(|&&id| id != r) else {
                s.other += 1;
                continue;
            };
            (m, vec![r])
        } else {
            (ids[0], ids[1..=refs].to_vec())
        };
        let Some(generated) = grammar::generate(
            &scene,
            movable_id,
            &reference_ids,
            relation,
            cfg.phrasing,
            &mut rng,
        ) else {
            s.unnameable += 1;
            continue;
        };
        // The generator knows what its sentence means and may use the true shapes to make a
        // valid goal: the truth, never a parse of its own text.
        let opts = RunOptions {
            seed,
            points_per_object: cfg.points_per_object,
            geometry: SamplingGeometry::Truth,
            ..Default::default()
        };
        let truth = crate::language::GroundedCommand::known(movable_id, &reference_ids, relation);
        let mut region = crate::sampler::RegionSampler::default()
            .seed(seed)
            .roomiest_of(cfg.roomiest_goal_of);
        let report = match pipeline::run_grounded(
            &scene,
            &generated.text,
            Some(&truth),
            &opts,
            &mut region,
            &mut (),
        ) {
            Ok(r) => r,
            Err(RunError::Cloud(_)) => {
                s.not_visible += 1;
                continue;
            }
            Err(RunError::Sampler(SamplerError::NoValidPose { .. })) => {
                s.no_pose += 1;
                continue;
            }
            Err(_) => {
                s.other += 1;
                continue;
            }
        };
        let r = &report.realism;
        if report.clouds.len() != scene.objects.len() {
            // Training needs every object's cloud (a hidden irrelevant object is skipped by
            // the pipeline, not by the dataset).
            s.not_visible += 1;
        } else if !r.collision_free {
            s.collision += 1;
        } else if !r.stable {
            s.unstable += 1;
        } else if !r.others_undisturbed {
            s.others_displaced += 1;
        } else if !(report.verdict.holds && report.settled_verdict.holds) {
            s.relation_lost_in_settle += 1;
        } else if !stored_goal_is_valid(&scene, &report, relation) {
            // The shard stores the goal as f32 9-D; a placement valid only to the last bit
            // (a domino balanced on its edge) is too fragile to train on.
            s.unstable += 1;
        } else {
            s.accepted += 1;
            let meta = InstanceMeta {
                index,
                scene_seed: seed,
                object_count,
                instruction: generated.text,
                template_id: generated.template_id,
                relation,
                movable_id,
                reference_ids,
                objects: scene
                    .objects
                    .iter()
                    .map(|o| ObjectMeta {
                        id: o.id,
                        asset_id: o.asset_id.clone(),
                        label: o.label.clone(),
                        color_name: o.color_name.clone(),
                        shape: o.shape.clone(),
                    })
                    .collect(),
            };
            return (
                Ok(Instance {
                    meta,
                    goal: report.goal_pose,
                    clouds: report.clouds,
                    scene,
                }),
                stats,
            );
        }
    }
    (Err(GenError::GaveUp { index }), stats)
}

/// Re-checks the goal as a trainer will read it: through the 9-D pose vector.
fn stored_goal_is_valid(scene: &Scene, report: &pipeline::RunReport, relation: Relation) -> bool {
    use crate::physics::{check_placement, BodySpec, RealismThresholds};
    use crate::relation::{evaluate, Body};
    let Ok(goal) = crate::geometry::pose_from_pose9(&pose9_from_pose(&report.goal_pose)) else {
        return false;
    };
    if goal == report.goal_pose {
        return true;
    }
    let Some(movable) = scene.object(report.grounded.movable_id) else {
        return false;
    };
    let refs: Vec<Body> = report
        .grounded
        .reference_ids
        .iter()
        .filter_map(|&id| scene.object(id).map(crate::scene::SceneObject::body))
        .collect();
    let holds = evaluate(
        relation,
        &scene.camera.view_frame(),
        &movable.body_at(goal),
        &refs,
    )
    .is_ok_and(|v| v.holds);
    let others = BodySpec::all_except(&scene.objects, movable.id);
    holds
        && check_placement(
            &scene.table,
            &others,
            &BodySpec::at(movable, goal),
            &RealismThresholds::default(),
            &mut (),
        )
        .is_ok_and(|r| r.realistic)
}

/// The tensors and metadata of a shard of instances.
pub fn shard_bytes(
    cfg: &GenConfig,
    shard_index: usize,
    instances: &[Instance],
    stats: &Stats,
) -> Vec<u8> {
    let (n, o, p) = (instances.len(), MAX_OBJECTS, cfg.points_per_object);
    let mut clouds = vec![0f32; n * o * p * 3];
    let mut types = vec![0u8; n * o];
    let mut ids = vec![0i32; n * o];
    let mut initial = vec![0f32; n * o * 9];
    let mut goal = vec![0f32; n * 9];
    let mut camera = vec![0f32; n * 9];
    let mut relation = vec![0u8; n];
    for (i, inst) in instances.iter().enumerate() {
        for (
            slot,
            ObjectCloud {
                id,
                role,
                points: pts,
            },
        ) in inst.clouds.iter().take(o).enumerate()
        {
            let base = (i * o + slot) * p * 3;
            for (k, q) in pts.iter().take(p).enumerate() {
                clouds[base + k * 3..base + k * 3 + 3].copy_from_slice(&q.to_array());
            }
            types[i * o + slot] = match role {
                Role::Movable => 1,
                Role::Reference => 2,
                Role::Irrelevant => 3,
            };
            ids[i * o + slot] = *id as i32;
            if let Some(obj) = inst.scene.object(*id) {
                initial[(i * o + slot) * 9..(i * o + slot + 1) * 9]
                    .copy_from_slice(&pose9_from_pose(&obj.world_from_object));
            }
        }
        goal[i * 9..(i + 1) * 9].copy_from_slice(&pose9_from_pose(&inst.goal));
        camera[i * 9..(i + 1) * 9]
            .copy_from_slice(&pose9_from_pose(&inst.scene.camera.world_from_camera));
        relation[i] = Relation::ALL
            .iter()
            .position(|r| *r == inst.meta.relation)
            .unwrap_or(0) as u8;
    }
    let mut tensors = BTreeMap::new();
    tensors.insert("clouds".to_string(), Tensor::f32(vec![n, o, p, 3], &clouds));
    tensors.insert("object_type".to_string(), Tensor::u8(vec![n, o], types));
    tensors.insert("object_id".to_string(), Tensor::i32(vec![n, o], &ids));
    tensors.insert(
        "initial_pose".to_string(),
        Tensor::f32(vec![n, o, 9], &initial),
    );
    tensors.insert("goal_pose".to_string(), Tensor::f32(vec![n, 9], &goal));
    tensors.insert("camera_pose".to_string(), Tensor::f32(vec![n, 9], &camera));
    tensors.insert("relation".to_string(), Tensor::u8(vec![n], relation));
    let metas: Vec<&InstanceMeta> = instances.iter().map(|i| &i.meta).collect();
    let mut metadata = BTreeMap::new();
    metadata.insert("format".to_string(), SHARD_FORMAT.to_string());
    metadata.insert(
        "format_version".to_string(),
        SHARD_FORMAT_VERSION.to_string(),
    );
    metadata.insert("split".to_string(), cfg.split.as_str().to_string());
    metadata.insert(
        "phrasing".to_string(),
        serde_json::to_value(cfg.phrasing)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default(),
    );
    metadata.insert("seed".to_string(), cfg.seed.to_string());
    metadata.insert("shard_index".to_string(), shard_index.to_string());
    // Only where it differs from the first valid sample, so default shards stay as they were.
    if cfg.roomiest_goal_of != 1 {
        metadata.insert(
            "roomiest_goal_of".to_string(),
            cfg.roomiest_goal_of.to_string(),
        );
    }
    metadata.insert("points_per_object".to_string(), p.to_string());
    metadata.insert(
        "image_size".to_string(),
        format!("{}x{}", cfg.image_width, cfg.image_height),
    );
    metadata.insert(
        "instances".to_string(),
        serde_json::to_string(&metas).unwrap_or_default(),
    );
    metadata.insert(
        "stats".to_string(),
        serde_json::to_string(stats).unwrap_or_default(),
    );
    shard::encode(&tensors, &metadata)
}

/// A shard read back.
#[derive(Debug, Clone)]
pub struct ShardContents {
    pub tensors: BTreeMap<String, Tensor>,
    pub metadata: BTreeMap<String, String>,
    pub instances: Vec<InstanceMeta>,
    pub stats: Stats,
}

pub fn read_shard(path: &Path) -> Result<ShardContents, GenError> {
    let bytes = std::fs::read(path).map_err(|e| GenError::Io {
        path: path.display().to_string(),
        detail: e.to_string(),
    })?;
    decode_shard(&bytes, path)
}

/// [`read_shard`] of bytes already read (`path` only names them in errors).
pub fn decode_shard(bytes: &[u8], path: &Path) -> Result<ShardContents, GenError> {
    let p = || path.display().to_string();
    let (tensors, metadata) = shard::decode(bytes).map_err(|e| GenError::BadShard {
        path: p(),
        detail: e.to_string(),
    })?;
    let bad = |detail: String| GenError::BadShard { path: p(), detail };
    if metadata.get("format").map(String::as_str) != Some(SHARD_FORMAT) {
        return Err(bad(
            "not a sport-viz shard (metadata 'format' missing)".into()
        ));
    }
    let instances: Vec<InstanceMeta> =
        serde_json::from_str(metadata.get("instances").map(String::as_str).unwrap_or(""))
            .map_err(|e| bad(format!("instances metadata: {e}")))?;
    let stats: Stats =
        serde_json::from_str(metadata.get("stats").map(String::as_str).unwrap_or("{}"))
            .map_err(|e| bad(format!("stats metadata: {e}")))?;
    Ok(ShardContents {
        tensors,
        metadata,
        instances,
        stats,
    })
}

pub fn shard_path(out: &Path, shard_index: usize) -> PathBuf {
    out.join(format!("shard-{shard_index:05}.safetensors"))
}

/// `k/n`: this machine makes the shards whose index is k modulo n.
pub fn parse_shard_spec(s: &str) -> Result<(usize, usize), GenError> {
    let (k, n) = s
        .split_once('/')
        .ok_or_else(|| GenError::ShardSpec(s.into()))?;
    let (k, n): (usize, usize) = (
        k.trim()
            .parse()
            .map_err(|_| GenError::ShardSpec(s.into()))?,
        n.trim()
            .parse()
            .map_err(|_| GenError::ShardSpec(s.into()))?,
    );
    if n == 0 || k >= n {
        return Err(GenError::ShardSpec(s.into()));
    }
    Ok((k, n))
}

/// What a `gen` run did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct GenSummary {
    pub shards_written: usize,
    pub shards_skipped: usize,
    pub instances_written: usize,
    pub seconds: f64,
    /// Over every shard of this machine's part now on disk.
    pub stats: Stats,
}

/// Shard metadata that does not describe a generator configuration.
#[derive(Debug, thiserror::Error)]
pub enum ShardMetadataError {
    #[error("shard metadata lacks '{0}'")]
    Missing(&'static str),
    #[error("shard metadata '{key}': {detail}")]
    Bad { key: &'static str, detail: String },
}

/// Generates this machine's shards of a dataset of `instances` instances into `out`, in
/// parallel over `threads`, skipping shards already complete (resume).
pub fn run(
    cfg: &GenConfig,
    instances: u64,
    out: &Path,
    part: (usize, usize),
    threads: usize,
    progress: &dyn crate::util::Progress,
) -> Result<GenSummary, GenError> {
    assets::library(cfg.split).map_err(GenError::Split)?;
    std::fs::create_dir_all(out).map_err(|e| GenError::Io {
        path: out.display().to_string(),
        detail: format!("cannot create the output folder: {e}"),
    })?;
    // One writer per folder; what a killed writer left half-written goes (shards are written
    // through temporary files and renamed, so a shard under its own name is always whole).
    let _lock = crate::util::FolderLock::acquire(out).map_err(|e| GenError::Io {
        path: out.display().to_string(),
        detail: e.to_string(),
    })?;
    crate::util::remove_stale_temps(out);
    let per = cfg.per_shard.max(1) as u64;
    let shard_count = instances.div_ceil(per) as usize;
    let mine: Vec<usize> = (0..shard_count).filter(|i| i % part.1 == part.0).collect();
    let start = std::time::Instant::now();
    let mut summary = GenSummary::default();
    let total: u64 = mine
        .iter()
        .map(|&i| (instances - i as u64 * per).min(per))
        .sum();
    progress.start("generating", total);
    let shards_mine = mine.len();
    let interrupted = |summary: &GenSummary| GenError::Interrupted {
        path: out.display().to_string(),
        done: summary.shards_written + summary.shards_skipped,
        total: shards_mine,
    };
    for shard_index in mine {
        if crate::util::interrupt::interrupted() {
            return Err(interrupted(&summary));
        }
        let range = shard_index as u64 * per..((shard_index as u64 + 1) * per).min(instances);
        let path = shard_path(out, shard_index);
        if let Ok(existing) = read_shard(&path) {
            let same = existing.metadata.get("seed") == Some(&cfg.seed.to_string())
                && existing.metadata.get("split").map(String::as_str) == Some(cfg.split.as_str())
                && existing.instances.len() as u64 == range.end - range.start
                && stored_roomiest_goal_of(&existing.metadata).ok() == Some(cfg.roomiest_goal_of);
            if same {
                summary.shards_skipped += 1;
                merge_stats(&mut summary.stats, &existing.stats);
                progress.advance(range.end - range.start);
                continue;
            }
        }
        let slots: Vec<std::sync::Mutex<Option<(Result<Instance, GenError>, Stats)>>> =
            range.clone().map(|_| std::sync::Mutex::new(None)).collect();
        let next = std::sync::atomic::AtomicUsize::new(0);
        crossbeam::scope(|s| {
            for _ in 0..threads.max(1) {
                s.spawn(|_| loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if i >= slots.len() || crate::util::interrupt::interrupted() {
                        break;
                    }
                    let result = generate_instance(cfg, range.start + i as u64);
                    if let Ok(mut slot) = slots[i].lock() {
                        *slot = Some(result);
                    }
                    progress.advance(1);
                });
            }
        })
        .map_err(|_| GenError::Io {
            path: path.display().to_string(),
            detail: "a generation thread panicked".into(),
        })?;
        // Stopped mid-shard: the shard is dropped whole (it is regenerated on resume).
        if crate::util::interrupt::interrupted() {
            return Err(interrupted(&summary));
        }
        let mut shard_stats = Stats::new();
        let mut made = Vec::with_capacity(slots.len());
        for slot in slots {
            let (result, stats) = slot
                .into_inner()
                .ok()
                .flatten()
                .ok_or_else(|| GenError::Io {
                    path: path.display().to_string(),
                    detail: "an instance slot was left empty".into(),
                })?;
            merge_stats(&mut shard_stats, &stats);
            made.push(result?);
        }
        let bytes = shard_bytes(cfg, shard_index, &made, &shard_stats);
        crate::util::write_atomic(&path, &bytes).map_err(|e| GenError::Io {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        merge_stats(&mut summary.stats, &shard_stats);
        summary.shards_written += 1;
        summary.instances_written += made.len();
    }
    summary.seconds = start.elapsed().as_secs_f64();
    Ok(summary)
}

/// The config a dataset folder was generated with, read from one of its shards.
pub fn config_of_shard(contents: &ShardContents) -> Result<GenConfig, ShardMetadataError> {
    let m = &contents.metadata;
    let get = |k: &'static str| m.get(k).cloned().ok_or(ShardMetadataError::Missing(k));
    let bad = |key: &'static str, e: &dyn std::fmt::Display| ShardMetadataError::Bad {
        key,
        detail: e.to_string(),
    };
    let (w, h) = get("image_size")?
        .split_once('x')
        .map(|(w, h)| (w.parse().unwrap_or(0), h.parse().unwrap_or(0)))
        .unwrap_or((0, 0));
    Ok(GenConfig {
        split: serde_json::from_value(serde_json::Value::String(get("split")?))
            .map_err(|e| bad("split", &e))?,
        phrasing: serde_json::from_value(serde_json::Value::String(get("phrasing")?))
            .map_err(|e| bad("phrasing", &e))?,
        seed: get("seed")?.parse().map_err(|e| bad("seed", &e))?,
        points_per_object: get("points_per_object")?
            .parse()
            .map_err(|e| bad("points_per_object", &e))?,
        image_width: w,
        image_height: h,
        per_shard: contents.instances.len(),
        novel_only: false,
        roomiest_goal_of: stored_roomiest_goal_of(m)?,
    })
}

/// A shard's [`GenConfig::roomiest_goal_of`]; no key: the first valid sample (the default, and
/// every shard before 2026-12-25).
fn stored_roomiest_goal_of(m: &BTreeMap<String, String>) -> Result<usize, ShardMetadataError> {
    match m.get("roomiest_goal_of") {
        Some(v) => v.parse::<usize>().map_err(|e| ShardMetadataError::Bad {
            key: "roomiest_goal_of",
            detail: e.to_string(),
        }),
        None => Ok(1),
    }
}

/// Every shard of a dataset folder, in file-name order.
pub fn read_dataset(dir: &Path) -> Result<Vec<(PathBuf, ShardContents)>, GenError> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| GenError::Io {
            path: dir.display().to_string(),
            detail: format!("cannot read the dataset folder: {e}"),
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|p| read_shard(&p).map(|c| (p, c)))
        .collect()
}

/// Finds instance `index` in a dataset folder and rebuilds its initial scene (with the
/// instruction and its ground truth), so it can be written as a scene file and recorded.
pub fn show_instance(dir: &Path, index: u64) -> Result<(Scene, InstanceMeta, Pose3), GenError> {
    let mut count = 0u64;
    for (path, contents) in read_dataset(dir)? {
        count += contents.instances.len() as u64;
        if let Some(pos) = contents.instances.iter().position(|m| m.index == index) {
            let cfg = config_of_shard(&contents).map_err(|e| GenError::BadShard {
                path: path.display().to_string(),
                detail: e.to_string(),
            })?;
            let meta = contents.instances[pos].clone();
            let scene = instance_scene(&cfg, &meta)?;
            let same = scene
                .objects
                .iter()
                .map(|o| &o.asset_id)
                .eq(meta.objects.iter().map(|o| &o.asset_id));
            if !same {
                return Err(GenError::BadShard {
                    path: path.display().to_string(),
                    detail: "regenerated scene differs (made by another version of sport-viz)"
                        .into(),
                });
            }
            let goal = contents
                .tensors
                .get("goal_pose")
                .and_then(Tensor::as_f32)
                .and_then(|g| {
                    g.get(pos * 9..pos * 9 + 9)
                        .and_then(|s| <[f32; 9]>::try_from(s).ok())
                })
                .and_then(|g| crate::geometry::pose_from_pose9(&g).ok())
                .ok_or_else(|| GenError::BadShard {
                    path: path.display().to_string(),
                    detail: "goal_pose tensor missing or malformed".into(),
                })?;
            let mut scene = scene;
            if let Some(ins) = scene.instructions.first_mut() {
                ins.goal = Some(crate::geometry::pose_to_xyzw(&goal));
            }
            return Ok((scene, meta, goal));
        }
    }
    Err(GenError::NoSuchInstance(index, count))
}
