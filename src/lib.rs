//! adp: Action-aware Dynamic Pruning of visual tokens for Vision-Language-Action policies.
//!
//! This umbrella crate re-exports the workspace's crates so that cross-crate tests and
//! benchmarks have one place to import from:
//! - [`core`] (`adp-core`): kinematics, motion, gate rules, token scoring and selection,
//!   and the FLOPs cost model;
//! - [`log`] (`adp-log`): the project's MCAP log format, its writer and readers.
//!
//! The fuzz harnesses live in `crates/adp-fuzzing` (shared by `fuzz/` and the regression
//! tests), the bundled synthetic episode and the test helpers in `crates/adp-testkit`.

pub use adp_core as core;
pub use adp_log as log;

/// The README's Rust snippets, compiled and run as doctests so the front door cannot rot.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
