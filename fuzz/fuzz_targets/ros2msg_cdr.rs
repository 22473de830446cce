#![no_main]
//! Fuzz target: `adp_fuzzing::ros2msg_cdr`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| adp_fuzzing::ros2msg_cdr(data));
