//! Simulated tabletop scenes: objects dropped on a table and settled in rapier, a camera in
//! front of the table, and the RGB, depth and mask images rendered by ray casting.

use crate::assets::{self, PALETTE, PROCEDURAL};
use crate::geometry::{yaw_pose, Pose3, Vec3};
use crate::physics::{BodySpec, PhysicsError, SettleConfig, World};
use crate::relation::Relation;
use crate::render::{RenderError, Renderer};
use crate::scene::{Camera, Instruction, Intrinsics, Scene, SceneObject, Table};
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
