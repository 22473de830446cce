//! The command line's entry point: arguments in, exit code out.
//!
//! The `adp-cli` binary is `main() { exit(run(args_os())) }`, and the `adp-py` wheel's
//! `adp-cli` console command calls the same function through `adp._adp.cli_main`, so both
//! parse, print and exit alike: results go to stdout, diagnostics to stderr, and an error
//! prints `Error: {e:#}` and exits 2 (see [`EXIT_CODES`](crate::cli::EXIT_CODES)).

use std::ffi::OsString;
use std::io::Write;

use clap::Parser;
use clap::error::ErrorKind;

use crate::cli::{Cli, Command};
use crate::commands;

/// Whether `e` is a write to a reader that went away: an I/O error, the replay library's
/// observer error, or a JSON writer's (serde_json keeps the I/O error inside its own, out
/// of the error chain).
fn broken_pipe(e: &anyhow::Error) -> bool {
    use std::io::ErrorKind::BrokenPipe;
    if e.downcast_ref::<crate::output::Unwritten>().is_some() {
        return false; // an output file's reader, not stdout's
    }
    e.chain().any(|c| {
        let io = c.downcast_ref::<std::io::Error>().or_else(|| {
            c.downcast_ref::<adp_replay::ReplayError>()
                .and_then(adp_replay::ReplayError::observer_io)
        });
        io.is_some_and(|io| io.kind() == BrokenPipe)
            || c.downcast_ref::<serde_json::Error>()
                .is_some_and(|j| j.io_error_kind() == Some(BrokenPipe))
    })
}

/// Runs `adp-cli` with `args` (the program's name first, as `std::env::args_os` gives it)
/// and returns the exit code. Stdout is flushed before it returns, so a host process that
/// goes on (a Python interpreter) loses nothing.
///
/// ```
/// assert_eq!(adp_cli::run(["adp-cli", "--version"]), 0);
/// assert_eq!(adp_cli::run(["adp-cli", "replay", "/nonexistent.mcap"]), 2);
/// ```
pub fn run<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let code = dispatch(args);
    let _ = std::io::stdout().flush();
    code
}

fn dispatch<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            if e.use_stderr() {
                // An argument error quotes the value given: escaped, as everything else
                // adp-cli prints (a value may come from a log's topic or a file name).
                let text = e.render().to_string();
                diag_text!("{}", crate::render::text::escape_lines(&text));
            } else {
                let _ = e.print(); // --help, --version
            }
            return match e.kind() {
                ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => 0,
                _ => 2,
            };
        }
    };
    let result = match &cli.command {
        Command::Replay(args) => commands::replay::run(args),
        Command::Inspect(args) => commands::inspect::run(args),
    };
    match result {
        Ok(outcome) => outcome.exit_code(),
        // A reader that went away (`adp-cli replay … | head`) is not an error.
        Err(e) if broken_pipe(&e) => 0,
        Err(e) => {
            let line = format!("Error: {e:#}");
            diag!("{}", crate::render::text::escape_lines(&line));
            2
        }
    }
}
