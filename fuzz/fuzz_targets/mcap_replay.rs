#![no_main]
//! Fuzz target: `adp::fuzzing::mcap_replay`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| adp::fuzzing::mcap_replay(data));
