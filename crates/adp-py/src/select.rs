//! `adp.select`, `adp.select_batch`, `adp.keep_count`, `adp.view_quotas`: which vision
//! tokens to keep (SPEC §6), over `adp_core::select`.

use adp_core::select::{self as core_select, BatchMode, SelectConfig};
use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyInt, PyList, PyString, PyTuple};

use crate::errors::{self, core};
use crate::{args, convert};

/// The most view weights a split may hold.
const MAX_WEIGHTS: usize = 1 << 16;

/// View weights: `None`, `"0.4:0.6"`, or a sequence of numbers.
fn split(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<f64>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    if let Ok(s) = obj.cast::<PyString>() {
        return core(core_select::parse_split(&convert::unicode(s, "split")?)).map(Some);
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut weights = Vec::new();
        for item in obj.try_iter()? {
            weights.push(args::float(&item?, "split")?);
        }
        return Ok(Some(weights));
    }
    // An array's length is read before its values: `(10**12, 0)` holds nothing but
    // would reserve 10¹² weights.
    if let Ok(n) = obj.len() {
        if n > MAX_WEIGHTS {
            return Err(errors::shape(
                "split",
                format!("one weight per view, at most {MAX_WEIGHTS}"),
                format!("{n} values"),
            ));
        }
    }
    obj.extract::<Vec<f64>>().map(Some).map_err(|_| {
        errors::input_type(
            "split",
            format!(
                "expected weights such as [0.4, 0.6] or \"0.4:0.6\", got {}",
                convert::type_name(obj)
            ),
        )
    })
}

/// View sizes: `None` (one view), an int `C` (`C` equal views), or a sequence of sizes.
fn views(obj: Option<&Bound<'_, PyAny>>, len: usize) -> PyResult<Option<Vec<usize>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    if obj.is_instance_of::<PyInt>() {
        let count = args::uint(obj, "views", u64::from(u32::MAX))? as usize;
        if count == 0 || count > len || len % count != 0 {
            return Err(errors::shape(
                "views",
                format!("a number of equal views dividing the {len} vision tokens"),
                count,
            ));
        }
        return Ok(Some(vec![len / count; count]));
    }
    args::view_sizes(obj).map(Some)
}

#[allow(clippy::too_many_arguments)]
fn config(
    ratio: f64,
    len: usize,
    views_arg: Option<&Bound<'_, PyAny>>,
    split_arg: Option<&Bound<'_, PyAny>>,
    rounding_arg: &str,
    order_arg: &str,
    batch: BatchMode,
) -> PyResult<SelectConfig> {
    Ok(SelectConfig {
        ratio,
        rounding: args::choice(rounding_arg, "rounding")?,
        order: args::choice(order_arg, "order")?,
        split: split(split_arg)?,
        views: views(views_arg, len)?,
        batch,
    })
}

fn to_i64(indices: Vec<usize>) -> Vec<i64> {
    // Indices are below the number of tokens, which the core bounds by u32::MAX.
    indices.into_iter().map(|i| i as i64).collect()
}

/// Selects the vision tokens to keep from `scores` `(L_vis,)` (SPEC §6): `k` tokens in
/// all, `max(1, round(ratio·L_vis))` with round-half-to-even (`rounding="official"`) or
/// `⌊ratio·L_vis⌋` (`"paper"`), shared between the views (`views`: sizes such as
/// `[256, 256]`, or a number of equal views; default one view) by the weights `split`
/// (`[0.4, 0.6]` or `"0.4:0.6"`; default equal) as the reference does (or with floors,
/// `"paper"`), then the top `k_c` of each view, larger score first and equal scores by
/// lower index. Returns `int64` indices into the vision sequence, ascending
/// (`order="position"`) or by descending score (`order="score"`). NaN scores raise.
#[pyfunction]
#[pyo3(
    signature = (scores, ratio, views = None, split = None, rounding = String::from("official"), order = String::from("position")),
    text_signature = "(scores, ratio, views=None, split=None, rounding='official', order='position')"
)]
pub fn select<'py>(
    py: Python<'py>,
    scores: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::ratio)] ratio: f64,
    views: Option<&Bound<'py, PyAny>>,
    split: Option<&Bound<'py, PyAny>>,
    #[pyo3(from_py_with = args::rounding)] rounding: String,
    #[pyo3(from_py_with = args::order)] order: String,
) -> PyResult<Bound<'py, PyAny>> {
    let (rounding, order) = (rounding.as_str(), order.as_str());
    let array = convert::f32_array(scores, "scores")?;
    let &[len] = array.shape() else {
        return Err(errors::shape(
            "scores",
            "a 1-D array (L_vis,) (use select_batch for a batch)",
            format!("shape {}", convert::shape_str(array.shape())),
        ));
    };
    let config = config(ratio, len, views, split, rounding, order, BatchMode::Sample)?;
    let data = array.slice("scores")?;
    let kept = py.detach(|| core_select::select(data, &config));
    Ok(to_i64(core(kept)?).into_pyarray(py).into_any())
}

/// `select` for a batch of score rows `(B, L_vis)`: every sample its own selection, or,
/// with `batch_mean=True`, one selection from the scores averaged over the batch (the
/// reference's behaviour) repeated for every sample. Returns `int64` `(B, k)`.
#[pyfunction]
#[pyo3(
    signature = (scores, ratio, views = None, split = None, rounding = String::from("official"), order = String::from("position"), batch_mean = false),
    text_signature = "(scores, ratio, views=None, split=None, rounding='official', order='position', batch_mean=False)"
)]
#[allow(clippy::too_many_arguments)]
pub fn select_batch<'py>(
    py: Python<'py>,
    scores: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::ratio)] ratio: f64,
    views: Option<&Bound<'py, PyAny>>,
    split: Option<&Bound<'py, PyAny>>,
    #[pyo3(from_py_with = args::rounding)] rounding: String,
    #[pyo3(from_py_with = args::order)] order: String,
    #[pyo3(from_py_with = args::batch_mean)] batch_mean: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let (rounding, order) = (rounding.as_str(), order.as_str());
    let array = convert::f32_array(scores, "scores")?;
    let &[batch, len] = array.shape() else {
        return Err(errors::shape(
            "scores",
            "a 2-D array (B, L_vis)",
            format!("shape {}", convert::shape_str(array.shape())),
        ));
    };
    let mode = if batch_mean {
        BatchMode::Mean
    } else {
        BatchMode::Sample
    };
    let config = config(ratio, len, views, split, rounding, order, mode)?;
    let plan = core(config.plan(len))?;
    let kept_per_row = plan.kept();
    let data = array.slice("scores")?;
    let rows = py.detach(|| {
        if batch == 0 {
            return Ok(Vec::new());
        }
        plan.select_batch(data, batch)
    });
    let flat: Vec<usize> = core(rows)?.into_iter().flatten().collect();
    let out = to_i64(flat).into_pyarray(py);
    Ok(out.reshape([batch, kept_per_row])?.into_any())
}

/// The total number of tokens to keep of `length` (SPEC §6): `max(1, round(ratio·length))`
/// with round-half-to-even (`"official"`), or `⌊ratio·length⌋` (`"paper"`).
#[pyfunction]
#[pyo3(
    signature = (ratio, length, rounding = String::from("official")),
    text_signature = "(ratio, length, rounding='official')"
)]
pub fn keep_count(
    #[pyo3(from_py_with = args::ratio)] ratio: f64,
    #[pyo3(from_py_with = args::length)] length: usize,
    #[pyo3(from_py_with = args::rounding)] rounding: String,
) -> PyResult<usize> {
    errors::core_named(
        core_select::keep_count(ratio, length, args::choice(&rounding, "rounding")?),
        &[("scores", "length")],
    )
}

/// The per-view quotas `k_c` for a total `k` over views of sizes `views` with weights
/// `split` (SPEC §6): official: `max(1, round(k·p_c))`, the sum repaired in descending
/// weight, then clipped to the view sizes; paper: `⌊p_c·k⌋`. They depend on shapes only,
/// so they can be computed once and reused (as `adp.torch` does).
#[pyfunction]
#[pyo3(
    signature = (k, views, split = None, rounding = String::from("official")),
    text_signature = "(k, views, split=None, rounding='official')"
)]
pub fn view_quotas(
    #[pyo3(from_py_with = args::k)] k: usize,
    #[pyo3(from_py_with = args::view_sizes)] views: Vec<usize>,
    split: Option<&Bound<'_, PyAny>>,
    #[pyo3(from_py_with = args::rounding)] rounding: String,
) -> PyResult<Vec<usize>> {
    let split = self::split(split)?;
    errors::core_named(
        core_select::view_quotas(
            k,
            &views,
            split.as_deref(),
            args::choice(&rounding, "rounding")?,
        ),
        &[("ratio", "k"), ("scores", "views")],
    )
}
