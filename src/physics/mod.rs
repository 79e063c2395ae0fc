//! Physics: a rapier world built from a scene, settling, and the physical-realism verdict of a
//! placement (the paper's "stable, collision-free, others not displaced").
//!
//! Objects are dynamic rigid bodies (colliders from [`collision_shape`]); the table is a fixed box
//! whose top is z = 0. Each simulation step is reported to a [`SettleObserver`], so the recording
//! can show the whole trajectory while evaluation runs the same code with no observer.

mod realism;
mod world;

pub use realism::{check_placement, Clearance, Obstacles, RealismReport, RealismThresholds};
pub use world::{
    collision_mesh, collision_shape, BodySpec, PhysicsError, SettleConfig, SettleOutcome, World,
};

use crate::geometry::{Pose3, Vec3};

/// One body's state at one simulation step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    pub id: u16,
    pub pose: Pose3,
    pub linvel_mps: Vec3,
    pub angvel_radps: Vec3,
}

/// Receives every simulation step of a settle.
pub trait SettleObserver {
    fn on_step(&mut self, step: usize, sim_time_secs: f32, states: &[BodyState]);
}

/// No observer: evaluation and data generation.
impl SettleObserver for () {
    fn on_step(&mut self, _: usize, _: f32, _: &[BodyState]) {}
}

/// Keeps the whole trajectory in memory.
#[derive(Debug, Default, Clone)]
pub struct TrajectoryRecorder {
    pub times_secs: Vec<f32>,
    pub states: Vec<Vec<BodyState>>,
}

impl SettleObserver for TrajectoryRecorder {
    fn on_step(&mut self, _step: usize, sim_time_secs: f32, states: &[BodyState]) {
        self.times_secs.push(sim_time_secs);
        self.states.push(states.to_vec());
    }
}
