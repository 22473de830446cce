//! # adp-replay
//!
//! Replays MCAP robot logs through the ADP gate and audits the decisions they hold: the
//! library under both front ends, `adp-cli replay` (which adds argument parsing,
//! rendering and exit codes) and the wheel's `adp.replay` / `adp.fleet`. It prints
//! nothing and knows no command line: settings come in as [`ReplayOptions`], results go
//! out as a [`FileReport`], to an [`Observer`] as they happen, and errors as
//! [`ReplayError`].
//!
//! - [`options`]: [`ReplayOptions`] and where its gate comes from ([`GateChoice`]); a
//!   config's notes come back as data;
//! - [`source`]: where a log's bytes come from ([`LogSource`]), who hears of them
//!   ([`Progress`]);
//! - [`replay`](mod@replay): one log from bytes to decisions, choosing the source of
//!   motion (SPEC §4);
//! - [`engine`]: the gate loop over a log's chunks and poses (SPEC §1 windows, §4 gate);
//! - [`audit`]: logged decisions against replayed ones, window by window;
//! - [`observer`]: [`Observer`], and the observers every front end uses ([`Tee`],
//!   [`Records`], [`LogDecisions`]);
//! - [`report`]: what a replay yields ([`FileReport`], [`Integrity`]) and its
//!   [`Outcome`] ([`outcome`]: the exit code it amounts to);
//! - [`episode`]: one replayed episode as a row of a fleet's table, and totals per task;
//! - [`columns`]: the decisions as a table (a column per field and per threshold);
//! - [`cost`]: the FLOPs estimate of a replay (SPEC §7);
//! - [`error`]: the one error type, [`ReplayError`].
//!
//! ```
//! use adp_replay::{Ignore, LogSource, ReplayOptions, replay};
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
//! let options = ReplayOptions::preset("official")?;
//! let report = replay(&LogSource::Bytes(bytes.into()), &options, &mut Ignore)?;
//! assert_eq!(report.tally.decisions, 4);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod audit;
pub mod columns;
pub mod cost;
pub mod engine;
pub mod episode;
pub mod error;
pub mod observer;
pub mod options;
pub mod outcome;
pub mod replay;
pub mod report;
pub mod source;

pub use audit::{AuditReport, Tolerance};
pub use engine::{Engine, Record, Tally};
pub use episode::{Episode, EpisodeReport};
pub use error::{ObserverError, ReplayError, Result};
pub use observer::{Ignore, LogDecisions, Observer, Records, Start, Tee};
pub use options::{Configured, CostSettings, GateChoice, ReplayOptions};
pub use outcome::Outcome;
pub use replay::{replay, replay_path, replay_with_progress};
pub use report::{FileReport, Integrity, Topics};
pub use source::{LogSource, Opener, Progress};
