//! The learned sampler (the paper's "imagination"): the SPORT graphs run DDPM (Algorithm 1) on
//! the movable object's 9-D pose, conditioned on the instruction, every object's partial cloud
//! and the other objects' fixed poses. It never sees the relation's region: the predicate is
//! only evaluated to report, at every step, whether the sample is inside it.

use super::{Candidate, DenoiseStep, GoalSampler, Placement, SamplerError, SamplerObserver};
use crate::cloud::ObjectCloud;
use crate::geometry::Pose3;
use crate::language::GroundedCommand;
use crate::model::ddpm::{self, DenoiseObserver, NoiseSource, PoseVec};
use crate::model::sport::{Encoded, SceneInputs, ScenePredictor, SportModel};
use crate::model::text::TextEncoder;
use crate::model::ModelError;
use crate::physics::{collision_shape, BodySpec, Obstacles, RealismThresholds};
use crate::relation::{self, Verdict};
use crate::scene::Scene;
use rand::SeedableRng;
use std::path::Path;

/// How the sample that is returned is chosen among the K drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The least penetrating one (a cheap geometric filter; no simulation, no relation).
    #[default]
    Penetration,
    /// The first, in the order drawn, that passes the rapier realism check (stable,
    /// collision-free, nothing displaced); the least penetrating when none does.
    Physics,
    /// The first that passes the realism check and whose parsed relation holds. This uses the
    /// relation's geometry, which the model is meant to learn: its numbers say "full".
    Full,
}

impl Selection {
    pub fn as_str(self) -> &'static str {
        match self {
            Selection::Penetration => "penetration",
            Selection::Physics => "physics",
            Selection::Full => "full",
        }
    }
}

/// The solver that runs fewer steps than the model was trained with (at the model's T every
/// solver is DDPM, the paper's Algorithm 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Solver {
    /// DDIM (η = 0) on evenly strided timesteps ([`ddpm::strided_timesteps`]).
    #[default]
    Ddim,
    /// DPM-Solver++(2M) on a log-SNR grid ending one step from the data
    /// ([`ddpm::log_snr_timesteps`]): second order at one network call per step.
    DpmSolver,
}

impl Solver {
    pub fn as_str(self) -> &'static str {
        match self {
            Solver::Ddim => "ddim",
            Solver::DpmSolver => "dpm-solver",
        }
    }

    /// What runs for `steps` of a model trained with `trained_steps`: DDPM at its T, else this.
    pub fn name_at(self, steps: usize, trained_steps: usize) -> &'static str {
        if steps == trained_steps {
            "ddpm"
        } else {
            self.as_str()
        }
    }
}

/// What text the model is conditioned on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TextInput {
    /// The parse rendered in the canonical training wording
    /// ([`crate::language::canonical_command`]): wording the parser understands conditions the
    /// model the same way, whatever the user wrote.
    #[default]
    Parsed,
    /// The command as written (the paper's setting): unseen wording reaches the frozen text
    /// encoder as it is.
    Raw,
}

impl TextInput {
    pub fn as_str(self) -> &'static str {
        match self {
            TextInput::Parsed => "parsed",
            TextInput::Raw => "raw",
        }
    }
}

/// The most samples one placement draws ([`DiffusionOptions::samples`]): they run as one batch
/// and all are kept (every step of each for the recording, each a candidate for the selection),
/// so memory grows with them; docs/reliability.md has the measured bound.
pub const MAX_SAMPLES: usize = 512;

/// The most batches a verified selection redraws ([`DiffusionOptions::redraws`]).
pub const MAX_REDRAWS: usize = 64;

/// The product's samples per placement ([`DiffusionOptions::product`]).
pub const PRODUCT_SAMPLES: usize = 8;
/// The product's denoising steps ([`DiffusionOptions::product`]).
pub const PRODUCT_STEPS: usize = 10;
/// The product's redrawn batches when every candidate is blocked ([`DiffusionOptions::redraws`]).
pub const PRODUCT_REDRAWS: usize = 2;

/// How the diffusion sampler samples: K, the solver's steps and the selection.
/// [`Default`] is the paper's sampler (one sample, DDPM over the model's T steps, no selection
/// to make); [`DiffusionOptions::product`] is what `sport-viz` runs when no flag says otherwise.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DiffusionOptions {
    /// Samples drawn in one batch (1: the paper's setting).
    pub samples: usize,
    /// Denoising steps: `None` runs `product_steps`, else the model's T; the model's T runs
    /// DDPM (Algorithm 1); fewer runs `solver` on the same model.
    pub steps: Option<usize>,
    /// The steps a denoising model runs when `steps` is `None` (a served sampler takes none):
    /// the product's [`PRODUCT_STEPS`]; `None`: the model's T (DDPM). At or above T: DDPM.
    pub product_steps: Option<usize>,
    /// The solver for fewer steps than T.
    pub solver: Solver,
    pub select: Selection,
    /// Physics guidance scale (see [`PhysicsGuide`]); `None`: the model's `sport.guidance`
    /// metadata, or 0 (off) when it has none.
    pub guidance: Option<f32>,
    /// Threads for the realism checks of the K candidates (evaluation passes 1: it already
    /// runs one instance per core).
    pub verify_threads: usize,
    /// The command as written or its parse in canonical wording.
    pub text: TextInput,
    /// Physics-verified selection (`physics`, `full`) prefers candidates that are not hidden
    /// inside an object's unseen back by the depth image ([`crate::cloud::hidden`]).
    pub avoid_hidden: bool,
    /// Batches of `samples` more that a verified selection (`physics`, `full`) draws, one at
    /// a time, while no candidate drawn so far passes every check: K = 8 with 2 redraws draws
    /// 8, 16 or 24 samples.
    pub redraws: usize,
    /// A verified selection takes, among the candidates that pass, the one that leaves the
    /// observed neighbours the most room (distance to their columns) up to this many metres,
    /// the first drawn among equals: what a neighbour's unseen back needs. 0: the first that
    /// passes.
    pub prefer_room_m: f32,
    /// With physics guidance on: for a parsed relation whose goal rests on the table
    /// ([`Relation::goal_on_table`]), a model's height above the seen support is decoded over
    /// the table alone: a sample whose footprint overlaps a neighbour is then seen colliding
    /// with it (and guided out of it), not stood on its edge, where it tips. Guidance off (the
    /// paper's setting) always decodes the model's own way.
    ///
    /// [`Relation::goal_on_table`]: crate::relation::Relation::goal_on_table
    pub planar_on_table: bool,
    /// How far physics guidance keeps a sample from the other objects' seen columns (metres;
    /// from the table, and from the object "on top of" puts it on, it keeps
    /// [`super::PLACEMENT_CLEARANCE_M`]): their unseen backs reach further.
    pub object_clearance_m: f32,
    /// When a verified selection is left with no candidate that passes every check, it moves
    /// the least penetrating candidates sideways on the table, ring by ring
    /// ([`NUDGE_STEP_M`] apart) up to this many metres, and takes the nearest ring with a
    /// move that passes, keeps the parsed relation on the observed scene where the candidate
    /// held it, and leaves the most room. 0: no nudges.
    pub nudge_m: f32,
    /// When the candidate a verified selection takes leaves the observed neighbours less room
    /// than this (metres, measured as [`DiffusionOptions::prefer_room_m`] measures it, up to
    /// it), it is moved on the table, ring by ring ([`NUDGE_STEP_M`] apart, up to
    /// [`SEEK_MAX_M`]), to the nearest place that leaves this much (else the roomiest) and
    /// still passes every check and keeps the parsed relation on the observed scene: the
    /// neighbours' and its own unseen backs need the room. 0: never moved.
    pub seek_room_m: f32,
}

/// The product's sideways moves of blocked candidates ([`DiffusionOptions::nudge_m`]).
pub const PRODUCT_NUDGE_M: f32 = 0.04;
/// The farthest a blocked candidate may be moved ([`DiffusionOptions::nudge_m`]): beyond it
/// the object is no longer where the model put it, and each ring costs 24 realism checks.
pub const MAX_NUDGE_M: f32 = 0.3;
/// The rings of [`DiffusionOptions::nudge_m`] are this far apart (metres).
pub const NUDGE_STEP_M: f32 = 0.01;
/// Candidates a nudge starts from (the least penetrating ones).
pub const NUDGE_SOURCES: usize = 3;
/// Directions on each nudge ring.
pub const NUDGE_DIRECTIONS: usize = 8;
/// The product's room sought for a chosen candidate ([`DiffusionOptions::seek_room_m`]).
pub const PRODUCT_SEEK_ROOM_M: f32 = 0.03;
/// The farthest [`DiffusionOptions::seek_room_m`] moves a chosen candidate: it passed the
/// checks where the model put it (dev seeds 2026-12-24: 40 mm moved no more instances than 30).
pub const SEEK_MAX_M: f32 = 0.03;

impl Default for DiffusionOptions {
    fn default() -> Self {
        DiffusionOptions {
            samples: 1,
            steps: None,
            product_steps: None,
            solver: Solver::default(),
            select: Selection::Penetration,
            guidance: None,
            verify_threads: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1),
            text: TextInput::default(),
            avoid_hidden: false,
            redraws: 0,
            prefer_room_m: 0.0,
            planar_on_table: false,
            object_clearance_m: super::PLACEMENT_CLEARANCE_M,
            nudge_m: 0.0,
            seek_room_m: 0.0,
        }
    }
}

/// The product's room preference ([`DiffusionOptions::prefer_room_m`]).
pub const PRODUCT_PREFER_ROOM_M: f32 = 0.04;
/// The product's guidance clearance from other objects ([`DiffusionOptions::object_clearance_m`]).
pub const PRODUCT_OBJECT_CLEARANCE_M: f32 = 0.015;

impl DiffusionOptions {
    /// The sampler `sport-viz run` and `eval` use when no flag says otherwise: K = 8 samples of
    /// 10-step DPM-Solver++ (with the model's guidance, 15 mm from the other objects), the one
    /// that passes the rapier realism check on the observed scene, is clear of the neighbours'
    /// hidden backs and leaves them the most room (up to 40 mm), with up to
    /// [`PRODUCT_REDRAWS`] batches more while none passes; relations that rest the object on
    /// the table decode its height there.
    /// The last three, and the redrawn batches' 1 mm, chosen on the dev seeds (2026-12-22,
    /// `reports/sampler/`): 86.9 -> 92.8% overall on seed 99 (unstable 46 -> 15, wrong region
    /// 45 -> 18, collisions 66 -> 54) and on seed 98.
    /// Chosen on the dev seed (2026-12-21): 84.7% overall against 81.3% for one 200-step DDPM
    /// sample with hull guidance, the former default; the redraws 84.6 -> 85.4% (dev seed 99)
    /// and 84.9 -> 85.7% (98); one batch 50.8 against 96.1 ms a placement in
    /// `bench --diffusion` (2026-12-21; the model card has the reported seed's figures).
    pub fn product() -> Self {
        DiffusionOptions {
            samples: PRODUCT_SAMPLES,
            product_steps: Some(PRODUCT_STEPS),
            solver: Solver::DpmSolver,
            select: Selection::Physics,
            avoid_hidden: true,
            redraws: PRODUCT_REDRAWS,
            prefer_room_m: PRODUCT_PREFER_ROOM_M,
            planar_on_table: true,
            object_clearance_m: PRODUCT_OBJECT_CLEARANCE_M,
            nudge_m: PRODUCT_NUDGE_M,
            seek_room_m: PRODUCT_SEEK_ROOM_M,
            ..DiffusionOptions::default()
        }
    }

    /// The steps asked for, `None` meaning the model's T (DDPM): what a report records.
    pub fn requested_steps(&self) -> Option<usize> {
        self.steps.or(self.product_steps)
    }
}

/// Where the last [`GoalSampler::sample`] call spent its time (wall clock, seconds): the parts
/// `bench --diffusion` reports for each row, measured inside the very placement it times.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SampleTimings {
    /// Text states (tokeniser and encoder; near zero when the command was cached).
    pub text_secs: f64,
    /// Whether the text states came from this run's cache.
    pub text_cached: bool,
    /// The scene encoder (once per placement).
    pub scene_encoder_secs: f64,
    /// Every denoising step (the denoiser calls and guidance).
    pub denoise_secs: f64,
    /// Choosing among the samples (relation verdicts, penetration, rapier checks).
    pub select_secs: f64,
}

/// The diffusion sampler: a loaded model, its text encoder and how to sample.
pub struct DiffusionSampler {
    pub model: SportModel,
    pub text: TextEncoder,
    pub seed: u64,
    pub options: DiffusionOptions,
    /// The parts of the last placement's time.
    pub last_timings: SampleTimings,
    /// A served sampler's scores of the last samples (empty for a diffusion model).
    pub last_scores: Vec<f32>,
}

impl DiffusionSampler {
    pub fn load(model_dir: &Path) -> Result<DiffusionSampler, ModelError> {
        Ok(DiffusionSampler {
            model: SportModel::load(model_dir)?,
            text: TextEncoder::for_model(model_dir)?,
            seed: 0,
            options: DiffusionOptions::default(),
            last_timings: SampleTimings::default(),
            last_scores: Vec::new(),
        })
    }
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    pub fn samples(mut self, samples: usize) -> Self {
        self.options.samples = samples.clamp(1, MAX_SAMPLES);
        self
    }
    /// Sets every option, checking them against the model: K >= 1 and 1 <= steps <= T.
    pub fn options(mut self, options: DiffusionOptions) -> Result<Self, ModelError> {
        let t = self.model.meta.schedule.steps();
        if self.model.is_served_sampler() && options.steps.is_some() {
            return Err(ModelError::Inputs(format!(
                "--steps: {} serves whole samples (kind \"sampler\"), it takes no denoising steps",
                self.model.dir.display()
            )));
        }
        if options.samples == 0 {
            return Err(ModelError::Inputs(
                "--samples 0: draw at least one sample".into(),
            ));
        }
        if options.samples > MAX_SAMPLES {
            return Err(ModelError::Inputs(format!(
                "--samples {}: at most {MAX_SAMPLES} per placement (memory grows about 2 MB per recorded sample of 200 steps: 512 take about 1.3 GB); for more draws, run again with other --seed values",
                options.samples
            )));
        }
        if options.redraws > MAX_REDRAWS {
            return Err(ModelError::Inputs(format!(
                "--redraws {}: at most {MAX_REDRAWS} batches more per placement",
                options.redraws
            )));
        }
        if !(0.0..=MAX_NUDGE_M).contains(&options.nudge_m) {
            return Err(ModelError::Inputs(format!(
                "--nudge-mm {:.0}: give 0 to {:.0} mm (each 10 mm ring is 24 more realism checks)",
                options.nudge_m * 1e3,
                MAX_NUDGE_M * 1e3
            )));
        }
        if !(0.0..=1.0).contains(&options.seek_room_m) {
            return Err(ModelError::Inputs(format!(
                "--seek-room-mm {:.0}: give 0 to 1000 mm (0: a chosen candidate is never moved for room)",
                options.seek_room_m * 1e3
            )));
        }
        if let Some(n) = options.steps {
            if n == 0 || n > t {
                return Err(ModelError::Inputs(format!(
                    "--steps {n}: this model was trained with {t} diffusion steps; use 1 to {t} ({t} = DDPM, fewer = DDIM or --solver dpm-solver)"
                )));
            }
        }
        // A solver named for the model's T is a mistake to point out; the product's preset
        // on a model of T <= PRODUCT_STEPS simply runs DDPM.
        let asked_for_t = match options.steps {
            Some(n) => n == t,
            None => options.product_steps.is_none(),
        };
        if options.solver != Solver::Ddim && asked_for_t {
            return Err(ModelError::Inputs(format!(
                "--solver {}: give --steps N below {t} (e.g. --steps 10); at the model's {t} steps the sampler is DDPM",
                options.solver.as_str()
            )));
        }
        if let Some(g) = options.guidance {
            if !(g.is_finite() && g >= 0.0) {
                return Err(ModelError::Inputs(format!(
                    "--guidance {g}: expected a scale >= 0 (0 = off, 1 = resolve each predicted contact fully)"
                )));
            }
        }
        self.options = DiffusionOptions {
            verify_threads: options.verify_threads.max(1),
            ..options
        };
        Ok(self)
    }
    /// The guidance scale in effect (the option, else the model's default, else 0).
    pub fn guidance(&self) -> f32 {
        self.options
            .guidance
            .or(self.model.meta.guidance)
            .unwrap_or(0.0)
    }
    /// Whether relations that rest the object on the table decode its height there
    /// ([`DiffusionOptions::planar_on_table`]: only with guidance on).
    fn planar_height_over_table(&self) -> bool {
        self.options.planar_on_table && self.guidance() > 0.0
    }

    /// The solver's steps, at most the model's T (T: DDPM).
    pub fn steps(&self) -> usize {
        let t = self.model.meta.schedule.steps();
        self.options.requested_steps().unwrap_or(t).min(t)
    }

    /// The model inputs of a scene and command (text encoded, clouds in object frames).
    pub fn inputs(
        &mut self,
        scene: &Scene,
        command: &str,
        clouds: &[ObjectCloud],
    ) -> Result<SceneInputs, ModelError> {
        let (t0, hits) = (std::time::Instant::now(), self.text.cache_hits());
        let text = self.text.encode(command)?;
        self.last_timings.text_secs = t0.elapsed().as_secs_f64();
        self.last_timings.text_cached = self.text.cache_hits() > hits;
        let poses: Vec<(u16, Pose3)> = scene
            .objects
            .iter()
            .map(|o| (o.id, o.world_from_object))
            .collect();
        self.model.scene_inputs(
            text,
            clouds,
            &poses,
            &scene.camera.world_from_camera,
            &scene.table,
        )
    }

    /// Runs Algorithm 1 for `samples` samples with the given noise, reporting every step. The
    /// batch holds `noised_slots.len()` poses per sample (movable first); see [`Self::movable_poses`].
    /// With a `guide`, its physics guidance nudges the predicted x0 in the late steps.
    pub fn run_steps(
        &mut self,
        inputs: &SceneInputs,
        noise: &mut dyn NoiseSource,
        observer: &mut dyn DenoiseObserver,
        guide: Option<&PhysicsGuide>,
    ) -> Result<Vec<PoseVec>, ModelError> {
        let encoded = self.encode(inputs)?;
        self.denoise(inputs, &encoded, noise, observer, guide, self.seed)
    }

    /// The scene encoder's output (once per placement, whatever the batches), timed.
    fn encode(&mut self, inputs: &SceneInputs) -> Result<Encoded, ModelError> {
        let t0 = std::time::Instant::now();
        let encoded = self.model.encode(inputs)?;
        self.last_timings.scene_encoder_secs = t0.elapsed().as_secs_f64();
        Ok(encoded)
    }

    /// Batch `batch` of a placement's samples: the noise continues `rng`; a served sampler
    /// gets a seed of its own for each batch (batch 0: the sampler's seed).
    fn draw(
        &mut self,
        inputs: &SceneInputs,
        encoded: &Encoded,
        rng: &mut rand_chacha::ChaCha8Rng,
        observer: &mut dyn DenoiseObserver,
        guide: &PhysicsGuide,
        batch: usize,
    ) -> Result<Vec<PoseVec>, ModelError> {
        let served_seed = self.seed ^ (batch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.denoise(
            inputs,
            encoded,
            &mut ddpm::RngNoise(rng),
            observer,
            Some(guide),
            served_seed,
        )
    }

    fn denoise(
        &mut self,
        inputs: &SceneInputs,
        encoded: &Encoded,
        noise: &mut dyn NoiseSource,
        observer: &mut dyn DenoiseObserver,
        guide: Option<&PhysicsGuide>,
        served_seed: u64,
    ) -> Result<Vec<PoseVec>, ModelError> {
        self.last_scores.clear();
        if self.model.is_served_sampler() {
            // Whole samples from the server: no steps to report or guide.
            let t0 = std::time::Instant::now();
            let (poses, scores) =
                self.model
                    .sample_served(inputs, encoded, self.options.samples, served_seed)?;
            self.last_scores = scores;
            self.last_timings.denoise_secs = t0.elapsed().as_secs_f64();
            return Ok(poses);
        }
        let t0 = std::time::Instant::now();
        let steps = self.steps();
        let schedule = self.model.meta.schedule.clone();
        let meta = self.model.meta.clone();
        let mut predictor = GuidedPredictor {
            inner: ScenePredictor {
                model: &mut self.model,
                inputs,
                encoded,
            },
            schedule: &schedule,
            meta: &meta,
            inputs,
            guide,
        };
        // Each sample holds one pose per noised object (the movable first).
        let batch = self.options.samples * inputs.noised_slots.len();
        let result = if steps == schedule.steps() {
            ddpm::sample_with_noise(&schedule, &mut predictor, batch, noise, observer)
        } else {
            match self.options.solver {
                Solver::Ddim => {
                    let ts = ddpm::strided_timesteps(schedule.steps(), steps);
                    ddpm::sample_ddim(&schedule, &mut predictor, batch, &ts, 0.0, noise, observer)
                }
                Solver::DpmSolver => {
                    let ts = ddpm::log_snr_timesteps(&schedule, steps);
                    ddpm::sample_dpm_solver(&schedule, &mut predictor, batch, &ts, noise, observer)
                }
            }
        };
        self.last_timings.denoise_secs = t0.elapsed().as_secs_f64();
        result.map_err(|e| match e {
            ddpm::SampleError::Predictor { source, .. } => source,
            other => ModelError::Inference(other.to_string()),
        })
    }
}

/// Physics guidance: in the late steps (t <= T/2, where the predicted clean pose x0 is
/// meaningful) each sample's x0 is moved out of the scene's obstacles (the table and the other
/// objects' collision shapes: parry contacts, each pushing along its normal by its depth below
/// [`super::PLACEMENT_CLEARANCE_M`]) or, where it penetrates nothing but would fall, down onto
/// what is below it ([`Obstacles::guidance_push_m`]), times `scale`, by adjusting the predicted noise so that
/// the sampler's update heads for the nudged x0 (`ε' = ε - sqrt(ᾱ_t / (1 - ᾱ_t)) Δx0`). It uses
/// the scene's geometry, never the relation's region: the model still chooses where.
pub struct PhysicsGuide {
    pub obstacles: Obstacles,
    pub shape: parry3d::shape::SharedShape,
    pub scale: f32,
    pub clearance: crate::physics::Clearance,
    /// The last guided step's (cost_m, push_m) per sample, for the observer.
    pub last: std::cell::RefCell<Vec<(f32, f32)>>,
    /// The last step's predicted clean pose x0 of each sample's movable object (normalised,
    /// model frame; after guidance's nudge): the model's "imagination", for the observer.
    pub x0: std::cell::RefCell<Vec<PoseVec>>,
}

impl PhysicsGuide {
    /// Guidance acts at t <= this (1-based timesteps).
    pub fn from_t(total_steps: usize) -> usize {
        total_steps / 2
    }
}

struct GuidedPredictor<'a, P> {
    inner: P,
    schedule: &'a ddpm::Schedule,
    meta: &'a crate::model::sport::ModelMeta,
    inputs: &'a SceneInputs,
    guide: Option<&'a PhysicsGuide>,
}

impl<P: ddpm::NoisePredictor<Error = ModelError>> ddpm::NoisePredictor for GuidedPredictor<'_, P> {
    type Error = ModelError;
    fn predict(&mut self, x_t: &[PoseVec], t: usize) -> Result<Vec<PoseVec>, ModelError> {
        let mut eps = self.inner.predict(x_t, t)?;
        let Some(guide) = self.guide else {
            return Ok(eps);
        };
        if eps.len() != x_t.len() {
            return Ok(eps);
        }
        let ab = self.schedule.alpha_bars[t - 1];
        let (sa, sn) = (ab.sqrt(), (1.0 - ab).sqrt());
        let stride = self.inputs.noised_slots.len().max(1);
        let x0_of = |x: &PoseVec, e: &PoseVec| -> PoseVec {
            std::array::from_fn(|k| ((x[k] as f64 - sn * e[k] as f64) / sa) as f32)
        };
        let guided = guide.scale > 0.0 && t <= PhysicsGuide::from_t(self.schedule.steps());
        if !guided {
            *guide.x0.borrow_mut() = (0..x_t.len())
                .step_by(stride)
                .map(|i| x0_of(&x_t[i], &eps[i]))
                .collect();
            return Ok(eps);
        }
        let model_from_world = self.inputs.world_from_model.rotation.inverse();
        let mut last = Vec::with_capacity(x_t.len() / stride);
        let mut imagined = Vec::with_capacity(x_t.len() / stride);
        for i in (0..x_t.len()).step_by(stride) {
            let x0 = x0_of(&x_t[i], &eps[i]);
            let Ok(pose) = self.inputs.world_from_object(self.meta, &x0) else {
                last.push((0.0, 0.0));
                imagined.push(x0);
                continue;
            };
            let (cost_m, push) =
                guide
                    .obstacles
                    .guidance_push_m(guide.shape.as_ref(), &pose, guide.clearance);
            last.push((cost_m, push.length()));
            let delta = model_from_world * (push * guide.scale);
            for (k, d) in delta.to_array().iter().enumerate() {
                let d_norm = (*d / self.meta.translation_scale_m[k]) as f64;
                eps[i][k] = (eps[i][k] as f64 - sa / sn * d_norm) as f32;
            }
            imagined.push(x0_of(&x_t[i], &eps[i]));
        }
        *guide.last.borrow_mut() = last;
        *guide.x0.borrow_mut() = imagined;
        Ok(eps)
    }
}

/// Turns each step's normalised vectors into poses and verdicts for the sampler observer.
struct StepReporter<'a> {
    meta: &'a crate::model::sport::ModelMeta,
    inputs: &'a SceneInputs,
    steps: usize,
    /// Poses per sample in the batch (the movable one first).
    stride: usize,
    judge: &'a dyn Fn(&Pose3) -> Option<Verdict>,
    guide: Option<&'a PhysicsGuide>,
    observer: &'a mut dyn SamplerObserver,
}

impl DenoiseObserver for StepReporter<'_> {
    fn on_step(&mut self, t: usize, x: &[PoseVec]) {
        let poses: Vec<Option<Pose3>> = x
            .iter()
            .step_by(self.stride)
            .map(|v| self.inputs.world_from_object(self.meta, v).ok())
            .collect();
        let verdicts: Vec<Option<Verdict>> = poses
            .iter()
            .map(|p| p.as_ref().and_then(|p| (self.judge)(p)))
            .collect();
        // x_T has no prediction yet; afterwards, the x0 predicted at the step just taken.
        let x0: Vec<Option<Pose3>> = match self.guide {
            Some(g) if t <= self.steps => {
                g.x0.take()
                    .iter()
                    .map(|v| self.inputs.world_from_object(self.meta, v).ok())
                    .collect()
            }
            _ => Vec::new(),
        };
        let x0_verdicts: Vec<Option<Verdict>> = x0
            .iter()
            .map(|p| p.as_ref().and_then(|p| (self.judge)(p)))
            .collect();
        self.observer.on_denoise_step(&DenoiseStep {
            index: self.steps + 1 - t,
            t,
            steps: self.steps,
            world_from_object: &poses,
            verdicts: &verdicts,
            guidance: &self.guide.map(|g| g.last.take()).unwrap_or_default(),
            predicted_x0: &x0,
            predicted_x0_verdicts: &x0_verdicts,
        });
    }
}

impl GoalSampler for DiffusionSampler {
    fn name(&self) -> &'static str {
        "diffusion"
    }
    fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
    }

    fn sample(
        &mut self,
        scene: &Scene,
        command: &str,
        grounded: &GroundedCommand,
        clouds: &[ObjectCloud],
        observer: &mut dyn SamplerObserver,
    ) -> Result<Placement, SamplerError> {
        let (movable, references) = super::movable_and_references(scene, grounded)?;
        let view = scene.camera.view_frame();
        let relation = grounded.parsed.relation;
        // The region is drawn for the researcher; the model never sees it.
        observer.on_region(&relation::region(
            relation,
            &view,
            &movable.mesh,
            crate::geometry::Quat::IDENTITY,
            &references,
        )?);
        let text = match self.options.text {
            TextInput::Parsed => crate::language::canonical_command(scene, grounded),
            TextInput::Raw => command.to_string(),
        };
        let trained_steps = self.model.meta.schedule.steps();
        let steps_run = self.steps();
        observer.on_sampler_settings(&super::SamplerSettings {
            model_dir: self.model.dir.display().to_string(),
            train_step: self.model.meta.train_step,
            steps: steps_run,
            trained_steps,
            solver: if self.model.is_served_sampler() {
                "served sampler"
            } else {
                self.options.solver.name_at(steps_run, trained_steps)
            },
            guidance: self.guidance(),
            samples: self.options.samples,
            select: self.options.select.as_str(),
            text: self.options.text.as_str(),
            seed: self.seed,
            planar_height: if self.planar_height_over_table() {
                "table"
            } else {
                "seen"
            },
            object_clearance_m: self.options.object_clearance_m,
            prefer_room_m: self.options.prefer_room_m,
            nudge_m: self.options.nudge_m,
            seek_room_m: self.options.seek_room_m,
        });
        observer.on_model_text(&text);
        let mut inputs = self.inputs(scene, &text, clouds)?;
        if self.planar_height_over_table() && relation.goal_on_table() {
            inputs.rest_on_table();
        }
        let judge =
            |p: &Pose3| relation::evaluate(relation, &view, &movable.body_at(*p), &references).ok();
        let steps = self.model.meta.schedule.steps();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let meta = self.model.meta.clone();
        // Guidance and selection read the observed objects as columns (seen footprint, bottom
        // to top): the seen hulls narrow to a bottle's neck or a bowl's foot, where something
        // is (dev seed 2026-12-21: collisions 95 -> 55 of 1,200 with one DDPM sample, 107 -> 81
        // with the product default).
        let columns = Columns::new(scene, movable)?;
        let guide = PhysicsGuide {
            obstacles: columns.obstacles,
            shape: columns.movable_shape,
            scale: self.guidance(),
            clearance: crate::physics::Clearance {
                table_m: super::PLACEMENT_CLEARANCE_M,
                objects_m: self.options.object_clearance_m,
                support: relation.support_among(&grounded.reference_ids),
            },
            last: Default::default(),
            x0: Default::default(),
        };
        // Pick among the samples by physics (and, for `full`, the parsed relation); the
        // least penetrating one when no sample passes. While no sample drawn so far passes
        // every check, the verified selections draw up to `redraws` more batches: the blocked
        // instances are few, so this costs little on the rest.
        let max_penetration_m = RealismThresholds::default().max_penetration_m;
        let hidden_view = (self.options.avoid_hidden
            && self.options.select != Selection::Penetration)
            .then(|| crate::cloud::hidden::DepthView::new(scene, movable.id))
            .flatten();
        let batches = match self.options.select {
            Selection::Penetration => 1,
            _ => 1 + self.options.redraws,
        };
        let slots = inputs.noised_slots.len();
        let mut drawn: Vec<Drawn> = Vec::new();
        // Per drawn candidate: realistic on the observed scene (verified selections only).
        let mut realistic: Vec<bool> = Vec::new();
        let mut scores: Vec<f32> = Vec::new();
        let (mut denoise_secs, mut select_secs) = (0.0, 0.0);
        let passes = |d: &Drawn, realistic: bool, need_relation: bool, need_clear: bool| {
            realistic
                && (!need_relation || d.verdict.holds)
                && (!need_clear || d.hidden_points == 0)
        };
        let need_relation = self.options.select == Selection::Full;
        // A redrawn batch is guided out of the neighbours' hidden backs too: more samples
        // from the same guidance mostly land in the same blocked place (dev seed 2026-12-21:
        // 2 redraws +5 / -1 with the columns alone, +13 / -3 so; from the first batch on it
        // costs more than it gains, -29 / +11: the shadows overlap the free space too; at
        // twice the scale the redrawn samples leave the region, -9 / +4).
        let mut redraw_guide = None;
        let check_others = BodySpec::all_except(&scene.objects, movable.id);
        let prefer_room_m = self.options.prefer_room_m;
        // What the selection knows of a pose: the parsed relation, penetration of the columns,
        // probes hidden in the neighbours' backs, room left to them.
        let assess = |index: usize, pose: Pose3| -> Result<Drawn, SamplerError> {
            let verdict = relation::evaluate(relation, &view, &movable.body_at(pose), &references)?;
            let (penetration_m, into) = guide.obstacles.penetration_m(guide.shape.as_ref(), &pose);
            // Blocked: into a neighbour's column beyond the realism check's tolerance
            // (all its probes), else its probes hidden behind a neighbour's seen surface.
            let hidden_points = match &hidden_view {
                Some(_) if into.is_some_and(|id| id != 0) && penetration_m > max_penetration_m => {
                    columns.movable_probes.len()
                }
                Some(view) => view.hidden_points(&pose, &columns.movable_probes),
                None => 0,
            };
            let room_m = if prefer_room_m > 0.0 {
                guide
                    .obstacles
                    .object_gap_m(guide.shape.as_ref(), &pose, prefer_room_m)
            } else {
                0.0
            };
            Ok(Drawn {
                index,
                world_from_object: pose,
                verdict,
                penetration_m,
                hidden_points,
                room_m,
                nudged_from: None,
            })
        };
        let encoded = self.encode(&inputs)?;
        for batch in 0..batches {
            if batch == 1 {
                redraw_guide = Some(PhysicsGuide {
                    obstacles: shadowed_obstacles(scene, movable)?,
                    shape: guide.shape.clone(),
                    scale: guide.scale,
                    // The swept columns already stand for the backs: 15 mm more pushed
                    // redrawn samples out of the region (dev seeds 2026-12-22: wrong region
                    // 27 -> 18 and 24 -> 19 with 1 mm; overall +10 / -4 and +6 / -5).
                    clearance: crate::physics::Clearance {
                        objects_m: super::PLACEMENT_CLEARANCE_M,
                        ..guide.clearance
                    },
                    last: Default::default(),
                    x0: Default::default(),
                });
            }
            // Only the first batch's denoising steps are recorded (a redrawn batch would
            // overwrite them on the same timeline); every batch's candidates are.
            let finals = if let Some(redraw_guide) = &redraw_guide {
                self.draw(&inputs, &encoded, &mut rng, &mut (), redraw_guide, batch)?
            } else if !observer.wants_denoise_steps() {
                self.draw(&inputs, &encoded, &mut rng, &mut (), &guide, batch)?
            } else {
                let mut reporter = StepReporter {
                    meta: &meta,
                    inputs: &inputs,
                    steps,
                    stride: slots,
                    judge: &judge,
                    guide: Some(&guide),
                    observer,
                };
                self.draw(&inputs, &encoded, &mut rng, &mut reporter, &guide, batch)?
            };
            denoise_secs += self.last_timings.denoise_secs;
            scores.extend(self.last_scores.iter().copied());
            let t_select = std::time::Instant::now();
            let first_new = drawn.len();
            for (i, v) in finals.iter().step_by(slots).enumerate() {
                let Ok(pose) = inputs.world_from_object(&meta, v) else {
                    continue;
                };
                drawn.push(assess(batch * self.options.samples + i, pose)?);
            }
            if self.options.select != Selection::Penetration {
                let poses: Vec<Pose3> = drawn[first_new..]
                    .iter()
                    .map(|d| d.world_from_object)
                    .collect();
                realistic.extend(realistic_placements(
                    &scene.table,
                    &check_others,
                    movable,
                    &poses,
                    self.options.verify_threads,
                )?);
            }
            select_secs += t_select.elapsed().as_secs_f64();
            let done = self.options.select == Selection::Penetration
                || (first_new..drawn.len())
                    .any(|i| passes(&drawn[i], realistic[i], need_relation, true));
            if done {
                break;
            }
        }
        // `realistic` is filled only by the verified selections: ask it nothing otherwise.
        if self.options.nudge_m > 0.0
            && self.options.select != Selection::Penetration
            && !(0..drawn.len()).any(|i| passes(&drawn[i], realistic[i], need_relation, true))
        {
            let t_nudge = std::time::Instant::now();
            let mut sources: Vec<usize> = (0..drawn.len()).collect();
            sources.sort_by(|&a, &b| drawn[a].penetration_m.total_cmp(&drawn[b].penetration_m));
            sources.truncate(NUDGE_SOURCES);
            let sources: Vec<&Drawn> = sources.iter().map(|&i| &drawn[i]).collect();
            let moved = nearest_nudges(
                &sources,
                self.options.nudge_m,
                drawn.len(),
                &assess,
                |poses| {
                    realistic_placements(
                        &scene.table,
                        &check_others,
                        movable,
                        poses,
                        self.options.verify_threads,
                    )
                },
            )?;
            realistic.extend(moved.iter().map(|_| true));
            drawn.extend(moved);
            select_secs += t_nudge.elapsed().as_secs_f64();
        }
        let least_penetrating = (0..drawn.len())
            .min_by(|&a, &b| drawn[a].penetration_m.total_cmp(&drawn[b].penetration_m));
        let chosen = match self.options.select {
            Selection::Penetration => least_penetrating,
            _ => {
                // Realistic on the observed hulls first, then (when asked) clear of the depth
                // image's hidden backs; each preference is dropped before none is left.
                // The most room (capped, so 0 when not asked for), then the first drawn.
                let first = |need_relation: bool, need_clear: bool| {
                    (0..drawn.len())
                        .filter(|&i| passes(&drawn[i], realistic[i], need_relation, need_clear))
                        .max_by(|&a, &b| {
                            drawn[a].room_m.total_cmp(&drawn[b].room_m).then(b.cmp(&a))
                        })
                };
                let relation_first = if need_relation {
                    first(true, true).or_else(|| first(true, false))
                } else {
                    None
                };
                relation_first
                    .or_else(|| first(false, true))
                    .or_else(|| first(false, false))
                    .or(least_penetrating)
            }
        };
        // A chosen pass that leaves a neighbour little room is moved where it leaves more:
        // the seen columns understate the true shapes, and most collisions of passing
        // candidates had under 20 mm (dev seed 99, 2026-12-24: 78% of them, 14% of the
        // successes; reports/sampler/README.md).
        let mut chosen = chosen;
        let mut moved_for_room = false;
        if let Some(c) = chosen.filter(|&c| {
            self.options.seek_room_m > 0.0
                && prefer_room_m > 0.0
                && self.options.select != Selection::Penetration
                && passes(&drawn[c], realistic[c], need_relation, true)
                && drawn[c].room_m < self.options.seek_room_m.min(prefer_room_m)
        }) {
            let t_seek = std::time::Instant::now();
            let moved = roomier_move(
                &drawn[c],
                self.options.seek_room_m.min(prefer_room_m),
                drawn.len(),
                &assess,
                |poses| {
                    realistic_placements(
                        &scene.table,
                        &check_others,
                        movable,
                        poses,
                        self.options.verify_threads,
                    )
                },
            )?;
            if let Some(mut moved) = moved {
                // From a nudged pass: the move is counted from the sample as drawn.
                if let Some((i, _)) = drawn[c].nudged_from {
                    if let Some(origin) = drawn.iter().find(|d| d.index == i) {
                        let v = moved.world_from_object.translation
                            - origin.world_from_object.translation;
                        moved.nudged_from = Some((i, v.x.hypot(v.y)));
                    }
                }
                moved_for_room = true;
                drawn.push(moved);
                realistic.push(true);
                chosen = Some(drawn.len() - 1);
            }
            select_secs += t_seek.elapsed().as_secs_f64();
        }
        for (i, d) in drawn.iter().enumerate() {
            observer.on_candidate(&Candidate {
                index: d.index,
                world_from_object: d.world_from_object,
                verdict: d.verdict.clone(),
                penetration_m: d.penetration_m,
                hidden_points: d.hidden_points,
                accepted: Some(i) == chosen,
                score: scores.get(d.index).copied().filter(|s| s.is_finite()),
                nudged_from: d.nudged_from,
            });
        }
        self.last_scores = scores;
        self.last_timings.denoise_secs = denoise_secs;
        self.last_timings.select_secs = select_secs;
        let candidates_tried = drawn.len();
        let chosen = chosen
            .map(|i| drawn.swap_remove(i))
            .ok_or(SamplerError::Degenerate {
                samples: candidates_tried,
            })?;
        Ok(Placement {
            world_from_object: chosen.world_from_object,
            verdict: chosen.verdict,
            candidates_tried,
            nudge_m: chosen.nudged_from.map(|(_, m)| m),
            moved_for_room,
        })
    }
}

/// One drawn sample as the selection sees it.
struct Drawn {
    /// Its place among every sample drawn for this placement (batch after batch).
    index: usize,
    world_from_object: Pose3,
    /// The parsed relation on the observed scene.
    verdict: Verdict,
    penetration_m: f32,
    /// Probe points hidden behind a neighbour's seen surface (all of them when it enters a
    /// neighbour's column).
    hidden_points: usize,
    /// Distance to the nearest neighbour's column, up to [`DiffusionOptions::prefer_room_m`].
    room_m: f32,
    /// For a blocked sample moved sideways: the sample's index and how far (metres).
    nudged_from: Option<(usize, f32)>,
}

/// The observed objects as the columns they may fill ([`observed::column_in_frame`]): the
/// neighbours' (and the table) as obstacles, the placed object's as a collision shape and as
/// probe points for the depth image's hidden space. An object whose hull makes no column keeps
/// its shape.
///
/// [`observed::column_in_frame`]: crate::cloud::observed::column_in_frame
struct Columns {
    obstacles: Obstacles,
    movable_shape: parry3d::shape::SharedShape,
    movable_probes: Vec<crate::geometry::Vec3>,
}

/// The neighbours' columns with the space hidden behind each
/// ([`observed::shadowed_column_in_frame`]), and the table, as obstacles.
///
/// [`observed::shadowed_column_in_frame`]: crate::cloud::observed::shadowed_column_in_frame
fn shadowed_obstacles(
    scene: &Scene,
    movable: &crate::scene::SceneObject,
) -> Result<Obstacles, SamplerError> {
    let camera_world = scene.camera.world_from_camera.translation.into();
    neighbour_obstacles(scene, movable, |o| {
        crate::cloud::observed::shadowed_column_in_frame(
            &o.mesh,
            &o.world_from_object,
            camera_world,
        )
    })
}

/// The table and the other objects' columns ([`observed::column_in_frame`]) as fixed obstacles:
/// what physics guidance of a first batch pushes out of and what the room preference measures.
///
/// [`observed::column_in_frame`]: crate::cloud::observed::column_in_frame
pub fn column_obstacles(
    scene: &Scene,
    movable: &crate::scene::SceneObject,
) -> Result<Obstacles, SamplerError> {
    neighbour_obstacles(scene, movable, |o| {
        crate::cloud::observed::column_in_frame(&o.mesh, &o.world_from_object)
    })
}

/// The table and every object but `movable` as fixed obstacles, each of the shape `shape_of`
/// gives it (its own shape where that gives none).
fn neighbour_obstacles(
    scene: &Scene,
    movable: &crate::scene::SceneObject,
    shape_of: impl Fn(&crate::scene::SceneObject) -> Option<crate::assets::Shape>,
) -> Result<Obstacles, SamplerError> {
    let shapes: Vec<(u16, crate::assets::Shape, Pose3)> = scene
        .objects
        .iter()
        .filter(|o| o.id != movable.id)
        .map(|o| {
            let shape = shape_of(o).unwrap_or_else(|| o.shape.clone());
            (o.id, shape, o.world_from_object)
        })
        .collect();
    let bodies: Vec<BodySpec> = shapes
        .iter()
        .map(|(id, shape, pose)| BodySpec {
            id: *id,
            shape,
            world_from_object: *pose,
            fixed: true,
        })
        .collect();
    Ok(Obstacles::new(&scene.table, &bodies)?)
}

impl Columns {
    fn new(scene: &Scene, movable: &crate::scene::SceneObject) -> Result<Columns, SamplerError> {
        use crate::cloud::observed::column_in_frame;
        let column = |o: &crate::scene::SceneObject| column_in_frame(&o.mesh, &o.world_from_object);
        let own = column(movable).unwrap_or_else(|| movable.shape.clone());
        let movable_probes = match own.to_mesh() {
            Ok(mesh) => crate::cloud::hidden::probe_points(&mesh),
            Err(_) => crate::cloud::hidden::probe_points(&movable.mesh),
        };
        Ok(Columns {
            obstacles: column_obstacles(scene, movable)?,
            movable_shape: collision_shape(movable.id, &own)?,
            movable_probes,
        })
    }
}

/// The nearest ring of sideways moves of `sources` that passes: ring by ring
/// ([`NUDGE_STEP_M`] apart, up to `nudge_m`), [`NUDGE_DIRECTIONS`] moves of each source on the
/// table, keeping those clear of the hidden backs (`assess`), not losing the relation their
/// source held on the observed scene, and realistic (`check`, one call per ring). Empty when no
/// ring has one. Indices count on from `first_index`.
fn nearest_nudges(
    sources: &[&Drawn],
    nudge_m: f32,
    first_index: usize,
    assess: &dyn Fn(usize, Pose3) -> Result<Drawn, SamplerError>,
    check: impl Fn(&[Pose3]) -> Result<Vec<bool>, SamplerError>,
) -> Result<Vec<Drawn>, SamplerError> {
    let rings = (nudge_m / NUDGE_STEP_M + 1e-3).floor() as usize;
    let mut index = first_index;
    for ring in 1..=rings {
        let radius_m = ring as f32 * NUDGE_STEP_M;
        let mut moved = Vec::new();
        for source in sources {
            for k in 0..NUDGE_DIRECTIONS {
                let angle_rad = k as f32 * std::f32::consts::TAU / NUDGE_DIRECTIONS as f32;
                let mut pose = source.world_from_object;
                pose.translation +=
                    crate::geometry::Vec3::new(angle_rad.cos(), angle_rad.sin(), 0.0) * radius_m;
                let d = Drawn {
                    nudged_from: Some((source.index, radius_m)),
                    ..assess(index, pose)?
                };
                index += 1;
                // A move may not lose the relation its source held on the observed scene (dev
                // seed 98, 2026-12-22: wrong region 20 -> 16 with this).
                if d.hidden_points == 0 && (d.verdict.holds || !source.verdict.holds) {
                    moved.push(d);
                }
            }
        }
        if moved.is_empty() {
            continue;
        }
        let poses: Vec<Pose3> = moved.iter().map(|d| d.world_from_object).collect();
        let realistic = check(&poses)?;
        let passing: Vec<Drawn> = moved
            .into_iter()
            .zip(realistic)
            .filter_map(|(d, ok)| ok.then_some(d))
            .collect();
        if !passing.is_empty() {
            return Ok(passing);
        }
    }
    Ok(Vec::new())
}

/// A move of a chosen candidate on the table ([`DiffusionOptions::seek_room_m`]): rings
/// [`NUDGE_STEP_M`] apart up to [`SEEK_MAX_M`], [`NUDGE_DIRECTIONS`] a ring, each leaving more
/// room than `source` (by half a ring), clear of the hidden backs and keeping the relation
/// `source` held on the observed scene (`assess`). Of those that pass `check`, the nearest that
/// leaves `target_m`, else the roomiest (the nearer among equals). `None` when none passes.
/// Indices count on from `first_index`.
fn roomier_move(
    source: &Drawn,
    target_m: f32,
    first_index: usize,
    assess: &dyn Fn(usize, Pose3) -> Result<Drawn, SamplerError>,
    check: impl Fn(&[Pose3]) -> Result<Vec<bool>, SamplerError>,
) -> Result<Option<Drawn>, SamplerError> {
    let rings = (SEEK_MAX_M / NUDGE_STEP_M + 1e-3).floor() as usize;
    let mut moves = Vec::new();
    let mut index = first_index;
    for ring in 1..=rings {
        let radius_m = ring as f32 * NUDGE_STEP_M;
        for k in 0..NUDGE_DIRECTIONS {
            let angle_rad = k as f32 * std::f32::consts::TAU / NUDGE_DIRECTIONS as f32;
            let mut pose = source.world_from_object;
            pose.translation +=
                crate::geometry::Vec3::new(angle_rad.cos(), angle_rad.sin(), 0.0) * radius_m;
            let d = Drawn {
                nudged_from: Some((source.index, radius_m)),
                ..assess(index, pose)?
            };
            index += 1;
            if d.hidden_points == 0
                && (d.verdict.holds || !source.verdict.holds)
                && d.room_m > source.room_m + 0.5 * NUDGE_STEP_M
            {
                moves.push(d);
            }
        }
    }
    // Reaching the target counts as the target: the nearest such move first.
    let key = |d: &Drawn| d.room_m.min(target_m);
    let moved_m = |d: &Drawn| d.nudged_from.map_or(0.0, |(_, m)| m);
    moves.sort_by(|a, b| {
        key(b)
            .total_cmp(&key(a))
            .then(moved_m(a).total_cmp(&moved_m(b)))
            .then(a.index.cmp(&b.index))
    });
    // Checked a ring's worth at a time: the first few usually pass.
    let mut start = 0;
    while start < moves.len() {
        let end = (start + NUDGE_DIRECTIONS).min(moves.len());
        let poses: Vec<Pose3> = moves[start..end]
            .iter()
            .map(|d| d.world_from_object)
            .collect();
        if let Some(i) = check(&poses)?.iter().position(|&ok| ok) {
            return Ok(Some(moves.swap_remove(start + i)));
        }
        start = end;
    }
    Ok(None)
}

/// The rapier realism verdict (the pipeline's own check, default thresholds) of the movable
/// object at each pose, on `threads` threads.
fn realistic_placements(
    table: &crate::scene::Table,
    others: &[BodySpec],
    movable: &crate::scene::SceneObject,
    poses: &[Pose3],
    threads: usize,
) -> Result<Vec<bool>, SamplerError> {
    let thresholds = RealismThresholds::default();
    let check = |pose: &Pose3| {
        crate::physics::check_placement(
            table,
            others,
            &BodySpec::at(movable, *pose),
            &thresholds,
            &mut (),
        )
        .map(|r| r.realistic)
    };
    let threads = threads.clamp(1, poses.len().max(1));
    if threads == 1 {
        return Ok(poses.iter().map(check).collect::<Result<_, _>>()?);
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new((0..poses.len()).map(|_| None).collect::<Vec<_>>());
    crossbeam::scope(|s| {
        for _ in 0..threads {
            s.spawn(|_| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(pose) = poses.get(i) else { break };
                let r = check(pose);
                if let Ok(mut all) = results.lock() {
                    all[i] = Some(r);
                }
            });
        }
    })
    .map_err(|_| SamplerError::Degenerate {
        samples: poses.len(),
    })?;
    let results = results.into_inner().unwrap_or_default();
    results
        .into_iter()
        .map(|r| r.unwrap_or(Ok(false)).map_err(SamplerError::from))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vec3;

    fn drawn_at(index: usize, x: f32, y: f32, holds: bool) -> Drawn {
        Drawn {
            index,
            world_from_object: Pose3::from_translation(Vec3::new(x, y, 0.0)),
            verdict: Verdict {
                relation: crate::relation::Relation::LeftOf,
                holds,
                margin_m: if holds { 0.01 } else { -0.01 },
                constraints: Vec::new(),
            },
            penetration_m: 0.0,
            hidden_points: 0,
            room_m: 0.0,
            nudged_from: None,
        }
    }

    /// A blocked candidate at the origin; free space (realistic) from x >= `free_m` on; the
    /// relation holds for x <= 45 mm; hidden backs at y < -5 mm.
    fn nudges(nudge_m: f32, free_m: f32, source_holds: bool) -> Vec<Drawn> {
        let source = drawn_at(0, 0.0, 0.0, source_holds);
        let assess = |index: usize, pose: Pose3| -> Result<Drawn, SamplerError> {
            let p = pose.translation;
            let mut d = drawn_at(index, p.x, p.y, p.x <= 0.045);
            d.hidden_points = usize::from(p.y < -0.005);
            Ok(d)
        };
        let check = |poses: &[Pose3]| -> Result<Vec<bool>, SamplerError> {
            Ok(poses.iter().map(|p| p.translation.x >= free_m).collect())
        };
        nearest_nudges(&[&source], nudge_m, 10, &assess, check).unwrap()
    }

    #[test]
    fn a_blocked_candidate_moves_by_the_nearest_ring_that_passes() {
        let moved = nudges(0.05, 0.025, true);
        // Ring 3 (30 mm): east (30, 0) and north-east (21 mm: blocked) - only east passes.
        assert_eq!(
            moved.len(),
            1,
            "{:?}",
            moved
                .iter()
                .map(|d| d.world_from_object.translation)
                .collect::<Vec<_>>()
        );
        let p = moved[0].world_from_object.translation;
        assert!((p.x - 0.03).abs() < 1e-5 && p.y.abs() < 1e-5, "{p:?}");
        // Indices count on after the drawn samples: ring 1 and 2 took 16.
        assert_eq!(moved[0].index, 10 + 16);
    }

    #[test]
    fn a_nudge_never_goes_past_its_limit_nor_loses_the_relation_or_enters_a_hidden_back() {
        assert!(
            nudges(0.02, 0.025, true).is_empty(),
            "free space starts at 25 mm"
        );
        assert!(nudges(0.0, 0.0, true).is_empty(), "0: no nudges");
        for d in nudges(0.06, 0.025, true) {
            let p = d.world_from_object.translation;
            assert!(p.y >= -0.005, "into a hidden back: {p:?}");
        }
        // Free space only beyond where the relation holds: a source that held it stays
        // blocked; one that did not is moved (ring 5, east).
        assert!(nudges(0.06, 0.045, true).is_empty());
        let moved = nudges(0.06, 0.045, false);
        assert_eq!(moved.len(), 1);
        assert!((moved[0].world_from_object.translation.x - 0.05).abs() < 1e-5);
    }

    /// [`roomier_move`] from a chosen pass at the origin leaving 5 mm of room: room at
    /// (x, y) from `room`, the relation holding for x <= `holds_to_m`, hidden backs at
    /// y < -5 mm, realistic from x >= `free_m`.
    fn seek(
        target_m: f32,
        room: fn(f32, f32) -> f32,
        holds_to_m: f32,
        free_m: f32,
    ) -> Option<Drawn> {
        let mut source = drawn_at(0, 0.0, 0.0, true);
        source.room_m = room(0.0, 0.0);
        let assess = |index: usize, pose: Pose3| -> Result<Drawn, SamplerError> {
            let p = pose.translation;
            let mut d = drawn_at(index, p.x, p.y, p.x <= holds_to_m);
            d.hidden_points = usize::from(p.y < -0.005);
            d.room_m = room(p.x, p.y);
            Ok(d)
        };
        let check = |poses: &[Pose3]| -> Result<Vec<bool>, SamplerError> {
            Ok(poses.iter().map(|p| p.translation.x >= free_m).collect())
        };
        roomier_move(&source, target_m, 10, &assess, check).unwrap()
    }

    fn at(d: &Drawn) -> (f32, f32) {
        let p = d.world_from_object.translation;
        (p.x, p.y)
    }

    fn close(a: (f32, f32), b: (f32, f32)) -> bool {
        (a.0 - b.0).abs() < 1e-5 && (a.1 - b.1).abs() < 1e-5
    }

    #[test]
    fn a_pass_with_little_room_moves_to_the_nearest_place_that_leaves_the_target() {
        // Room grows eastwards: 25 mm at 20 mm east already reaches 20 mm (30 mm east more).
        let east = |x: f32, _y: f32| 0.005 + x.max(0.0);
        let d = seek(0.02, east, 1.0, -1.0).expect("a roomier move passes");
        assert!(close(at(&d), (0.02, 0.0)), "{:?}", at(&d));
        assert_eq!(d.nudged_from, Some((0, 0.02)));
        // Blocked short of 30 mm east: the nearest reaching the target that passes.
        let d = seek(0.02, east, 1.0, 0.025).expect("30 mm east passes");
        assert!(close(at(&d), (0.03, 0.0)), "{:?}", at(&d));
    }

    #[test]
    fn a_seek_keeps_the_relation_and_takes_the_roomiest_when_none_reaches_the_target() {
        // The relation holds only to 15 mm east: no move reaches 20 mm; the roomiest kept is
        // 20 mm out to the north-east (x = 14.1 mm, room 19.1 mm).
        let east = |x: f32, _y: f32| 0.005 + x.max(0.0);
        let d = seek(0.02, east, 0.015, -1.0).expect("a roomier move keeps the relation");
        let r = 0.02 * std::f32::consts::FRAC_1_SQRT_2;
        assert!(close(at(&d), (r, r)), "{:?}", at(&d));
        assert!(d.verdict.holds);
    }

    #[test]
    fn a_seek_never_enters_a_hidden_back_nor_moves_for_no_gain() {
        // More room only southwards, where the hidden backs are.
        let south = |_x: f32, y: f32| 0.005 + (-y).max(0.0);
        assert!(seek(0.02, south, 1.0, -1.0).is_none());
        // The same room everywhere: nothing gains half a ring.
        assert!(seek(0.02, |_, _| 0.005, 1.0, -1.0).is_none());
        // Roomier places exist but none passes the realism check.
        let east = |x: f32, _y: f32| 0.005 + x.max(0.0);
        assert!(seek(0.02, east, 1.0, 1.0).is_none());
    }
}
