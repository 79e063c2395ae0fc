//! The shapes of scene objects: procedural ones (a few numbers in a scene file) and library
//! meshes by asset id, each turned into a triangle mesh in the object's frame.

use crate::geometry::{Mesh, MeshError, Vec3};
use serde::{Deserialize, Serialize};

/// Segments around a surface of revolution: enough for a smooth silhouette at our image sizes,
/// few enough that convex hulls and ray casts stay cheap.
const REVOLVE_SEGMENTS: u32 = 24;

/// A procedural shape, in metres, with its base centred on the object origin.
///
/// Scene files store shapes like this (a few numbers instead of a mesh), so the bundled scenes
/// are small and carry no third-party meshes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Shape {
    /// An axis-aligned box of full extents `size_m`.
    Box { size_m: [f32; 3] },
    /// A closed cylinder.
    Cylinder { radius_m: f32, height_m: f32 },
    /// An open-topped cup (thin wall, thick base).
    Cup { radius_m: f32, height_m: f32 },
    /// A bowl: a flat foot flaring out to the rim, hollow inside.
    Bowl { radius_m: f32, height_m: f32 },
    /// A plate: a low dish with a raised rim.
    Plate { radius_m: f32, height_m: f32 },
    /// A bottle: a body, a shoulder and a neck.
    Bottle { radius_m: f32, height_m: f32 },
    /// A mesh of the object library, by asset id (see [`crate::assets::registry`]).
    Asset { asset_id: String },
    /// Any triangle mesh (object frame, metres).
    Mesh {
        vertices_m: Vec<[f32; 3]>,
        triangles: Vec<[u32; 3]>,
    },
}

/// Why a shape cannot be turned into a mesh.
#[derive(Debug, thiserror::Error)]
pub enum ShapeError {
    #[error("shape has a non-positive or non-finite dimension")]
    BadDimension,
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("asset '{0}' is not in the installed object library (install the mesh packages: bash .ci/setup)")]
    UnknownAsset(String),
}

impl Shape {
    /// (radius, height) of a surface-of-revolution shape; `None` for boxes and meshes.
    pub fn round_dims(&self) -> Option<(f32, f32)> {
        match *self {
            Shape::Cylinder { radius_m, height_m }
            | Shape::Cup { radius_m, height_m }
            | Shape::Bowl { radius_m, height_m }
            | Shape::Plate { radius_m, height_m }
            | Shape::Bottle { radius_m, height_m } => Some((radius_m, height_m)),
            Shape::Box { .. } | Shape::Mesh { .. } | Shape::Asset { .. } => None,
        }
    }

    /// The triangle mesh of this shape (outward-facing, counter-clockwise triangles).
    pub fn to_mesh(&self) -> Result<Mesh, ShapeError> {
        let dims_ok = |d: &[f32]| d.iter().all(|x| x.is_finite() && *x > 0.0);
        if let Some((r, h)) = self.round_dims() {
            if !dims_ok(&[r, h]) {
                return Err(ShapeError::BadDimension);
            }
            // Profiles run from the axis at the bottom to the axis at the top (r, z).
            let profile: Vec<(f32, f32)> = match self {
                Shape::Cylinder { .. } => vec![(0.0, 0.0), (r, 0.0), (r, h), (0.0, h)],
                Shape::Cup { .. } => vec![
                    (0.0, 0.0),
                    (r, 0.0),
                    (r, h),
                    (0.88 * r, h),
                    (0.88 * r, 0.12 * h),
                    (0.0, 0.12 * h),
                ],
                Shape::Bowl { .. } => vec![
                    (0.0, 0.0),
                    (0.5 * r, 0.0),
                    (0.85 * r, 0.45 * h),
                    (r, h),
                    (0.92 * r, h),
                    (0.75 * r, 0.5 * h),
                    (0.42 * r, 0.18 * h),
                    (0.0, 0.18 * h),
                ],
                Shape::Plate { .. } => vec![
                    (0.0, 0.0),
                    (0.65 * r, 0.0),
                    (r, h),
                    (0.93 * r, h),
                    (0.62 * r, 0.35 * h),
                    (0.0, 0.35 * h),
                ],
                Shape::Bottle { .. } => vec![
                    (0.0, 0.0),
                    (r, 0.0),
                    (r, 0.62 * h),
                    (0.45 * r, 0.82 * h),
                    (0.38 * r, 0.84 * h),
                    (0.38 * r, h),
                    (0.0, h),
                ],
                Shape::Box { .. } | Shape::Mesh { .. } | Shape::Asset { .. } => {
                    unreachable!("round_dims is None for these")
                }
            };
            return Ok(Mesh::revolve(&profile, REVOLVE_SEGMENTS));
        }
        match self {
            Shape::Box { size_m } => {
                if !dims_ok(size_m) {
                    return Err(ShapeError::BadDimension);
                }
                Ok(Mesh::cuboid(Vec3::from_array(*size_m)))
            }
            Shape::Mesh {
                vertices_m,
                triangles,
            } => {
                let mesh = Mesh {
                    vertices: vertices_m.iter().map(|v| Vec3::from_array(*v)).collect(),
                    triangles: triangles.clone(),
                };
                mesh.validate()?;
                Ok(mesh)
            }
            Shape::Asset { asset_id } => crate::assets::registry::find(asset_id)
                .map(|a| (*a.mesh).clone())
                .ok_or_else(|| ShapeError::UnknownAsset(asset_id.clone())),
            _ => unreachable!("round shapes returned above"),
        }
    }
}
