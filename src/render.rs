//! Ray-cast rendering of a simulated scene from its pinhole camera: RGB (object colours with
//! Lambertian shading), metric z-depth and the instance mask — what a robot's RGB-D camera and
//! a perfect segmenter would give. Pixel (u, v) is sampled at its centre (u + 0.5, v + 0.5),
//! the convention `cloud` back-projects with.

use crate::geometry::{Pose3, Vec3};
use crate::scene::{Camera, Images, SceneObject, Table};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::{Cuboid, TriMesh};

/// Table top thickness used for rendering and physics.
pub const TABLE_THICKNESS_M: f32 = 0.04;
const BACKGROUND_RGB: [f32; 3] = [92.0, 96.0, 104.0];
const AMBIENT: f32 = 0.35;
const MAX_RANGE_M: f32 = 20.0;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("object {0}'s mesh cannot be ray cast: {1}")]
    BadMesh(u16, String),
}

struct Target {
    id: u16,
    rgb: [f32; 3],
    shape: TriMesh,
    world_from_object: Pose3,
    aabb: parry3d::bounding_volume::Aabb,
}

/// A scene prepared for rendering (meshes turned into ray-cast structures once).
pub struct Renderer {
    targets: Vec<Target>,
    table: Cuboid,
    table_pose: Pose3,
    table_rgb: [f32; 3],
    light_dir: Vec3,
}

impl Renderer {
    pub fn new(table: &Table, objects: &[SceneObject]) -> Result<Renderer, RenderError> {
        let targets = objects
            .iter()
            .map(|o| {
                let shape = TriMesh::new(o.mesh.vertices.clone(), o.mesh.triangles.clone())
                    .map_err(|e| RenderError::BadMesh(o.id, e.to_string()))?;
                let aabb = parry3d::shape::Shape::compute_aabb(&shape, &o.world_from_object);
                Ok(Target {
                    id: o.id,
                    rgb: o.color_rgb.map(f32::from),
                    shape,
                    world_from_object: o.world_from_object,
                    aabb,
                })
            })
            .collect::<Result<Vec<_>, RenderError>>()?;
        Ok(Renderer {
            targets,
            table: Cuboid::new(Vec3::new(
                table.size_m[0] / 2.0,
                table.size_m[1] / 2.0,
                TABLE_THICKNESS_M / 2.0,
            )),
            table_pose: Pose3::from_translation(Vec3::new(0.0, 0.0, -TABLE_THICKNESS_M / 2.0)),
            table_rgb: table.color_rgb.map(f32::from),
            light_dir: Vec3::new(0.3, -0.4, 1.0).normalize(),
        })
    }

    /// Renders colour, depth and mask.
    pub fn render(&self, camera: &Camera) -> Images {
        let k = &camera.intrinsics;
        let n = (k.width * k.height) as usize;
        let mut color_rgb = Vec::with_capacity(n * 3);
        let mut depth_m = Vec::with_capacity(n);
        let mut mask = Vec::with_capacity(n);
        let origin = camera.world_from_camera.translation;
        for index in 0..n {
            let dir = camera.world_from_camera.rotation * k.ray_through_pixel(index);
            // The camera-frame ray has z = 1, so the hit's time of impact is its z-depth.
            let (rgb, depth, id) = self.shade(&Ray::new(origin, dir));
            color_rgb.extend(rgb.map(|c| c.round().clamp(0.0, 255.0) as u8));
            depth_m.push(depth);
            mask.push(id);
        }
        Images {
            width: k.width,
            height: k.height,
            color_rgb,
            depth_m,
            instance_mask: Some(mask),
        }
    }

    fn shade(&self, ray: &Ray) -> ([f32; 3], f32, u16) {
        let mut best: Option<(f32, Vec3, [f32; 3], u16)> = None;
        if let Some(hit) =
            self.table
                .cast_ray_and_get_normal(&self.table_pose, ray, MAX_RANGE_M, true)
        {
            best = Some((hit.time_of_impact, hit.normal, self.table_rgb, 0));
        }
        for t in &self.targets {
            let limit = best.map_or(MAX_RANGE_M, |b| b.0);
            if t.aabb.cast_local_ray(ray, limit, true).is_none() {
                continue;
            }
            if let Some(hit) =
                t.shape
                    .cast_ray_and_get_normal(&t.world_from_object, ray, limit, false)
            {
                if hit.time_of_impact < limit {
                    best = Some((hit.time_of_impact, hit.normal, t.rgb, t.id));
                }
            }
        }
        match best {
            None => (BACKGROUND_RGB, f32::NAN, 0),
            Some((toi, normal, rgb, id)) => {
                // Inner walls (a bowl's inside) face away from the ray: light their visible side.
                let n = if normal.dot(ray.dir) > 0.0 {
                    -normal
                } else {
                    normal
                };
                let lambert = AMBIENT + (1.0 - AMBIENT) * n.dot(self.light_dir).max(0.0);
                (rgb.map(|c| c * lambert), toi, id)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Shape;
    use crate::scene::Intrinsics;

    #[test]
    fn top_down_view_sees_box_at_correct_depth() {
        let shape = Shape::Box {
            size_m: [0.1, 0.1, 0.1],
        };
        let obj = SceneObject {
            id: 3,
            asset_id: "proc/box".into(),
            label: "box".into(),
            category: "box".into(),
            synonyms: vec![],
            color_name: "red".into(),
            color_rgb: [200, 40, 40],
            mesh: shape.to_mesh().unwrap(),
            shape,
            world_from_object: Pose3::IDENTITY,
            fixed: false,
        };
        let table = Table {
            size_m: [3.0, 3.0],
            color_rgb: [180, 150, 110],
        };
        let k = Intrinsics::from_fov(32, 32, 60f32.to_radians());
        let cam = Camera::looking_at(k, Vec3::new(0.0, -0.001, 1.0), Vec3::ZERO);
        let img = Renderer::new(&table, &[obj]).unwrap().render(&cam);
        let centre = (16 * 32 + 16) as usize;
        assert_eq!(img.instance_mask.as_ref().unwrap()[centre], 3);
        assert!(
            (img.depth_m[centre] - 0.9).abs() < 1e-3,
            "{}",
            img.depth_m[centre]
        );
        // A corner pixel sees the table at ~1 m along its ray's z.
        assert_eq!(img.instance_mask.as_ref().unwrap()[0], 0);
        assert!((img.depth_m[0] - 1.0).abs() < 1e-2);
        assert!(img.color_rgb[centre * 3] > img.color_rgb[centre * 3 + 1]);
    }
}
