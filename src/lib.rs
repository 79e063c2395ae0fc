//! # sport-viz
//!
//! SPORT ("place something relative to something", see the paper in `shared/paper`) in Rust, and
//! the visual debugger researchers use to find out why a placement went wrong.
//!
//! A run ([`pipeline::run_with`]) takes a scene ([`scene`]) and an English command; it parses and
//! grounds the command ([`language`]), segments the objects into partial clouds ([`cloud`]),
//! builds the scene a robot would see from them ([`scene::observed`]), samples a goal pose for
//! the movable object on it ([`sampler`]), then judges on the true scene: the spatial relation
//! ([`relation`]) and the physical realism of the placement in rapier ([`physics`]). Every stage
//! reports to an observer; [`viz`] is the one observer that writes a Rerun recording, and the
//! only module that knows about Rerun.
//!
//! The default sampler is the learned SPORT model ([`sampler::diffusion`] over [`model`]: DDPM,
//! ONNX Runtime, the frozen text encoder); [`eval`] measures the paper's Table 1 with the same
//! pipeline and no observer, and [`table1`] writes its committed reports into the documents; [`interactive`] steps the sampler from a terminal.
//!
//! Captured frames become scenes through [`capture`] (RGB-D files) and [`bag`] (ROS 2 bags),
//! using [`segmentation`] (table plane, clusters, their colour/size/shape).
//! [`datagen`] makes training data with the same pipeline.
//!
//! Simulated scenes come from [`sim`] (procedural objects from [`assets`], settled in rapier,
//! rendered by [`render`]). Frames, units and pose conventions are in [`geometry`].
//! [`fuzzing`] holds the entry points of the fuzz targets of every reader of outside input.

// The parts in data-flow order, ground floor first: a module uses only those above it in this
// list, except these upward ties (to remove; ../shared/notes/layout.md has the plan):
// `geometry::mesh` asks `assets::registry` for asset meshes, `geometry::fit` reads
// `scene::observed::MIN_EXTENT_M`, and `scene::observed` (what a sampler sees) uses `capture`
// and `language`.

/// The object library (procedural and registry meshes, categories, splits).
pub mod assets;
/// ROS 2 bags to scenes.
pub mod bag;
/// The benchmarks behind README's figures.
pub mod bench;
/// Captured RGB-D frames to scenes.
pub mod capture;
/// Partial point clouds of the objects, back-projected from depth.
pub mod cloud;
/// Training data: physically valid placements with instructions, as shards.
pub mod datagen;
/// The paper's Table 1 measured with the same pipeline.
pub mod eval;
/// The fuzz targets' entry points (replayed by the unit tests).
pub mod fuzzing;
/// Frames, poses, meshes and procedural shapes.
pub mod geometry;
/// Stepping the sampler from a terminal.
pub mod interactive;
/// Parsing and grounding instructions; an object's role in a command.
pub mod language;
/// The learned model: DDPM, ONNX Runtime, the text encoder, the graphs, served models.
pub mod model;
/// Rapier worlds: settling a placement and judging its realism.
pub mod physics;
/// One placement end to end, reporting every stage to an observer.
pub mod pipeline;
/// The spatial relations: regions and predicates on geometry alone.
pub mod relation;
/// The RGB-D renderer of simulated scenes.
pub mod render;
/// Goal-pose samplers: the diffusion model, region and random baselines.
pub mod sampler;
/// Scenes, their files (MCAP + ROS 2 + JSON) and what a robot observes of them.
pub mod scene;
/// Table plane, workspace and clusters of a captured frame.
pub mod segmentation;
/// Simulated scenes: procedural tabletops, settled and rendered.
pub mod sim;
/// Table 1 in the documents, from the committed reports.
pub mod table1;
/// Failure triage: cases, thumbnails, the report page.
pub mod triage;
/// Small shared helpers: atomic writes, folder locks, Ctrl-C.
pub mod util;
/// The Rerun recording: the one observer that knows Rerun.
pub mod viz;
