//! What the depth image says of a point in the world: whether it lies hidden just behind an
//! object's seen surface, where that object's unseen back probably is. The observed hulls
//! ([`crate::cloud::observed`]) end where the camera stopped seeing, so a goal checked against
//! them alone can sit inside a neighbour's back (eight physics-verified samples collided in 96 of
//! 1,200 instances on the observed hulls and in none on the simulator's shapes, 2026-12-15).
//! Physics-verified selection prefers a candidate with no point of its column hidden so
//! ([`crate::sampler::diffusion`]).
//!
//! The test uses only what a robot has: the camera, the depth image, the instance masks and the
//! observed objects' hulls. A point is *hidden inside* object `o` when the pixel it projects to
//! shows `o`, the point is farther along the view than that surface by more than
//! [`HIDDEN_MARGIN_M`] and by less than `o`'s likely depth (as deep as its seen footprint is
//! wide, the capture fit's extrusion rule), and not above `o`'s seen top. Everything else (seen
//! free space, the table, the placed object's own pixels, out of view) is not.

use crate::geometry::{Pose3, Vec3};
use crate::scene::{Camera, Scene};

/// How far behind a seen surface a point must be to count as hidden (depth noise and the
/// contact of a goal resting on the surface it touches).
pub const HIDDEN_MARGIN_M: f32 = 0.01;
/// Bounds of an object's likely depth behind its seen surface.
pub const HIDDEN_DEPTH_M: std::ops::RangeInclusive<f32> = 0.02..=0.25;

/// How deep an observed object probably is behind its seen surface, from the world bounds of
/// what was seen: as deep as its seen footprint is wide, within [`HIDDEN_DEPTH_M`].
pub fn likely_depth_m(seen_world: &crate::geometry::Aabb) -> f32 {
    let wide = seen_world.size().x.max(seen_world.size().y);
    wide.clamp(*HIDDEN_DEPTH_M.start(), *HIDDEN_DEPTH_M.end())
}

/// One observed object's likely extent behind what was seen of it.
#[derive(Debug, Clone, Copy)]
struct Extent {
    id: u16,
    depth_m: f32,
    top_z_m: f32,
}

/// The depth image, masks and camera of a scene, and each observed object's likely extent
/// behind its seen surface.
pub struct DepthView<'a> {
    camera: &'a Camera,
    depth_m: &'a [f32],
    mask: &'a [u16],
    /// The object whose own pixels say nothing (the movable: it is the one being placed).
    ignore: u16,
    extents: Vec<Extent>,
}

impl<'a> DepthView<'a> {
    /// The view of an observed `scene` (its objects' shapes are their seen hulls), ignoring the
    /// pixels of object `ignore`. `None` when the scene has no images, no mask, or a depth
    /// image of another size than the camera's.
    pub fn new(scene: &'a Scene, ignore: u16) -> Option<Self> {
        let images = scene.images.as_ref()?;
        let mask = images.instance_mask.as_ref()?;
        let k = &scene.camera.intrinsics;
        let n = (k.width as usize) * (k.height as usize);
        if images.depth_m.len() != n || mask.len() != n {
            return None;
        }
        let extents = scene
            .objects
            .iter()
            .filter(|o| o.id != ignore)
            .map(|o| {
                let bb = o.mesh.world_aabb(&o.world_from_object);
                Extent {
                    id: o.id,
                    depth_m: likely_depth_m(&bb),
                    top_z_m: bb.max.z,
                }
            })
            .collect();
        Some(DepthView {
            camera: &scene.camera,
            depth_m: &images.depth_m,
            mask,
            ignore,
            extents,
        })
    }

    /// The object whose unseen back `point_world` is probably inside (see the module's rule).
    pub fn hidden_inside(&self, point_world: Vec3) -> Option<u16> {
        let k = &self.camera.intrinsics;
        let p = self.camera.world_from_camera.inverse() * point_world;
        if !(p.z > 0.0) {
            return None;
        }
        let pixel = k.project(p);
        let (u, v) = (pixel.x, pixel.y);
        if !(u >= 0.0 && v >= 0.0 && u < k.width as f32 && v < k.height as f32) {
            return None;
        }
        let index = (v as usize) * (k.width as usize) + u as usize;
        let (seen_m, id) = (*self.depth_m.get(index)?, *self.mask.get(index)?);
        if id == 0 || id == self.ignore || !(seen_m.is_finite() && seen_m > 0.0) {
            return None;
        }
        let extent = self.extents.iter().find(|e| e.id == id)?;
        let behind_m = p.z - seen_m;
        (behind_m > HIDDEN_MARGIN_M
            && behind_m < extent.depth_m
            && point_world.z <= extent.top_z_m + HIDDEN_MARGIN_M)
            .then_some(id)
    }

    /// How many of `points_in_object` (the placed object's frame) are hidden inside another
    /// object when the object is at `world_from_object`.
    pub fn hidden_points(&self, world_from_object: &Pose3, points_in_object: &[Vec3]) -> usize {
        points_in_object
            .iter()
            .filter(|p| self.hidden_inside(*world_from_object * **p).is_some())
            .count()
    }
}

/// Points that stand for a solid in the hidden-space test: its mesh's vertices and the centroids
/// of its triangles (so a large face is not tested at its corners only).
pub fn probe_points(mesh: &crate::geometry::Mesh) -> Vec<Vec3> {
    let centroids = mesh.triangles.iter().filter_map(|t| {
        let v = |i: u32| mesh.vertices.get(i as usize).copied();
        Some((v(t[0])? + v(t[1])? + v(t[2])?) / 3.0)
    });
    mesh.vertices.iter().copied().chain(centroids).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Quat;
    use crate::scene::{Images, Intrinsics};

    /// A camera 1 m above the origin looking straight down, 20 x 20 pixels of 1 cm at the
    /// table; object 3 is a 10 cm block whose top (z = 0.1) fills the middle 10 x 10 pixels.
    fn scene_with_block() -> Scene {
        let k = Intrinsics {
            width: 20,
            height: 20,
            fx: 100.0,
            fy: 100.0,
            cx: 10.0,
            cy: 10.0,
        };
        let camera = Camera {
            intrinsics: k,
            world_from_camera: Pose3::from_parts(
                Vec3::new(0.0, 0.0, 1.0),
                Quat::from_rotation_x(std::f32::consts::PI),
            ),
        };
        let mut depth_m = vec![1.0; 400];
        let mut mask = vec![0u16; 400];
        for v in 5..15 {
            for u in 5..15 {
                depth_m[v * 20 + u] = 0.9;
                mask[v * 20 + u] = 3;
            }
        }
        let mut scene =
            crate::sim::generate(&crate::sim::SceneConfig::default().seed(0)).expect("a scene");
        scene.camera = camera;
        scene.images = Some(Images {
            width: 20,
            height: 20,
            color_rgb: vec![0; 1200],
            depth_m,
            instance_mask: Some(mask),
        });
        // Only the block's seen top: a 10 x 10 cm slab 1 mm thick at z = 0.1.
        let top = crate::assets::Shape::Box {
            size_m: [0.1, 0.1, 0.001],
        };
        let block = scene.objects[0].clone();
        scene.objects = vec![crate::scene::SceneObject {
            id: 3,
            mesh: top.to_mesh().unwrap(),
            shape: top,
            world_from_object: Pose3::from_translation(Vec3::new(0.0, 0.0, 0.1)),
            ..block
        }];
        scene
    }

    #[test]
    fn a_point_just_behind_a_seen_top_is_inside_that_object() {
        let scene = scene_with_block();
        let view = DepthView::new(&scene, 99).expect("a view");
        // Inside the block, under its seen top: hidden inside object 3.
        assert_eq!(view.hidden_inside(Vec3::new(0.0, 0.0, 0.05)), Some(3));
        // Resting on the top (within the margin), above it, beside it on the table, and far
        // below it (deeper than the block is wide): not.
        assert_eq!(view.hidden_inside(Vec3::new(0.0, 0.0, 0.095)), None);
        assert_eq!(view.hidden_inside(Vec3::new(0.0, 0.0, 0.2)), None);
        assert_eq!(view.hidden_inside(Vec3::new(0.08, 0.08, 0.02)), None);
        assert_eq!(view.hidden_inside(Vec3::new(0.0, 0.0, -0.3)), None);
        // Out of view or behind the camera.
        assert_eq!(view.hidden_inside(Vec3::new(5.0, 0.0, 0.05)), None);
        assert_eq!(view.hidden_inside(Vec3::new(0.0, 0.0, 2.0)), None);
        // The placed object's own pixels say nothing.
        let own = DepthView::new(&scene, 3).expect("a view");
        assert_eq!(own.hidden_inside(Vec3::new(0.0, 0.0, 0.05)), None);
    }

    #[test]
    fn hidden_points_counts_a_placed_solid_inside_the_block() {
        let scene = scene_with_block();
        let view = DepthView::new(&scene, 99).expect("a view");
        let cube = crate::assets::Shape::Box {
            size_m: [0.04, 0.04, 0.04],
        }
        .to_mesh()
        .unwrap();
        let probes = probe_points(&cube);
        assert!(probes.len() > cube.vertices.len());
        let inside = Pose3::from_translation(Vec3::new(0.0, 0.0, 0.03));
        let on_table_beside = Pose3::from_translation(Vec3::new(0.0, 0.08, 0.0));
        assert_eq!(view.hidden_points(&inside, &probes), probes.len());
        assert_eq!(view.hidden_points(&on_table_beside, &probes), 0);
    }

    #[test]
    fn no_view_without_a_mask_or_with_a_depth_image_of_another_size() {
        let mut scene = scene_with_block();
        if let Some(images) = scene.images.as_mut() {
            images.depth_m.pop();
        }
        assert!(DepthView::new(&scene, 99).is_none());
        let mut scene = scene_with_block();
        if let Some(images) = scene.images.as_mut() {
            images.instance_mask = None;
        }
        assert!(DepthView::new(&scene, 99).is_none());
    }
}
