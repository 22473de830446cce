//! The reference implementation's JSON config (`prune_v2_config.json`), read as it is:
//! its keys mean what they mean there, keys it lacks take its defaults, and keys its code
//! ignores are accepted and noted.

use serde_json::{Map, Value};

use super::gate::GateConfig;
use super::settings::{Config, Note, SelectorSettings, validate_selector};
use crate::decision::State;
use crate::error::brief;
use crate::motion::Distance;
use crate::rule::{Middle, RuleKind};
use crate::{Error, Result};

/// The reference implementation's config keys that the gate and selector read: its two
/// switches, then the gate's keys, then the selector's (the order the two slices below
/// are cut from).
pub const REFERENCE_KEYS: [&str; 13] = [
    "qk_keep_enabled",
    "use_dynamic_visual_strategy",
    "decision_method",
    "adjacent_extrema_window",
    "adjacent_last_state",
    "initial_state",
    "delta_method",
    "min_delta_pos",
    "limit_consecutive_pruned_enabled",
    "limit_max_consecutive_pruned",
    "qk_keep_ratio",
    "qk_keep_split",
    "qk_layer",
];

impl Config {
    /// The reference implementation's JSON config: its keys mean what they mean there,
    /// keys it lacks take its own defaults (`decision_method = "avg"`, τ = 3, …), and keys
    /// its code ignores are accepted and reported in [`Config::notes`].
    ///
    /// The two switches of the reference's evaluation loop:
    /// - `use_dynamic_visual_strategy` (default `true`): the gate decides each window;
    ///   the loop then overwrites `qk_keep_enabled` with the gate's state before every
    ///   chunk, so `qk_keep_enabled` has no effect (and is noted);
    /// - `use_dynamic_visual_strategy = false` is static: every forward pruned when
    ///   `qk_keep_enabled` (default `true`), none when not. The gate becomes the
    ///   `always` (initial state pruned, no reset) or the `never` baseline, and the
    ///   motion keys it then ignores are noted.
    ///
    /// `qk_keep_ratio ≥ 1` prunes nothing (the reference's `qk_keep_ratio < 1` guard): it
    /// is read as 1.
    pub fn from_reference(map: &Map<String, Value>) -> Result<Self> {
        let mut gate = GateConfig::preset("official")?;
        gate.rule = RuleKind::Ema; // the reference's default decision_method is "avg"
        let mut selector = SelectorSettings::default();
        let mut notes = Vec::new();
        let (mut enabled, mut dynamic) = (true, true);
        let note = |notes: &mut Vec<Note>, key: &str, message: String| {
            notes.push(Note {
                key: key.to_string(),
                message,
            });
        };
        for (key, value) in map {
            let bad = |expected: &str| {
                Error::Config(format!(
                    "{}: expected {expected}, got {}",
                    brief(key),
                    brief(&value.to_string())
                ))
            };
            match key.as_str() {
                "qk_keep_enabled" => {
                    enabled = as_bool(value).ok_or_else(|| bad("a boolean"))?;
                }
                "use_dynamic_visual_strategy" => {
                    dynamic = as_bool(value).ok_or_else(|| bad("a boolean"))?;
                }
                "decision_method" => {
                    let s = value.as_str().ok_or_else(|| bad("a string"))?;
                    if s == "avg" {
                        gate.rule = RuleKind::Ema;
                    } else {
                        gate.rule = RuleKind::Extrema;
                        if s != "adjacent" {
                            note(
                                &mut notes,
                                key,
                                format!(
                                    "{} is not \"avg\": the reference runs the adjacent-extrema rule",
                                    brief(&format!("{s:?}"))
                                ),
                            );
                        }
                    }
                }
                "adjacent_extrema_window" => {
                    let t = as_u32(value).ok_or_else(|| bad("an integer ≥ 2"))?;
                    gate.tau = t;
                }
                "adjacent_last_state" => {
                    let hold = as_bool(value).ok_or_else(|| bad("a boolean"))?;
                    gate.middle = if hold { Middle::Hold } else { Middle::Prune };
                }
                "initial_state" => {
                    gate.initial_state = match value {
                        Value::String(s) => {
                            s.parse().map_err(|_| bad("0, 1, \"full\" or \"pruned\""))?
                        }
                        _ => match as_bool(value) {
                            Some(true) => State::Pruned,
                            Some(false) => State::Full,
                            None => return Err(bad("0, 1, \"full\" or \"pruned\"")),
                        },
                    };
                }
                "delta_method" => {
                    let s = value.as_str().ok_or_else(|| bad("a string"))?;
                    gate.distance = match s {
                        "sum" | "arc_sum" => Distance::Arc,
                        "hypot" => {
                            note(
                                &mut notes,
                                key,
                                "\"hypot\" is a plain step sum in the reference: read as arc"
                                    .into(),
                            );
                            Distance::Arc
                        }
                        "net" => Distance::Net,
                        other => {
                            note(
                                &mut notes,
                                key,
                                format!(
                                    "{} is not sum/arc_sum/hypot: the reference measures net displacement",
                                    brief(&format!("{other:?}"))
                                ),
                            );
                            Distance::Net
                        }
                    };
                }
                "min_delta_pos" => {
                    gate.min_step = value.as_f64().ok_or_else(|| bad("a number"))?;
                }
                "limit_consecutive_pruned_enabled" => {
                    gate.reset = as_bool(value).ok_or_else(|| bad("a boolean"))?;
                }
                "limit_max_consecutive_pruned" => {
                    gate.reset_limit =
                        as_u32(value).ok_or_else(|| bad("a non-negative integer"))?;
                }
                "qk_keep_ratio" => {
                    let ratio = value.as_f64().ok_or_else(|| bad("a number"))?;
                    // ρ ≥ 1 keeps every token, as the reference's `< 1` guard does.
                    selector.ratio = if ratio >= 1.0 { 1.0 } else { ratio };
                }
                "qk_keep_split" => {
                    selector.split = Some(
                        parse_split(value)
                            .ok_or_else(|| bad("weights such as \"0.4:0.6\" or [0.4, 0.6]"))?,
                    );
                }
                "qk_layer" => {
                    selector.layer = as_u32(value).ok_or_else(|| bad("a non-negative integer"))?;
                }
                "L_eff" => note(
                    &mut notes,
                    key,
                    "accepted; the reference never uses it (no effect)".into(),
                ),
                other if other == "preset" || GateConfig::keys().iter().any(|k| k == other) => {
                    note(
                        &mut notes,
                        key,
                        "a key of the project's format in a reference config: not read (no \
                         effect); use one format per file"
                            .into(),
                    )
                }
                _ => note(
                    &mut notes,
                    key,
                    "accepted; not read by the reference's gate or selector (no effect)".into(),
                ),
            }
        }
        switches(map, enabled, dynamic, &mut gate, &mut notes);
        gate.validate()?;
        validate_selector(&selector)?;
        Ok(Config {
            gate,
            selector,
            notes,
        })
    }
}

/// The reference's gate keys: what static pruning (or no pruning) leaves without effect.
const REFERENCE_GATE_KEYS: &[&str] = REFERENCE_KEYS.split_at(2).1.split_at(8).0;

/// The reference's selector keys: what turning pruning off leaves without effect.
const REFERENCE_SELECTOR_KEYS: &[&str] = REFERENCE_KEYS.split_at(10).1;

/// Applies `qk_keep_enabled` and `use_dynamic_visual_strategy` as the reference's loop
/// does (see [`Config::from_reference`]) and notes the keys they leave without effect.
fn switches(
    map: &Map<String, Value>,
    enabled: bool,
    dynamic: bool,
    gate: &mut GateConfig,
    notes: &mut Vec<Note>,
) {
    let mut note = |key: &str, message: &str| {
        notes.push(Note {
            key: key.to_string(),
            message: message.to_string(),
        });
    };
    if dynamic {
        if map.contains_key("qk_keep_enabled") {
            note(
                "qk_keep_enabled",
                "the reference's loop sets it from the gate's state before every chunk while \
                 use_dynamic_visual_strategy is true (no effect)",
            );
        }
        return;
    }
    let (rule, initial, message) = if enabled {
        (
            RuleKind::Always,
            State::Pruned,
            "use_dynamic_visual_strategy is false: static pruning, every forward pruned \
             (no effect)",
        )
    } else {
        (
            RuleKind::Never,
            State::Full,
            "use_dynamic_visual_strategy and qk_keep_enabled are false: no forward is \
             pruned (no effect)",
        )
    };
    *gate = GateConfig {
        rule,
        initial_state: initial,
        cold_start: 0,
        reset: false,
        ..gate.clone()
    };
    for &key in REFERENCE_GATE_KEYS {
        if map.contains_key(key) {
            note(key, message);
        }
    }
    if !enabled {
        for &key in REFERENCE_SELECTOR_KEYS {
            if map.contains_key(key) {
                note(key, message);
            }
        }
    }
}

/// Whether a JSON object is the reference implementation's config: it holds a key only
/// the reference's format has, or `initial_state` (a key of both formats) as the
/// reference writes it, `0`/`1`/a bool, where the project's format says
/// `"full"`/`"pruned"`.
pub fn is_reference(map: &Map<String, Value>) -> bool {
    map.iter().any(|(k, v)| {
        let reference_only =
            k != "initial_state" && (REFERENCE_KEYS.contains(&k.as_str()) || k == "L_eff");
        reference_only || (k == "initial_state" && !v.is_string())
    })
}

fn as_u32(v: &Value) -> Option<u32> {
    v.as_u64().and_then(|n| u32::try_from(n).ok())
}

fn as_bool(v: &Value) -> Option<bool> {
    match v {
        Value::Bool(b) => Some(*b),
        Value::Number(n) => match n.as_u64() {
            Some(0) => Some(false),
            Some(1) => Some(true),
            _ => None,
        },
        _ => None,
    }
}

fn parse_split(v: &Value) -> Option<Vec<f64>> {
    match v {
        Value::String(s) => s.split(':').map(|w| w.trim().parse().ok()).collect(),
        Value::Array(items) => items.iter().map(Value::as_f64).collect(),
        Value::Number(n) => n.as_f64().map(|w| vec![w, 1.0 - w]),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_groups_are_cut_where_the_switches_and_the_selector_begin() {
        assert_eq!(
            REFERENCE_KEYS[..2],
            ["qk_keep_enabled", "use_dynamic_visual_strategy"]
        );
        assert!(REFERENCE_GATE_KEYS.iter().all(|k| !k.starts_with("qk_")));
        assert_eq!(REFERENCE_GATE_KEYS.len(), 8);
        assert!(REFERENCE_SELECTOR_KEYS.iter().all(|k| k.starts_with("qk_")));
        let whole: Vec<&str> = REFERENCE_KEYS[..2]
            .iter()
            .chain(REFERENCE_GATE_KEYS)
            .chain(REFERENCE_SELECTOR_KEYS)
            .copied()
            .collect();
        assert_eq!(whole, REFERENCE_KEYS);
    }
}
