//! The learned sampler (the paper's "imagination"): the SPORT graphs run DDPM (Algorithm 1) on
//! the movable object's 9-D pose, conditioned on the instruction, every object's partial cloud
//! and the other objects' fixed poses. It never sees the relation's region: the predicate is
//! only evaluated to report, at every step, whether the sample is inside it.

use super::{Candidate, DenoiseStep, GoalSampler, Placement, SamplerError, SamplerObserver};
use crate::geometry::{Pose3, Vec3};
use crate::language::GroundedCommand;
use crate::model::ddpm::{self, DenoiseObserver, NoiseSource, PoseVec};
use crate::model::sport::{SceneInputs, ScenePredictor, SportModel};
use crate::model::text::TextEncoder;
use crate::model::ModelError;
use crate::physics::{collision_shape, BodySpec, Obstacles};
use crate::pipeline::Role;
use crate::relation::{self, Body, Verdict, ViewFrame};
use crate::scene::Scene;
use rand::SeedableRng;
use std::path::Path;

/// The diffusion sampler: a loaded model, its text encoder and how to sample.
pub struct DiffusionSampler {
    pub model: SportModel,
    pub text: TextEncoder,
    pub seed: u64,
    /// Samples drawn in one batch; the least-penetrating one is returned (1: the paper's setting).
    pub samples: usize,
}

impl DiffusionSampler {
    pub fn load(model_dir: &Path) -> Result<DiffusionSampler, ModelError> {
        Ok(DiffusionSampler {
            model: SportModel::load(model_dir)?,
            text: TextEncoder::for_model(model_dir)?,
            seed: 0,
            samples: 1,
        })
    }
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    pub fn samples(mut self, samples: usize) -> Self {
        self.samples = samples.max(1);
        self
    }

    /// The model inputs of a scene and command (text encoded, clouds in object frames).
    pub fn inputs(
        &mut self,
        scene: &Scene,
        command: &str,
        clouds: &[(u16, Role, Vec<Vec3>)],
    ) -> Result<SceneInputs, ModelError> {
        let text = self.text.encode(command)?;
        let poses: Vec<(u16, Pose3)> = scene
            .objects
            .iter()
            .map(|o| (o.id, o.world_from_object))
            .collect();
        self.model
            .scene_inputs(text, clouds, &poses, &scene.camera.world_from_camera)
    }

    /// Runs Algorithm 1 for `samples` samples with the given noise, reporting every step. The
    /// batch holds `noised_slots.len()` poses per sample (movable first); see [`Self::movable_poses`].
    pub fn run_steps(
        &mut self,
        inputs: &SceneInputs,
        noise: &mut dyn NoiseSource,
        observer: &mut dyn DenoiseObserver,
    ) -> Result<Vec<PoseVec>, ModelError> {
        let encoded = self.model.encode(inputs)?;
        let schedule = self.model.meta.schedule.clone();
        let mut predictor = ScenePredictor {
            model: &mut self.model,
            inputs,
            encoded: &encoded,
        };
        // Each sample holds one pose per noised object (the movable first).
        let batch = self.samples * inputs.noised_slots.len();
        ddpm::sample_with_noise(&schedule, &mut predictor, batch, noise, observer).map_err(|e| {
            match e {
                ddpm::SampleError::Predictor { source, .. } => source,
                other => ModelError::Inference(other.to_string()),
            }
        })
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
        self.observer.on_denoise_step(&DenoiseStep {
            index: self.steps + 1 - t,
            t,
            steps: self.steps,
            world_from_object: &poses,
            verdicts: &verdicts,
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
        cmd: &GroundedCommand,
        clouds: &[(u16, Role, Vec<Vec3>)],
        observer: &mut dyn SamplerObserver,
    ) -> Result<Placement, SamplerError> {
        let (movable, references) = super::movable_and_references(scene, cmd)?;
        let view = ViewFrame::from_camera(&scene.camera);
        let relation = cmd.parsed.relation;
        // The region is drawn for the researcher; the model never sees it.
        observer.on_region(&relation::region(
            relation,
            &view,
            &movable.mesh,
            crate::geometry::Quat::IDENTITY,
            &references,
        )?);
        let inputs = self.inputs(scene, command, clouds)?;
        let judge = |p: &Pose3| {
            relation::evaluate(relation, &view, &Body::at(movable, *p), &references).ok()
        };
        let steps = self.model.meta.schedule.steps();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let meta = self.model.meta.clone();
        let finals = {
            let mut reporter = StepReporter {
                meta: &meta,
                inputs: &inputs,
                steps,
                stride: inputs.noised_slots.len(),
                judge: &judge,
                observer,
            };
            self.run_steps(&inputs, &mut ddpm::RngNoise(&mut rng), &mut reporter)?
        };

        // Pick among the samples by physics alone (the least penetrating), never by the relation.
        let obstacles = Obstacles::new(
            &scene.table,
            &BodySpec::all_except(&scene.objects, movable.id),
        )?;
        let shape = collision_shape(movable.id, &movable.shape)?;
        let mut best: Option<(f32, Pose3, Verdict, usize)> = None;
        for (index, v) in finals.iter().step_by(inputs.noised_slots.len()).enumerate() {
            let Ok(pose) = inputs.world_from_object(&meta, v) else {
                continue;
            };
            let verdict =
                relation::evaluate(relation, &view, &Body::at(movable, pose), &references)?;
            let (penetration_m, _) = obstacles.penetration_m(shape.as_ref(), &pose);
            observer.on_candidate(&Candidate {
                index,
                world_from_object: pose,
                verdict: verdict.clone(),
                penetration_m,
                accepted: false,
            });
            if best.as_ref().is_none_or(|b| penetration_m < b.0) {
                best = Some((penetration_m, pose, verdict, index));
            }
        }
        let (_, world_from_object, verdict, _) = best.ok_or(SamplerError::Degenerate {
            samples: finals.len(),
        })?;
        Ok(Placement {
            world_from_object,
            verdict,
            candidates_tried: finals.len(),
        })
    }
}
