#![no_main]
//! Fuzz target: `adp_fuzzing::gate`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| adp_fuzzing::gate(data));
