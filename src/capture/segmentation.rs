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
/// A core voxel's 3x3x3 neighbourhood holds at least this many times the points of one voxel
/// of a camera-facing surface at its depth (a surface through the neighbourhood holds about 9,
/// at grazing angles fewer; a one-pixel trail of mixed depths far fewer).
pub const CORE_DENSITY: f32 = 1.0;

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

impl Cluster {
    /// A cluster of these points (and their pixels, or none), its centroid computed.
    pub fn new(points: Vec<Vec3>, pixels: Vec<usize>) -> Cluster {
        let centroid = points.iter().copied().sum::<Vec3>() / points.len().max(1) as f32;
        Cluster {
            points,
            pixels,
            centroid,
        }
    }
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

/// A pixel whose depth jumps from its neighbours on both sides along some image direction by
/// more than this angle between the surface and the pixel's footprint is a "flying pixel".
pub const FLYING_PIXEL_ANGLE_RAD: f32 = 80.0 * std::f32::consts::PI / 180.0;

/// Removes flying pixels (set to NaN) and returns how many: at a depth discontinuity, sensors
/// return depths between the near and the far surface, which join an object's cluster to the
/// background and stretch it along the viewing ray. The test is the neighbour-depth-difference
/// one: along any of the four image directions the depth differs from *both* neighbours by more
/// than the larger of `tan(80°)` pixel footprints (a surface seen at over 80° to the ray) and
/// 3 sigma of the sensor noise; a genuine edge pixel agrees with its neighbour on its own side
/// and is kept. A direction with a hole or the border on one side says nothing; an isolated
/// pixel (no valid neighbour at all) goes too. Two passes, so runs two pixels wide go as well.
pub fn remove_flying_pixels(k: &Intrinsics, depth_m: &mut [f32]) -> usize {
    let (w, h) = (k.width as i64, k.height as i64);
    if depth_m.len() as i64 != w * h {
        return 0;
    }
    let tan = FLYING_PIXEL_ANGLE_RAD.tan();
    let focal = k.fx.min(k.fy).max(1e-6);
    let mut removed = 0;
    for _pass in 0..2 {
        let src = depth_m.to_vec();
        let at = |u: i64, v: i64| -> Option<f32> {
            if u < 0 || v < 0 || u >= w || v >= h {
                return None;
            }
            let d = src[(v * w + u) as usize];
            (d.is_finite() && d > 0.0).then_some(d)
        };
        let mut changed = 0;
        for v in 0..h {
            for u in 0..w {
                let Some(z) = at(u, v) else { continue };
                let footprint = z / focal;
                let mut any_neighbour = false;
                let mut flying = false;
                for (du, dv, step) in [(1, 0, 1.0), (0, 1, 1.0), (1, 1, 1.414), (1, -1, 1.414)] {
                    let limit = (tan * footprint * step).max(3.0 * crate::scene::depth_noise_m(z));
                    let a = at(u - du, v - dv).map(|d| (d - z).abs());
                    let b = at(u + du, v + dv).map(|d| (d - z).abs());
                    any_neighbour |= a.is_some() || b.is_some();
                    // One neighbour only (a hole or the border beyond): no evidence either way.
                    let jump = match (a, b) {
                        (Some(a), Some(b)) => a.min(b),
                        _ => 0.0,
                    };
                    if jump > limit {
                        flying = true;
                        break;
                    }
                }
                if flying || !any_neighbour {
                    depth_m[(v * w + u) as usize] = f32::NAN;
                    changed += 1;
                }
            }
        }
        removed += changed;
        if changed == 0 {
            break;
        }
    }
    removed
}

/// Statistical outlier removal: each point's mean distance to its `k` nearest neighbours; points
/// farther than the cloud's mean of that plus `std_ratio` standard deviations are outliers.
/// Returns the indices of the inliers (in order).
pub fn statistical_inliers(points: &[Vec3], k: usize, std_ratio: f32) -> Vec<usize> {
    if points.len() <= k + 1 {
        return (0..points.len()).collect();
    }
    // A grid of about the neighbourhood size: the median spacing is unknown, so use 1 cm and
    // widen the search ring until k neighbours are found (at most 3 rings).
    let cell = CLUSTER_VOXEL_M;
    let key = |p: Vec3| {
        (
            (p.x / cell).floor() as i32,
            (p.y / cell).floor() as i32,
            (p.z / cell).floor() as i32,
        )
    };
    let mut grid: HashMap<(i32, i32, i32), Vec<usize>> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        grid.entry(key(*p)).or_default().push(i);
    }
    let mut scores = Vec::with_capacity(points.len());
    let mut near: Vec<f32> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        let c = key(*p);
        let mut ring = 1;
        loop {
            near.clear();
            for dx in -ring..=ring {
                for dy in -ring..=ring {
                    for dz in -ring..=ring {
                        if let Some(ids) = grid.get(&(c.0 + dx, c.1 + dy, c.2 + dz)) {
                            near.extend(
                                ids.iter()
                                    .filter(|&&j| j != i)
                                    .map(|&j| points[j].distance(*p)),
                            );
                        }
                    }
                }
            }
            if near.len() >= k || ring >= 3 {
                break;
            }
            ring += 1;
        }
        let score = if near.len() >= k {
            near.select_nth_unstable_by(k - 1, f32::total_cmp);
            near[..k].iter().sum::<f32>() / k as f32
        } else {
            // Fewer than k points within 3 cells: as far as the search reached.
            cell * (ring as f32 + 1.0)
        };
        scores.push(score);
    }
    let n = scores.len() as f32;
    let mean = scores.iter().sum::<f32>() / n;
    let std = (scores.iter().map(|s| (s - mean).powi(2)).sum::<f32>() / n).sqrt();
    let limit = mean + std_ratio * std;
    (0..points.len()).filter(|&i| scores[i] <= limit).collect()
}

/// Most cells per side of a [`Workspace`] grid.
pub const MAX_WORKSPACE_CELLS: usize = 1024;

/// The supporting surface as actually seen: the cells of a grid over the table plane (table
/// frame x, y) that hold plane inliers, as one connected region (the largest), with its holes
/// (where objects stand or hide the table) filled. Objects rest on it; the rest of the infinite
/// plane (a neighbouring desk, a floor patch at the same height) is not the workspace.
#[derive(Debug, Clone, PartialEq)]
pub struct Workspace {
    pub cell_m: f32,
    /// Table-frame x, y of the corner of the grid's cell (0, 0).
    pub origin_m: [f32; 2],
    /// The stored window's first column and row in that grid: only the window around the
    /// occupied cells is kept (a few stray inliers metres away must not make the grid, and its
    /// flood fills, a million cells), and cell indices stay those of the full grid so every
    /// coordinate is computed exactly as without the window.
    pub col0: usize,
    pub row0: usize,
    pub cols: usize,
    pub rows: usize,
    pub cells: Vec<bool>,
}

impl Workspace {
    pub const CELL_M: f32 = 0.02;

    /// From plane inliers' table-frame x, y (z ignored); the part within 20 m of their lowest
    /// corner (cells beyond [`MAX_WORKSPACE_CELLS`] are dropped).
    pub fn from_inliers(points_xy: &[[f32; 2]]) -> Option<Workspace> {
        let cell = Self::CELL_M;
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for p in points_xy {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if !(lo[0].is_finite() && hi[0].is_finite()) {
            return None;
        }
        // One empty cell of margin all round, so the border flood fill can go round the region.
        let origin = [lo[0] - cell, lo[1] - cell];
        // At most 1024 cells a side (20 m): a table is smaller, and a plane spanning more (a
        // floor, or garbage intrinsics) must not cost seconds (found by the `bag` fuzz target:
        // 4096 x 4096 cells flood-filled in 2+ s).
        let cols = (((hi[0] - origin[0]) / cell).ceil() as usize + 2).min(MAX_WORKSPACE_CELLS);
        let rows = (((hi[1] - origin[1]) / cell).ceil() as usize + 2).min(MAX_WORKSPACE_CELLS);
        let mut counts = vec![0u32; cols * rows];
        for p in points_xy {
            let c = ((p[0] - origin[0]) / cell) as usize;
            let r = ((p[1] - origin[1]) / cell) as usize;
            if c < cols && r < rows {
                counts[r * cols + c] += 1;
            }
        }
        // A cell needs a few inliers (one stray inlier is noise, not table).
        let (mut first, mut last) = ([usize::MAX; 2], [0usize; 2]);
        for (i, _) in counts.iter().enumerate().filter(|(_, &n)| n >= 2) {
            let (r, c) = (i / cols, i % cols);
            first = [first[0].min(c), first[1].min(r)];
            last = [last[0].max(c), last[1].max(r)];
        }
        if first[0] == usize::MAX {
            return None;
        }
        // The window: the occupied cells and one empty cell all round (so the border flood fill
        // can go round the region); everything outside it is outside the workspace.
        let (col0, row0) = (first[0].saturating_sub(1), first[1].saturating_sub(1));
        let full_cols = cols;
        let cols = (last[0] + 2).min(full_cols) - col0;
        let rows = (last[1] + 2).min(rows) - row0;
        let occupied: Vec<bool> = (0..cols * rows)
            .map(|i| counts[(row0 + i / cols) * full_cols + col0 + i % cols] >= 2)
            .collect();
        drop(counts);
        // Largest 8-connected component.
        let mut label = vec![u32::MAX; cols * rows];
        let mut best = (0usize, u32::MAX);
        let mut next = 0u32;
        for start in 0..cols * rows {
            if !occupied[start] || label[start] != u32::MAX {
                continue;
            }
            let mut size = 0;
            let mut queue = VecDeque::from([start]);
            label[start] = next;
            while let Some(i) = queue.pop_front() {
                size += 1;
                let (r, c) = ((i / cols) as i64, (i % cols) as i64);
                for dr in -1..=1 {
                    for dc in -1..=1 {
                        let (nr, nc) = (r + dr, c + dc);
                        if nr < 0 || nc < 0 || nr >= rows as i64 || nc >= cols as i64 {
                            continue;
                        }
                        let j = nr as usize * cols + nc as usize;
                        if occupied[j] && label[j] == u32::MAX {
                            label[j] = next;
                            queue.push_back(j);
                        }
                    }
                }
            }
            if size > best.0 {
                best = (size, next);
            }
            next += 1;
        }
        if best.1 == u32::MAX {
            return None;
        }
        let region: Vec<bool> = label.iter().map(|&l| l == best.1).collect();
        // Fill holes: what the border cannot reach through non-region cells (4-connected).
        let mut outside = vec![false; cols * rows];
        let mut queue: VecDeque<usize> = (0..cols * rows)
            .filter(|&i| {
                let (r, c) = (i / cols, i % cols);
                (r == 0 || c == 0 || r == rows - 1 || c == cols - 1) && !region[i]
            })
            .collect();
        for &i in &queue {
            outside[i] = true;
        }
        while let Some(i) = queue.pop_front() {
            let (r, c) = (i / cols, i % cols);
            let mut visit = |j: usize| {
                if !region[j] && !outside[j] {
                    outside[j] = true;
                    queue.push_back(j);
                }
            };
            if r > 0 {
                visit(i - cols);
            }
            if r + 1 < rows {
                visit(i + cols);
            }
            if c > 0 {
                visit(i - 1);
            }
            if c + 1 < cols {
                visit(i + 1);
            }
        }
        Some(Workspace {
            cell_m: cell,
            origin_m: origin,
            col0,
            row0,
            cols,
            rows,
            cells: outside.iter().map(|o| !o).collect(),
        })
    }

    /// Whether table-frame (x, y) is over the workspace, allowing `margin_cells` cells beyond it
    /// (an object at the very edge rests partly beyond the last seen inliers).
    pub fn contains(&self, x: f32, y: f32, margin_cells: i64) -> bool {
        let c = ((x - self.origin_m[0]) / self.cell_m).floor() as i64 - self.col0 as i64;
        let r = ((y - self.origin_m[1]) / self.cell_m).floor() as i64 - self.row0 as i64;
        for dr in -margin_cells..=margin_cells {
            for dc in -margin_cells..=margin_cells {
                let (rr, cc) = (r + dr, c + dc);
                if rr >= 0
                    && cc >= 0
                    && (rr as usize) < self.rows
                    && (cc as usize) < self.cols
                    && self.cells[rr as usize * self.cols + cc as usize]
                {
                    return true;
                }
            }
        }
        false
    }

    /// The bounding rectangle of the workspace, table frame: (min, max).
    pub fn bounds_m(&self) -> ([f32; 2], [f32; 2]) {
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for r in 0..self.rows {
            for c in 0..self.cols {
                if self.cells[r * self.cols + c] {
                    let x = self.origin_m[0] + (self.col0 + c) as f32 * self.cell_m;
                    let y = self.origin_m[1] + (self.row0 + r) as f32 * self.cell_m;
                    lo = [lo[0].min(x), lo[1].min(y)];
                    hi = [hi[0].max(x + self.cell_m), hi[1].max(y + self.cell_m)];
                }
            }
        }
        (lo, hi)
    }

    /// Area of the workspace, m².
    pub fn area_m2(&self) -> f32 {
        self.cells.iter().filter(|c| **c).count() as f32 * self.cell_m * self.cell_m
    }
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
    let mut clusters = cluster_above_with_pixels(&with, plane, None);
    for c in &mut clusters {
        c.pixels.clear();
    }
    clusters
}

/// [`cluster_above`] for points that carry their pixel index.
///
/// With the camera's focal length (`focal_px`), clustering is density-based: only "core"
/// voxels, whose 3x3x3 neighbourhood holds at least [`CORE_DENSITY`] times the points one
/// voxel of a surface facing the camera holds at that depth (`(voxel * f / z)²`), form
/// clusters; sparse voxels (a trail of mixed depths between two objects or behind one, stray
/// returns) are dropped, so they neither connect two objects nor stretch one. Without it every
/// voxel connects.
pub fn cluster_above_with_pixels(
    points: &[(Vec3, usize)],
    plane: &Plane,
    focal_px: Option<f32>,
) -> Vec<Cluster> {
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
    let neighbourhood = |v: (i32, i32, i32)| {
        let mut n = 0;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    n += voxels
                        .get(&(v.0 + dx, v.1 + dy, v.2 + dz))
                        .map_or(0, Vec::len);
                }
            }
        }
        n
    };
    let core: HashMap<(i32, i32, i32), bool> = voxels
        .iter()
        .map(|(v, pts)| {
            let is_core = match focal_px {
                None => true,
                Some(f) => {
                    let z = pts.iter().map(|(p, _)| p.z).sum::<f32>() / pts.len() as f32;
                    let per_voxel = (CLUSTER_VOXEL_M * f / z.max(0.05)).powi(2);
                    neighbourhood(*v) as f32 >= (CORE_DENSITY * per_voxel).max(4.0)
                }
            };
            (*v, is_core)
        })
        .collect();
    let mut seen: HashMap<(i32, i32, i32), ()> = HashMap::new();
    let mut keys: Vec<_> = voxels.keys().copied().filter(|v| core[v]).collect();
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
                        if core.get(&n) == Some(&true) && seen.insert(n, ()).is_none() {
                            queue.push_back(n);
                        }
                    }
                }
            }
        }
        if pts.len() >= MIN_CLUSTER_POINTS {
            clusters.push(Cluster::new(pts, pixels));
        }
    }
    clusters.sort_by(|a, b| b.points.len().cmp(&a.points.len()));
    clusters
}

/// Touching objects of different colours merge into one cluster. When the two commonest colour
/// words each hold a quarter of the cluster's pixels and lie side by side on the table (their
/// footprints, projected on the line between their centroids, overlap by under a fifth, and the
/// centroids are at least 3 cm apart), the cluster is split in two: each pixel of another colour
/// goes to the nearer part. A two-coloured object (a striped can, a label) interleaves its
/// colours or stacks them, and stays whole. `up` is the table normal in the cluster's frame.
pub fn split_by_colour(
    cluster: &Cluster,
    color_rgb: &[u8],
    up: Vec3,
) -> Option<(Cluster, Cluster, [&'static str; 2])> {
    if cluster.pixels.len() != cluster.points.len() || cluster.points.len() < 2 * MIN_CLUSTER_POINTS
    {
        return None;
    }
    let words: Vec<&'static str> = cluster
        .pixels
        .iter()
        .map(|&px| {
            color_rgb
                .get(px * 3..px * 3 + 3)
                .map(|c| color_word([c[0], c[1], c[2]]))
                .unwrap_or("unknown")
        })
        .collect();
    let mut votes: HashMap<&'static str, usize> = HashMap::new();
    for w in &words {
        *votes.entry(w).or_default() += 1;
    }
    let mut ranked: Vec<(&'static str, usize)> = votes.into_iter().collect();
    ranked.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
    let n = words.len();
    let (a, b) = match ranked.as_slice() {
        [a, b, ..] if a.1 * 4 >= n && b.1 * 4 >= n => (a.0, b.0),
        _ => return None,
    };
    // Horizontal positions (drop the component along the table normal).
    let flat = |p: Vec3| p - up * up.dot(p);
    let centroid = |w: &str| {
        let pts: Vec<Vec3> = cluster
            .points
            .iter()
            .zip(&words)
            .filter(|(_, x)| **x == w)
            .map(|(p, _)| flat(*p))
            .collect();
        (
            pts.iter().copied().sum::<Vec3>() / pts.len().max(1) as f32,
            pts,
        )
    };
    let ((ca, pa), (cb, pb)) = (centroid(a), centroid(b));
    let axis = cb - ca;
    if axis.length() < 0.03 {
        return None;
    }
    let axis = axis.normalize();
    let span = |pts: &[Vec3]| {
        let mut s: Vec<f32> = pts.iter().map(|p| p.dot(axis)).collect();
        s.sort_by(f32::total_cmp);
        (s[s.len() / 20], s[s.len() - 1 - s.len() / 20])
    };
    let ((a0, a1), (b0, b1)) = (span(&pa), span(&pb));
    let overlap = (a1.min(b1) - a0.max(b0)).max(0.0);
    if overlap > 0.2 * (a1 - a0).min(b1 - b0) {
        return None;
    }
    let mut parts = [(Vec::new(), Vec::new()), (Vec::new(), Vec::new())];
    for ((p, px), w) in cluster.points.iter().zip(&cluster.pixels).zip(&words) {
        let k = if *w == a {
            0
        } else if *w == b {
            1
        } else if flat(*p).distance(ca) <= flat(*p).distance(cb) {
            0
        } else {
            1
        };
        parts[k].0.push(*p);
        parts[k].1.push(*px);
    }
    let [(p0, x0), (p1, x1)] = parts;
    Some((Cluster::new(p0, x0), Cluster::new(p1, x1), [a, b]))
}

/// Touching objects of one colour: the cluster seen from above has a "waist" (its footprint's
/// width across its long axis drops to under 60% of the width on both sides, as between two
/// touching cans) or a height valley (the tallest point across the long axis drops by 1.5 cm
/// and a third between two higher parts). Splits there; each part must be at least 2 cm long.
/// A single convex object, a bowl (its rim is as high across the whole axis) or a mug (its
/// handle is on one side) has neither. Returns the parts and why.
pub fn split_by_shape(
    cluster: &Cluster,
    plane: &Plane,
) -> Option<(Cluster, Cluster, &'static str)> {
    if cluster.points.len() < 2 * MIN_CLUSTER_POINTS {
        return None;
    }
    let n = plane.normal;
    let e1 = (if n.x.abs() < 0.9 { Vec3::X } else { Vec3::Y }
        - n * n.dot(if n.x.abs() < 0.9 { Vec3::X } else { Vec3::Y }))
    .normalize();
    let e2 = n.cross(e1);
    let uv: Vec<[f32; 2]> = cluster
        .points
        .iter()
        .map(|p| [p.dot(e1), p.dot(e2)])
        .collect();
    let h: Vec<f32> = cluster.points.iter().map(|p| plane.height(*p)).collect();
    // The long axis: the principal direction of the footprint.
    let m = uv
        .iter()
        .fold([0.0f32; 2], |a, p| [a[0] + p[0], a[1] + p[1]])
        .map(|v| v / uv.len() as f32);
    let (mut sxx, mut sxy, mut syy) = (0.0f32, 0.0f32, 0.0f32);
    for p in &uv {
        let (dx, dy) = (p[0] - m[0], p[1] - m[1]);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (ax, ay) = (angle.cos(), angle.sin());
    let along: Vec<f32> = uv
        .iter()
        .map(|p| (p[0] - m[0]) * ax + (p[1] - m[1]) * ay)
        .collect();
    let across: Vec<f32> = uv
        .iter()
        .map(|p| -(p[0] - m[0]) * ay + (p[1] - m[1]) * ax)
        .collect();
    let bin = 0.005f32;
    let lo = along.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = along.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let bins = ((hi - lo) / bin).ceil() as usize + 1;
    if bins < 9 {
        return None; // under 4 cm long: one object
    }
    let mut width_lo = vec![f32::INFINITY; bins];
    let mut width_hi = vec![f32::NEG_INFINITY; bins];
    let mut top = vec![f32::NEG_INFINITY; bins];
    for i in 0..along.len() {
        let b = ((along[i] - lo) / bin) as usize;
        width_lo[b] = width_lo[b].min(across[i]);
        width_hi[b] = width_hi[b].max(across[i]);
        top[b] = top[b].max(h[i]);
    }
    let width: Vec<f32> = (0..bins)
        .map(|b| (width_hi[b] - width_lo[b]).max(0.0))
        .collect();
    // Smooth over 3 bins (noise, holes).
    let smooth = |v: &[f32]| -> Vec<f32> {
        (0..v.len())
            .map(|i| {
                let w: Vec<f32> = v[i.saturating_sub(1)..(i + 2).min(v.len())]
                    .iter()
                    .copied()
                    .filter(|x| x.is_finite())
                    .collect();
                if w.is_empty() {
                    0.0
                } else {
                    w.iter().sum::<f32>() / w.len() as f32
                }
            })
            .collect()
    };
    let (width, top) = (smooth(&width), smooth(&top));
    let min_part = (0.02 / bin) as usize;
    let mut best: Option<(usize, f32, &'static str)> = None;
    for c in min_part..bins.saturating_sub(min_part) {
        let left_w = width[..c].iter().copied().fold(0.0f32, f32::max);
        let right_w = width[c + 1..].iter().copied().fold(0.0f32, f32::max);
        let side_w = left_w.min(right_w);
        if side_w > 0.0 && width[c] < 0.6 * side_w {
            let depth = 1.0 - width[c] / side_w;
            if best.is_none_or(|(_, d, _)| depth > d) {
                best = Some((c, depth, "a narrow waist between two parts"));
            }
        }
        let left_h = top[..c].iter().copied().fold(0.0f32, f32::max);
        let right_h = top[c + 1..].iter().copied().fold(0.0f32, f32::max);
        let side_h = left_h.min(right_h);
        if side_h - top[c] >= 0.015 && top[c] <= side_h * 0.67 {
            let depth = 1.0 - top[c] / side_h;
            if best.is_none_or(|(_, d, _)| depth > d) {
                best = Some((c, depth, "a height valley between two parts"));
            }
        }
    }
    let (cut, _, why) = best?;
    let cut_at = lo + (cut as f32 + 0.5) * bin;
    let mut parts = [(Vec::new(), Vec::new()), (Vec::new(), Vec::new())];
    for i in 0..along.len() {
        let k = usize::from(along[i] > cut_at);
        parts[k].0.push(cluster.points[i]);
        if let Some(px) = cluster.pixels.get(i) {
            parts[k].1.push(*px);
        }
    }
    if parts.iter().any(|(p, _)| p.len() < MIN_CLUSTER_POINTS) {
        return None;
    }
    let [(p0, x0), (p1, x1)] = parts;
    Some((Cluster::new(p0, x0), Cluster::new(p1, x1), why))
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
                d + 0.002 * crate::util::standard_normal(&mut rng)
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
            for cluster in cluster_above_with_pixels(&pts, &plane, None) {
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

    /// A step in depth (a box edge over the table behind it) with mixed depths between: the
    /// flying pixels go, the surfaces on both sides stay.
    #[test]
    fn flying_pixels_between_two_surfaces_are_removed_and_surfaces_kept() {
        // A narrow view: a pixel is 2 mm wide at 0.9 m, as in a VGA camera at 1 m.
        let k = Intrinsics::from_fov(40, 10, 0.1);
        let mut depth = vec![0.0f32; 400];
        for v in 0..10 {
            for u in 0..40 {
                depth[v * 40 + u] = if u < 20 { 0.8 } else { 1.1 };
            }
            // Two mixed pixels on the far side of the edge.
            depth[v * 40 + 20] = 0.9;
            depth[v * 40 + 21] = 1.0;
        }
        let removed = remove_flying_pixels(&k, &mut depth);
        assert_eq!(removed, 20, "{depth:?}");
        for v in 0..10 {
            assert!(depth[v * 40 + 20].is_nan() && depth[v * 40 + 21].is_nan());
            assert!(depth[v * 40 + 19].is_finite() && depth[v * 40 + 22].is_finite());
        }
    }

    /// The workspace is the seen table (holes where objects stand filled), not a second patch of
    /// the same plane beyond a gap.
    #[test]
    fn workspace_is_the_largest_seen_patch_with_its_holes_filled() {
        let mut pts = Vec::new();
        for i in 0..60 {
            for j in 0..40 {
                let (x, y) = (i as f32 * 0.01, j as f32 * 0.01);
                // A hole where an object stands.
                if (0.2..0.3).contains(&x) && (0.1..0.2).contains(&y) {
                    continue;
                }
                pts.push([x, y]);
            }
        }
        // A far patch of the same plane (a neighbouring desk) 0.5 m away.
        for i in 0..10 {
            for j in 0..10 {
                pts.push([1.1 + i as f32 * 0.01, j as f32 * 0.01]);
            }
        }
        let ws = Workspace::from_inliers(&pts).unwrap();
        assert!(ws.contains(0.25, 0.15, 0), "the hole is filled");
        assert!(
            !ws.contains(1.15, 0.05, 1),
            "the far patch is not the workspace"
        );
        assert!(
            (ws.area_m2() - 0.6 * 0.4).abs() < 0.03,
            "area {}",
            ws.area_m2()
        );
        let (lo, hi) = ws.bounds_m();
        assert!(hi[0] < 0.65 && lo[0] > -0.05, "{lo:?} {hi:?}");
    }

    /// Found by the `bag` fuzz target (`fuzz/regressions/bag/stray-inliers-spread-the-workspace-grid`):
    /// single stray inliers metres from the table made the grid, and its two flood fills, a
    /// million cells (over 2 s under the fuzzer's instrumentation). Only the window around the
    /// occupied cells is kept, and the table seen is the same.
    #[test]
    fn stray_inliers_far_away_do_not_spread_the_workspace_grid() {
        let mut table = Vec::new();
        for i in 0..60 {
            for j in 0..40 {
                table.push([i as f32 * 0.01, j as f32 * 0.01]);
            }
        }
        let alone = Workspace::from_inliers(&table).unwrap();
        let mut with_strays = table.clone();
        // One inlier per cell (noise, not table) up to 15 m away, either side.
        with_strays.extend((0..40).map(|i| [-15.0 + i as f32 * 0.77, 8.0 - i as f32 * 0.4]));
        let ws = Workspace::from_inliers(&with_strays).unwrap();
        assert!(
            ws.cols * ws.rows < 40 * 30,
            "{} x {} cells",
            ws.cols,
            ws.rows
        );
        // The same table, up to where the grid's cell corners fall (they follow the lowest
        // inlier): within one cell.
        assert!((ws.area_m2() - alone.area_m2()).abs() < 0.01);
        let ((lo, hi), (lo0, hi0)) = (ws.bounds_m(), alone.bounds_m());
        for a in 0..2 {
            assert!(
                (lo[a] - lo0[a]).abs() <= Workspace::CELL_M,
                "{lo:?} {lo0:?}"
            );
            assert!(
                (hi[a] - hi0[a]).abs() <= Workspace::CELL_M,
                "{hi:?} {hi0:?}"
            );
        }
        for (x, y) in [
            (0.3, 0.2),
            (0.05, 0.05),
            (0.55, 0.35),
            (0.7, 0.2),
            (-0.1, 0.2),
        ] {
            assert_eq!(ws.contains(x, y, 0), alone.contains(x, y, 0), "({x}, {y})");
        }
        assert!(!ws.contains(-15.0, 8.0, 1), "a stray inlier is not table");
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
