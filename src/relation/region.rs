//! The region where a relation holds, for drawing and for sampling candidate positions.

use super::*;

/// The region where a relation holds, for drawing and for sampling candidate positions.
/// It describes the movable object's base centre (xy) and the height its base rests at.
#[derive(Debug, Clone, PartialEq)]
pub enum Region {
    /// Annular sector about `apex`, centred on world direction `axis`.
    Wedge {
        apex: Vec2,
        axis: Vec2,
        half_angle_rad: f32,
        r_min_m: f32,
        r_max_m: f32,
        base_z_m: f32,
    },
    /// A rectangle in the reference's frame (on top of it).
    Top {
        world_from_reference: Pose3,
        center: Vec2,
        half_extents: Vec2,
        surface_z_m: f32,
        base_z_m: f32,
    },
    /// A band between two points.
    Band {
        a: Vec2,
        b: Vec2,
        t_min: f32,
        t_max: f32,
        half_width_m: f32,
        base_z_m: f32,
    },
}

/// The region of `relation` for this movable object and these references.
pub fn region(
    relation: Relation,
    view: &ViewFrame,
    movable_mesh: &Mesh,
    movable_rotation: glamx::Quat,
    references: &[Body],
) -> Result<Region, RelationError> {
    check_count(relation, references.len())?;
    let mov = Body {
        mesh: movable_mesh,
        world_from_object: Pose3::from_parts(Vec3::ZERO, movable_rotation),
    };
    let mov_radius = mov.radius();
    // Base height that puts the rotated mesh's lowest point on z = 0 (the table: where every
    // relation but "on top of" rests the object, `Relation::goal_on_table`).
    let lift = -movable_mesh.world_aabb(&mov.world_from_object).min.z;
    Ok(match relation.planar_axis() {
        Some(axis) => {
            let r = &references[0];
            Region::Wedge {
                apex: r.xy(),
                axis: view.to_world(axis),
                half_angle_rad: PLANAR_DELTA.asin(),
                r_min_m: r.radius(),
                r_max_m: r.radius() + mov_radius + PLANAR_MAX_GAP_M,
                base_z_m: lift,
            }
        }
        None if relation == Relation::OnTopOf => {
            let r = &references[0];
            let bb = r.mesh.aabb();
            Region::Top {
                world_from_reference: r.world_from_object,
                center: bb.center().truncate(),
                half_extents: (bb.size() * 0.5).truncate(),
                surface_z_m: r.top_z(),
                base_z_m: r.top_z() + lift,
            }
        }
        None => {
            let (a, b) = (references[0].xy(), references[1].xy());
            if (b - a).length() < 1e-6 {
                return Err(RelationError::CoincidentReferences);
            }
            Region::Band {
                a,
                b,
                t_min: BETWEEN_T_MIN,
                t_max: 1.0 - BETWEEN_T_MIN,
                half_width_m: BETWEEN_LATERAL_FRACTION * (b - a).length(),
                base_z_m: lift,
            }
        }
    })
}

impl Region {
    /// Height at which the movable object's origin sits when resting in this region.
    pub fn base_z_m(&self) -> f32 {
        match self {
            Region::Wedge { base_z_m, .. }
            | Region::Top { base_z_m, .. }
            | Region::Band { base_z_m, .. } => *base_z_m,
        }
    }

    /// A position (xy) in the region, from two uniform numbers in [0, 1).
    pub fn sample_xy(&self, u: f32, v: f32) -> Vec2 {
        match self {
            Region::Wedge {
                apex,
                axis,
                half_angle_rad,
                r_min_m,
                r_max_m,
                ..
            } => {
                // Uniform in area: r² uniform.
                let r = (r_min_m * r_min_m + u * (r_max_m * r_max_m - r_min_m * r_min_m)).sqrt();
                let a = (2.0 * v - 1.0) * half_angle_rad * 0.98;
                *apex + Vec2::from_angle(a).rotate(*axis) * r
            }
            Region::Top {
                world_from_reference,
                center,
                half_extents,
                ..
            } => {
                let local = *center
                    + Vec2::new(
                        (2.0 * u - 1.0) * half_extents.x,
                        (2.0 * v - 1.0) * half_extents.y,
                    ) * 0.9;
                world_from_reference
                    .transform_point(local.extend(0.0))
                    .truncate()
            }
            Region::Band {
                a,
                b,
                t_min,
                t_max,
                half_width_m,
                ..
            } => {
                let ab = *b - *a;
                let n = Vec2::new(-ab.y, ab.x).normalize();
                let t = t_min + (t_max - t_min) * u;
                *a + ab * t + n * (2.0 * v - 1.0) * half_width_m * 0.98
            }
        }
    }

    /// Closed outline of the region (world, at the resting height), for drawing.
    pub fn outline(&self) -> Vec<Vec3> {
        let mut pts = Vec::new();
        match self {
            Region::Wedge {
                apex,
                axis,
                half_angle_rad,
                r_min_m,
                r_max_m,
                ..
            } => {
                let n = 16;
                for i in 0..=n {
                    let a = -half_angle_rad + 2.0 * half_angle_rad * i as f32 / n as f32;
                    pts.push(*apex + Vec2::from_angle(a).rotate(*axis) * *r_max_m);
                }
                for i in (0..=n).rev() {
                    let a = -half_angle_rad + 2.0 * half_angle_rad * i as f32 / n as f32;
                    pts.push(*apex + Vec2::from_angle(a).rotate(*axis) * *r_min_m);
                }
                let z = 0.002;
                let mut out: Vec<Vec3> = pts.iter().map(|p| p.extend(z)).collect();
                out.push(out[0]);
                return out;
            }
            Region::Top {
                world_from_reference,
                center,
                half_extents,
                surface_z_m,
                ..
            } => {
                for (sx, sy) in [
                    (-1.0, -1.0),
                    (1.0, -1.0),
                    (1.0, 1.0),
                    (-1.0, 1.0),
                    (-1.0, -1.0),
                ] {
                    let local = *center + Vec2::new(sx * half_extents.x, sy * half_extents.y);
                    pts.push(
                        world_from_reference
                            .transform_point(local.extend(0.0))
                            .truncate(),
                    );
                }
                // Drawn just above the reference's top, where the movable base rests.
                return pts.iter().map(|p| p.extend(surface_z_m + 0.002)).collect();
            }
            Region::Band {
                a,
                b,
                t_min,
                t_max,
                half_width_m,
                ..
            } => {
                let ab = *b - *a;
                let n = Vec2::new(-ab.y, ab.x).normalize() * *half_width_m;
                let (p, q) = (*a + ab * *t_min, *a + ab * *t_max);
                pts.extend([p - n, q - n, q + n, p + n, p - n]);
            }
        }
        pts.iter().map(|p| p.extend(0.002)).collect()
    }
}
