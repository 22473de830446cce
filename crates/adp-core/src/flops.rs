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
//! # Flow-matching VLAs: a prefix prefill and an action expert
//!
//! SmolVLA, π0 and π0.5 predict a chunk in two parts ([`ExpertCost`]): the VLM prefills
//! the prefix once (`S_p` tokens: the cameras' image tokens, the language tokens and
//! SmolVLA's state token), then an action expert of `H_e` layers runs `T` denoising
//! steps over `S_a` suffix tokens, each attending to the cached prefix. ADP drops image
//! tokens from the prefix, so both parts shrink:
//!
//! ```text
//! F_chunk(S_p) = H·F(S_p) + T·E(S_p)
//! E(S_p)       = H_self·G_self(S_p) + H_cross·G_cross(S_p)
//! G_self(S_p)  = 4·S_a·D_e·(q_e + kv_e) + 6·S_a·D_e·M_e + 4·S_a·(S_p + S_a)·q_e
//! G_cross(S_p) = 4·S_a·D_e·q_e + 4·S_p·kv_p·kv_e + 6·S_a·D_e·M_e + 4·S_a·S_p·q_e
//! ```
//!
//! `F` is SPEC §7's layer cost with the VLM's sizes; in an expert layer `q_e = N_h·d`
//! and `kv_e = N_kv·d` are its query and key widths (which differ from its width `D_e`:
//! π0's expert is 1024 wide with 8 heads of 256), so its four projections cost
//! `2·S_a·D_e·(2·q_e + 2·kv_e)`, its MLP `6·S_a·D_e·M_e`, and the suffix's scores and
//! values over the prefix and itself `4·S_a·(S_p + S_a)·q_e`. SmolVLA's cross-attention
//! layers (`H_cross`, every other one) attend to the prefix only, through keys and values
//! the expert projects from the VLM's cached ones (`kv_p` wide) at every step:
//! `2·2·S_p·kv_p·kv_e`, with no keys of the suffix. Pruned: `F_score + F_chunk(S_p')`
//! with `S_p' = S_p − L_vis + k`; the ratio and the episode follow as above with
//! `F_base = F_chunk(S_p)`. Not counted: the vision encoder, the embeddings and the
//! action projections (independent of `k`), π0.5's adaptive norms (per sample, not per
//! token).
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

use crate::error::{Error, Result};
use crate::score::Heads;
use crate::select::{Rounding, keep_count};

/// Names accepted by [`ModelCost::preset`].
pub const PRESET_NAMES: &[&str] = &["openvla-oft-7b", "smolvla", "pi0", "pi05"];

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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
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

/// The action expert of a flow-matching VLA (see the module docs): `layers` layers
/// (`cross_layers` of them SmolVLA's cross-attention layers) run `steps` denoising steps
/// over `tokens` suffix tokens, each attending to the prefix the VLM cached.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpertCost {
    /// Expert layers `H_e` (self- and cross-attention together).
    pub layers: usize,
    /// Of those, cross-attention layers `H_cross` (keys and values projected from the
    /// prefix cache each step; 0 for π0).
    pub cross_layers: usize,
    /// Hidden size `D_e`.
    pub hidden: usize,
    /// MLP intermediate size `M_e`.
    pub intermediate: usize,
    /// Attention geometry of an expert layer (`q_e = N_h·d`, `kv_e = N_kv·d`).
    pub heads: Heads,
    /// Width `kv_p` of the VLM's cached keys (and values) per token, which the
    /// cross-attention layers project.
    pub prefix_kv: usize,
    /// Suffix tokens `S_a` (the action chunk, and π0's state token).
    pub tokens: usize,
    /// Denoising steps `T`.
    pub steps: usize,
}

impl ExpertCost {
    /// `E(S_p)`, one denoising step of the expert over a prefix of `prefix` tokens.
    pub fn step_flops(&self, prefix: usize) -> f64 {
        let (sp, sa) = (prefix as f64, self.tokens as f64);
        let (d, m) = (self.hidden as f64, self.intermediate as f64);
        let (q, kv) = (self.heads.q_dim() as f64, self.heads.kv_dim() as f64);
        let mlp = 6.0 * sa * d * m;
        let own = 4.0 * sa * d * (q + kv) + mlp + 4.0 * sa * (sp + sa) * q;
        let cross =
            4.0 * sa * d * q + 4.0 * sp * self.prefix_kv as f64 * kv + mlp + 4.0 * sa * sp * q;
        let n_cross = self.cross_layers.min(self.layers);
        (self.layers - n_cross) as f64 * own + n_cross as f64 * cross
    }

    /// `T·E(S_p)`, every denoising step of one chunk.
    pub fn flops(&self, prefix: usize) -> f64 {
        self.steps as f64 * self.step_flops(prefix)
    }
}

/// A model described for the cost model: a decoder-only transformer and its token
/// layout, and for a flow-matching VLA its action expert. Serde-friendly, so a CLI can
/// take a preset by name or a JSON description (`expert` may be left out).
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
    /// Tokens of one forward pass (of a flow-matching VLA: its prefix).
    pub sequence: SequenceLayout,
    /// The action expert of a flow-matching VLA, whose denoising steps attend to the
    /// prefix (`None`: a model that decodes a chunk in one forward pass).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expert: Option<ExpertCost>,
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
    /// - `openvla-oft-7b`: Llama-2-7B (`H = 32`, `D = 4096`, `M = 11008`, 32 heads of
    ///   128), sequence BOS + 512 vision (two views of 256) + 1 proprio + 35 text + 56
    ///   action placeholders + 1 stop = 606 tokens.
    /// - `smolvla`: SmolVLM2-500M's text model cut to its first 16 layers (`D = 960`,
    ///   `M = 2560`, 15 heads of 64 over 5 key heads), prefix 2 cameras × 64 image tokens +
    ///   48 language tokens + 1 state token = 177; expert 16 layers (8 of them
    ///   cross-attention) 720 wide (`M_e = 2048`, 15 heads of 64 over 5), 50 action
    ///   tokens, 10 steps.
    /// - `pi0`: PaliGemma's Gemma-2B (`H = 18`, `D = 2048`, `M = 16384`, 8 heads of 256
    ///   over 1 key head), prefix 2 cameras × 256 image tokens + 48 language tokens =
    ///   560; expert Gemma-300M (18 layers, `D_e = 1024`, `M_e = 4096`, 8 heads of 256
    ///   over 1), 1 state + 50 action tokens, 10 steps.
    /// - `pi05`: π0's VLM and expert; the prompt holds up to 200 tokens (the
    ///   instruction and the discretised state), the suffix 50 action tokens.
    ///
    /// Two cameras, as LIBERO's (and the OpenVLA-OFT preset's) two views.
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
                expert: None,
            }),
            "smolvla" => Some(Self {
                name: name.to_owned(),
                layers: 16,
                hidden: 960,
                intermediate: 2560,
                heads: Heads::gqa(15, 5, 64),
                sequence: Self::prefix(2 * 64, 1, 48),
                expert: Some(ExpertCost {
                    layers: 16,
                    cross_layers: 8,
                    hidden: 720,
                    intermediate: 2048,
                    heads: Heads::gqa(15, 5, 64),
                    prefix_kv: 5 * 64,
                    tokens: 50,
                    steps: 10,
                }),
            }),
            "pi0" | "pi05" => {
                let pi05 = name == "pi05";
                Some(Self {
                    name: name.to_owned(),
                    layers: 18,
                    hidden: 2048,
                    intermediate: 16384,
                    heads: Heads::gqa(8, 1, 256),
                    sequence: Self::prefix(2 * 256, 0, if pi05 { 200 } else { 48 }),
                    expert: Some(ExpertCost {
                        layers: 18,
                        cross_layers: 0,
                        hidden: 1024,
                        intermediate: 4096,
                        heads: Heads::gqa(8, 1, 256),
                        prefix_kv: 256,
                        tokens: if pi05 { 50 } else { 51 },
                        steps: 10,
                    }),
                })
            }
            _ => None,
        }
    }

    /// A flow-matching VLA's prefix: image tokens, state tokens, language tokens.
    fn prefix(vision: usize, proprio: usize, text: usize) -> SequenceLayout {
        SequenceLayout {
            bos: 0,
            vision,
            proprio,
            text,
            action: 0,
            stop: 0,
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

    /// The cost of one chunk over a sequence (prefix) of `seq` tokens: `H·F(S)`, plus
    /// the expert's `T·E(S)` for a flow-matching VLA.
    pub fn chunk_flops(&self, seq: usize) -> f64 {
        let expert = self.expert.as_ref().map_or(0.0, |e| e.flops(seq));
        self.layers as f64 * self.layer_flops(seq) + expert
    }

    /// `F_base = H·F(S)` (and `+ T·E(S)`), a forward pass over the full sequence.
    pub fn base_flops(&self) -> f64 {
        self.chunk_flops(self.sequence.len())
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

    /// `F_ADP = F_score + H·F(S')` (and `+ T·E(S')`), a pruned forward keeping `kept`
    /// vision tokens.
    pub fn pruned_flops(&self, kept: usize, scoring: Scoring) -> f64 {
        self.score_flops(scoring) + self.chunk_flops(self.pruned_sequence_len(kept))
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
    /// least one vision token, and every count at most [`MAX_COUNT`]; for an expert the
    /// same, at least one step and suffix token, and no more cross-attention layers than
    /// layers.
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
        let mut counts = counts.to_vec();
        if let Some(e) = &self.expert {
            counts.extend([
                ("expert.layers", e.layers, 1),
                ("expert.cross_layers", e.cross_layers, 0),
                ("expert.hidden", e.hidden, 1),
                ("expert.intermediate", e.intermediate, 1),
                ("expert.prefix_kv", e.prefix_kv, 1),
                ("expert.tokens", e.tokens, 1),
                ("expert.steps", e.steps, 1),
                ("expert.heads.heads", e.heads.heads, 1),
                ("expert.heads.kv_heads", e.heads.kv_heads, 1),
                ("expert.heads.head_dim", e.heads.head_dim, 1),
            ]);
        }
        for (name, n, least) in counts {
            if n < least || n > MAX_COUNT {
                return Err(Error::Value {
                    name: "model",
                    message: format!("{name} must be in {least}..={MAX_COUNT}, got {n}"),
                });
            }
        }
        if let Some(e) = &self.expert {
            if e.cross_layers > e.layers {
                return Err(Error::Value {
                    name: "model",
                    message: format!(
                        "expert.cross_layers ({}) must be at most expert.layers ({})",
                        e.cross_layers, e.layers
                    ),
                });
            }
            e.heads.validate()?;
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
