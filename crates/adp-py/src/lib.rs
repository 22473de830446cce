//! Python bindings of adp: the `adp._adp` extension module of the `adp-py` wheel (import
//! name `adp`).
//!
//! A thin layer: every rule lives in `adp-core` (and `adp-log`); this crate converts
//! arguments, releases the GIL around the heavy calls, and maps errors to Python
//! exceptions in one place ([`errors`]). One file per class group:
//!
//! - [`gate`]: `Gate`, `Decision` (SPEC §1–4);
//! - [`score`]: `Query`, `score`, `score_hidden` (SPEC §5);
//! - [`select`]: `select`, `select_batch`, `keep_count`, `view_quotas` (SPEC §6);
//! - [`flops`]: `flops`, `flops_model` (SPEC §7);
//! - [`logger`]: `EpisodeLogger` (MCAP logs through `adp-log`);
//! - [`replay`]: `replay`, `Replay` (a log through a gate and its audit, as `adp-cli replay`);
//! - [`cli`]: `cli_main` and `cli_signals`, the `adp-cli` command line of the wheel;
//! - [`convert`]: arrays in (in place when possible), JSON-like values in and out;
//! - [`args`]: scalar arguments read with adp's exceptions.
//!
//! The Python package `adp` re-exports all of it; its stubs are `python/adp/_adp.pyi`.

pub mod args;
pub mod cli;
pub mod convert;
pub mod errors;
pub mod flops;
pub mod gate;
pub mod logger;
pub mod replay;
pub mod score;
pub mod select;

use pyo3::prelude::*;

/// adp's Rust core: the ADP gate, the vision-token selector and the cost model.
#[pymodule(gil_used = false)]
pub mod _adp {
    #[pymodule_export]
    use crate::cli::{cli_main, cli_signals};
    #[pymodule_export]
    use crate::flops::{flops, flops_model};
    #[pymodule_export]
    use crate::gate::{PyDecision, PyGate};
    #[pymodule_export]
    use crate::logger::PyEpisodeLogger;
    #[pymodule_export]
    use crate::replay::{PyReplay, episode_columns, failed_report, replay, task_totals};
    #[pymodule_export]
    use crate::score::{PyQuery, score, score_hidden};
    #[pymodule_export]
    use crate::select::{keep_count, select, select_batch, view_quotas};

    use pyo3::prelude::*;

    #[pymodule_init]
    fn init(m: &Bound<'_, PyModule>) -> PyResult<()> {
        m.add("__version__", env!("CARGO_PKG_VERSION"))
    }
}
