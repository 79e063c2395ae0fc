//! Evaluation: the paper's Table 1 on objects never seen in training.
//!
//! Instances come from the dataset generator on the test split (Google Scanned Objects and HOPE
//! scans; optionally the held-out phrasings, or only objects of categories training never saw)
//! with an evaluation seed of their own, so every instance is known to be solvable. The
//! generator made each instruction from the instance's objects and relation (it never asks the
//! parser), so that is the truth the parse is scored against. Each instance is run through the
//! same [`pipeline::run_grounded`] the debugger runs, with `()` as observer: the parser's
//! grounding, the masks ([`Masks`]: the simulator's, the paper's SPORT* setting, or our own
//! segmentation of a noisy rendering), and a sampler that sees only the observed scene (the
//! segmented clouds' hulls and the table). The judge has the truth. An instance counts for:
//!
//! - **pose accuracy**: the relation holds for the final poses, after the rapier settle (the
//!   paper's definition); the relation at the sampled pose is kept as a diagnostic column;
//! - **physical realism**: collision-free, stable, nothing else displaced (rapier settle);
//! - **overall success**: both.
//!
//! A parse that fails, or names other objects or another relation than the instance, and a
//! movable or reference object no segment covers, fail the instance in every column.
//! Diagnostics that put an oracle back (`oracle_parse`, [`SamplingGeometry::Truth`]) exist only
//! to measure what each oracle was worth; reports say when one was used.

/// Table 1 in the documents, from the committed reports.
pub mod table1;

use crate::assets::Split;
use crate::cloud::CloudError;
use crate::datagen::{self, grammar::Phrasing, GenConfig};
use crate::language::GroundedCommand;
use crate::model::ModelError;
use crate::pipeline::{
    self, RunError, RunObserver, RunOptions, RunReport, SamplerKind, SamplerSpec, SamplingGeometry,
};
use crate::relation::Relation;
use crate::sampler::diffusion::DiffusionOptions;
use crate::sampler::GoalSampler;
use crate::scene::Scene;
use crate::util::Progress;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Seed of the evaluation instances (distinct from the datasets' default seed 0).
pub const EVAL_SEED: u64 = 7_000_001;

#[derive(Debug, Clone)]
pub struct EvalConfig {
    pub split: Split,
    pub phrasing: Phrasing,
    pub instances: u64,
    pub seed: u64,
    /// The sampler: kind, model, and K, steps and selection of the diffusion sampler (its
    /// `verify_threads` is set to 1 here: evaluation already runs one instance per thread).
    pub sampler: SamplerSpec,
    pub threads: usize,
    /// Write a recording of every failure here.
    pub triage: Option<PathBuf>,
    /// With `triage`: every instance is a case of the triage recording and report, not only
    /// the failures (per-instance recordings stay failures only).
    pub triage_all: bool,
    /// What the sampler's physics sees (observed: the robot's view; truth: a diagnostic oracle).
    pub geometry: SamplingGeometry,
    /// Diagnostic oracle: the instance's truth instead of the parse.
    pub oracle_parse: bool,
    /// Object frames of the observed scene (the scene's poses, or the clouds' footprints).
    pub frames: crate::cloud::observed::ObjectFrames,
    pub masks: Masks,
    /// Only instances whose movable and reference objects are of categories training never saw.
    pub novel_only: bool,
    /// The command line, stored in the report.
    pub command: String,
}

/// Where the object masks come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Masks {
    /// The simulator's instance masks (the paper's SPORT*).
    #[default]
    Truth,
    /// Our capture segmentation ([`crate::capture::scene_from_frame`]: plane, clusters, splits)
    /// of the instance's rendering with Kinect-like depth noise; each segment takes the name of
    /// the simulated object it overlaps most (a stand-in for an open-vocabulary recognizer).
    Segmented,
}

impl Masks {
    pub fn as_str(self) -> &'static str {
        match self {
            Masks::Truth => "truth",
            Masks::Segmented => "segmented",
        }
    }
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            split: Split::Test,
            phrasing: Phrasing::Train,
            instances: 100,
            seed: EVAL_SEED,
            sampler: SamplerSpec::new(SamplerKind::Diffusion),
            threads: 1,
            triage: None,
            triage_all: false,
            geometry: SamplingGeometry::Observed,
            oracle_parse: false,
            frames: crate::cloud::observed::ObjectFrames::Observed,
            masks: Masks::Truth,
            novel_only: false,
            command: String::new(),
        }
    }
}

/// How one instance ended (the first failure in this order names a triage recording).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Success,
    /// No confident reading grounds (the run stops with the readings: exit 2 in the CLI).
    GroundingFailed,
    /// A confident parse that means other objects or another relation than the instance.
    WrongParse,
    /// The segmentation covered no part of the movable object or a reference.
    NotSegmented,
    SamplerFailed,
    WrongRegion,
    Collision,
    Unstable,
    OthersDisplaced,
    /// Realistic and right at the sampled pose, but the relation no longer holds once settled.
    RelationLostInSettle,
}

impl Outcome {
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::GroundingFailed => "grounding-failed",
            Outcome::WrongParse => "wrong-parse",
            Outcome::NotSegmented => "not-segmented",
            Outcome::SamplerFailed => "sampler-failed",
            Outcome::WrongRegion => "wrong-region",
            Outcome::Collision => "collision",
            Outcome::Unstable => "unstable",
            Outcome::OthersDisplaced => "others-displaced",
            Outcome::RelationLostInSettle => "relation-lost-in-settle",
        }
    }

    /// A success is what the judge calls one (the relation holds once settled, realistic);
    /// a failure is named by the first check it fails, the sampled pose's relation first.
    fn of(report: &RunReport) -> Outcome {
        let r = &report.realism;
        if report.settled_verdict.holds && r.realistic {
            // Also where the sample was outside the region and the settle brought it in.
            Outcome::Success
        } else if !report.verdict.holds && !report.settled_verdict.holds {
            Outcome::WrongRegion
        } else if !r.collision_free {
            Outcome::Collision
        } else if !r.stable {
            Outcome::Unstable
        } else if !r.others_undisturbed {
            Outcome::OthersDisplaced
        } else {
            // Realistic and not settled in the region, the sample inside it (else wrong region).
            Outcome::RelationLostInSettle
        }
    }
}

/// One evaluated instance.
#[derive(Debug, Clone, Serialize)]
pub struct InstanceResult {
    pub index: u64,
    pub relation: &'static str,
    pub instruction: String,
    pub outcome: Outcome,
    /// The relation holds once settled (the paper's pose accuracy).
    pub pose_accurate: bool,
    /// The relation held at the sampled pose (diagnostic).
    pub sampled_pose_accurate: bool,
    pub realistic: bool,
    pub success: bool,
    pub detail: String,
    /// The parse's confidence (`null` when the command did not ground).
    pub parse_confidence: Option<f32>,
    /// The relation the parser read (`null` when the command did not ground).
    pub parsed_relation: Option<&'static str>,
    /// The movable and every reference are of categories absent from the training split.
    pub novel: bool,
    /// How far the goal motion tips the movable object off the vertical axis it rests on now
    /// (radians; `null` without a goal): every training goal keeps it (a turn about z only),
    /// so a large tilt is the model's error, not the instruction's (diagnostic).
    pub goal_tilt_rad: Option<f32>,
    /// Candidates the sampler weighed before it chose (`null` without a goal): the samples
    /// drawn (more than one batch means every candidate of the first was blocked) and any
    /// blocked ones moved sideways that passed (diagnostic).
    pub candidates_tried: Option<usize>,
    /// How far the chosen goal was moved on the table from a drawn sample (metres; `null`: it
    /// was a sample as drawn, or there was no goal): a blocked sample moved sideways, or with
    /// `moved_for_room` a pass moved to leave the seen neighbours room.
    pub nudge_m: Option<f32>,
    /// Written only when true.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub moved_for_room: bool,
}

/// A rate with its 95% Wilson score interval.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Rate {
    pub hits: u64,
    pub n: u64,
    pub rate: f64,
    pub ci95_low: f64,
    pub ci95_high: f64,
}

impl Rate {
    pub fn new(hits: u64, n: u64) -> Rate {
        if n == 0 {
            return Rate {
                hits,
                n,
                rate: 0.0,
                ci95_low: 0.0,
                ci95_high: 0.0,
            };
        }
        let (p, nf, z) = (hits as f64 / n as f64, n as f64, 1.959964);
        let denom = 1.0 + z * z / nf;
        let centre = (p + z * z / (2.0 * nf)) / denom;
        let half = z * ((p * (1.0 - p) / nf) + z * z / (4.0 * nf * nf)).sqrt() / denom;
        Rate {
            hits,
            n,
            rate: p,
            ci95_low: (centre - half).max(0.0),
            ci95_high: (centre + half).min(1.0),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub name: String,
    /// After the settle (the paper's definition).
    pub pose_accuracy: Rate,
    /// At the sampled pose (diagnostic).
    pub sampled_pose_accuracy: Rate,
    pub physical_realism: Rate,
    pub overall: Rate,
}

impl Row {
    fn of(name: &str, results: &[&InstanceResult]) -> Row {
        let n = results.len() as u64;
        let count =
            |f: &dyn Fn(&InstanceResult) -> bool| results.iter().filter(|r| f(r)).count() as u64;
        Row {
            name: name.to_string(),
            pose_accuracy: Rate::new(count(&|r| r.pose_accurate), n),
            sampled_pose_accuracy: Rate::new(count(&|r| r.sampled_pose_accurate), n),
            physical_realism: Rate::new(count(&|r| r.realistic), n),
            overall: Rate::new(count(&|r| r.success), n),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub split: &'static str,
    pub phrasing: &'static str,
    pub sampler: &'static str,
    pub samples: usize,
    /// Denoising steps (`null`: the model's T, DDPM; fewer: `solver`).
    pub steps: Option<usize>,
    /// The solver that ran: "ddim" or "dpm-solver" for fewer steps than T, "ddpm" at T (since
    /// 2026-12-25; older reports name the solver for fewer steps there too, though DDPM ran).
    pub solver: &'static str,
    /// How the returned sample was chosen among `samples` ("full" uses the relation).
    pub select: &'static str,
    /// Whether physics-verified selection preferred candidates clear of the depth image's
    /// hidden backs ([`crate::cloud::hidden`]).
    pub avoid_hidden: bool,
    /// Batches of `samples` more that verified selection could draw while every candidate was
    /// blocked ([`crate::sampler::diffusion::DiffusionOptions::redraws`]).
    pub redraws: usize,
    /// The room (metres) verified selection preferred to leave the seen neighbours (0: the
    /// first candidate that passed).
    pub prefer_room_m: f32,
    /// Where relations that rest the object on the table decoded its height with guidance on:
    /// "table" or "seen" (the model's own rule; always so with guidance off).
    pub planar_height: &'static str,
    /// Physics guidance's clearance from the other objects (metres).
    pub object_clearance_m: f32,
    /// How far verified selection moved blocked candidates sideways at most (metres; 0: not).
    pub nudge_m: f32,
    /// The room (metres) a chosen candidate was moved on the table to leave the seen
    /// neighbours, up to (0: never moved; reports before 2026-12-24 lack it and moved none).
    pub seek_room_m: f32,
    /// The physics guidance scale asked for (`null`: the model's default).
    pub guidance: Option<f32>,
    /// What the model reads: "parsed" (the parse in canonical wording) or "raw" (the command).
    pub text: &'static str,
    pub seed: u64,
    pub model: Option<String>,
    /// "truth" (the simulator's, SPORT*) or "segmented".
    pub masks: &'static str,
    /// What the sampler's physics saw: "observed" (the robot's view) or "truth" (oracle).
    pub geometry: &'static str,
    /// "parser", or "oracle" (the instance's truth: a diagnostic).
    pub parse: &'static str,
    /// Object frames the sampler knew: "scene" (the simulator's initial poses) or "observed"
    /// (the middle of each cloud's footprint, no rotation).
    pub frames: &'static str,
    /// "all" or "novel" (only objects of categories training never saw).
    pub categories: &'static str,
    /// The command that made this report.
    pub command: String,
    /// The date it was measured (UTC, YYYY-MM-DD).
    pub date: String,
    pub overall: Row,
    /// The instances whose movable and reference categories never occur in training.
    pub novel_subset: Row,
    /// The test split's categories absent from training (what `novel` means).
    pub novel_categories: Vec<String>,
    pub per_relation: Vec<Row>,
    /// Counts per outcome (grounding failures, wrong region, collision, ...).
    pub outcomes: Vec<(Outcome, u64)>,
    pub seconds: f64,
    pub results: Vec<InstanceResult>,
    pub triage: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("instance {index}: {source}")]
    Instance {
        index: u64,
        source: datagen::GenError,
    },
    #[error("object library: {0}")]
    Library(crate::assets::registry::RegistryError),
    #[error("triage recording {path}: {detail}")]
    Triage { path: String, detail: String },
    #[error("interrupted after {done} of {total} instances: no report or triage recording was written (they are written whole, at the end)")]
    Interrupted { done: usize, total: u64 },
}

fn gen_config(cfg: &EvalConfig) -> GenConfig {
    GenConfig {
        split: cfg.split,
        phrasing: cfg.phrasing,
        seed: cfg.seed,
        novel_only: cfg.novel_only,
        ..Default::default()
    }
}

fn run_options(cfg: &EvalConfig) -> RunOptions {
    RunOptions {
        geometry: cfg.geometry,
        frames: cfg.frames,
        ..RunOptions::default()
    }
}

/// The instance's scene as our own segmentation sees it (see [`Masks::Segmented`]): the
/// images' depth with sensor noise, and the mask of the segments, each relabelled with the
/// simulated object it overlaps most. Returns the ids some segment covers.
pub fn segmented_view(scene: &Scene, seed: u64) -> Result<(Scene, Vec<u16>), CloudError> {
    use rand::SeedableRng;
    let images = scene.images.as_ref().ok_or(CloudError::NoImages)?;
    let truth_mask = images.instance_mask.as_ref().ok_or(CloudError::NoMask)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5E67_3E47);
    let mut depth_m = images.depth_m.clone();
    crate::sim::add_depth_noise(&mut depth_m, &mut rng);
    let k = scene.camera.intrinsics;
    let mut mask = vec![0u16; depth_m.len()];
    let mut covered = Vec::new();
    // A frame our segmentation finds nothing in leaves every object uncovered.
    if let Ok((seen, _)) = crate::capture::scene_from_frame(
        &scene.name,
        k,
        images.color_rgb.clone(),
        depth_m.clone(),
        seed,
    ) {
        let seg = seen
            .images
            .as_ref()
            .and_then(|i| i.instance_mask.clone())
            .unwrap_or_default();
        for o in seen.objects.iter().filter(|o| !o.fixed) {
            let mut overlap: std::collections::BTreeMap<u16, usize> = Default::default();
            for (px, _) in seg.iter().enumerate().filter(|(_, c)| **c == o.id) {
                if let Some(&t) = truth_mask.get(px).filter(|t| **t != 0) {
                    *overlap.entry(t).or_default() += 1;
                }
            }
            let Some((&name, _)) = overlap
                .iter()
                .max_by_key(|(id, n)| (**n, std::cmp::Reverse(**id)))
            else {
                continue;
            };
            for (px, c) in seg.iter().enumerate() {
                if *c == o.id {
                    mask[px] = name;
                }
            }
            if !covered.contains(&name) {
                covered.push(name);
            }
        }
    }
    let mut out = scene.clone();
    out.images = Some(crate::scene::Images {
        depth_m,
        instance_mask: Some(mask),
        ..images.clone()
    });
    Ok((out, covered))
}

/// The sampler of one worker thread.
fn make_sampler(cfg: &EvalConfig, seed: u64) -> Result<Box<dyn GoalSampler>, ModelError> {
    let spec = cfg.sampler.clone().diffusion(DiffusionOptions {
        verify_threads: 1,
        ..cfg.sampler.diffusion
    });
    spec.build(seed)
}

/// Runs one instance's scene and command with `observer` (with `cfg`'s masks, geometry and
/// parse).
fn run_instance(
    cfg: &EvalConfig,
    scene: &Scene,
    command: &str,
    expected: (u16, &[u16], Option<Relation>),
    sampler: &mut dyn GoalSampler,
    observer: &mut dyn RunObserver,
) -> (Outcome, Option<RunReport>, String) {
    let seg;
    let scene = match cfg.masks {
        Masks::Truth => scene,
        Masks::Segmented => match segmented_view(scene, scene.seed.unwrap_or(0)) {
            Ok((s, covered)) => {
                let missing: Vec<u16> = std::iter::once(expected.0)
                    .chain(expected.1.iter().copied())
                    .filter(|id| !covered.contains(id))
                    .collect();
                if !missing.is_empty() {
                    observer.on_scene(&s);
                    return (
                        Outcome::NotSegmented,
                        None,
                        format!("no segment covers object(s) {missing:?}"),
                    );
                }
                seg = s;
                &seg
            }
            Err(e) => return (Outcome::NotSegmented, None, e.to_string()),
        },
    };
    let known = cfg.oracle_parse.then(|| {
        GroundedCommand::known(
            expected.0,
            expected.1,
            expected.2.unwrap_or(Relation::LeftOf),
        )
    });
    match pipeline::run_grounded(
        scene,
        command,
        known.as_ref(),
        &run_options(cfg),
        sampler,
        observer,
    ) {
        Ok(report) => {
            let mut refs = report.grounded.reference_ids.clone();
            let mut want = expected.1.to_vec();
            refs.sort_unstable();
            want.sort_unstable();
            let relation = report.grounded.parsed.relation;
            if report.grounded.movable_id != expected.0
                || refs != want
                || expected.2.is_some_and(|r| r != relation)
            {
                let d = format!(
                    "parsed as movable {} / references {:?} / {}, the instance means {} / {:?} / {}",
                    report.grounded.movable_id,
                    report.grounded.reference_ids,
                    relation.as_str(),
                    expected.0,
                    expected.1,
                    expected.2.map_or("?", |r| r.as_str())
                );
                return (Outcome::WrongParse, Some(report), d);
            }
            let outcome = Outcome::of(&report);
            let d = report.realism.failures().join("; ");
            (outcome, Some(report), d)
        }
        Err(RunError::Language(e)) => (Outcome::GroundingFailed, None, e.to_string()),
        Err(e) => (Outcome::SamplerFailed, None, e.to_string()),
    }
}

/// Evaluates `cfg.instances` test instances on `cfg.threads` threads; `progress` advances by
/// one after each instance (the caller knows the total: [`compare`] runs two evaluations).
pub fn evaluate(cfg: &EvalConfig, progress: &dyn Progress) -> Result<EvalReport, EvalError> {
    let started = std::time::Instant::now();
    // Fail fast (and once) on a missing or bad model, before any thread starts.
    let trained_steps = if cfg.sampler.kind == SamplerKind::Diffusion {
        Some(
            crate::model::sport::SportModel::load(&cfg.sampler.model_dir)?
                .meta
                .schedule
                .steps(),
        )
    } else {
        None
    };
    let training_categories = crate::assets::training_categories().map_err(EvalError::Library)?;
    let all = evaluate_instances(cfg, training_categories, progress)?;
    let triage = match &cfg.triage {
        Some(dir) => write_triage_folder(cfg, dir, &all)?,
        None => Vec::new(),
    };
    let results: Vec<InstanceResult> = all.into_iter().map(|(r, _)| r).collect();
    let mut report = report_of(cfg, results, training_categories)?;
    if let (Some(steps), Some(trained)) = (report.steps, trained_steps) {
        report.solver = cfg.sampler.diffusion.solver.name_at(steps, trained);
    }
    report.triage = triage;
    report.seconds = started.elapsed().as_secs_f64();
    Ok(report)
}

/// An instance's scene and run report, kept for the triage.
type Kept = Option<(Scene, Option<RunReport>)>;

/// Every instance of `cfg`, in parallel over `cfg.threads`, in index order.
fn evaluate_instances(
    cfg: &EvalConfig,
    training_categories: &std::collections::BTreeSet<String>,
    progress: &dyn Progress,
) -> Result<Vec<(InstanceResult, Kept)>, EvalError> {
    let gen = gen_config(cfg);
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let threads = cfg.threads.max(1);
    let results: Vec<Result<Vec<(InstanceResult, Kept)>, EvalError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| -> Result<Vec<(InstanceResult, Kept)>, EvalError> {
                    let mut out = Vec::new();
                    let mut sampler = make_sampler(cfg, cfg.seed)?;
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed) as u64;
                        if i >= cfg.instances || crate::util::interrupt::interrupted() {
                            break;
                        }
                        out.push(evaluate_instance(
                            cfg,
                            &gen,
                            i,
                            sampler.as_mut(),
                            training_categories,
                        )?);
                        done.fetch_add(1, Ordering::Relaxed);
                        progress.advance(1);
                    }
                    Ok(out)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Ok(Vec::new())))
            .collect()
    });
    if crate::util::interrupt::interrupted() {
        return Err(EvalError::Interrupted {
            done: done.load(Ordering::Relaxed),
            total: cfg.instances,
        });
    }
    let mut all = Vec::new();
    for r in results {
        all.extend(r?);
    }
    all.sort_by_key(|(r, _)| r.index);
    Ok(all)
}

/// Instance `i`: generated, run with no observer, and scored (on the settled poses).
fn evaluate_instance(
    cfg: &EvalConfig,
    gen: &datagen::GenConfig,
    i: u64,
    sampler: &mut dyn GoalSampler,
    training_categories: &std::collections::BTreeSet<String>,
) -> Result<(InstanceResult, Kept), EvalError> {
    let (inst, _) = datagen::generate_instance(gen, i);
    let inst = inst.map_err(|source| EvalError::Instance { index: i, source })?;
    sampler.set_seed(instance_seed(cfg.seed, i));
    let command = inst.meta.instruction.clone();
    let novel = is_novel(&inst.scene, &inst.meta, training_categories);
    let (outcome, report, detail) = run_instance(
        cfg,
        &inst.scene,
        &command,
        (
            inst.meta.movable_id,
            &inst.meta.reference_ids,
            Some(inst.meta.relation),
        ),
        sampler,
        &mut (),
    );
    let grounded_ok = !matches!(outcome, Outcome::GroundingFailed | Outcome::WrongParse);
    let pose_accurate = grounded_ok && report.as_ref().is_some_and(|r| r.pose_accurate());
    let sampled_pose_accurate =
        grounded_ok && report.as_ref().is_some_and(|r| r.sampled_pose_accurate());
    let realistic = grounded_ok && report.as_ref().is_some_and(|r| r.realism.realistic);
    let keep_scene = cfg.triage.is_some() && (cfg.triage_all || outcome != Outcome::Success);
    let result = InstanceResult {
        index: i,
        relation: inst.meta.relation.as_str(),
        instruction: command,
        outcome,
        pose_accurate,
        sampled_pose_accurate,
        realistic,
        success: pose_accurate && realistic,
        detail,
        parse_confidence: report.as_ref().map(|r| r.grounded.confidence),
        parsed_relation: report.as_ref().map(|r| r.grounded.parsed.relation.as_str()),
        novel,
        candidates_tried: report.as_ref().map(|r| r.candidates_tried),
        nudge_m: report.as_ref().and_then(|r| r.nudge_m),
        moved_for_room: report.as_ref().is_some_and(|r| r.moved_for_room),
        goal_tilt_rad: report.as_ref().and_then(|r| {
            let start = inst.scene.object(r.grounded.movable_id)?.world_from_object;
            Some(crate::geometry::tilt_rad(
                &(r.goal_pose * start.inverse()).rotation,
            ))
        }),
    };
    // The run's report too: a success's triage case needs no second run.
    Ok((result, keep_scene.then(|| (scene_with_truth(inst), report))))
}

/// The triage folder: a recording per failure (run again with the recording as observer),
/// `triage.rrd` with every case, and the report page. Returns the recordings written.
fn write_triage_folder(
    cfg: &EvalConfig,
    dir: &Path,
    all: &[(InstanceResult, Kept)],
) -> Result<Vec<String>, EvalError> {
    std::fs::create_dir_all(dir).map_err(|e| triage_error(dir, &e))?;
    let mut sampler = make_sampler(cfg, cfg.seed)?;
    let mut written = Vec::new();
    let mut cases = Vec::new();
    for (r, kept) in all {
        let Some((scene, first_report)) = kept else {
            continue;
        };
        let (report, recording) = if r.outcome == Outcome::Success {
            // Successes (with --triage-all) are cases, not recordings of their own.
            (first_report.clone(), None)
        } else {
            sampler.set_seed(instance_seed(cfg.seed, r.index));
            let name = format!("{:05}-{}.rrd", r.index, r.outcome.as_str());
            let path = dir.join(&name);
            let report = write_triage(cfg, scene, r, sampler.as_mut(), &path)?;
            written.push(path.display().to_string());
            (report, Some(name))
        };
        cases.push(triage_case(scene, r, report.as_ref(), recording));
    }
    let results: Vec<(u64, &str, bool)> = all
        .iter()
        .map(|(r, _)| (r.index, r.relation, r.success))
        .collect();
    let successes = results.iter().filter(|r| r.2).count();
    let header = format!(
        "{} on {} instances (split {}, seed {}): {} successes ({:.1}%), {} cases shown{}",
        cfg.sampler.kind.as_str(),
        results.len(),
        cfg.split.as_str(),
        cfg.seed,
        successes,
        100.0 * successes as f64 / results.len().max(1) as f64,
        cases.len(),
        if cfg.triage_all {
            " (every instance)"
        } else {
            " (the failures)"
        }
    );
    let rrd = dir.join("triage.rrd");
    crate::viz::write_triage(&rrd, &header, &cases, &results)
        .map_err(|e| triage_error(&rrd, &e))?;
    crate::viz::report::write_report(dir, &cases, &header).map_err(|e| triage_error(dir, &e))?;
    Ok(written)
}

/// The report of `results` under `cfg`: Table 1's rows, per relation, the novel subset and the
/// outcome counts (no triage, zero seconds: the caller fills them in).
fn report_of(
    cfg: &EvalConfig,
    results: Vec<InstanceResult>,
    training_categories: &std::collections::BTreeSet<String>,
) -> Result<EvalReport, EvalError> {
    let refs: Vec<&InstanceResult> = results.iter().collect();
    let novel: Vec<&InstanceResult> = results.iter().filter(|r| r.novel).collect();
    let novel_categories = novel_category_names(cfg.split, training_categories)?;
    let per_relation = Relation::ALL
        .iter()
        .map(|rel| {
            let rs: Vec<&InstanceResult> = results
                .iter()
                .filter(|r| r.relation == rel.as_str())
                .collect();
            Row::of(rel.as_str(), &rs)
        })
        .collect();
    let kinds = [
        Outcome::Success,
        Outcome::GroundingFailed,
        Outcome::WrongParse,
        Outcome::NotSegmented,
        Outcome::SamplerFailed,
        Outcome::WrongRegion,
        Outcome::Collision,
        Outcome::Unstable,
        Outcome::OthersDisplaced,
        Outcome::RelationLostInSettle,
    ];
    let outcomes = kinds
        .iter()
        .map(|k| {
            (
                *k,
                results.iter().filter(|r| r.outcome == *k).count() as u64,
            )
        })
        .collect();
    Ok(EvalReport {
        split: cfg.split.as_str(),
        phrasing: match cfg.phrasing {
            Phrasing::Train => "train",
            Phrasing::HeldOut => "held-out",
        },
        sampler: cfg.sampler.kind.as_str(),
        samples: cfg.sampler.diffusion.samples,
        steps: cfg.sampler.diffusion.requested_steps(),
        solver: cfg.sampler.diffusion.solver.as_str(),
        select: cfg.sampler.diffusion.select.as_str(),
        avoid_hidden: cfg.sampler.diffusion.avoid_hidden,
        redraws: cfg.sampler.diffusion.redraws,
        prefer_room_m: cfg.sampler.diffusion.prefer_room_m,
        planar_height: if cfg.sampler.diffusion.planar_on_table {
            "table"
        } else {
            "seen"
        },
        object_clearance_m: cfg.sampler.diffusion.object_clearance_m,
        nudge_m: cfg.sampler.diffusion.nudge_m,
        seek_room_m: cfg.sampler.diffusion.seek_room_m,
        guidance: cfg.sampler.diffusion.guidance,
        text: cfg.sampler.diffusion.text.as_str(),
        seed: cfg.seed,
        model: (cfg.sampler.kind == SamplerKind::Diffusion)
            .then(|| cfg.sampler.model_dir.display().to_string()),
        masks: cfg.masks.as_str(),
        geometry: cfg.geometry.as_str(),
        parse: if cfg.oracle_parse { "oracle" } else { "parser" },
        frames: cfg.frames.as_str(),
        categories: if cfg.novel_only { "novel" } else { "all" },
        command: cfg.command.clone(),
        date: crate::util::utc_date_today(),
        overall: Row::of("overall", &refs),
        novel_subset: Row::of("novel categories", &novel),
        novel_categories,
        per_relation,
        outcomes,
        seconds: 0.0,
        results,
        triage: Vec::new(),
    })
}

/// The categories of `split` that training never saw, sorted.
fn novel_category_names(
    split: Split,
    training: &std::collections::BTreeSet<String>,
) -> Result<Vec<String>, EvalError> {
    let lib = crate::assets::library(split).map_err(EvalError::Library)?;
    let names: std::collections::BTreeSet<String> = lib
        .iter()
        .map(|a| a.category.to_string())
        .filter(|c| !training.contains(c))
        .collect();
    Ok(names.into_iter().collect())
}

/// Whether the instance's movable and references are all of categories training never saw.
fn is_novel(
    scene: &Scene,
    meta: &datagen::InstanceMeta,
    training: &std::collections::BTreeSet<String>,
) -> bool {
    std::iter::once(meta.movable_id)
        .chain(meta.reference_ids.iter().copied())
        .all(|id| {
            scene
                .object(id)
                .is_some_and(|o| !training.contains(&o.category))
        })
}

/// The sampler's seed for instance `index` of an evaluation seeded `eval_seed`: the evaluation,
/// its triage recordings, `--compare-model` reruns and `bench --diffusion`'s blocked placement
/// must all draw the same noise.
pub fn instance_seed(eval_seed: u64, index: u64) -> u64 {
    eval_seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// The instance's scene with its truth as the stored instruction (text, objects, relation and
/// the generator's valid goal): recordings then draw the goal, the triage its region.
fn scene_with_truth(inst: datagen::Instance) -> Scene {
    let mut scene = inst.scene;
    scene.instructions = vec![crate::scene::Instruction {
        text: inst.meta.instruction.clone(),
        movable_id: inst.meta.movable_id,
        reference_ids: inst.meta.reference_ids.clone(),
        relation: inst.meta.relation,
        goal: Some(crate::geometry::pose_to_xyzw(&inst.goal)),
    }];
    scene
}

/// The instance's truth: (movable, references, relation) of its stored instruction.
fn expected_of(scene: &Scene) -> (u16, Vec<u16>, Option<Relation>) {
    scene
        .instructions
        .first()
        .map(|i| (i.movable_id, i.reference_ids.clone(), Some(i.relation)))
        .unwrap_or_default()
}

/// What the triage report and recording show of one instance.
fn triage_case(
    scene: &Scene,
    r: &InstanceResult,
    report: Option<&RunReport>,
    recording: Option<String>,
) -> crate::viz::report::Case {
    let ins = scene.instructions.first();
    let movable_id = ins.map(|i| i.movable_id).unwrap_or(0);
    let truth_goal = ins
        .and_then(|i| i.goal.as_ref())
        .and_then(|g| crate::geometry::pose_from_xyzw(g).ok());
    // The region of the instance's own relation and objects (what it should have been).
    let region = ins
        .and_then(|i| {
            let cmd = GroundedCommand::known(i.movable_id, &i.reference_ids, i.relation);
            let (movable, refs) = crate::sampler::movable_and_references(scene, &cmd).ok()?;
            let view = scene.camera.view_frame();
            crate::relation::region(
                i.relation,
                &view,
                &movable.mesh,
                crate::geometry::Quat::IDENTITY,
                &refs,
            )
            .ok()
        })
        .map(|reg| reg.outline())
        .unwrap_or_default();
    crate::viz::report::Case {
        index: r.index,
        relation: r.relation,
        instruction: r.instruction.clone(),
        kind: r.outcome.as_str(),
        success: r.success,
        detail: r.detail.clone(),
        scene: scene.clone(),
        movable_id,
        region,
        goal: report.map(|p| p.goal_pose),
        truth_goal,
        margin_m: report.map(|p| p.verdict.margin_m),
        penetration_m: report.map(|p| p.realism.initial_penetration_m),
        recording,
    }
}

fn write_triage(
    cfg: &EvalConfig,
    scene: &Scene,
    r: &InstanceResult,
    sampler: &mut dyn GoalSampler,
    path: &Path,
) -> Result<Option<RunReport>, EvalError> {
    let title = format!(
        "{} — {} ({})",
        scene.name,
        r.instruction,
        r.outcome.as_str()
    );
    let mut rec = file_recording(path, &title)?;
    let expected = expected_of(scene);
    let (_, report, _) = run_instance(
        cfg,
        scene,
        &r.instruction,
        (expected.0, &expected.1, expected.2),
        sampler,
        &mut rec,
    );
    rec.finish().map_err(|e| triage_error(path, &e))?;
    Ok(report)
}

fn triage_error(path: &Path, e: &dyn std::fmt::Display) -> EvalError {
    EvalError::Triage {
        path: path.display().to_string(),
        detail: e.to_string(),
    }
}

/// A recording of one instance saved to `path` (triage and comparison files).
fn file_recording(path: &Path, title: &str) -> Result<crate::viz::Recording, EvalError> {
    let sinks = crate::viz::Sinks {
        save: Some(path.to_path_buf()),
        connect: None,
    };
    crate::viz::Recording::start(title, &sinks).map_err(|e| triage_error(path, &e))
}

fn pct(r: &Rate) -> String {
    format!(
        "{:5.1}% [{:4.1}, {:4.1}]",
        r.rate * 100.0,
        r.ci95_low * 100.0,
        r.ci95_high * 100.0
    )
}

/// The report as the paper's Table 1 (rates with 95% intervals), then per relation.
pub fn format_table(report: &EvalReport) -> String {
    let steps = report.steps.map_or_else(
        || "DDPM".to_owned(),
        |n| format!("{n} steps ({})", report.solver),
    );
    let steps = match report.guidance {
        Some(g) => format!("{steps}, guidance {g}"),
        None => steps,
    };
    let steps = format!("{steps}, text {}", report.text);
    let mut s = format!(
        "sampler {} ({} sample(s) per instance, select {}, {steps}), split {} (phrasings: {}, categories: {}), masks {}, sampler geometry {}, parse {}, {} instances, seed {}\n\n",
        report.sampler,
        report.samples,
        report.select,
        report.split,
        report.phrasing,
        report.categories,
        report.masks,
        report.geometry,
        report.parse,
        report.overall.overall.n,
        report.seed
    );
    s.push_str(&format!(
        "| {:<22} | {:<24} | {:<24} | {:<24} | {:<24} |\n|{}|{}|{}|{}|{}|\n",
        "",
        "pose accuracy (settled)",
        "at the sampled pose",
        "physical realism",
        "overall success",
        "-".repeat(24),
        "-".repeat(26),
        "-".repeat(26),
        "-".repeat(26),
        "-".repeat(26)
    ));
    for row in std::iter::once(&report.overall)
        .chain(std::iter::once(&report.novel_subset))
        .chain(&report.per_relation)
    {
        s.push_str(&format!(
            "| {:<22} | {:<24} | {:<24} | {:<24} | {:<24} |\n",
            format!("{} ({})", row.name, row.overall.n),
            pct(&row.pose_accuracy),
            pct(&row.sampled_pose_accuracy),
            pct(&row.physical_realism),
            pct(&row.overall)
        ));
    }
    s.push_str("\noutcomes: ");
    s.push_str(
        &report
            .outcomes
            .iter()
            .map(|(k, n)| format!("{} {n}", k.as_str()))
            .collect::<Vec<_>>()
            .join(", "),
    );
    s.push_str(&format!("\n{:.1} s\n", report.seconds));
    s
}

/// One instance on which two models' verdicts differ.
#[derive(Debug, Clone, Serialize)]
pub struct Difference {
    pub index: u64,
    pub relation: &'static str,
    pub instruction: String,
    pub a: Outcome,
    pub b: Outcome,
    /// The comparison recording (both samples in one scene), when a folder was given.
    pub recording: Option<String>,
}

/// Two models on the same instances (same seeds): both reports and where they differ.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub a: EvalReport,
    pub b: EvalReport,
    pub differences: Vec<Difference>,
}

/// Evaluates `cfg` (model A) and the same configuration with `model_b`, lists the instances
/// whose success differs, and with `out_dir` writes for each `compare-NNNNN.rrd`: model A's run
/// as usual, model B's goal beside it (`/world/compare/goal`) and a Compare document.
pub fn compare(
    cfg: &EvalConfig,
    model_b: &Path,
    out_dir: Option<&Path>,
    progress: &dyn Progress,
) -> Result<Comparison, EvalError> {
    let cfg_a = EvalConfig {
        triage: None,
        ..cfg.clone()
    };
    let cfg_b = EvalConfig {
        sampler: cfg_a.sampler.clone().model_dir(model_b),
        ..cfg_a.clone()
    };
    let a = evaluate(&cfg_a, progress)?;
    let b = evaluate(&cfg_b, progress)?;
    let mut differences = Vec::new();
    let gen = gen_config(cfg);
    let (mut sampler_a, mut sampler_b) = (
        make_sampler(&cfg_a, cfg.seed)?,
        make_sampler(&cfg_b, cfg.seed)?,
    );
    if let Some(dir) = out_dir {
        std::fs::create_dir_all(dir).map_err(|e| triage_error(dir, &e))?;
    }
    for (ra, rb) in a.results.iter().zip(&b.results) {
        if ra.success == rb.success {
            continue;
        }
        let mut recording = None;
        if let Some(dir) = out_dir {
            let (inst, _) = datagen::generate_instance(&gen, ra.index);
            let inst = inst.map_err(|source| EvalError::Instance {
                index: ra.index,
                source,
            })?;
            let scene = scene_with_truth(inst);
            let seed = instance_seed(cfg.seed, ra.index);
            sampler_a.set_seed(seed);
            sampler_b.set_seed(seed);
            let name = format!("compare-{:05}.rrd", ra.index);
            let path = dir.join(&name);
            let title = format!(
                "{} — {} (A {}, B {})",
                scene.name,
                ra.instruction,
                ra.outcome.as_str(),
                rb.outcome.as_str()
            );
            let mut rec = file_recording(&path, &title)?;
            let expected = expected_of(&scene);
            let want = (expected.0, &expected.1[..], expected.2);
            let (_, rep_a, _) = run_instance(
                &cfg_a,
                &scene,
                &ra.instruction,
                want,
                sampler_a.as_mut(),
                &mut rec,
            );
            let (_, rep_b, _) = run_instance(
                &cfg_b,
                &scene,
                &ra.instruction,
                want,
                sampler_b.as_mut(),
                &mut (),
            );
            rec.log_comparison(
                &scene,
                (
                    &cfg.sampler.model_dir.display().to_string(),
                    ra.outcome.as_str(),
                    rep_a.as_ref(),
                ),
                (
                    &model_b.display().to_string(),
                    rb.outcome.as_str(),
                    rep_b.as_ref(),
                ),
            );
            rec.finish().map_err(|e| triage_error(&path, &e))?;
            recording = Some(name);
        }
        differences.push(Difference {
            index: ra.index,
            relation: ra.relation,
            instruction: ra.instruction.clone(),
            a: ra.outcome,
            b: rb.outcome,
            recording,
        });
    }
    Ok(Comparison { a, b, differences })
}
