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

pub mod assets;
pub mod bag;
pub mod bench;
pub mod capture;
pub mod cloud;
pub mod datagen;
pub mod eval;
pub mod fuzzing;
pub mod geometry;
pub mod interactive;
pub mod language;
pub mod model;
pub mod physics;
pub mod pipeline;
pub mod relation;
pub mod render;
pub mod sampler;
pub mod scene;
pub mod segmentation;
pub mod sim;
pub mod table1;
pub mod triage;
pub mod util;
pub mod viz;
