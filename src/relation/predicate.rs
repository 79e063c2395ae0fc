//! The predicate of each relation and its signed margin (the module docs of `relation` define
//! them).

use super::*;

/// One named constraint and its slack (metres, positive = satisfied).
#[derive(Debug, Clone, PartialEq)]
pub struct Constraint {
    pub name: &'static str,
    pub slack_m: f32,
}

/// The outcome of a predicate.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    pub relation: Relation,
    pub holds: bool,
    /// The smallest slack: positive inside the region, negative outside.
    pub margin_m: f32,
    pub constraints: Vec<Constraint>,
}

impl Verdict {
    fn from_constraints(relation: Relation, constraints: Vec<Constraint>) -> Self {
        let margin_m = constraints
            .iter()
            .map(|c| c.slack_m)
            .fold(f32::INFINITY, f32::min);
        // NaN slack (a NaN pose) must never count as inside.
        let holds = margin_m > 0.0 && constraints.iter().all(|c| c.slack_m > 0.0);
        Verdict {
            relation,
            holds,
            margin_m,
            constraints,
        }
    }
    /// The constraint that decides the margin.
    pub fn tightest(&self) -> Option<&Constraint> {
        self.constraints
            .iter()
            .min_by(|a, b| a.slack_m.total_cmp(&b.slack_m))
    }
}

/// Slack of "angle between `v` and `axis` is below `max_angle`", as a distance: r·sin(max - angle).
fn angular_slack(v: Vec2, axis: Vec2, max_angle_rad: f32) -> f32 {
    let r = v.length();
    if r < 1e-9 {
        return -1e-3; // coincident centres: outside every wedge
    }
    let angle = (v.dot(axis) / r).clamp(-1.0, 1.0).acos();
    r * (max_angle_rad - angle)
        .clamp(-std::f32::consts::FRAC_PI_2, std::f32::consts::FRAC_PI_2)
        .sin()
}

/// Does `relation` hold for `movable` with respect to `references`, seen from `view`?
pub fn evaluate(
    relation: Relation,
    view: &ViewFrame,
    movable: &Body,
    references: &[Body],
) -> Result<Verdict, RelationError> {
    check_count(relation, references.len())?;
    let mut constraints = Vec::new();
    match relation.planar_axis() {
        Some(axis) => {
            let reference = &references[0];
            let v = view.to_view(movable.xy() - reference.xy());
            // The paper's two conditions, as angles: axis-ward (u/r > δ) and lateral (|w|/r < δ).
            constraints.push(Constraint {
                name: "direction",
                slack_m: angular_slack(v, axis, PLANAR_DELTA.acos()),
            });
            let lateral_axis = Vec2::new(axis.y, -axis.x);
            let w = v.dot(lateral_axis);
            let u = v.dot(axis);
            let lateral = Vec2::new(u.abs(), w.abs());
            constraints.push(Constraint {
                name: "lateral",
                slack_m: angular_slack(lateral, Vec2::X, PLANAR_DELTA.asin()),
            });
            let gap = v.length() - reference.radius() - movable.radius();
            constraints.push(Constraint {
                name: "max_gap",
                slack_m: PLANAR_MAX_GAP_M - gap,
            });
            constraints.push(Constraint {
                name: "not_stacked",
                slack_m: (reference.top_z() - NOT_STACKED_M) - movable.bottom_z(),
            });
        }
        None if relation == Relation::OnTopOf => {
            let reference = &references[0];
            let local = reference
                .world_from_object
                .inverse_transform_point(movable.world_from_object.translation);
            let half = reference.mesh.aabb().size() * 0.5;
            let centre = reference.mesh.aabb().center();
            constraints.push(Constraint {
                name: "inside_x",
                slack_m: half.x - (local.x - centre.x).abs(),
            });
            constraints.push(Constraint {
                name: "inside_y",
                slack_m: half.y - (local.y - centre.y).abs(),
            });
            let dz = movable.bottom_z() - reference.top_z();
            constraints.push(Constraint {
                name: "resting_height",
                slack_m: ON_TOP_Z_TOLERANCE_M - dz.abs(),
            });
        }
        None => {
            let (a, b) = (references[0].xy(), references[1].xy());
            let ab = b - a;
            let len = ab.length();
            if len < 1e-6 {
                return Err(RelationError::CoincidentReferences);
            }
            let p = movable.xy() - a;
            let t = p.dot(ab) / (len * len);
            let lateral = (ab.x * p.y - ab.y * p.x).abs() / len;
            constraints.push(Constraint {
                name: "along",
                slack_m: (t - BETWEEN_T_MIN).min(1.0 - BETWEEN_T_MIN - t) * len,
            });
            constraints.push(Constraint {
                name: "lateral",
                slack_m: BETWEEN_LATERAL_FRACTION * len - lateral,
            });
        }
    }
    Ok(Verdict::from_constraints(relation, constraints))
}
