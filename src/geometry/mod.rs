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
pub mod support;

pub use mesh::{Aabb, Mesh, MeshError};
pub use pose::{
    gram_schmidt, pose9_from_pose, pose_from_pose9, pose_from_xyzw, pose_to_xyzw, tilt_rad,
    yaw_pose, Pose9Error, PoseJson,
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

/// The smallest-area rectangle enclosing `points` (its four corners): one side lies along an
/// edge of their convex hull, so trying each edge's direction finds it.
pub fn min_area_rectangle(points: &[[f32; 2]]) -> [[f32; 2]; 4] {
    let hull = convex_hull_2d(points);
    let mut best: Option<(f32, [[f32; 2]; 4])> = None;
    for i in 0..hull.len() {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        let (ux, uy) = if len > 1e-9 {
            (dx / len, dy / len)
        } else {
            (1.0, 0.0)
        };
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for p in &hull {
            let (s, t) = (p[0] * ux + p[1] * uy, -p[0] * uy + p[1] * ux);
            lo = [lo[0].min(s), lo[1].min(t)];
            hi = [hi[0].max(s), hi[1].max(t)];
        }
        let area = (hi[0] - lo[0]) * (hi[1] - lo[1]);
        let corner = |s: f32, t: f32| [s * ux - t * uy, s * uy + t * ux];
        let rect = [
            corner(lo[0], lo[1]),
            corner(hi[0], lo[1]),
            corner(hi[0], hi[1]),
            corner(lo[0], hi[1]),
        ];
        if best.is_none_or(|(a, _)| area < a) {
            best = Some((area, rect));
        }
    }
    best.map(|(_, r)| r).unwrap_or([[0.0; 2]; 4])
}

/// A rectangle inside the convex hull of `points`: the smallest enclosing rectangle
/// ([`min_area_rectangle`]) shrunk about its centre until its corners are inside the hull
/// (a box keeps its whole footprint; a round one gets its inscribed square).
pub fn base_rectangle(points: &[[f32; 2]]) -> [[f32; 2]; 4] {
    let hull = convex_hull_2d(points);
    let rect = min_area_rectangle(points);
    if hull.len() < 3 {
        return rect;
    }
    let inside = |p: [f32; 2]| {
        (0..hull.len()).all(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2))
                .sqrt()
                .max(1e-9);
            // Signed distance inside the edge, metres (10 µm of slack).
            ((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])) / len >= -1e-5
        })
    };
    let c = [
        rect.iter().map(|p| p[0]).sum::<f32>() / 4.0,
        rect.iter().map(|p| p[1]).sum::<f32>() / 4.0,
    ];
    let scaled = |s: f32| rect.map(|p| [c[0] + s * (p[0] - c[0]), c[1] + s * (p[1] - c[1])]);
    let (mut lo, mut hi) = (0.0f32, 1.0f32);
    if scaled(1.0).iter().all(|p| inside(*p)) {
        return rect;
    }
    for _ in 0..24 {
        let mid = 0.5 * (lo + hi);
        if scaled(mid).iter().all(|p| inside(*p)) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    scaled(lo)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_rectangle_keeps_a_box_footprint_and_stays_inside_a_disc() {
        // A 6 x 4 cm rectangle turned by 0.3 rad: the base is that rectangle.
        let (c, s) = (0.3f32.cos(), 0.3f32.sin());
        let rect: Vec<[f32; 2]> = (0..200)
            .map(|i| {
                let (u, v) = (
                    (i % 20) as f32 / 19.0 * 0.06 - 0.03,
                    (i / 20) as f32 / 9.0 * 0.04 - 0.02,
                );
                [c * u - s * v, s * u + c * v]
            })
            .collect();
        let area = |r: &[[f32; 2]; 4]| {
            let e =
                |a: [f32; 2], b: [f32; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            e(r[0], r[1]) * e(r[1], r[2])
        };
        let b = base_rectangle(&rect);
        assert!((area(&b) - 0.06 * 0.04).abs() < 1e-4, "area {}", area(&b));
        // A disc of radius 5 cm: the base is inside it (no corner beyond the radius).
        let disc: Vec<[f32; 2]> = (0..360)
            .map(|i| {
                let a = (i as f32).to_radians();
                [0.05 * a.cos(), 0.05 * a.sin()]
            })
            .collect();
        // No points: an empty rectangle, not a panic.
        assert_eq!(min_area_rectangle(&[]), [[0.0; 2]; 4]);
        assert_eq!(base_rectangle(&[]), [[0.0; 2]; 4]);
        let b = base_rectangle(&disc);
        assert!(
            b.iter()
                .all(|p| (p[0] * p[0] + p[1] * p[1]).sqrt() <= 0.0501),
            "{b:?}"
        );
        assert!(area(&b) > 0.8 * 2.0 * 0.05 * 0.05, "area {}", area(&b));
    }
}
