//! `adp-cli`: replay and audit ADP gate decisions from MCAP robot logs.
//!
//! All of it is in the library ([`adp_cli::run`]), which the `adp-py` wheel's `adp-cli`
//! command calls too.

use std::process::ExitCode;

fn main() -> ExitCode {
    adp_cli::signals::install();
    ExitCode::from(adp_cli::run(std::env::args_os()))
}
