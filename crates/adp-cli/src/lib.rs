//! # adp-cli
//!
//! Replays and audits ADP gate decisions from MCAP robot logs: the `adp-cli` binary, and
//! the library behind it (used by the project's benchmarks and tests).
//!
//! - [`engine`]: the gate loop over a log's chunks and poses (SPEC §1 windows, §4 gate);
//! - [`replay`]: one log from bytes to decisions, choosing the source of motion, feeding an
//!   [`replay::Observer`];
//! - [`audit`]: logged decisions against replayed ones, window by window;
//! - [`render`]: table, JSON Lines, CSV, SVG figure, summaries;
//! - [`cost`]: the FLOPs estimate of a replay (SPEC §7);
//! - [`output`]: output files that never touch an input, written whole or not at all;
//! - [`episode`]: one replayed episode as a row of a fleet's table, and totals per task;
//! - [`cli`] and [`commands`]: the command line; [`run`] (in [`entry`]) is the whole of
//!   `adp-cli`, called by the binary and by the `adp-py` wheel's `adp-cli` command, and
//!   maps [`Outcome`]s to exit codes.
//!
//! ```
//! use adp_cli::replay::{Ignore, Setup, Source, replay};
//! use adp_log::EpisodeWriter;
//!
//! let mut w = EpisodeWriter::new(std::io::Cursor::new(Vec::new()))?;
//! w.write_pose(0, [0.0, 0.0, 0.0], None)?;
//! for i in 0..4u64 {
//!     w.write_chunk(10 * i + 1, &[[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 2])?;
//!     for k in 1..=2 {
//!         w.write_pose(10 * i + 1 + k, [0.01 * (2 * i + k) as f64, 0.0, 0.0], None)?;
//!     }
//! }
//! let bytes = w.finish()?.into_inner();
//! let report = replay(&Source::Bytes(bytes.into()), &Setup::preset("official")?, &mut Ignore)?;
//! assert_eq!(report.tally.decisions, 4);
//! # Ok::<(), anyhow::Error>(())
//! ```

pub mod audit;
pub mod cli;
pub mod commands;
pub mod cost;
pub mod engine;
pub mod entry;
pub mod episode;
pub mod outcome;
pub mod output;
pub mod render;
pub mod replay;

pub use entry::run;
pub use outcome::Outcome;
