//! What the gate decides: a window's vision [`State`], and the [`Decision`] record that
//! says why (SPEC §4), with the [`Thresholds`] δ was compared with.

use serde::{Deserialize, Serialize};
use strum::{Display, EnumString, IntoStaticStr, VariantArray};

use crate::threshold::Thresholds;

/// Whether a window runs with full vision or with pruned vision tokens.
///
/// Spelled `full` and `pruned` everywhere (`Display`, `FromStr`, serde: one derive each).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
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
pub enum State {
    /// Every vision token.
    #[default]
    Full,
    /// The selector's top share of vision tokens.
    Pruned,
}

impl State {
    /// `"full"` or `"pruned"`.
    pub fn as_str(self) -> &'static str {
        self.into()
    }

    /// Whether this is [`State::Pruned`].
    pub fn is_pruned(self) -> bool {
        self == State::Pruned
    }
}

/// Why a decision came out as it did (SPEC §4 names, e.g. `streak_reset`, in `Display`,
/// `FromStr` and serde alike).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    Display,
    EnumString,
    IntoStaticStr,
    VariantArray,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Reason {
    /// One of the first `cold_start` windows: full.
    ColdStart,
    /// The rule has too few deltas and answered the initial state.
    InsufficientHistory,
    /// δ reached the upper threshold: pruned.
    Above,
    /// δ fell below the lower threshold: full.
    Below,
    /// Between the extrema; the previous state was kept.
    MiddleHold,
    /// Between the extrema; pruned.
    MiddlePrune,
    /// The rule said pruned, but the pruned streak had reached its limit: full.
    StreakReset,
    /// The window's input held NaN or ±Inf: full, and δ kept out of the history.
    InvalidInput,
    /// A baseline rule (`always`, `never`, `periodic`, `random`) answered.
    Baseline,
}

impl Reason {
    /// All reasons, in SPEC order.
    pub const ALL: &'static [Reason] = <Reason as VariantArray>::VARIANTS;

    /// The SPEC name, e.g. `"streak_reset"`.
    pub fn as_str(self) -> &'static str {
        self.into()
    }
}

/// One gate decision: the state of window `window`, made when window `window − 1` closed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// The 1-based number of the window this state is for (the *next* window).
    pub window: u64,
    /// The state window `window` runs with.
    pub state: State,
    /// Why.
    pub reason: Reason,
    /// The motion δ of window `window − 1`; `None` when its input was invalid.
    pub delta: Option<f64>,
    /// The thresholds δ was compared with.
    pub thresholds: Thresholds,
    /// The rule's raw answer before cold start and reset; `None` when the rule was not
    /// consulted (invalid input).
    pub raw: Option<State>,
    /// Consecutive pruned decisions up to and including this one.
    pub streak: u32,
}

impl Decision {
    /// The window whose motion this decision was made from (`window − 1`).
    pub fn closed_window(&self) -> u64 {
        self.window.saturating_sub(1)
    }

    /// Whether the next window runs pruned.
    pub fn is_pruned(&self) -> bool {
        self.state.is_pruned()
    }
}
