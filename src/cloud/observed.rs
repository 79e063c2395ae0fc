//! The scene as a robot sees it: one object per segmented partial cloud, its shape the convex
//! hull of the seen points and their shadow on the table (the unseen back filled in), on the
//! table the images show. Everything a sampler does at inference time (physics guidance,
//! physics-verified selection, the relation check of `--select full`, the region baseline) runs
//! on this; the judge keeps the simulator's true shapes.
//!
//! Captured frames are already observed scenes (their objects' shapes were fitted to their
//! clouds by [`crate::capture`] with [`crate::cloud::fit`]), so they pass through unchanged.
//!
//! Object frames ([`ObjectFrames`]): by default as a robot has them, from the clouds: the
//! middle of the cloud's seen footprint on the table, no rotation (a captured object's frame is
//! likewise on the table without rotation, at its cloud's mean); the model is conditioned on
//! these poses and its goal is a pose of the movable object's observed frame, which the pipeline
//! applies to the real object as the same rigid motion. The scene's own poses (a simulator's truth) are a diagnostic oracle.

use super::ObjectCloud;
use crate::assets::Shape;
use crate::geometry::{Pose3, Vec3};
use crate::scene::{Scene, SceneObject};

/// Where each observed object's frame comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ObjectFrames {
    /// The scene's object poses (a simulated scene's true initial poses: an oracle, for
    /// measuring what it is worth).
    Scene,
    /// The middle of the cloud's seen footprint on the table, axes of the table: nothing the
    /// camera cannot see.
    #[default]
    Observed,
}

impl ObjectFrames {
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectFrames::Scene => "scene",
            ObjectFrames::Observed => "observed",
        }
    }
}

/// An object whose lowest seen point is this close to the table rests on it: its hull is
/// extended down to the table (the shadow), as a robot would assume.
pub const RESTING_BELOW_M: f32 = 0.03;
/// A hull thinner than this along any axis has no volume to speak of.
pub const MIN_EXTENT_M: f32 = 0.001;

/// The convex hull of `points_world` (and, when `resting`, a four-cornered base on the table
/// z = 0 inside their shadow), in the frame `world_from_frame`. `None` when too few or too flat
/// points make no solid.
pub fn hull_from_cloud(
    world_from_frame: &Pose3,
    points_world: &[Vec3],
    resting: bool,
) -> Option<Shape> {
    if points_world.len() < 4 {
        return None;
    }
    let origin = world_from_frame.translation;
    let frame_from_world = world_from_frame.inverse();
    let mut hull_in: Vec<Vec3> = points_world.iter().map(|p| frame_from_world * *p).collect();
    if resting {
        // A four-cornered base inside the shadow, not the shadow itself: a base polygon of
        // many vertices rocks (parry keeps four of a face's vertices in a contact manifold);
        // inside it, so the base never makes the object wider than it was seen.
        let shadow: Vec<[f32; 2]> = points_world
            .iter()
            .map(|p| [p.x - origin.x, p.y - origin.y])
            .collect();
        hull_in.extend(
            crate::geometry::base_rectangle(&shadow)
                .iter()
                .map(|c| frame_from_world * Vec3::new(c[0] + origin.x, c[1] + origin.y, 0.0)),
        );
    }
    crate::cloud::fit::hull(&hull_in)
}

/// The upright column an observed object may fill: its seen hull's footprint from the hull's
/// lowest point (the table, for an object resting there: the hull holds its shadow) up to its
/// top, as a hull in the object's frame. A simulated object collides as the column of its true
/// footprint (a cylinder or box, [`crate::assets::registry`]) and a real one can be anything
/// under its seen top, so the seen hull alone (narrowing to a bottle's neck, a bowl's foot) lets
/// a goal touch what is there. `None` for a mesh without vertices or volume.
pub fn column_in_frame(mesh: &crate::geometry::Mesh, world_from_object: &Pose3) -> Option<Shape> {
    let object_from_world = world_from_object.inverse();
    let column: Vec<Vec3> = column_points_world(mesh, world_from_object)?
        .into_iter()
        .map(|p| object_from_world * p)
        .collect();
    crate::cloud::fit::hull(&column)
}

/// The points whose hull is [`column_in_frame`]'s column, in the world: each vertex at the
/// mesh's bottom and at its top. `None` for a mesh without vertices or height.
fn column_points_world(
    mesh: &crate::geometry::Mesh,
    world_from_object: &Pose3,
) -> Option<Vec<Vec3>> {
    let world: Vec<Vec3> = mesh
        .vertices
        .iter()
        .map(|v| *world_from_object * *v)
        .collect();
    let bb = crate::geometry::Aabb::from_points(world.iter().copied())?;
    let (bottom, top) = (bb.min.z, bb.max.z);
    if !(top - bottom >= MIN_EXTENT_M) {
        return None;
    }
    Some(
        world
            .iter()
            .flat_map(|p| [Vec3::new(p.x, p.y, bottom), Vec3::new(p.x, p.y, top)])
            .collect(),
    )
}

/// [`column_in_frame`] with the space the camera cannot see behind it: the column swept away
/// from `camera_world` (horizontally, through the seen middle) by the object's likely depth
/// ([`crate::cloud::hidden::likely_depth_m`]). An obstacle for guidance when the plain columns
/// left every sample inside a neighbour's unseen back. `None` as for [`column_in_frame`].
pub fn shadowed_column_in_frame(
    mesh: &crate::geometry::Mesh,
    world_from_object: &Pose3,
    camera_world: Vec3,
) -> Option<Shape> {
    let world = column_points_world(mesh, world_from_object)?;
    let bb = crate::geometry::Aabb::from_points(world.iter().copied())?;
    let away = (bb.center() - camera_world).truncate().normalize_or_zero();
    let shift = (away * crate::cloud::hidden::likely_depth_m(&bb)).extend(0.0);
    let object_from_world = world_from_object.inverse();
    let swept: Vec<Vec3> = world
        .iter()
        .flat_map(|p| [*p, *p + shift])
        .map(|p| object_from_world * p)
        .collect();
    crate::cloud::fit::hull(&swept)
}

/// The eight corners of the points' bounding box, each side at least 5 mm.
fn padded_box(points: &[Vec3]) -> Vec<Vec3> {
    let Some(bb) = crate::geometry::Aabb::from_points(points.iter().copied()) else {
        return Vec::new();
    };
    let pad = (Vec3::splat(0.005) - bb.size()).max(Vec3::ZERO) * 0.5;
    let (lo, hi) = (bb.min - pad, bb.max + pad);
    (0..8)
        .map(|i| {
            Vec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            )
        })
        .collect()
}

fn is_captured(o: &SceneObject) -> bool {
    o.asset_id.starts_with("captured/")
}

/// The observed scene of `scene` from its segmented `clouds` (world frame, as
/// [`crate::cloud::object_clouds`] returns them): the same objects (ids, names, colours,
/// frames), each with the hull of its cloud as shape and mesh; objects without a cloud (or too
/// few points for a hull) are left out, as a robot would not know them. Images, camera and
/// instructions are kept; the table is the scene's (for a captured frame the fitted one; a
/// simulated table is flat at z = 0 and as large as the rendered table top).
pub fn observed_scene(scene: &Scene, clouds: &[ObjectCloud], frames: ObjectFrames) -> Scene {
    let mut objects = Vec::with_capacity(scene.objects.len());
    for o in &scene.objects {
        if is_captured(o) {
            objects.push(o.clone());
            continue;
        }
        let Some(ObjectCloud { points, .. }) = clouds.iter().find(|c| c.id == o.id) else {
            continue;
        };
        let lowest = points.iter().map(|p| p.z).fold(f32::INFINITY, f32::min);
        let resting = lowest <= RESTING_BELOW_M;
        let world_from_object = match frames {
            ObjectFrames::Scene => o.world_from_object,
            ObjectFrames::Observed => {
                // The middle of the seen footprint, not the mean of the points: the mean leans
                // toward the camera (the front face is seen, the back is not), while the
                // footprint's extent usually spans the whole top.
                let bb = crate::geometry::Aabb::from_points(points.iter().copied());
                let c = bb
                    .map(|b| b.center())
                    .unwrap_or(o.world_from_object.translation);
                Pose3::from_translation(Vec3::new(c.x, c.y, 0.0))
            }
        };
        // A cloud too flat for a hull (a thin sliver seen edge-on) becomes its padded box.
        let Some(shape) = hull_from_cloud(&world_from_object, points, resting)
            .or_else(|| hull_from_cloud(&world_from_object, &padded_box(points), resting))
        else {
            continue;
        };
        let Ok(mesh) = shape.to_mesh() else { continue };
        objects.push(SceneObject {
            shape,
            mesh,
            world_from_object,
            asset_id: format!("observed/{}", o.asset_id),
            ..o.clone()
        });
    }
    Scene {
        objects,
        ..scene.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::yaw_pose;

    #[test]
    fn a_seen_front_face_becomes_a_solid_resting_on_the_table() {
        // The camera saw only the front face and top of a 10 cm box.
        let mut pts = Vec::new();
        for i in 0..=10 {
            for j in 0..=10 {
                let (a, b) = (i as f32 * 0.01 - 0.05, j as f32 * 0.01);
                pts.push(Vec3::new(0.3 + a, -0.05, b)); // front face, y = -0.05
                pts.push(Vec3::new(0.3 + a, -0.05 + b, 0.1)); // top
            }
        }
        let frame = yaw_pose(Vec3::new(0.3, 0.0, 0.0), 0.4);
        let shape = hull_from_cloud(&frame, &pts, true).unwrap();
        let mesh = shape.to_mesh().unwrap();
        let bb = mesh.world_aabb(&frame);
        assert!(bb.min.z.abs() < 1e-4, "rests on the table: {bb:?}");
        assert!((bb.max.z - 0.1).abs() < 1e-3);
        assert!((bb.size().x - 0.1).abs() < 2e-3, "{bb:?}");
        // Too few points: no hull.
        assert!(hull_from_cloud(&frame, &pts[..3], true).is_none());
        // Regression: a flat cloud once panicked inside parry ("no triangle found").
        let flat: Vec<Vec3> = (0..50)
            .map(|i| Vec3::new(0.3 + i as f32 * 1e-3, 0.1, 0.05))
            .collect();
        assert!(hull_from_cloud(&frame, &flat, false).is_none());
        let _ = hull_from_cloud(&frame, &flat, true);
    }

    #[test]
    fn a_column_fills_a_narrowing_hull_from_the_table_to_its_top() {
        // A seen cone-like hull: a 10 cm base narrowing to a 2 cm neck at 20 cm.
        let mut vertices_m = Vec::new();
        for i in 0..8 {
            let a = i as f32 * std::f32::consts::FRAC_PI_4;
            vertices_m.push([0.05 * a.cos(), 0.05 * a.sin(), 0.0]);
            vertices_m.push([0.01 * a.cos(), 0.01 * a.sin(), 0.2]);
        }
        let hull = crate::cloud::fit::hull(
            &vertices_m
                .iter()
                .map(|v| Vec3::from_array(*v))
                .collect::<Vec<_>>(),
        )
        .unwrap();
        let frame = Pose3::from_translation(Vec3::new(0.3, 0.1, 0.0));
        let column = column_in_frame(&hull.to_mesh().unwrap(), &frame).expect("a column");
        let bb = column.to_mesh().unwrap().world_aabb(&frame);
        assert!(
            (bb.min.z).abs() < 1e-5 && (bb.max.z - 0.2).abs() < 1e-5,
            "{bb:?}"
        );
        // As wide at the top as at the base.
        let top: Vec<Vec3> = (column.to_mesh().unwrap().vertices.into_iter())
            .filter(|v| v.z > 0.19)
            .collect();
        let r = top
            .iter()
            .map(|v| v.truncate().length())
            .fold(0.0, f32::max);
        assert!((r - 0.05).abs() < 1e-3, "{r}");
        // Regression: a column down to the table would make an object stacked on another
        // (here 5 cm up) as tall as its stack; it starts at the object's own bottom.
        let stacked = Pose3::from_translation(Vec3::new(0.3, 0.1, 0.05));
        let column = column_in_frame(&hull.to_mesh().unwrap(), &stacked).expect("a column");
        let bb = column.to_mesh().unwrap().world_aabb(&stacked);
        assert!(
            (bb.min.z - 0.05).abs() < 1e-5 && (bb.max.z - 0.25).abs() < 1e-5,
            "{bb:?}"
        );
    }

    #[test]
    fn a_shadowed_column_reaches_away_from_the_camera_by_the_likely_depth() {
        // A 6 cm seen box at x = 0.4 seen from a camera at the origin (1 m up): the shadow
        // runs along +x only, as far as the box is wide.
        let seen = Shape::Box {
            size_m: [0.06, 0.06, 0.1],
        };
        let mesh = seen.to_mesh().unwrap();
        let frame = Pose3::from_translation(Vec3::new(0.4, 0.0, 0.05));
        let camera = Vec3::new(0.0, 0.0, 1.0);
        let plain = column_in_frame(&mesh, &frame).unwrap().to_mesh().unwrap();
        let shadowed = shadowed_column_in_frame(&mesh, &frame, camera)
            .unwrap()
            .to_mesh()
            .unwrap();
        let (a, b) = (plain.world_aabb(&frame), shadowed.world_aabb(&frame));
        assert!((b.max.x - (a.max.x + 0.06)).abs() < 1e-4, "{a:?} {b:?}");
        assert!((b.min.x - a.min.x).abs() < 1e-4 && (b.min.y - a.min.y).abs() < 1e-4);
        assert!((b.max.y - a.max.y).abs() < 1e-4 && (b.max.z - a.max.z).abs() < 1e-4);
        // A camera straight above leaves nothing hidden behind: the plain column.
        let above = Vec3::new(0.4, 0.0, 1.0);
        let c = shadowed_column_in_frame(&mesh, &frame, above)
            .unwrap()
            .to_mesh()
            .unwrap();
        let c = c.world_aabb(&frame);
        assert!((c.max.x - a.max.x).abs() < 1e-4, "{c:?}");
    }
}
