//! The integration tests, as one test binary (as ripgrep's `tests/tests.rs` does): the crate and
//! its heavy dependencies (the Rerun SDK, rapier, ONNX Runtime) link once, not once per file.
//! One module per area; `cargo test --release --test integration model::` runs one area.

mod common;

mod assets;
mod capture;
mod cli;
mod datagen;
mod eval;
mod hostile;
mod language;
mod layout;
mod model;
mod parse_set;
mod pipeline;
mod scene_file;
mod table1;
mod training_py;
