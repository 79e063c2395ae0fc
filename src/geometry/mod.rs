//! Geometry shared by every stage: poses and the 9-D pose vector, triangle meshes and
//! the procedural shapes, bounding boxes and footprints.
//!
//! Conventions (used everywhere in the crate): the table frame is the world, z up, origin on
//! the table surface; metres and radians; a pose named `world_from_object` maps points in the
//! object's frame into the world, so `world_from_object * point_in_object` reads right.
//! Object frames have their origin at the centre of the object's base, so an upright object
//! resting on the table has translation z = 0.

pub mod fit;
mod mesh;
mod pose;
pub mod support;

pub use mesh::{Aabb, Mesh, Shape, ShapeError};
pub use pose::{
    gram_schmidt, pose9_from_pose, pose_from_pose9, pose_from_xyzw, pose_to_xyzw, yaw_pose,
    Pose9Error, PoseJson,
};

/// Re-exported math types: rapier and parry use glam (through glamx), so the crate does too.
pub use glamx::{Pose3, Quat, Vec2, Vec3};

/// The 2-D convex hull (counter-clockwise, Andrew's monotone chain).
pub fn convex_hull_2d(points: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let mut p: Vec<[f32; 2]> = points.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: [f32; 2], a: [f32; 2], b: [f32; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f32; 2]> = Vec::with_capacity(p.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f32; 2]>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}
