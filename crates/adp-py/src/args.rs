//! Scalar arguments (integers, floats, strings, names of a choice) read with adp's
//! exceptions.
//!
//! pyo3's own extraction raises a bare `TypeError` or `OverflowError` (`Gate(None)`,
//! `history_limit=-1`, `decide("x")`); every argument here is read through these
//! functions instead (`#[pyo3(from_py_with = …)]`), so that a wrong kind is an
//! `adp.InputTypeError` and an out-of-range number an `adp.InvalidValueError`, both
//! naming the argument, and the value is quoted at most [`adp_core::error::BRIEF_CHARS`]
//! characters long. A `bool` is not a number here (Python's `True` is an `int`, and
//! pyo3 reads it as 1): an integer or float argument given `True`, `False` or
//! `numpy.bool_` is an `adp.InputTypeError`, as a bool argument given `1` is.

use std::str::FromStr;

use adp_core::error::brief;
use pyo3::exceptions::PyOverflowError;
use pyo3::prelude::*;
use pyo3::types::{PyFloat, PyInt, PyString};
use strum::VariantArray;

use crate::convert;
use crate::errors;

/// The value as Python prints it, cut short.
fn shown(obj: &Bound<'_, PyAny>) -> String {
    match obj.repr() {
        Ok(r) => brief(&r.to_string_lossy()),
        Err(_) => convert::type_name(obj),
    }
}

/// Whether `obj` is an integer for Python (`int`, NumPy integers: `__index__`).
fn is_integer(obj: &Bound<'_, PyAny>) -> bool {
    obj.is_instance_of::<PyInt>() || obj.hasattr("__index__").unwrap_or(false)
}

/// A non-negative integer argument no larger than `max`.
pub fn uint(obj: &Bound<'_, PyAny>, name: &str, max: u64) -> PyResult<u64> {
    uint_in(obj, name, 0, max)
}

/// An integer argument in `min..=max` (a bool is not one); the message of a value
/// outside states that range.
pub fn uint_in(obj: &Bound<'_, PyAny>, name: &str, min: u64, max: u64) -> PyResult<u64> {
    if obj.is_instance_of::<PyFloat>() || convert::is_bool(obj) || !is_integer(obj) {
        return Err(errors::input_type(
            name,
            format!("expected an integer, got {}", convert::type_name(obj)),
        ));
    }
    match obj.extract::<u64>() {
        Ok(v) if (min..=max).contains(&v) => Ok(v),
        Ok(_) => Err(out_of_range(obj, name, min, max)),
        Err(e) if e.is_instance_of::<PyOverflowError>(obj.py()) => {
            Err(out_of_range(obj, name, min, max))
        }
        Err(_) => Err(errors::input_type(
            name,
            format!("expected an integer, got {}", convert::type_name(obj)),
        )),
    }
}

fn out_of_range(obj: &Bound<'_, PyAny>, name: &str, min: u64, max: u64) -> PyErr {
    errors::value(
        name,
        format!("must be in {min}..={max}, got {}", shown(obj)),
    )
}

/// A float argument (a Python `float` or `int`, a NumPy scalar; not a bool); NaN and
/// ±Inf pass (the callee decides what they mean).
pub fn float(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    if obj.is_instance_of::<PyString>() || obj.is_none() || convert::is_bool(obj) {
        return Err(errors::input_type(
            name,
            format!("expected a number, got {}", convert::type_name(obj)),
        ));
    }
    obj.extract::<f64>().map_err(|e| {
        if e.is_instance_of::<PyOverflowError>(obj.py()) {
            errors::value(name, format!("is too large for a float: {}", shown(obj)))
        } else {
            errors::input_type(
                name,
                format!("expected a number, got {}", convert::type_name(obj)),
            )
        }
    })
}

/// A string argument: a `str` that is valid Unicode (a lone surrogate such as `"\ud800"`
/// has no UTF-8 form: an [`errors::InvalidValueError`] naming the argument, not
/// Python's `UnicodeEncodeError`).
pub fn text(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<String> {
    match obj.cast::<PyString>() {
        Ok(s) => convert::unicode(s, name),
        Err(_) => Err(errors::input_type(
            name,
            format!("expected a str, got {}", convert::type_name(obj)),
        )),
    }
}

/// A name among the variants of `T` (`rounding="paper"`, `mode="observed"`), parsed by
/// `T`'s own `FromStr` (the spelling of its `Display`, config and logs). Every argument
/// that names a choice is read here, so each says the same when the name is unknown:
/// `rounding: expected 'official' or 'paper', got "x"`.
///
/// # Errors
/// `adp.InvalidValueError` naming the argument and the choices.
pub fn choice<T>(value: &str, name: &str) -> PyResult<T>
where
    T: VariantArray + FromStr + Copy + Into<&'static str>,
{
    value.parse().map_err(|_| {
        errors::value(
            name,
            format!(
                "expected {}, got {}",
                alternatives(T::VARIANTS),
                brief(&format!("{value:?}"))
            ),
        )
    })
}

/// `'a'`, `'a' or 'b'`, `'a', 'b' or 'c'`.
fn alternatives<T: Copy + Into<&'static str>>(all: &[T]) -> String {
    let names: Vec<String> = all.iter().map(|&v| format!("'{}'", v.into())).collect();
    match names.split_last() {
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
        None => String::new(),
    }
}

/// A bool argument (`True`/`False`, `numpy.bool_`).
pub fn boolean(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<bool> {
    obj.extract::<bool>().map_err(|_| {
        errors::input_type(
            name,
            format!("expected a bool, got {}", convert::type_name(obj)),
        )
    })
}

/// Defines `fn $f(obj) -> PyResult<T>` reading argument `$name` with a function above,
/// for `#[pyo3(from_py_with = …)]` (which passes the object only).
macro_rules! reader {
    ($f:ident: u64 = $name:literal) => {
        #[doc = concat!("Reads argument `", $name, "`.")]
        pub fn $f(obj: &Bound<'_, PyAny>) -> PyResult<u64> {
            uint(obj, $name, u64::MAX)
        }
    };
    ($f:ident: usize = $name:literal) => {
        #[doc = concat!("Reads argument `", $name, "`.")]
        pub fn $f(obj: &Bound<'_, PyAny>) -> PyResult<usize> {
            let v = uint(obj, $name, usize::MAX as u64)?;
            Ok(usize::try_from(v).unwrap_or(usize::MAX))
        }
    };
    ($f:ident: u32 = $name:literal) => {
        #[doc = concat!("Reads argument `", $name, "`.")]
        pub fn $f(obj: &Bound<'_, PyAny>) -> PyResult<u32> {
            let v = uint(obj, $name, u64::from(u32::MAX))?;
            Ok(u32::try_from(v).unwrap_or(u32::MAX))
        }
    };
    ($f:ident: f64 = $name:literal) => {
        #[doc = concat!("Reads argument `", $name, "`.")]
        pub fn $f(obj: &Bound<'_, PyAny>) -> PyResult<f64> {
            float(obj, $name)
        }
    };
    ($f:ident: String = $name:literal) => {
        #[doc = concat!("Reads argument `", $name, "`.")]
        pub fn $f(obj: &Bound<'_, PyAny>) -> PyResult<String> {
            text(obj, $name)
        }
    };
    ($f:ident: Option<$t:ident> = $name:literal) => {
        #[doc = concat!("Reads argument `", $name, "`.")]
        pub fn $f(obj: &Bound<'_, PyAny>) -> PyResult<Option<$t>> {
            reader!(inner: $t = $name);
            if obj.is_none() {
                Ok(None)
            } else {
                inner(obj).map(Some)
            }
        }
    };
}

reader!(preset: String = "preset");
reader!(history_limit: Option<usize> = "history_limit");
reader!(limit: usize = "limit");
reader!(delta: Option<f64> = "delta");
/// `window` of a decision: windows are numbered from 1.
pub fn window(obj: &Bound<'_, PyAny>) -> PyResult<u64> {
    uint_in(obj, "window", 1, u64::MAX)
}
reader!(state: String = "state");
reader!(reason: String = "reason");
reader!(raw: Option<String> = "raw");
reader!(streak: u32 = "streak");
reader!(compression: String = "compression");
reader!(time_ns: Option<u64> = "time_ns");
reader!(index: Option<u64> = "index");
reader!(step: Option<u64> = "step");
reader!(heads: usize = "heads");
reader!(kv_heads: Option<usize> = "kv_heads");
reader!(eps: f64 = "eps");
reader!(ratio: f64 = "ratio");
reader!(pruned_share: f64 = "pruned_share");
reader!(rounding: String = "rounding");
reader!(order: String = "order");
reader!(scoring: String = "scoring");
reader!(name: String = "name");
reader!(length: usize = "length");
reader!(k: usize = "k");
reader!(mode: Option<String> = "mode");
/// `omega`, the chunk length: `None`, or at least 1 (and no more than a `usize` holds).
pub fn omega(obj: &Bound<'_, PyAny>) -> PyResult<Option<usize>> {
    if obj.is_none() {
        return Ok(None);
    }
    let v = uint_in(obj, "omega", 1, usize::MAX as u64)?;
    Ok(Some(usize::try_from(v).unwrap_or(usize::MAX)))
}
reader!(actions_topic: Option<String> = "actions_topic");
reader!(pose_topic: Option<String> = "pose_topic");
reader!(decision_topic: Option<String> = "decision_topic");
reader!(model: String = "model");
reader!(replay_ratio: Option<f64> = "ratio");
reader!(tolerance: f64 = "tolerance");
reader!(label: Option<String> = "label");
reader!(path_text: String = "path");
reader!(error_text: String = "error");

/// `no_audit`: a bool.
pub fn no_audit(obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    boolean(obj, "no_audit")
}

/// `overwrite`: a bool.
pub fn overwrite(obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    boolean(obj, "overwrite")
}

/// `batch_mean`: a bool (or anything with a truth value NumPy gives, `numpy.bool_`).
pub fn batch_mean(obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    boolean(obj, "batch_mean")
}

/// `views` of `view_quotas`: a sequence of view sizes.
pub fn view_sizes(obj: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    if obj.is_instance_of::<PyString>() {
        return Err(errors::input_type(
            "views",
            "expected view sizes such as [256, 256], got str",
        ));
    }
    let n = obj.len().map_err(|_| {
        errors::input_type(
            "views",
            format!(
                "expected view sizes such as [256, 256], got {}",
                convert::type_name(obj)
            ),
        )
    })?;
    let mut sizes = Vec::with_capacity(n.min(1 << 16));
    for item in obj.try_iter()? {
        sizes.push(uint(&item?, "views", usize::MAX as u64)? as usize);
    }
    Ok(sizes)
}
