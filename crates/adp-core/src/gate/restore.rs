//! What a restored (deserialised) gate must be: a state [`Gate::new`] and the gate's own
//! methods could have reached, checked field by field ([`Gate::validate`]).
//!
//! A pickled or JSON state is outside data: a window number that cannot be followed, an
//! EMA of NaN (every later decision full for ever), an all-zero "rotation" or a history
//! that contradicts the counters would each mislead every decision after it, so each is
//! refused, naming the field.

use super::{Gate, MAX_WINDOW, MAX_WINDOW_POSES};
use crate::config::GateConfig;
use crate::decision::{Decision, Reason, State};
use crate::rule::{Middle, Rule};
use crate::threshold::Threshold;
use crate::{Error, Result};

impl Gate {
    /// Checks that a restored (deserialised) gate is one this type could have reached,
    /// field by field:
    ///
    /// - `config`: valid ([`GateConfig::validate`]); `kinematics` and `motion` its own;
    /// - `rule`: a state of the config's rule ([`RuleState::check`](crate::rule::RuleState::check)),
    ///   with no more deltas than windows closed;
    /// - `window`: in `1..=MAX_WINDOW`; `state`: full during the cold start; `streak`:
    ///   0 when full, else within the window number and the reset limit;
    /// - `pose`: a rigid transform (finite, its rotation a rotation matrix);
    /// - the open observed window: consistent points, at most [`MAX_WINDOW_POSES`], and
    ///   flags (`observed`, `open_invalid`, `last_valid`) that `observe` and
    ///   `close_window` could have left;
    /// - `history`: at most `history_limit` decisions, for consecutive windows ending at
    ///   `window`, the newest with the gate's state and streak, each one a decision the
    ///   config can make after the one before it, and the newest deltas those the rule
    ///   keeps.
    ///
    /// # Errors
    /// [`Error::Value`] (`state`) naming the inconsistency; [`Error::Config`] for a bad
    /// config.
    pub fn validate(&self) -> Result<()> {
        let bad = |message: String| {
            Err(Error::Value {
                name: "state",
                message,
            })
        };
        self.config.validate()?;
        self.rule
            .check(&self.config.rule(), self.config.initial_state)?;
        if self.kinematics != self.config.kinematics() || self.motion != self.config.motion() {
            return bad("the kinematics or motion measure is not the config's".into());
        }
        if self.window == 0 || self.window > MAX_WINDOW {
            return bad(format!("window {} is not in 1..={MAX_WINDOW}", self.window));
        }
        if self.rule.count() > self.window - 1 {
            return bad(format!(
                "{} deltas seen in {} closed windows",
                self.rule.count(),
                self.window - 1
            ));
        }
        if self.state.is_pruned() && self.window <= u64::from(self.config.cold_start) {
            return bad(format!(
                "window {} runs pruned inside a cold start of {} windows",
                self.window, self.config.cold_start
            ));
        }
        let streak_ok = match self.state {
            State::Full => self.streak == 0,
            State::Pruned => {
                self.streak >= 1
                    && u64::from(self.streak) <= self.window
                    && (!self.config.reset || self.streak <= self.config.reset_limit.max(1))
            }
        };
        if !streak_ok {
            return bad(format!(
                "a pruned streak of {} does not fit state {} in window {}",
                self.streak, self.state, self.window
            ));
        }
        if !self.pose.is_rigid() {
            return bad(
                "the commanded pose is not a rigid transform (finite, with a rotation matrix)"
                    .into(),
            );
        }
        self.check_open().or_else(bad)?;
        self.check_history().or_else(bad)?;
        Ok(())
    }

    /// The open observed window and its flags.
    fn check_open(&self) -> std::result::Result<(), String> {
        if !self.open.is_consistent(self.motion.needs_orientation())
            || self.open.points() > MAX_WINDOW_POSES
        {
            return Err("the open observed window is inconsistent".into());
        }
        // `open_invalid` is set by an observation; nothing observed since the last close
        // leaves at most the carried start pose; a last observation that was not finite
        // either opened an invalid window or was carried into none.
        let flags_ok = (self.observed || (!self.open_invalid && self.open.points() <= 1))
            && (self.last_valid
                || self.open_invalid
                || (self.open.points() == 0 && !self.observed));
        if !flags_ok {
            return Err(format!(
                "the open window's flags (observed {}, invalid {}, last pose valid {}) do not fit its {} poses",
                self.observed,
                self.open_invalid,
                self.last_valid,
                self.open.points()
            ));
        }
        Ok(())
    }

    /// The kept decisions against each other, the config and the gate's counters.
    fn check_history(&self) -> std::result::Result<(), String> {
        let n = self.history.len();
        if n > self.history_limit {
            return Err(format!(
                "the history holds {n} decisions, more than its limit of {}",
                self.history_limit
            ));
        }
        let Some(newest) = self.history.back() else {
            return Ok(());
        };
        if newest.window != self.window
            || newest.state != self.state
            || newest.streak != self.streak
        {
            return Err(format!(
                "the newest kept decision (window {}, {}, streak {}) is not the gate's (window {}, {}, streak {})",
                newest.window, newest.state, newest.streak, self.window, self.state, self.streak
            ));
        }
        let mut previous: Option<&Decision> = None;
        for (i, d) in self.history.iter().enumerate() {
            let expected = self.window - (n - 1 - i) as u64;
            if d.window != expected {
                return Err(format!(
                    "kept decision {i} is for window {}, not {expected}: the history is not consecutive",
                    d.window
                ));
            }
            if let Some(why) = misfit(d, previous, &self.config) {
                return Err(format!("the kept decision for window {}: {why}", d.window));
            }
            previous = Some(d);
        }
        if let Some(window) = thresholds_chain(&self.config.rule(), &self.history)
            .or_else(|| means_chain(&self.config.rule(), &self.history, self.rule.count()))
        {
            return Err(format!(
                "the thresholds of the kept decision for window {window} do not follow from the deltas before it"
            ));
        }
        if let Some(why) = self.check_sum() {
            return Err(why);
        }
        let valid = self.history.iter().rev().filter(|d| d.delta.is_some());
        if !self.rule.agrees_with(valid) {
            return Err("the kept decisions' deltas and thresholds are not the rule's".into());
        }
        Ok(())
    }
}

impl Gate {
    /// A cut history bounds the rule from below: at least its deltas, summing to at least
    /// theirs. With every decision since window 1 closed kept (the first is for window 2),
    /// the rule has seen exactly their deltas:
    /// its count is theirs and its `Σ δ` their sum, left to right, bit for bit (whatever
    /// the rule, so a sum that no rule reads cannot be forged either).
    fn check_sum(&self) -> Option<String> {
        let deltas: Vec<f64> = self.history.iter().filter_map(|d| d.delta).collect();
        let kept = deltas.iter().fold(0.0, |s, d| s + d);
        let (count, sum) = (self.rule.count(), self.rule.sum());
        if self.history.front().is_none_or(|d| d.closed_window() != 1) {
            // A cut history: the deltas before it added to the sum, never took from it
            // (float addition is monotonic, so a sum that started above 0 stays above).
            return (sum < kept || count < deltas.len() as u64).then(|| {
                format!(
                    "the rule has seen {count} deltas summing to {sum}, fewer or less than \
                     the {} kept decisions' {kept}",
                    deltas.len()
                )
            });
        }
        (count != deltas.len() as u64 || sum.to_bits() != kept.to_bits()).then(|| {
            format!(
                "the rule has seen {count} deltas summing to {sum}, but the decisions kept \
                 since window 1 closed hold {} summing to {kept}",
                deltas.len()
            )
        })
    }
}

/// The first kept decision (its window) whose threshold does not follow from the kept
/// decisions before it: an EMA is `(1 − α)·m + α·δ` of the one before, the extrema are
/// those of the deltas before (where enough of them are kept).
fn thresholds_chain<'a>(
    rule: &Rule,
    history: impl IntoIterator<Item = &'a Decision>,
) -> Option<u64> {
    let mut ema: Option<f64> = None;
    let mut kept: std::collections::VecDeque<f64> = std::collections::VecDeque::new();
    let previous = match *rule {
        Rule::Extrema { tau, history, .. } => match history {
            crate::rule::History::Reference => tau.max(3) as usize - 1,
            crate::rule::History::Paper => tau as usize - 1,
        },
        _ => 0,
    };
    for d in history {
        let Some(delta) = d.delta else { continue };
        match *rule {
            Rule::Ema { alpha } => {
                if let (Some(m), Some(e)) = (ema, d.thresholds.get(Threshold::Ema)) {
                    if e.to_bits() != ((1.0 - alpha) * m + alpha * delta).to_bits() {
                        return Some(d.window);
                    }
                }
                ema = d.thresholds.get(Threshold::Ema);
            }
            Rule::Extrema { .. } => {
                if let (Some(max), Some(min)) = (
                    d.thresholds.get(Threshold::Max),
                    d.thresholds.get(Threshold::Min),
                ) {
                    if kept.len() == previous {
                        let (hi, lo) = kept
                            .iter()
                            .fold((f64::NEG_INFINITY, f64::INFINITY), |(hi, lo), &k| {
                                (hi.max(k), lo.min(k))
                            });
                        if max.to_bits() != hi.to_bits() || min.to_bits() != lo.to_bits() {
                            return Some(d.window);
                        }
                    }
                }
                if previous > 0 {
                    if kept.len() == previous {
                        kept.pop_front();
                    }
                    kept.push_back(delta);
                }
            }
            _ => {}
        }
    }
    None
}

/// For the mean rule, the first kept decision (its window) whose mean does not follow
/// from the one before and its δ: with `c` deltas seen at that decision,
/// `mean·c ≈ mean_before·(c − 1) + δ` (to 10⁻⁹ of the sum: the means are rounded);
/// `count` is the rule's count, that of the newest valid decision.
fn means_chain(
    rule: &Rule,
    history: &std::collections::VecDeque<Decision>,
    count: u64,
) -> Option<u64> {
    if *rule != Rule::Mean {
        return None;
    }
    let valid: Vec<&Decision> = history.iter().filter(|d| d.delta.is_some()).collect();
    let mut c = count;
    for pair in valid.windows(2).rev() {
        let (before, d) = (pair[0], pair[1]);
        let (Some(m0), Some(m1), Some(delta)) = (
            before.thresholds.get(Threshold::Mean),
            d.thresholds.get(Threshold::Mean),
            d.delta,
        ) else {
            c = c.saturating_sub(1);
            continue;
        };
        let (sum, sum_before) = (m1 * c as f64, m0 * c.saturating_sub(1) as f64);
        let error = (sum - (sum_before + delta)).abs();
        if (error.is_nan() || error > 1e-9 * sum.max(sum_before + delta)) && sum.is_finite() {
            return Some(d.window);
        }
        c = c.saturating_sub(1);
    }
    None
}

/// The reason `rule` gives for `d`'s δ against `d`'s thresholds (`Above`, `Below`, or
/// a middle case), when the decision holds them: δ ≥ the upper threshold prunes, δ below
/// the lower one (at or below it with the paper's ties) keeps full vision, and between
/// the two is the extrema rule's middle. Read off the thresholds' sides, so a rule with
/// thresholds of its own needs nothing here.
fn compared(rule: &Rule, d: &Decision) -> Option<Reason> {
    let delta = d.delta?;
    if rule.thresholds().is_empty() {
        return None;
    }
    let (upper, lower) = (d.thresholds.upper()?, d.thresholds.lower()?);
    let below = match *rule {
        Rule::Extrema {
            ties: crate::rule::Ties::Paper,
            ..
        } => delta <= lower,
        _ => delta < lower,
    };
    Some(if delta >= upper {
        Reason::Above
    } else if below {
        Reason::Below
    } else if matches!(
        *rule,
        Rule::Extrema {
            middle: Middle::Hold,
            ..
        }
    ) {
        Reason::MiddleHold
    } else {
        Reason::MiddlePrune
    })
}

/// Why `d` is not a decision a gate with `config` makes after `previous` (the decision
/// for the window before, when kept), or `None` when it is.
fn misfit(d: &Decision, previous: Option<&Decision>, config: &GateConfig) -> Option<String> {
    let rule = config.rule();
    if d.window < 2 {
        return Some("decisions are for windows 2, 3, …".into());
    }
    match d.delta {
        None if d.reason != Reason::InvalidInput => {
            return Some(format!("no δ, but reason {}", d.reason));
        }
        Some(_) if d.reason == Reason::InvalidInput => {
            return Some("a δ, but reason invalid_input".into());
        }
        Some(x) if !(x.is_finite() && x >= 0.0) => {
            return Some(format!("δ = {x} is not a finite non-negative number"));
        }
        _ => {}
    }
    for (name, value) in d.thresholds.iter() {
        if let Some(v) = value {
            if !rule.thresholds().contains(&name) {
                return Some(format!(
                    "a {name} threshold, which the {} rule has not",
                    rule.name()
                ));
            }
            if v.is_nan() || v < 0.0 {
                return Some(format!("threshold {name} = {v}"));
            }
        }
    }
    let every_threshold = rule
        .thresholds()
        .iter()
        .all(|&t| d.thresholds.get(t).is_some());
    let no_threshold = d.thresholds.values().next().is_none();
    let raw = d.raw;
    let in_cold_start = d.window <= u64::from(config.cold_start);
    let fits = match d.reason {
        Reason::InvalidInput => raw.is_none() && no_threshold && d.state == State::Full,
        Reason::ColdStart => raw.is_some() && in_cold_start && d.state == State::Full,
        Reason::StreakReset => {
            raw == Some(State::Pruned)
                && d.state == State::Full
                && config.reset
                && !in_cold_start
                && previous.is_none_or(|p| p.streak >= config.reset_limit)
        }
        reason => {
            let answered = match (reason, &rule) {
                (Reason::Baseline, r) => r.is_baseline(),
                (Reason::Above | Reason::Below, r) => !r.is_baseline() && every_threshold,
                (Reason::InsufficientHistory, Rule::Extrema { .. }) => {
                    raw == Some(config.initial_state) && no_threshold
                }
                (Reason::MiddleHold, Rule::Extrema { middle, .. }) => {
                    *middle == Middle::Hold
                        && every_threshold
                        && previous.is_none_or(|p| Some(p.state) == raw)
                }
                (Reason::MiddlePrune, Rule::Extrema { middle, .. }) => {
                    *middle == Middle::Prune && every_threshold && raw == Some(State::Pruned)
                }
                _ => false,
            };
            let raw_ok = match reason {
                Reason::Above => raw == Some(State::Pruned),
                Reason::Below => raw == Some(State::Full),
                _ => raw.is_some(),
            };
            answered
                && raw_ok
                && raw == Some(d.state)
                && !in_cold_start
                && compared(&rule, d).is_none_or(|r| r == reason)
        }
    };
    if !fits {
        return Some(format!(
            "state {} with reason {} (rule answer {}) is not one the {} rule and this config give",
            d.state,
            d.reason,
            raw.map_or("none", State::as_str),
            rule.name()
        ));
    }
    // A pruned decision follows a streak below the reset limit (else it is a reset).
    let streak_ok = match (d.state, previous) {
        (State::Full, _) => d.streak == 0,
        (State::Pruned, _) if config.reset && d.streak > config.reset_limit => false,
        (State::Pruned, Some(p)) => d.streak == p.streak.saturating_add(1),
        (State::Pruned, None) => d.streak >= 1 && u64::from(d.streak) <= d.window,
    };
    if !streak_ok {
        return Some(format!(
            "a pruned streak of {} after the window before",
            d.streak
        ));
    }
    None
}
