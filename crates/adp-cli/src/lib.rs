//! # adp-cli
//!
//! Replays and audits ADP gate decisions from MCAP robot logs: the `adp-cli` binary, and
//! the library behind it. The replay itself is `adp-replay`'s; this crate is the command
//! line over it: arguments in, rendered decisions and summaries out, exit codes.
//!
//! - [`cli`]: the arguments (clap), the exit codes, and their conversion into
//!   `adp_replay::ReplayOptions`;
//! - [`commands`]: `replay` and `inspect`, orchestration only;
//! - [`render`]: table, JSON Lines, CSV, SVG figure, summaries, diagnostics;
//! - [`output`]: output files that never touch an input, written whole or not at all;
//! - [`progress`]: the progress bar of large files on a terminal;
//! - [`signals`]: SIGINT and SIGTERM remove the outputs' temporary files (the binary's);
//! - [`run`] (in [`entry`]): the whole of `adp-cli`, called by the binary and by the
//!   `adp-py` wheel's `adp-cli` command, mapping outcomes to exit codes.
//!
//! ```
//! assert_eq!(adp_cli::run(["adp-cli", "--version"]), 0);
//! ```

/// `eprintln!` that never panics: a line of diagnostics for stderr, dropped when stderr
/// is closed or full (`2>/dev/full`, `2>&1 | true`), so that the exit code stays the
/// run's own (0–3), never a panic's 101.
macro_rules! diag {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr().lock(), $($arg)*);
    }};
}

/// `eprint!` that never panics (see `diag!`).
macro_rules! diag_text {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stderr().lock(), $($arg)*);
    }};
}

pub mod cli;
pub mod commands;
pub mod entry;
pub mod output;
pub mod progress;
pub mod render;
pub mod signals;

pub use entry::run;
