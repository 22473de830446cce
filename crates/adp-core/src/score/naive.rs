//! The direct form of the score (SPEC §5): project, then per-head `Q·Kᵀ`, then the mean.
//!
//! This is the reference the factorised paths of [`crate::score`] are tested and
//! benchmarked against: it materialises `Q = n(X_t)·W_Qᵀ + b_Q` (`L_txt × N_h·d`),
//! `K = n(X_v)·W_Kᵀ + b_K` (`L_vis × N_kv·d`) and every head's `L_txt × L_vis` logit
//! matrix with faer's matrix products (`f32`, threaded), and sums the logits of each
//! vision token over heads and text tokens in `f64`. About 18 GFLOP at OpenVLA-OFT
//! shapes, against about 70 MFLOP for the factorised form.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

use super::{Heads, LayerWeights, RmsNorm, check_matrix, check_vector, inv_rms, rows_width};
use crate::error::{Error, Result};

/// Projects `len` states (`x`, row-major `len × D`) through a `Linear` layer:
/// `n(x)·Wᵀ + b`, with `w` row-major `out_dim × D` (PyTorch layout) and `n` the optional
/// RMSNorm. Returns `len × out_dim`, row-major.
///
/// # Errors
/// [`Error::Shape`] when a length does not match.
///
/// # Example
/// ```
/// use adp_core::score::naive::project;
/// let w = [1.0, 2.0, 0.0, 1.0]; // 2 × 2
/// let y = project(&[1.0, 1.0], 1, &w, 2, Some(&[0.5, -0.5]), None)?;
/// assert_eq!(y, vec![3.5, 0.5]);
/// # Ok::<(), adp_core::Error>(())
/// ```
pub fn project(
    x: &[f32],
    len: usize,
    w: &[f32],
    out_dim: usize,
    b: Option<&[f32]>,
    norm: Option<RmsNorm<'_>>,
) -> Result<Vec<f32>> {
    if len == 0 {
        return Ok(Vec::new());
    }
    let hidden = rows_width("x", x.len(), len)?;
    check_matrix("w", w.len(), out_dim, hidden)?;
    if let Some(b) = b {
        check_vector("b", b.len(), out_dim)?;
    }
    let normed;
    let x = match norm {
        Some(norm) => {
            check_vector("norm.weight", norm.weight.len(), hidden)?;
            normed = normalise(x, hidden, norm);
            &normed[..]
        }
        None => x,
    };
    let mut out = vec![0.0_f32; len * out_dim];
    let lhs = MatRef::from_row_major_slice(x, len, hidden);
    let rhs = MatRef::from_row_major_slice(w, out_dim, hidden).transpose();
    matmul(
        MatMut::from_row_major_slice_mut(&mut out, len, out_dim),
        Accum::Replace,
        lhs,
        rhs,
        1.0_f32,
        Par::rayon(0),
    );
    if let Some(b) = b {
        for row in out.chunks_exact_mut(out_dim) {
            for (y, &b) in row.iter_mut().zip(b) {
                *y += b;
            }
        }
    }
    Ok(out)
}

/// Scores vision tokens from projections the direct way: for every query head `h`,
/// the logits `Q_h·K_{g(h)}ᵀ / √d` (`L_txt × L_vis`), summed over heads and text tokens
/// and divided by `N_h·L_txt`. Same arguments and result as
/// [`crate::score::score_projections`].
///
/// # Errors
/// [`Error::Shape`] when a length does not match, [`Error::Value`] for bad `heads` or
/// `text_len = 0`.
///
/// # Example
/// ```
/// use adp_core::score::{Heads, naive};
/// let heads = Heads::gqa(2, 1, 1);
/// assert_eq!(naive::score_projections(&[1.0, 3.0], 1, &[1.0, -2.0], 2, heads)?, vec![2.0, -4.0]);
/// # Ok::<(), adp_core::Error>(())
/// ```
pub fn score_projections(
    q: &[f32],
    text_len: usize,
    k: &[f32],
    vision_len: usize,
    heads: Heads,
) -> Result<Vec<f32>> {
    heads.validate()?;
    if text_len == 0 {
        return Err(Error::Value {
            name: "text_len",
            message: "at least one text token is needed to score".into(),
        });
    }
    check_matrix("q", q.len(), text_len, heads.q_dim())?;
    check_matrix("k", k.len(), vision_len, heads.kv_dim())?;
    let d = heads.head_dim;
    let q_all = MatRef::from_row_major_slice(q, text_len, heads.q_dim());
    let k_all = MatRef::from_row_major_slice(k, vision_len, heads.kv_dim());
    let mut logits = Mat::<f32>::zeros(text_len, vision_len);
    let mut sums = vec![0.0_f64; vision_len];
    for h in 0..heads.heads {
        let g = h / heads.group_size();
        let q_h = q_all.subcols(h * d, d);
        let k_g = k_all.subcols(g * d, d);
        matmul(
            logits.as_mut(),
            Accum::Replace,
            q_h,
            k_g.transpose(),
            1.0_f32,
            Par::rayon(0),
        );
        for (v, sum) in sums.iter_mut().enumerate() {
            *sum += logits
                .col_as_slice(v)
                .iter()
                .map(|&x| f64::from(x))
                .sum::<f64>();
        }
    }
    let scale = heads.scale(text_len);
    Ok(sums.iter().map(|&s| (s * scale) as f32).collect())
}

/// Scores vision tokens from hidden states and layer weights the direct way: projects
/// the text to `Q` and the vision states to `K` ([`project`]), then
/// [`score_projections`]. Same arguments and result as [`crate::score::score_hidden`].
///
/// # Errors
/// As [`crate::score::score_hidden`].
///
/// # Example
/// ```
/// use adp_core::score::{Heads, LayerWeights, naive};
/// let w = [2.0];
/// let scores = naive::score_hidden(&[1.0, 3.0], 2, &[1.0, -0.5], 2, LayerWeights::new(&w, &w), Heads::mha(1, 1))?;
/// assert_eq!(scores, vec![8.0, -4.0]);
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
    heads.validate()?;
    let hidden = rows_width("text", text.len(), text_len)?;
    weights.validate(hidden, &heads)?;
    check_matrix("vision", vision.len(), vision_len, hidden)?;
    let q = project(
        text,
        text_len,
        weights.w_q,
        heads.q_dim(),
        weights.b_q,
        weights.norm,
    )?;
    let k = project(
        vision,
        vision_len,
        weights.w_k,
        heads.kv_dim(),
        weights.b_k,
        weights.norm,
    )?;
    score_projections(&q, text_len, &k, vision_len, heads)
}

/// `n(x)` row by row, the sum of squares in `f64`, rounded to `f32` as a model would.
fn normalise(x: &[f32], hidden: usize, norm: RmsNorm<'_>) -> Vec<f32> {
    let mut out = Vec::with_capacity(x.len());
    for row in x.chunks_exact(hidden) {
        let inv = inv_rms(row, norm.eps);
        out.extend(
            row.iter()
                .zip(norm.weight)
                .map(|(&x, &g)| (f64::from(x) * inv) as f32 * g),
        );
    }
    out
}
