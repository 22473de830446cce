//! The one bridge from adp's Rust errors to Python exceptions.
//!
//! The exception classes live in the pure-Python module `adp._errors` (so that they can
//! inherit from two bases, `AdpError` and a built-in such as `ValueError`); this module
//! imports them lazily and maps every Rust error variant to one of them:
//!
//! | Rust                               | Python                                      |
//! |------------------------------------|---------------------------------------------|
//! | `adp_core::Error::Shape`           | `adp.ShapeError(AdpError, ValueError)`      |
//! | `adp_core::Error::Value`           | `adp.InvalidValueError(AdpError, ValueError)` |
//! | `adp_core::Error::Config`          | `adp.ConfigError(AdpError, ValueError)`     |
//! | an input of the wrong kind          | `adp.InputTypeError(AdpError, TypeError)`   |
//! | `adp_log::Error::Invalid`          | `adp.InvalidValueError(AdpError, ValueError)` |
//! | any other `adp_log::Error`         | `adp.LogError(AdpError, OSError)`           |

use pyo3::PyErr;
use pyo3::import_exception;

import_exception!(adp._errors, AdpError);
import_exception!(adp._errors, ShapeError);
import_exception!(adp._errors, InvalidValueError);
import_exception!(adp._errors, ConfigError);
import_exception!(adp._errors, InputTypeError);
import_exception!(adp._errors, LogError);

/// A Rust error on its way to Python: `?` on an `adp_core` or `adp_log` result inside a
/// binding turns it into the matching exception (see the module docs).
#[derive(Debug)]
pub enum Bridge {
    /// An error of the core crate.
    Core(adp_core::Error),
    /// An error of the log crate.
    Log(adp_log::Error),
}

impl From<adp_core::Error> for Bridge {
    fn from(e: adp_core::Error) -> Self {
        Bridge::Core(e)
    }
}

impl From<adp_log::Error> for Bridge {
    fn from(e: adp_log::Error) -> Self {
        Bridge::Log(e)
    }
}

impl From<Bridge> for PyErr {
    fn from(bridge: Bridge) -> PyErr {
        match bridge {
            Bridge::Core(e) => {
                let message = e.to_string();
                match e {
                    adp_core::Error::Shape { .. } => ShapeError::new_err(message),
                    adp_core::Error::Value { .. } => InvalidValueError::new_err(message),
                    adp_core::Error::Config(_) => ConfigError::new_err(message),
                    _ => AdpError::new_err(message),
                }
            }
            Bridge::Log(e @ adp_log::Error::Invalid { .. }) => {
                InvalidValueError::new_err(e.to_string())
            }
            Bridge::Log(e) => LogError::new_err(format!("{:#}", anyhow::Error::from(e))),
        }
    }
}

/// Converts an `adp_core` result into a `PyResult` through [`Bridge`].
pub fn core<T>(result: adp_core::Result<T>) -> pyo3::PyResult<T> {
    result.map_err(|e| Bridge::Core(e).into())
}

/// Like [`core`], for a function whose core error names an argument the Python function
/// calls otherwise (`keep_count`'s `length` is the core's `scores`, `view_quotas`' `k` its
/// `ratio`): each `(core name, Python name)` of `names` is renamed in the message.
pub fn core_named<T>(
    result: adp_core::Result<T>,
    names: &[(&'static str, &'static str)],
) -> pyo3::PyResult<T> {
    let rename = |name: &'static str| {
        names
            .iter()
            .find(|(from, _)| *from == name)
            .map_or(name, |(_, to)| *to)
    };
    core(result.map_err(|e| match e {
        adp_core::Error::Value { name, message } => adp_core::Error::Value {
            name: rename(name),
            message,
        },
        adp_core::Error::Shape {
            name,
            expected,
            got,
        } => adp_core::Error::Shape {
            name: rename(name),
            expected,
            got,
        },
        other => other,
    }))
}

/// Converts an `adp_log` result into a `PyResult` through [`Bridge`].
pub fn log<T>(result: adp_log::Result<T>) -> pyo3::PyResult<T> {
    result.map_err(|e| Bridge::Log(e).into())
}

/// A [`ShapeError`] about argument `name`: `"{name}: expected {expected}, got {got}"`,
/// the same wording as `adp_core::Error::Shape`.
pub fn shape(name: &str, expected: impl std::fmt::Display, got: impl std::fmt::Display) -> PyErr {
    ShapeError::new_err(format!("{name}: expected {expected}, got {got}"))
}

/// An [`InvalidValueError`] about argument `name`.
pub fn value(name: &str, message: impl std::fmt::Display) -> PyErr {
    InvalidValueError::new_err(format!("{name}: {message}"))
}

/// An [`InputTypeError`] about argument `name`.
pub fn input_type(name: &str, message: impl std::fmt::Display) -> PyErr {
    InputTypeError::new_err(format!("{name}: {message}"))
}

/// A [`ConfigError`].
pub fn config(message: impl std::fmt::Display) -> PyErr {
    ConfigError::new_err(format!("config: {message}"))
}
