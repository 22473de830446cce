//! What the gate decides: a window's vision [`State`], and the [`Decision`] record that
//! says why (SPEC §4).

use serde::{Deserialize, Serialize};

/// Whether a window runs with full vision or with pruned vision tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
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
        match self {
            State::Full => "full",
            State::Pruned => "pruned",
        }
    }

    /// Whether this is [`State::Pruned`].
    pub fn is_pruned(self) -> bool {
        self == State::Pruned
    }
}

impl std::fmt::Display for State {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for State {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "full" => Ok(State::Full),
            "pruned" => Ok(State::Pruned),
            other => Err(crate::Error::Value {
                name: "state",
                message: format!("expected \"full\" or \"pruned\", got {other:?}"),
            }),
        }
    }
}

/// Why a decision came out as it did (SPEC §4 names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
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
    pub const ALL: [Reason; 9] = [
        Reason::ColdStart,
        Reason::InsufficientHistory,
        Reason::Above,
        Reason::Below,
        Reason::MiddleHold,
        Reason::MiddlePrune,
        Reason::StreakReset,
        Reason::InvalidInput,
        Reason::Baseline,
    ];

    /// The SPEC name, e.g. `"streak_reset"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Reason::ColdStart => "cold_start",
            Reason::InsufficientHistory => "insufficient_history",
            Reason::Above => "above",
            Reason::Below => "below",
            Reason::MiddleHold => "middle_hold",
            Reason::MiddlePrune => "middle_prune",
            Reason::StreakReset => "streak_reset",
            Reason::InvalidInput => "invalid_input",
            Reason::Baseline => "baseline",
        }
    }
}

impl std::fmt::Display for Reason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Reason {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        Reason::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| crate::Error::Value {
                name: "reason",
                message: format!("unknown reason {s:?}"),
            })
    }
}

/// The thresholds δ was compared with; each is `None` when the rule has none.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Thresholds {
    /// The cumulative mean (`mean` rule).
    pub mean: Option<f64>,
    /// The exponential moving average `m_i` (`ema` rule).
    pub ema: Option<f64>,
    /// `max(P)` over the previous deltas (`extrema` rule).
    pub max: Option<f64>,
    /// `min(P)` over the previous deltas (`extrema` rule).
    pub min: Option<f64>,
}

impl Thresholds {
    /// Every threshold's name, in field order: the one spelling that the log format, the
    /// CSV columns, the JSON keys and the bindings use. A rule names its own subset, in
    /// its column order, with [`Rule::thresholds`](crate::rule::Rule::thresholds).
    pub const NAMES: [&'static str; 4] = ["mean", "ema", "max", "min"];

    /// Every threshold as a `(name, value)` pair, in [`NAMES`](Self::NAMES) order.
    pub fn pairs(&self) -> [(&'static str, Option<f64>); 4] {
        [
            ("mean", self.mean),
            ("ema", self.ema),
            ("max", self.max),
            ("min", self.min),
        ]
    }

    /// The thresholds `rule` compares δ with, as `(name, value)` pairs in the rule's
    /// column order.
    ///
    /// ```
    /// use adp_core::Thresholds;
    /// use adp_core::rule::{Rule, Ties, History, Middle};
    ///
    /// let rule = Rule::Extrema { tau: 3, ties: Ties::Reference, history: History::Reference, middle: Middle::Prune };
    /// let t = Thresholds { max: Some(0.3), min: Some(0.1), ..Thresholds::default() };
    /// assert_eq!(t.of(&rule).collect::<Vec<_>>(), [("max", Some(0.3)), ("min", Some(0.1))]);
    /// ```
    pub fn of<'a>(
        &'a self,
        rule: &crate::rule::Rule,
    ) -> impl Iterator<Item = (&'static str, Option<f64>)> + 'a {
        rule.thresholds().iter().map(|&name| (name, self.get(name)))
    }

    /// The threshold called `name`; `None` when it is absent or no threshold has that name.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.pairs()
            .into_iter()
            .find(|(n, _)| *n == name)
            .and_then(|(_, v)| v)
    }

    /// Sets the threshold called `name`; an unknown name is an error that lists the known
    /// ones.
    pub fn set(&mut self, name: &str, value: Option<f64>) -> crate::Result<()> {
        let slot = match name {
            "mean" => &mut self.mean,
            "ema" => &mut self.ema,
            "max" => &mut self.max,
            "min" => &mut self.min,
            other => {
                return Err(crate::Error::Value {
                    name: "thresholds",
                    message: format!(
                        "unknown threshold {other:?} (known: {})",
                        Self::NAMES.join(", ")
                    ),
                });
            }
        };
        *slot = value;
        Ok(())
    }

    /// What the threshold called `name` is, in a few words (`"max of previous δ"`), for
    /// legends and help texts.
    pub fn meaning(name: &str) -> Option<&'static str> {
        match name {
            "mean" => Some("mean of δ"),
            "ema" => Some("ema of δ"),
            "max" => Some("max of previous δ"),
            "min" => Some("min of previous δ"),
            _ => None,
        }
    }

    /// The threshold above which δ prunes: `max`, else `ema`, else `mean`.
    pub fn upper(&self) -> Option<f64> {
        self.max.or(self.ema).or(self.mean)
    }

    /// The threshold below which δ keeps full vision: `min`, else `ema`, else `mean`.
    pub fn lower(&self) -> Option<f64> {
        self.min.or(self.ema).or(self.mean)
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
