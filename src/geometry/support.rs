//! The height a body rests at over the surfaces a camera saw: the one definition of the
//! "above support" height target of the goal-pose model (`sport.height = above-support`).
//!
//! A model with that target predicts the movable object's height *above whatever is under it*
//! instead of its absolute height, so "on top of" needs no learned stacking height: the seen top
//! of the reference is under the object, and the decoded height is that top plus the small
//! offset the network predicts (the paper's outlook, "encoding the gravitational field").
//!
//! The rule, shared with `training/sport_train/support.py` (pinned by the same fixture in both
//! test suites): every other object stands as a prism at its seen top over the
//! [`SUPPORT_CELL_M`] cells its cloud points fall in (a bowl's or basket's inside is seen low,
//! but what rests on it rests on its rim; the table is height 0 everywhere); the movable cloud,
//! and its shadow on the object's base (z = 0 of the object frame, where the crate's frame
//! convention puts the base, since a view from above misses the bottom millimetres), rotated as
//! the pose says and moved to its xy, covers some cells; the object rests at
//! `max(height of the covered cells) - (lowest rotated point)`, i.e. its footprint is treated
//! as a prism standing on the highest seen surface under any part of it. Only what a
//! robot has goes in: the segmented clouds and their (observed) frames.
//!
//! The columns rule (`sport.height = above-columns`, [`SupportMap::from_columns`]) adds each
//! object's whole footprint, the convex hull of its points' xy, at its seen top: the cells alone
//! leave a deep basket's unseen floor at the table, so a goal "on the basket" sank into it (15
//! of 19 such instances failed on the dev seed, 2026-12-21). On the training goals it agrees
//! with the cells rule in 99.7% of instances and is nearer the true resting height where not.

use super::{Quat, Vec2, Vec3};
use std::collections::HashMap;

/// The height map's cell size. Measured on 40,000 generated goals: 5 mm cells put 97% of the
/// true "on top of" and "between" goals and 99% of the planar ones within 5 mm of the resting
/// height (1 cm cells: 99% / 91%, as a neighbour within a cell lifts the object).
pub const SUPPORT_CELL_M: f32 = 0.005;

/// Per cell of the table plane, the seen top of the highest object with a point in it (see the
/// module docs).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SupportMap {
    cells: HashMap<(i32, i32), f32>,
    /// With [`SupportMap::from_columns`]: each object's footprint (the convex hull of its
    /// points' xy, counter-clockwise) and its seen top.
    columns: Vec<(Vec<Vec2>, f32)>,
}

fn cell_of(x: f32, y: f32) -> (i32, i32) {
    (
        (x / SUPPORT_CELL_M).floor() as i32,
        (y / SUPPORT_CELL_M).floor() as i32,
    )
}

impl SupportMap {
    /// A height map of objects' clouds (each one object's points, table frame, z up): every
    /// cell an object's point falls in stands at that object's highest point. Points at or
    /// below the table and non-finite ones add nothing.
    pub fn from_objects<'a>(objects: impl IntoIterator<Item = &'a [Vec3]>) -> SupportMap {
        SupportMap::build(objects, false)
    }

    /// [`SupportMap::from_objects`], and each object also stands at its seen top over every
    /// cell whose centre is inside the convex hull of its points' xy (`sport.height =
    /// above-columns`): a basket whose floor the camera did not see holds what rests on it at
    /// its rim, where the cells alone would put it on the table inside. The same rule as
    /// `resting_z(..., columns=True)` in `training/sport_train/support.py`.
    pub fn from_columns<'a>(objects: impl IntoIterator<Item = &'a [Vec3]>) -> SupportMap {
        SupportMap::build(objects, true)
    }

    fn build<'a>(objects: impl IntoIterator<Item = &'a [Vec3]>, columns: bool) -> SupportMap {
        let mut map = SupportMap::default();
        for points in objects {
            let seen = || points.iter().filter(|p| p.is_finite() && p.z > 0.0);
            let Some(top) = seen().map(|p| p.z).reduce(f32::max) else {
                continue;
            };
            for p in seen() {
                let cell = map.cells.entry(cell_of(p.x, p.y)).or_insert(0.0);
                *cell = cell.max(top);
            }
            if columns {
                let hull = convex_hull_2d(seen().map(|p| p.truncate()).collect());
                if hull.len() >= 3 {
                    map.columns.push((hull, top));
                }
            }
        }
        map
    }

    /// The highest column top over the cell that holds `(x, y)` (its centre inside the hull).
    fn column_top(&self, x: f32, y: f32) -> Option<f32> {
        let (i, j) = cell_of(x, y);
        let centre = Vec2::new(
            (i as f32 + 0.5) * SUPPORT_CELL_M,
            (j as f32 + 0.5) * SUPPORT_CELL_M,
        );
        self.columns
            .iter()
            .filter(|(hull, _)| inside_hull(hull, centre))
            .map(|(_, top)| *top)
            .reduce(f32::max)
    }

    /// How many cells hold a seen surface.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The z at which an object's frame origin rests when the object, with cloud
    /// `cloud_in_object` (its own frame), is turned by `rotation` and stands at `xy`.
    /// An empty cloud rests at 0 (the table).
    pub fn resting_z_m(&self, cloud_in_object: &[Vec3], rotation: Quat, xy: Vec2) -> f32 {
        let mut surface_m = 0.0f32;
        let mut lowest_m = f32::INFINITY;
        // Each point and its shadow on the object's base (z = 0 of its frame, where the frame
        // convention puts the base): a cloud seen from above misses the bottom few mm.
        let base = |p: &Vec3| Vec3::new(p.x, p.y, 0.0);
        for q in cloud_in_object
            .iter()
            .flat_map(|p| [rotation * *p, rotation * base(p)])
        {
            lowest_m = lowest_m.min(q.z);
            if let Some(h) = self.cells.get(&cell_of(q.x + xy.x, q.y + xy.y)) {
                surface_m = surface_m.max(*h);
            }
            if !self.columns.is_empty() {
                if let Some(h) = self.column_top(q.x + xy.x, q.y + xy.y) {
                    surface_m = surface_m.max(h);
                }
            }
        }
        if lowest_m.is_finite() {
            surface_m - lowest_m
        } else {
            0.0
        }
    }
}

/// The convex hull of `points`, counter-clockwise, without collinear points (Andrew's
/// monotone chain, as `hull_2d` in support.py); fewer than 3 points when it spans no area.
pub fn convex_hull_2d(mut points: Vec<Vec2>) -> Vec<Vec2> {
    points.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    points.dedup();
    if points.len() < 3 {
        return points;
    }
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let half = |pts: &mut dyn Iterator<Item = Vec2>| {
        let mut out: Vec<Vec2> = Vec::new();
        for p in pts {
            while out.len() >= 2 && cross(out[out.len() - 2], out[out.len() - 1], p) <= 0.0 {
                out.pop();
            }
            out.push(p);
        }
        out.pop();
        out
    };
    let mut hull = half(&mut points.iter().copied());
    hull.extend(half(&mut points.iter().rev().copied()));
    hull
}

/// Whether `p` lies in the counter-clockwise convex `hull`, edges included.
fn inside_hull(hull: &[Vec2], p: Vec2) -> bool {
    hull.len() >= 3
        && (0..hull.len()).all(|k| {
            let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
            (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x) >= 0.0
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fixture `training/tests/test_support.py` pins too: a 6 cm box reference whose top
    /// was seen at 0.085 m (and side points at 0.03 m), a cube movable seen from 0.004 m up to
    /// 0.05 m.
    fn fixture() -> (SupportMap, Vec<Vec3>) {
        let (reference, movable) = fixture_points();
        (SupportMap::from_objects([&reference[..]]), movable)
    }

    fn fixture_points() -> (Vec<Vec3>, Vec<Vec3>) {
        let mut reference = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                let (x, y) = (0.1025 + 0.0105 * i as f32, 0.2025 + 0.0105 * j as f32);
                reference.push(Vec3::new(x, y, 0.085));
                reference.push(Vec3::new(x, y - 0.0005, 0.03)); // a side point below the top
            }
        }
        let movable = vec![
            Vec3::new(-0.02, -0.02, 0.004),
            Vec3::new(0.02, -0.02, 0.004),
            Vec3::new(0.02, 0.02, 0.05),
            Vec3::new(-0.02, 0.02, 0.05),
            Vec3::new(0.0, 0.0, 0.05),
        ];
        (reference, movable)
    }

    #[test]
    fn an_object_over_the_reference_rests_on_its_seen_top() {
        let (map, movable) = fixture();
        let z = map.resting_z_m(&movable, Quat::IDENTITY, Vec2::new(0.13, 0.23));
        assert!((z - 0.085).abs() < 1e-6, "{z}");
    }

    #[test]
    fn an_object_beside_everything_rests_on_the_table() {
        let (map, movable) = fixture();
        let z = map.resting_z_m(&movable, Quat::IDENTITY, Vec2::new(-0.2, 0.0));
        assert!(z.abs() < 1e-6, "{z}");
    }

    #[test]
    fn a_turned_object_rests_on_its_lowest_turned_point() {
        let (map, movable) = fixture();
        // Upside down: the points seen at 0.05 m are now the lowest, at -0.05 m.
        let flip = Quat::from_rotation_x(std::f32::consts::PI);
        let z = map.resting_z_m(&movable, flip, Vec2::new(-0.2, 0.0));
        assert!((z - 0.05).abs() < 1e-5, "{z}");
    }

    #[test]
    fn one_overlapping_corner_is_enough_to_stand_on() {
        let (map, movable) = fixture();
        // Only the (0.02, 0.02) corner lands over the reference's first cell.
        let z = map.resting_z_m(&movable, Quat::IDENTITY, Vec2::new(0.0830, 0.1830));
        assert!((z - 0.085).abs() < 1e-6, "{z}");
    }

    #[test]
    fn a_bowl_holds_what_rests_on_it_at_its_rim() {
        // Rim points seen at 6 cm around an inside seen at 1 cm; the cube's centre point is over
        // the inside.
        let mut bowl = Vec::new();
        for i in 0..8 {
            let a = i as f32 * std::f32::consts::TAU / 8.0;
            bowl.push(Vec3::new(0.0525 * a.cos(), 0.0525 * a.sin(), 0.06));
            bowl.push(Vec3::new(0.0125 * a.cos(), 0.0125 * a.sin(), 0.01));
        }
        let map = SupportMap::from_objects([&bowl[..]]);
        let (_, movable) = fixture_points();
        let z = map.resting_z_m(&movable, Quat::IDENTITY, Vec2::new(0.0126, 0.0001));
        assert!((z - 0.06).abs() < 1e-6, "{z}");
    }

    #[test]
    fn table_points_nan_and_an_empty_cloud_add_nothing() {
        let map = SupportMap::from_objects([&[
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, -0.01),
            Vec3::new(f32::NAN, 0.0, 0.1),
        ][..]]);
        assert!(map.is_empty());
        assert_eq!(map.resting_z_m(&[], Quat::IDENTITY, Vec2::ZERO), 0.0);
    }

    /// The basket of `test_support.py`: rim (0.1 m) and walls seen, the floor not.
    fn basket() -> Vec<Vec3> {
        (0..24)
            .flat_map(|k| {
                let a = k as f32 * std::f32::consts::TAU / 24.0;
                [
                    Vec3::new(0.08 * a.cos(), 0.08 * a.sin(), 0.1),
                    Vec3::new(0.079 * a.cos(), 0.079 * a.sin(), 0.05),
                ]
            })
            .collect()
    }

    #[test]
    fn an_unseen_basket_floor_is_the_table_to_the_cells_rule_and_the_rim_to_the_columns() {
        let (_, movable) = fixture_points();
        let b = basket();
        let cells = SupportMap::from_objects([&b[..]]);
        let columns = SupportMap::from_columns([&b[..]]);
        let at =
            |m: &SupportMap, x: f32| m.resting_z_m(&movable, Quat::IDENTITY, Vec2::new(x, 0.0));
        assert!(at(&cells, 0.0).abs() < 1e-6);
        assert!((at(&columns, 0.0) - 0.1).abs() < 1e-6);
        assert!(
            at(&columns, 0.3).abs() < 1e-6,
            "beside the basket: the table"
        );
    }

    #[test]
    fn columns_agree_with_cells_on_the_box_fixture() {
        let (reference, movable) = fixture_points();
        let cells = SupportMap::from_objects([&reference[..]]);
        let columns = SupportMap::from_columns([&reference[..]]);
        for xy in [
            Vec2::new(0.13, 0.23),
            Vec2::new(-0.2, 0.0),
            Vec2::new(0.0830, 0.1830),
        ] {
            let (a, b) = (
                cells.resting_z_m(&movable, Quat::IDENTITY, xy),
                columns.resting_z_m(&movable, Quat::IDENTITY, xy),
            );
            assert!((a - b).abs() < 1e-6, "{xy:?}: {a} vs {b}");
        }
    }

    #[test]
    fn hull_2d_is_counter_clockwise_without_collinear_or_inner_points() {
        let v = |x: f32, y: f32| Vec2::new(x, y);
        let square = vec![
            v(0.0, 0.0),
            v(1.0, 0.0),
            v(1.0, 1.0),
            v(0.0, 1.0),
            v(0.5, 0.0),
            v(0.5, 0.5),
            v(0.0, 0.0),
        ];
        let h = convex_hull_2d(square);
        assert_eq!(h.len(), 4, "{h:?}");
        let area: f32 = (0..h.len())
            .map(|i| {
                let (a, b) = (h[(i + h.len() - 1) % h.len()], h[i]);
                0.5 * (a.x * b.y - b.x * a.y)
            })
            .sum();
        assert!((area - 1.0).abs() < 1e-6, "{area}");
        assert!(inside_hull(&h, v(0.5, 0.5)) && inside_hull(&h, v(1.0, 0.5)));
        assert!(!inside_hull(&h, v(1.5, 0.5)));
        assert!(convex_hull_2d(vec![v(0.0, 0.0), v(1.0, 1.0), v(2.0, 2.0)]).len() < 3);
    }
}
