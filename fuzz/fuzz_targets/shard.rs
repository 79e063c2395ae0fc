//! Fuzz target: `sport_viz::fuzzing::shard` (see that module; run `cargo +nightly fuzz run shard`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| sport_viz::fuzzing::shard(data));
