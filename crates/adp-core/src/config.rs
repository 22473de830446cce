//! Gate configuration: presets, TOML/JSON files, and the reference implementation's JSON
//! config read verbatim (SPEC §4).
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

use std::fmt;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use strum::{Display, EnumString, IntoStaticStr, VariantArray};

use crate::decision::State;
use crate::error::brief;
use crate::kinematics::{Frame, Kinematics, RotationParam};
use crate::motion::{Accumulation, Distance, Motion};
pub use crate::rule::RuleKind;
use crate::rule::{History, Middle, Rule, Ties};
use crate::{Error, Result};

/// Where the gate's motion comes from by default (a caller may feed either).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    Serialize,
    Deserialize,
    Display,
    EnumString,
    IntoStaticStr,
    VariantArray,
)]
#[serde(rename_all = "lowercase")]
#[strum(serialize_all = "lowercase")]
pub enum Source {
    /// Measured end-effector poses (the reference code).
    #[default]
    Observed,
    /// Commanded action chunks through forward kinematics (the paper).
    Commanded,
}

/// Every knob of the gate (SPEC §2–4), flat. Defaults are the `official` preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateConfig {
    /// Default source of motion: `observed` or `commanded`.
    pub source: Source,
    /// Commanded mode: frame `body`, `world` or `decoupled`.
    pub frame: Frame,
    /// Commanded mode: `xyz` … `zyx` (Euler order) or `axis-angle`.
    pub rotation: RotationParam,
    /// Commanded mode: metres per unit of `(Δx, Δy, Δz)`.
    pub translation_scale: f64,
    /// Commanded mode: radians per unit of `(Δφ, Δθ, Δψ)`.
    pub rotation_scale: f64,
    /// `arc`, `net` or `hypot`.
    pub distance: Distance,
    /// `arc`: steps shorter than this (metres) count as 0.
    pub min_step: f64,
    /// `hypot`: lever arm `L` in metres.
    pub lever_arm: f64,
    /// `hypot`: translation from `net` or `sum` (arc).
    pub hypot_position: Accumulation,
    /// `hypot`: angle from `net` (first to last) or `sum` (per step).
    pub hypot_angle: Accumulation,
    /// `mean`, `ema`, `extrema`, `always`, `never`, `periodic`, `random`.
    pub rule: RuleKind,
    /// `ema`: weight of the newest delta.
    pub alpha: f64,
    /// `extrema`: window τ.
    pub tau: u32,
    /// `extrema`: `reference` (full iff δ < min) or `paper` (δ ≤ min).
    pub ties: Ties,
    /// `extrema`: `reference` (needs max(3, τ) deltas) or `paper` (two).
    pub history: History,
    /// `extrema`: middle case `hold` or `prune`.
    pub middle: Middle,
    /// `periodic`: pruned decisions per period.
    pub periodic_on: u32,
    /// `periodic`: full decisions per period.
    pub periodic_off: u32,
    /// `random`: probability of pruning.
    pub p: f64,
    /// `random`: generator seed.
    pub seed: u64,
    /// Number of leading windows forced full.
    pub cold_start: u32,
    /// Whether the consecutive-prune reset is on.
    pub reset: bool,
    /// The reset's limit `m` of consecutive pruned windows.
    pub reset_limit: u32,
    /// State of window 1 (and the answer while history is insufficient).
    pub initial_state: State,
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig {
            source: Source::Observed,
            frame: Frame::Body,
            rotation: RotationParam::default(),
            translation_scale: 1.0,
            rotation_scale: 1.0,
            distance: Distance::Net,
            min_step: 0.0,
            lever_arm: 0.15,
            hypot_position: Accumulation::Net,
            hypot_angle: Accumulation::Net,
            rule: RuleKind::Extrema,
            alpha: 0.5,
            tau: 3,
            ties: Ties::Reference,
            history: History::Reference,
            middle: Middle::Prune,
            periodic_on: 1,
            periodic_off: 1,
            p: 0.5,
            seed: 0,
            cold_start: 0,
            reset: true,
            reset_limit: 3,
            initial_state: State::Full,
        }
    }
}

/// The named presets.
pub const PRESETS: [&str; 3] = ["official", "official-avg", "paper"];

impl GateConfig {
    /// A named preset (SPEC §4):
    /// - `official`: observed, `net`, `extrema(τ = 3)` with reference ties and `max(3, τ)`
    ///   history, middle `prune`, cold start 0, reset limit 3, initial state full;
    /// - `official-avg`: the same with `ema(α = 0.5)`;
    /// - `paper`: commanded, `body` frame, Euler `xyz`, `arc`, `extrema(τ = 3)` with paper
    ///   ties and history, middle `prune`, cold start 2, reset limit 3.
    pub fn preset(name: &str) -> Result<Self> {
        let official = GateConfig::default();
        match name {
            "official" => Ok(official),
            "official-avg" => Ok(GateConfig {
                rule: RuleKind::Ema,
                ..official
            }),
            "paper" => Ok(GateConfig {
                source: Source::Commanded,
                distance: Distance::Arc,
                ties: Ties::Paper,
                history: History::Paper,
                cold_start: 2,
                ..official
            }),
            other => Err(Error::Config(format!(
                "unknown preset {}; presets are {}",
                brief(&format!("{other:?}")),
                PRESETS.join(", ")
            ))),
        }
    }

    /// The names of all keys.
    pub fn keys() -> Vec<String> {
        match serde_json::to_value(GateConfig::default()) {
            Ok(Value::Object(map)) => map.keys().cloned().collect(),
            _ => Vec::new(),
        }
    }

    /// Sets `key` to `value`, checking both. Used for file overrides and for keyword
    /// overrides from Python (`adp.Gate(preset, **overrides)`).
    pub fn set(&mut self, key: &str, value: Value) -> Result<()> {
        let mut map = match serde_json::to_value(&*self) {
            Ok(Value::Object(map)) => map,
            _ => return Err(Error::Config("gate config does not serialise".into())),
        };
        if !map.contains_key(key) {
            return Err(Error::Config(format!(
                "unknown key {}; known keys: {}",
                brief(&format!("{key:?}")),
                GateConfig::keys().join(", ")
            )));
        }
        let shown = brief(&value.to_string());
        map.insert(key.to_string(), value);
        let updated: GateConfig = serde_json::from_value(Value::Object(map))
            .map_err(|e| Error::Config(format!("{key} = {shown}: {}", brief(&e.to_string()))))?;
        updated.validate()?;
        *self = updated;
        Ok(())
    }

    /// Applies every key of `map` with [`GateConfig::set`].
    pub fn apply(&mut self, map: &Map<String, Value>) -> Result<()> {
        for (key, value) in map {
            self.set(key, value.clone())?;
        }
        Ok(())
    }

    /// Checks the values that types do not: finite, non-negative scales and distances,
    /// valid parameters of every rule (`alpha`, `tau`, `p`, `periodic_on + periodic_off`
    /// are checked whichever rule is chosen, through [`GateConfig::rule_of`]).
    pub fn validate(&self) -> Result<()> {
        let nonneg = [
            ("translation_scale", self.translation_scale),
            ("rotation_scale", self.rotation_scale),
            ("min_step", self.min_step),
            ("lever_arm", self.lever_arm),
        ];
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!(
                    "{name} must be finite and ≥ 0, got {v}"
                )));
            }
        }
        // Every rule's parameters, whichever is chosen: a config that names them means them.
        RuleKind::ALL
            .iter()
            .try_for_each(|&kind| self.rule_of(kind).validate())
            .map_err(|e| Error::Config(e.to_string()))
    }

    /// The typed rule.
    pub fn rule(&self) -> Rule {
        self.rule_of(self.rule)
    }

    /// Rule `kind` with this config's parameters for it: the one place a rule's knobs
    /// become its parameters.
    pub fn rule_of(&self, kind: RuleKind) -> Rule {
        match kind {
            RuleKind::Mean => Rule::Mean,
            RuleKind::Ema => Rule::Ema { alpha: self.alpha },
            RuleKind::Extrema => Rule::Extrema {
                tau: self.tau,
                ties: self.ties,
                history: self.history,
                middle: self.middle,
            },
            RuleKind::Always => Rule::Always,
            RuleKind::Never => Rule::Never,
            RuleKind::Periodic => Rule::Periodic {
                on: self.periodic_on,
                off: self.periodic_off,
            },
            RuleKind::Random => Rule::Random {
                p: self.p,
                seed: self.seed,
            },
            #[cfg(feature = "probe-rule")]
            RuleKind::Probe => Rule::Probe,
        }
    }

    /// The motion measure.
    pub fn motion(&self) -> Motion {
        Motion {
            distance: self.distance,
            min_step: self.min_step,
            lever_arm: self.lever_arm,
            hypot_position: self.hypot_position,
            hypot_angle: self.hypot_angle,
        }
    }

    /// The forward kinematics of commanded chunks.
    pub fn kinematics(&self) -> Kinematics {
        Kinematics {
            frame: self.frame,
            rotation: self.rotation,
            translation_scale: self.translation_scale,
            rotation_scale: self.rotation_scale,
        }
    }
}

/// The gate in one line: the rule and its knobs, the distance, cold start, reset and the
/// state of window 1, e.g. `extrema rule (τ = 3, reference ties, reference history, middle
/// prune), net distance, cold start 0, reset after 3 pruned, window 1 full`.
impl fmt::Display for GateConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}, {} distance, ", self.rule(), self.distance)?;
        write!(f, "cold start {}, ", self.cold_start)?;
        if self.reset {
            write!(f, "reset after {} pruned", self.reset_limit)?;
        } else {
            f.write_str("no reset")?;
        }
        write!(f, ", window 1 {}", self.initial_state)
    }
}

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

/// The reference implementation's config keys that the gate and selector read.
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

/// The largest config file read (bytes): a config is a few hundred bytes; anything much
/// larger (`/dev/zero`, a log given by mistake) is refused before it fills memory.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Reads a config file of at most [`MAX_CONFIG_BYTES`] as UTF-8 text.
fn read_capped(path: &std::path::Path) -> Result<String> {
    use std::io::Read;
    let shown = brief(&path.display().to_string());
    let fail = |e: &dyn std::fmt::Display| Error::Config(format!("{shown}: {e}"));
    let file = std::fs::File::open(path).map_err(|e| fail(&e))?;
    let mut bytes = Vec::new();
    file.take(MAX_CONFIG_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| fail(&e))?;
    if bytes.len() as u64 > MAX_CONFIG_BYTES {
        return Err(fail(&format!(
            "larger than {} KiB: not a config file",
            MAX_CONFIG_BYTES >> 10
        )));
    }
    String::from_utf8(bytes).map_err(|_| fail(&"not UTF-8 text"))
}

/// Parses JSON, refusing an object that repeats a key (serde_json keeps the last one
/// silently; TOML refuses, and so does this). Nesting is bounded by serde_json's
/// recursion limit (128).
fn parse_json(text: &str) -> Result<Value> {
    use serde::Deserialize;
    let mut de = serde_json::Deserializer::from_str(text);
    let Unique(value) = Unique::deserialize(&mut de)
        .and_then(|v| de.end().map(|()| v))
        .map_err(|e| Error::Config(format!("invalid JSON: {}", brief(&e.to_string()))))?;
    Ok(value)
}

/// A JSON value whose objects hold each key once.
struct Unique(Value);

impl<'de> Deserialize<'de> for Unique {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_any(UniqueVisitor).map(Unique)
    }
}

struct UniqueVisitor;

impl<'de> serde::de::Visitor<'de> for UniqueVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> std::result::Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> std::result::Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_u64<E>(self, v: u64) -> std::result::Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_f64<E: serde::de::Error>(self, v: f64) -> std::result::Result<Value, E> {
        serde_json::Number::from_f64(v)
            .map(Value::Number)
            .ok_or_else(|| E::custom(format!("{v} is not a finite number")))
    }
    fn visit_str<E>(self, v: &str) -> std::result::Result<Value, E> {
        Ok(Value::String(v.to_string()))
    }
    fn visit_string<E>(self, v: String) -> std::result::Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> std::result::Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E>(self) -> std::result::Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(
        self,
        mut seq: A,
    ) -> std::result::Result<Value, A::Error> {
        let mut items = Vec::new();
        while let Some(Unique(v)) = seq.next_element()? {
            items.push(v);
        }
        Ok(Value::Array(items))
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(
        self,
        mut access: A,
    ) -> std::result::Result<Value, A::Error> {
        let mut map = Map::new();
        while let Some(key) = access.next_key::<String>()? {
            let Unique(value) = access.next_value()?;
            if map.contains_key(&key) {
                return Err(serde::de::Error::custom(format!(
                    "duplicate key {}",
                    brief(&format!("{key:?}"))
                )));
            }
            map.insert(key, value);
        }
        Ok(Value::Object(map))
    }
}

/// A TOML table as JSON, saying which key holds a value JSON cannot (a NaN or infinite
/// float: `min_step = nan` is "min_step: expected a finite number, got nan", not `null`).
fn toml_to_json(value: toml::Value, path: &str) -> Result<Value> {
    Ok(match value {
        toml::Value::String(s) => Value::String(s),
        toml::Value::Integer(i) => Value::from(i),
        toml::Value::Float(f) => match serde_json::Number::from_f64(f) {
            Some(n) => Value::Number(n),
            None => {
                return Err(Error::Config(format!(
                    "{path}: expected a finite number, got {f}"
                )));
            }
        },
        toml::Value::Boolean(b) => Value::Bool(b),
        toml::Value::Datetime(d) => Value::String(d.to_string()),
        toml::Value::Array(items) => Value::Array(
            items
                .into_iter()
                .enumerate()
                .map(|(i, v)| toml_to_json(v, &format!("{path}[{i}]")))
                .collect::<Result<_>>()?,
        ),
        toml::Value::Table(table) => Value::Object(toml_table(table, Some(path))?),
    })
}

fn toml_table(table: toml::Table, parent: Option<&str>) -> Result<Map<String, Value>> {
    let mut map = Map::new();
    for (key, value) in table {
        let path = match parent {
            Some(p) => format!("{p}.{key}"),
            None => key.clone(),
        };
        let value = toml_to_json(value, &path)?;
        map.insert(key, value);
    }
    Ok(map)
}

impl Config {
    /// Reads a `.toml` or `.json` file (by extension; other extensions are tried as JSON,
    /// then TOML) of at most [`MAX_CONFIG_BYTES`]. JSON holding the reference
    /// implementation's keys is read as such.
    pub fn from_path(path: impl AsRef<std::path::Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = read_capped(path)?;
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        let parsed = match ext {
            "toml" => Config::from_toml_str(&text),
            "json" => Config::from_json_str(&text),
            _ => Config::from_json_str(&text).or_else(|_| Config::from_toml_str(&text)),
        };
        parsed.map_err(|e| {
            Error::Config(format!(
                "{}: {}",
                brief(&path.display().to_string()),
                strip_prefix(&e)
            ))
        })
    }

    /// Reads the project's TOML format.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let table: toml::Table = toml::from_str(text)
            .map_err(|e| Error::Config(format!("invalid TOML: {}", brief(&e.to_string()))))?;
        Config::from_map(toml_table(table, None)?)
    }

    /// Reads JSON: the project's format (same keys as the TOML), or the reference
    /// implementation's `prune_v2_config.json` verbatim. A repeated key is an error.
    pub fn from_json_str(text: &str) -> Result<Self> {
        match parse_json(text)? {
            Value::Object(map) => Config::from_json_map(map),
            _ => Err(Error::Config("expected a JSON object".into())),
        }
    }

    /// A parsed JSON object: the reference's format when [`is_reference`] says so, else
    /// the project's.
    pub fn from_json_map(map: Map<String, Value>) -> Result<Self> {
        if is_reference(&map) {
            Config::from_reference(&map)
        } else {
            Config::from_map(map)
        }
    }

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
const REFERENCE_GATE_KEYS: [&str; 8] = [
    "decision_method",
    "adjacent_extrema_window",
    "adjacent_last_state",
    "initial_state",
    "delta_method",
    "min_delta_pos",
    "limit_consecutive_pruned_enabled",
    "limit_max_consecutive_pruned",
];

/// The reference's selector keys: what turning pruning off leaves without effect.
const REFERENCE_SELECTOR_KEYS: [&str; 3] = ["qk_keep_ratio", "qk_keep_split", "qk_layer"];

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
    for key in REFERENCE_GATE_KEYS {
        if map.contains_key(key) {
            note(key, message);
        }
    }
    if !enabled {
        for key in REFERENCE_SELECTOR_KEYS {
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

fn validate_selector(s: &SelectorSettings) -> Result<()> {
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

impl SelectorSettings {
    /// Checks the settings: a ratio in (0, 1], positive finite view weights.
    ///
    /// # Errors
    /// [`Error::Config`] saying which setting is wrong.
    pub fn validate(&self) -> Result<()> {
        validate_selector(self)
    }
}

fn strip_prefix(e: &Error) -> String {
    match e {
        Error::Config(m) => m.clone(),
        other => other.to_string(),
    }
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
