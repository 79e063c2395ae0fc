//! Fuzz target: `sport_viz::fuzzing::model_metadata` (see that module; run `cargo +nightly fuzz run model_metadata`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| sport_viz::fuzzing::model_metadata(data));
