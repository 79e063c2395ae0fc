//! Collision shapes from partial views: what a captured object is taken to be, so that it rests
//! on the table in the settle as the real one does.
//!
//! A camera sees an object's front and top, never its back or underside. The rules (docs/captured-scenes.md,
//! "Captured scenes"):
//! - **The base is the table plane**: the shape's lowest face is flat at z = 0 of the object frame
//!   (seen points below the table are its noise and are lifted onto it); its frame is on the
//!   table at the fitted centre, without rotation, like every observed object frame.
//! - **Boxes as boxes, round objects as cylinders** where the footprint says so: the footprint
//!   (the seen points projected on the table; an elevated camera sees the whole top) is fitted
//!   with the smallest rectangle over its robust extents (0.5% of the points may lie outside a
//!   side: sensor noise, not the object); it fills that rectangle (box) or a disc inside it
//!   (cylinder), and the height is the median of the top band of points.
//! - **Anything else** is the convex hull of its points completed behind: mirrored about the
//!   vertical plane across the view through the footprint's middle, or, where only a front was
//!   seen, extruded as deep as it is wide; on a four-cornered base (a base polygon of many
//!   vertices rocks: parry keeps four of a face's contact points) that encloses the completed
//!   footprint, so the centre of mass is always over the support.
//! - **Static obstacles** are the volume from their seen surface straight down to the table (the
//!   hull of the points and their shadows), never a cone to a point.

use crate::assets::Shape;
use crate::geometry::{Pose3, Vec3};

/// How a shape was fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitKind {
    Box,
    Cylinder,
    /// The completed convex hull (neither a box nor a cylinder fits the footprint).
    Hull,
    /// A static obstacle: the seen surface extruded to the table.
    Extruded,
}

impl FitKind {
    pub fn as_str(self) -> &'static str {
        match self {
            FitKind::Box => "box",
            FitKind::Cylinder => "cylinder",
            FitKind::Hull => "completed hull",
            FitKind::Extruded => "extruded to the table",
        }
    }
}

/// A fitted collision shape and its frame (on the table, no rotation).
#[derive(Debug, Clone)]
pub struct Fitted {
    pub kind: FitKind,
    pub world_from_object: Pose3,
    pub shape: Shape,
    /// Width, depth (along the box's own sides; the diameter twice for a cylinder) and height.
    pub size_m: [f32; 3],
}

/// Share of points a robust extent may leave outside on each side.
const TRIM: f32 = 0.005;
/// A footprint filling at least this share of its robust rectangle is a box (measured on
/// simulated Kinect frames: boxes 0.96-0.995, cylinders 0.86-0.88).
const BOX_FILL: f32 = 0.93;
/// A disc fills pi/4 = 0.785 of its square, more of its robust rectangle (whose trims cut
/// the disc's edges).
const DISC_FILL: std::ops::Range<f32> = 0.74..0.93;
/// A round footprint's rectangle is (nearly) a square.
const DISC_ASPECT: f32 = 0.85;
/// Points lifted at least this far off the table, so the base corners are the hull's only
/// vertices on it (the base stays a four-cornered face).
const LIFT_M: f32 = 0.002;

/// The `q` quantile (0..1) of `values` (0 when empty; reorders them).
pub(crate) fn quantile(values: &mut [f32], q: f32) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    let i = ((values.len() - 1) as f32 * q).round() as usize;
    *values.select_nth_unstable_by(i, f32::total_cmp).1
}

/// Robust extent of `points` along the unit direction `d`: (low, high).
fn extent_along(points: &[[f32; 2]], d: [f32; 2], scratch: &mut Vec<f32>) -> (f32, f32) {
    scratch.clear();
    scratch.extend(points.iter().map(|p| p[0] * d[0] + p[1] * d[1]));
    (quantile(scratch, TRIM), quantile(scratch, 1.0 - TRIM))
}

/// The footprint's robust rectangle: (yaw, centre, [along yaw, across]). The yaw minimises the
/// robust area (every degree, then every 0.05 degree around the best), so a few stray points
/// neither turn nor widen it.
fn robust_rectangle(xy: &[[f32; 2]]) -> (f32, [f32; 2], [f32; 2]) {
    let mut scratch = Vec::with_capacity(xy.len());
    let mut rect_at = |yaw: f32| {
        let (c, s) = (yaw.cos(), yaw.sin());
        let (a0, a1) = extent_along(xy, [c, s], &mut scratch);
        let (b0, b1) = extent_along(xy, [-s, c], &mut scratch);
        let (ma, mb) = ((a0 + a1) / 2.0, (b0 + b1) / 2.0);
        let centre = [ma * c - mb * s, ma * s + mb * c];
        ((a1 - a0) * (b1 - b0), yaw, centre, [a1 - a0, b1 - b0])
    };
    let best = |candidates: &mut dyn Iterator<Item = f32>, rect_at: &mut dyn FnMut(f32) -> _| {
        candidates
            .map(rect_at)
            .min_by(|a: &(f32, f32, [f32; 2], [f32; 2]), b| a.0.total_cmp(&b.0))
    };
    let coarse =
        best(&mut (0..90).map(|d| (d as f32).to_radians()), &mut rect_at).expect("90 candidates");
    let fine = best(
        &mut (-20..=20).map(|i| coarse.1 + (i as f32 * 0.05).to_radians()),
        &mut rect_at,
    )
    .unwrap_or(coarse);
    (fine.1, fine.2, fine.3)
}

/// The median height of the top band of points (the top face of a flat-topped object; the
/// band is 3 sensor sigmas at 1 m deep): unbiased by noise, where the highest point is not.
fn top_height(points: &[Vec3]) -> f32 {
    let mut z: Vec<f32> = points.iter().map(|p| p.z).collect();
    let high = quantile(&mut z, 0.99);
    let mut band: Vec<f32> = z.into_iter().filter(|&h| h >= high - 0.006).collect();
    quantile(&mut band, 0.5).max(0.0)
}

/// The smallest disc holding 99% of the points (centre searched within 6 mm of `start`): a
/// disc's side trims would cut its edge (little of a disc's area lies near a tangent), and
/// the rectangle's centre leans towards the densely seen front.
fn robust_disc(xy: &[[f32; 2]], start: [f32; 2]) -> ([f32; 2], f32) {
    let mut radial = Vec::with_capacity(xy.len());
    let mut radius_at = |c: [f32; 2]| {
        radial.clear();
        radial.extend(
            xy.iter()
                .map(|p| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt()),
        );
        quantile(&mut radial, 0.99)
    };
    let mut best = (start, radius_at(start));
    for (span_m, step_m) in [(0.006f32, 0.001f32), (0.001, 0.0002)] {
        let n = (span_m / step_m).round() as i32;
        let around = best.0;
        for i in -n..=n {
            for j in -n..=n {
                let c = [around[0] + i as f32 * step_m, around[1] + j as f32 * step_m];
                let r = radius_at(c);
                if r < best.1 {
                    best = (c, r);
                }
            }
        }
    }
    best
}

fn area_2d(poly: &[[f32; 2]]) -> f32 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a[0] * b[1] - a[1] * b[0]
        })
        .sum::<f32>()
        .abs()
        / 2.0
}

/// The footprint points inside the robust rectangle (the noise tail outside it trimmed).
fn inside_rect(xy: &[[f32; 2]], yaw: f32, centre: [f32; 2], size: [f32; 2]) -> Vec<[f32; 2]> {
    let (c, s) = (yaw.cos(), yaw.sin());
    xy.iter()
        .copied()
        .filter(|p| {
            let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
            (dx * c + dy * s).abs() <= size[0] / 2.0 && (-dx * s + dy * c).abs() <= size[1] / 2.0
        })
        .collect()
}

/// A box of `size` (x along `yaw`) with its base centred on the frame's origin, as a mesh in a
/// frame without rotation: the procedural box's mesh, turned.
fn yawed_box(size: [f32; 3], yaw: f32) -> Option<Shape> {
    let mesh = Shape::Box { size_m: size }.to_mesh().ok()?;
    let rotation = glamx::Quat::from_rotation_z(yaw);
    Some(Shape::Mesh {
        vertices_m: mesh
            .vertices
            .iter()
            .map(|v| (rotation * *v).to_array())
            .collect(),
        triangles: mesh.triangles,
    })
}

/// The convex hull of `points` (frame coordinates) as a shape; `None` without volume (points
/// on a line or a plane are no solid for physics).
pub(crate) fn hull(points: &[Vec3]) -> Option<Shape> {
    if points.len() < 4 {
        return None;
    }
    // `try_`: degenerate clouds are an answer, not a panic.
    let (v, t) = parry3d::transformation::try_convex_hull(points).ok()?;
    let extent = crate::geometry::Aabb::from_points(v.iter().copied())?.size();
    if t.is_empty() || extent.min_element() < crate::cloud::observed::MIN_EXTENT_M {
        return None;
    }
    let shape = Shape::Mesh {
        vertices_m: v.iter().map(|p| p.to_array()).collect(),
        triangles: t,
    };
    shape.to_mesh().ok().map(|_| shape)
}

/// The collision shape of an object resting on the table, from its seen points (world frame,
/// the table at z = 0) and the camera's position: see the module's rules.
pub fn fit_resting(points_world: &[Vec3], camera_world: Vec3) -> Option<Fitted> {
    let pts = resting_points(points_world)?;
    let height = top_height(&pts);
    let xy: Vec<[f32; 2]> = pts.iter().map(|p| [p.x, p.y]).collect();
    let (yaw, centre, size) = robust_rectangle(&xy);
    if height < crate::cloud::observed::MIN_EXTENT_M
        || size[0].max(size[1]) < crate::cloud::observed::MIN_EXTENT_M
    {
        return None;
    }
    // A footprint seen as a sliver (a front only, from the table's height) is no evidence of
    // a box or a disc: it is completed below.
    let seen_top = size[0].min(size[1]) >= 0.25 * size[0].max(size[1]);
    let (fill, aspect) = if seen_top {
        let footprint = crate::geometry::convex_hull_2d(&inside_rect(&xy, yaw, centre, size));
        (
            area_2d(&footprint) / (size[0] * size[1]),
            size[0].min(size[1]) / size[0].max(size[1]),
        )
    } else {
        (0.0, 0.0)
    };
    let origin = Vec3::new(centre[0], centre[1], 0.0);
    let at = Pose3::from_translation(origin);
    if fill >= BOX_FILL {
        return Some(Fitted {
            kind: FitKind::Box,
            world_from_object: at,
            shape: yawed_box([size[0], size[1], height], yaw)?,
            size_m: [size[0], size[1], height],
        });
    }
    if DISC_FILL.contains(&fill) && aspect >= DISC_ASPECT {
        let (disc_centre, radius) = robust_disc(&xy, centre);
        let origin = Vec3::new(disc_centre[0], disc_centre[1], 0.0);
        let at = Pose3::from_translation(origin);
        return Some(Fitted {
            kind: FitKind::Cylinder,
            world_from_object: at,
            shape: Shape::Cylinder {
                radius_m: radius,
                height_m: height,
            },
            size_m: [2.0 * radius, 2.0 * radius, height],
        });
    }
    complete(&pts, height, camera_world, Completion::Auto)
}

/// How [`completed_hull`] fills in the unseen back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Completion {
    /// The seen points mirrored about the vertical plane across the view through the middle of
    /// their depth along it.
    Mirror,
    /// The seen points extended from their near side as deep as they are wide.
    Extrude,
    /// [`Completion::Mirror`] when the points are seen at least half as deep as wide (the top
    /// shows the depth), else [`Completion::Extrude`] (only a front was seen).
    Auto,
}

/// The convex hull of an object's seen points completed behind by `rule`, on a four-cornered
/// base at z = 0 enclosing the completed footprint (frame at the base's centre). `None` without
/// volume.
pub fn completed_hull(
    points_world: &[Vec3],
    camera_world: Vec3,
    rule: Completion,
) -> Option<Fitted> {
    let pts = resting_points(points_world)?;
    complete(&pts, top_height(&pts), camera_world, rule)
}

/// The seen points with those below the table lifted onto it (its noise); `None` for too few
/// or non-finite points.
fn resting_points(points_world: &[Vec3]) -> Option<Vec<Vec3>> {
    if points_world.len() < 8 || points_world.iter().any(|p| !p.is_finite()) {
        return None;
    }
    Some(
        points_world
            .iter()
            .map(|p| Vec3::new(p.x, p.y, p.z.max(0.0)))
            .collect(),
    )
}

/// [`completed_hull`] of points already lifted onto the table, their top height known.
fn complete(pts: &[Vec3], height: f32, camera_world: Vec3, rule: Completion) -> Option<Fitted> {
    let bb = crate::geometry::Aabb::from_points(pts.iter().copied())?;
    let origin = Vec3::new(bb.center().x, bb.center().y, 0.0);
    let view = Vec3::new(origin.x - camera_world.x, origin.y - camera_world.y, 0.0);
    let v = view.try_normalize().unwrap_or(Vec3::Y);
    let across = Vec3::new(-v.y, v.x, 0.0);
    let along: Vec<f32> = pts.iter().map(|p| p.dot(v)).collect();
    let width = {
        let mut a: Vec<f32> = pts.iter().map(|p| p.dot(across)).collect();
        quantile(&mut a, 1.0 - TRIM) - quantile(&mut a, TRIM)
    };
    let (near, far) = {
        let mut a = along.clone();
        (quantile(&mut a, TRIM), quantile(&mut a, 1.0 - TRIM))
    };
    // Seen less deep than half its width: only the front; assume it is as deep as it is wide.
    let extrude = match rule {
        Completion::Mirror => false,
        Completion::Extrude => true,
        Completion::Auto => far - near < 0.5 * width,
    };
    let mirror = if extrude {
        near + width / 2.0
    } else {
        (near + far) / 2.0
    };
    let mut completed: Vec<Vec3> = Vec::with_capacity(pts.len() * 2 + 4);
    for (p, s) in pts.iter().zip(&along) {
        let lifted = Vec3::new(p.x, p.y, p.z.max(LIFT_M));
        completed.push(lifted);
        completed.push(lifted + v * (2.0 * (mirror - s)));
    }
    let shadow: Vec<[f32; 2]> = completed.iter().map(|p| [p.x, p.y]).collect();
    let (byaw, bcentre, bsize) = robust_rectangle(&shadow);
    let (c, s) = (byaw.cos(), byaw.sin());
    for (du, dv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        let (a, b) = (du * bsize[0] / 2.0, dv * bsize[1] / 2.0);
        completed.push(Vec3::new(
            bcentre[0] + a * c - b * s,
            bcentre[1] + a * s + b * c,
            0.0,
        ));
    }
    // Inside the base rectangle (the robust trim may leave a few points outside it).
    let inside = |p: &Vec3| {
        let (dx, dy) = (p.x - bcentre[0], p.y - bcentre[1]);
        (dx * c + dy * s).abs() <= bsize[0] / 2.0 + 1e-6
            && (-dx * s + dy * c).abs() <= bsize[1] / 2.0 + 1e-6
    };
    completed.retain(|p| p.z == 0.0 || inside(p));
    let base_origin = Vec3::new(bcentre[0], bcentre[1], 0.0);
    let local: Vec<Vec3> = completed.iter().map(|p| *p - base_origin).collect();
    let shape = hull(&local)?;
    Some(Fitted {
        kind: FitKind::Hull,
        world_from_object: Pose3::from_translation(base_origin),
        shape,
        size_m: [bsize[0], bsize[1], height],
    })
}

/// A seen surface of a static obstacle is taken to be at least this thick behind (a monitor's
/// front alone is a plane, with no volume to keep out of).
pub const OBSTACLE_DEPTH_M: f32 = 0.05;

/// A static obstacle's keep-out volume: its seen points, the same pushed [`OBSTACLE_DEPTH_M`]
/// away from the camera, and all their shadows on the table, hulled (frame on the table under
/// the points' middle). `None` without volume.
pub fn fit_obstacle(points_world: &[Vec3], camera_world: Vec3) -> Option<Fitted> {
    let finite: Vec<Vec3> = points_world
        .iter()
        .copied()
        .filter(|p| p.is_finite())
        .map(|p| Vec3::new(p.x, p.y, p.z.max(LIFT_M)))
        .collect();
    let bb = crate::geometry::Aabb::from_points(finite.iter().copied())?;
    let origin = Vec3::new(bb.center().x, bb.center().y, 0.0);
    let away = Vec3::new(origin.x - camera_world.x, origin.y - camera_world.y, 0.0)
        .try_normalize()
        .unwrap_or(Vec3::Y)
        * OBSTACLE_DEPTH_M;
    let local: Vec<Vec3> = finite
        .iter()
        .flat_map(|p| {
            let back = *p + away;
            [
                *p,
                back,
                Vec3::new(p.x, p.y, 0.0),
                Vec3::new(back.x, back.y, 0.0),
            ]
        })
        .map(|p| p - origin)
        .collect();
    let shape = hull(&local)?;
    let size = crate::geometry::Aabb::from_points(local.iter().copied())?.size();
    Some(Fitted {
        kind: FitKind::Extruded,
        world_from_object: Pose3::from_translation(origin),
        shape,
        size_m: [size.x, size.y, bb.max.z],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points a camera at `eye` sees of a box (top face and the faces towards the camera).
    fn seen_box(size: [f32; 3], yaw: f32, at: Vec3, eye: Vec3, step: f32) -> Vec<Vec3> {
        let r = glamx::Quat::from_rotation_z(yaw);
        let mut pts = vec![];
        let n = |s: f32| (s / step).ceil() as i32;
        let [sx, sy, sz] = size;
        let mut push = |local: Vec3, normal: Vec3| {
            let p = at + r * local;
            if (r * normal).dot(eye - p) > 0.0 {
                pts.push(p);
            }
        };
        for i in 0..=n(sx) {
            for j in 0..=n(sy) {
                let (x, y) = (i as f32 * sx / n(sx) as f32, j as f32 * sy / n(sy) as f32);
                push(Vec3::new(x - sx / 2.0, y - sy / 2.0, sz), Vec3::Z);
            }
            for k in 0..=n(sz) {
                let (x, z) = (i as f32 * sx / n(sx) as f32, k as f32 * sz / n(sz) as f32);
                push(Vec3::new(x - sx / 2.0, -sy / 2.0, z), -Vec3::Y);
                push(Vec3::new(x - sx / 2.0, sy / 2.0, z), Vec3::Y);
            }
        }
        for j in 0..=n(sy) {
            for k in 0..=n(sz) {
                let (y, z) = (j as f32 * sy / n(sy) as f32, k as f32 * sz / n(sz) as f32);
                push(Vec3::new(-sx / 2.0, y - sy / 2.0, z), -Vec3::X);
                push(Vec3::new(sx / 2.0, y - sy / 2.0, z), Vec3::X);
            }
        }
        pts
    }

    #[test]
    fn a_seen_box_is_fitted_as_a_box_of_its_size_resting_on_z0() {
        let eye = Vec3::new(0.0, -0.6, 0.5);
        for yaw in [0.0f32, 0.3, 0.8, 1.3] {
            let at = Vec3::new(0.05, 0.1, 0.0);
            let pts = seen_box([0.058, 0.07, 0.058], yaw, at, eye, 0.002);
            let f = fit_resting(&pts, eye).unwrap();
            assert_eq!(f.kind, FitKind::Box, "yaw {yaw}");
            let mut s = [f.size_m[0], f.size_m[1]];
            s.sort_by(f32::total_cmp);
            assert!(
                (s[0] - 0.058).abs() < 0.002 && (s[1] - 0.07).abs() < 0.002,
                "{s:?}"
            );
            assert!((f.size_m[2] - 0.058).abs() < 0.001);
            let mesh = f.shape.to_mesh().unwrap();
            let bb = mesh.world_aabb(&f.world_from_object);
            assert!(bb.min.z.abs() < 1e-6, "base on the table: {bb:?}");
            assert!((f.world_from_object.translation - at).length() < 0.002);
            assert_eq!(f.world_from_object.rotation, glamx::Quat::IDENTITY);
        }
    }

    #[test]
    fn a_seen_cylinder_is_fitted_as_a_cylinder() {
        let eye = Vec3::new(0.0, -0.6, 0.5);
        let (r, h) = (0.033f32, 0.12f32);
        let mut pts = vec![];
        for i in 0..120 {
            let a = i as f32 / 120.0 * std::f32::consts::TAU;
            let rim = Vec3::new(r * a.cos(), r * a.sin(), 0.0);
            for k in 0..=30 {
                let p = rim + Vec3::Z * (h * k as f32 / 30.0);
                if rim.dot(eye - p) > 0.0 {
                    pts.push(p);
                }
            }
            for k in 0..=10 {
                pts.push(rim * (k as f32 / 10.0) + Vec3::Z * h);
            }
        }
        let f = fit_resting(&pts, eye).unwrap();
        assert_eq!(f.kind, FitKind::Cylinder);
        assert!((f.size_m[0] - 2.0 * r).abs() < 0.002, "{:?}", f.size_m);
        assert!((f.size_m[2] - h).abs() < 0.001);
    }

    #[test]
    fn an_l_shaped_front_is_completed_behind_on_a_flat_base() {
        // Only the front face of an L-shaped object (no top seen): extruded as deep as wide.
        let eye = Vec3::new(0.0, -1.0, 0.05);
        let mut pts = vec![];
        for i in 0..=40 {
            for k in 0..=40 {
                let (x, z) = (i as f32 * 0.002 - 0.04, k as f32 * 0.002);
                if x < 0.0 || z < 0.03 {
                    pts.push(Vec3::new(x, 0.0, z - 0.001)); // a little noise below the table
                }
            }
        }
        let f = fit_resting(&pts, eye).unwrap();
        assert_eq!(f.kind, FitKind::Hull);
        let mesh = f.shape.to_mesh().unwrap();
        let bb = mesh.world_aabb(&f.world_from_object);
        assert!(bb.min.z.abs() < 1e-6 && bb.size().y > 0.06, "{bb:?}");
        // Four vertices on the table: a four-cornered base.
        let on_table = mesh.vertices.iter().filter(|v| v.z.abs() < 1e-6).count();
        assert_eq!(on_table, 4);
    }

    #[test]
    fn an_obstacle_is_extruded_to_the_table_not_a_cone() {
        // The seen front of a monitor standing 10 cm above the table on a thin foot.
        let pts: Vec<Vec3> = (0..400)
            .map(|i| Vec3::new((i % 20) as f32 * 0.025, 0.3, 0.1 + (i / 20) as f32 * 0.015))
            .collect();
        let f = fit_obstacle(&pts, Vec3::new(0.2, -0.5, 0.6)).unwrap();
        let mesh = f.shape.to_mesh().unwrap();
        let bb = mesh.world_aabb(&f.world_from_object);
        assert!(bb.min.z.abs() < 1e-6, "{bb:?}");
        // Its footprint on the table is as wide as the monitor (no apex).
        let base: Vec<&Vec3> = mesh.vertices.iter().filter(|v| v.z.abs() < 1e-6).collect();
        let wide = base.iter().map(|v| v.x).fold(f32::MIN, f32::max)
            - base.iter().map(|v| v.x).fold(f32::MAX, f32::min);
        assert!(wide > 0.45, "{wide}");
    }

    #[test]
    fn degenerate_clouds_are_none_not_a_panic() {
        assert!(fit_resting(&[], Vec3::Z).is_none());
        let line: Vec<Vec3> = (0..50)
            .map(|i| Vec3::new(i as f32 * 1e-3, 0.0, 0.02))
            .collect();
        assert!(fit_resting(&line, Vec3::Z).is_none());
        let nan = vec![Vec3::NAN; 20];
        assert!(fit_resting(&nan, Vec3::Z).is_none());
        assert!(fit_obstacle(&nan, Vec3::Z).is_none());
    }
}
