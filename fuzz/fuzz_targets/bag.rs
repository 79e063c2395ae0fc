//! Fuzz target: `sport_viz::fuzzing::bag` (see that module; run `cargo +nightly fuzz run bag`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| sport_viz::fuzzing::bag(data));
