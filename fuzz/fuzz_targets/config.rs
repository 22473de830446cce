#![no_main]
//! Fuzz target: `adp::fuzzing::config`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| adp::fuzzing::config(data));
