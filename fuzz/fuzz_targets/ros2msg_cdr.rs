#![no_main]
//! Fuzz target: `adp::fuzzing::ros2msg_cdr`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| adp::fuzzing::ros2msg_cdr(data));
