//! Goal-pose samplers ([`GoalSampler`]) and the observer they report to.
//!
//! [`diffusion::DiffusionSampler`] is the learned model (the paper's method).
//! [`random::RandomSampler`] places at random on the table (the lower bound).
//! [`RegionSampler`] is the honest baseline: it draws candidate poses inside the relation's
//! region (upright, resting on the table, or on the reference for "on top of"), rejects those
//! that collide, and returns the first that passes. It knows the relation's geometry, which the
//! learned model has to infer; it is a comparison, not a stand-in for the model. With
//! [`RegionSampler::roomiest_of`] it returns instead the roomiest of the first k that pass (what
//! training data may ask for: goals that leave an imprecise model room; see [`room_m`]).

use crate::cloud::ObjectCloud;
use crate::geometry::{Pose3, Quat, Vec3};
use crate::language::GroundedCommand;
use crate::physics::{collision_shape, BodySpec, Obstacles, PhysicsError, RealismThresholds};
use crate::relation::{self, Body, Region, RelationError, Verdict};
use crate::scene::Scene;
use rand::{Rng, SeedableRng};

pub mod diffusion;
pub mod random;

/// Clearance above the support a candidate is placed at, so "resting" never starts as contact.
pub const PLACEMENT_CLEARANCE_M: f32 = 0.001;

/// One candidate pose and how it fared.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub index: usize,
    pub world_from_object: Pose3,
    pub verdict: Verdict,
    pub penetration_m: f32,
    /// Probe points of the placed object hidden inside another object's unseen back by the
    /// depth image ([`crate::cloud::hidden`]; 0 where not checked).
    pub hidden_points: usize,
    pub accepted: bool,
    /// The model's own score of this sample (a served sample-and-score model); None otherwise.
    pub score: Option<f32>,
    /// For a sample moved on the table ([`diffusion::DiffusionOptions::nudge_m`] when blocked,
    /// [`diffusion::DiffusionOptions::seek_room_m`] for room): the index of the drawn sample it
    /// was moved from and how far (metres).
    pub nudged_from: Option<(usize, f32)>,
}

/// One denoising step of the diffusion sampler, for every sample in the batch.
#[derive(Debug, Clone, Copy)]
pub struct DenoiseStep<'a> {
    /// 0 for `x_T` (pure noise), T for the final `x_0`.
    pub index: usize,
    /// The DDPM timestep just taken (T + 1 for `x_T`).
    pub t: usize,
    /// T, the number of steps.
    pub steps: usize,
    /// Each sample's pose (None while its rotation vectors are degenerate).
    pub world_from_object: &'a [Option<Pose3>],
    /// The relation at each sample's pose (reported, never used by the model).
    pub verdicts: &'a [Option<Verdict>],
    /// Physics guidance at this step, per sample: (cost_m, push_m), the predicted x0's total
    /// penetration and the length of the nudge; empty where guidance did not act.
    pub guidance: &'a [(f32, f32)],
    /// The clean pose x0 each sample's prediction at this step implies (the model's
    /// "imagination"; empty for `x_T`), and the relation there.
    pub predicted_x0: &'a [Option<Pose3>],
    pub predicted_x0_verdicts: &'a [Option<Verdict>],
}

/// Receives what a sampler does, step by step.
pub trait SamplerObserver {
    /// The region the relation defines for this movable object (drawn in the recording).
    fn on_region(&mut self, _region: &Region) {}
    fn on_candidate(&mut self, _candidate: &Candidate) {}
    fn on_denoise_step(&mut self, _step: &DenoiseStep) {}
    /// Whether [`Self::on_denoise_step`] is worth its cost: each step's poses and relation
    /// verdicts are computed only for observers that want them (evaluation's `()` does not).
    fn wants_denoise_steps(&self) -> bool {
        true
    }
    /// The text a learned sampler conditions on (the command, or its canonical wording).
    fn on_model_text(&mut self, _text: &str) {}
    /// How a learned sampler samples (reported before [`Self::on_model_text`]), so a recording
    /// says which model, solver and steps made it.
    fn on_sampler_settings(&mut self, _settings: &SamplerSettings) {}
}

/// The settings a learned sampler ran with.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SamplerSettings {
    pub model_dir: String,
    /// The training step the model's graphs were exported at.
    pub train_step: u64,
    /// Denoising steps run, of the `trained_steps` the model knows (equal: DDPM).
    pub steps: usize,
    pub trained_steps: usize,
    /// "ddpm", "ddim" or "dpm-solver".
    pub solver: &'static str,
    pub guidance: f32,
    pub samples: usize,
    pub select: &'static str,
    pub text: &'static str,
    pub seed: u64,
    /// Where a relation that rests the object on the table decoded its height: "table" or
    /// "seen" (the model's own decode; always so without guidance).
    pub planar_height: &'static str,
    /// Guidance's clearance from the other objects (metres).
    pub object_clearance_m: f32,
    /// The room to the neighbours the selection preferred, up to (metres; 0: the first pass).
    pub prefer_room_m: f32,
    /// How far blocked candidates may be moved sideways (metres; 0: not).
    pub nudge_m: f32,
    /// The room a chosen candidate is moved to leave its neighbours, up to (metres; 0: not).
    pub seek_room_m: f32,
}

/// Anything that proposes a goal pose for the movable object of a grounded command.
pub trait GoalSampler {
    fn name(&self) -> &'static str;
    /// Seeds the next [`GoalSampler::sample`] (evaluation seeds each instance).
    fn set_seed(&mut self, seed: u64);
    fn sample(
        &mut self,
        scene: &Scene,
        command: &str,
        grounded: &GroundedCommand,
        clouds: &[ObjectCloud],
        observer: &mut dyn SamplerObserver,
    ) -> Result<Placement, SamplerError>;
}

impl SamplerObserver for () {
    fn wants_denoise_steps(&self) -> bool {
        false
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SamplerError {
    #[error("scene has no object with id {0}")]
    MissingObject(u16),
    #[error(transparent)]
    Relation(#[from] RelationError),
    #[error(transparent)]
    Physics(#[from] PhysicsError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    #[error("all {samples} diffusion samples ended with degenerate rotation vectors")]
    Degenerate { samples: usize },
    #[error("no collision-free pose inside the '{relation}' region after {tried} candidates (the region may be occupied or off the table)")]
    NoValidPose {
        relation: &'static str,
        tried: usize,
    },
}

/// The result of a sampler.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    pub world_from_object: Pose3,
    pub verdict: Verdict,
    pub candidates_tried: usize,
    /// How far the chosen pose was moved on the table from a drawn sample (metres), if it was:
    /// a blocked sample moved sideways, or a pass moved to leave room ([`Self::moved_for_room`]).
    pub nudge_m: Option<f32>,
    /// The move was [`diffusion::DiffusionOptions::seek_room_m`]'s: the goal passed as drawn
    /// but left the seen neighbours little room.
    pub moved_for_room: bool,
}

/// The command's movable object and its references as bodies at their scene poses.
pub fn movable_and_references<'s>(
    scene: &'s Scene,
    grounded: &GroundedCommand,
) -> Result<(&'s crate::scene::SceneObject, Vec<Body<'s>>), SamplerError> {
    let movable = scene
        .object(grounded.movable_id)
        .ok_or(SamplerError::MissingObject(grounded.movable_id))?;
    let references = grounded
        .reference_ids
        .iter()
        .map(|&id| {
            scene
                .object(id)
                .map(crate::scene::SceneObject::body)
                .ok_or(SamplerError::MissingObject(id))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((movable, references))
}

/// The region baseline (see the module docs).
#[derive(Debug, Clone, Copy)]
pub struct RegionSampler {
    pub seed: u64,
    pub max_candidates: usize,
    pub thresholds: RealismThresholds,
    /// Passing candidates to choose among by [`room_m`] (1: the first that passes).
    pub roomiest_of: usize,
}

/// Room a goal leaves an imprecise placement, metres: the smaller of its relation margin (how
/// deep inside the region it is) and its gap to the nearest object it does not rest on (up to
/// [`ROOM_GAP_CAP_M`], beyond which a neighbour no longer matters).
pub fn room_m(verdict: &Verdict, object_gap_m: f32) -> f32 {
    verdict.margin_m.min(object_gap_m.min(ROOM_GAP_CAP_M))
}

/// Gap to a neighbour beyond which [`room_m`] no longer rewards more.
pub const ROOM_GAP_CAP_M: f32 = 0.05;

impl Default for RegionSampler {
    fn default() -> Self {
        RegionSampler {
            seed: 0,
            max_candidates: 300,
            thresholds: RealismThresholds::default(),
            roomiest_of: 1,
        }
    }
}

impl RegionSampler {
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    pub fn max_candidates(mut self, n: usize) -> Self {
        self.max_candidates = n;
        self
    }
    /// Returns the roomiest ([`room_m`]) of the first `k` passing candidates (1: the first).
    pub fn roomiest_of(mut self, k: usize) -> Self {
        self.roomiest_of = k.max(1);
        self
    }

    pub fn sample(
        &self,
        scene: &Scene,
        grounded: &GroundedCommand,
        observer: &mut dyn SamplerObserver,
    ) -> Result<Placement, SamplerError> {
        let (movable, references) = movable_and_references(scene, grounded)?;
        let obstacles = Obstacles::new(
            &scene.table,
            &BodySpec::all_except(&scene.objects, movable.id),
        )?;
        let shape = collision_shape(movable.id, &movable.shape)?;
        let view = scene.camera.view_frame();
        let relation = grounded.parsed.relation;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        observer.on_region(&relation::region(
            relation,
            &view,
            &movable.mesh,
            Quat::IDENTITY,
            &references,
        )?);

        let half_table = glamx::Vec2::from_array(scene.table.size_m) * 0.5;
        let support = relation.support_among(&grounded.reference_ids);
        let mut best: Option<(f32, Pose3, Verdict)> = None;
        let (mut passed, mut tried) = (0usize, 0usize);
        for index in 0..self.max_candidates {
            tried = index + 1;
            let rotation = Quat::from_rotation_z(
                rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
            );
            let region = relation::region(relation, &view, &movable.mesh, rotation, &references)?;
            let xy = region.sample_xy(rng.random(), rng.random());
            let pose = Pose3::from_parts(
                Vec3::new(xy.x, xy.y, region.base_z_m() + PLACEMENT_CLEARANCE_M),
                rotation,
            );
            let verdict = relation::evaluate(relation, &view, &movable.body_at(pose), &references)?;
            let (penetration_m, _) = obstacles.penetration_m(shape.as_ref(), &pose);
            let on_table = {
                let bb = movable.mesh.world_aabb(&pose);
                bb.min.x > -half_table.x
                    && bb.max.x < half_table.x
                    && bb.min.y > -half_table.y
                    && bb.max.y < half_table.y
            };
            let accepted = verdict.holds
                && on_table
                && penetration_m <= self.thresholds.max_penetration_m * 0.5;
            let candidate = Candidate {
                index,
                world_from_object: pose,
                verdict: verdict.clone(),
                penetration_m,
                hidden_points: 0,
                accepted,
                score: None,
                nudged_from: None,
            };
            observer.on_candidate(&candidate);
            if accepted {
                // The distance queries only where there is a choice to make.
                let room = if self.roomiest_of > 1 {
                    room_m(
                        &verdict,
                        obstacles.object_gap_except_m(
                            shape.as_ref(),
                            &pose,
                            ROOM_GAP_CAP_M,
                            support,
                        ),
                    )
                } else {
                    0.0
                };
                if best.as_ref().is_none_or(|(r, _, _)| room > *r) {
                    best = Some((room, pose, verdict));
                }
                passed += 1;
                if passed >= self.roomiest_of {
                    break;
                }
            }
        }
        if let Some((_, world_from_object, verdict)) = best {
            return Ok(Placement {
                world_from_object,
                verdict,
                candidates_tried: tried,
                nudge_m: None,
                moved_for_room: false,
            });
        }
        Err(SamplerError::NoValidPose {
            relation: relation.as_str(),
            tried: self.max_candidates,
        })
    }
}

impl GoalSampler for RegionSampler {
    fn name(&self) -> &'static str {
        "region"
    }
    fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
    }
    fn sample(
        &mut self,
        scene: &Scene,
        _command: &str,
        grounded: &GroundedCommand,
        _clouds: &[ObjectCloud],
        observer: &mut dyn SamplerObserver,
    ) -> Result<Placement, SamplerError> {
        RegionSampler::sample(self, scene, grounded, observer)
    }
}
