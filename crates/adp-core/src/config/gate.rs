//! The gate's schema: every knob of SPEC §2–4 one key of [`GateConfig`], the default
//! source of motion, the presets, and the one place knobs become a rule
//! ([`GateConfig::rule_of`]).

use std::fmt;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use strum::{Display, EnumString, IntoStaticStr, VariantArray};

use crate::decision::State;
use crate::error::brief;
use crate::kinematics::{Frame, Kinematics, RotationParam};
use crate::motion::{Accumulation, Distance, Motion};
use crate::rule::{History, Middle, Rule, RuleKind, Ties};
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
