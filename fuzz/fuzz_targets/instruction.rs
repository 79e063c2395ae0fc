//! Fuzz target: `sport_viz::fuzzing::instruction` (see that module; run `cargo +nightly fuzz run instruction`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| sport_viz::fuzzing::instruction(data));
