//! The object library available to simulated scenes.
//!
//! For now it holds procedural objects (box, block, can, mug, bowl, plate, bottle) with real-world
//! sizes and a colour palette; the registry mesh packages join it in the object-library issue.
//! Labels, categories and synonyms here are what the instruction grounding matches against.

pub mod registry;

mod shape;
use rand::Rng;
pub use shape::{Shape, ShapeError};
use std::sync::OnceLock;

/// One kind of object a scene can contain.
#[derive(Debug, Clone, Copy)]
pub struct AssetSpec {
    /// Stable id stored in scene files.
    pub asset_id: &'static str,
    pub label: &'static str,
    pub category: &'static str,
    pub synonyms: &'static [&'static str],
    /// Whether another object may be placed on top of it ("on top of" reference).
    pub supports_objects: bool,
    /// A fixed colour (registry objects); `None` draws one from the palette.
    pub color: Option<(&'static str, [u8; 3])>,
    make: Make,
}

/// How an asset's shape is made.
#[derive(Debug, Clone, Copy)]
enum Make {
    /// A procedural shape sized at random within a real-world range.
    Random(fn(&mut dyn rand::RngCore) -> Shape),
    /// A registry mesh, referenced by asset id.
    Registry,
}

impl AssetSpec {
    /// Extents of a typical instance (the middle of its size range), for listings.
    pub fn nominal_size_m(&self) -> [f32; 3] {
        // A fixed seed gives a representative, reproducible sample.
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        self.sample_shape(&mut rng)
            .to_mesh()
            .map(|m| m.aabb().size().to_array())
            .unwrap_or([0.0; 3])
    }

    /// A shape of this kind, sized at random within its real-world range.
    pub fn sample_shape(&self, rng: &mut dyn rand::RngCore) -> Shape {
        match self.make {
            Make::Random(f) => f(rng),
            Make::Registry => Shape::Asset {
                asset_id: self.asset_id.to_string(),
            },
        }
    }
}

fn uniform(rng: &mut dyn rand::RngCore, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.random::<f32>()
}

/// The procedural library, in a fixed order (scene generation indexes into it by seed).
pub const PROCEDURAL: &[AssetSpec] = &[
    AssetSpec {
        asset_id: "proc/box",
        label: "box",
        category: "box",
        synonyms: &["carton", "package"],
        supports_objects: true,
        color: None,
        make: Make::Random(|rng| Shape::Box {
            size_m: [
                uniform(rng, 0.09, 0.14),
                uniform(rng, 0.07, 0.10),
                uniform(rng, 0.04, 0.07),
            ],
        }),
    },
    AssetSpec {
        asset_id: "proc/block",
        label: "block",
        category: "block",
        synonyms: &["cube", "toy block"],
        supports_objects: true,
        color: None,
        make: Make::Random(|rng| {
            let s = uniform(rng, 0.04, 0.06);
            Shape::Box { size_m: [s, s, s] }
        }),
    },
    AssetSpec {
        asset_id: "proc/can",
        label: "can",
        category: "can",
        synonyms: &["tin", "soda can"],
        supports_objects: false,
        color: None,
        make: Make::Random(|rng| Shape::Cylinder {
            radius_m: uniform(rng, 0.032, 0.038),
            height_m: uniform(rng, 0.10, 0.13),
        }),
    },
    AssetSpec {
        asset_id: "proc/mug",
        label: "mug",
        category: "mug",
        synonyms: &["cup", "coffee mug"],
        supports_objects: false,
        color: None,
        make: Make::Random(|rng| Shape::Cup {
            radius_m: uniform(rng, 0.036, 0.045),
            height_m: uniform(rng, 0.08, 0.10),
        }),
    },
    AssetSpec {
        asset_id: "proc/bowl",
        label: "bowl",
        category: "bowl",
        synonyms: &["basin"],
        supports_objects: true,
        color: None,
        make: Make::Random(|rng| Shape::Bowl {
            radius_m: uniform(rng, 0.065, 0.085),
            height_m: uniform(rng, 0.045, 0.06),
        }),
    },
    AssetSpec {
        asset_id: "proc/plate",
        label: "plate",
        category: "plate",
        synonyms: &["dish", "saucer"],
        supports_objects: true,
        color: None,
        make: Make::Random(|rng| Shape::Plate {
            radius_m: uniform(rng, 0.09, 0.12),
            height_m: uniform(rng, 0.015, 0.022),
        }),
    },
    AssetSpec {
        asset_id: "proc/bottle",
        label: "bottle",
        category: "bottle",
        synonyms: &["flask"],
        supports_objects: false,
        color: None,
        make: Make::Random(|rng| Shape::Bottle {
            radius_m: uniform(rng, 0.03, 0.038),
            height_m: uniform(rng, 0.17, 0.22),
        }),
    },
];

/// The disjoint object splits, by source as in the paper: artist models for training, real
/// scans for testing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Test,
}

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }
}

/// The objects of a split, disjoint by source as in the paper: **train** = the procedural
/// objects and the TurboSquid artist models; **test** = the Google Scanned Objects and HOPE
/// real scans. Both need the registry packages (a clear error says how to install them), so a
/// split has the same objects on every machine.
pub fn library(split: Split) -> Result<&'static [AssetSpec], registry::RegistryError> {
    static TRAIN: OnceLock<Result<Vec<AssetSpec>, registry::RegistryError>> = OnceLock::new();
    static TEST: OnceLock<Result<Vec<AssetSpec>, registry::RegistryError>> = OnceLock::new();
    let cell = if split == Split::Train { &TRAIN } else { &TEST };
    cell.get_or_init(|| {
        let reg = registry::registry().map_err(|e| e.clone())?;
        let mut specs: Vec<AssetSpec> = if split == Split::Train {
            PROCEDURAL.to_vec()
        } else {
            Vec::new()
        };
        specs.extend(
            reg.iter()
                .filter(|a| a.source.split() == split)
                .map(spec_of),
        );
        Ok(specs)
    })
    .as_ref()
    .map(|v| v.as_slice())
    .map_err(Clone::clone)
}

/// The categories of the training split's objects: what "novel category" is measured against
/// (the novel-category evaluation and its generator).
pub fn training_categories(
) -> Result<&'static std::collections::BTreeSet<String>, registry::RegistryError> {
    static CATEGORIES: OnceLock<
        Result<std::collections::BTreeSet<String>, registry::RegistryError>,
    > = OnceLock::new();
    CATEGORIES
        .get_or_init(|| {
            Ok(library(Split::Train)?
                .iter()
                .map(|a| a.category.to_string())
                .collect())
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// Leaks a string for the process lifetime: registry specs live as long as the registry.
fn leak(s: &str) -> &'static str {
    Box::leak(s.to_string().into_boxed_str())
}

fn spec_of(a: &registry::MeshAsset) -> AssetSpec {
    let synonyms: Vec<&'static str> = a.synonyms.iter().map(|s| leak(s)).collect();
    AssetSpec {
        asset_id: leak(&a.asset_id),
        label: leak(&a.label),
        category: leak(&a.category),
        synonyms: Box::leak(synonyms.into_boxed_slice()),
        supports_objects: a.supports_objects,
        color: Some((leak(&a.color_name), a.color_rgb)),
        make: Make::Registry,
    }
}

/// Colour names with the sRGB value a renderer uses for them.
pub const PALETTE: &[(&str, [u8; 3])] = &[
    ("red", [200, 40, 40]),
    ("green", [50, 160, 70]),
    ("blue", [45, 85, 200]),
    ("yellow", [230, 200, 40]),
    ("orange", [235, 130, 30]),
    ("purple", [130, 60, 170]),
    ("white", [235, 235, 235]),
    ("black", [35, 35, 35]),
    ("pink", [235, 130, 170]),
    ("brown", [130, 85, 45]),
];

/// Looks a colour name up in the palette.
pub fn color_rgb(name: &str) -> Option<[u8; 3]> {
    PALETTE.iter().find(|(n, _)| *n == name).map(|(_, c)| *c)
}

/// The spec with this asset id (procedural, or registry once loaded).
pub fn find(asset_id: &str) -> Option<&'static AssetSpec> {
    PROCEDURAL
        .iter()
        .find(|a| a.asset_id == asset_id)
        .or_else(|| {
            [Split::Train, Split::Test]
                .into_iter()
                .filter_map(|s| library(s).ok())
                .flatten()
                .find(|a| a.asset_id == asset_id)
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn every_asset_samples_a_valid_real_sized_shape() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for spec in PROCEDURAL {
            let mesh = spec.sample_shape(&mut rng).to_mesh().unwrap();
            let size = mesh.aabb().size();
            // Tabletop objects: between 1 cm and 30 cm on every side.
            assert!(
                size.min_element() > 0.01 && size.max_element() < 0.3,
                "{}",
                spec.label
            );
        }
    }

    #[test]
    fn ids_are_unique_and_findable() {
        for spec in PROCEDURAL {
            assert_eq!(find(spec.asset_id).unwrap().label, spec.label);
        }
        assert!(find("nope").is_none());
    }
}
