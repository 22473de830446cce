//! `adp-cli`: replay and audit ADP gate decisions from MCAP robot logs.
//!
//! The one place that turns an outcome into an exit code (see `adp-cli --help`): results go
//! to stdout, diagnostics to stderr, and an error prints `Error: {e:#}` and exits 2.

use std::process::ExitCode;

use adp_cli::cli::{Cli, Command};
use adp_cli::commands;
use clap::Parser;
use clap::error::ErrorKind;

fn broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return match e.kind() {
                ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => ExitCode::SUCCESS,
                _ => ExitCode::from(2),
            };
        }
    };
    let result = match &cli.command {
        Command::Replay(args) => commands::replay::run(args),
        Command::Inspect(args) => commands::inspect::run(args),
    };
    match result {
        Ok(outcome) => ExitCode::from(outcome.exit_code()),
        // A reader that went away (`adp-cli replay … | head`) is not an error.
        Err(e) if broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:#}");
            ExitCode::from(2)
        }
    }
}
