//! Fuzz target: `sport_viz::fuzzing::rgbd` (see that module; run `cargo +nightly fuzz run rgbd`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| sport_viz::fuzzing::rgbd(data));
