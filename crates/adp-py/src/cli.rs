//! `adp._adp.cli_main`: the `adp-cli` command line in the wheel, the same Rust code as the
//! cargo-built binary (`adp_cli::run`).
//!
//! The console command `adp-cli` (`adp._cli:main`) flushes Python's streams, gives SIGINT
//! back its default action (so that Ctrl-C stops the process as it stops the binary) and
//! exits with the code this returns.

use pyo3::prelude::*;

/// Runs `adp-cli` with `argv` (the program's name first) in this process, with the GIL
/// released, and returns its exit code (0 agreement, 1 audit mismatch, 2 bad input or
/// usage, 3 damaged file). Output goes straight to the process's stdout and stderr.
#[pyfunction]
pub fn cli_main(py: Python<'_>, argv: Vec<std::ffi::OsString>) -> u8 {
    py.detach(|| adp_cli::run(argv))
}
