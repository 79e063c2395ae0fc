//! The rapier world and settling.

use super::{BodyState, SettleObserver};
use crate::assets::Shape;
use crate::geometry::{Pose3, Vec3};
use crate::scene::TABLE_THICKNESS_M;
use crate::scene::{SceneObject, Table};
use rapier3d::prelude::*;

/// Friction of every contact; tabletop objects on wood or cloth.
const FRICTION: f32 = 0.8;
/// Density of the objects, kg/m³ (hollow household objects are light).
const DENSITY_KG_PER_M3: f32 = 400.0;

#[derive(Debug, thiserror::Error)]
pub enum PhysicsError {
    #[error("object {0}: cannot build a collision shape ({1})")]
    Shape(u16, String),
    #[error("object {0} has a non-finite pose")]
    NonFinitePose(u16),
}

/// When a settle stops and what counts as at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleConfig {
    pub dt_secs: f32,
    pub max_duration_secs: f32,
    /// At rest: every body's linear speed below this...
    pub rest_linear_speed_mps: f32,
    /// ...and angular speed below this...
    pub rest_angular_speed_radps: f32,
    /// ...for this long.
    pub rest_hold_secs: f32,
    /// A dynamic body whose base (its origin) drops this far below the table surface has fallen
    /// off the table: the settle ends there with that verdict (a captured table is finite, and
    /// nothing below it would stop the fall).
    pub fall_below_m: f32,
}

impl Default for SettleConfig {
    fn default() -> Self {
        SettleConfig {
            dt_secs: 1.0 / 60.0,
            max_duration_secs: 2.5,
            rest_linear_speed_mps: 0.01,
            rest_angular_speed_radps: 0.1,
            rest_hold_secs: 0.25,
            fall_below_m: 0.05,
        }
    }
}

/// A body to put into the world.
#[derive(Debug, Clone, Copy)]
pub struct BodySpec<'a> {
    pub id: u16,
    pub shape: &'a Shape,
    pub world_from_object: Pose3,
    /// A static obstacle: a fixed body, never moved by the settle.
    pub fixed: bool,
}

impl<'a> BodySpec<'a> {
    /// A dynamic body of `shape` at `world_from_object`.
    pub fn dynamic(id: u16, shape: &'a Shape, world_from_object: Pose3) -> Self {
        BodySpec {
            id,
            shape,
            world_from_object,
            fixed: false,
        }
    }
    /// The object at its scene pose.
    pub fn of(o: &'a SceneObject) -> Self {
        BodySpec {
            id: o.id,
            shape: &o.shape,
            world_from_object: o.world_from_object,
            fixed: o.fixed,
        }
    }
    /// The object at another pose.
    pub fn at(o: &'a SceneObject, world_from_object: Pose3) -> Self {
        BodySpec {
            world_from_object,
            ..Self::of(o)
        }
    }
    /// Every object but `except`, at its scene pose.
    pub fn all_except(objects: &'a [SceneObject], except: u16) -> Vec<Self> {
        objects
            .iter()
            .filter(|o| o.id != except)
            .map(Self::of)
            .collect()
    }
}

/// How a settle ended.
#[derive(Debug, Clone, PartialEq)]
pub struct SettleOutcome {
    pub at_rest: bool,
    pub duration_secs: f32,
    pub steps: usize,
    pub final_states: Vec<BodyState>,
    /// Bodies that fell off the table (base more than `fall_below_m` below its surface); the
    /// settle stopped at the step this happened.
    pub fell_off: Vec<u16>,
}

impl SettleOutcome {
    /// Body `id`'s pose when the settle ended.
    pub fn final_pose(&self, id: u16) -> Option<Pose3> {
        self.final_states
            .iter()
            .find(|s| s.id == id)
            .map(|s| s.pose)
    }
}

/// A rapier world of one table and some objects.
pub struct World {
    physics: PhysicsWorld,
    /// Every body (fixed ones too: their states are reported, unchanged).
    bodies: Vec<(u16, RigidBodyHandle)>,
}

/// The collision shape of an object, in its frame (base on z = 0).
///
/// Round shapes are one native cylinder of their largest radius and full height, not convex
/// hulls of their meshes: parry's contact manifold for a polyhedron face keeps only four of its
/// vertices, so a 24-gon base rests on a sliver and the object rocks for seconds (see the
/// regression test below); and a compound of stacked discs sank into the table and tilted.
/// The cylinder is conservative (a bowl is solid to its rim, a bottle's neck as wide as its
/// body): objects put "in" a bowl rest at rim height, and nothing fits under a shoulder.
pub fn collision_shape(id: u16, shape: &Shape) -> Result<SharedShape, PhysicsError> {
    let bad = |e: &dyn std::fmt::Display| PhysicsError::Shape(id, e.to_string());
    if let Shape::Asset { asset_id } = shape {
        // Library meshes collide as their conservative proxy (box or cylinder).
        let asset = crate::assets::registry::find(asset_id)
            .ok_or_else(|| bad(&format!("asset '{asset_id}' is not installed")))?;
        return collision_shape(id, &asset.proxy);
    }
    // Validates the dimensions (one place checks them) and serves the general mesh case.
    let mesh = shape.to_mesh().map_err(|e| bad(&e))?;
    let centred = |z_half: f32, s: SharedShape, rotation: glamx::Quat| {
        SharedShape::compound(vec![(
            Pose3::from_parts(Vec3::new(0.0, 0.0, z_half), rotation),
            s,
        )])
    };
    if let Some((r, h)) = shape.round_dims() {
        // Native cylinders are y-up: turn them to z-up.
        let z_up = glamx::Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
        return Ok(centred(h / 2.0, SharedShape::cylinder(h / 2.0, r), z_up));
    }
    Ok(match *shape {
        Shape::Box { size_m: [x, y, z] } => centred(
            z / 2.0,
            SharedShape::cuboid(x / 2.0, y / 2.0, z / 2.0),
            glamx::Quat::IDENTITY,
        ),
        _ => SharedShape::convex_hull(&mesh.vertices)
            .ok_or_else(|| bad(&"its vertices span no volume"))?,
    })
}

/// A face whose normal's z is at least this (within 60° of up) can carry an object.
const UPWARD_FACE_MIN_NORMAL_Z: f32 = 0.5;

/// Zero-mass triangles over each upward face of more than four vertices of `shape` (a convex hull: an
/// observed or captured object), the fan about the face's middle, to attach to the same body as
/// extra colliders. Why: parry's contact manifold for a polyhedron face keeps only the face's
/// first four vertices (a sliver of a 25-gon's rim), so an object put on an observed plate's
/// flat top touched a sliver and toppled; a triangle is a whole face to the contact solver.
/// Separate colliders, not one compound: in a compound the same triangles made a plate rock
/// on the table they never touch. Triangles have no volume (zero mass in 3D) and lie on the hull,
/// so mass, penetration and the drawn shape stay the hull's. Empty for every other shape.
pub(crate) fn whole_face_triangles(shape: &SharedShape) -> Vec<SharedShape> {
    let Some(poly) = shape.as_convex_polyhedron() else {
        return Vec::new();
    };
    let (points, around) = (poly.points(), poly.vertices_adj_to_face());
    let mut triangles = Vec::new();
    for face in poly.faces() {
        let n = face.num_vertices_or_edges as usize;
        // Only faces things rest on: sides and bases touch by edges and corners, and every
        // triangle is a collider the settle pays for (all faces: 5x slower evaluation).
        if n <= 4 || face.normal.z < UPWARD_FACE_MIN_NORMAL_Z {
            continue;
        }
        let first = face.first_vertex_or_edge as usize;
        let Some(ring) = around.get(first..first + n) else {
            continue;
        };
        let ring: Vec<Vec3> = ring.iter().map(|&v| points[v as usize]).collect();
        let middle = ring.iter().copied().sum::<Vec3>() / n as f32;
        for i in 0..n {
            triangles.push(SharedShape::triangle(middle, ring[i], ring[(i + 1) % n]));
        }
    }
    triangles
}

/// The triangles of [`collision_shape`] (object frame): what the settle really collides, for
/// drawing it beside the object's own mesh (a wrong collision shape is why a placement that
/// looks fine fails the realism check).
pub fn collision_mesh(id: u16, shape: &Shape) -> Result<crate::geometry::Mesh, PhysicsError> {
    fn add(
        s: &SharedShape,
        at: &Pose3,
        out: &mut crate::geometry::Mesh,
    ) -> Result<(), &'static str> {
        let (v, t) = if let Some(c) = s.as_compound() {
            for (pose, part) in c.shapes() {
                add(part, &(*at * *pose), out)?;
            }
            return Ok(());
        } else if let Some(c) = s.as_cuboid() {
            c.to_trimesh()
        } else if let Some(c) = s.as_cylinder() {
            c.to_trimesh(32)
        } else if let Some(c) = s.as_convex_polyhedron() {
            c.to_trimesh()
        } else {
            return Err("a collider kind the drawing does not know");
        };
        let base = out.vertices.len() as u32;
        out.vertices
            .extend(v.iter().map(|p| at.transform_point(*p)));
        out.triangles
            .extend(t.iter().map(|tri| tri.map(|i| i + base)));
        Ok(())
    }
    let mut mesh = crate::geometry::Mesh {
        vertices: vec![],
        triangles: vec![],
    };
    add(&collision_shape(id, shape)?, &Pose3::IDENTITY, &mut mesh)
        .map_err(|e| PhysicsError::Shape(id, e.to_string()))?;
    Ok(mesh)
}

/// The table's collider shape and pose.
pub fn table_shape(table: &Table) -> (SharedShape, Pose3) {
    (
        SharedShape::cuboid(
            table.size_m[0] / 2.0,
            table.size_m[1] / 2.0,
            TABLE_THICKNESS_M / 2.0,
        ),
        Pose3::from_translation(Vec3::new(0.0, 0.0, -TABLE_THICKNESS_M / 2.0)),
    )
}

impl World {
    pub fn new(table: &Table, bodies: &[BodySpec]) -> Result<World, PhysicsError> {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vec3::new(0.0, 0.0, -9.81);
        let (table_shape, table_pose) = table_shape(table);
        physics.insert(
            RigidBodyBuilder::fixed().pose(table_pose),
            ColliderBuilder::new(table_shape).friction(FRICTION),
        );
        let mut handles = Vec::with_capacity(bodies.len());
        for b in bodies {
            let p = &b.world_from_object;
            if !(p.translation.is_finite() && p.rotation.is_finite()) {
                return Err(PhysicsError::NonFinitePose(b.id));
            }
            let shape = collision_shape(b.id, b.shape)?;
            let builder = if b.fixed {
                RigidBodyBuilder::fixed()
            } else {
                RigidBodyBuilder::dynamic()
            };
            let triangles = whole_face_triangles(&shape);
            let (h, _) = physics.insert(
                builder.pose(*p),
                ColliderBuilder::new(shape)
                    .density(DENSITY_KG_PER_M3)
                    .friction(FRICTION)
                    .restitution(0.0),
            );
            for t in triangles {
                physics.insert_collider(
                    ColliderBuilder::new(t)
                        .density(0.0)
                        .friction(FRICTION)
                        .restitution(0.0),
                    Some(h),
                );
            }
            handles.push((b.id, h));
        }
        Ok(World {
            physics,
            bodies: handles,
        })
    }

    pub fn states(&self) -> Vec<BodyState> {
        self.bodies
            .iter()
            .map(|&(id, h)| {
                let b = &self.physics.bodies[h];
                BodyState {
                    id,
                    pose: *b.position(),
                    linvel_mps: b.linvel(),
                    angvel_radps: b.angvel(),
                }
            })
            .collect()
    }

    /// Steps until every body has been at rest for `rest_hold_secs`, or time runs out. The
    /// observer sees the initial state (step 0) and every step after it.
    pub fn settle(
        &mut self,
        cfg: &SettleConfig,
        observer: &mut dyn SettleObserver,
    ) -> SettleOutcome {
        self.physics.integration_parameters.dt = cfg.dt_secs;
        let max_steps = (cfg.max_duration_secs / cfg.dt_secs).ceil() as usize;
        let hold_steps = (cfg.rest_hold_secs / cfg.dt_secs).ceil() as usize;
        let mut states = self.states();
        observer.on_step(0, 0.0, &states);
        let mut resting_for = 0;
        let mut step = 0;
        let mut fell_off = Vec::new();
        while step < max_steps {
            self.physics.step();
            step += 1;
            states = self.states();
            observer.on_step(step, step as f32 * cfg.dt_secs, &states);
            fell_off = states
                .iter()
                .filter(|s| !(s.pose.translation.z >= -cfg.fall_below_m))
                .map(|s| s.id)
                .collect();
            if !fell_off.is_empty() {
                break;
            }
            let resting = states.iter().all(|s| {
                s.linvel_mps.length() < cfg.rest_linear_speed_mps
                    && s.angvel_radps.length() < cfg.rest_angular_speed_radps
            });
            resting_for = if resting { resting_for + 1 } else { 0 };
            if resting_for >= hold_steps {
                break;
            }
        }
        SettleOutcome {
            at_rest: resting_for >= hold_steps,
            duration_secs: step as f32 * cfg.dt_secs,
            steps: step,
            final_states: states,
            fell_off,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Table {
        Table {
            size_m: [1.0, 1.0],
            color_rgb: [0; 3],
        }
    }

    /// Settles one body dropped at `start`.
    fn settle_one(shape: &Shape, start: Pose3, cfg: &SettleConfig) -> SettleOutcome {
        let body = BodySpec::dynamic(1, shape, start);
        World::new(&table(), &[body]).unwrap().settle(cfg, &mut ())
    }

    #[test]
    fn dropped_box_lands_on_table_and_rests() {
        let shape = Shape::Box {
            size_m: [0.1, 0.1, 0.05],
        };
        let start = Pose3::from_translation(Vec3::new(0.0, 0.0, 0.05));
        let out = settle_one(&shape, start, &SettleConfig::default());
        assert!(out.at_rest);
        let z = out.final_states[0].pose.translation.z;
        assert!(z.abs() < 0.005, "base should rest on z = 0, got {z}");
    }

    /// Regression: an 8 mm speck beside a captured table fell for the whole settle (24 m), and
    /// its "displacement" failed every placement. A fall now ends the settle with a verdict.
    #[test]
    fn box_off_the_table_edge_falls_off_and_ends_the_settle() {
        let shape = Shape::Box {
            size_m: [0.1, 0.1, 0.05],
        };
        let start = Pose3::from_translation(Vec3::new(0.9, 0.0, 0.0));
        let out = settle_one(&shape, start, &SettleConfig::default());
        assert!(!out.at_rest);
        assert_eq!(out.fell_off, vec![1]);
        let z = out.final_states[0].pose.translation.z;
        assert!((-0.1..-0.05).contains(&z), "stopped at z = {z}");
        assert!(out.duration_secs < 0.2, "{} s", out.duration_secs);
    }

    #[test]
    fn fixed_bodies_stay_put_and_hold_others() {
        // A static slab in mid-air (a shelf seen in a capture) and a box resting on it.
        let slab = Shape::Box {
            size_m: [0.3, 0.3, 0.02],
        };
        let b = Shape::Box { size_m: [0.05; 3] };
        let slab_pose = Pose3::from_translation(Vec3::new(0.0, 0.0, 0.2));
        let bodies = [
            BodySpec {
                fixed: true,
                ..BodySpec::dynamic(1, &slab, slab_pose)
            },
            BodySpec::dynamic(2, &b, Pose3::from_translation(Vec3::new(0.0, 0.0, 0.221))),
        ];
        let out = World::new(&table(), &bodies)
            .unwrap()
            .settle(&SettleConfig::default(), &mut ());
        assert!(out.at_rest && out.fell_off.is_empty());
        assert_eq!(out.final_states[0].pose, slab_pose);
        assert!((out.final_states[1].pose.translation.z - 0.22).abs() < 0.005);
    }

    /// A prism of `sides` sides seen as a cloud and made an observed hull the way the observed
    /// scene makes one (a [`Shape::Mesh`] resting on a four-cornered base).
    fn observed_prism(radius_m: f32, height_m: f32, sides: usize) -> Shape {
        let points: Vec<Vec3> = (0..sides)
            .flat_map(|i| {
                let a = i as f32 * std::f32::consts::TAU / sides as f32;
                let (x, y) = (radius_m * a.cos(), radius_m * a.sin());
                [Vec3::new(x, y, 0.002), Vec3::new(x, y, height_m)]
            })
            .collect();
        crate::cloud::observed::hull_from_cloud(&Pose3::IDENTITY, &points, true).unwrap()
    }

    /// Regression: on the demo scene every "can on the plate" sample toppled in the rapier check
    /// on the observed scene though the real objects held it: the plate's hull had a 29-sided
    /// top, of which parry's contact manifold kept four neighbouring vertices (a sliver of the
    /// rim), so the can stood on a sliver and fell.
    #[test]
    fn an_object_on_a_many_sided_observed_hull_rests_on_the_whole_face() {
        let plate = observed_prism(0.105, 0.0156, 30);
        let can = observed_prism(0.035, 0.114, 30);
        let plate_pose = Pose3::from_translation(Vec3::new(0.09, 0.16, 0.0));
        let can_start = crate::geometry::yaw_pose(Vec3::new(0.079, 0.163, 0.0166), 0.3);
        let bodies = [
            BodySpec::dynamic(1, &plate, plate_pose),
            BodySpec::dynamic(2, &can, can_start),
        ];
        let out = World::new(&table(), &bodies)
            .unwrap()
            .settle(&SettleConfig::default(), &mut ());
        assert!(out.at_rest, "still moving after {} s", out.duration_secs);
        let plate_end = out.final_pose(1).unwrap();
        let plate_moved_m = (plate_end.translation - plate_pose.translation).length();
        assert!(plate_moved_m < 0.001, "the plate moved {plate_moved_m} m");
        let can_end = out.final_pose(2).unwrap();
        let tilt = can_end.rotation.angle_between(can_start.rotation);
        assert!(tilt < 0.02, "the can tilted {tilt} rad");
        assert!((can_end.translation - can_start.translation).length() < 0.005);
        // The top is a 30-gon: laid out as 30 triangles (not the sides, nor the four-cornered
        // base); nothing for true shapes.
        assert_eq!(
            whole_face_triangles(&collision_shape(1, &plate).unwrap()).len(),
            30
        );
        let cylinder = Shape::Cylinder {
            radius_m: 0.035,
            height_m: 0.114,
        };
        assert!(whole_face_triangles(&collision_shape(3, &cylinder).unwrap()).is_empty());
    }

    /// Regression: round objects settled from a 5 mm drop rocked at ~3 rad/s for seconds (and
    /// bottles toppled) when their colliders were convex hulls of the 24-gon meshes; plates as
    /// stacked-disc compounds sank 3 mm into the table at a 3° tilt.
    #[test]
    fn round_objects_come_to_rest_quickly_without_rocking() {
        for shape in [
            Shape::Cylinder {
                radius_m: 0.034,
                height_m: 0.12,
            },
            Shape::Bottle {
                radius_m: 0.034,
                height_m: 0.219,
            },
            Shape::Bowl {
                radius_m: 0.08,
                height_m: 0.05,
            },
            Shape::Plate {
                radius_m: 0.11,
                height_m: 0.02,
            },
            Shape::Cup {
                radius_m: 0.04,
                height_m: 0.09,
            },
        ] {
            let start = crate::geometry::yaw_pose(Vec3::new(0.1, 0.0, 0.005), 1.0);
            let out = settle_one(&shape, start, &SettleConfig::default());
            assert!(
                out.at_rest && out.duration_secs < 1.0,
                "{shape:?} still moving after {} s",
                out.duration_secs
            );
            let tilt = out.final_states[0]
                .pose
                .rotation
                .angle_between(start.rotation);
            assert!(tilt < 0.02, "{shape:?} tilted {tilt} rad");
        }
    }
}
