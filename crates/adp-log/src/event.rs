//! Typed events read from a log, and the decision and metadata records of the format.
//!
//! The decision record speaks the gate's vocabulary: its state, reason and thresholds
//! *are* `adp-core`'s [`State`], [`Reason`] and [`Thresholds`] (SPEC §4 names them once,
//! there), so no second copy can drift. The log layer uses nothing else of the gate, and
//! the gate knows nothing of MCAP. The conversions between a [`LoggedDecision`] and the
//! gate's [`Decision`] are here, and only here.

use std::collections::BTreeMap;

use adp_core::{Decision, Reason, State, Thresholds};
use serde::{Deserialize, Serialize};

use crate::error::Error;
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

/// A gate decision as the format stores it (schema `adp.GateDecision`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoggedDecision {
    /// 1-based number of the window the decision is for.
    pub window: u64,
    /// The window whose motion it was made from: `window − 1` (0 for the first window).
    pub closed_window: u64,
    /// The state window `window` runs with.
    pub state: State,
    /// Why.
    pub reason: Reason,
    /// Motion δ of the closed window; `None` when there was none or it was invalid.
    pub delta: Option<f64>,
    /// Thresholds δ was compared with.
    #[serde(default)]
    pub thresholds: Thresholds,
    /// The rule's raw answer before cold start and streak reset, if logged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raw: Option<State>,
    /// Consecutive pruned decisions up to and including this one, if logged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub streak: Option<u32>,
}

impl LoggedDecision {
    /// A decision for `window` with no δ, no thresholds and no raw answer;
    /// `closed_window` is set to `window − 1`.
    pub fn new(window: u64, state: State, reason: Reason) -> Self {
        LoggedDecision {
            window,
            closed_window: window.saturating_sub(1),
            state,
            reason,
            delta: None,
            thresholds: Thresholds::default(),
            raw: None,
            streak: None,
        }
    }
}

/// The record of a gate decision: every field, `streak` included.
impl From<&Decision> for LoggedDecision {
    fn from(d: &Decision) -> Self {
        LoggedDecision {
            window: d.window,
            closed_window: d.closed_window(),
            state: d.state,
            reason: d.reason,
            delta: d.delta,
            thresholds: d.thresholds,
            raw: d.raw,
            streak: Some(d.streak),
        }
    }
}

impl From<Decision> for LoggedDecision {
    fn from(d: Decision) -> Self {
        LoggedDecision::from(&d)
    }
}

/// The gate decision a record holds. A record without `streak`, or whose `closed_window`
/// is not `window − 1`, is not one the gate could have made: an error, never a guess.
impl TryFrom<&LoggedDecision> for Decision {
    type Error = Error;

    fn try_from(l: &LoggedDecision) -> Result<Self, Error> {
        if l.closed_window != l.window.saturating_sub(1) {
            return Err(Error::invalid(
                "decision",
                format!(
                    "window {} has closed_window {} (expected {})",
                    l.window,
                    l.closed_window,
                    l.window.saturating_sub(1)
                ),
            ));
        }
        let streak = l.streak.ok_or_else(|| {
            Error::invalid(
                "decision",
                format!("window {} has no streak logged", l.window),
            )
        })?;
        Ok(Decision {
            window: l.window,
            state: l.state,
            reason: l.reason,
            delta: l.delta,
            thresholds: l.thresholds,
            raw: l.raw,
            streak,
        })
    }
}

impl TryFrom<LoggedDecision> for Decision {
    type Error = Error;

    fn try_from(l: LoggedDecision) -> Result<Self, Error> {
        Decision::try_from(&l)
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
    /// Merges a later record's entries into these (a key written again takes the later
    /// value); returns the key and value bytes of the entries it replaced.
    pub(crate) fn merge(&mut self, later: LogMetadata) -> (usize, usize) {
        if later.format_version.is_some() {
            self.format_version = later.format_version;
        }
        let (mut replaced, mut bytes) = (0, 0);
        for (key, value) in later.entries {
            let key_len = key.len();
            if let Some(old) = self.entries.insert(key, value) {
                replaced += 1;
                bytes += key_len + old.len();
            }
        }
        (replaced, bytes)
    }
}
