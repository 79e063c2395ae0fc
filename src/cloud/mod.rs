//! Segmented partial point clouds: back-project the depth inside each instance mask into the
//! table frame, then farthest-point sample to a fixed count. The same code serves simulated and
//! captured scenes.

/// Shapes fitted to observed clouds (what a robot knows of an object's geometry).
pub mod fit;
/// Where the depth image says a point is hidden inside an object's unseen back.
pub mod hidden;
/// The scene a robot observes: objects as fitted to their segmented clouds.
pub mod observed;

use crate::geometry::Vec3;
use crate::scene::{Camera, Images, Intrinsics};

/// One object's segmented cloud and its role in the grounded command: what a sampler (and the
/// model) gets per object.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectCloud {
    /// The scene object's id (its instance-mask value).
    pub id: u16,
    pub role: crate::language::Role,
    /// World (table) frame, metres.
    pub points: Vec<Vec3>,
}

impl ObjectCloud {
    /// Each `(id, points)` of [`object_clouds`] with its role in `grounded`.
    pub fn with_roles(
        clouds: Vec<(u16, Vec<Vec3>)>,
        grounded: &crate::language::GroundedCommand,
    ) -> Vec<ObjectCloud> {
        clouds
            .into_iter()
            .map(|(id, points)| ObjectCloud {
                id,
                role: crate::language::Role::of(id, grounded),
                points,
            })
            .collect()
    }
}

/// Points per object cloud the model and the recording use.
pub const DEFAULT_POINTS_PER_OBJECT: usize = 512;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CloudError {
    #[error("the scene has no images; render or import them first")]
    NoImages,
    #[error("the scene has no instance mask, so objects cannot be segmented")]
    NoMask,
    #[error("object {0} has no valid depth pixels in the mask (it is hidden or out of view)")]
    NotVisible(u16),
    #[error("depth image holds {0} values, the camera expects {1}")]
    SizeMismatch(usize, usize),
}

/// Points of one mask, in the world (table) frame. Invalid depth (0, NaN, inf) is skipped.
pub fn back_project(camera: &Camera, images: &Images, id: u16) -> Result<Vec<Vec3>, CloudError> {
    let mask = images.instance_mask.as_ref().ok_or(CloudError::NoMask)?;
    let k = &camera.intrinsics;
    let n = (k.width * k.height) as usize;
    if images.depth_m.len() != n || mask.len() != n {
        return Err(CloudError::SizeMismatch(images.depth_m.len(), n));
    }
    let points: Vec<Vec3> = depth_points(k, &images.depth_m)
        .filter(|(i, _)| mask[*i] == id)
        .map(|(_, point_in_camera)| camera.world_from_camera.transform_point(point_in_camera))
        .collect();
    if points.is_empty() {
        return Err(CloudError::NotVisible(id));
    }
    Ok(points)
}

/// Every pixel with valid depth (finite, > 0) as (pixel index, point in the camera frame).
/// Callers check that `depth_m` matches the intrinsics' size.
pub fn depth_points<'a>(
    k: &'a Intrinsics,
    depth_m: &'a [f32],
) -> impl Iterator<Item = (usize, Vec3)> + 'a {
    depth_m
        .iter()
        .enumerate()
        .filter(|(_, d)| d.is_finite() && **d > 0.0)
        .map(|(i, &d)| (i, k.ray_through_pixel(i) * d))
}

/// Farthest-point sampling to exactly `count` points, deterministic: it starts from the point
/// nearest the centroid. With fewer input points than `count`, the sequence repeats.
pub fn farthest_point_sample(points: &[Vec3], count: usize) -> Vec<Vec3> {
    if points.is_empty() || count == 0 {
        return Vec::new();
    }
    let centroid = points.iter().copied().sum::<Vec3>() / points.len() as f32;
    let start = points
        .iter()
        .enumerate()
        .min_by(|a, b| {
            a.1.distance_squared(centroid)
                .total_cmp(&b.1.distance_squared(centroid))
        })
        .map(|(i, _)| i)
        .unwrap_or(0);
    let take = count.min(points.len());
    let mut chosen = Vec::with_capacity(count);
    let mut nearest = vec![f32::INFINITY; points.len()];
    let mut current = start;
    for _ in 0..take {
        chosen.push(points[current]);
        let p = points[current];
        let mut far = (0usize, -1.0f32);
        for (i, q) in points.iter().enumerate() {
            let d = nearest[i].min(q.distance_squared(p));
            nearest[i] = d;
            if d > far.1 {
                far = (i, d);
            }
        }
        current = far.0;
    }
    for i in 0..count - take {
        chosen.push(chosen[i % take]);
    }
    chosen
}

/// The sampled cloud of every listed object.
pub fn object_clouds(
    camera: &Camera,
    images: Option<&Images>,
    ids: &[u16],
    count: usize,
) -> Result<Vec<(u16, Vec<Vec3>)>, CloudError> {
    let images = images.ok_or(CloudError::NoImages)?;
    ids.iter()
        .map(|&id| {
            Ok((
                id,
                farthest_point_sample(&back_project(camera, images, id)?, count),
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Pose3, Quat};
    use crate::scene::Intrinsics;

    #[test]
    fn back_projection_inverts_projection() {
        let k = Intrinsics {
            width: 4,
            height: 2,
            fx: 2.0,
            fy: 2.0,
            cx: 2.0,
            cy: 1.0,
        };
        // Camera 1 m above the origin looking down (optical z = world -z).
        let cam = Camera {
            intrinsics: k,
            world_from_camera: Pose3::from_parts(
                Vec3::new(0.0, 0.0, 1.0),
                Quat::from_rotation_x(std::f32::consts::PI),
            ),
        };
        let mut mask = vec![0u16; 8];
        mask[5] = 7; // u = 1, v = 1
        let images = Images {
            width: 4,
            height: 2,
            color_rgb: vec![0; 24],
            depth_m: vec![0.5; 8],
            instance_mask: Some(mask),
        };
        let pts = back_project(&cam, &images, 7).unwrap();
        assert_eq!(pts.len(), 1);
        // Pixel centre (1.5, 1.5): x_cam = (1.5-2)/2*0.5 = -0.125, y_cam = 0.125, z_cam = 0.5.
        // Rotation by pi about x: (x, y, z) -> (x, -y, -z); plus the camera's height.
        assert!(
            (pts[0] - Vec3::new(-0.125, -0.125, 0.5)).length() < 1e-6,
            "{:?}",
            pts[0]
        );
    }

    #[test]
    fn invalid_depth_is_skipped_and_empty_masks_are_errors() {
        let k = Intrinsics {
            width: 2,
            height: 1,
            fx: 1.0,
            fy: 1.0,
            cx: 1.0,
            cy: 0.5,
        };
        let cam = Camera {
            intrinsics: k,
            world_from_camera: Pose3::IDENTITY,
        };
        let images = Images {
            width: 2,
            height: 1,
            color_rgb: vec![0; 6],
            depth_m: vec![f32::NAN, 0.0],
            instance_mask: Some(vec![1, 1]),
        };
        assert_eq!(
            back_project(&cam, &images, 1),
            Err(CloudError::NotVisible(1))
        );
        let no_mask = Images {
            instance_mask: None,
            ..images
        };
        assert_eq!(back_project(&cam, &no_mask, 1), Err(CloudError::NoMask));
    }

    #[test]
    fn fps_spreads_points_and_pads_to_count() {
        let line: Vec<Vec3> = (0..=10).map(|i| Vec3::new(i as f32, 0.0, 0.0)).collect();
        let s = farthest_point_sample(&line, 3);
        // Starts at the middle, then the two ends.
        assert_eq!(
            s,
            vec![
                Vec3::new(5.0, 0.0, 0.0),
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(10.0, 0.0, 0.0)
            ]
        );
        let padded = farthest_point_sample(&line[..2], 5);
        assert_eq!(padded.len(), 5);
        assert_eq!(farthest_point_sample(&line, 3), s, "deterministic");
    }
}
