//! The random-placement baseline of Table 1: a uniformly random upright pose resting on the
//! table (random yaw), knowing nothing of the instruction. It bounds from below what any
//! sampler should reach.

use super::{
    Candidate, GoalSampler, Placement, SamplerError, SamplerObserver, PLACEMENT_CLEARANCE_M,
};
use crate::cloud::ObjectCloud;
use crate::geometry::{Pose3, Quat, Vec3};
use crate::language::GroundedCommand;
use crate::physics::{collision_shape, BodySpec, Obstacles};
use crate::relation;
use crate::scene::Scene;
use rand::{Rng, SeedableRng};

#[derive(Debug, Clone, Copy, Default)]
pub struct RandomSampler {
    pub seed: u64,
}

impl GoalSampler for RandomSampler {
    fn name(&self) -> &'static str {
        "random"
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
        let (movable, references) = super::movable_and_references(scene, grounded)?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let half = scene.table.size_m.map(|s| s * 0.5);
        // Keep the footprint on the table: margin = the object's horizontal radius.
        let bb = movable.mesh.aabb();
        let r = (bb.max.x - bb.min.x).max(bb.max.y - bb.min.y) * 0.5;
        let (mx, my) = ((half[0] - r).max(0.0), (half[1] - r).max(0.0));
        let pose = Pose3::from_parts(
            Vec3::new(
                rng.random_range(-mx..=mx),
                rng.random_range(-my..=my),
                PLACEMENT_CLEARANCE_M,
            ),
            Quat::from_rotation_z(rng.random_range(-std::f32::consts::PI..std::f32::consts::PI)),
        );
        let view = scene.camera.view_frame();
        let verdict = relation::evaluate(
            grounded.parsed.relation,
            &view,
            &movable.body_at(pose),
            &references,
        )?;
        let obstacles = Obstacles::new(
            &scene.table,
            &BodySpec::all_except(&scene.objects, movable.id),
        )?;
        let (penetration_m, _) =
            obstacles.penetration_m(collision_shape(movable.id, &movable.shape)?.as_ref(), &pose);
        observer.on_candidate(&Candidate {
            index: 0,
            world_from_object: pose,
            verdict: verdict.clone(),
            penetration_m,
            hidden_points: 0,
            accepted: true,
            score: None,
            nudged_from: None,
        });
        Ok(Placement {
            world_from_object: pose,
            verdict,
            candidates_tried: 1,
            nudge_m: None,
            moved_for_room: false,
        })
    }
}
