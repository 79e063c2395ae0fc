//! The six spatial relations: one definition, used by scene generation, evaluation, the region
//! sampler and the recording alike.
//!
//! Left, right, in front of and behind are viewer-relative on the table plane. In the
//! reference's frame, with axes `x` = the viewer's right and `y` = the viewer's forward (both
//! projected on the table), and `(x, y)` the movable object's offset from the reference,
//! `r = sqrt(x² + y²)`:
//!
//! * left of: `x/r < -δ` and `|y|/r < δ` (the paper's definition); right of: `x/r > δ`, `|y|/r < δ`;
//!   in front of (towards the viewer): `y/r < -δ`, `|x|/r < δ`; behind: `y/r > δ`, `|x|/r < δ`.
//!   With δ = [`PLANAR_DELTA`] = 0.5 the region is a wedge of ±30° about the direction.
//! * plus a maximum distance: the gap between the two footprint circles is at most
//!   [`PLANAR_MAX_GAP_M`], and the movable object is beside the reference, not stacked on it
//!   (its base is below the reference's top by [`NOT_STACKED_M`]).
//! * on top of: the movable object's base centre lies inside the reference's footprint (its own
//!   bounding box, in its frame) and its base is within [`ON_TOP_Z_TOLERANCE_M`] of the
//!   reference's top.
//! * between A and B: the movable centre projects on segment AB at a fraction t in
//!   ([`BETWEEN_T_MIN`], 1 - [`BETWEEN_T_MIN`]), and its distance from the line AB is under
//!   [`BETWEEN_LATERAL_FRACTION`] of |AB|.
//!
//! Every check also returns a signed margin in metres: the smallest slack over its
//! constraints, positive inside the region, negative outside (how far to move to satisfy the
//! most violated constraint). The relation holds exactly when the margin is positive.

/// The predicate: whether a relation holds, with its constraints' slack.
mod predicate;
/// The regions where a relation holds: drawing and sampling.
mod region;

pub use predicate::{evaluate, Constraint, Verdict};
pub use region::{region, Region};

use crate::geometry::{Mesh, Pose3, Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// δ of the planar relations (the paper's hyper-parameter): sin of the wedge's half angle.
pub const PLANAR_DELTA: f32 = 0.5;
/// Largest gap between the footprint circles of movable and reference for a planar relation.
pub const PLANAR_MAX_GAP_M: f32 = 0.15;
/// A movable object counts as stacked (not beside) when its base is this close below the
/// reference's top, or above it.
pub const NOT_STACKED_M: f32 = 0.005;
/// "On top of": the movable base may sit this far below (sunk into a rim) or above the top.
pub const ON_TOP_Z_TOLERANCE_M: f32 = 0.02;
/// "Between": the projection on AB must lie in (t_min, 1 - t_min).
pub const BETWEEN_T_MIN: f32 = 0.2;
/// "Between": largest distance from the line AB, as a fraction of |AB|.
pub const BETWEEN_LATERAL_FRACTION: f32 = 0.25;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Relation {
    LeftOf,
    RightOf,
    InFrontOf,
    Behind,
    OnTopOf,
    Between,
}

impl Relation {
    pub const ALL: [Relation; 6] = [
        Relation::LeftOf,
        Relation::RightOf,
        Relation::InFrontOf,
        Relation::Behind,
        Relation::OnTopOf,
        Relation::Between,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Relation::LeftOf => "left_of",
            Relation::RightOf => "right_of",
            Relation::InFrontOf => "in_front_of",
            Relation::Behind => "behind",
            Relation::OnTopOf => "on_top_of",
            Relation::Between => "between",
        }
    }

    /// Whether the movable object ends on the table (every relation but "on top of"): the
    /// regions rest it there, so every generated goal of these relations does too.
    pub fn goal_on_table(self) -> bool {
        self != Relation::OnTopOf
    }

    /// The object the goal rests on among the command's references (its reference for "on top
    /// of"; none when the goal rests on the table): its contact is no neighbour's.
    pub fn support_among(self, reference_ids: &[u16]) -> Option<u16> {
        if self.goal_on_table() {
            None
        } else {
            reference_ids.first().copied()
        }
    }

    /// How the relation reads in English ("to the left of").
    pub fn phrase(self) -> &'static str {
        match self {
            Relation::LeftOf => "to the left of",
            Relation::RightOf => "to the right of",
            Relation::InFrontOf => "in front of",
            Relation::Behind => "behind",
            Relation::OnTopOf => "on top of",
            Relation::Between => "between",
        }
    }

    pub fn reference_count(self) -> usize {
        if self == Relation::Between {
            2
        } else {
            1
        }
    }

    /// Direction of a planar relation in view coordinates (x right, y forward).
    fn planar_axis(self) -> Option<Vec2> {
        match self {
            Relation::LeftOf => Some(Vec2::NEG_X),
            Relation::RightOf => Some(Vec2::X),
            Relation::InFrontOf => Some(Vec2::NEG_Y),
            Relation::Behind => Some(Vec2::Y),
            _ => None,
        }
    }
}

/// A relation name that is not one of [`Relation::ALL`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "unknown relation '{0}' (one of: left_of, right_of, in_front_of, behind, on_top_of, between)"
)]
pub struct UnknownRelation(pub String);

impl std::str::FromStr for Relation {
    type Err = UnknownRelation;
    fn from_str(s: &str) -> Result<Self, UnknownRelation> {
        Relation::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| UnknownRelation(s.to_string()))
    }
}

/// The viewer's axes on the table: `right` and `forward` (unit, orthogonal, xy).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewFrame {
    pub right: Vec2,
    pub forward: Vec2,
}

impl ViewFrame {
    pub fn from_forward(forward: Vec2) -> Self {
        let f = forward.normalize();
        ViewFrame {
            right: Vec2::new(f.y, -f.x),
            forward: f,
        }
    }
    /// The view of a camera at `world_from_camera` (a scene camera: `scene::Camera::view_frame`).
    pub fn from_world_from_camera(world_from_camera: &Pose3) -> Self {
        Self::from_forward(forward_on_table(world_from_camera))
    }
    /// The canonical scene frame the learned model works in (`world_from_canonical`): origin
    /// at the mean of the references' positions on the table (the reference, or the midpoint
    /// for "between"; z = 0, the table), +x the viewer's right, +y the viewer's forward, +z up.
    /// Each relation is then one region in every scene. `training/sport_train/frame.py` is the
    /// Python twin (both are pinned to the same numbers by their tests).
    pub fn canonical_frame(&self, reference_xy: &[Vec2]) -> Pose3 {
        let origin = if reference_xy.is_empty() {
            Vec2::ZERO
        } else {
            reference_xy.iter().copied().sum::<Vec2>() / reference_xy.len() as f32
        };
        // Yaw taking +x to `right` (= (f.y, -f.x)) and +y to `forward`.
        let yaw_rad = self.right.y.atan2(self.right.x);
        crate::geometry::yaw_pose(origin.extend(0.0), yaw_rad)
    }
    /// World xy offset -> view coordinates.
    fn to_view(&self, d: Vec2) -> Vec2 {
        Vec2::new(d.dot(self.right), d.dot(self.forward))
    }
    /// View coordinates -> world xy offset.
    fn to_world(&self, v: Vec2) -> Vec2 {
        self.right * v.x + self.forward * v.y
    }
}

/// The forward direction on the table of a camera at `world_from_camera` (optical frame): its
/// optical axis projected on the table, unit; looking straight down, image "up" (-y).
pub fn forward_on_table(world_from_camera: &Pose3) -> Vec2 {
    let f = world_from_camera.rotation * Vec3::Z;
    let f2 = f.truncate();
    if f2.length() < 1e-6 {
        (world_from_camera.rotation * Vec3::NEG_Y)
            .truncate()
            .normalize()
    } else {
        f2.normalize()
    }
}

/// An object at a pose, as the predicates see it.
#[derive(Debug, Clone, Copy)]
pub struct Body<'a> {
    pub mesh: &'a Mesh,
    pub world_from_object: Pose3,
}

impl<'a> Body<'a> {
    fn xy(&self) -> Vec2 {
        self.world_from_object.translation.truncate()
    }
    fn bottom_z(&self) -> f32 {
        self.mesh.world_aabb(&self.world_from_object).min.z
    }
    fn top_z(&self) -> f32 {
        self.mesh.world_aabb(&self.world_from_object).max.z
    }
    fn radius(&self) -> f32 {
        self.mesh.footprint_radius(&self.world_from_object)
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RelationError {
    #[error("relation '{relation}' takes {expected} reference object(s), got {got}")]
    ReferenceCount {
        relation: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("the two references of 'between' are at the same place")]
    CoincidentReferences,
}

pub(crate) fn check_count(relation: Relation, refs: usize) -> Result<(), RelationError> {
    if refs != relation.reference_count() {
        return Err(RelationError::ReferenceCount {
            relation: relation.as_str(),
            expected: relation.reference_count(),
            got: refs,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same numbers as training/tests/test_frame.py (the Python twin).
    #[test]
    fn canonical_frame_is_reference_centred_and_view_aligned() {
        let camera = crate::scene::Camera::looking_at(
            crate::scene::Intrinsics::from_fov(64, 48, 1.0),
            Vec3::new(0.6, -0.8, 0.7),
            Vec3::ZERO,
        );
        let view = ViewFrame::from_world_from_camera(&camera.world_from_camera);
        let refs = [Vec2::new(0.1, 0.2), Vec2::new(0.3, -0.1)];
        let world_from_canonical = view.canonical_frame(&refs);
        let canonical_from_world = world_from_canonical.inverse();
        // The viewer's right of the references' midpoint is +x; z is kept.
        let p = canonical_from_world * Vec3::new(0.2 + 0.8, 0.05 + 0.6, 0.1);
        assert!((p - Vec3::new(1.0, 0.0, 0.1)).length() < 1e-5, "{p:?}");
        // The viewer's forward is +y, and world x turns with the yaw.
        let f = canonical_from_world.rotation * Vec3::new(-0.6, 0.8, 0.0);
        assert!((f - Vec3::Y).length() < 1e-5, "{f:?}");
        let x = canonical_from_world.rotation * Vec3::X;
        assert!((x - Vec3::new(0.8, -0.6, 0.0)).length() < 1e-5, "{x:?}");
        // No references: the origin stays the world's.
        assert!(view.canonical_frame(&[]).translation.length() < 1e-9);
    }
    use crate::geometry::{yaw_pose, Mesh};

    fn cube(size: f32) -> Mesh {
        Mesh::cuboid(Vec3::splat(size))
    }

    fn at(mesh: &Mesh, x: f32, y: f32, z: f32) -> Body<'_> {
        Body {
            mesh,
            world_from_object: yaw_pose(Vec3::new(x, y, z), 0.0),
        }
    }

    /// Viewer looks along +y: right = +x, forward = +y.
    fn view() -> ViewFrame {
        ViewFrame::from_forward(Vec2::Y)
    }

    fn holds(rel: Relation, m: &Body, refs: &[Body]) -> bool {
        evaluate(rel, &view(), m, refs).unwrap().holds
    }

    #[test]
    fn left_right_front_behind_basic() {
        let (m, r) = (cube(0.05), cube(0.05));
        let reference = at(&r, 0.0, 0.0, 0.0);
        assert!(holds(
            Relation::LeftOf,
            &at(&m, -0.15, 0.0, 0.0),
            &[reference]
        ));
        assert!(!holds(
            Relation::RightOf,
            &at(&m, -0.15, 0.0, 0.0),
            &[reference]
        ));
        assert!(holds(
            Relation::RightOf,
            &at(&m, 0.15, 0.02, 0.0),
            &[reference]
        ));
        assert!(holds(
            Relation::InFrontOf,
            &at(&m, 0.0, -0.15, 0.0),
            &[reference]
        ));
        assert!(holds(
            Relation::Behind,
            &at(&m, 0.01, 0.15, 0.0),
            &[reference]
        ));
        assert!(!holds(
            Relation::Behind,
            &at(&m, 0.0, -0.15, 0.0),
            &[reference]
        ));
    }

    #[test]
    fn left_depends_on_viewer_not_world_axes() {
        let (m, r) = (cube(0.05), cube(0.05));
        let reference = at(&r, 0.0, 0.0, 0.0);
        let movable = at(&m, -0.15, 0.0, 0.0);
        // A viewer on the other side of the table (looking along -y) sees -x as its right.
        let opposite = ViewFrame::from_forward(Vec2::NEG_Y);
        assert!(
            evaluate(Relation::RightOf, &opposite, &movable, &[reference])
                .unwrap()
                .holds
        );
        assert!(
            !evaluate(Relation::LeftOf, &opposite, &movable, &[reference])
                .unwrap()
                .holds
        );
    }

    #[test]
    fn wedge_edge_is_thirty_degrees() {
        let (m, r) = (cube(0.02), cube(0.02));
        let reference = at(&r, 0.0, 0.0, 0.0);
        let d = 0.1;
        let inside = (-29.0f32).to_radians();
        let outside = (-31.0f32).to_radians();
        // Angles measured from -x (left): 29° off-axis is in, 31° is out.
        let p_in = at(&m, -d * inside.cos(), d * inside.sin(), 0.0);
        let p_out = at(&m, -d * outside.cos(), d * outside.sin(), 0.0);
        let v_in = evaluate(Relation::LeftOf, &view(), &p_in, &[reference]).unwrap();
        let v_out = evaluate(Relation::LeftOf, &view(), &p_out, &[reference]).unwrap();
        assert!(v_in.holds && v_in.margin_m > 0.0);
        assert!(!v_out.holds && v_out.margin_m < 0.0);
        assert_eq!(v_out.tightest().unwrap().name, "lateral");
        // The margin is a distance: about d·sin(1°) either side.
        assert!((v_in.margin_m - d * 1f32.to_radians().sin()).abs() < 1e-3);
    }

    #[test]
    fn too_far_is_not_left() {
        let (m, r) = (cube(0.04), cube(0.04));
        let reference = at(&r, 0.0, 0.0, 0.0);
        let radius = 0.02 * 2f32.sqrt();
        let far = 2.0 * radius + PLANAR_MAX_GAP_M + 0.01;
        let v = evaluate(
            Relation::LeftOf,
            &view(),
            &at(&m, -far, 0.0, 0.0),
            &[reference],
        )
        .unwrap();
        assert!(!v.holds);
        assert_eq!(v.tightest().unwrap().name, "max_gap");
        assert!((v.margin_m + 0.01).abs() < 1e-4);
    }

    #[test]
    fn coincident_centres_are_in_no_planar_relation() {
        let (m, r) = (cube(0.04), cube(0.04));
        for rel in [
            Relation::LeftOf,
            Relation::RightOf,
            Relation::InFrontOf,
            Relation::Behind,
        ] {
            assert!(!holds(
                rel,
                &at(&m, 0.0, 0.0, 0.0),
                &[at(&r, 0.0, 0.0, 0.0)]
            ));
        }
    }

    #[test]
    fn stacked_slightly_left_is_on_top_not_left() {
        let (m, plate) = (cube(0.04), Mesh::cuboid(Vec3::new(0.2, 0.2, 0.02)));
        let reference = at(&plate, 0.0, 0.0, 0.0);
        let movable = at(&m, -0.05, 0.0, 0.02);
        assert!(holds(Relation::OnTopOf, &movable, &[reference]));
        assert!(!holds(Relation::LeftOf, &movable, &[reference]));
    }

    #[test]
    fn on_top_needs_height_and_footprint() {
        let (m, plate) = (cube(0.04), Mesh::cuboid(Vec3::new(0.2, 0.2, 0.02)));
        let reference = at(&plate, 0.0, 0.0, 0.0);
        assert!(
            !holds(Relation::OnTopOf, &at(&m, 0.0, 0.0, 0.1), &[reference]),
            "floating high"
        );
        assert!(
            !holds(Relation::OnTopOf, &at(&m, 0.15, 0.0, 0.02), &[reference]),
            "off the edge"
        );
        assert!(
            !holds(Relation::OnTopOf, &at(&m, 0.0, 0.0, -0.05), &[reference]),
            "sunk through"
        );
    }

    #[test]
    fn between_two_references() {
        let (m, r) = (cube(0.04), cube(0.04));
        let (a, b) = (at(&r, -0.2, 0.0, 0.0), at(&r, 0.2, 0.0, 0.0));
        assert!(holds(Relation::Between, &at(&m, 0.0, 0.02, 0.0), &[a, b]));
        assert!(
            !holds(Relation::Between, &at(&m, 0.0, 0.15, 0.0), &[a, b]),
            "too far off the line"
        );
        assert!(
            !holds(Relation::Between, &at(&m, 0.3, 0.0, 0.0), &[a, b]),
            "beyond B"
        );
        assert_eq!(
            evaluate(Relation::Between, &view(), &at(&m, 0.0, 0.0, 0.0), &[a, a]),
            Err(RelationError::CoincidentReferences)
        );
    }

    #[test]
    fn wrong_reference_count_is_an_error() {
        let (m, r) = (cube(0.04), cube(0.04));
        let e = evaluate(
            Relation::Between,
            &view(),
            &at(&m, 0.0, 0.0, 0.0),
            &[at(&r, 0.0, 0.0, 0.0)],
        );
        assert!(matches!(
            e,
            Err(RelationError::ReferenceCount {
                expected: 2,
                got: 1,
                ..
            })
        ));
    }

    #[test]
    fn nan_pose_never_satisfies() {
        let (m, r) = (cube(0.04), cube(0.04));
        let movable = at(&m, f32::NAN, 0.0, 0.0);
        assert!(!holds(Relation::LeftOf, &movable, &[at(&r, 0.0, 0.0, 0.0)]));
    }

    #[test]
    fn region_samples_satisfy_the_predicate() {
        let (m, r1, r2) = (
            cube(0.04),
            Mesh::cuboid(Vec3::new(0.15, 0.15, 0.02)),
            cube(0.05),
        );
        let refs1 = [at(&r1, 0.05, 0.1, 0.0)];
        let refs2 = [at(&r1, -0.2, 0.0, 0.0), at(&r2, 0.2, 0.05, 0.0)];
        for rel in Relation::ALL {
            let refs: &[Body] = if rel == Relation::Between {
                &refs2
            } else {
                &refs1
            };
            let reg = region(rel, &view(), &m, glamx::Quat::IDENTITY, refs).unwrap();
            for i in 0..50 {
                let (u, v) = ((i % 7) as f32 / 7.0 + 0.05, (i % 11) as f32 / 11.0 + 0.03);
                let xy = reg.sample_xy(u, v);
                let body = at(&m, xy.x, xy.y, reg.base_z_m());
                let verdict = evaluate(rel, &view(), &body, refs).unwrap();
                assert!(
                    verdict.holds,
                    "{rel:?} sample {xy:?} margin {}",
                    verdict.margin_m
                );
            }
        }
    }
}
