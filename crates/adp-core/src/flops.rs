//! The cost model of a pruned forward pass (SPEC §7).
//!
//! Per transformer layer over a sequence of `S` tokens (attention scores and values,
//! the four attention projections, a SwiGLU MLP):
//!
//! ```text
//! F(S) = 2·S²·D + 4·S·D² + 6·S·D·M
//! baseline forward  F_base = H·F(S)
//! pruned forward    F_ADP  = F_score + H·F(S'),   S' = S − L_vis + k
//! episode           T·(γ·F_ADP + (1 − γ)·F_base)   (γ: share of pruned forwards)
//! FLOPs ratio       F_base / (γ·F_ADP + (1 − γ)·F_base)
//! ```
//!
//! `F(S)` counts the projections as `4·S·D²`, as multi-head attention with
//! `N_h·d = D` has them; the head geometry only enters the scoring cost. The scoring
//! cost `F_score` depends on how the scores are computed ([`Scoring`]):
//!
//! - [`Scoring::Naive`] (the paper's count): both projections and every head's logits,
//!   `2·L_txt·D·N_h·d + 2·L_vis·D·N_kv·d + 2·L_txt·L_vis·N_h·d` (≈ 18.5 GFLOP for
//!   OpenVLA-OFT);
//! - [`Scoring::Factorised`] (query rebuilt every forward, as at a layer `l > 0`): the
//!   text norms and their sum `5·L_txt·D`, the two matrix–vector products
//!   `2·D·(N_h + N_kv)·d`, the head sums `N_h·d`, and the vision pass `4·L_vis·D`
//!   (dot product and sum of squares) (≈ 76 MFLOP);
//! - [`Scoring::Cached`] (query built once per instruction at layer 0): the vision
//!   pass alone, `4·L_vis·D` (≈ 8.4 MFLOP; SPEC's "about 4 MFLOP" counts the dot product
//!   only);
//! - [`Scoring::Free`]: the scores come for free (an upper bound on the saving).
//!
//! ```
//! use adp_core::flops::{ModelCost, Scoring};
//! use adp_core::select::Rounding;
//! let model = ModelCost::preset("openvla-oft-7b").expect("a preset");
//! let report = model.report(0.5, 0.44, Rounding::Official, Scoring::Naive)?;
//! assert_eq!((report.kept, report.sequence_len, report.pruned_sequence_len), (256, 606, 350));
//! assert!((report.flops_ratio - 1.23).abs() < 0.01); // the paper's figure at ρ = 0.5
//! # Ok::<(), adp_core::Error>(())
//! ```

use serde::{Deserialize, Serialize};
use strum::{Display, EnumString, IntoStaticStr, VariantArray};

use crate::error::{Error, Result};
use crate::score::Heads;
use crate::select::{Rounding, keep_count};

/// Names accepted by [`ModelCost::preset`].
pub const PRESET_NAMES: &[&str] = &["openvla-oft-7b"];

/// The token layout of one forward pass, in sequence order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceLayout {
    /// Beginning-of-sequence tokens.
    pub bos: usize,
    /// Vision tokens `L_vis` (all views), the ones ADP prunes.
    pub vision: usize,
    /// Proprioception tokens.
    pub proprio: usize,
    /// Text (instruction) tokens `L_txt`.
    pub text: usize,
    /// Action placeholder tokens.
    pub action: usize,
    /// Stop tokens.
    pub stop: usize,
}

impl SequenceLayout {
    /// The sequence length `S`.
    pub fn len(&self) -> usize {
        self.bos + self.vision + self.proprio + self.text + self.action + self.stop
    }

    /// Whether the sequence holds no token.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// How the scoring cost `F_score` is counted (see the module docs).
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
pub enum Scoring {
    /// The paper's count: projections and per-head `Q·Kᵀ`.
    #[default]
    Naive,
    /// The factorised form with the query rebuilt every forward.
    Factorised,
    /// The factorised form with the query cached per instruction (layer 0).
    Cached,
    /// No scoring cost.
    Free,
}

/// A model described for the cost model: a decoder-only transformer and its token
/// layout. Serde-friendly, so a CLI can take a preset by name or a JSON description.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCost {
    /// The model's name (a preset name for presets).
    pub name: String,
    /// Transformer layers `H`.
    pub layers: usize,
    /// Hidden size `D`.
    pub hidden: usize,
    /// MLP intermediate size `M`.
    pub intermediate: usize,
    /// Attention geometry of the scoring layer.
    pub heads: Heads,
    /// Tokens of one forward pass.
    pub sequence: SequenceLayout,
}

/// The cost of one configuration, for reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CostReport {
    /// The model's name.
    pub model: String,
    /// Keep ratio `ρ`.
    pub ratio: f64,
    /// Share `γ` of forwards that run pruned.
    pub pruned_share: f64,
    /// Vision tokens kept, `k`.
    pub kept: usize,
    /// Full sequence length `S`.
    pub sequence_len: usize,
    /// Pruned sequence length `S'`.
    pub pruned_sequence_len: usize,
    /// `F_base`, FLOPs of a full forward.
    pub base_flops: f64,
    /// `F_score`, FLOPs of scoring.
    pub score_flops: f64,
    /// `F_ADP`, FLOPs of a pruned forward including scoring.
    pub pruned_flops: f64,
    /// Mean FLOPs per forward over an episode, `γ·F_ADP + (1 − γ)·F_base`.
    pub mean_flops: f64,
    /// `F_base / mean_flops`, the paper's FLOPs-ratio (and "Speedup") column.
    pub flops_ratio: f64,
}

impl ModelCost {
    /// A preset by name (see [`PRESET_NAMES`]); `None` for an unknown name.
    ///
    /// `openvla-oft-7b`: Llama-2-7B (`H = 32`, `D = 4096`, `M = 11008`, 32 heads of
    /// 128), sequence BOS + 512 vision (two views of 256) + 1 proprio + 35 text + 56
    /// action placeholders + 1 stop = 606 tokens.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "openvla-oft-7b" => Some(Self {
                name: name.to_owned(),
                layers: 32,
                hidden: 4096,
                intermediate: 11008,
                heads: Heads::mha(32, 128),
                sequence: SequenceLayout {
                    bos: 1,
                    vision: 512,
                    proprio: 1,
                    text: 35,
                    action: 56,
                    stop: 1,
                },
            }),
            _ => None,
        }
    }

    /// The names [`ModelCost::preset`] knows.
    pub fn preset_names() -> &'static [&'static str] {
        PRESET_NAMES
    }

    /// `F(S)` of one layer over `seq` tokens.
    pub fn layer_flops(&self, seq: usize) -> f64 {
        let (s, d, m) = (seq as f64, self.hidden as f64, self.intermediate as f64);
        2.0 * s * s * d + 4.0 * s * d * d + 6.0 * s * d * m
    }

    /// `F_base = H·F(S)`, a forward pass over the full sequence.
    pub fn base_flops(&self) -> f64 {
        self.layers as f64 * self.layer_flops(self.sequence.len())
    }

    /// `F_score`, the cost of scoring the vision tokens once.
    pub fn score_flops(&self, scoring: Scoring) -> f64 {
        let d = self.hidden as f64;
        let (txt, vis) = (self.sequence.text as f64, self.sequence.vision as f64);
        let (q, kv) = (self.heads.q_dim() as f64, self.heads.kv_dim() as f64);
        match scoring {
            Scoring::Naive => 2.0 * txt * d * q + 2.0 * vis * d * kv + 2.0 * txt * vis * q,
            Scoring::Factorised => 5.0 * txt * d + 2.0 * d * (q + kv) + q + 4.0 * vis * d,
            Scoring::Cached => 4.0 * vis * d,
            Scoring::Free => 0.0,
        }
    }

    /// `S' = S − L_vis + k` for `kept` vision tokens (at most `L_vis`).
    pub fn pruned_sequence_len(&self, kept: usize) -> usize {
        self.sequence.len() - self.sequence.vision + kept.min(self.sequence.vision)
    }

    /// `F_ADP = F_score + H·F(S')`, a pruned forward keeping `kept` vision tokens.
    pub fn pruned_flops(&self, kept: usize, scoring: Scoring) -> f64 {
        self.score_flops(scoring)
            + self.layers as f64 * self.layer_flops(self.pruned_sequence_len(kept))
    }

    /// Vision tokens kept at keep ratio `ratio` ([`keep_count`] over `L_vis`).
    ///
    /// # Errors
    /// As [`keep_count`].
    pub fn kept_tokens(&self, ratio: f64, rounding: Rounding) -> Result<usize> {
        keep_count(ratio, self.sequence.vision, rounding)
    }

    /// FLOPs of an episode of `steps` forwards, a share `pruned_share` of them pruned
    /// to `kept` vision tokens: `T·(γ·F_ADP + (1 − γ)·F_base)`.
    ///
    /// # Errors
    /// [`Error::Value`] when `pruned_share` is not in `[0, 1]`.
    pub fn episode_flops(
        &self,
        steps: usize,
        pruned_share: f64,
        kept: usize,
        scoring: Scoring,
    ) -> Result<f64> {
        check_share(pruned_share)?;
        let mean = pruned_share * self.pruned_flops(kept, scoring)
            + (1.0 - pruned_share) * self.base_flops();
        Ok(steps as f64 * mean)
    }

    /// Everything about one configuration: keep ratio, pruned share, rounding of `k`,
    /// and scoring cost.
    ///
    /// # Errors
    /// As [`ModelCost::validate`], [`ModelCost::kept_tokens`] and
    /// [`ModelCost::episode_flops`].
    pub fn report(
        &self,
        ratio: f64,
        pruned_share: f64,
        rounding: Rounding,
        scoring: Scoring,
    ) -> Result<CostReport> {
        self.validate()?;
        let kept = self.kept_tokens(ratio, rounding)?;
        let base_flops = self.base_flops();
        let pruned_flops = self.pruned_flops(kept, scoring);
        let mean_flops = self.episode_flops(1, pruned_share, kept, scoring)?;
        Ok(CostReport {
            model: self.name.clone(),
            ratio,
            pruned_share,
            kept,
            sequence_len: self.sequence.len(),
            pruned_sequence_len: self.pruned_sequence_len(kept),
            base_flops,
            score_flops: self.score_flops(scoring),
            pruned_flops,
            mean_flops,
            flops_ratio: base_flops / mean_flops,
        })
    }
}

/// The largest count a model description may hold (layers, widths, tokens): far above
/// any real model, low enough that the sums and products of the cost model stay exact.
pub const MAX_COUNT: usize = 1 << 32;

impl ModelCost {
    /// Checks a model description (a user's dict or JSON): at least one layer, positive
    /// widths, a head geometry that holds (`kv_heads` divides `heads`, all positive), at
    /// least one vision token, and every count at most [`MAX_COUNT`].
    ///
    /// # Errors
    /// [`Error::Value`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let s = &self.sequence;
        let counts = [
            ("layers", self.layers, 1),
            ("hidden", self.hidden, 1),
            ("intermediate", self.intermediate, 1),
            ("sequence.vision", s.vision, 1),
            ("sequence.bos", s.bos, 0),
            ("sequence.proprio", s.proprio, 0),
            ("sequence.text", s.text, 0),
            ("sequence.action", s.action, 0),
            ("sequence.stop", s.stop, 0),
            ("heads.heads", self.heads.heads, 1),
            ("heads.kv_heads", self.heads.kv_heads, 1),
            ("heads.head_dim", self.heads.head_dim, 1),
        ];
        for (name, n, least) in counts {
            if n < least || n > MAX_COUNT {
                return Err(Error::Value {
                    name: "model",
                    message: format!("{name} must be in {least}..={MAX_COUNT}, got {n}"),
                });
            }
        }
        self.heads.validate()
    }
}

fn check_share(share: f64) -> Result<()> {
    if (0.0..=1.0).contains(&share) {
        Ok(())
    } else {
        Err(Error::Value {
            name: "pruned_share",
            message: format!("must lie in [0, 1], got {share}"),
        })
    }
}
