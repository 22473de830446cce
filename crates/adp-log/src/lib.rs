//! # adp-log
//!
//! The project's MCAP log format, its writer, and readers that turn MCAP bytes into typed
//! events: action chunks, observed end-effector poses and gate decisions. Of the gate it
//! knows only the vocabulary of its decisions (`adp-core`'s `State`, `Reason` and
//! `Thresholds`, which the decision record is made of, and the `Threshold` table the
//! `adp.GateDecision` schema lists); the gate knows nothing of MCAP.
//!
//! - **Format** ([`format`](mod@format), `docs/log-format.md`): JSON messages with `jsonschema`
//!   schemas `adp.ActionChunk` (`/adp/actions`), `adp.EndEffectorPose` (`/adp/ee_pose`) and
//!   `adp.GateDecision` (`/adp/decision`), and an `adp` metadata record; version
//!   [`FORMAT_VERSION`].
//! - **Writing**: [`EpisodeWriter`] (what the Python `EpisodeLogger` calls), and
//!   [`copy_with_decisions`] to copy any log and add decision messages.
//! - **Reading**: [`EventReader`] streams [`Event`]s in log-time order from the project's
//!   JSON, Foxglove `PoseInFrame`/`Pose` JSON, and ROS 2 CDR (`Float32MultiArray`,
//!   `Float64MultiArray`, `PoseStamped`, `Pose`, or any message through a field path),
//!   decoding CDR from the `ros2msg` definitions the log carries ([`ros2msg`],
//!   [`decode::cdr`]); no ROS install is needed. Damage never loses the events before
//!   it: the [`ReadReport`] says what was skipped and where the data ended ([`Ending`]).
//!   [`inspect`] reports every channel and whether replay can use it.
//! - **Windowing** ([`window`]): [`Windower`] cuts events into windows as they stream by
//!   (SPEC §1), allocation-free; [`WindowCollector`] gathers them into owned [`Window`]s.
//!
//! ```
//! use adp_log::{EpisodeWriter, EventReader, ReadOptions, WindowCollector, Windowing};
//!
//! // Write an episode: start pose, then per window a chunk and one pose per action.
//! let mut w = EpisodeWriter::new(std::io::Cursor::new(Vec::new()))?;
//! let mut t = 0;
//! w.write_pose(t, [0.0, 0.0, 0.0], None)?;
//! for _ in 0..3 {
//!     t += 1;
//!     w.write_chunk(t, &[[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 8])?;
//!     for step in 1..=8 {
//!         t += 1;
//!         w.write_pose(t, [0.01 * step as f64, 0.0, 0.0], None)?;
//!     }
//! }
//! let bytes = w.finish()?.into_inner();
//!
//! // Read it back and cut windows.
//! let mut reader = EventReader::new(bytes.as_slice(), &ReadOptions::default())?;
//! let mut windower = WindowCollector::new(Windowing::ByChunks);
//! let mut windows = Vec::new();
//! for event in reader.by_ref() {
//!     windows.extend(windower.push(&event));
//! }
//! windows.extend(windower.finish());
//! assert_eq!(windows.len(), 3);
//! assert!(windows.iter().all(|w| w.closed && w.poses.len() == 9));
//! assert!(reader.report().ending.unwrap().is_complete());
//! # Ok::<(), adp_log::Error>(())
//! ```

mod copy;
pub mod decode;
mod error;
mod event;
pub mod format;
pub mod path;
mod position;
mod reader;
mod reorder;
mod report;
pub mod ros2msg;
mod text;
mod walk;
pub mod window;
mod writer;

pub use copy::{CopyOptions, CopyReport, copy_with_decisions};
pub use decode::Role;
pub use error::{DecodeError, Error, Result};
pub use event::{
    Action, ChunkConventions, ChunkEvent, DecisionEvent, Event, LogMetadata, LoggedDecision,
    PoseEvent,
};
pub use format::FORMAT_VERSION;
pub use reader::{
    DEFAULT_MAX_MEMORY, EventReader, ReadOptions, inspect, inspect_reader, read_events,
};
pub use report::{ChannelReport, ChannelUse, EventCounts, MAX_CAUSES, ReadReport, Undecodable};
pub use walk::{Damage, EndReason, EndedEarly, Ending};
pub use window::{
    Input, Opening, Window, WindowCollector, WindowEnd, WindowSink, Windower, Windowing, windows,
};
pub use writer::{ChunkCompression, EpisodeWriter, WriterOptions};
