//! Scoring vision tokens by text-to-vision attention (SPEC §5).
//!
//! # The score
//!
//! At one layer of the language model (layer 0 by default) every text token `t`
//! attends to every vision token `v`. ADP ranks vision tokens by the mean raw
//! attention logit they receive over all query heads and all text tokens:
//!
//! ```text
//! Φ(v) = 1/(N_h·L_txt) · Σ_h Σ_t (q_{t,h} · k_{v,g(h)}) / √d
//! q_t = n(x_t)·W_Qᵀ + b_Q        k_v = n(x_v)·W_Kᵀ + b_K
//! n(x) = x / sqrt(mean(x²) + ε) ⊙ γ      (the layer's input RMSNorm)
//! ```
//!
//! with `N_h` query heads of width `d`, `N_kv` key heads, and query head `h` reading key
//! head `g(h) = h / (N_h/N_kv)` (multi-head attention when `N_kv = N_h`, grouped-query
//! when `N_kv < N_h`, multi-query when `N_kv = 1`). Weights are in PyTorch `Linear`
//! layout (`out × in`, row-major), all arrays are row-major `f32` slices, one token
//! per row.
//!
//! # The factorisation
//!
//! `Φ` is linear in `q` and in `k`, so the sums move inside:
//!
//! ```text
//! s   = Σ_t n(x_t)                         (D)
//! q̄   = W_Q·s + L_txt·b_Q                  (N_h·d)
//! u_g = Σ_{h : g(h) = g} q̄_h                (N_kv·d, query heads summed per key head)
//! w   = W_Kᵀ·u                             (D)
//! Φ(v) = c·(n(x_v)·w + u·b_K),   c = 1/(N_h·L_txt·√d)
//!      = c·((x_v ⊙ γ)·w) / sqrt(mean(x_v²) + ε) + c·u·b_K
//! ```
//!
//! Two matrix–vector products replace two matrix products (about 70 MFLOP instead of
//! about 18 GFLOP at OpenVLA-OFT shapes). At layer 0 the text states are the prompt's
//! embeddings, fixed for an episode, so the [`Query`] `(γ ⊙ w, c, c·u·b_K)` is built once
//! per instruction ([`Query::build`]) and each step costs one fused pass over the vision
//! states ([`Query::score`]): the RMSNorm and the dot product of a token are computed
//! together while its row streams through the cache once. At a layer `l > 0` the text
//! states depend on the vision tokens before them and the query must be rebuilt each
//! step.
//!
//! The factorisation is exact (up to floating-point rounding) because the score is the
//! raw logit: there is **no softmax** over vision tokens and **no rotary embedding**
//! between the projection and the score, which is how the reference implementation
//! scores. A score taken after RoPE or after a softmax is not linear in `q` and does
//! not factorise; it is not what ADP computes.
//!
//! # Entry points
//!
//! - scores given: pass them to [`crate::select`];
//! - projections given: [`score_projections`] (`Q` of the text, `K` of the vision tokens);
//! - hidden states and one layer's weights given: [`Query::build`] then [`Query::score`],
//!   or [`score_hidden`] for both in one call.
//!
//! [`naive`] computes the same scores the direct way (per-head `Q·Kᵀ`, then the mean);
//! it is the reference the fast paths are tested and benchmarked against.
//!
//! # Numerics
//!
//! Inputs and outputs are `f32`. The matrix–vector products `W_Q·s` and `W_Kᵀ·u` run in
//! faer (SIMD, threaded over the rayon pool for large weights) and accumulate in `f32`:
//! each output element is one length-`D` (or `N_kv·d`) dot product of well-scaled
//! values. Where cancellation matters, the sums are `f64`: the sum of squares of every
//! RMSNorm, the sum of normalised text states `s`, the sum of query heads `u`, the bias
//! term `u·b_K`, and every token's final dot product. The streaming passes keep `f32`
//! lanes only over short runs and fold them into `f64`: a token's dot product and sum
//! of squares over blocks of 1024 floats, the sum of text projections in
//! [`score_projections`] over groups of 16 tokens. On random inputs at OpenVLA-OFT
//! shapes the factorised scores agree with the naive ones to about `1e-6` of the
//! largest score (the tests require `1e-5`).
//!
//! Non-finite inputs are not checked here (the check would cost a second pass); they
//! give non-finite scores, which [`crate::select`] rejects.

mod kernel;
pub mod naive;

use std::sync::Arc;

use faer::linalg::matmul::matmul;
use faer::{Accum, ColMut, ColRef, MatRef, Par};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The attention geometry of one layer: `heads` query heads and `kv_heads` key heads,
/// each `head_dim` wide.
///
/// `heads` must be a multiple of `kv_heads`; query head `h` reads key head
/// `h / (heads / kv_heads)` (SPEC §5). The entry points check this and report an
/// [`Error::Value`] otherwise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Heads {
    /// Query heads `N_h`.
    pub heads: usize,
    /// Key (and value) heads `N_kv`, `1 ≤ N_kv ≤ N_h`, dividing `N_h`.
    pub kv_heads: usize,
    /// Width `d` of one head.
    pub head_dim: usize,
}

impl Heads {
    /// Multi-head attention: as many key heads as query heads.
    pub const fn mha(heads: usize, head_dim: usize) -> Self {
        Self {
            heads,
            kv_heads: heads,
            head_dim,
        }
    }

    /// Grouped-query attention (`kv_heads < heads`; `kv_heads = 1` is multi-query).
    pub const fn gqa(heads: usize, kv_heads: usize, head_dim: usize) -> Self {
        Self {
            heads,
            kv_heads,
            head_dim,
        }
    }

    /// Checks that every count is positive and `kv_heads` divides `heads`.
    pub fn validate(&self) -> Result<()> {
        if self.heads == 0 || self.kv_heads == 0 || self.head_dim == 0 {
            return Err(Error::Value {
                name: "heads",
                message: format!("head counts and width must be positive, got {self:?}"),
            });
        }
        if self.kv_heads > self.heads || self.heads % self.kv_heads != 0 {
            return Err(Error::Value {
                name: "heads",
                message: format!(
                    "kv_heads ({}) must divide heads ({})",
                    self.kv_heads, self.heads
                ),
            });
        }
        match self.heads.checked_mul(self.head_dim) {
            Some(_) => Ok(()),
            None => Err(Error::Value {
                name: "heads",
                message: format!("{self:?}: heads × head_dim overflows usize"),
            }),
        }
    }

    /// Width of a query row, `N_h·d`.
    pub const fn q_dim(&self) -> usize {
        self.heads.saturating_mul(self.head_dim)
    }

    /// Width of a key row, `N_kv·d`.
    pub const fn kv_dim(&self) -> usize {
        self.kv_heads.saturating_mul(self.head_dim)
    }

    /// Query heads per key head, `N_h / N_kv` (0 when `kv_heads` is 0).
    pub fn group_size(&self) -> usize {
        self.heads.checked_div(self.kv_heads).unwrap_or(0)
    }

    /// The factor `c = 1/(N_h·L_txt·√d)` of the mean over heads and text tokens.
    fn scale(&self, text_len: usize) -> f64 {
        1.0 / (self.heads as f64 * text_len as f64 * (self.head_dim as f64).sqrt())
    }
}

/// A layer's input RMSNorm: `n(x) = x / sqrt(mean(x²) + eps) ⊙ weight`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RmsNorm<'a> {
    /// The gain `γ`, one per hidden unit (`D`).
    pub weight: &'a [f32],
    /// `ε` (Llama-2: `1e-5`; the model config's `rms_norm_eps`).
    pub eps: f32,
}

/// One layer's weights, borrowed: what [`Query::build`] and [`score_hidden`] need.
///
/// Shapes (row-major, PyTorch `Linear` layout): `w_q` is `N_h·d × D`, `w_k` is
/// `N_kv·d × D`, `b_q` is `N_h·d`, `b_k` is `N_kv·d`, the norm's weight is `D`.
/// `norm: None` means the states are used as given (already normalised, or a model
/// without an input norm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayerWeights<'a> {
    /// Query projection `W_Q`, `N_h·d × D`.
    pub w_q: &'a [f32],
    /// Key projection `W_K`, `N_kv·d × D`.
    pub w_k: &'a [f32],
    /// Query bias `b_Q` (`N_h·d`), if the projection has one.
    pub b_q: Option<&'a [f32]>,
    /// Key bias `b_K` (`N_kv·d`), if the projection has one.
    pub b_k: Option<&'a [f32]>,
    /// The layer's input RMSNorm, applied to text and vision states alike.
    pub norm: Option<RmsNorm<'a>>,
}

impl<'a> LayerWeights<'a> {
    /// Weights without biases and without a norm.
    pub const fn new(w_q: &'a [f32], w_k: &'a [f32]) -> Self {
        Self {
            w_q,
            w_k,
            b_q: None,
            b_k: None,
            norm: None,
        }
    }

    /// The same weights with the layer's input RMSNorm.
    pub const fn with_norm(self, weight: &'a [f32], eps: f32) -> Self {
        Self {
            norm: Some(RmsNorm { weight, eps }),
            ..self
        }
    }

    /// The same weights with projection biases.
    pub const fn with_bias(self, b_q: &'a [f32], b_k: &'a [f32]) -> Self {
        Self {
            b_q: Some(b_q),
            b_k: Some(b_k),
            ..self
        }
    }

    /// Checks every shape against `hidden` (`D`) and `heads`.
    fn validate(&self, hidden: usize, heads: &Heads) -> Result<()> {
        check_matrix("w_q", self.w_q.len(), heads.q_dim(), hidden)?;
        check_matrix("w_k", self.w_k.len(), heads.kv_dim(), hidden)?;
        if let Some(b_q) = self.b_q {
            check_vector("b_q", b_q.len(), heads.q_dim())?;
        }
        if let Some(b_k) = self.b_k {
            check_vector("b_k", b_k.len(), heads.kv_dim())?;
        }
        if let Some(norm) = &self.norm {
            check_vector("norm.weight", norm.weight.len(), hidden)?;
            if !(norm.eps.is_finite() && norm.eps >= 0.0) {
                return Err(Error::Value {
                    name: "norm.eps",
                    message: format!("must be finite and non-negative, got {}", norm.eps),
                });
            }
        }
        Ok(())
    }
}

/// A text query, ready to score vision states: `(γ ⊙ w, c, c·u·b_K)` of the module docs.
///
/// Built once per instruction at layer 0 ([`Query::build`]); scoring a step is then one
/// fused pass over the vision states ([`Query::score`]). Cloning is cheap (the folded
/// weight vector is shared), and a query is `Send + Sync`, so one instance can serve
/// many threads.
#[derive(Clone, Debug, PartialEq)]
pub struct Query {
    heads: Heads,
    text_len: usize,
    /// `γ ⊙ w` (or `w` without a norm), `D` floats.
    weight: Arc<[f32]>,
    /// `c = 1/(N_h·L_txt·√d)`.
    scale: f64,
    /// `c·u·b_K` (0 without a key bias).
    offset: f64,
    /// `ε` of the input norm, if any.
    eps: Option<f64>,
}

impl Query {
    /// Builds the query of `text_len` text states (`text`, row-major `L_txt × D`) for one
    /// layer (SPEC §5, the factorised form): `s = Σ_t n(x_t)`, `q̄ = W_Q·s + L_txt·b_Q`,
    /// `u` the per-key-head sums of `q̄`, `w = W_Kᵀ·u`.
    ///
    /// `D` is `text.len() / text_len`; every weight is checked against it. The two
    /// matrix–vector products read `W_Q` and `W_K` once each and run on the rayon pool.
    ///
    /// # Errors
    /// [`Error::Shape`] when a length does not match, [`Error::Value`] for bad `heads`,
    /// `text_len = 0` or a negative `ε`.
    ///
    /// # Example
    /// ```
    /// use adp_core::score::{Heads, LayerWeights, Query};
    /// let heads = Heads::mha(2, 2); // 2 heads of width 2, D = 4
    /// let (w_q, w_k) = (identity(4), identity(4));
    /// let gamma = [1.0; 4];
    /// let weights = LayerWeights::new(&w_q, &w_k).with_norm(&gamma, 0.0);
    /// let text = [1.0, 1.0, 1.0, 1.0]; // one text token
    /// let query = Query::build(&text, 1, weights, heads)?;
    ///
    /// let vision = [2.0, 2.0, 2.0, 2.0, /* */ 1.0, -1.0, 1.0, -1.0];
    /// let scores = query.scores(&vision, 2)?;
    /// // n(x) = x / rms(x): q = (1, 1, 1, 1), k_0 = (1, 1, 1, 1), k_1 = (1, -1, 1, -1);
    /// // Φ = (q_0·k_0 + q_1·k_1) / (2·1·√2) per token.
    /// assert!((scores[0] - 4.0 / (2.0 * 2f32.sqrt())).abs() < 1e-6);
    /// assert!(scores[1].abs() < 1e-6);
    /// # fn identity(n: usize) -> Vec<f32> {
    /// #     (0..n * n).map(|i| if i / n == i % n { 1.0 } else { 0.0 }).collect()
    /// # }
    /// # Ok::<(), adp_core::Error>(())
    /// ```
    pub fn build(
        text: &[f32],
        text_len: usize,
        weights: LayerWeights<'_>,
        heads: Heads,
    ) -> Result<Self> {
        heads.validate()?;
        let hidden = rows_width("text", text.len(), text_len)?;
        weights.validate(hidden, &heads)?;

        // s = Σ_t n(x_t), in f64, then γ applied once.
        let mut sum = vec![0.0_f64; hidden];
        for row in text.chunks_exact(hidden) {
            let inv = match &weights.norm {
                Some(norm) => inv_rms(row, norm.eps),
                None => 1.0,
            };
            for (s, &x) in sum.iter_mut().zip(row) {
                *s += f64::from(x) * inv;
            }
        }
        let s: Vec<f32> = match &weights.norm {
            Some(norm) => sum
                .iter()
                .zip(norm.weight)
                .map(|(&s, &g)| (s * f64::from(g)) as f32)
                .collect(),
            None => sum.iter().map(|&s| s as f32).collect(),
        };

        // q̄ = W_Q·s + L_txt·b_Q.
        let mut q_bar = vec![0.0_f32; heads.q_dim()];
        matvec(weights.w_q, heads.q_dim(), hidden, &s, &mut q_bar);
        if let Some(b_q) = weights.b_q {
            let n = text_len as f64;
            for (q, &b) in q_bar.iter_mut().zip(b_q) {
                *q = (f64::from(*q) + n * f64::from(b)) as f32;
            }
        }

        // u_g = Σ_{h ∈ g} q̄_h.
        let u = group_sum(&q_bar, &heads);
        let u32: Vec<f32> = u.iter().map(|&x| x as f32).collect();

        // w = W_Kᵀ·u.
        let mut w = vec![0.0_f32; hidden];
        matvec_transposed(weights.w_k, heads.kv_dim(), hidden, &u32, &mut w);

        let scale = heads.scale(text_len);
        let offset = match weights.b_k {
            Some(b_k) => {
                scale
                    * u.iter()
                        .zip(b_k)
                        .map(|(&u, &b)| u * f64::from(b))
                        .sum::<f64>()
            }
            None => 0.0,
        };
        let (weight, eps): (Arc<[f32]>, _) = match &weights.norm {
            Some(norm) => (
                w.iter().zip(norm.weight).map(|(&w, &g)| w * g).collect(),
                Some(f64::from(norm.eps)),
            ),
            None => (w.into(), None),
        };
        Ok(Self {
            heads,
            text_len,
            weight,
            scale,
            offset,
            eps,
        })
    }

    /// Scores `vision_len` vision states (`vision`, row-major `L_vis × D`) into `out`
    /// (`L_vis`): `Φ(v) = c·((x_v ⊙ γ)·w) / sqrt(mean(x_v²) + ε) + c·u·b_K` (SPEC §5), one
    /// fused pass over the states, parallel over tokens when the block is large.
    ///
    /// # Errors
    /// [`Error::Shape`] when `vision` is not `vision_len × D` or `out` is not `vision_len`.
    ///
    /// # Example
    /// ```
    /// use adp_core::score::{Heads, LayerWeights, Query};
    /// let w = [1.0, 0.0, 0.0, 1.0]; // D = 2, one head of width 2
    /// let query = Query::build(&[1.0, 0.0], 1, LayerWeights::new(&w, &w), Heads::mha(1, 2))?;
    /// let mut out = [0.0; 3];
    /// query.score(&[3.0, 0.0, 0.0, 3.0, -1.0, 0.0], 3, &mut out)?;
    /// let c = 1.0 / 2f32.sqrt(); // 1/(N_h·L_txt·√d)
    /// for (got, want) in out.iter().zip([3.0 * c, 0.0, -c]) {
    ///     assert!((got - want).abs() < 1e-6);
    /// }
    /// # Ok::<(), adp_core::Error>(())
    /// ```
    pub fn score(&self, vision: &[f32], vision_len: usize, out: &mut [f32]) -> Result<()> {
        check_matrix("vision", vision.len(), vision_len, self.hidden())?;
        check_vector("out", out.len(), vision_len)?;
        let map = kernel::RowMap {
            weight: &self.weight,
            scale: self.scale,
            offset: self.offset,
            eps: self.eps,
        };
        kernel::map_rows(vision, map, out);
        Ok(())
    }

    /// [`Query::score`] into a new vector.
    ///
    /// # Errors
    /// As [`Query::score`].
    ///
    /// # Example
    /// ```
    /// use adp_core::score::{Heads, LayerWeights, Query};
    /// let w = [2.0]; // D = 1, one head of width 1
    /// let query = Query::build(&[1.0, 3.0], 2, LayerWeights::new(&w, &w), Heads::mha(1, 1))?;
    /// // q̄ = 2·(1 + 3) = 8, w = 16, c = 1/2: Φ(v) = 8·x_v.
    /// assert_eq!(query.scores(&[1.0, -0.5], 2)?, vec![8.0, -4.0]);
    /// # Ok::<(), adp_core::Error>(())
    /// ```
    pub fn scores(&self, vision: &[f32], vision_len: usize) -> Result<Vec<f32>> {
        let mut out = vec![0.0; vision_len];
        self.score(vision, vision_len, &mut out)?;
        Ok(out)
    }

    /// Hidden size `D` the query expects of a vision state.
    pub fn hidden(&self) -> usize {
        self.weight.len()
    }

    /// The attention geometry the query was built for.
    pub fn heads(&self) -> Heads {
        self.heads
    }

    /// Number of text tokens the query averages over.
    pub fn text_len(&self) -> usize {
        self.text_len
    }

    /// The folded weight vector `γ ⊙ w` (`w = W_Kᵀ·u`; just `w` without a norm), `D`.
    pub fn weight(&self) -> &[f32] {
        &self.weight
    }

    /// The scale `c = 1/(N_h·L_txt·√d)`.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The constant term `c·u·b_K` (0 without a key bias).
    pub fn offset(&self) -> f64 {
        self.offset
    }

    /// `ε` of the norm applied to vision states, `None` without a norm.
    pub fn eps(&self) -> Option<f64> {
        self.eps
    }
}

/// Scores vision tokens from projections (SPEC §5, factorised): `q` is the text's query
/// projection `L_txt × N_h·d`, `k` the vision tokens' key projection `L_vis × N_kv·d`
/// (row-major, biases included, no rotary embedding). Sums `q` over text tokens and
/// over the query heads of each key head (`u`), then one pass over `k`:
/// `Φ(v) = c·(k_v · u)`.
///
/// # Errors
/// [`Error::Shape`] when a length does not match, [`Error::Value`] for bad `heads` or
/// `text_len = 0`.
///
/// # Example
/// ```
/// use adp_core::score::{Heads, score_projections};
/// let heads = Heads::gqa(2, 1, 1); // two query heads share one key head of width 1
/// let q = [1.0, 3.0]; // one text token, heads 0 and 1
/// let k = [1.0, -2.0]; // two vision tokens
/// // Φ(v) = (q_0 + q_1)·k_v / (2·1·1)
/// assert_eq!(score_projections(&q, 1, &k, 2, heads)?, vec![2.0, -4.0]);
/// # Ok::<(), adp_core::Error>(())
/// ```
pub fn score_projections(
    q: &[f32],
    text_len: usize,
    k: &[f32],
    vision_len: usize,
    heads: Heads,
) -> Result<Vec<f32>> {
    let mut out = vec![0.0; vision_len];
    score_projections_into(q, text_len, k, vision_len, heads, &mut out)?;
    Ok(out)
}

/// [`score_projections`] into `out` (`L_vis`).
///
/// # Errors
/// As [`score_projections`], and [`Error::Shape`] when `out` is not `vision_len` long.
pub fn score_projections_into(
    q: &[f32],
    text_len: usize,
    k: &[f32],
    vision_len: usize,
    heads: Heads,
    out: &mut [f32],
) -> Result<()> {
    heads.validate()?;
    if text_len == 0 {
        return Err(no_text());
    }
    check_matrix("q", q.len(), text_len, heads.q_dim())?;
    check_matrix("k", k.len(), vision_len, heads.kv_dim())?;
    check_vector("out", out.len(), vision_len)?;
    let q_bar: Vec<f32> = kernel::column_sums(q, heads.q_dim())
        .iter()
        .map(|&x| x as f32)
        .collect();
    let u: Vec<f32> = group_sum(&q_bar, &heads)
        .iter()
        .map(|&x| x as f32)
        .collect();
    let map = kernel::RowMap {
        weight: &u,
        scale: heads.scale(text_len),
        offset: 0.0,
        eps: None,
    };
    kernel::map_rows(k, map, out);
    Ok(())
}

/// Scores vision tokens from hidden states and one layer's weights (SPEC §5): builds
/// the [`Query`] of `text` and scores `vision` with it. `text` is `L_txt × D`, `vision`
/// is `L_vis × D`, both row-major and *before* the layer's input norm.
///
/// When the text does not change between calls (layer 0, one instruction), build the
/// query once with [`Query::build`] and call [`Query::score`] per step instead.
///
/// # Errors
/// As [`Query::build`] and [`Query::score`].
///
/// # Example
/// ```
/// use adp_core::score::{Heads, LayerWeights, score_hidden};
/// let w = [1.0, 0.0, 0.0, 1.0]; // D = 2, one head of width 2, identity projections
/// let gamma = [1.0, 1.0];
/// let weights = LayerWeights::new(&w, &w).with_norm(&gamma, 0.0);
/// let scores = score_hidden(&[5.0, 0.0], 1, &[0.0, 7.0, 2.0, 0.0], 2, weights, Heads::mha(1, 2))?;
/// // n(text) = (√2, 0); n(vision) = (0, √2) and (√2, 0); Φ = q·k / √2.
/// assert!(scores[0].abs() < 1e-6 && (scores[1] - 2f32.sqrt()).abs() < 1e-6);
/// # Ok::<(), adp_core::Error>(())
/// ```
pub fn score_hidden(
    text: &[f32],
    text_len: usize,
    vision: &[f32],
    vision_len: usize,
    weights: LayerWeights<'_>,
    heads: Heads,
) -> Result<Vec<f32>> {
    Query::build(text, text_len, weights, heads)?.scores(vision, vision_len)
}

/// Benchmark support, not part of the API (hidden from the docs, free to change): the
/// floor the scoring benchmarks compare against.
#[doc(hidden)]
pub mod floor {
    /// Sums `data` in one streaming pass with the SIMD dispatch, blocking and threading of
    /// [`Query::score`](super::Query::score): the memory-bandwidth floor (a pass that
    /// reads the same bytes and does the least work per byte).
    ///
    /// ```
    /// assert_eq!(adp_core::score::floor::stream_sum(&[1.0, 2.0, 3.5]), 6.5);
    /// ```
    pub fn stream_sum(data: &[f32]) -> f64 {
        super::kernel::stream_sum(data)
    }
}

/// `1 / sqrt(mean(x²) + ε)`, the sum of squares in `f64`.
pub(crate) fn inv_rms(row: &[f32], eps: f32) -> f64 {
    let squares: f64 = row.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
    1.0 / (squares / row.len() as f64 + f64::from(eps)).sqrt()
}

/// `u_g = Σ_{h : h / (N_h/N_kv) = g} q̄_h`, in `f64`.
fn group_sum(q_bar: &[f32], heads: &Heads) -> Vec<f64> {
    let d = heads.head_dim;
    let mut u = vec![0.0_f64; heads.kv_dim()];
    for (h, head) in q_bar.chunks_exact(d).enumerate() {
        let g = h / heads.group_size();
        for (u, &q) in u[g * d..(g + 1) * d].iter_mut().zip(head) {
            *u += f64::from(q);
        }
    }
    u
}

/// Parallelism for a matrix–vector product over `elements` weights.
fn par_for(elements: usize) -> Par {
    if elements >= 1 << 20 && rayon::current_num_threads() > 1 {
        Par::rayon(0)
    } else {
        Par::Seq
    }
}

/// `out = W·x`, `W` row-major `rows × cols` (lengths checked by the caller).
fn matvec(w: &[f32], rows: usize, cols: usize, x: &[f32], out: &mut [f32]) {
    let w = MatRef::from_row_major_slice(w, rows, cols);
    matmul(
        ColMut::from_slice_mut(out).as_mat_mut(),
        Accum::Replace,
        w,
        ColRef::from_slice(x).as_mat(),
        1.0_f32,
        par_for(rows * cols),
    );
}

/// `out = Wᵀ·x`, `W` row-major `rows × cols` (lengths checked by the caller).
fn matvec_transposed(w: &[f32], rows: usize, cols: usize, x: &[f32], out: &mut [f32]) {
    let w_t = MatRef::from_row_major_slice(w, rows, cols).transpose();
    matmul(
        ColMut::from_slice_mut(out).as_mat_mut(),
        Accum::Replace,
        w_t,
        ColRef::from_slice(x).as_mat(),
        1.0_f32,
        par_for(rows * cols),
    );
}

fn no_text() -> Error {
    Error::Value {
        name: "text_len",
        message: "at least one text token is needed to score".into(),
    }
}

/// The row width of a `len`-row block holding `total` floats.
fn rows_width(name: &'static str, total: usize, len: usize) -> Result<usize> {
    if len == 0 {
        return Err(no_text());
    }
    if total == 0 || total % len != 0 {
        return Err(Error::Shape {
            name,
            expected: format!("{len} rows of D > 0 floats"),
            got: format!("{total} floats"),
        });
    }
    Ok(total / len)
}

pub(crate) fn check_matrix(name: &'static str, got: usize, rows: usize, cols: usize) -> Result<()> {
    match rows.checked_mul(cols) {
        Some(n) if n == got => Ok(()),
        _ => Err(Error::Shape {
            name,
            expected: format!("{rows} × {cols} = {} floats", rows.saturating_mul(cols)),
            got: format!("{got} floats"),
        }),
    }
}

pub(crate) fn check_vector(name: &'static str, got: usize, len: usize) -> Result<()> {
    if got == len {
        Ok(())
    } else {
        Err(Error::Shape {
            name,
            expected: format!("{len} floats"),
            got: format!("{got} floats"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_is_send_sync_clone() {
        fn check<T: Clone + Send + Sync>() {}
        check::<Query>();
    }

    #[test]
    fn bad_heads_are_errors() {
        assert!(Heads::gqa(6, 4, 8).validate().is_err());
        assert!(Heads::gqa(4, 8, 8).validate().is_err());
        assert!(Heads::mha(0, 8).validate().is_err());
        assert!(Heads::gqa(32, 8, 128).validate().is_ok());
    }

    #[test]
    fn shape_errors_name_the_argument() {
        let w = [0.0_f32; 4];
        let err = Query::build(&[1.0; 3], 1, LayerWeights::new(&w, &w), Heads::mha(1, 2));
        assert!(
            matches!(err, Err(Error::Shape { name: "w_q", .. })),
            "{err:?}"
        );
        let err = Query::build(&[1.0; 2], 0, LayerWeights::new(&w, &w), Heads::mha(1, 2));
        assert!(
            matches!(
                err,
                Err(Error::Value {
                    name: "text_len",
                    ..
                })
            ),
            "{err:?}"
        );
        let q = Query::build(&[1.0; 2], 1, LayerWeights::new(&w, &w), Heads::mha(1, 2));
        let q = q.expect("valid query");
        let err = q.scores(&[1.0; 5], 2);
        assert!(
            matches!(err, Err(Error::Shape { name: "vision", .. })),
            "{err:?}"
        );
    }
}
