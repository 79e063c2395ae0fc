//! Fuzz target: `sport_viz::fuzzing::scene_file` (see that module; run `cargo +nightly fuzz run scene_file`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| sport_viz::fuzzing::scene_file(data));
