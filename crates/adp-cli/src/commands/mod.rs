//! The subcommands: each exposes `run(args) -> Result<Outcome>`.

pub mod inspect;
pub mod replay;
