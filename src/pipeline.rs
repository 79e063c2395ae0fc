//! One debugger run, the same code the recording and evaluation use: ground the command,
//! segment the clouds, build the observed scene from them, sample a goal pose on it, then judge:
//! place the object in physics on the true scene and check the relation once it has settled.
//! Every stage reports to a [`RunObserver`]; `()` observes nothing.
//!
//! What the sampler sees is what a robot would have ([`SamplingGeometry::Observed`]: the
//! segmented clouds, their hulls, the table, the parse); the true shapes are for the judge
//! ([`physics::check_placement`], [`relation::evaluate`]) and, explicitly, for the data
//! generator ([`SamplingGeometry::Truth`]).

use crate::cloud::{self, CloudError, ObjectCloud};
use crate::geometry::Pose3;
use crate::language::{self, GroundedCommand, LanguageError, Role};
use crate::physics::{
    self, BodySpec, PhysicsError, RealismReport, RealismThresholds, SettleObserver,
};
use crate::relation::{self, Body, Region, RelationError, Verdict};
use crate::sampler::random::RandomSampler;
use crate::sampler::{
    Candidate, DenoiseStep, GoalSampler, RegionSampler, SamplerError, SamplerObserver,
};
use crate::scene::Scene;

/// Which goal-pose sampler a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SamplerKind {
    /// The learned model (see [`crate::sampler::diffusion::DiffusionSampler`]); needs a loaded
    /// model, so it runs through [`run_with`].
    Diffusion,
    /// The region baseline (see [`crate::sampler::RegionSampler`]).
    Region,
    /// Uniformly random on the table (see [`crate::sampler::random::RandomSampler`]).
    Random,
}

impl SamplerKind {
    pub fn as_str(self) -> &'static str {
        match self {
            SamplerKind::Diffusion => "diffusion",
            SamplerKind::Region => "region",
            SamplerKind::Random => "random",
        }
    }
}

/// What makes a goal-pose sampler, all but its seed: the one sampler factory ([`Self::build`]),
/// used by the CLI, the pipeline, evaluation, data generation and the model check.
#[derive(Debug, Clone)]
pub struct SamplerSpec {
    pub kind: SamplerKind,
    /// The model folder or `tcp://` URL (the diffusion sampler only).
    pub model_dir: std::path::PathBuf,
    /// The diffusion sampler's options (the diffusion sampler only).
    pub diffusion: crate::sampler::diffusion::DiffusionOptions,
}

impl SamplerSpec {
    /// A sampler of `kind` with the committed model and default options.
    pub fn new(kind: SamplerKind) -> Self {
        SamplerSpec {
            kind,
            model_dir: crate::model::sport::default_model_dir(),
            diffusion: Default::default(),
        }
    }

    pub fn model_dir(mut self, dir: impl Into<std::path::PathBuf>) -> Self {
        self.model_dir = dir.into();
        self
    }

    pub fn diffusion(mut self, options: crate::sampler::diffusion::DiffusionOptions) -> Self {
        self.diffusion = options;
        self
    }

    /// The sampler, seeded. The diffusion sampler loads its model here and checks the options
    /// against it (a bad `--samples` or `--steps` is an error here, not mid-run).
    pub fn build(&self, seed: u64) -> Result<Box<dyn GoalSampler>, crate::model::ModelError> {
        Ok(match self.kind {
            SamplerKind::Diffusion => Box::new(
                crate::sampler::diffusion::DiffusionSampler::load(&self.model_dir)?
                    .seed(seed)
                    .options(self.diffusion)?,
            ),
            SamplerKind::Region => Box::new(RegionSampler::default().seed(seed)),
            SamplerKind::Random => Box::new(RandomSampler { seed }),
        })
    }
}

/// Which scene a sampler works on (its physics guidance, selection and region).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SamplingGeometry {
    /// The observed scene ([`crate::cloud::observed`]): hulls of the segmented clouds. What a
    /// robot has; the default everywhere a placement is predicted.
    #[default]
    Observed,
    /// The simulator's true shapes: for the data generator (which may use the truth to make
    /// valid goals) and for measuring what that oracle was worth (`eval --oracle-geometry`).
    Truth,
}

impl SamplingGeometry {
    pub fn as_str(self) -> &'static str {
        match self {
            SamplingGeometry::Observed => "observed",
            SamplingGeometry::Truth => "truth",
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    pub sampler: SamplerKind,
    pub seed: u64,
    pub points_per_object: usize,
    pub thresholds: RealismThresholds,
    pub geometry: SamplingGeometry,
    /// With [`SamplingGeometry::Observed`]: where the observed objects' frames come from.
    pub frames: crate::cloud::observed::ObjectFrames,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            sampler: SamplerKind::Region,
            seed: 0,
            points_per_object: cloud::DEFAULT_POINTS_PER_OBJECT,
            thresholds: RealismThresholds::default(),
            geometry: SamplingGeometry::Observed,
            frames: crate::cloud::observed::ObjectFrames::Observed,
        }
    }
}

impl RunOptions {
    pub fn seeded(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
}

/// Everything a run found.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub command: String,
    pub grounded: GroundedCommand,
    pub goal_pose: Pose3,
    pub candidates_tried: usize,
    /// How far the goal was moved on the table from a drawn sample (metres), if it was.
    pub nudge_m: Option<f32>,
    /// The move left the seen neighbours room; the sample passed as drawn (else it was blocked).
    pub moved_for_room: bool,
    /// The relation at the sampled pose, judged on the true shapes (a diagnostic: the paper
    /// scores the final poses).
    pub verdict: Verdict,
    /// The relation once physics has settled the placement, on the true shapes: "pose accuracy".
    pub settled_verdict: Verdict,
    pub realism: RealismReport,
    /// The segmented clouds the run used (scene order).
    pub clouds: Vec<ObjectCloud>,
}

impl RunReport {
    /// The paper's pose accuracy: the relation holds for the final (settled) poses.
    pub fn pose_accurate(&self) -> bool {
        self.settled_verdict.holds
    }
    /// The relation at the sampled pose, before physics (a diagnostic column).
    pub fn sampled_pose_accurate(&self) -> bool {
        self.verdict.holds
    }
    pub fn success(&self) -> bool {
        self.pose_accurate() && self.realism.realistic
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("instruction: {0}")]
    Language(#[from] LanguageError),
    #[error("segmentation: {0}")]
    Cloud(#[from] CloudError),
    #[error("sampling: {0}")]
    Sampler(#[from] SamplerError),
    #[error("relation: {0}")]
    Relation(#[from] RelationError),
    #[error("physics: {0}")]
    Physics(#[from] PhysicsError),
    #[error("the diffusion sampler needs a loaded model: use pipeline::run_with with a DiffusionSampler")]
    NeedsModel,
    #[error("model: {0}")]
    Model(#[from] crate::model::ModelError),
}

/// Sees every stage of a run.
pub trait RunObserver: SamplerObserver + SettleObserver {
    fn on_scene(&mut self, _scene: &Scene) {}
    fn on_grounded(&mut self, _scene: &Scene, _command: &str, _grounded: &GroundedCommand) {}
    fn on_clouds(&mut self, _clouds: &[ObjectCloud]) {}
    /// The scene the sampler works on (hulls of the clouds; see [`SamplingGeometry`]).
    fn on_observed_scene(&mut self, _observed: &Scene) {}
    fn on_report(&mut self, _scene: &Scene, _report: &RunReport) {}
    /// A stage failed; the observer may record why before the error is returned.
    fn on_error(&mut self, _error: &RunError) {}
}

impl RunObserver for () {}

/// Runs the whole pipeline on one scene and command with a baseline sampler (`opts.sampler`).
pub fn run(
    scene: &Scene,
    command: &str,
    opts: &RunOptions,
    observer: &mut dyn RunObserver,
) -> Result<RunReport, RunError> {
    if opts.sampler == SamplerKind::Diffusion {
        observer.on_scene(scene);
        observer.on_error(&RunError::NeedsModel);
        return Err(RunError::NeedsModel);
    }
    let mut sampler = SamplerSpec::new(opts.sampler).build(opts.seed)?;
    run_with(scene, command, opts, sampler.as_mut(), observer)
}

/// Runs the whole pipeline on one scene and command with the given sampler.
pub fn run_with(
    scene: &Scene,
    command: &str,
    opts: &RunOptions,
    sampler: &mut dyn GoalSampler,
    observer: &mut dyn RunObserver,
) -> Result<RunReport, RunError> {
    run_grounded(scene, command, None, opts, sampler, observer)
}

/// As [`run_with`]; with `known`, that grounding is used instead of parsing `command` (the data
/// generator, which knows what its sentence means, and `eval --oracle-parse`).
pub fn run_grounded(
    scene: &Scene,
    command: &str,
    known: Option<&GroundedCommand>,
    opts: &RunOptions,
    sampler: &mut dyn GoalSampler,
    observer: &mut dyn RunObserver,
) -> Result<RunReport, RunError> {
    observer.on_scene(scene);
    let result = run_stages(scene, command, known, opts, sampler, observer);
    if let Err(e) = &result {
        observer.on_error(e);
    }
    result
}

/// Every object's cloud from the scene's masks and depth, `points_per_object` points each, with
/// its role in `grounded`: what a run feeds its sampler. An irrelevant object no mask covers
/// (hidden, or missed by a segmenter) is simply unknown to the sampler; the command's own
/// objects must be seen.
pub fn clouds_with_roles(
    scene: &Scene,
    grounded: &GroundedCommand,
    points_per_object: usize,
) -> Result<Vec<ObjectCloud>, CloudError> {
    let images = scene.images.as_ref().ok_or(CloudError::NoImages)?;
    let mut with_roles: Vec<ObjectCloud> = Vec::with_capacity(scene.objects.len());
    for o in &scene.objects {
        let role = Role::of(o.id, grounded);
        match cloud::back_project(&scene.camera, images, o.id) {
            Ok(pts) => with_roles.push(ObjectCloud {
                id: o.id,
                role,
                points: cloud::farthest_point_sample(&pts, points_per_object),
            }),
            Err(CloudError::NotVisible(_)) if role == Role::Irrelevant => {}
            Err(e) => return Err(e),
        }
    }
    Ok(with_roles)
}

fn run_stages(
    scene: &Scene,
    command: &str,
    known: Option<&GroundedCommand>,
    opts: &RunOptions,
    sampler: &mut dyn GoalSampler,
    observer: &mut dyn RunObserver,
) -> Result<RunReport, RunError> {
    let grounded = match known {
        Some(g) => g.clone(),
        None => language::ground(scene, command)?,
    };
    observer.on_grounded(scene, command, &grounded);

    let with_roles = clouds_with_roles(scene, &grounded, opts.points_per_object)?;
    observer.on_clouds(&with_roles);

    let observed;
    let sampling_scene = match opts.geometry {
        SamplingGeometry::Observed => {
            observed = crate::cloud::observed::observed_scene(scene, &with_roles, opts.frames);
            observer.on_observed_scene(&observed);
            &observed
        }
        SamplingGeometry::Truth => scene,
    };
    let placement = sampler.sample(
        sampling_scene,
        command,
        &grounded,
        &with_roles,
        &mut Forward(observer),
    )?;

    let movable = scene
        .object(grounded.movable_id)
        .ok_or(SamplerError::MissingObject(grounded.movable_id))?;
    // The goal is a pose of the frame the sampler knew the movable object by; the robot moves
    // the real object by the same rigid motion.
    let world_from_goal = match sampling_scene.object(movable.id) {
        Some(seen) if seen.world_from_object != movable.world_from_object => {
            placement.world_from_object
                * seen.world_from_object.inverse()
                * movable.world_from_object
        }
        _ => placement.world_from_object,
    };
    let others = BodySpec::all_except(&scene.objects, movable.id);
    let placed = BodySpec::at(movable, world_from_goal);
    let realism =
        physics::check_placement(&scene.table, &others, &placed, &opts.thresholds, observer)?;

    let settled_pose = realism
        .settle
        .final_pose(movable.id)
        .unwrap_or(world_from_goal);
    // References as they are after the settle (they may have been pushed).
    let settled_of = |id: u16| realism.settle.final_pose(id);
    let references: Vec<Body> = grounded
        .reference_ids
        .iter()
        .filter_map(|&id| {
            scene
                .object(id)
                .map(|o| o.body_at(settled_of(id).unwrap_or(o.world_from_object)))
        })
        .collect();
    let view = scene.camera.view_frame();
    // The judge: the true shapes, at the sampled pose and once settled.
    let initial_references: Vec<Body> = grounded
        .reference_ids
        .iter()
        .filter_map(|&id| scene.object(id).map(crate::scene::SceneObject::body))
        .collect();
    let verdict = relation::evaluate(
        grounded.parsed.relation,
        &view,
        &movable.body_at(world_from_goal),
        &initial_references,
    )?;
    let settled_verdict = relation::evaluate(
        grounded.parsed.relation,
        &view,
        &movable.body_at(settled_pose),
        &references,
    )?;

    let report = RunReport {
        command: command.to_string(),
        goal_pose: world_from_goal,
        candidates_tried: placement.candidates_tried,
        nudge_m: placement.nudge_m,
        moved_for_room: placement.moved_for_room,
        verdict,
        settled_verdict,
        realism,
        grounded,
        clouds: with_roles,
    };
    observer.on_report(scene, &report);
    Ok(report)
}

/// Lets a `&mut dyn RunObserver` serve where a `&mut dyn SamplerObserver` is wanted.
struct Forward<'a>(&'a mut dyn RunObserver);

impl SamplerObserver for Forward<'_> {
    fn on_region(&mut self, region: &Region) {
        self.0.on_region(region)
    }
    fn on_candidate(&mut self, candidate: &Candidate) {
        self.0.on_candidate(candidate)
    }
    fn on_denoise_step(&mut self, step: &DenoiseStep) {
        self.0.on_denoise_step(step)
    }
    fn wants_denoise_steps(&self) -> bool {
        self.0.wants_denoise_steps()
    }
    fn on_model_text(&mut self, text: &str) {
        self.0.on_model_text(text)
    }
    fn on_sampler_settings(&mut self, settings: &crate::sampler::SamplerSettings) {
        self.0.on_sampler_settings(settings)
    }
}

/// The short text summary the CLI prints.
pub fn summary(scene: &Scene, report: &RunReport) -> String {
    let name = |id: u16| {
        scene
            .object(id)
            .map(|o| o.display_name())
            .unwrap_or_else(|| format!("object {id}"))
    };
    let refs: Vec<String> = report
        .grounded
        .reference_ids
        .iter()
        .map(|&id| name(id))
        .collect();
    let t = report.goal_pose.translation;
    let yes = |b: bool| if b { "yes" } else { "NO" };
    let failures = match report.realism.failures() {
        f if f.is_empty() => String::new(),
        f => format!(": {}", f.join("; ")),
    };
    let s = format!(
        "command:   {}\nparsed:    move {} {} {}\ngoal pose: ({:.3}, {:.3}, {:.3}) m after {} candidate(s){}\nrelation:  {} (margin {:+.1} mm; after settling {:+.1} mm)\nphysics:   realistic {}{} (penetration {:.1} mm, settled in {:.2} s, drift {:.1} mm, turn {:.1}°, others moved {:.1} mm)\nverdict:   pose accuracy {}, physical realism {}, overall {}\n",
        report.command,
        name(report.grounded.movable_id),
        report.grounded.parsed.relation.phrase(),
        refs.join(" and "),
        t.x,
        t.y,
        t.z,
        report.candidates_tried,
        match report.nudge_m {
            Some(m) if report.moved_for_room => {
                format!(", a pass moved {:.0} mm to leave the neighbours room", m * 1e3)
            }
            Some(m) => format!(", a blocked sample moved {:.0} mm sideways", m * 1e3),
            None => String::new(),
        },
        if report.verdict.holds { "holds" } else { "does NOT hold" },
        report.verdict.margin_m * 1e3,
        report.settled_verdict.margin_m * 1e3,
        yes(report.realism.realistic),
        // Every failing check on the line itself, not only in the recording.
        failures,
        report.realism.initial_penetration_m * 1e3,
        report.realism.settle.duration_secs,
        report.realism.movable_drift_m * 1e3,
        report.realism.movable_turn_rad.to_degrees(),
        report.realism.max_other_displacement_m * 1e3,
        yes(report.pose_accurate()),
        yes(report.realism.realistic),
        yes(report.success()),
    );
    s
}
