#![no_main]
//! Fuzz target: `adp_fuzzing::config`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| adp_fuzzing::config(data));
