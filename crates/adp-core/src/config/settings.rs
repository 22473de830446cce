//! A whole config (the gate, the selector's settings, the notes of its reading) and the
//! project's format of it: a `preset`, gate keys that override it, a `[selector]` table.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::gate::GateConfig;
use crate::error::brief;
use crate::{Error, Result};

/// The selector's settings carried by a config file (SPEC §5–6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SelectorSettings {
    /// Keep ratio ρ in (0, 1] (reference `qk_keep_ratio`).
    pub ratio: f64,
    /// View weights α (reference `qk_keep_split`), `None` for one view.
    pub split: Option<Vec<f64>>,
    /// The language-model layer whose attention scores tokens (reference `qk_layer`).
    pub layer: u32,
}

impl Default for SelectorSettings {
    fn default() -> Self {
        SelectorSettings {
            ratio: 0.75,
            split: None,
            layer: 0,
        }
    }
}

/// Something said about a config key: accepted but without effect, or read in a way the
/// user may not expect.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Note {
    /// The key.
    pub key: String,
    /// What was done with it.
    pub message: String,
}

impl std::fmt::Display for Note {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.key, self.message)
    }
}

/// A whole config: the gate, the selector, and notes about keys read.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Config {
    /// The gate's configuration.
    pub gate: GateConfig,
    /// The selector's settings.
    pub selector: SelectorSettings,
    /// Notes on keys accepted without effect or read specially.
    pub notes: Vec<Note>,
}

impl SelectorSettings {
    /// Checks the settings: a ratio in (0, 1], positive finite view weights.
    ///
    /// # Errors
    /// [`Error::Config`] saying which setting is wrong.
    pub fn validate(&self) -> Result<()> {
        validate_selector(self)
    }
}

/// Checks the selector's settings (see [`SelectorSettings::validate`]).
pub(super) fn validate_selector(s: &SelectorSettings) -> Result<()> {
    if !(s.ratio > 0.0 && s.ratio <= 1.0) {
        return Err(Error::Config(format!(
            "selector ratio must be in (0, 1], got {}",
            s.ratio
        )));
    }
    if let Some(split) = &s.split {
        if split.is_empty() || split.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(Error::Config(format!(
                "selector split must be positive finite weights, got {}",
                brief(&format!("{split:?}"))
            )));
        }
    }
    Ok(())
}

impl Config {
    /// The project's format: `preset` (default `official`), gate keys, `[selector]`.
    pub fn from_map(mut map: Map<String, Value>) -> Result<Self> {
        let preset = match map.remove("preset") {
            None => "official".to_string(),
            Some(Value::String(s)) => s,
            Some(other) => {
                return Err(Error::Config(format!(
                    "preset must be a string, got {}",
                    brief(&other.to_string())
                )));
            }
        };
        let selector = match map.remove("selector") {
            None => SelectorSettings::default(),
            Some(v) => serde_json::from_value(v)
                .map_err(|e| Error::Config(format!("[selector]: {}", brief(&e.to_string()))))?,
        };
        validate_selector(&selector)?;
        let mut gate = GateConfig::preset(&preset)?;
        gate.apply(&map)?;
        Ok(Config {
            gate,
            selector,
            notes: Vec::new(),
        })
    }
}
