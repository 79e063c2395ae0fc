//! Geometry shared by every stage: poses and the 9-D pose vector, triangle meshes and
//! the procedural shapes, bounding boxes and footprints.
//!
//! Conventions (used everywhere in the crate): the table frame is the world, z up, origin on
//! the table surface; metres and radians; a pose named `world_from_object` maps points in the
//! object's frame into the world, so `world_from_object * point_in_object` reads right.
//! Object frames have their origin at the centre of the object's base, so an upright object
//! resting on the table has translation z = 0.

mod mesh;
mod pose;

pub use mesh::{Aabb, Mesh, Shape, ShapeError};
pub use pose::{
    gram_schmidt, pose9_from_pose, pose_from_pose9, pose_from_xyzw, pose_to_xyzw, yaw_pose,
    Pose9Error, PoseJson,
};

/// Re-exported math types: rapier and parry use glam (through glamx), so the crate does too.
pub use glamx::{Pose3, Quat, Vec2, Vec3};
