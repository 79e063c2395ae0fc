//! Simulated tabletop scenes: objects dropped on a table and settled in rapier, a camera in
//! front of the table, and the RGB, depth and mask images rendered by ray casting.

/// The RGB-D renderer of simulated scenes.
pub mod render;

use crate::assets::{self, PALETTE, PROCEDURAL};
use crate::geometry::{yaw_pose, Pose3, Vec3};
use crate::physics::{BodySpec, PhysicsError, SettleConfig, World};
use crate::relation::Relation;
use crate::scene::{Camera, Instruction, Intrinsics, Scene, SceneObject, Table};
use crate::sim::render::{RenderError, Renderer};
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};

/// The bounds of a generated scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneConfig {
    pub seed: u64,
    pub object_count: usize,
    pub image_width: u32,
    pub image_height: u32,
    pub table_size_m: [f32; 2],
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            seed: 0,
            object_count: 4,
            image_width: 320,
            image_height: 240,
            table_size_m: [0.9, 0.7],
        }
    }
}

impl SceneConfig {
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    pub fn object_count(mut self, n: usize) -> Self {
        self.object_count = n;
        self
    }
    pub fn image_size(mut self, width: u32, height: u32) -> Self {
        self.image_width = width;
        self.image_height = height;
        self
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("a scene holds 1 to 8 objects, {0} were asked for")]
    ObjectCount(usize),
    #[error("images must be between 16x16 and 4096x4096 pixels, {0}x{1} were asked for")]
    ImageSize(u32, u32),
    #[error("could not find room for {0} objects on the table after many tries; ask for fewer")]
    NoRoom(usize),
    #[error("the object library is empty")]
    EmptyLibrary,
    #[error("object '{0}': {1}")]
    Shape(&'static str, String),
    #[error(transparent)]
    Physics(#[from] PhysicsError),
    #[error(transparent)]
    Render(#[from] RenderError),
}

/// Where objects are dropped: the middle of the table, away from its edges.
const DROP_AREA_HALF_M: [f32; 2] = [0.26, 0.2];
/// Gap kept between footprint circles when dropping, so objects start apart.
const DROP_GAP_M: f32 = 0.015;

/// A deterministic function of the config: same config, same scene, same bytes.
pub fn generate(cfg: &SceneConfig) -> Result<Scene, SimError> {
    generate_from(cfg, PROCEDURAL)
}

/// [`generate`], drawing objects from `library`.
pub fn generate_from(cfg: &SceneConfig, library: &[assets::AssetSpec]) -> Result<Scene, SimError> {
    if library.is_empty() {
        return Err(SimError::EmptyLibrary);
    }
    if cfg.object_count == 0 || cfg.object_count > 8 {
        return Err(SimError::ObjectCount(cfg.object_count));
    }
    let (w, h) = (cfg.image_width, cfg.image_height);
    if !(16..=4096).contains(&w) || !(16..=4096).contains(&h) {
        return Err(SimError::ImageSize(w, h));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let table = Table {
        size_m: cfg.table_size_m,
        color_rgb: [176, 144, 104],
    };

    // Objects with distinct (colour, label), so every object can be named unambiguously.
    let mut objects: Vec<SceneObject> = Vec::new();
    let mut attempts = 0;
    while objects.len() < cfg.object_count {
        attempts += 1;
        if attempts > 2000 {
            return Err(SimError::NoRoom(cfg.object_count));
        }
        let spec = library.choose(&mut rng).ok_or(SimError::EmptyLibrary)?;
        let drawn = *PALETTE.choose(&mut rng).expect("palette is not empty");
        let (color_name, color_rgb) = spec.color.unwrap_or(drawn);
        if objects
            .iter()
            .any(|o| o.label == spec.label && o.color_name == color_name)
        {
            continue;
        }
        let shape = spec.sample_shape(&mut rng);
        // Library meshes resolve through the registry, which can be missing: an error, not a panic.
        let mesh = shape
            .to_mesh()
            .map_err(|e| SimError::Shape(spec.asset_id, e.to_string()))?;
        let xy = [
            rng.random_range(-DROP_AREA_HALF_M[0]..DROP_AREA_HALF_M[0]),
            rng.random_range(-DROP_AREA_HALF_M[1]..DROP_AREA_HALF_M[1]),
        ];
        let pose = yaw_pose(
            Vec3::new(xy[0], xy[1], 0.005),
            rng.random_range(-3.14159..3.14159),
        );
        let radius = mesh.footprint_radius(&pose);
        let overlaps = objects.iter().any(|o| {
            let d = (o.world_from_object.translation - pose.translation)
                .truncate()
                .length();
            d < radius + o.mesh.footprint_radius(&o.world_from_object) + DROP_GAP_M
        });
        if overlaps {
            continue;
        }
        objects.push(SceneObject {
            id: objects.len() as u16 + 1,
            asset_id: spec.asset_id.into(),
            label: spec.label.into(),
            category: spec.category.into(),
            synonyms: spec.synonyms.iter().map(|s| s.to_string()).collect(),
            color_name: color_name.into(),
            color_rgb,
            shape,
            mesh,
            world_from_object: pose,
            fixed: false,
        });
    }

    settle_in_place(&table, &mut objects)?;

    // The viewer stands at the table's front edge (-y), looking down at the middle.
    let eye = Vec3::new(
        rng.random_range(-0.05..0.05),
        -0.62 + rng.random_range(-0.03..0.03),
        0.52 + rng.random_range(-0.03..0.03),
    );
    let camera = Camera::looking_at(
        Intrinsics::from_fov(w, h, 62f32.to_radians()),
        eye,
        Vec3::new(0.0, 0.02, 0.0),
    );
    let images = Renderer::new(&table, &objects)?.render(&camera);

    let instructions = example_instructions(&objects, &mut rng);
    Ok(Scene {
        name: format!("sim-{}", cfg.seed),
        seed: Some(cfg.seed),
        table,
        camera,
        objects,
        instructions,
        images: Some(images),
    })
}

/// Settles the objects and writes their resting poses back.
pub fn settle_in_place(table: &Table, objects: &mut [SceneObject]) -> Result<bool, PhysicsError> {
    let specs: Vec<BodySpec> = objects.iter().map(BodySpec::of).collect();
    let mut world = World::new(table, &specs)?;
    let out = world.settle(
        &SettleConfig {
            max_duration_secs: 4.0,
            ..Default::default()
        },
        &mut (),
    );
    for s in &out.final_states {
        if let Some(o) = objects.iter_mut().find(|o| o.id == s.id) {
            o.world_from_object =
                Pose3::from_parts(s.pose.translation, s.pose.rotation.normalize());
        }
    }
    Ok(out.at_rest)
}

/// One instruction per relation the objects allow, named by colour and label. These are
/// examples for the debugger; whether each is feasible is for the sampler to find out.
fn example_instructions(objects: &[SceneObject], rng: &mut impl Rng) -> Vec<Instruction> {
    let name = |o: &SceneObject| format!("the {} {}", o.color_name, o.label);
    let mut out = Vec::new();
    if objects.len() < 2 {
        return out;
    }
    for relation in Relation::ALL {
        let need = relation.reference_count() + 1;
        if objects.len() < need {
            continue;
        }
        let picked: Vec<&SceneObject> = objects.choose_multiple(rng, need).collect();
        let movable = picked[0];
        let refs = &picked[1..];
        if relation == Relation::OnTopOf
            && !assets::find(&refs[0].asset_id).is_some_and(|a| a.supports_objects)
        {
            continue;
        }
        let text = match relation {
            Relation::Between => format!(
                "put {} between {} and {}",
                name(movable),
                name(refs[0]),
                name(refs[1])
            ),
            _ => format!(
                "put {} {} {}",
                name(movable),
                relation.phrase(),
                name(refs[0])
            ),
        };
        out.push(Instruction {
            text,
            movable_id: movable.id,
            reference_ids: refs.iter().map(|o| o.id).collect(),
            relation,
            goal: None,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_scene_is_settled_on_the_table_and_visible() {
        let scene = generate(
            &SceneConfig::default()
                .seed(7)
                .object_count(4)
                .image_size(96, 72),
        )
        .unwrap();
        assert_eq!(scene.objects.len(), 4);
        for o in &scene.objects {
            let bb = o.mesh.world_aabb(&o.world_from_object);
            assert!(
                bb.min.z > -0.01 && bb.min.z < 0.01,
                "{} rests at {}",
                o.display_name(),
                bb.min.z
            );
        }
        let mask = scene
            .images
            .as_ref()
            .unwrap()
            .instance_mask
            .as_ref()
            .unwrap();
        for o in &scene.objects {
            assert!(
                mask.iter().any(|&m| m == o.id),
                "{} not visible",
                o.display_name()
            );
        }
    }

    #[test]
    fn same_seed_same_scene() {
        let cfg = SceneConfig::default()
            .seed(11)
            .object_count(3)
            .image_size(64, 48);
        // Compared as file bytes: background depth is NaN, and NaN != NaN.
        let bytes = |s: &Scene| crate::scene::write_scene_bytes(s).unwrap();
        assert_eq!(
            bytes(&generate(&cfg).unwrap()),
            bytes(&generate(&cfg).unwrap())
        );
    }

    #[test]
    fn bad_configs_are_errors() {
        assert!(matches!(
            generate(&SceneConfig::default().object_count(0)),
            Err(SimError::ObjectCount(0))
        ));
        assert!(matches!(
            generate(&SceneConfig::default().image_size(4, 4)),
            Err(SimError::ImageSize(4, 4))
        ));
    }
}

// ---- Captured frames as hard as a real desk (for testing the import). ----

/// What a real RGB-D capture of a cluttered desk adds to a clean rendering.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Artefacts {
    /// Mixed depths ("flying pixels") one or two pixels wide on the far side of every depth edge.
    pub flying_pixels: bool,
    /// Kinect-like noise, growing with the square of the distance
    /// ([`crate::scene::depth_noise_m`]).
    pub noise: bool,
    /// Holes: blobs without depth (dark or shiny surfaces) and 1% single-pixel dropouts.
    pub holes: bool,
}

impl Artefacts {
    pub const ALL: Artefacts = Artefacts {
        flying_pixels: true,
        noise: true,
        holes: true,
    };
    pub const NONE: Artefacts = Artefacts {
        flying_pixels: false,
        noise: false,
        holes: false,
    };
}

/// A simulated capture of a cluttered desk: the generated scene (the ground truth: the objects
/// on the table, plus one at the table's back edge) rendered with a room around it (a wall
/// behind the table, a floor, a tall cabinet beside it, a monitor on the table at the back,
/// objects on the floor beyond the edge) and degraded by [`Artefacts`].
#[derive(Debug, Clone)]
pub struct ClutteredFrame {
    /// The objects a user could move (ground truth; its images are the clean rendering).
    pub truth: Scene,
    /// Everything else that was rendered (ids from [`Self::FIRST_BACKGROUND_ID`]); the monitor
    /// stands on the table and is the only one over it.
    pub background: Vec<SceneObject>,
    pub rgb: Vec<u8>,
    pub depth_m: Vec<f32>,
}

impl ClutteredFrame {
    pub const FIRST_BACKGROUND_ID: u16 = 100;
}

/// Height of the table top above the floor.
const TABLE_HEIGHT_M: f32 = 0.75;

fn box_object(
    id: u16,
    label: &str,
    color: &str,
    size_m: [f32; 3],
    at: Vec3,
) -> Result<SceneObject, SimError> {
    let shape = crate::assets::Shape::Box { size_m };
    let mesh = shape
        .to_mesh()
        .map_err(|e| SimError::Shape("background box", e.to_string()))?;
    Ok(SceneObject {
        id,
        asset_id: format!("background/{label}"),
        label: label.into(),
        category: label.into(),
        synonyms: vec![],
        color_name: color.into(),
        color_rgb: assets::color_rgb(color).unwrap_or([128, 128, 128]),
        shape,
        mesh,
        world_from_object: Pose3::from_translation(at),
        fixed: true,
    })
}

/// See [`ClutteredFrame`]. Deterministic in `cfg` (and `artefacts`).
pub fn cluttered_frame(
    cfg: &SceneConfig,
    artefacts: Artefacts,
) -> Result<ClutteredFrame, SimError> {
    let mut truth = generate(cfg)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5eed_c1a7_u64);
    let [tx, ty] = truth.table.size_m.map(|s| s / 2.0);
    let b = ClutteredFrame::FIRST_BACKGROUND_ID;
    let floor_z = -TABLE_HEIGHT_M;
    let background = vec![
        // Floor and the wall behind the table (beyond its back edge).
        box_object(
            b,
            "floor",
            "white",
            [6.0, 6.0, 0.1],
            Vec3::new(0.0, 0.0, floor_z - 0.1),
        )?,
        box_object(
            b + 1,
            "wall",
            "white",
            [6.0, 0.1, 2.5],
            Vec3::new(0.0, ty + 0.3, floor_z),
        )?,
        // A tall cabinet beside the table, taller than the table top.
        box_object(
            b + 2,
            "cabinet",
            "brown",
            [0.45, 0.5, 1.2],
            Vec3::new(tx + 0.3, 0.15, floor_z),
        )?,
        // A monitor on the table at the back: larger than any tabletop object.
        box_object(
            b + 3,
            "monitor",
            "black",
            [0.5, 0.06, 0.32],
            Vec3::new(-tx * 0.35, ty - 0.06, 0.0),
        )?,
        // Objects on the floor beyond the table's edges.
        box_object(
            b + 4,
            "box",
            "green",
            [0.1, 0.1, 0.1],
            Vec3::new(-tx - 0.25, -0.1, floor_z),
        )?,
        box_object(
            b + 5,
            "box",
            "red",
            [0.08, 0.08, 0.12],
            Vec3::new(tx + 0.2, -ty - 0.1, floor_z),
        )?,
    ];
    // The monitor must not stand on a generated object.
    let monitor = &background[3];
    let mbb = monitor.mesh.world_aabb(&monitor.world_from_object);
    truth.objects.retain(|o| {
        let bb = o.mesh.world_aabb(&o.world_from_object);
        // 3 cm clear of it (touching objects merge into one cluster: a separate problem).
        bb.max.x < mbb.min.x - 0.03 || bb.min.x > mbb.max.x + 0.03 || bb.max.y < mbb.min.y - 0.03
    });
    for (i, o) in truth.objects.iter_mut().enumerate() {
        o.id = i as u16 + 1;
    }
    // An object at the back edge of the table (5 cm box, its back face 1 cm from the edge).
    let colors: Vec<&str> = PALETTE
        .iter()
        .map(|(n, _)| *n)
        .filter(|n| {
            !truth
                .objects
                .iter()
                .any(|o| o.color_name == *n && o.label == "box")
        })
        .filter(|n| !matches!(*n, "white" | "black"))
        .collect();
    for _ in 0..20 {
        let x = rng.random_range(0.14..tx * 0.7);
        let at = Vec3::new(x, ty - 0.035, 0.0);
        let clear = truth.objects.iter().all(|o| {
            (o.world_from_object.translation - at).truncate().length()
                > o.mesh.footprint_radius(&o.world_from_object) + 0.05
        });
        if clear {
            let color = *colors.choose(&mut rng).unwrap_or(&"red");
            let id = truth.objects.len() as u16 + 1;
            let mut edge = box_object(id, "box", color, [0.05; 3], at)?;
            edge.fixed = false;
            edge.category = "box".into();
            truth.objects.push(edge);
            break;
        }
    }
    let mut all = truth.objects.clone();
    all.extend(background.iter().cloned());
    let clean = Renderer::new(&truth.table, &all)?.render(&truth.camera);
    let k = truth.camera.intrinsics;
    let mut depth_m = clean.depth_m.clone();
    degrade(&k, &mut depth_m, artefacts, &mut rng);
    // The ground truth's own images: the clean rendering, its mask with the objects on the
    // table only (the generated ones and the monitor).
    let mut images = clean.clone();
    if let Some(mask) = images.instance_mask.as_mut() {
        for m in mask.iter_mut().filter(|m| **m >= b && **m != b + 3) {
            *m = 0;
        }
    }
    truth.instructions = example_instructions(&truth.objects, &mut rng);
    truth.images = Some(images);
    Ok(ClutteredFrame {
        truth,
        background,
        rgb: clean.color_rgb,
        depth_m,
    })
}

/// Degrades a clean depth image as a real RGB-D sensor would (`artefacts`, in this order:
/// flying pixels at depth edges, distance-dependent noise, holes).
pub fn degrade(k: &Intrinsics, depth_m: &mut [f32], artefacts: Artefacts, rng: &mut impl Rng) {
    if artefacts.flying_pixels {
        add_flying_pixels(k, depth_m, rng);
    }
    if artefacts.noise {
        add_depth_noise(depth_m, rng);
    }
    if artefacts.holes {
        add_holes(k, depth_m, rng);
    }
}

/// Kinect-like depth noise ([`crate::scene::depth_noise_m`], growing with the square of
/// the distance) on every measured pixel.
pub fn add_depth_noise(depth_m: &mut [f32], rng: &mut impl Rng) {
    for d in depth_m.iter_mut().filter(|d| d.is_finite() && **d > 0.0) {
        *d += crate::scene::depth_noise_m(*d) * crate::util::standard_normal(rng);
    }
}

/// Mixed depths on the far side of each depth edge (> 2 cm), one pixel wide, sometimes two.
fn add_flying_pixels(k: &Intrinsics, depth_m: &mut [f32], rng: &mut impl Rng) {
    let (w, h) = (k.width as i64, k.height as i64);
    let src = depth_m.to_vec();
    let at = |u: i64, v: i64| -> Option<f32> {
        (u >= 0 && v >= 0 && u < w && v < h)
            .then(|| src[(v * w + u) as usize])
            .filter(|d| d.is_finite())
    };
    for v in 0..h {
        for u in 0..w {
            let Some(z) = at(u, v) else { continue };
            for (du, dv) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                // (u, v) is on the far side of an edge to its neighbour (u+du, v+dv).
                let Some(near) = at(u + du, v + dv) else {
                    continue;
                };
                if z - near > 0.02 && rng.random::<f32>() < 0.8 {
                    let t = rng.random_range(0.15..0.85);
                    depth_m[(v * w + u) as usize] = near + t * (z - near);
                    let (u2, v2) = (u - du, v - dv);
                    if let Some(z2) = at(u2, v2) {
                        if rng.random::<f32>() < 0.4 && z2 - near > 0.02 {
                            depth_m[(v2 * w + u2) as usize] =
                                near + (t + 0.5 * (1.0 - t)) * (z2 - near);
                        }
                    }
                    break;
                }
            }
        }
    }
}

/// Blobs without depth (about 0.5% of the image, radii scaled with the image) and 1% dropouts.
fn add_holes(k: &Intrinsics, depth_m: &mut [f32], rng: &mut impl Rng) {
    let (w, h) = (k.width as i64, k.height as i64);
    let scale = (w as f32 / 320.0).max(1.0);
    let blobs = 12;
    for _ in 0..blobs {
        let (cu, cv) = (rng.random_range(0..w), rng.random_range(0..h));
        let r = (rng.random_range(1.5..4.0) * scale) as i64;
        for v in (cv - r).max(0)..(cv + r + 1).min(h) {
            for u in (cu - r).max(0)..(cu + r + 1).min(w) {
                if (u - cu).pow(2) + (v - cv).pow(2) <= r * r {
                    depth_m[(v * w + u) as usize] = f32::NAN;
                }
            }
        }
    }
    for d in depth_m.iter_mut() {
        if rng.random::<f32>() < 0.01 {
            *d = f32::NAN;
        }
    }
}
