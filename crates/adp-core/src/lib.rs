//! # adp-core
//!
//! The math of Action-aware Dynamic Pruning (ADP) for Vision-Language-Action policies:
//! pure Rust, no I/O, no Python.
//!
//! - the **gate** decides, after each action chunk (a *window*), whether the next chunk
//!   runs with pruned or full vision: [`kinematics`] (forward kinematics of a chunk),
//!   [`motion`] (the window's motion δ), [`rule`] (δ history → next state), [`gate`]
//!   (cold start, consecutive-prune reset, fail-safe), [`decision`] (the decision
//!   record), [`threshold`] (the table of thresholds rules compare δ with), [`config`]
//!   (presets and the reference implementation's JSON);
//! - the **selector** scores vision tokens by text-to-vision attention at an early layer
//!   and keeps the top share per camera view: [`score`], [`select`];
//! - [`flops`]: the cost model of a pruned forward pass.
//!
//! The behaviour follows the project's SPEC (sections are cited as "SPEC §n").

pub mod config;
pub mod decision;
pub mod error;
pub mod flops;
pub mod gate;
pub mod kinematics;
pub mod motion;
pub mod rule;
pub mod score;
pub mod select;
mod serde_float;
pub mod threshold;

pub use config::{Config, GateConfig};
pub use decision::{Decision, Reason, State};
pub use error::{Error, Result};
pub use flops::ModelCost;
pub use gate::Gate;
pub use score::{Heads, LayerWeights, Query, RmsNorm};
pub use select::{Plan, SelectConfig};
pub use threshold::{Threshold, Thresholds};
