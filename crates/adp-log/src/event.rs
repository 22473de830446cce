//! Typed events read from a log, and the decision and metadata records of the format.
//!
//! These are plain structs of this crate: the log layer knows nothing of the gate, and the
//! gate (in `adp-core`) knows nothing of MCAP. Converting between [`LoggedDecision`] and the
//! gate's own decision type is a field-by-field copy (the names are the same).

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::format::FORMAT_VERSION;

/// One action: `[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]` (translation, rotation, gripper; SPEC §1).
pub type Action = [f64; 7];

/// An event of a log, in log-time order (see [`EventReader`](crate::EventReader)).
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// An action chunk: the actions one window executes.
    Chunk(ChunkEvent),
    /// An observed end-effector pose.
    Pose(PoseEvent),
    /// A gate decision made at run time.
    Decision(DecisionEvent),
}

impl Event {
    /// The log time of the message the event came from, in nanoseconds.
    pub fn log_time(&self) -> u64 {
        match self {
            Event::Chunk(c) => c.log_time,
            Event::Pose(p) => p.log_time,
            Event::Decision(d) => d.log_time,
        }
    }
}

/// An action chunk of `ω = actions.len()` actions.
#[derive(Debug, Clone, PartialEq)]
pub struct ChunkEvent {
    /// Log time of the chunk's message, in nanoseconds.
    pub log_time: u64,
    /// The chunk number the log gives (1-based in this project's format), if any.
    pub index: Option<u64>,
    /// The ω actions, in execution order. Non-finite values read as NaN.
    pub actions: Vec<Action>,
}

impl ChunkEvent {
    /// ω, the number of actions.
    pub fn omega(&self) -> usize {
        self.actions.len()
    }
}

/// An observed end-effector pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEvent {
    /// Log time of the pose's message, in nanoseconds.
    pub log_time: u64,
    /// The step counter the log gives (0 at the start of the episode), if any.
    pub step: Option<u64>,
    /// Position `[x, y, z]` in metres.
    pub position: [f64; 3],
    /// Orientation quaternion `[x, y, z, w]`, when the log has one.
    pub orientation: Option<[f64; 4]>,
}

/// Frame and rotation names found in the log's action chunks (the first ones given).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChunkConventions {
    /// How the deltas compose (`body`, `world`, `decoupled`, ...), as logged.
    pub frame: Option<String>,
    /// The rotation parameterisation (`euler_xyz`, `axis_angle`, ...), as logged.
    pub rotation: Option<String>,
}

/// A gate decision found in the log.
#[derive(Debug, Clone, PartialEq)]
pub struct DecisionEvent {
    /// Log time of the decision's message, in nanoseconds.
    pub log_time: u64,
    /// The decision.
    pub decision: LoggedDecision,
}

/// A window's vision state as logged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LoggedState {
    /// Every vision token.
    Full,
    /// Pruned vision tokens.
    Pruned,
}

impl LoggedState {
    /// `"full"` or `"pruned"`.
    pub fn as_str(self) -> &'static str {
        match self {
            LoggedState::Full => "full",
            LoggedState::Pruned => "pruned",
        }
    }
}

impl fmt::Display for LoggedState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for LoggedState {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "full" => Ok(LoggedState::Full),
            "pruned" => Ok(LoggedState::Pruned),
            other => Err(format!("unknown state {other:?} (expected full or pruned)")),
        }
    }
}

/// Why a decision came out as it did (the SPEC §4 names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoggedReason {
    /// One of the first cold-start windows.
    ColdStart,
    /// The rule had too few deltas.
    InsufficientHistory,
    /// δ reached the upper threshold.
    Above,
    /// δ fell below the lower threshold.
    Below,
    /// Between the thresholds; the previous state was kept.
    MiddleHold,
    /// Between the thresholds; pruned.
    MiddlePrune,
    /// The pruned streak reached its limit.
    StreakReset,
    /// The window's input held NaN or ±Inf.
    InvalidInput,
    /// A baseline rule answered.
    Baseline,
}

impl LoggedReason {
    /// Every reason, in SPEC order.
    pub const ALL: [LoggedReason; 9] = [
        LoggedReason::ColdStart,
        LoggedReason::InsufficientHistory,
        LoggedReason::Above,
        LoggedReason::Below,
        LoggedReason::MiddleHold,
        LoggedReason::MiddlePrune,
        LoggedReason::StreakReset,
        LoggedReason::InvalidInput,
        LoggedReason::Baseline,
    ];

    /// The SPEC name, e.g. `"streak_reset"`.
    pub fn as_str(self) -> &'static str {
        match self {
            LoggedReason::ColdStart => "cold_start",
            LoggedReason::InsufficientHistory => "insufficient_history",
            LoggedReason::Above => "above",
            LoggedReason::Below => "below",
            LoggedReason::MiddleHold => "middle_hold",
            LoggedReason::MiddlePrune => "middle_prune",
            LoggedReason::StreakReset => "streak_reset",
            LoggedReason::InvalidInput => "invalid_input",
            LoggedReason::Baseline => "baseline",
        }
    }
}

impl fmt::Display for LoggedReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for LoggedReason {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        LoggedReason::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| format!("unknown reason {s:?}"))
    }
}

/// The thresholds δ was compared with; each is `None` when the rule has none.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LoggedThresholds {
    /// Cumulative mean.
    #[serde(default)]
    pub mean: Option<f64>,
    /// Exponential moving average.
    #[serde(default)]
    pub ema: Option<f64>,
    /// Maximum of the previous deltas.
    #[serde(default)]
    pub max: Option<f64>,
    /// Minimum of the previous deltas.
    #[serde(default)]
    pub min: Option<f64>,
}

/// A gate decision as the format stores it (schema `adp.GateDecision`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoggedDecision {
    /// 1-based number of the window the decision is for.
    pub window: u64,
    /// The window whose motion it was made from: `window − 1` (0 for the first window).
    pub closed_window: u64,
    /// The state window `window` runs with.
    pub state: LoggedState,
    /// Why.
    pub reason: LoggedReason,
    /// Motion δ of the closed window; `None` when there was none or it was invalid.
    pub delta: Option<f64>,
    /// Thresholds δ was compared with.
    #[serde(default)]
    pub thresholds: LoggedThresholds,
    /// The rule's raw answer before cold start and streak reset, if logged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raw: Option<LoggedState>,
    /// Consecutive pruned decisions up to and including this one, if logged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub streak: Option<u32>,
}

impl LoggedDecision {
    /// A decision for `window` with no δ, no thresholds and no raw answer;
    /// `closed_window` is set to `window − 1`.
    pub fn new(window: u64, state: LoggedState, reason: LoggedReason) -> Self {
        LoggedDecision {
            window,
            closed_window: window.saturating_sub(1),
            state,
            reason,
            delta: None,
            thresholds: LoggedThresholds::default(),
            raw: None,
            streak: None,
        }
    }
}

/// The episode's `adp` metadata record: the format version and free key/values (preset
/// name, config JSON, ω, ...).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LogMetadata {
    /// The format version the log declares (`format_version`); `None` when it has none.
    pub format_version: Option<u32>,
    /// Every other key/value, as written.
    pub entries: BTreeMap<String, String>,
}

impl LogMetadata {
    /// Key of the format version in the record.
    pub const FORMAT_VERSION_KEY: &'static str = "format_version";
    /// Conventional key of the preset name.
    pub const PRESET_KEY: &'static str = "preset";
    /// Conventional key of the gate configuration (JSON text).
    pub const CONFIG_KEY: &'static str = "config";
    /// Conventional key of ω.
    pub const OMEGA_KEY: &'static str = "omega";

    /// Metadata of the current format version with no entries.
    pub fn new() -> Self {
        LogMetadata {
            format_version: Some(FORMAT_VERSION),
            entries: BTreeMap::new(),
        }
    }

    /// Adds or replaces an entry.
    pub fn with(mut self, key: impl Into<String>, value: impl Into<String>) -> Self {
        self.entries.insert(key.into(), value.into());
        self
    }

    /// The value of `key`, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.entries.get(key).map(String::as_str)
    }

    /// The `preset` entry.
    pub fn preset(&self) -> Option<&str> {
        self.get(Self::PRESET_KEY)
    }

    /// The `config` entry (JSON text).
    pub fn config(&self) -> Option<&str> {
        self.get(Self::CONFIG_KEY)
    }

    /// The `omega` entry, when it is a positive whole number.
    pub fn omega(&self) -> Option<usize> {
        self.get(Self::OMEGA_KEY)?
            .trim()
            .parse()
            .ok()
            .filter(|&w: &usize| w > 0)
    }

    /// The record's key/values as MCAP stores them (`format_version` included).
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut map = self.entries.clone();
        if let Some(v) = self.format_version {
            map.insert(Self::FORMAT_VERSION_KEY.into(), v.to_string());
        }
        map
    }

    /// Reads a record's key/values; a `format_version` that is not a number counts as absent
    /// and stays in [`entries`](Self::entries).
    pub fn from_map(mut map: BTreeMap<String, String>) -> Self {
        let format_version = match map.get(Self::FORMAT_VERSION_KEY).map(|v| v.trim().parse()) {
            Some(Ok(v)) => {
                map.remove(Self::FORMAT_VERSION_KEY);
                Some(v)
            }
            _ => None,
        };
        LogMetadata {
            format_version,
            entries: map,
        }
    }

    /// Merges a later record into this one: its entries replace equal keys.
    pub(crate) fn merge(&mut self, later: LogMetadata) {
        if later.format_version.is_some() {
            self.format_version = later.format_version;
        }
        self.entries.extend(later.entries);
    }
}
