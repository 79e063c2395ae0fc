//! # sport-viz
//!
//! SPORT ("place something relative to something", see the paper in `shared/paper`) in Rust, and
//! the visual debugger researchers use to find out why a placement went wrong.
//!
//! A run ([`pipeline::run_with`]) takes a scene ([`scene`]) and an English command; it parses and
//! grounds the command ([`language`]), segments the objects into partial clouds ([`cloud`]),
//! builds the scene a robot would see from them ([`cloud::observed`]), samples a goal pose for
//! the movable object on it ([`sampler`]), then judges on the true scene: the spatial relation
//! ([`relation`]) and the physical realism of the placement in rapier ([`physics`]). Every stage
//! reports to an observer; [`viz`] is the one observer that writes a Rerun recording, and the
//! only module that knows about Rerun.
//!
//! Scenes come in two ways: [`capture`] turns captured RGB-D frames and ROS 2 bags into scenes
//! (table plane, clusters, their colour, size and shape), and [`sim`] makes simulated tabletops
//! (objects from [`assets`], settled in rapier, rendered).
//!
//! The default sampler is the learned SPORT model ([`sampler::diffusion`] over [`model`]: DDPM,
//! ONNX Runtime, the frozen text encoder); [`datagen`] makes its training data with the same
//! pipeline, and [`eval`] measures the paper's Table 1 with it and no observer.
//!
//! The binary (`src/main.rs`, `src/cli/`) is the only part that uses clap and indicatif: library
//! code reports progress through callbacks.

// The parts in data-flow order, ground floor first: a module uses only those above it in this
// list (tests may use any; `tests/layout.rs` checks it). One blank line between them keeps
// rustfmt from sorting them alphabetically.

/// Small shared helpers: atomic writes, folder locks, Ctrl-C, seeded normal draws, progress.
pub mod util;

/// Frames, poses, units and triangle meshes.
pub mod geometry;

/// The object library: procedural and registry meshes, shapes, categories, splits.
pub mod assets;

/// The spatial relations: regions and predicates on geometry alone.
pub mod relation;

/// Scenes, cameras, their files (MCAP + ROS 2 + JSON).
pub mod scene;

/// Parsing and grounding instructions; an object's role in a grounded command.
pub mod language;

/// Rapier worlds: settling a placement and judging its realism.
pub mod physics;

/// Partial point clouds of the objects, the shapes fitted to them, the observed scene.
pub mod cloud;

/// Captured RGB-D frames and ROS 2 bags to scenes: readers, table plane, clusters.
pub mod capture;

/// Simulated scenes: procedural tabletops, settled and rendered.
pub mod sim;

/// The learned model: DDPM, ONNX Runtime, the text encoder, the graphs, served models.
pub mod model;

/// Goal-pose samplers: the diffusion model, region and random baselines.
pub mod sampler;

/// One placement end to end, reporting every stage to an observer; the one sampler factory.
pub mod pipeline;

/// Training data: physically valid placements with instructions, as shards.
pub mod datagen;

/// The Rerun recording (the one observer that knows Rerun), triage pages, the stepper.
pub mod viz;

/// The paper's Table 1 measured with the same pipeline, and its committed reports.
pub mod eval;

/// The benchmarks behind the figures of docs/benchmarks.md.
pub mod bench;

/// The fuzz targets' entry points (replayed by the unit tests).
pub mod fuzzing;
