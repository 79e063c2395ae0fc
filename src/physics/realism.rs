//! The physical-realism verdict of a placement.

use super::world::{
    collision_shape, table_shape, BodySpec, PhysicsError, SettleConfig, SettleOutcome, World,
};

use super::SettleObserver;
use crate::geometry::Pose3;
use crate::scene::Table;

/// Thresholds of the verdict, with units in their names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealismThresholds {
    /// Deeper initial interpenetration than this is a collision (contact-solver slop is ~mm).
    pub max_penetration_m: f32,
    /// The movable object may move this far from where it was placed while settling.
    pub max_movable_drift_m: f32,
    /// ... and turn this much (a toppled object turns ~90°).
    pub max_movable_turn_rad: f32,
    /// Any other object moving farther than this has been displaced.
    pub max_other_displacement_m: f32,
    pub settle: SettleConfig,
}

impl Default for RealismThresholds {
    fn default() -> Self {
        RealismThresholds {
            max_penetration_m: 0.003,
            max_movable_drift_m: 0.02,
            max_movable_turn_rad: 0.25,
            max_other_displacement_m: 0.01,
            settle: SettleConfig::default(),
        }
    }
}

/// Everything the realism check measured, and its verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct RealismReport {
    /// Deepest initial penetration of the movable object into anything (0 when none).
    pub initial_penetration_m: f32,
    /// What it penetrates deepest: an object id, or 0 for the table.
    pub penetrating: Option<u16>,
    pub settle: SettleOutcome,
    pub movable_drift_m: f32,
    pub movable_turn_rad: f32,
    pub max_other_displacement_m: f32,
    pub most_displaced: Option<u16>,
    pub collision_free: bool,
    pub stable: bool,
    pub others_undisturbed: bool,
    /// Stable, collision-free and no other object displaced.
    pub realistic: bool,
    /// The movable object's id (to tell its fall from the others').
    pub movable_id: u16,
    /// The limits it was judged by (so every failure names the one it broke).
    pub thresholds: RealismThresholds,
}

impl RealismReport {
    /// Why the placement is not realistic (empty when it is).
    pub fn failures(&self) -> Vec<String> {
        let mut out = Vec::new();
        if !self.collision_free {
            let what = match self.penetrating {
                Some(0) => "the table".to_string(),
                Some(id) => format!("object {id}"),
                None => "something".to_string(),
            };
            out.push(format!(
                "collision: penetrates {what} by {:.1} mm",
                self.initial_penetration_m * 1e3
            ));
        }
        let fell = |id: u16| self.settle.fell_off.contains(&id);
        if fell(self.movable_id) {
            out.push("unstable: fell off the table (dropped below its surface)".to_string());
        } else if !self.settle.at_rest {
            out.push(format!(
                "unstable: still moving after {:.2} s",
                self.settle.duration_secs
            ));
        } else if !self.stable {
            let t = &self.thresholds;
            let mut broke = Vec::new();
            if !(self.movable_drift_m <= t.max_movable_drift_m) {
                broke.push(format!(
                    "drifted {:.1} mm (limit {:.0} mm)",
                    self.movable_drift_m * 1e3,
                    t.max_movable_drift_m * 1e3
                ));
            }
            if !(self.movable_turn_rad <= t.max_movable_turn_rad) {
                broke.push(format!(
                    "turned {:.1}° (limit {:.1}°)",
                    self.movable_turn_rad.to_degrees(),
                    t.max_movable_turn_rad.to_degrees()
                ));
            }
            out.push(format!("unstable: {} while settling", broke.join(" and ")));
        }
        let others_fell: Vec<String> = (self.settle.fell_off.iter())
            .filter(|id| **id != self.movable_id)
            .map(|id| format!("object {id}"))
            .collect();
        if !others_fell.is_empty() {
            out.push(format!(
                "others displaced: {} fell off the table",
                others_fell.join(", ")
            ));
        } else if !self.others_undisturbed {
            out.push(format!(
                "others displaced: object {} moved {:.1} mm",
                self.most_displaced.unwrap_or(0),
                self.max_other_displacement_m * 1e3
            ));
        }
        out
    }
}

/// How far physics guidance keeps a shape from what it rests on (the table, and the object
/// `support` when it is to stand on one) and from the other objects (whose unseen backs reach
/// further than their seen surfaces), metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    pub table_m: f32,
    pub objects_m: f32,
    /// An object the shape is to rest on: kept at `table_m`, like the table.
    pub support: Option<u16>,
}

impl Clearance {
    /// The same clearance from everything.
    pub fn uniform(m: f32) -> Clearance {
        Clearance {
            table_m: m,
            objects_m: m,
            support: None,
        }
    }

    /// The clearance from obstacle `id` (0: the table).
    fn of(self, id: u16) -> f32 {
        if id == 0 || self.support == Some(id) {
            self.table_m
        } else {
            self.objects_m
        }
    }
}

/// The table and the other objects as collision shapes, built once, for penetration queries.
pub struct Obstacles {
    shapes: Vec<(u16, parry3d::shape::SharedShape, Pose3)>,
}

impl Obstacles {
    pub fn new(table: &Table, others: &[BodySpec]) -> Result<Obstacles, PhysicsError> {
        let (tshape, tpose) = table_shape(table);
        let mut shapes = vec![(0, tshape, tpose)];
        for o in others {
            shapes.push((o.id, collision_shape(o.id, o.shape)?, o.world_from_object));
        }
        Ok(Obstacles { shapes })
    }

    /// Deepest penetration of `shape` at `pose` into any obstacle (0 when apart), and into
    /// what: an object id, or 0 for the table.
    pub fn penetration_m(
        &self,
        shape: &dyn parry3d::shape::Shape,
        pose: &Pose3,
    ) -> (f32, Option<u16>) {
        let mut deepest = (0.0f32, None);
        for (id, s, p) in &self.shapes {
            if let Ok(Some(c)) = parry3d::query::contact(pose, shape, p, s.as_ref(), 0.0) {
                if -c.dist > deepest.0 {
                    deepest = (-c.dist, Some(*id));
                }
            }
        }
        deepest
    }

    /// The distance from `shape` at `pose` to the nearest other object (the table not counted),
    /// up to `max_m` (also when there is none): how much room a placement leaves the parts of
    /// its neighbours the camera did not see.
    pub fn object_gap_m(&self, shape: &dyn parry3d::shape::Shape, pose: &Pose3, max_m: f32) -> f32 {
        self.object_gap_except_m(shape, pose, max_m, None)
    }

    /// [`Self::object_gap_m`] with object `except` (what the shape rests on) not counted.
    pub fn object_gap_except_m(
        &self,
        shape: &dyn parry3d::shape::Shape,
        pose: &Pose3,
        max_m: f32,
        except: Option<u16>,
    ) -> f32 {
        self.shapes
            .iter()
            .filter(|(id, _, _)| *id != 0 && Some(*id) != except)
            .filter_map(|(_, s, p)| parry3d::query::distance(pose, shape, p, s.as_ref()).ok())
            .map(|d| d.distance)
            .fold(max_m, f32::min)
            .max(0.0)
    }

    /// The total penetration of `shape` at `pose` closer than the clearance to the obstacles
    /// (the cost physics guidance descends, metres) and the translation that resolves it to
    /// first order: each contact pushes along its normal by its depth below the clearance.
    pub fn separation_m(
        &self,
        shape: &dyn parry3d::shape::Shape,
        pose: &Pose3,
        clearance: Clearance,
    ) -> (f32, glamx::Vec3) {
        let mut cost = 0.0f32;
        let mut push = glamx::Vec3::ZERO;
        for (id, s, p) in &self.shapes {
            let clearance_m = clearance.of(*id);
            if let Ok(Some(c)) = parry3d::query::contact(pose, shape, p, s.as_ref(), clearance_m) {
                let depth = clearance_m - c.dist;
                if depth > 0.0 {
                    cost += depth;
                    // normal1 points from the movable shape towards the obstacle.
                    let n = glamx::Vec3::new(c.normal1.x, c.normal1.y, c.normal1.z);
                    push -= n * depth;
                }
            }
        }
        (cost, push)
    }

    /// How far `shape` at `pose` can fall straight down before it touches anything (the table
    /// included), up to `max_m`; `None` when nothing is below within `max_m`.
    pub fn drop_m(
        &self,
        shape: &dyn parry3d::shape::Shape,
        pose: &Pose3,
        max_m: f32,
    ) -> Option<f32> {
        let options = parry3d::query::ShapeCastOptions::with_max_time_of_impact(max_m);
        let down = glamx::Vec3::new(0.0, 0.0, -1.0);
        self.shapes
            .iter()
            .filter_map(|(_, s, p)| {
                parry3d::query::cast_shapes(
                    pose,
                    down,
                    shape,
                    p,
                    glamx::Vec3::ZERO,
                    s.as_ref(),
                    options,
                )
                .ok()
                .flatten()
                .map(|hit| hit.time_of_impact)
            })
            .min_by(f32::total_cmp)
    }

    /// What physics guidance descends: penetration closer than `clearance_m` (each contact
    /// pushes along its normal, [`Self::separation_m`]) and, where nothing penetrates, the
    /// unsupported height (the object would fall: it is pushed down to rest `clearance_m` above
    /// what is below it). Returns (cost_m, push).
    pub fn guidance_push_m(
        &self,
        shape: &dyn parry3d::shape::Shape,
        pose: &Pose3,
        clearance: Clearance,
    ) -> (f32, glamx::Vec3) {
        let clearance_m = clearance.table_m;
        let (cost, push) = self.separation_m(shape, pose, clearance);
        if cost > 0.0 {
            return (cost, push);
        }
        match self.drop_m(shape, pose, 0.5) {
            Some(gap) if gap > clearance_m => (
                gap - clearance_m,
                glamx::Vec3::new(0.0, 0.0, clearance_m - gap),
            ),
            _ => (0.0, glamx::Vec3::ZERO),
        }
    }
}

/// Places `movable` among `others` (at their current poses) and simulates: the paper's check.
pub fn check_placement(
    table: &Table,
    others: &[BodySpec],
    movable: &BodySpec,
    thresholds: &RealismThresholds,
    observer: &mut dyn SettleObserver,
) -> Result<RealismReport, PhysicsError> {
    let obstacles = Obstacles::new(table, others)?;
    let (initial_penetration_m, penetrating) = obstacles.penetration_m(
        collision_shape(movable.id, movable.shape)?.as_ref(),
        &movable.world_from_object,
    );
    let mut specs: Vec<BodySpec> = others.to_vec();
    specs.push(*movable);
    let mut world = World::new(table, &specs)?;
    let settle = world.settle(&thresholds.settle, observer);

    let mut movable_drift_m = f32::INFINITY;
    let mut movable_turn_rad = f32::INFINITY;
    let mut max_other_displacement_m = 0.0f32;
    let mut most_displaced = None;
    for s in &settle.final_states {
        let start = specs
            .iter()
            .find(|b| b.id == s.id)
            .map(|b| b.world_from_object)
            .unwrap_or(s.pose);
        let moved = (s.pose.translation - start.translation).length();
        if s.id == movable.id {
            movable_drift_m = moved;
            movable_turn_rad = s.pose.rotation.angle_between(start.rotation);
        } else if moved > max_other_displacement_m || (moved.is_nan() && most_displaced.is_none()) {
            max_other_displacement_m = moved;
            most_displaced = Some(s.id);
        }
    }
    let collision_free = initial_penetration_m <= thresholds.max_penetration_m;
    let stable = settle.at_rest
        && movable_drift_m <= thresholds.max_movable_drift_m
        && movable_turn_rad <= thresholds.max_movable_turn_rad;
    let others_fell = settle.fell_off.iter().any(|id| *id != movable.id);
    let others_undisturbed =
        !others_fell && max_other_displacement_m <= thresholds.max_other_displacement_m;
    Ok(RealismReport {
        initial_penetration_m,
        penetrating,
        settle,
        movable_drift_m,
        movable_turn_rad,
        max_other_displacement_m,
        most_displaced,
        collision_free,
        stable,
        others_undisturbed,
        realistic: collision_free && stable && others_undisturbed,
        movable_id: movable.id,
        thresholds: *thresholds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::Shape;
    use crate::geometry::Vec3;
    use crate::physics::TrajectoryRecorder;

    fn table() -> Table {
        Table {
            size_m: [1.0, 1.0],
            color_rgb: [0; 3],
        }
    }

    /// A 6 cm box (object 1) at the origin as the only obstacle, and a 5 cm box's shape.
    fn box_beside_box() -> (Obstacles, parry3d::shape::SharedShape) {
        let other = Shape::Box { size_m: [0.06; 3] };
        let obstacles =
            Obstacles::new(&table(), &[BodySpec::dynamic(1, &other, Pose3::IDENTITY)]).unwrap();
        let shape = collision_shape(2, &Shape::Box { size_m: [0.05; 3] }).unwrap();
        (obstacles, shape)
    }

    /// Guidance keeps its object clearance from other objects, and only the table's from the
    /// table and from the object "on top of" stands the shape on.
    #[test]
    fn the_object_clearance_applies_to_neighbours_not_to_what_the_shape_rests_on() {
        let (obstacles, shape) = box_beside_box();
        let wide = Clearance {
            objects_m: 0.015,
            ..Clearance::uniform(0.001)
        };
        // On the table, 5 mm beside the neighbour: pushed sideways only, by the 10 mm it lacks.
        let beside = Pose3::from_translation(Vec3::new(0.06, 0.0, 0.001));
        let (cost, push) = obstacles.separation_m(shape.as_ref(), &beside, wide);
        assert!((cost - 0.010).abs() < 1e-3, "cost {cost}");
        assert!(push.x > 0.009 && push.z.abs() < 1e-4, "push {push:?}");
        let narrow = Clearance::uniform(0.001);
        assert_eq!(
            obstacles.separation_m(shape.as_ref(), &beside, narrow).0,
            0.0
        );
        // On top of the neighbour, it being the support: kept 1 mm above it, not 15.
        let on_top = Pose3::from_translation(Vec3::new(0.0, 0.0, 0.0605));
        let support = Clearance {
            support: Some(1),
            ..wide
        };
        assert!(obstacles.separation_m(shape.as_ref(), &on_top, support).0 < 1e-3);
        assert!(obstacles.separation_m(shape.as_ref(), &on_top, wide).0 > 0.01);
        // Room: the gap to the nearest object, capped; the table is not an object.
        assert!((obstacles.object_gap_m(shape.as_ref(), &beside, 0.04) - 0.005).abs() < 1e-4);
        let far = Pose3::from_translation(Vec3::new(0.3, 0.0, 0.001));
        assert_eq!(obstacles.object_gap_m(shape.as_ref(), &far, 0.04), 0.04);
    }

    /// Physics guidance follows this: moving by the push resolves the contacts it measured.
    #[test]
    fn separation_push_resolves_overlap_with_objects_and_the_table() {
        let (obstacles, shape) = box_beside_box();
        // 1 cm into the other box sideways and 4 mm into the table (origins at the base).
        let pose = Pose3::from_translation(Vec3::new(0.045, 0.0, -0.004));
        let (cost, push) = obstacles.separation_m(shape.as_ref(), &pose, Clearance::uniform(0.001));
        assert!(cost > 0.01, "cost {cost}");
        assert!(push.x > 0.005 && push.z > 0.003, "push {push:?}");
        let mut p = pose;
        for _ in 0..3 {
            let (_, push) = obstacles.separation_m(shape.as_ref(), &p, Clearance::uniform(0.001));
            p.translation += push;
        }
        let (after, _) = obstacles.separation_m(shape.as_ref(), &p, Clearance::uniform(0.001));
        assert!(after < 1e-4, "cost after pushing {after}");
        assert!(obstacles.penetration_m(shape.as_ref(), &p).0 < 1e-4);
        // Apart: no cost, no push.
        let far = Pose3::from_translation(Vec3::new(0.3, 0.3, 0.01));
        assert_eq!(
            obstacles
                .separation_m(shape.as_ref(), &far, Clearance::uniform(0.001))
                .0,
            0.0
        );
        // Floating: guidance pushes down to rest on what is below (the table here: 9 mm gap;
        // above the other box: its top at 6 cm).
        let (cost, push) =
            obstacles.guidance_push_m(shape.as_ref(), &far, Clearance::uniform(0.001));
        assert!(
            (cost - 0.009).abs() < 5e-4 && (push.z + 0.009).abs() < 5e-4,
            "{cost} {push:?}"
        );
        let above = Pose3::from_translation(Vec3::new(0.0, 0.0, 0.1));
        let (_, push) =
            obstacles.guidance_push_m(shape.as_ref(), &above, Clearance::uniform(0.001));
        assert!(
            (push.z + 0.039).abs() < 1e-3,
            "lands on the other box: {push:?}"
        );
        // Resting: nothing to do.
        let resting = Pose3::from_translation(Vec3::new(0.3, 0.3, 0.001));
        assert!(
            obstacles
                .guidance_push_m(shape.as_ref(), &resting, Clearance::uniform(0.001))
                .0
                < 1e-4
        );
    }

    #[test]
    fn resting_placement_beside_another_is_realistic() {
        let (a, b) = (
            Shape::Box { size_m: [0.06; 3] },
            Shape::Box { size_m: [0.05; 3] },
        );
        let other = BodySpec::dynamic(1, &a, Pose3::IDENTITY);
        let mov = BodySpec::dynamic(2, &b, Pose3::from_translation(Vec3::new(-0.15, 0.0, 0.001)));
        let mut traj = TrajectoryRecorder::default();
        let r = check_placement(
            &table(),
            &[other],
            &mov,
            &RealismThresholds::default(),
            &mut traj,
        )
        .unwrap();
        assert!(r.realistic, "{:?}", r.failures());
        assert_eq!(traj.states.len(), r.settle.steps + 1);
        assert_eq!(traj.states[0].len(), 2);
    }

    #[test]
    fn interpenetrating_placement_is_a_collision() {
        let (a, b) = (
            Shape::Box { size_m: [0.06; 3] },
            Shape::Box { size_m: [0.05; 3] },
        );
        let other = BodySpec::dynamic(1, &a, Pose3::IDENTITY);
        let mov = BodySpec::dynamic(2, &b, Pose3::from_translation(Vec3::new(0.03, 0.0, 0.0)));
        let r = check_placement(
            &table(),
            &[other],
            &mov,
            &RealismThresholds::default(),
            &mut (),
        )
        .unwrap();
        assert!(!r.collision_free && !r.realistic);
        assert_eq!(r.penetrating, Some(1));
        assert!(r.failures()[0].starts_with("collision"));
    }

    #[test]
    fn placement_in_mid_air_is_unstable() {
        let b = Shape::Box { size_m: [0.05; 3] };
        let mov = BodySpec::dynamic(2, &b, Pose3::from_translation(Vec3::new(0.0, 0.0, 0.2)));
        let r =
            check_placement(&table(), &[], &mov, &RealismThresholds::default(), &mut ()).unwrap();
        assert!(r.collision_free && !r.stable && !r.realistic);
    }

    /// Regression: the verdict said "drifted 1.2 mm and turned 14.6°" whichever limit broke,
    /// and the CLI summary only "realistic NO".
    #[test]
    fn a_turn_alone_is_named_as_the_failing_check() {
        // A cube tilted 25° on one edge falls flat: it turns, and drifts within a loose limit.
        let b = Shape::Box { size_m: [0.05; 3] };
        let tilt = 25f32.to_radians();
        let pose = Pose3::from_parts(
            // The low edge just above the table.
            Vec3::new(0.0, 0.0, 0.025 * tilt.sin() + 0.0005),
            crate::geometry::Quat::from_rotation_y(tilt),
        );
        let mov = BodySpec::dynamic(2, &b, pose);
        let loose = RealismThresholds {
            max_movable_drift_m: 0.2,
            ..Default::default()
        };
        let r = check_placement(&table(), &[], &mov, &loose, &mut ()).unwrap();
        let f = r.failures();
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(
            f[0].contains("turned") && f[0].contains("limit 14.3°"),
            "{f:?}"
        );
        assert!(!f[0].contains("drifted"), "{f:?}");
    }

    #[test]
    fn tall_thin_object_on_its_edge_topples() {
        // A 2x2x20 cm stick tilted 30° about y, corner on the table: it falls over.
        let stick = Shape::Box {
            size_m: [0.02, 0.02, 0.2],
        };
        let pose = Pose3::from_parts(
            Vec3::new(0.0, 0.0, 0.009),
            crate::geometry::Quat::from_rotation_y(0.5),
        );
        let mov = BodySpec::dynamic(2, &stick, pose);
        let r =
            check_placement(&table(), &[], &mov, &RealismThresholds::default(), &mut ()).unwrap();
        assert!(!r.stable, "{r:?}");
    }
}
