#![no_main]
//! Fuzz target: `adp::fuzzing::gate`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| adp::fuzzing::gate(data));
