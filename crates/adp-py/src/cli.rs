//! `adp._adp.cli_main`: the `adp-cli` command line in the wheel, the same Rust code as the
//! cargo-built binary (`adp_cli::run`).
//!
//! The console command `adp-cli` (`adp._cli:main`) flushes Python's streams, gives SIGINT
//! back its default action, installs the binary's signal thread ([`cli_signals`]: on
//! SIGINT, SIGTERM or SIGHUP the outputs' temporary files are removed, then the process
//! ends as the signal would end it, as the binary does) and exits with the code
//! [`cli_main`] returns.

use pyo3::prelude::*;

/// Runs `adp-cli` with `argv` (the program's name first) in this process, with the GIL
/// released, and returns its exit code (0 agreement, 1 audit mismatch, 2 bad input or
/// usage, 3 damaged file). Output goes straight to the process's stdout and stderr. A
/// panic ends the command as it ends the binary: its message on stderr (the panic hook)
/// and exit code 101, not a Python traceback and 1.
#[pyfunction]
pub fn cli_main(py: Python<'_>, argv: Vec<std::ffi::OsString>) -> u8 {
    py.detach(|| std::panic::catch_unwind(|| adp_cli::run(argv)).unwrap_or(PANICKED))
}

/// The exit code of a Rust program that panicked (the binary's, when a panic unwinds out
/// of `main`).
const PANICKED: u8 = 101;

/// Installs the `adp-cli` binary's signal thread in this process
/// (`adp_cli::signals::install`): on SIGINT, SIGTERM or SIGHUP every temporary output
/// file is removed, then the process ends as the signal would have ended it. For the
/// console command, which owns its process: the handlers stay until the process ends.
#[pyfunction]
pub fn cli_signals() {
    adp_cli::signals::install();
}
