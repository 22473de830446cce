//! Conversions at the Python boundary: arrays in, arrays and JSON-like values out.
//!
//! # Arrays
//!
//! A NumPy array of the expected dtype (`float32`; for action chunks also `float64`)
//! that is C-contiguous and aligned is read in place, without a copy; a contiguous CPU
//! torch tensor arrives as such an array through `tensor.detach().numpy()` (also no
//! copy). Anything else (another dtype, a strided view, a list, a tensor on another
//! device or in `bfloat16`) is converted once by `adp._convert.as_array`, which says in
//! its error which argument could not be read.

use numpy::{
    Element, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::{Map, Number, Value};

use crate::errors;

/// A read-only view of a C-contiguous array and its shape.
pub struct Array<'py, T: Element> {
    array: PyReadonlyArrayDyn<'py, T>,
}

impl<'py, T: Element> Array<'py, T> {
    /// The array's shape.
    pub fn shape(&self) -> &[usize] {
        self.array.shape()
    }

    /// Number of dimensions.
    pub fn ndim(&self) -> usize {
        self.array.ndim()
    }

    /// The elements in row-major order (the view was checked to be contiguous).
    pub fn slice(&self, name: &str) -> PyResult<&[T]> {
        self.array
            .as_slice()
            .map_err(|e| errors::input_type(name, format!("cannot be read in place: {e}")))
    }
}

/// Tries to read `obj` in place as a C-contiguous array of `T`.
fn in_place<'py, T: Element>(obj: &Bound<'py, PyAny>) -> Option<Array<'py, T>> {
    let array = obj.cast::<PyArrayDyn<T>>().ok()?;
    if !array.is_c_contiguous() {
        return None;
    }
    let array = array.try_readonly().ok()?;
    array.as_slice().ok()?;
    Some(Array { array })
}

/// `adp._convert.as_array`, imported once.
fn converter(py: Python<'_>) -> PyResult<&Bound<'_, PyAny>> {
    static AS_ARRAY: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
    AS_ARRAY.import(py, "adp._convert", "as_array")
}

/// Reads argument `name` as an array of `T` (`dtype` is its NumPy name): in place when it
/// already is a C-contiguous aligned `T` array, else converted once (see the module
/// docs).
pub fn array<'py, T: Element>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    dtype: &str,
) -> PyResult<Array<'py, T>> {
    if let Some(array) = in_place(obj) {
        return Ok(array);
    }
    let py = obj.py();
    let converted = converter(py)?.call1((obj, name, dtype))?;
    in_place(&converted).ok_or_else(|| {
        errors::input_type(
            name,
            format!("could not be converted to a C-contiguous {dtype} array"),
        )
    })
}

/// Reads argument `name` as a `float32` array.
pub fn f32_array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Array<'py, f32>> {
    array::<f32>(obj, name, "float32")
}

/// An action chunk: `float32` or `float64`, read in place; anything else converted to
/// `float64`.
pub enum Floats<'py> {
    /// `float32` values.
    F32(Array<'py, f32>),
    /// `float64` values.
    F64(Array<'py, f64>),
}

impl<'py> Floats<'py> {
    /// Reads argument `name`.
    pub fn read(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Self> {
        if let Some(a) = in_place::<f32>(obj) {
            return Ok(Floats::F32(a));
        }
        array::<f64>(obj, name, "float64").map(Floats::F64)
    }

    /// The array's shape.
    pub fn shape(&self) -> &[usize] {
        match self {
            Floats::F32(a) => a.shape(),
            Floats::F64(a) => a.shape(),
        }
    }
}

/// Formats a shape the way NumPy prints it: `(8, 7)`, `(3,)`, `()`.
pub fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Reads a fixed number of floats (a position, a quaternion) from any sequence of
/// numbers; bools (`[True, 0, 0]`, a NumPy bool array) are not numbers here.
pub fn floats<const N: usize>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    what: &str,
) -> PyResult<[f64; N]> {
    if let Ok(values) = obj.extract::<[f64; N]>() {
        if holds_bools(obj) {
            return Err(errors::input_type(
                name,
                format!("expected {N} numbers {what}, got bools"),
            ));
        }
        return Ok(values);
    }
    if obj.is_instance_of::<PyString>() {
        return Err(errors::input_type(
            name,
            format!("expected {N} numbers {what}, got str"),
        ));
    }
    match obj.len() {
        Ok(n) if n == N => Err(errors::input_type(
            name,
            format!(
                "expected {N} numbers {what}, got a {} holding other values",
                type_name(obj)
            ),
        )),
        Ok(n) => Err(errors::shape(
            name,
            format!("{N} numbers {what}"),
            format!("{n} values"),
        )),
        Err(_) => Err(errors::input_type(
            name,
            format!("expected {N} numbers {what}, got {}", type_name(obj)),
        )),
    }
}

/// Whether a sequence that was read as numbers holds a bool: an item of a list or tuple,
/// or the dtype of a NumPy array.
fn holds_bools(obj: &Bound<'_, PyAny>) -> bool {
    if let Ok(list) = obj.cast::<PyList>() {
        return list.iter().any(|item| is_bool(&item));
    }
    if let Ok(tuple) = obj.cast::<PyTuple>() {
        return tuple.iter().any(|item| is_bool(&item));
    }
    if let Ok(array) = obj.cast::<numpy::PyUntypedArray>() {
        if array.dtype().kind() != b'O' {
            return array.dtype().kind() == b'b';
        }
        // An object array: its items, as a list's.
        return obj
            .call_method0("ravel")
            .and_then(|flat| {
                flat.try_iter()
                    .map(|items| items.flatten().any(|i| is_bool(&i)))
            })
            .unwrap_or(false);
    }
    obj.try_iter()
        .map(|items| items.flatten().any(|item| is_bool(&item)))
        .unwrap_or(false)
}

/// Whether `obj` is a bool (`True`, `False`, `numpy.bool_`, a bool array), which is no
/// number here.
pub fn is_bool(obj: &Bound<'_, PyAny>) -> bool {
    if obj.is_instance_of::<PyBool>() {
        return true;
    }
    // A 0-d bool array (`np.array(True)`, or of dtype object holding a bool) is a
    // bool too.
    if let Ok(array) = obj.cast::<numpy::PyUntypedArray>() {
        return match array.dtype().kind() {
            b'b' => true,
            b'O' if array.ndim() == 0 => obj.call_method0("item").is_ok_and(|i| is_bool(&i)),
            _ => false,
        };
    }
    let ty = obj.get_type();
    let module = ty.module().map(|m| m.to_string()).unwrap_or_default();
    let name = ty.name().map(|n| n.to_string()).unwrap_or_default();
    module == "numpy" && (name == "bool" || name == "bool_")
}

/// The name of `obj`'s type, for messages.
pub fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .qualname()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// A JSON value as a Python object: objects become `dict`, arrays `list`, numbers `int` or
/// `float`, `null` `None`.
pub fn json_to_py<'py>(py: Python<'py>, value: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match value {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(json_to_py(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, v) in map {
                dict.set_item(k, json_to_py(py, v)?)?;
            }
            dict.into_any()
        }
    })
}

/// How deep a Python value converted to JSON may nest (the depth serde_json allows a
/// parsed document is 128): a deeper one, or one that contains itself
/// (`d["selector"] = d`), is a `ConfigError`, never a stack overflow.
pub const MAX_DEPTH: usize = 64;

/// A Python value (`None`, `bool`, `int`, `float`, `str`, lists, tuples, dicts with string
/// keys, NumPy scalars) as JSON, nested at most [`MAX_DEPTH`] deep. `name` is the
/// argument, for messages.
pub fn py_to_json(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Value> {
    to_json(obj, name, 0)
}

fn too_deep(name: &str) -> PyErr {
    errors::config(format!(
        "{name}: nested deeper than {MAX_DEPTH} levels (does the value contain itself?)"
    ))
}

fn to_json(obj: &Bound<'_, PyAny>, name: &str, depth: usize) -> PyResult<Value> {
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        if let Ok(i) = obj.extract::<i64>() {
            return Ok(Value::from(i));
        }
        if let Ok(u) = obj.extract::<u64>() {
            return Ok(Value::from(u));
        }
        let digits = obj.str().map(|s| s.to_string_lossy().into_owned());
        return Err(errors::config(format!(
            "{name}: integer {} is out of range",
            adp_core::error::brief(&digits.unwrap_or_default())
        )));
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return float_json(f.value(), name);
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return unicode(s, name).map(Value::String);
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        if depth >= MAX_DEPTH {
            return Err(too_deep(name));
        }
        let mut items = Vec::new();
        for item in obj.try_iter()? {
            items.push(to_json(&item?, name, depth + 1)?);
        }
        return Ok(Value::Array(items));
    }
    if let Ok(dict) = obj.cast::<PyDict>() {
        if depth >= MAX_DEPTH {
            return Err(too_deep(name));
        }
        return dict_entries(dict, name, depth + 1).map(Value::Object);
    }
    // NumPy scalars and other numbers: bool_, integers (via __index__), floats.
    let module = obj
        .get_type()
        .module()
        .map(|m| m.to_string())
        .unwrap_or_default();
    if module == "numpy" {
        if let Ok(b) = obj.extract::<bool>() {
            return Ok(Value::Bool(b));
        }
        if let Ok(i) = obj.extract::<i64>() {
            return Ok(Value::from(i));
        }
        if let Ok(f) = obj.extract::<f64>() {
            return float_json(f, name);
        }
    }
    Err(errors::input_type(
        name,
        format!(
            "expected None, a bool, a number, a string, a list or a dict, got {}",
            type_name(obj)
        ),
    ))
}

fn float_json(f: f64, name: &str) -> PyResult<Value> {
    Number::from_f64(f)
        .map(Value::Number)
        .ok_or_else(|| errors::config(format!("{name}: expected a finite number, got {f}")))
}

/// A `dict` with string keys as a JSON object (nested at most [`MAX_DEPTH`] deep).
pub fn dict_to_json(dict: &Bound<'_, PyDict>, name: &str) -> PyResult<Map<String, Value>> {
    dict_entries(dict, name, 1)
}

fn dict_entries(
    dict: &Bound<'_, PyDict>,
    name: &str,
    depth: usize,
) -> PyResult<Map<String, Value>> {
    let mut map = Map::new();
    for (k, v) in dict.iter() {
        let key: String = k.extract().map_err(|_| {
            errors::input_type(name, format!("keys must be strings, got {}", type_name(&k)))
        })?;
        let value = to_json(&v, &adp_core::error::brief(&key), depth)?;
        map.insert(key, value);
    }
    Ok(map)
}

/// The UTF-8 text of a Python `str`, or an [`errors::InvalidValueError`] naming `name`
/// when it holds a lone surrogate.
pub fn unicode(s: &Bound<'_, PyString>, name: &str) -> PyResult<String> {
    s.to_cow().map(std::borrow::Cow::into_owned).map_err(|_| {
        errors::value(
            name,
            "is not valid Unicode (it holds a lone surrogate such as '\\ud800')",
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_print_like_numpy() {
        assert_eq!(shape_str(&[8, 7]), "(8, 7)");
        assert_eq!(shape_str(&[3]), "(3,)");
        assert_eq!(shape_str(&[]), "()");
    }

    #[test]
    fn json_round_trips_through_python() {
        Python::initialize();
        Python::attach(|py| {
            let value = serde_json::json!({
                "a": [1, 2.5, null, true, "x"],
                "b": {"c": -3, "d": 18446744073709551615_u64},
            });
            let obj = json_to_py(py, &value).expect("to Python");
            let back = py_to_json(&obj, "value").expect("from Python");
            assert_eq!(back, value);
        });
    }
}
