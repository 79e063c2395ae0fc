//! Triangle meshes in an object's frame: boxes, surfaces of revolution, bounds, decimation.

use glamx::{Pose3, Vec3};
use std::f32::consts::TAU;

/// An axis-aligned bounding box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Aabb {
    pub fn from_points(points: impl IntoIterator<Item = Vec3>) -> Option<Aabb> {
        let mut it = points.into_iter();
        let first = it.next()?;
        let (min, max) = it.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p)));
        Some(Aabb { min, max })
    }
    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }
    pub fn center(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }
}

/// A triangle mesh in an object's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
}

/// Why triangles and vertices do not make a mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("mesh has no triangles")]
    Empty,
    #[error("mesh triangle {0} names vertex {1}, but the mesh has only {2} vertices")]
    BadIndex(usize, u32, usize),
    #[error("mesh vertex {0} is not finite")]
    NonFiniteVertex(usize),
}

impl Mesh {
    /// Checks that every triangle names a vertex and every vertex is finite.
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::Empty);
        }
        if let Some(i) = self.vertices.iter().position(|v| !v.is_finite()) {
            return Err(MeshError::NonFiniteVertex(i));
        }
        let n = self.vertices.len();
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&bad) = tri.iter().find(|&&i| i as usize >= n) {
                return Err(MeshError::BadIndex(t, bad, n));
            }
        }
        Ok(())
    }

    /// A box of full extents `size`, base centred on the origin.
    pub fn cuboid(size: Vec3) -> Mesh {
        let (hx, hy, h) = (size.x / 2.0, size.y / 2.0, size.z);
        let vertices = vec![
            Vec3::new(-hx, -hy, 0.0),
            Vec3::new(hx, -hy, 0.0),
            Vec3::new(hx, hy, 0.0),
            Vec3::new(-hx, hy, 0.0),
            Vec3::new(-hx, -hy, h),
            Vec3::new(hx, -hy, h),
            Vec3::new(hx, hy, h),
            Vec3::new(-hx, hy, h),
        ];
        let triangles = vec![
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ];
        Mesh {
            vertices,
            triangles,
        }
    }

    /// A surface of revolution about z. `profile` is a polyline of (radius, z) that starts and
    /// ends on the axis (radius 0), so the surface is closed.
    pub fn revolve(profile: &[(f32, f32)], segments: u32) -> Mesh {
        let mut vertices = Vec::new();
        // Index of the ring (or pole) vertex for profile point i at segment s.
        let mut ring_start = Vec::with_capacity(profile.len());
        for &(r, z) in profile {
            ring_start.push(vertices.len() as u32);
            if r <= 0.0 {
                vertices.push(Vec3::new(0.0, 0.0, z));
            } else {
                for s in 0..segments {
                    let a = TAU * s as f32 / segments as f32;
                    vertices.push(Vec3::new(r * a.cos(), r * a.sin(), z));
                }
            }
        }
        let idx = |i: usize, s: u32| -> u32 {
            if profile[i].0 <= 0.0 {
                ring_start[i]
            } else {
                ring_start[i] + s % segments
            }
        };
        let mut triangles = Vec::new();
        for i in 0..profile.len() - 1 {
            for s in 0..segments {
                let (a, b) = (idx(i, s), idx(i, s + 1));
                let (c, d) = (idx(i + 1, s), idx(i + 1, s + 1));
                // Winding: going up the profile and counter-clockwise around z faces outward
                // for a profile that moves outward-then-up (and inward for the inner wall, which
                // is what a hollow cup needs).
                if a != b {
                    triangles.push([a, b, d]);
                }
                if c != d {
                    triangles.push([a, d, c]);
                }
            }
        }
        Mesh {
            vertices,
            triangles,
        }
    }

    /// Vertex clustering on a grid of `cell_m`: vertices in one cell merge into their mean and
    /// collapsed triangles are dropped. Scans carry far more detail than a tabletop camera or
    /// the predicates need, and every geometric query is linear in the vertex count.
    pub fn decimated(&self, cell_m: f32) -> Mesh {
        use std::collections::HashMap;
        let key = |v: Vec3| {
            (
                (v.x / cell_m).floor() as i64,
                (v.y / cell_m).floor() as i64,
                (v.z / cell_m).floor() as i64,
            )
        };
        let mut cells: HashMap<(i64, i64, i64), u32> = HashMap::new();
        let mut sums: Vec<(Vec3, u32)> = Vec::new();
        let remap: Vec<u32> = self
            .vertices
            .iter()
            .map(|&v| {
                let id = *cells.entry(key(v)).or_insert_with(|| {
                    sums.push((Vec3::ZERO, 0));
                    (sums.len() - 1) as u32
                });
                sums[id as usize].0 += v;
                sums[id as usize].1 += 1;
                id
            })
            .collect();
        let vertices = sums.iter().map(|(s, n)| *s / *n as f32).collect();
        let triangles = self
            .triangles
            .iter()
            .map(|t| t.map(|i| remap[i as usize]))
            .filter(|[a, b, c]| a != b && b != c && a != c)
            .collect();
        Mesh {
            vertices,
            triangles,
        }
    }

    pub fn aabb(&self) -> Aabb {
        Aabb::from_points(self.vertices.iter().copied()).unwrap_or(Aabb {
            min: Vec3::ZERO,
            max: Vec3::ZERO,
        })
    }

    /// Vertices moved by `world_from_object`.
    pub fn transformed(&self, world_from_object: &Pose3) -> Vec<Vec3> {
        self.vertices
            .iter()
            .map(|v| world_from_object.transform_point(*v))
            .collect()
    }

    /// Bounding box of the mesh once placed at `world_from_object`.
    pub fn world_aabb(&self, world_from_object: &Pose3) -> Aabb {
        Aabb::from_points(
            self.vertices
                .iter()
                .map(|v| world_from_object.transform_point(*v)),
        )
        .unwrap_or(Aabb {
            min: world_from_object.translation,
            max: world_from_object.translation,
        })
    }

    /// Radius of the smallest circle about the pose's xy position that holds the placed mesh's
    /// footprint (its projection on the table).
    pub fn footprint_radius(&self, world_from_object: &Pose3) -> f32 {
        let c = world_from_object.translation.truncate();
        self.vertices
            .iter()
            .map(|v| (world_from_object.transform_point(*v).truncate() - c).length())
            .fold(0.0, f32::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::Shape;

    /// Signed volume by the divergence theorem: positive iff the triangles face outward.
    fn signed_volume(m: &Mesh) -> f32 {
        m.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| m.vertices[i as usize]);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn cuboid_is_closed_outward_and_sized() {
        let m = Mesh::cuboid(Vec3::new(0.1, 0.2, 0.3));
        assert!((signed_volume(&m) - 0.006).abs() < 1e-6);
        let bb = m.aabb();
        assert_eq!(bb.min.z, 0.0);
        assert!((bb.size() - Vec3::new(0.1, 0.2, 0.3)).length() < 1e-6);
    }

    #[test]
    fn revolved_cylinder_volume_faces_outward() {
        let m = Shape::Cylinder {
            radius_m: 0.05,
            height_m: 0.1,
        }
        .to_mesh()
        .unwrap();
        let v = signed_volume(&m);
        // A 24-gon prism: (n/2) r^2 sin(2pi/n) h.
        let expected = 12.0 * 0.05f32.powi(2) * (TAU / 24.0).sin() * 0.1;
        assert!((v - expected).abs() < 1e-6, "{v} vs {expected}");
    }

    #[test]
    fn every_procedural_shape_builds_with_base_on_origin() {
        for shape in [
            Shape::Cup {
                radius_m: 0.04,
                height_m: 0.09,
            },
            Shape::Bowl {
                radius_m: 0.08,
                height_m: 0.05,
            },
            Shape::Plate {
                radius_m: 0.11,
                height_m: 0.02,
            },
            Shape::Bottle {
                radius_m: 0.035,
                height_m: 0.2,
            },
        ] {
            let m = shape.to_mesh().unwrap();
            assert!(signed_volume(&m) > 0.0, "{shape:?} inside out");
            assert_eq!(m.aabb().min.z, 0.0);
        }
    }

    #[test]
    fn bad_shapes_are_errors_not_panics() {
        assert!(Shape::Box {
            size_m: [0.1, f32::NAN, 0.1]
        }
        .to_mesh()
        .is_err());
        assert!(Shape::Bowl {
            radius_m: -1.0,
            height_m: 0.1
        }
        .to_mesh()
        .is_err());
        let bad = Shape::Mesh {
            vertices_m: vec![[0.0; 3]],
            triangles: vec![[0, 1, 2]],
        };
        assert!(matches!(
            bad.to_mesh(),
            Err(crate::assets::ShapeError::Mesh(MeshError::BadIndex(
                0, 1, 1
            )))
        ));
    }

    #[test]
    fn decimation_merges_close_vertices_and_keeps_the_shape() {
        let fine = Shape::Bowl {
            radius_m: 0.08,
            height_m: 0.05,
        }
        .to_mesh()
        .unwrap();
        let coarse = fine.decimated(0.01);
        assert!(coarse.vertices.len() < fine.vertices.len());
        assert!(!coarse.triangles.is_empty());
        assert!((coarse.aabb().size() - fine.aabb().size()).length() < 0.02);
        // A grid finer than the vertex spacing changes nothing but order.
        assert_eq!(fine.decimated(1e-5).triangles.len(), fine.triangles.len());
    }

    #[test]
    fn footprint_radius_of_rotated_box() {
        let m = Mesh::cuboid(Vec3::new(0.2, 0.2, 0.1));
        let p = Pose3::from_parts(Vec3::new(1.0, 1.0, 0.0), glamx::Quat::from_rotation_z(0.3));
        assert!((m.footprint_radius(&p) - 0.1 * 2f32.sqrt()).abs() < 1e-5);
    }
}
