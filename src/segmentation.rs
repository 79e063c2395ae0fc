//! Table and object segmentation of a depth image without ground truth (for captured scenes):
//! the dominant support plane by RANSAC with least-squares refinement, the table frame it
//! defines, and Euclidean clustering of the points above it on a voxel grid.
//!
//! Everything here works in the camera's optical frame (x right, y down, z forward), because a
//! captured frame has no known table pose: the plane *defines* the table frame.

use crate::geometry::{Pose3, Quat, Vec3};
use crate::scene::Intrinsics;
use rand::{Rng, SeedableRng};
use std::collections::{HashMap, VecDeque};

/// RANSAC inlier distance to the plane.
pub const PLANE_INLIER_M: f32 = 0.006;
const RANSAC_ITERATIONS: usize = 300;
/// Points closer than this above the plane belong to the table, not to objects.
pub const ABOVE_TABLE_M: f32 = 0.008;
/// Voxel size of the clustering grid; neighbouring occupied voxels join one cluster.
pub const CLUSTER_VOXEL_M: f32 = 0.01;
/// Clusters with fewer points are noise.
pub const MIN_CLUSTER_POINTS: usize = 30;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SegmentError {
    #[error("the depth image has only {0} valid pixels: too few to find a table")]
    TooFewPoints(usize),
    #[error("no plane holds enough points ({0} inliers): is a table in view?")]
    NoPlane(usize),
    #[error("depth image holds {0} values, the intrinsics say {1}")]
    SizeMismatch(usize, usize),
}

/// A plane `normal · p = offset`, with `normal` pointing towards the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub normal: Vec3,
    pub offset: f32,
    pub inliers: usize,
}

impl Plane {
    pub fn height(&self, p: Vec3) -> f32 {
        self.normal.dot(p) - self.offset
    }
}

/// A cluster of points above the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Cluster {
    pub points: Vec<Vec3>,
    /// The pixel of each point (empty when the points came without pixels).
    pub pixels: Vec<usize>,
    pub centroid: Vec3,
}

/// A rough shape class from a cluster's extents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeClass {
    /// Under 3 cm tall: plates, trays, books lying down.
    Flat,
    /// Taller than 1.5 times its widest footprint side: bottles, cans standing.
    Tall,
    Compact,
}

/// What a cluster looks like: the words grounding can match.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterDescription {
    pub color_name: &'static str,
    /// Footprint extents along the table frame's x and y, and height above the table.
    pub size_m: [f32; 3],
    pub shape: ShapeClass,
}

/// Back-projects valid depth (finite, > 0) into the camera frame (pixel centres).
pub fn camera_points(k: &Intrinsics, depth_m: &[f32]) -> Result<Vec<Vec3>, SegmentError> {
    Ok(camera_points_with_pixels(k, depth_m)?
        .into_iter()
        .map(|(p, _)| p)
        .collect())
}

/// [`camera_points`], each with the index of its pixel (for colours).
pub fn camera_points_with_pixels(
    k: &Intrinsics,
    depth_m: &[f32],
) -> Result<Vec<(Vec3, usize)>, SegmentError> {
    let n = (k.width * k.height) as usize;
    if depth_m.len() != n {
        return Err(SegmentError::SizeMismatch(depth_m.len(), n));
    }
    Ok(crate::cloud::depth_points(k, depth_m)
        .map(|(i, p)| (p, i))
        .collect())
}

/// The dominant plane: RANSAC (seeded), then a least-squares fit to its inliers.
pub fn fit_plane(points: &[Vec3], seed: u64) -> Result<Plane, SegmentError> {
    if points.len() < 3 {
        return Err(SegmentError::TooFewPoints(points.len()));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(usize, Vec3, f32)> = None;
    for _ in 0..RANSAC_ITERATIONS {
        let [a, b, c] = [0; 3].map(|_| points[rng.random_range(0..points.len())]);
        let n = (b - a).cross(c - a);
        if n.length() < 1e-9 {
            continue;
        }
        let n = n.normalize();
        let d = n.dot(a);
        let count = points
            .iter()
            .filter(|p| (n.dot(**p) - d).abs() < PLANE_INLIER_M)
            .count();
        if best.is_none_or(|(c, _, _)| count > c) {
            best = Some((count, n, d));
        }
    }
    let (count, n, d) = best.ok_or(SegmentError::NoPlane(0))?;
    if count < points.len() / 10 || count < 50 {
        return Err(SegmentError::NoPlane(count));
    }
    // Least squares: the normal is the covariance's eigenvector of the smallest eigenvalue.
    let inliers: Vec<Vec3> = points
        .iter()
        .copied()
        .filter(|p| (n.dot(*p) - d).abs() < PLANE_INLIER_M)
        .collect();
    let centroid = inliers.iter().copied().sum::<Vec3>() / inliers.len() as f32;
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    for p in &inliers {
        let q = (*p - centroid).as_dvec3();
        let v = nalgebra::Vector3::new(q.x, q.y, q.z);
        cov += v * v.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(cov);
    let (i_min, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |acc, (i, &v)| if v < acc.1 { (i, v) } else { acc },
        );
    let e = eig.eigenvectors.column(i_min);
    let mut normal = Vec3::new(e[0] as f32, e[1] as f32, e[2] as f32).normalize();
    // Towards the camera (the origin of the camera frame).
    if normal.dot(-centroid) < 0.0 {
        normal = -normal;
    }
    Ok(Plane {
        normal,
        offset: normal.dot(centroid),
        inliers: inliers.len(),
    })
}

/// The table frame a plane defines, as `camera_from_table`: z along the plane normal, x along
/// the camera's x projected on the plane, origin where the optical axis meets the plane.
pub fn camera_from_table(plane: &Plane) -> Pose3 {
    let z = plane.normal;
    let x = (Vec3::X - z * z.dot(Vec3::X)).normalize();
    let y = z.cross(x);
    // Optical axis (0, 0, s): n·(0,0,s) = offset.
    let s = if plane.normal.z.abs() > 1e-6 {
        plane.offset / plane.normal.z
    } else {
        0.0
    };
    Pose3::from_parts(
        Vec3::new(0.0, 0.0, s),
        Quat::from_mat3(&glamx::Mat3::from_cols(x, y, z)).normalize(),
    )
}

/// Clusters of the points more than [`ABOVE_TABLE_M`] above the plane, largest first.
pub fn cluster_above(points: &[Vec3], plane: &Plane) -> Vec<Cluster> {
    let with: Vec<(Vec3, usize)> = points.iter().map(|p| (*p, usize::MAX)).collect();
    let mut clusters = cluster_above_with_pixels(&with, plane);
    for c in &mut clusters {
        c.pixels.clear();
    }
    clusters
}

/// [`cluster_above`] for points that carry their pixel index.
pub fn cluster_above_with_pixels(points: &[(Vec3, usize)], plane: &Plane) -> Vec<Cluster> {
    let key = |p: Vec3| {
        (
            (p.x / CLUSTER_VOXEL_M).floor() as i32,
            (p.y / CLUSTER_VOXEL_M).floor() as i32,
            (p.z / CLUSTER_VOXEL_M).floor() as i32,
        )
    };
    let mut voxels: HashMap<(i32, i32, i32), Vec<(Vec3, usize)>> = HashMap::new();
    for &(p, px) in points
        .iter()
        .filter(|(p, _)| plane.height(*p) > ABOVE_TABLE_M)
    {
        voxels.entry(key(p)).or_default().push((p, px));
    }
    let mut seen: HashMap<(i32, i32, i32), ()> = HashMap::new();
    let mut keys: Vec<_> = voxels.keys().copied().collect();
    keys.sort(); // deterministic cluster order before sorting by size
    let mut clusters = Vec::new();
    for start in keys {
        if seen.contains_key(&start) {
            continue;
        }
        seen.insert(start, ());
        let mut queue = VecDeque::from([start]);
        let mut pts = Vec::new();
        let mut pixels = Vec::new();
        while let Some(v) = queue.pop_front() {
            for &(p, px) in &voxels[&v] {
                pts.push(p);
                pixels.push(px);
            }
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let n = (v.0 + dx, v.1 + dy, v.2 + dz);
                        if voxels.contains_key(&n) && seen.insert(n, ()).is_none() {
                            queue.push_back(n);
                        }
                    }
                }
            }
        }
        if pts.len() >= MIN_CLUSTER_POINTS {
            let centroid = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
            clusters.push(Cluster {
                points: pts,
                pixels,
                centroid,
            });
        }
    }
    clusters.sort_by(|a, b| b.points.len().cmp(&a.points.len()));
    clusters
}

/// Colour name (robust to shading: brightness is normalised away for chromatic pixels, and each
/// pixel votes), extents in the table frame, and shape class of a cluster.
pub fn describe(cluster: &Cluster, plane: &Plane, color_rgb: &[u8]) -> ClusterDescription {
    let mut votes: HashMap<&'static str, usize> = HashMap::new();
    for &px in &cluster.pixels {
        if let Some(c) = color_rgb.get(px * 3..px * 3 + 3) {
            *votes.entry(color_word([c[0], c[1], c[2]])).or_default() += 1;
        }
    }
    let color_name = votes
        .into_iter()
        .max_by_key(|(n, v)| (*v, *n))
        .map(|(n, _)| n)
        .unwrap_or("unknown");
    let table_from_camera = camera_from_table(plane).inverse();
    let local: Vec<Vec3> = cluster
        .points
        .iter()
        .map(|p| table_from_camera.transform_point(*p))
        .collect();
    let bb = crate::geometry::Aabb::from_points(local.iter().copied()).unwrap_or(
        crate::geometry::Aabb {
            min: Vec3::ZERO,
            max: Vec3::ZERO,
        },
    );
    let height = bb.max.z.max(0.0);
    let (sx, sy) = (bb.size().x, bb.size().y);
    let shape = if height < 0.03 {
        ShapeClass::Flat
    } else if height > 1.5 * sx.max(sy) {
        ShapeClass::Tall
    } else {
        ShapeClass::Compact
    };
    ClusterDescription {
        color_name,
        size_m: [sx, sy, height],
        shape,
    }
}

/// The palette word for one pixel: achromatic by value, else the palette colour of nearest
/// hue/saturation once brightness is divided out.
fn color_word(rgb: [u8; 3]) -> &'static str {
    let [r, g, b] = rgb.map(|c| c as f32 / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let saturation = if max > 0.0 { (max - min) / max } else { 0.0 };
    if saturation < 0.2 {
        return if max < 0.35 { "black" } else { "white" };
    }
    let norm = |c: [f32; 3]| {
        let m = c[0].max(c[1]).max(c[2]).max(1e-6);
        c.map(|x| x / m)
    };
    let p = norm([r, g, b]);
    crate::assets::PALETTE
        .iter()
        .filter(|(n, _)| *n != "black" && *n != "white")
        .min_by(|(_, a), (_, b)| {
            let d = |c: &[u8; 3]| {
                let q = norm(c.map(|x| x as f32 / 255.0));
                (0..3).map(|i| (q[i] - p[i]).powi(2)).sum::<f32>()
            };
            d(a).total_cmp(&d(b))
        })
        .map(|(n, _)| *n)
        .unwrap_or("unknown")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{generate, SceneConfig};

    /// A simulated frame as a capture would give it: depth with 2 mm noise and 3% dropouts,
    /// no mask, no pose.
    fn captured(seed: u64) -> (crate::scene::Scene, Vec<f32>) {
        let scene = generate(&SceneConfig::default().seed(seed).object_count(3)).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let depth = scene.images.as_ref().unwrap().depth_m.iter().map(|&d| {
            if rng.random::<f32>() < 0.03 {
                0.0
            } else {
                d + 0.002 * crate::model::ddpm::standard_normal(&mut rng)
            }
        });
        let depth = depth.collect();
        (scene, depth)
    }

    #[test]
    fn recovers_the_table_plane_and_the_objects_from_noisy_depth() {
        for seed in [6u64, 21] {
            let (scene, depth) = captured(seed);
            let k = &scene.camera.intrinsics;
            let pts = camera_points(k, &depth).unwrap();
            let plane = fit_plane(&pts, 0).unwrap();
            // The true table plane in the camera frame: normal R^T z, through the world origin.
            let camera_from_world = scene.camera.world_from_camera.inverse();
            let true_normal = camera_from_world.rotation * Vec3::Z;
            let true_offset = true_normal.dot(camera_from_world.translation);
            assert!(
                plane.normal.angle_between(true_normal) < 1f32.to_radians(),
                "normal off by {} rad",
                plane.normal.angle_between(true_normal)
            );
            assert!(
                (plane.offset - true_offset).abs() < 0.004,
                "offset {} vs {}",
                plane.offset,
                true_offset
            );
            let clusters = cluster_above(&pts, &plane);
            assert_eq!(
                clusters.len(),
                scene.objects.len(),
                "seed {seed}: {} clusters",
                clusters.len()
            );
            // Every object has a cluster whose centroid (partial view) is within 4 cm in the table plane.
            for o in &scene.objects {
                let c = camera_from_world
                    .transform_point(o.mesh.world_aabb(&o.world_from_object).center());
                let best = clusters.iter().map(|cl| {
                    let d = cl.centroid - c;
                    (d - plane.normal * plane.normal.dot(d)).length()
                });
                let best = best.fold(f32::INFINITY, f32::min);
                assert!(
                    best < 0.04,
                    "seed {seed}: {} is {best} m from every cluster",
                    o.display_name()
                );
            }
            // The table frame puts the table at z = 0.
            let table_from_camera = camera_from_table(&plane).inverse();
            let inlier = pts
                .iter()
                .find(|p| plane.height(**p).abs() < 0.001)
                .unwrap();
            assert!(table_from_camera.transform_point(*inlier).z.abs() < 0.002);
        }
    }

    #[test]
    fn clusters_get_the_colour_size_and_shape_of_their_object() {
        let (mut right, mut total) = (0, 0);
        for seed in [6u64, 21, 3, 15] {
            let (scene, depth) = captured(seed);
            let img = scene.images.as_ref().unwrap();
            let pts = camera_points_with_pixels(&scene.camera.intrinsics, &depth).unwrap();
            let plain: Vec<Vec3> = pts.iter().map(|(p, _)| *p).collect();
            let plane = fit_plane(&plain, 0).unwrap();
            let camera_from_world = scene.camera.world_from_camera.inverse();
            for cluster in cluster_above_with_pixels(&pts, &plane) {
                // The object this cluster is (nearest centroid).
                let o = scene
                    .objects
                    .iter()
                    .min_by(|a, b| {
                        let d = |o: &crate::scene::SceneObject| {
                            (camera_from_world.transform_point(o.world_from_object.translation)
                                - cluster.centroid)
                                .length()
                        };
                        d(a).total_cmp(&d(b))
                    })
                    .unwrap();
                let desc = describe(&cluster, &plane, &img.color_rgb);
                total += 1;
                right += (desc.color_name == o.color_name) as usize;
                // Heights are seen from above: within 1.5 cm of the object's.
                assert!(
                    (desc.size_m[2] - o.size_m().z).abs() < 0.015,
                    "{}: height {} vs {}",
                    o.display_name(),
                    desc.size_m[2],
                    o.size_m().z
                );
                if o.size_m().z < 0.025 {
                    assert_eq!(desc.shape, ShapeClass::Flat, "{}", o.display_name());
                }
            }
        }
        assert!(
            right * 10 >= total * 8,
            "colour named right for {right} of {total} clusters"
        );
    }

    #[test]
    fn empty_or_planeless_depth_is_a_clear_error() {
        let k = Intrinsics::from_fov(8, 8, 1.0);
        assert_eq!(
            camera_points(&k, &[0.0; 3]),
            Err(SegmentError::SizeMismatch(3, 64))
        );
        assert_eq!(
            fit_plane(&camera_points(&k, &[0.0; 64]).unwrap(), 0),
            Err(SegmentError::TooFewPoints(0))
        );
        // Points scattered in a volume: no plane holds a tenth of them.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let cloud: Vec<Vec3> = (0..2000)
            .map(|_| Vec3::new(rng.random(), rng.random(), rng.random()))
            .collect();
        assert!(matches!(
            fit_plane(&cloud, 0),
            Err(SegmentError::NoPlane(_))
        ));
    }
}
