#![no_main]
//! Fuzz target: `adp_fuzzing::mcap_replay`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| adp_fuzzing::mcap_replay(data));
