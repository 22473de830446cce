//! `adp.score`, `adp.score_hidden` and `adp.Query`: text-to-vision attention scores
//! (SPEC §5) over `adp_core::score`.
//!
//! Arrays are read in place when they are C-contiguous `float32` (see `convert`); the
//! GIL is released while the core computes.

use adp_core::score::{self as core_score, Heads, LayerWeights, Query};
use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::prelude::*;

use crate::args;
use crate::convert::{self, Array};
use crate::errors::{self, core};

/// A stack of rows: `(L, W)` or a batch `(B, L, W)`.
struct Rows<'py> {
    array: Array<'py, f32>,
    batch: Option<usize>,
    len: usize,
    width: usize,
}

impl<'py> Rows<'py> {
    fn read(obj: &Bound<'py, PyAny>, name: &str, what: &str) -> PyResult<Self> {
        let array = convert::f32_array(obj, name)?;
        let (batch, len, width) = match *array.shape() {
            [len, width] => (None, len, width),
            [batch, len, width] => (Some(batch), len, width),
            ref shape => {
                return Err(errors::shape(
                    name,
                    format!("a 2-D array {what} or a batch of them (B, {})", &what[1..]),
                    format!("shape {}", convert::shape_str(shape)),
                ));
            }
        };
        Ok(Rows {
            array,
            batch,
            len,
            width,
        })
    }

    fn shape(&self) -> String {
        convert::shape_str(self.array.shape())
    }

    /// Floats per sample when the array has a batch axis, 0 when it has none.
    fn stride(&self) -> usize {
        match self.batch {
            Some(_) => self.len * self.width,
            None => 0,
        }
    }
}

/// The batch of two stacked inputs: equal when both have one, else the one that has one.
fn batch_of(a: &Rows<'_>, a_name: &str, b: &Rows<'_>, b_name: &str) -> PyResult<Option<usize>> {
    match (a.batch, b.batch) {
        (Some(x), Some(y)) if x != y => Err(errors::shape(
            b_name,
            format!("the batch size {x} of {a_name} {}", a.shape()),
            format!("shape {}", b.shape()),
        )),
        (x, y) => Ok(x.or(y)),
    }
}

/// Sample `b` of a stack whose samples are `stride` floats apart (the whole array when
/// `stride` is 0: no batch axis).
fn sample(data: &[f32], stride: usize, b: usize) -> &[f32] {
    match stride {
        0 => data,
        n => &data[b * n..(b + 1) * n],
    }
}

/// A zeroed output of `samples × len` scores, allocated only once the shapes are checked
/// and refused (not aborted on) when it cannot be: `samples` comes from the caller's
/// batch axis, which an empty array can make as large as it likes.
fn output(samples: usize, len: usize, text_len: usize) -> PyResult<Vec<f32>> {
    if text_len == 0 {
        return Err(errors::shape(
            "text",
            "at least one text token (L_txt ≥ 1)",
            "L_txt = 0",
        ));
    }
    let too_large = || {
        errors::shape(
            "scores",
            "an output that fits in memory",
            format!("{samples} × {len} scores"),
        )
    };
    let n = samples.checked_mul(len).ok_or_else(too_large)?;
    let mut out = Vec::new();
    out.try_reserve_exact(n).map_err(|_| too_large())?;
    out.resize(n, 0.0);
    Ok(out)
}

/// Scores into an owned `(L,)` or `(B, L)` array.
fn scores_array<'py>(
    py: Python<'py>,
    scores: Vec<f32>,
    batch: Option<usize>,
    len: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let array = scores.into_pyarray(py);
    match batch {
        None => Ok(array.into_any()),
        Some(b) => Ok(array.reshape([b, len])?.into_any()),
    }
}

fn heads_for(name: &str, width: usize, heads: usize, kv_heads: Option<usize>) -> PyResult<Heads> {
    if heads == 0 || width % heads != 0 {
        return Err(errors::shape(
            name,
            format!("a width divisible by heads = {heads} (N_h·d)"),
            format!("width {width}"),
        ));
    }
    let heads = Heads::gqa(heads, kv_heads.unwrap_or(heads), width / heads);
    core(heads.validate())?;
    Ok(heads)
}

/// Scores vision tokens from projections (SPEC §5): `q` is the text tokens' query
/// projection `(L_txt, N_h·d)`, `k` the vision tokens' key projection `(L_vis, N_kv·d)`
/// (biases included, no rotary embedding), either one optionally with a leading batch
/// axis. Returns `float32` scores `(L_vis,)` (or `(B, L_vis)`):
///
/// `Φ(v) = 1/(N_h·L_txt) · Σ_h Σ_t (q_{t,h} · k_{v,g(h)}) / √d`, `g(h) = h / (N_h/N_kv)`,
///
/// computed factorised as `c·(k_v · u)` with `u_g = Σ_t Σ_{h∈g} q_{t,h}`.
#[pyfunction]
#[pyo3(signature = (q, k, heads, kv_heads = None))]
pub fn score<'py>(
    py: Python<'py>,
    q: &Bound<'py, PyAny>,
    k: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::heads)] heads: usize,
    #[pyo3(from_py_with = args::kv_heads)] kv_heads: Option<usize>,
) -> PyResult<Bound<'py, PyAny>> {
    let q = Rows::read(q, "q", "(L_txt, N_h·d)")?;
    let k = Rows::read(k, "k", "(L_vis, N_kv·d)")?;
    let geometry = heads_for("q", q.width, heads, kv_heads)?;
    if k.width != geometry.kv_dim() {
        return Err(errors::shape(
            "k",
            format!(
                "width N_kv·d = {}·{} = {}",
                geometry.kv_heads,
                geometry.head_dim,
                geometry.kv_dim()
            ),
            format!("shape {}", k.shape()),
        ));
    }
    let batch = batch_of(&q, "q", &k, "k")?;
    let (q_data, k_data) = (q.array.slice("q")?, k.array.slice("k")?);
    let (text_len, vision_len) = (q.len, k.len);
    let (q_stride, k_stride) = (q.stride(), k.stride());
    let samples = batch.unwrap_or(1);
    let mut out = output(samples, vision_len, text_len)?;
    let out = py.detach(|| -> adp_core::Result<Vec<f32>> {
        for (b, out) in out.chunks_exact_mut(vision_len.max(1)).enumerate() {
            core_score::score_projections_into(
                sample(q_data, q_stride, b),
                text_len,
                sample(k_data, k_stride, b),
                vision_len,
                geometry,
                out,
            )?;
        }
        Ok(out)
    });
    scores_array(py, core(out)?, batch, vision_len)
}

/// Optional layer arrays, read once.
struct Weights<'py> {
    w_q: Array<'py, f32>,
    w_k: Array<'py, f32>,
    b_q: Option<Array<'py, f32>>,
    b_k: Option<Array<'py, f32>>,
    norm: Option<Array<'py, f32>>,
    eps: f32,
    heads: Heads,
}

impl<'py> Weights<'py> {
    #[allow(clippy::too_many_arguments)]
    fn read(
        w_q: &Bound<'py, PyAny>,
        w_k: &Bound<'py, PyAny>,
        heads: usize,
        kv_heads: Option<usize>,
        b_q: Option<&Bound<'py, PyAny>>,
        b_k: Option<&Bound<'py, PyAny>>,
        norm_weight: Option<&Bound<'py, PyAny>>,
        eps: f64,
    ) -> PyResult<Self> {
        let w_q = convert::f32_array(w_q, "w_q")?;
        let w_k = convert::f32_array(w_k, "w_k")?;
        let [q_out, hidden] = *w_q.shape() else {
            return Err(errors::shape(
                "w_q",
                "a 2-D weight (N_h·d, D) in torch Linear layout",
                format!("shape {}", convert::shape_str(w_q.shape())),
            ));
        };
        let geometry = heads_for("w_q", q_out, heads, kv_heads)?;
        if w_k.shape() != [geometry.kv_dim(), hidden] {
            return Err(errors::shape(
                "w_k",
                format!(
                    "shape ({}, {hidden}) (N_kv·d, D) with N_kv = {}, d = {}",
                    geometry.kv_dim(),
                    geometry.kv_heads,
                    geometry.head_dim
                ),
                format!("shape {}", convert::shape_str(w_k.shape())),
            ));
        }
        let vector = |obj: Option<&Bound<'py, PyAny>>, name: &str, len: usize, what: &str| {
            obj.filter(|o| !o.is_none())
                .map(|o| -> PyResult<Array<'py, f32>> {
                    let a = convert::f32_array(o, name)?;
                    if a.shape() != [len] {
                        return Err(errors::shape(
                            name,
                            format!("shape ({len},) ({what})"),
                            format!("shape {}", convert::shape_str(a.shape())),
                        ));
                    }
                    Ok(a)
                })
                .transpose()
        };
        let b_q = vector(b_q, "b_q", geometry.q_dim(), "N_h·d")?;
        let b_k = vector(b_k, "b_k", geometry.kv_dim(), "N_kv·d")?;
        let norm = vector(norm_weight, "norm_weight", hidden, "D")?;
        if !(eps.is_finite() && eps >= 0.0) {
            return Err(errors::value(
                "eps",
                format!("must be finite and ≥ 0, got {eps}"),
            ));
        }
        Ok(Weights {
            w_q,
            w_k,
            b_q,
            b_k,
            norm,
            eps: eps as f32,
            heads: geometry,
        })
    }

    fn hidden(&self) -> usize {
        self.w_q.shape()[1]
    }

    /// The borrowed core view (slices stay valid while the arrays are borrowed).
    fn layer(&self) -> PyResult<LayerWeights<'_>> {
        let mut layer = LayerWeights::new(self.w_q.slice("w_q")?, self.w_k.slice("w_k")?);
        layer.b_q = self.b_q.as_ref().map(|a| a.slice("b_q")).transpose()?;
        layer.b_k = self.b_k.as_ref().map(|a| a.slice("b_k")).transpose()?;
        if let Some(norm) = &self.norm {
            layer = layer.with_norm(norm.slice("norm_weight")?, self.eps);
        }
        Ok(layer)
    }
}

fn check_hidden(rows: &Rows<'_>, name: &str, what: &str, hidden: usize) -> PyResult<()> {
    if rows.width != hidden {
        return Err(errors::shape(
            name,
            format!("{what} with D = {hidden} (the weights' input width)"),
            format!("shape {}", rows.shape()),
        ));
    }
    Ok(())
}

/// A text query, ready to score vision states (SPEC §5, factorised): build it once per
/// instruction with `Query.build`, then `query.score(vision)` per step costs one pass
/// over the vision states.
///
/// With `s = Σ_t n(x_t)`, `q̄ = W_Q·s + L_txt·b_Q`, `u_g = Σ_{h∈g} q̄_h`, `w = W_Kᵀ·u`:
/// `Φ(v) = c·((x_v ⊙ γ)·w) / sqrt(mean(x_v²) + ε) + c·u·b_K`, `c = 1/(N_h·L_txt·√d)`,
/// which equals the mean over heads and text tokens of the raw attention logits
/// `q_{t,h}·k_{v,h}/√d` (no softmax, no rotary embedding).
///
/// A query is immutable and may be shared by threads.
#[pyclass(frozen, module = "adp", name = "Query")]
pub struct PyQuery {
    query: Query,
}

#[pymethods]
impl PyQuery {
    /// Builds the query of the text hidden states `text` `(L_txt, D)` (before the
    /// layer's input norm) for one layer: `w_q` `(N_h·d, D)` and `w_k` `(N_kv·d, D)` in
    /// torch `Linear` layout, `heads` = `N_h`, `kv_heads` = `N_kv` (default `N_h`),
    /// optional biases `b_q` `(N_h·d,)`, `b_k` `(N_kv·d,)`, and the layer's input RMSNorm
    /// `norm_weight` `(D,)` with `eps` (pass the model's `rms_norm_eps`; without
    /// `norm_weight` the states are used as given).
    #[staticmethod]
    #[pyo3(signature = (text, w_q, w_k, heads, kv_heads = None, b_q = None, b_k = None, norm_weight = None, eps = 1e-6))]
    #[allow(clippy::too_many_arguments)]
    fn build<'py>(
        py: Python<'py>,
        text: &Bound<'py, PyAny>,
        w_q: &Bound<'py, PyAny>,
        w_k: &Bound<'py, PyAny>,
        #[pyo3(from_py_with = args::heads)] heads: usize,
        #[pyo3(from_py_with = args::kv_heads)] kv_heads: Option<usize>,
        b_q: Option<&Bound<'py, PyAny>>,
        b_k: Option<&Bound<'py, PyAny>>,
        norm_weight: Option<&Bound<'py, PyAny>>,
        #[pyo3(from_py_with = args::eps)] eps: f64,
    ) -> PyResult<Self> {
        let weights = Weights::read(w_q, w_k, heads, kv_heads, b_q, b_k, norm_weight, eps)?;
        let text = Rows::read(text, "text", "(L_txt, D)")?;
        if text.batch.is_some() {
            return Err(errors::shape(
                "text",
                "a 2-D array (L_txt, D) (one instruction per query)",
                format!("shape {}", text.shape()),
            ));
        }
        check_hidden(&text, "text", "(L_txt, D)", weights.hidden())?;
        let layer = weights.layer()?;
        let (data, len, geometry) = (text.array.slice("text")?, text.len, weights.heads);
        let query = py.detach(|| Query::build(data, len, layer, geometry));
        Ok(PyQuery {
            query: core(query)?,
        })
    }

    /// Scores vision hidden states `vision` `(L_vis, D)` (or a batch `(B, L_vis, D)`,
    /// before the layer's input norm): `float32` scores `(L_vis,)` (or `(B, L_vis)`),
    /// one fused pass (SPEC §5).
    fn score<'py>(
        &self,
        py: Python<'py>,
        vision: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let rows = Rows::read(vision, "vision", "(L_vis, D)")?;
        check_hidden(&rows, "vision", "(L_vis, D)", self.query.hidden())?;
        let data = rows.array.slice("vision")?;
        let total = rows.batch.unwrap_or(1) * rows.len;
        let query = &self.query;
        let scores = py.detach(|| query.scores(data, total));
        scores_array(py, core(scores)?, rows.batch, rows.len)
    }

    /// Hidden size `D`.
    #[getter]
    fn hidden(&self) -> usize {
        self.query.hidden()
    }

    /// Query heads `N_h`.
    #[getter]
    fn heads(&self) -> usize {
        self.query.heads().heads
    }

    /// Key heads `N_kv`.
    #[getter]
    fn kv_heads(&self) -> usize {
        self.query.heads().kv_heads
    }

    /// Head width `d`.
    #[getter]
    fn head_dim(&self) -> usize {
        self.query.heads().head_dim
    }

    /// Text tokens `L_txt` the query averages over.
    #[getter]
    fn text_len(&self) -> usize {
        self.query.text_len()
    }

    /// The folded weight `γ ⊙ w` (`D`, a copy).
    #[getter]
    fn weight<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.query.weight().to_vec().into_pyarray(py).into_any()
    }

    /// `c = 1/(N_h·L_txt·√d)`.
    #[getter]
    fn scale(&self) -> f64 {
        self.query.scale()
    }

    /// The constant term `c·u·b_K` (0 without a key bias).
    #[getter]
    fn offset(&self) -> f64 {
        self.query.offset()
    }

    /// `ε` of the norm applied to vision states (`None` without a norm).
    #[getter]
    fn eps(&self) -> Option<f64> {
        self.query.eps()
    }

    fn __repr__(&self) -> String {
        let h = self.query.heads();
        format!(
            "Query(hidden={}, heads={}, kv_heads={}, head_dim={}, text_len={})",
            self.query.hidden(),
            h.heads,
            h.kv_heads,
            h.head_dim,
            self.query.text_len()
        )
    }
}

/// Scores vision tokens from hidden states and one layer's weights (SPEC §5): builds the
/// query of `text` `(L_txt, D)` and scores `vision` `(L_vis, D)`; both may carry a
/// leading batch axis (`(B, L, D)`), giving `(B, L_vis)`. The other arguments are those
/// of `Query.build`. When the text does not change between steps (layer 0, one
/// instruction), build a `Query` once instead.
#[pyfunction]
#[pyo3(signature = (text, vision, w_q, w_k, heads, kv_heads = None, b_q = None, b_k = None, norm_weight = None, eps = 1e-6))]
#[allow(clippy::too_many_arguments)]
pub fn score_hidden<'py>(
    py: Python<'py>,
    text: &Bound<'py, PyAny>,
    vision: &Bound<'py, PyAny>,
    w_q: &Bound<'py, PyAny>,
    w_k: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::heads)] heads: usize,
    #[pyo3(from_py_with = args::kv_heads)] kv_heads: Option<usize>,
    b_q: Option<&Bound<'py, PyAny>>,
    b_k: Option<&Bound<'py, PyAny>>,
    norm_weight: Option<&Bound<'py, PyAny>>,
    #[pyo3(from_py_with = args::eps)] eps: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let weights = Weights::read(w_q, w_k, heads, kv_heads, b_q, b_k, norm_weight, eps)?;
    let text = Rows::read(text, "text", "(L_txt, D)")?;
    let vision = Rows::read(vision, "vision", "(L_vis, D)")?;
    check_hidden(&text, "text", "(L_txt, D)", weights.hidden())?;
    check_hidden(&vision, "vision", "(L_vis, D)", weights.hidden())?;
    let batch = batch_of(&text, "text", &vision, "vision")?;
    let layer = weights.layer()?;
    let (t_data, v_data) = (text.array.slice("text")?, vision.array.slice("vision")?);
    let (text_len, vision_len, geometry) = (text.len, vision.len, weights.heads);
    let (t_stride, v_stride) = (text.stride(), vision.stride());
    let samples = batch.unwrap_or(1);
    let mut out = output(samples, vision_len, text_len)?;
    let out = py.detach(|| -> adp_core::Result<Vec<f32>> {
        // One query when the text is shared by the batch.
        let shared = match t_stride {
            0 => Some(Query::build(t_data, text_len, layer, geometry)?),
            _ => None,
        };
        for (b, out) in out.chunks_exact_mut(vision_len.max(1)).enumerate() {
            let query = match &shared {
                Some(q) => q.clone(),
                None => Query::build(sample(t_data, t_stride, b), text_len, layer, geometry)?,
            };
            query.score(sample(v_data, v_stride, b), vision_len, out)?;
        }
        Ok(out)
    });
    scores_array(py, core(out)?, batch, vision_len)
}
