//! Ray-cast rendering of a simulated scene from its pinhole camera: RGB (object colours with
//! Lambertian shading), metric z-depth and the instance mask — what a robot's RGB-D camera and
//! a perfect segmenter would give. Pixel (u, v) is sampled at its centre (u + 0.5, v + 0.5),
//! the convention `cloud` back-projects with.

use crate::geometry::{Pose3, Vec3};
use crate::scene::TABLE_THICKNESS_M;
use crate::scene::{Camera, Images, SceneObject, Table};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::{Cuboid, TriMesh};
use std::sync::Arc;

const BACKGROUND_RGB: [f32; 3] = [92.0, 96.0, 104.0];
const AMBIENT: f32 = 0.35;
const MAX_RANGE_M: f32 = 20.0;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("object {0}'s mesh cannot be ray cast: {1}")]
    BadMesh(u16, String),
}

/// The world ray through each pixel centre, row-major (z-depth = time of impact: the
/// camera-frame direction has z = 1). A camera-frame direction's x depends on the column and
/// its y on the row only, so each is computed once, exactly as `ray_through_pixel` computes it.
fn pixel_rays(camera: &Camera) -> Vec<Ray> {
    let k = &camera.intrinsics;
    let origin = camera.world_from_camera.translation;
    let rotation = camera.world_from_camera.rotation;
    let xs: Vec<f32> = (0..k.width)
        .map(|u| k.ray_in_camera(u as f32 + 0.5, 0.5).x)
        .collect();
    let mut rays = Vec::with_capacity((k.width * k.height) as usize);
    for v in 0..k.height {
        let y = k.ray_in_camera(0.5, v as f32 + 0.5).y;
        rays.extend(
            xs.iter()
                .map(|&x| Ray::new(origin, rotation * Vec3::new(x, y, 1.0))),
        );
    }
    rays
}

/// `c.round().clamp(0.0, 255.0) as u8` (NaN to 0) without the libm `roundf` call that was a
/// tenth of the shading: below 2^23, `c - trunc(c)` is exact, so the half-way test is too.
fn channel_u8(c: f32) -> u8 {
    if !(c > 0.0) {
        return 0;
    }
    if c >= 255.0 {
        return 255;
    }
    let whole = c as u32;
    (whole + u32::from(c - whole as f32 >= 0.5)) as u8
}

/// The solid ray cast against a box centred at its frame's origin, as parry's
/// `Cuboid::cast_local_ray_and_get_normal(ray, max_toi, true)` gives it (slab test with the
/// same operations, tie rule and normal signs; pinned by a test), without the generic
/// feature bookkeeping: the table is cast at every pixel and this was a quarter of a render.
fn solid_box_cast(half: Vec3, origin: Vec3, dir: Vec3, max_toi: f32) -> Option<(f32, Vec3)> {
    let (lo, hi) = ((-half).to_array(), half.to_array());
    let (o, d) = (origin.to_array(), dir.to_array());
    let inside = || (0..3).all(|i| !(o[i] < lo[i] || o[i] > hi[i]));
    let (mut t_near, mut t_far) = (-f32::MAX, f32::MAX);
    // The axis whose slab the ray enters last, and whether it enters through the max side.
    let mut near_face: Option<(usize, bool)> = None;
    let (mut near_tie, mut far_tie, mut far_set) = (false, false, false);
    for i in 0..3 {
        if d[i] == 0.0 {
            if o[i] < lo[i] || o[i] > hi[i] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[i];
        let (a, b) = ((lo[i] - o[i]) * inv, (hi[i] - o[i]) * inv);
        let (enter, leave, through_max) = if a > b { (b, a, true) } else { (a, b, false) };
        if enter > t_near {
            t_near = enter;
            near_face = Some((i, through_max));
            near_tie = false;
        } else if enter == t_near {
            near_tie = true;
        }
        if leave < t_far {
            t_far = leave;
            far_set = true;
            far_tie = false;
        } else if leave == t_far {
            far_tie = true;
        }
        if t_far < 0.0 || t_near > t_far {
            return None;
        }
    }
    let normal = if near_tie {
        -dir.normalize()
    } else {
        let Some((axis, through_max)) = near_face else {
            return inside().then_some((0.0, Vec3::ZERO));
        };
        let mut n = [0.0; 3];
        n[axis] = if through_max { 1.0 } else { -1.0 };
        Vec3::from_array(n)
    };
    if !far_tie && !far_set {
        return inside().then_some((0.0, Vec3::ZERO));
    }
    if t_near < 0.0 {
        Some((0.0, Vec3::ZERO))
    } else {
        (t_near <= max_toi).then_some((t_near, normal))
    }
}

/// Per-pixel working memory of the renders on one thread, kept between renders (a fresh
/// 1.3 MB per frame was a fifth of a 160x120 render in page faults and zero-filling). Entries
/// are valid where their stamp is the current object's; stamps only grow, so nothing is
/// cleared between objects or frames.
struct Scratch {
    local_rays: Vec<Ray>,
    ray_stamp: Vec<u32>,
    before: Vec<Option<Hit>>,
    saved_stamp: Vec<u32>,
    last_stamp: u32,
}

impl Scratch {
    const fn new() -> Scratch {
        Scratch {
            local_rays: Vec::new(),
            ray_stamp: Vec::new(),
            before: Vec::new(),
            saved_stamp: Vec::new(),
            last_stamp: 0,
        }
    }

    /// A stamp no entry holds yet, with room for `pixels` entries.
    fn next_stamp(&mut self, pixels: usize) -> u32 {
        if self.ray_stamp.len() < pixels || self.last_stamp == u32::MAX {
            *self = Scratch {
                local_rays: vec![Ray::new(Vec3::ZERO, Vec3::Z); pixels],
                ray_stamp: vec![0; pixels],
                before: vec![None; pixels],
                saved_stamp: vec![0; pixels],
                last_stamp: 0,
            };
        }
        self.last_stamp += 1;
        self.last_stamp
    }
}

/// Frames up to this size (640x480) keep their scratch for the thread's next render.
const KEEP_SCRATCH_PIXELS: usize = 640 * 480;

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = const { std::cell::RefCell::new(Scratch::new()) };
}

/// The nearest surface a pixel's ray met so far.
#[derive(Debug, Clone, Copy)]
struct Hit {
    toi: f32,
    normal: Vec3,
    rgb: [f32; 3],
    id: u16,
}

impl Hit {
    fn new(h: &parry3d::query::RayIntersection, rgb: [f32; 3], id: u16) -> Hit {
        Hit {
            toi: h.time_of_impact,
            normal: h.normal,
            rgb,
            id,
        }
    }
}

struct Target {
    id: u16,
    rgb: [f32; 3],
    vertices: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    world_from_object: Pose3,
    /// The ray-cast structure (a BVH), built only where a ray cast needs it (the rasteriser
    /// needs it only at near ties); a library asset's is built once per process.
    mesh: std::sync::OnceLock<Arc<TriMesh>>,
    /// The library asset whose mesh this is, when it is one.
    asset: Option<&'static crate::assets::registry::MeshAsset>,
}

impl Target {
    fn mesh(&self) -> &TriMesh {
        self.mesh.get_or_init(|| {
            // The shared BVH only where the object's mesh is the asset's, unchanged (compared
            // here, where a BVH is needed, not on every render).
            let shared = self
                .asset
                .filter(|a| a.mesh.vertices == self.vertices && a.mesh.triangles == self.triangles)
                .and_then(|a| a.ray_mesh());
            shared.unwrap_or_else(|| {
                Arc::new(
                    TriMesh::new(self.vertices.clone(), self.triangles.clone())
                        .expect("checked non-empty with valid indices in Renderer::new"),
                )
            })
        })
    }
}

/// A scene prepared for rendering (meshes turned into ray-cast structures once).
pub struct Renderer {
    targets: Vec<Target>,
    table: Cuboid,
    table_pose: Pose3,
    table_rgb: [f32; 3],
    light_dir: Vec3,
}

impl Renderer {
    pub fn new(table: &Table, objects: &[SceneObject]) -> Result<Renderer, RenderError> {
        let targets = objects
            .iter()
            .map(|o| {
                let n = o.mesh.vertices.len() as u32;
                if o.mesh.triangles.is_empty() {
                    return Err(RenderError::BadMesh(o.id, "it has no triangles".into()));
                }
                if o.mesh.triangles.iter().flatten().any(|&i| i >= n) {
                    return Err(RenderError::BadMesh(
                        o.id,
                        format!("a triangle indexes past its {n} vertices"),
                    ));
                }
                Ok(Target {
                    id: o.id,
                    rgb: o.color_rgb.map(f32::from),
                    vertices: o.mesh.vertices.clone(),
                    triangles: o.mesh.triangles.clone(),
                    world_from_object: o.world_from_object,
                    mesh: Default::default(),
                    asset: match &o.shape {
                        crate::assets::Shape::Asset { asset_id } => {
                            crate::assets::registry::find(asset_id)
                        }
                        _ => None,
                    },
                })
            })
            .collect::<Result<Vec<_>, RenderError>>()?;
        Ok(Renderer {
            targets,
            table: Cuboid::new(Vec3::new(
                table.size_m[0] / 2.0,
                table.size_m[1] / 2.0,
                TABLE_THICKNESS_M / 2.0,
            )),
            table_pose: Pose3::from_translation(Vec3::new(0.0, 0.0, -TABLE_THICKNESS_M / 2.0)),
            table_rgb: table.color_rgb.map(f32::from),
            light_dir: Vec3::new(0.3, -0.4, 1.0).normalize(),
        })
    }

    /// Renders colour, depth and mask: the table by a ray per pixel, each object by
    /// rasterising its triangles. A triangle is tested only at the pixel centres its projection
    /// covers and where nothing nearer was hit yet, with the very ray-triangle routine parry's
    /// mesh ray cast runs at its leaves, in the object's own frame: the depth and mask are
    /// bit-identical to [`Self::render_ray_cast`] (pinned by a test) at a fraction of its cost.
    pub fn render(&self, camera: &Camera) -> Images {
        let k = &camera.intrinsics;
        let rays = pixel_rays(camera);
        let mut hits: Vec<Option<Hit>> = rays.iter().map(|r| self.table_hit_local(r)).collect();
        let camera_from_world = camera.world_from_camera.inverse();
        SCRATCH.with_borrow_mut(|scratch| {
            for t in &self.targets {
                let stamp = scratch.next_stamp(rays.len());
                if !self.rasterise(t, stamp, k, &camera_from_world, &rays, &mut hits, scratch) {
                    // Part of the object is behind the camera plane: no projection, cast instead.
                    for (ray, hit) in rays.iter().zip(hits.iter_mut()) {
                        let limit = hit.map_or(MAX_RANGE_M, |b| b.toi);
                        if let Some(h) = Self::target_hit(t, ray, limit) {
                            *hit = Some(h);
                        }
                    }
                }
            }
            // A big frame's scratch (68 bytes a pixel: 140 MB at 1920x1080) is not kept.
            if rays.len() > KEEP_SCRATCH_PIXELS {
                *scratch = Scratch::new();
            }
        });
        self.images(k, &rays, &hits)
    }

    /// The reference renderer: one parry ray cast per pixel against the table and every mesh.
    pub fn render_ray_cast(&self, camera: &Camera) -> Images {
        let k = &camera.intrinsics;
        let rays = pixel_rays(camera);
        let hits: Vec<Option<Hit>> = rays
            .iter()
            .map(|ray| {
                let mut best = self.table_hit(ray);
                for t in &self.targets {
                    let limit = best.map_or(MAX_RANGE_M, |b| b.toi);
                    if let Some(h) = Self::target_hit(t, ray, limit) {
                        best = Some(h);
                    }
                }
                best
            })
            .collect();
        self.images(k, &rays, &hits)
    }

    fn table_hit(&self, ray: &Ray) -> Option<Hit> {
        self.table
            .cast_ray_and_get_normal(&self.table_pose, ray, MAX_RANGE_M, true)
            .map(|h| Hit::new(&h, self.table_rgb, 0))
    }

    /// [`Self::table_hit`] without the pose round trip: the table's pose is a pure
    /// translation, so its frame's ray is the world ray shifted (what parry's transform gives).
    fn table_hit_local(&self, ray: &Ray) -> Option<Hit> {
        let origin = ray.origin - self.table_pose.translation;
        solid_box_cast(self.table.half_extents, origin, ray.dir, MAX_RANGE_M).map(
            |(toi, normal)| Hit {
                toi,
                normal,
                rgb: self.table_rgb,
                id: 0,
            },
        )
    }

    /// The mesh hit nearer than `limit`, as parry's mesh ray cast reports it.
    fn target_hit(t: &Target, ray: &Ray, limit: f32) -> Option<Hit> {
        t.mesh()
            .cast_ray_and_get_normal(&t.world_from_object, ray, limit, false)
            .filter(|h| h.time_of_impact < limit)
            .map(|h| Hit::new(&h, t.rgb, t.id))
    }

    /// Draws one object into `hits`; false (nothing drawn) when a vertex is not in front of
    /// the camera, where a projection would fold.
    #[allow(clippy::too_many_arguments)]
    fn rasterise(
        &self,
        t: &Target,
        stamp: u32,
        k: &crate::scene::Intrinsics,
        camera_from_world: &Pose3,
        rays: &[Ray],
        hits: &mut [Option<Hit>],
        scratch: &mut Scratch,
    ) -> bool {
        const NEAR_M: f32 = 1e-3;
        let camera_from_object = *camera_from_world * t.world_from_object;
        let verts: Vec<Vec3> = t
            .vertices
            .iter()
            .map(|&v| camera_from_object.transform_point(v))
            .collect();
        if verts.iter().any(|v| !(v.z > NEAR_M)) {
            return false;
        }
        let (w, h) = (k.width as i64, k.height as i64);
        let projected: Vec<glamx::Vec2> = verts.iter().map(|v| k.project(*v)).collect();
        // Pixels where two hits came within NEAR_TIE of each other: there parry's tree walk
        // may keep either (it skips a box whose entry rounds to the best so far), so the
        // mesh ray cast decides.
        let mut near_ties: Vec<usize> = Vec::new();
        const NEAR_TIE: f32 = 1e-6;
        for idx in &t.triangles {
            let [a, b, c] = idx.map(|i| i as usize);
            let (pa, pb, pc) = (projected[a], projected[b], projected[c]);
            // Pixel centres are at integer + 0.5. The screen-space tests below only skip
            // pixels that are outside by more than SLACK_PX, far beyond the projection's
            // rounding; the hit itself is decided by the ray-triangle routine.
            const SLACK_PX: f32 = 0.01;
            let lo = pa.min(pb).min(pc) - glamx::Vec2::splat(0.5 + SLACK_PX);
            let hi = pa.max(pb).max(pc) - glamx::Vec2::splat(0.5 - SLACK_PX);
            let (u0, v0) = ((lo.x.ceil() as i64).max(0), (lo.y.ceil() as i64).max(0));
            let (u1, v1) = (
                (hi.x.floor() as i64).min(w - 1),
                (hi.y.floor() as i64).min(h - 1),
            );
            if u0 > u1 || v0 > v1 {
                continue;
            }
            // Signed distances to the three edges (either winding); a pixel outside any
            // edge by more than the slack cannot be hit.
            let area = (pb - pa).perp_dot(pc - pa);
            let edges = [(pa, pb), (pb, pc), (pc, pa)].map(|(p, q)| {
                let len = (q - p).length().max(1e-12);
                (p, (q - p) / len * area.signum())
            });
            let degenerate = area.abs() < 1e-9;
            // A hit's time of impact is its camera z (the ray's camera-frame z is 1), never
            // below the nearest vertex's: farther pixels already hit nearer need no test.
            let z_min = verts[a].z.min(verts[b].z).min(verts[c].z) * (1.0 - 1e-4) - 1e-6;
            let tri = parry3d::shape::Triangle::new(t.vertices[a], t.vertices[b], t.vertices[c]);
            for v in v0..=v1 {
                for u in u0..=u1 {
                    let q = glamx::Vec2::new(u as f32 + 0.5, v as f32 + 0.5);
                    if !degenerate && edges.iter().any(|(p, d)| d.perp_dot(q - *p) < -SLACK_PX) {
                        continue;
                    }
                    let p = (v * w + u) as usize;
                    let limit = hits[p].map_or(MAX_RANGE_M, |b| b.toi);
                    if limit < z_min {
                        continue;
                    }
                    // The pixel's ray in the object's frame, made once as parry makes it.
                    if scratch.ray_stamp[p] != stamp {
                        scratch.ray_stamp[p] = stamp;
                        scratch.local_rays[p] = rays[p].inverse_transform_by(&t.world_from_object);
                    }
                    let ray = scratch.local_rays[p];
                    let reach = limit * (1.0 + NEAR_TIE);
                    if let Some(hit) = tri.cast_local_ray_and_get_normal(&ray, reach, false) {
                        if (hit.time_of_impact - limit).abs() <= limit * NEAR_TIE {
                            near_ties.push(p);
                        }
                        if hit.time_of_impact < limit {
                            if scratch.saved_stamp[p] != stamp {
                                scratch.saved_stamp[p] = stamp;
                                scratch.before[p] = hits[p];
                            }
                            let hit = hit.transform_by(&t.world_from_object);
                            hits[p] = Some(Hit::new(&hit, t.rgb, t.id));
                        }
                    }
                }
            }
        }
        // A pixel can tie at several triangles: decide it once.
        near_ties.sort_unstable();
        near_ties.dedup();
        for p in near_ties {
            // What the pixel held before this object: the mesh ray cast starts from there.
            let prior = if scratch.saved_stamp[p] == stamp {
                scratch.before[p]
            } else {
                hits[p]
            };
            let limit = prior.map_or(MAX_RANGE_M, |b| b.toi);
            hits[p] = Self::target_hit(t, &rays[p], limit).or(prior);
        }
        true
    }

    fn images(&self, k: &crate::scene::Intrinsics, rays: &[Ray], hits: &[Option<Hit>]) -> Images {
        let n = hits.len();
        let mut color_rgb = Vec::with_capacity(n * 3);
        let mut depth_m = Vec::with_capacity(n);
        let mut mask = Vec::with_capacity(n);
        for (ray, hit) in rays.iter().zip(hits) {
            let (rgb, depth, id) = self.shade(ray, hit.as_ref());
            color_rgb.extend(rgb.map(channel_u8));
            depth_m.push(depth);
            mask.push(id);
        }
        Images {
            width: k.width,
            height: k.height,
            color_rgb,
            depth_m,
            instance_mask: Some(mask),
        }
    }

    fn shade(&self, ray: &Ray, hit: Option<&Hit>) -> ([f32; 3], f32, u16) {
        match hit {
            None => (BACKGROUND_RGB, f32::NAN, 0),
            Some(h) => {
                // Inner walls (a bowl's inside) face away from the ray: light their visible side.
                let n = if h.normal.dot(ray.dir) > 0.0 {
                    -h.normal
                } else {
                    h.normal
                };
                let lambert = AMBIENT + (1.0 - AMBIENT) * n.dot(self.light_dir).max(0.0);
                (h.rgb.map(|c| c * lambert), h.toi, h.id)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::Shape;
    use crate::scene::Intrinsics;

    #[test]
    fn top_down_view_sees_box_at_correct_depth() {
        let shape = Shape::Box {
            size_m: [0.1, 0.1, 0.1],
        };
        let obj = SceneObject {
            id: 3,
            asset_id: "proc/box".into(),
            label: "box".into(),
            category: "box".into(),
            synonyms: vec![],
            color_name: "red".into(),
            color_rgb: [200, 40, 40],
            mesh: shape.to_mesh().unwrap(),
            shape,
            world_from_object: Pose3::IDENTITY,
            fixed: false,
        };
        let table = Table {
            size_m: [3.0, 3.0],
            color_rgb: [180, 150, 110],
        };
        let k = Intrinsics::from_fov(32, 32, 60f32.to_radians());
        let cam = Camera::looking_at(k, Vec3::new(0.0, -0.001, 1.0), Vec3::ZERO);
        let img = Renderer::new(&table, &[obj]).unwrap().render(&cam);
        let centre = (16 * 32 + 16) as usize;
        assert_eq!(img.instance_mask.as_ref().unwrap()[centre], 3);
        assert!(
            (img.depth_m[centre] - 0.9).abs() < 1e-3,
            "{}",
            img.depth_m[centre]
        );
        // A corner pixel sees the table at ~1 m along its ray's z.
        assert_eq!(img.instance_mask.as_ref().unwrap()[0], 0);
        assert!((img.depth_m[0] - 1.0).abs() < 1e-2);
        assert!(img.color_rgb[centre * 3] > img.color_rgb[centre * 3 + 1]);
    }

    #[test]
    fn solid_box_cast_is_parrys_cuboid_cast_to_the_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let half = Vec3::new(0.6, 0.45, TABLE_THICKNESS_M / 2.0);
        let cuboid = Cuboid::new(half);
        let mut rays = vec![];
        for _ in 0..200_000 {
            let mut v = || rng.random_range(-1.5f32..1.5);
            let origin = Vec3::new(v(), v(), v());
            let mut dir = Vec3::new(v(), v(), v());
            // Axis-parallel rays, rays through edges and corners, rays from inside.
            match rng.random_range(0..6) {
                0 => dir.x = 0.0,
                1 => {
                    dir.x = 0.0;
                    dir.y = 0.0
                }
                2 => dir = half - origin,
                3 => dir = Vec3::new(half.x, -half.y, half.z) - origin,
                _ => {}
            }
            rays.push(Ray::new(origin, dir));
            rays.push(Ray::new(origin * 0.01, dir));
        }
        rays.push(Ray::new(Vec3::ZERO, Vec3::ZERO));
        rays.push(Ray::new(Vec3::new(2.0, 0.0, 0.0), Vec3::ZERO));
        for ray in rays {
            for max_toi in [MAX_RANGE_M, 0.5] {
                let ours = solid_box_cast(half, ray.origin, ray.dir, max_toi);
                let parry = cuboid
                    .cast_local_ray_and_get_normal(&ray, max_toi, true)
                    .map(|h| (h.time_of_impact, h.normal));
                let bits = |h: Option<(f32, Vec3)>| {
                    h.map(|(t, n)| (t.to_bits(), n.to_array().map(f32::to_bits)))
                };
                assert_eq!(bits(ours), bits(parry), "{ray:?} {max_toi}");
            }
        }
    }

    #[test]
    fn channel_u8_rounds_as_round_clamp_cast_does() {
        let mut specials = vec![f32::NAN, -0.0, -0.5, -1.0, 0.5, 254.5, 255.0, 255.49, 1e9];
        // Every float within a few ulps of each half-way point, and a dense sweep.
        for i in 0..=512 {
            let h = i as f32 * 0.5;
            let mut x = h;
            for _ in 0..4 {
                x = f32::from_bits(x.to_bits().saturating_sub(1));
                specials.push(x);
            }
            specials.extend([h, f32::from_bits(h.to_bits() + 1)]);
        }
        specials.extend((0..300_000).map(|i| i as f32 * 0.001));
        for c in specials {
            assert_eq!(channel_u8(c), c.round().clamp(0.0, 255.0) as u8, "{c}");
        }
    }

    /// The rasteriser must give the ray cast's depth and mask bit for bit (the dataset's
    /// clouds come from them), on procedural and library scenes, concave objects included.
    #[test]
    fn rasterised_depth_and_mask_are_the_ray_casts_bit_for_bit() {
        let mut scenes = vec![];
        for seed in 0..8u64 {
            let cfg = crate::sim::SceneConfig::default()
                .seed(seed)
                .object_count(5)
                .image_size(160, 120);
            scenes.push(crate::sim::generate(&cfg).unwrap());
            if let Ok(library) = crate::assets::library(crate::assets::Split::Train) {
                scenes.push(crate::sim::generate_from(&cfg, library).unwrap());
            }
        }
        let (mut pixels, mut colour_differs) = (0usize, 0usize);
        for scene in &scenes {
            let r = Renderer::new(&scene.table, &scene.objects).unwrap();
            let (fast, slow) = (r.render(&scene.camera), r.render_ray_cast(&scene.camera));
            assert_eq!(fast.instance_mask, slow.instance_mask, "{}", scene.name);
            for (i, (a, b)) in fast.depth_m.iter().zip(&slow.depth_m).enumerate() {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{} pixel {i}: depth {a} vs {b}",
                    scene.name
                );
            }
            pixels += fast.depth_m.len();
            colour_differs += fast
                .color_rgb
                .chunks(3)
                .zip(slow.color_rgb.chunks(3))
                .filter(|(a, b)| a != b)
                .count();
        }
        // Colour may differ only where a ray meets two triangles at the same depth (a shared
        // edge), whose normals the two renderers may pick differently.
        assert!(
            colour_differs * 1000 <= pixels,
            "{colour_differs} of {pixels} pixels differ in colour"
        );
    }
}
