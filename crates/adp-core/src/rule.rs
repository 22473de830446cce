//! Rules: the δ history → the next window's state (SPEC §3).
//!
//! With `h = [δ_1 … δ_i]` the valid deltas so far (newest `δ_i`):
//!
//! - [`Rule::Mean`] (paper): pruned iff `δ_i ≥ mean(h)`, the mean including `δ_i`
//!   (summed left to right in f64, as `sum(h) / len(h)`).
//! - [`Rule::Ema`] (reference `decision_method = "avg"`): `m_1 = δ_1`,
//!   `m_i = (1−α)·m_{i−1} + α·δ_i`, pruned iff `δ_i ≥ m_i` (so window 2 is pruned unless
//!   something else intervenes, since `δ_1 ≥ m_1`).
//! - [`Rule::Extrema`]: with `P` the previous deltas, `δ_i ≥ max(P)` → pruned; else
//!   `δ_i < min(P)` ([`Ties::Reference`]) or `δ_i ≤ min(P)` ([`Ties::Paper`]) → full; else
//!   the middle case, [`Middle::Hold`] (keep the current state) or [`Middle::Prune`].
//!   [`History::Reference`] needs `max(3, τ)` deltas and compares with the previous
//!   `max(3, τ) − 1`; [`History::Paper`] compares with the previous `τ − 1` (or fewer)
//!   once two deltas exist. Until then the rule answers the initial state.
//! - Baselines for ablations: [`Rule::Always`], [`Rule::Never`],
//!   [`Rule::Periodic`], [`Rule::Random`] (seeded, reproducible).
//!
//! Each rule describes itself: its [`name`](Rule::name) (the config's `rule` key, also
//! [`RuleKind`]), a one-line description with its knobs ([`Display`](std::fmt::Display)),
//! and the thresholds it compares δ with, in column order ([`Rule::thresholds`], entries
//! of the [`Threshold`] table). Renderers, the audit, the log format and the bindings read
//! these, so a new rule is a change to this crate only.
//!
//! ```
//! use adp_core::rule::{Rule, RuleState, Ties, History, Middle};
//! use adp_core::{Reason, State};
//!
//! let rule = Rule::Extrema { tau: 3, ties: Ties::Reference, history: History::Reference, middle: Middle::Prune };
//! let mut r = RuleState::new(rule, State::Full).unwrap();
//! assert_eq!(r.answer(0.2, State::Full).reason, Reason::InsufficientHistory);
//! assert_eq!(r.answer(0.1, State::Full).reason, Reason::InsufficientHistory);
//! let a = r.answer(0.3, State::Full); // 0.3 ≥ max(0.2, 0.1)
//! assert_eq!((a.raw, a.reason), (State::Pruned, Reason::Above));
//! ```

use std::collections::VecDeque;

use std::fmt;

use serde::{Deserialize, Serialize};
use strum::{Display, EnumDiscriminants, IntoStaticStr, VariantArray};

use crate::decision::{Decision, Reason, State};
use crate::threshold::{Threshold, Thresholds};
use crate::{Error, Result};

/// The largest extrema window τ accepted (the history is held in memory).
pub const MAX_TAU: u32 = 4096;

/// Tie and strictness convention at the lower extremum.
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
    IntoStaticStr,
    VariantArray,
)]
#[serde(rename_all = "kebab-case")]
#[strum(serialize_all = "kebab-case")]
pub enum Ties {
    /// Full iff `δ < min(P)` (strict; the reference code).
    #[default]
    Reference,
    /// Full iff `δ ≤ min(P)` (the paper, whose `V` includes `δ`).
    Paper,
}

/// How much history the extrema rule needs, and compares with.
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
    IntoStaticStr,
    VariantArray,
)]
#[serde(rename_all = "kebab-case")]
#[strum(serialize_all = "kebab-case")]
pub enum History {
    /// Needs `max(3, τ)` deltas; compares with the previous `max(3, τ) − 1`.
    #[default]
    Reference,
    /// Needs 2 deltas; compares with up to the previous `τ − 1`.
    Paper,
}

/// What the extrema rule answers between its thresholds.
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
    IntoStaticStr,
    VariantArray,
)]
#[serde(rename_all = "kebab-case")]
#[strum(serialize_all = "kebab-case")]
pub enum Middle {
    /// Keep the current state (reference `adjacent_last_state = true`).
    Hold,
    /// Pruned (the paper's experiments; reference default).
    #[default]
    Prune,
}

/// A rule, with its parameters. [`RuleKind`] is the same list without the parameters,
/// derived from this one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, EnumDiscriminants)]
#[serde(tag = "kind", rename_all = "kebab-case")]
#[strum_discriminants(
    name(RuleKind),
    vis(pub),
    derive(
        Hash,
        Default,
        Serialize,
        Deserialize,
        Display,
        IntoStaticStr,
        VariantArray
    ),
    serde(rename_all = "lowercase"),
    strum(serialize_all = "lowercase"),
    doc = "Which rule, by name (the config's `rule` key): a [`Rule`] without its parameters."
)]
pub enum Rule {
    /// Pruned iff `δ_i ≥ mean(δ_1 … δ_i)`.
    Mean,
    /// Pruned iff `δ_i ≥ m_i`, `m_i` the exponential moving average with weight `alpha`.
    Ema {
        /// Weight of the newest delta, in (0, 1].
        alpha: f64,
    },
    /// Adjacent extrema over a window of `tau` deltas.
    #[strum_discriminants(default)]
    Extrema {
        /// Window length τ ≥ 2 (the newest delta plus τ − 1 before it).
        tau: u32,
        /// Lower-extremum convention.
        ties: Ties,
        /// History requirement.
        history: History,
        /// Middle case.
        middle: Middle,
    },
    /// Always pruned (static pruning, the paper's "w/o D").
    Always,
    /// Never pruned (full vision).
    Never,
    /// `on` decisions pruned, then `off` full, repeating (the paper's "PS").
    Periodic {
        /// Pruned decisions per period.
        on: u32,
        /// Full decisions per period.
        off: u32,
    },
    /// Pruned with probability `p`, from a seeded generator.
    Random {
        /// Probability of pruning, in [0, 1].
        p: f64,
        /// Seed of the generator (SplitMix64).
        seed: u64,
    },
    /// Test only (feature `probe-rule`): pruned iff `δ_i ≥ mean(δ_1 … δ_i) / 2`, with a
    /// threshold of its own ([`Threshold::Probe`]); it exists to prove that a rule and a
    /// threshold defined in this crate alone reach every output.
    #[cfg(feature = "probe-rule")]
    Probe,
}

impl RuleKind {
    /// Every rule, in declaration order.
    pub const ALL: &'static [RuleKind] = <RuleKind as VariantArray>::VARIANTS;
}

impl Rule {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, message: String| Err(Error::Value { name, message });
        match *self {
            Rule::Ema { alpha } if !(alpha > 0.0 && alpha <= 1.0) => {
                bad("alpha", format!("must be in (0, 1], got {alpha}"))
            }
            Rule::Extrema { tau, .. } if !(2..=MAX_TAU).contains(&tau) => {
                bad("tau", format!("must be in 2..={MAX_TAU}, got {tau}"))
            }
            Rule::Periodic { on, off } if u64::from(on) + u64::from(off) == 0 => {
                bad("periodic", "on + off must be positive".to_string())
            }
            Rule::Random { p, .. } if !(0.0..=1.0).contains(&p) => {
                bad("p", format!("must be in [0, 1], got {p}"))
            }
            _ => Ok(()),
        }
    }

    /// Whether this is a baseline (its answers carry [`Reason::Baseline`]).
    pub fn is_baseline(&self) -> bool {
        matches!(
            self,
            Rule::Always | Rule::Never | Rule::Periodic { .. } | Rule::Random { .. }
        )
    }

    /// Which rule this is, without its parameters.
    pub fn kind(&self) -> RuleKind {
        RuleKind::from(self)
    }

    /// The name the config uses: `mean`, `ema`, `extrema`, `always`, ...
    pub fn name(&self) -> &'static str {
        self.kind().into()
    }

    /// The thresholds the rule compares δ with, in column order; empty for the
    /// baselines, which compare nothing.
    ///
    /// ```
    /// use adp_core::Threshold;
    /// use adp_core::rule::Rule;
    ///
    /// assert_eq!(Rule::Ema { alpha: 0.5 }.thresholds(), [Threshold::Ema]);
    /// assert!(Rule::Always.thresholds().is_empty());
    /// ```
    pub fn thresholds(&self) -> &'static [Threshold] {
        match self {
            Rule::Mean => &[Threshold::Mean],
            Rule::Ema { .. } => &[Threshold::Ema],
            Rule::Extrema { .. } => &[Threshold::Max, Threshold::Min],
            Rule::Always | Rule::Never | Rule::Periodic { .. } | Rule::Random { .. } => &[],
            #[cfg(feature = "probe-rule")]
            Rule::Probe => &[Threshold::Probe],
        }
    }

    /// The rule's thresholds and their values in `thresholds`, in its column order.
    ///
    /// ```
    /// use adp_core::rule::{Rule, Ties, History, Middle};
    /// use adp_core::{Threshold, Thresholds};
    ///
    /// let rule = Rule::Extrema { tau: 3, ties: Ties::Reference, history: History::Reference, middle: Middle::Prune };
    /// let t = Thresholds::default().with(Threshold::Max, 0.3).with(Threshold::Min, 0.1);
    /// assert_eq!(
    ///     rule.thresholds_of(&t).collect::<Vec<_>>(),
    ///     [(Threshold::Max, Some(0.3)), (Threshold::Min, Some(0.1))]
    /// );
    /// ```
    pub fn thresholds_of<'a>(
        &self,
        thresholds: &'a Thresholds,
    ) -> impl Iterator<Item = (Threshold, Option<f64>)> + 'a {
        self.thresholds().iter().map(|&t| (t, thresholds.get(t)))
    }
}

/// The rule in one line, with its knobs: `extrema rule (τ = 3, reference ties, reference
/// history, middle prune)`, `ema rule (α = 0.5)`, `random baseline (p = 0.5, seed 0)`.
impl fmt::Display for Rule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Rule::Mean => f.write_str("mean rule"),
            Rule::Ema { alpha } => write!(f, "ema rule (α = {alpha})"),
            Rule::Extrema {
                tau,
                ties,
                history,
                middle,
            } => write!(
                f,
                "extrema rule (τ = {tau}, {ties} ties, {history} history, middle {middle})"
            ),
            Rule::Always => f.write_str("always pruned (baseline)"),
            Rule::Never => f.write_str("never pruned (baseline)"),
            Rule::Periodic { on, off } => write!(f, "periodic baseline ({on} pruned, {off} full)"),
            Rule::Random { p, seed } => write!(f, "random baseline (p = {p}, seed {seed})"),
            #[cfg(feature = "probe-rule")]
            Rule::Probe => f.write_str("probe rule (test only)"),
        }
    }
}

/// A rule's answer for one valid δ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// The raw state, before cold start and reset.
    pub raw: State,
    /// Why.
    pub reason: Reason,
    /// What δ was compared with.
    pub thresholds: Thresholds,
}

/// A rule with its running state: bounded history, running sums, generator state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RuleState {
    rule: Rule,
    initial: State,
    /// Deltas seen.
    count: u64,
    /// `Σ δ` in f64, left to right.
    #[serde(with = "crate::serde_float")]
    sum: f64,
    /// The EMA `m_i`.
    #[serde(with = "crate::serde_float::option")]
    ema: Option<f64>,
    /// The newest deltas, at most `capacity` (extrema only).
    recent: VecDeque<f64>,
    capacity: usize,
    /// Answers given (periodic).
    answers: u64,
    /// Generator state (random).
    rng: u64,
}

impl RuleState {
    /// A fresh rule; `initial` is the answer while history is insufficient.
    pub fn new(rule: Rule, initial: State) -> Result<Self> {
        rule.validate()?;
        let capacity = match rule {
            Rule::Extrema { tau, history, .. } => match history {
                History::Reference => tau.max(3) as usize,
                History::Paper => tau as usize,
            },
            _ => 0,
        };
        let rng = match rule {
            Rule::Random { seed, .. } => seed,
            _ => 0,
        };
        Ok(RuleState {
            rule,
            initial,
            count: 0,
            sum: 0.0,
            ema: None,
            recent: VecDeque::with_capacity(capacity),
            capacity,
            answers: 0,
            rng,
        })
    }

    /// The rule.
    pub fn rule(&self) -> &Rule {
        &self.rule
    }

    /// The state a restored (deserialised) rule must be consistent with: `rule` with
    /// initial state `initial`, and every field one that [`RuleState::answer`] could
    /// have left: `count` deltas answered (`answers == count`), `Σ δ` a non-negative sum
    /// (0 before any δ; `+∞` once it overflowed) at least as large as each kept δ, an
    /// EMA exactly when the `ema` rule has seen a δ (finite, ≥ 0), the newest
    /// `min(count, capacity)` deltas kept (finite, ≥ 0), and the random baseline's
    /// generator `count` draws from its seed.
    ///
    /// # Errors
    /// [`Error::Value`] (`state`) naming the first inconsistent field.
    pub fn check(&self, rule: &Rule, initial: State) -> Result<()> {
        let bad = |message: String| {
            Err(Error::Value {
                name: "state",
                message,
            })
        };
        let fresh = RuleState::new(*rule, initial)?;
        if self.rule != fresh.rule || self.initial != fresh.initial {
            return bad("the rule's state is not the configured rule's".into());
        }
        if self.capacity != fresh.capacity || self.recent.len() > self.capacity {
            return bad(format!(
                "the rule keeps {} deltas, the state holds {} (capacity {})",
                fresh.capacity,
                self.recent.len(),
                self.capacity
            ));
        }
        let kept = usize::try_from(self.count).map_or(self.capacity, |n| n.min(self.capacity));
        if self.recent.len() != kept {
            return bad(format!(
                "{} deltas seen, so {kept} kept, but the state holds {}",
                self.count,
                self.recent.len()
            ));
        }
        if self.recent.iter().any(|d| !(d.is_finite() && *d >= 0.0)) {
            return bad("a kept delta is not a finite non-negative number".into());
        }
        if self.answers != self.count {
            return bad(format!(
                "{} answers given for {} deltas seen",
                self.answers, self.count
            ));
        }
        // Σδ over finite non-negative deltas: never NaN or negative, 0 before the first,
        // and (float addition of non-negative numbers being monotonic) at least each δ.
        let sum_ok = !self.sum.is_nan()
            && self.sum >= 0.0
            && (self.count > 0 || self.sum == 0.0)
            && self.recent.iter().all(|&d| self.sum >= d);
        if !sum_ok {
            return bad(format!(
                "a sum of deltas of {} does not fit {} deltas seen",
                self.sum, self.count
            ));
        }
        // An EMA is a weighted mean of the deltas: within rounding of their largest, so
        // never above their sum.
        let ema_ok = match (self.rule, self.ema) {
            (Rule::Ema { .. }, Some(m)) => {
                self.count > 0 && m.is_finite() && m >= 0.0 && m <= self.sum * (1.0 + 1e-12)
            }
            (Rule::Ema { .. }, None) => self.count == 0,
            (_, ema) => ema.is_none(),
        };
        if !ema_ok {
            return bad(format!(
                "an EMA of {} does not fit the {} after {} deltas",
                self.ema
                    .map_or_else(|| "none".to_string(), |m| m.to_string()),
                self.rule.name(),
                self.count
            ));
        }
        let rng = match self.rule {
            Rule::Random { seed, .. } => seed.wrapping_add(SPLITMIX_STEP.wrapping_mul(self.count)),
            _ => 0,
        };
        if self.rng != rng {
            return bad(
                "the random baseline's generator is not its seed's after the draws made".into(),
            );
        }
        Ok(())
    }

    /// Whether the valid decisions `newest_first` (the newest decision a gate made from
    /// a δ first, then older ones) agree with this state: their deltas are the kept ones
    /// (extrema), and the newest one's threshold is what the state holds (`Σδ / count`
    /// for the mean, the EMA, the extrema of the kept deltas before it).
    pub(crate) fn agrees_with<'a>(
        &self,
        mut newest_first: impl Iterator<Item = &'a Decision>,
    ) -> bool {
        let Some(newest) = newest_first.next() else {
            return true;
        };
        let same = |a: Option<f64>, b: Option<f64>| a.map(f64::to_bits) == b.map(f64::to_bits);
        let t = &newest.thresholds;
        match self.rule {
            Rule::Mean => {
                let m = t.get(Threshold::Mean);
                m.is_none() || same(m, Some(self.sum / self.count as f64))
            }
            Rule::Ema { .. } => {
                let m = t.get(Threshold::Ema);
                m.is_none() || same(m, self.ema)
            }
            Rule::Extrema { .. } => {
                let kept_match = std::iter::once(newest)
                    .chain(newest_first)
                    .zip(self.recent.iter().rev())
                    .all(|(d, &k)| same(d.delta, Some(k)));
                let before = self.recent.iter().take(self.recent.len().saturating_sub(1));
                let (max, min) = before.fold((f64::NEG_INFINITY, f64::INFINITY), |(hi, lo), &d| {
                    (hi.max(d), lo.min(d))
                });
                let (t_max, t_min) = (t.get(Threshold::Max), t.get(Threshold::Min));
                kept_match
                    && (t_max.is_none() || (same(t_max, Some(max)) && same(t_min, Some(min))))
            }
            Rule::Always | Rule::Never | Rule::Periodic { .. } | Rule::Random { .. } => true,
            #[cfg(feature = "probe-rule")]
            Rule::Probe => {
                let m = t.get(Threshold::Probe);
                m.is_none() || same(m, Some(self.sum / self.count as f64 / 2.0))
            }
        }
    }

    /// Number of valid deltas seen.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// `Σ δ` of the valid deltas seen, in f64, left to right.
    pub(crate) fn sum(&self) -> f64 {
        self.sum
    }

    /// Adds a valid `delta` to the history and answers; `current` is the state of the
    /// window just closed (for [`Middle::Hold`]).
    pub fn answer(&mut self, delta: f64, current: State) -> Answer {
        self.count += 1;
        self.sum += delta;
        let answer = match self.rule {
            Rule::Mean => {
                let mean = self.sum / self.count as f64;
                above_or_below(
                    delta >= mean,
                    Thresholds::default().with(Threshold::Mean, mean),
                )
            }
            Rule::Ema { alpha } => {
                let m = match self.ema {
                    None => delta,
                    Some(m) => (1.0 - alpha) * m + alpha * delta,
                };
                self.ema = Some(m);
                above_or_below(delta >= m, Thresholds::default().with(Threshold::Ema, m))
            }
            Rule::Extrema {
                ties,
                history,
                middle,
                ..
            } => {
                if self.recent.len() == self.capacity {
                    self.recent.pop_front();
                }
                self.recent.push_back(delta);
                let needed = match history {
                    History::Reference => self.capacity,
                    History::Paper => 2,
                };
                if self.recent.len() < needed {
                    Answer {
                        raw: self.initial,
                        reason: Reason::InsufficientHistory,
                        thresholds: Thresholds::default(),
                    }
                } else {
                    let previous = self.recent.iter().take(self.recent.len() - 1);
                    let (max, min) = previous
                        .fold((f64::NEG_INFINITY, f64::INFINITY), |(hi, lo), &d| {
                            (hi.max(d), lo.min(d))
                        });
                    let thresholds = Thresholds::default()
                        .with(Threshold::Max, max)
                        .with(Threshold::Min, min);
                    let below = match ties {
                        Ties::Reference => delta < min,
                        Ties::Paper => delta <= min,
                    };
                    let (raw, reason) = if delta >= max {
                        (State::Pruned, Reason::Above)
                    } else if below {
                        (State::Full, Reason::Below)
                    } else {
                        match middle {
                            Middle::Hold => (current, Reason::MiddleHold),
                            Middle::Prune => (State::Pruned, Reason::MiddlePrune),
                        }
                    };
                    Answer {
                        raw,
                        reason,
                        thresholds,
                    }
                }
            }
            Rule::Always => baseline(State::Pruned),
            Rule::Never => baseline(State::Full),
            Rule::Periodic { on, off } => {
                let phase = self.answers % (u64::from(on) + u64::from(off));
                baseline(if phase < u64::from(on) {
                    State::Pruned
                } else {
                    State::Full
                })
            }
            Rule::Random { p, .. } => {
                let u = (splitmix64(&mut self.rng) >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
                baseline(if u < p { State::Pruned } else { State::Full })
            }
            #[cfg(feature = "probe-rule")]
            Rule::Probe => {
                let half = self.sum / self.count as f64 / 2.0;
                above_or_below(
                    delta >= half,
                    Thresholds::default().with(Threshold::Probe, half),
                )
            }
        };
        self.answers += 1;
        answer
    }
}

fn above_or_below(pruned: bool, thresholds: Thresholds) -> Answer {
    if pruned {
        Answer {
            raw: State::Pruned,
            reason: Reason::Above,
            thresholds,
        }
    } else {
        Answer {
            raw: State::Full,
            reason: Reason::Below,
            thresholds,
        }
    }
}

fn baseline(raw: State) -> Answer {
    Answer {
        raw,
        reason: Reason::Baseline,
        thresholds: Thresholds::default(),
    }
}

/// SplitMix64's increment: the generator's state after `n` draws is `seed + n·step`.
const SPLITMIX_STEP: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64: a small, well-mixed, reproducible generator.
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(SPLITMIX_STEP);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
