//! Selecting the vision tokens to keep (SPEC §6).
//!
//! Given scores `Φ` over `L` vision tokens laid out as `C` views (cameras) of sizes
//! `n_1 … n_C`, view weights `α` (the reference's `qk_keep_split`) and a keep ratio `ρ`:
//!
//! 1. **total** `k` ([`keep_count`]): the reference keeps `max(1, round(ρ·L))` with
//!    Python's round-half-to-even on the double `ρ·L` ([`Rounding::Official`]); the
//!    paper keeps `⌊ρ·L⌋` ([`Rounding::Paper`]).
//! 2. **per view** ([`view_quotas`]): with `p_c = α_c / Σα`, the reference takes
//!    `k_c = max(1, round(k·p_c))`, then repairs the sum by stepping through the views in
//!    descending weight (stable), adding 1 to a view, or removing 1 from a view above 1,
//!    until `Σ k_c = k`, and finally clips `k_c` to `n_c`; the paper takes `⌊p_c·k⌋`
//!    (clipped to `n_c`). With two weights and more than two views, the first weight goes
//!    to view 1 and the second is shared equally by the others. Without weights all
//!    views weigh the same.
//! 3. **top-k inside each view**: larger score first, equal scores keep the lower index;
//!    an O(n) selection (`select_nth_unstable`) on keys that order `(score desc,
//!    index asc)` totally, then a sort of the kept ones only.
//! 4. **output**: kept indices into the full vision sequence, ascending
//!    ([`Order::Position`]), or by descending score ([`Order::Score`], the order the
//!    reference's single-view path returns).
//!
//! Batches ([`select_batch`]) give every sample its own selection, in parallel, or
//! with [`BatchMode::Mean`] one selection from the scores averaged over the batch, as
//! the reference does.
//!
//! After clipping, the kept total can fall short of `k` when a view is smaller than its
//! quota (as in the reference); with paper rounding the floors can too. Neither
//! redistributes.
//!
//! ```
//! use adp_core::select::{SelectConfig, select};
//! let config = SelectConfig { ratio: 0.5, views: Some(vec![4, 4]), split: Some(vec![0.25, 0.75]), ..Default::default() };
//! let scores = [0.1, 0.9, 0.3, 0.2, /* wrist */ 0.5, 0.4, 0.8, 0.7];
//! // k = 4; quotas 1 and 3: the best of the first view, the three best of the second.
//! assert_eq!(select(&scores, &config)?, vec![1, 4, 6, 7]);
//! # Ok::<(), adp_core::Error>(())
//! ```

use std::ops::Range;

use rayon::prelude::*;
use serde::{Deserialize, Deserializer, Serialize};
use strum::{Display, EnumString, IntoStaticStr, VariantArray};

use crate::error::{Error, Result};

/// How the total `k = ρ·L` is rounded (SPEC §6).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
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
#[serde(rename_all = "lowercase")]
#[strum(serialize_all = "lowercase")]
pub enum Rounding {
    /// The reference code: `max(1, round_half_even(ρ·L))` for the total and
    /// `max(1, round_half_even(k·p_c))` per view, then the repair loop.
    #[default]
    Official,
    /// The paper: `⌊ρ·L⌋` for the total and `⌊p_c·k⌋` per view.
    Paper,
}

/// The order of the kept indices.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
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
#[serde(rename_all = "lowercase")]
#[strum(serialize_all = "lowercase")]
pub enum Order {
    /// Ascending token index (the token order of the sequence).
    #[default]
    Position,
    /// Descending score, equal scores by ascending index, over all views together (the
    /// order the reference's single-view path returns).
    Score,
}

/// How a batch of score rows is selected.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BatchMode {
    /// Every sample gets its own selection.
    #[default]
    Sample,
    /// One selection from the scores averaged over the batch, shared by every sample
    /// (the reference's behaviour).
    Mean,
}

/// Everything a selection needs besides the scores.
///
/// Serde names and values: `ratio` (default 0.75, the reference's `qk_keep_ratio`
/// default), `rounding` (`"official"` | `"paper"`), `order` (`"position"` | `"score"`),
/// `split` (view weights, a list `[0.4, 0.6]` or the string `"0.4:0.6"`), `views` (view
/// sizes, summing to the number of vision tokens; absent: one view), `batch`
/// (`"sample"` | `"mean"`).
///
/// ```
/// use adp_core::select::{Order, Rounding, SelectConfig};
/// let config: SelectConfig = serde_json::from_str(
///     r#"{"ratio": 0.5, "split": "0.4:0.6", "views": [256, 256], "rounding": "paper"}"#,
/// )?;
/// assert_eq!(config.split, Some(vec![0.4, 0.6]));
/// assert_eq!((config.rounding, config.order), (Rounding::Paper, Order::Position));
/// # Ok::<(), serde_json::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectConfig {
    /// Keep ratio `ρ ∈ (0, 1]`.
    pub ratio: f64,
    /// Rounding of the total and of the per-view quotas.
    pub rounding: Rounding,
    /// Order of the kept indices.
    pub order: Order,
    /// View weights `α` (non-negative, not all zero): one per view, or two for more
    /// than two views (first view, then the rest equally). `None`: equal weights.
    #[serde(
        deserialize_with = "deserialize_split",
        skip_serializing_if = "Option::is_none"
    )]
    pub split: Option<Vec<f64>>,
    /// View sizes `n_c`, in sequence order. `None`: one view of all tokens.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub views: Option<Vec<usize>>,
    /// How [`select_batch`] treats a batch.
    pub batch: BatchMode,
}

impl Default for SelectConfig {
    fn default() -> Self {
        Self {
            ratio: 0.75,
            rounding: Rounding::Official,
            order: Order::Position,
            split: None,
            views: None,
            batch: BatchMode::Sample,
        }
    }
}

impl SelectConfig {
    /// A configuration keeping `ratio` of one view, reference rounding, token order.
    pub fn with_ratio(ratio: f64) -> Self {
        Self {
            ratio,
            ..Self::default()
        }
    }

    /// Computes the quotas for `len` vision tokens once: a [`Plan`] to apply to every
    /// step of the same shape.
    ///
    /// # Errors
    /// As [`keep_count`] and [`view_quotas`]; [`Error::Shape`] when the views do not sum
    /// to `len`.
    pub fn plan(&self, len: usize) -> Result<Plan> {
        Plan::new(self, len)
    }
}

/// Parses view weights written the reference's way, `"0.4:0.6"` (also accepts `,`).
///
/// # Errors
/// [`Error::Config`] when a part is not a number.
///
/// ```
/// assert_eq!(adp_core::select::parse_split("0.4:0.6")?, vec![0.4, 0.6]);
/// # Ok::<(), adp_core::Error>(())
/// ```
pub fn parse_split(text: &str) -> Result<Vec<f64>> {
    text.split([':', ','])
        .map(|part| {
            part.trim().parse::<f64>().map_err(|e| {
                Error::Config(format!(
                    "split: cannot read {} in {}: {e}",
                    crate::error::brief(&format!("{part:?}")),
                    crate::error::brief(&format!("{text:?}"))
                ))
            })
        })
        .collect()
}

fn deserialize_split<'de, D: Deserializer<'de>>(
    deserializer: D,
) -> Result<Option<Vec<f64>>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Split {
        List(Vec<f64>),
        Text(String),
    }
    match Option::<Split>::deserialize(deserializer)? {
        None => Ok(None),
        Some(Split::List(list)) => Ok(Some(list)),
        Some(Split::Text(text)) => parse_split(&text)
            .map(Some)
            .map_err(serde::de::Error::custom),
    }
}

/// The total number of tokens to keep, `k` (SPEC §6).
///
/// `ρ·L` is the double product, as Python computes `ratio * L`; official rounding is
/// `max(1, round_half_even(ρ·L))`, paper rounding `⌊ρ·L⌋`.
///
/// # Errors
/// [`Error::Value`] when `ratio` is not in `(0, 1]`, when `len` is 0, or when paper
/// rounding keeps no token (`⌊ρ·L⌋ = 0`).
///
/// ```
/// use adp_core::select::{Rounding, keep_count};
/// assert_eq!(keep_count(0.5, 5, Rounding::Official)?, 2); // 2.5 rounds to even
/// assert_eq!(keep_count(0.5, 7, Rounding::Official)?, 4); // 3.5 rounds to even
/// assert_eq!(keep_count(0.7, 5, Rounding::Paper)?, 3);
/// # Ok::<(), adp_core::Error>(())
/// ```
pub fn keep_count(ratio: f64, len: usize, rounding: Rounding) -> Result<usize> {
    check_ratio(ratio)?;
    if len == 0 {
        return Err(Error::Value {
            name: "scores",
            message: "no vision tokens to select from".into(),
        });
    }
    if ratio == 1.0 {
        // ρ = 1 keeps every token at every size (`len as f64` rounds above 2⁵³).
        return Ok(len);
    }
    let product = ratio * len as f64;
    let k = match rounding {
        Rounding::Official => (product.round_ties_even() as usize).max(1),
        Rounding::Paper => product.floor() as usize,
    };
    if k == 0 {
        return Err(Error::Value {
            name: "ratio",
            message: format!("keeps no token of {len} under paper rounding (⌊{ratio}·{len}⌋ = 0)"),
        });
    }
    Ok(k.min(len))
}

/// The per-view quotas `k_c` for a total `k` over views of sizes `views`, with view
/// weights `split` (SPEC §6; see the module docs for the rules).
///
/// # Errors
/// [`Error::Value`] for an empty view list, a view of size 0, weights that are negative,
/// non-finite or all zero, a weight count that fits neither one per view nor two, and
/// a configuration the reference's repair loop cannot settle (`k` below the number of
/// views under official rounding; the reference would loop forever). Any `k` returns
/// promptly: the repair counts in 128 bits, so quotas near `usize::MAX` cannot overflow
/// their sum into a loop of `2⁶⁴` steps.
///
/// ```
/// use adp_core::select::{Rounding, view_quotas};
/// assert_eq!(view_quotas(205, &[256, 256], Some(&[0.4, 0.6]), Rounding::Official)?, vec![82, 123]);
/// // two weights, three views: 0.5 for the first, 0.25 for each of the others;
/// // round(5.0), round(2.5), round(2.5) = 5, 2, 2, and the repair adds 1 to the heaviest view
/// assert_eq!(view_quotas(10, &[8, 8, 8], Some(&[0.5, 0.5]), Rounding::Official)?, vec![6, 2, 2]);
/// # Ok::<(), adp_core::Error>(())
/// ```
pub fn view_quotas(
    k: usize,
    views: &[usize],
    split: Option<&[f64]>,
    rounding: Rounding,
) -> Result<Vec<usize>> {
    if views.is_empty() {
        return Err(Error::Value {
            name: "views",
            message: "at least one view is needed".into(),
        });
    }
    if let Some(c) = views.iter().position(|&n| n == 0) {
        return Err(Error::Value {
            name: "views",
            message: format!("view {c} holds no token"),
        });
    }
    let shares = shares(views.len(), split)?;
    let mut quotas: Vec<usize> = match rounding {
        Rounding::Official => {
            let mut quotas: Vec<usize> = shares
                .iter()
                .map(|&p| ((k as f64 * p).round_ties_even() as usize).max(1))
                .collect();
            repair(&mut quotas, k, &shares)?;
            quotas
        }
        Rounding::Paper => {
            let mut quotas: Vec<usize> = shares
                .iter()
                .map(|&p| (p * k as f64).floor() as usize)
                .collect();
            cap(&mut quotas, k, &shares);
            quotas
        }
    };
    for (q, &n) in quotas.iter_mut().zip(views) {
        *q = (*q).min(n);
    }
    Ok(quotas)
}

/// `p_c = α_c / Σα` (left-to-right sum, as Python's `sum`).
fn shares(views: usize, split: Option<&[f64]>) -> Result<Vec<f64>> {
    let weights: Vec<f64> = match split {
        None => vec![1.0; views],
        Some(split) if split.len() == views => split.to_vec(),
        Some(&[first, rest]) if views > 2 => {
            let each = rest / (views - 1) as f64;
            std::iter::once(first)
                .chain(std::iter::repeat_n(each, views - 1))
                .collect()
        }
        Some(split) => {
            return Err(Error::Value {
                name: "split",
                message: format!(
                    "{} weights for {views} views (give one per view, or two)",
                    split.len()
                ),
            });
        }
    };
    if let Some(w) = weights.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
        return Err(Error::Value {
            name: "split",
            message: format!("weights must be finite and non-negative, got {w}"),
        });
    }
    let total: f64 = weights.iter().sum();
    if total <= 0.0 || !total.is_finite() {
        return Err(Error::Value {
            name: "split",
            message: format!("weights sum to {total}"),
        });
    }
    Ok(weights.iter().map(|&w| w / total).collect())
}

/// Floors of `p_c·k` never sum above `k` in exact arithmetic, but in floats they can
/// once `k` nears 2⁵³ (`k as f64` rounds up, and so may each product): the excess is
/// taken back one token at a time from the views in descending weight, so that
/// `Σ k_c ≤ k` at every `k`. Below 2⁵² nothing changes.
fn cap(quotas: &mut [usize], k: usize, shares: &[f64]) {
    let mut order: Vec<usize> = (0..shares.len()).collect();
    order.sort_by(|&a, &b| shares[b].total_cmp(&shares[a]));
    let mut sum: u128 = quotas.iter().map(|&q| q as u128).sum();
    let k = k as u128;
    let mut step = 0;
    while sum > k {
        let c = order[step % order.len()];
        step += 1;
        if quotas[c] > 0 {
            quotas[c] -= 1;
            sum -= 1;
        }
    }
}

/// The reference's repair loop, bounded: one full pass over the views without a change
/// means it would never finish.
fn repair(quotas: &mut [usize], k: usize, shares: &[f64]) -> Result<()> {
    let mut order: Vec<usize> = (0..shares.len()).collect();
    order.sort_by(|&a, &b| shares[b].total_cmp(&shares[a])); // stable: ties keep view order
    // u128: Σ quotas may exceed usize::MAX when k is close to it.
    let mut sum: u128 = quotas.iter().map(|&q| q as u128).sum();
    let k = k as u128;
    let mut idle = 0;
    let mut step = 0;
    while sum != k {
        let c = order[step % order.len()];
        step += 1;
        if sum < k {
            quotas[c] += 1;
            sum += 1;
            idle = 0;
        } else if quotas[c] > 1 {
            quotas[c] -= 1;
            sum -= 1;
            idle = 0;
        } else {
            idle += 1;
            if idle >= order.len() {
                return Err(Error::Value {
                    name: "ratio",
                    message: format!(
                        "keeps {k} tokens, fewer than the {} views that keep at least one each",
                        order.len()
                    ),
                });
            }
        }
    }
    Ok(())
}

/// A selection with its quotas computed: apply it to every step of the same shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Plan {
    len: usize,
    views: Vec<Range<usize>>,
    quotas: Vec<usize>,
    order: Order,
    batch: BatchMode,
}

impl Plan {
    /// The plan of `config` for `len` vision tokens.
    ///
    /// # Errors
    /// As [`SelectConfig::plan`].
    pub fn new(config: &SelectConfig, len: usize) -> Result<Self> {
        if u32::try_from(len).is_err() {
            return Err(Error::Shape {
                name: "scores",
                expected: format!("at most {} tokens", u32::MAX),
                got: format!("{len}"),
            });
        }
        let sizes = match &config.views {
            Some(views) => {
                let total = views.iter().try_fold(0_usize, |acc, &n| acc.checked_add(n));
                if total != Some(len) {
                    return Err(Error::Shape {
                        name: "views",
                        expected: format!("view sizes summing to the {len} vision tokens"),
                        got: format!("{views:?}"),
                    });
                }
                views.clone()
            }
            None => vec![len],
        };
        let k = keep_count(config.ratio, len, config.rounding)?;
        let quotas = view_quotas(k, &sizes, config.split.as_deref(), config.rounding)?;
        let mut start = 0;
        let views = sizes
            .iter()
            .map(|&n| {
                start += n;
                start - n..start
            })
            .collect();
        Ok(Self {
            len,
            views,
            quotas,
            order: config.order,
            batch: config.batch,
        })
    }

    /// Number of vision tokens a score row must hold.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the plan is for zero tokens (never: [`Plan::new`] rejects that).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Tokens kept per view, `k_c` after clipping.
    pub fn quotas(&self) -> &[usize] {
        &self.quotas
    }

    /// Tokens kept in all, `Σ k_c`.
    pub fn kept(&self) -> usize {
        self.quotas.iter().sum()
    }

    /// The index range of every view in the vision sequence.
    pub fn views(&self) -> &[Range<usize>] {
        &self.views
    }

    /// Selects from one row of `len` scores: the kept indices, in the plan's order.
    ///
    /// # Errors
    /// [`Error::Shape`] when `scores` is not `len` long, [`Error::Value`] for a NaN score.
    ///
    /// ```
    /// use adp_core::select::SelectConfig;
    /// let plan = SelectConfig::with_ratio(0.5).plan(4)?;
    /// assert_eq!(plan.select(&[0.3, 0.1, 0.3, 0.9])?, vec![0, 3]); // tie: lower index
    /// # Ok::<(), adp_core::Error>(())
    /// ```
    pub fn select(&self, scores: &[f32]) -> Result<Vec<usize>> {
        if scores.len() != self.len {
            return Err(Error::Shape {
                name: "scores",
                expected: format!("{} scores", self.len),
                got: format!("{}", scores.len()),
            });
        }
        check_no_nan(scores, 0)?;
        let mut keys = Vec::with_capacity(self.len);
        let mut kept = Vec::with_capacity(self.kept());
        for (range, &quota) in self.views.iter().zip(&self.quotas) {
            if quota == 0 {
                continue;
            }
            keys.clear();
            keys.extend(
                scores[range.clone()]
                    .iter()
                    .zip(range.clone())
                    .map(|(&s, i)| key(s, i)),
            );
            if quota < keys.len() {
                keys.select_nth_unstable(quota - 1);
                keys.truncate(quota);
            }
            kept.extend_from_slice(&keys);
        }
        match self.order {
            Order::Position => {
                let mut indices: Vec<usize> = kept.iter().map(|&k| index_of(k)).collect();
                indices.sort_unstable();
                Ok(indices)
            }
            Order::Score => {
                kept.sort_unstable();
                Ok(kept.iter().map(|&k| index_of(k)).collect())
            }
        }
    }

    /// Selects from `batch` rows of `len` scores (row-major): one selection per sample,
    /// in parallel, or with [`BatchMode::Mean`] the selection of the mean row, repeated.
    ///
    /// # Errors
    /// [`Error::Shape`] when `scores` is not `batch × len`, [`Error::Value`] for a NaN
    /// score (the message names the sample).
    pub fn select_batch(&self, scores: &[f32], batch: usize) -> Result<Vec<Vec<usize>>> {
        if batch.checked_mul(self.len) != Some(scores.len()) {
            return Err(Error::Shape {
                name: "scores",
                expected: format!("{batch} × {} scores", self.len),
                got: format!("{}", scores.len()),
            });
        }
        match self.batch {
            BatchMode::Sample => {
                for (b, row) in scores.chunks_exact(self.len).enumerate() {
                    check_no_nan(row, b)?;
                }
                if batch >= 4 {
                    scores
                        .par_chunks_exact(self.len)
                        .map(|row| self.select(row))
                        .collect()
                } else {
                    scores
                        .chunks_exact(self.len)
                        .map(|row| self.select(row))
                        .collect()
                }
            }
            BatchMode::Mean => {
                let kept = self.select_mean(scores, batch)?;
                Ok(vec![kept; batch])
            }
        }
    }

    /// The reference's batch selection: one selection from the scores averaged over the
    /// `batch` rows (mean in `f64`, rounded to `f32`).
    ///
    /// # Errors
    /// [`Error::Shape`] when `scores` is not `batch × len` or `batch` is 0,
    /// [`Error::Value`] for a NaN score.
    pub fn select_mean(&self, scores: &[f32], batch: usize) -> Result<Vec<usize>> {
        if batch == 0 || batch.checked_mul(self.len) != Some(scores.len()) {
            return Err(Error::Shape {
                name: "scores",
                expected: format!("{batch} × {} scores, at least one row", self.len),
                got: format!("{}", scores.len()),
            });
        }
        for (b, row) in scores.chunks_exact(self.len).enumerate() {
            check_no_nan(row, b)?;
        }
        let mut sum = vec![0.0_f64; self.len];
        for row in scores.chunks_exact(self.len) {
            for (s, &x) in sum.iter_mut().zip(row) {
                *s += f64::from(x);
            }
        }
        let mean: Vec<f32> = sum.iter().map(|&s| (s / batch as f64) as f32).collect();
        self.select(&mean)
    }
}

/// Selects the tokens to keep from one row of scores (SPEC §6).
///
/// # Errors
/// As [`SelectConfig::plan`] and [`Plan::select`].
///
/// ```
/// use adp_core::select::{Order, SelectConfig, select};
/// let scores = [0.2, 0.8, 0.5, 0.9, 0.1];
/// assert_eq!(select(&scores, &SelectConfig::with_ratio(0.6))?, vec![1, 2, 3]);
/// let by_score = SelectConfig { order: Order::Score, ..SelectConfig::with_ratio(0.6) };
/// assert_eq!(select(&scores, &by_score)?, vec![3, 1, 2]);
/// # Ok::<(), adp_core::Error>(())
/// ```
pub fn select(scores: &[f32], config: &SelectConfig) -> Result<Vec<usize>> {
    config.plan(scores.len())?.select(scores)
}

/// Selects from `batch` rows of scores (row-major `batch × L`), per sample or from the
/// batch mean as `config.batch` says (SPEC §6).
///
/// # Errors
/// As [`SelectConfig::plan`] and [`Plan::select_batch`]; [`Error::Shape`] when `batch`
/// is 0 or does not divide the number of scores.
///
/// ```
/// use adp_core::select::{BatchMode, SelectConfig, select_batch};
/// let scores = [0.9, 0.1, 0.0, /* second sample */ 0.0, 0.2, 0.3];
/// let config = SelectConfig::with_ratio(0.34);
/// assert_eq!(select_batch(&scores, 2, &config)?, vec![vec![0], vec![2]]);
/// let mean = SelectConfig { batch: BatchMode::Mean, ..config };
/// assert_eq!(select_batch(&scores, 2, &mean)?, vec![vec![0], vec![0]]);
/// # Ok::<(), adp_core::Error>(())
/// ```
pub fn select_batch(
    scores: &[f32],
    batch: usize,
    config: &SelectConfig,
) -> Result<Vec<Vec<usize>>> {
    if batch == 0 || scores.len() % batch != 0 {
        return Err(Error::Shape {
            name: "scores",
            expected: format!("a multiple of the batch size {batch} (at least one row)"),
            got: format!("{} scores", scores.len()),
        });
    }
    config
        .plan(scores.len() / batch)?
        .select_batch(scores, batch)
}

fn check_ratio(ratio: f64) -> Result<()> {
    if ratio > 0.0 && ratio <= 1.0 {
        Ok(())
    } else {
        Err(Error::Value {
            name: "ratio",
            message: format!("must lie in (0, 1], got {ratio}"),
        })
    }
}

fn check_no_nan(scores: &[f32], sample: usize) -> Result<()> {
    match scores.iter().position(|s| s.is_nan()) {
        None => Ok(()),
        Some(i) => Err(Error::Value {
            name: "scores",
            message: format!("NaN score at index {i} of sample {sample}"),
        }),
    }
}

/// A key whose ascending order is `(score descending, index ascending)`: the high half
/// maps the score's bits monotonically (with `-0.0` folded onto `0.0`), inverted; the low
/// half is the index. NaN is excluded beforehand.
#[inline]
fn key(score: f32, index: usize) -> u64 {
    let bits = (score + 0.0).to_bits();
    let ascending = if bits >> 31 == 1 {
        !bits
    } else {
        bits | 0x8000_0000
    };
    (u64::from(!ascending) << 32) | index as u64
}

#[inline]
fn index_of(key: u64) -> usize {
    (key & 0xffff_ffff) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_order_scores_descending_then_index() {
        let values = [
            f32::NEG_INFINITY,
            -3.0,
            -0.0,
            0.0,
            1e-30,
            2.0,
            f32::INFINITY,
        ];
        for (a, &x) in values.iter().enumerate() {
            for (b, &y) in values.iter().enumerate() {
                let want = y.partial_cmp(&x).expect("not NaN").then(a.cmp(&b));
                assert_eq!(key(x, a).cmp(&key(y, b)), want, "{x} {y}");
            }
        }
    }
}
