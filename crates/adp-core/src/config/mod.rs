//! Gate configuration: presets, TOML/JSON files, and the reference implementation's JSON
//! config read verbatim (SPEC §4), one idea a module:
//!
//! - `gate`: the gate's schema ([`GateConfig`], every knob of SPEC §2–4 one key, the
//!   default [`Source`] of motion) and its [`PRESETS`];
//! - `settings`: a whole [`Config`] (the gate, the [`SelectorSettings`], the [`Note`]s of
//!   its reading) and the project's format of it;
//! - `file`: reading a config file at most [`MAX_CONFIG_BYTES`] long, JSON that repeats
//!   no key, TOML as JSON;
//! - `reference`: the reference implementation's JSON, read as it is
//!   ([`REFERENCE_KEYS`], [`is_reference`]).
//!
//! A [`GateConfig`] is flat: every knob of SPEC §2–4 is one key. A config file names a
//! `preset` (default `official`) and overrides keys of it; a `[selector]` table holds the
//! selector's settings. Unknown keys are errors that list the known ones.
//!
//! ```
//! use adp_core::config::{Config, GateConfig};
//!
//! let config = Config::from_toml_str(r#"
//!     preset = "paper"
//!     cold_start = 1
//!     [selector]
//!     ratio = 0.5
//! "#)?;
//! assert_eq!(config.gate.cold_start, 1);
//! assert_eq!(config.gate.rule, GateConfig::preset("paper")?.rule);
//!
//! // The reference implementation's JSON, as it is:
//! let reference = Config::from_json_str(r#"{"decision_method": "adjacent", "L_eff": 0.15}"#)?;
//! assert_eq!(reference.gate, GateConfig::preset("official")?);
//! assert_eq!(reference.notes[0].key, "L_eff"); // accepted, reported as having no effect
//! # Ok::<(), adp_core::Error>(())
//! ```

mod file;
mod gate;
mod reference;
mod settings;

pub use crate::rule::RuleKind;
pub use file::MAX_CONFIG_BYTES;
pub use gate::{GateConfig, PRESETS, Source};
pub use reference::{REFERENCE_KEYS, is_reference};
pub use settings::{Config, Note, SelectorSettings};
