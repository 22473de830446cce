//! What reading a log found ([`ReadReport`]): every channel and whether replay uses it,
//! the events produced, the messages that could not be decoded (by channel and cause),
//! the damage skipped and how the file ended, the metadata. [`EventReader`] fills it in
//! as it reads; `adp-cli inspect` renders it.
//!
//! [`EventReader`]: crate::EventReader

use serde::{Deserialize, Serialize};

use crate::decode::Role;
use crate::event::{ChunkConventions, LogMetadata};
use crate::walk::{Damage, Ending};

/// Whether replay uses a channel.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "status", content = "detail", rename_all = "snake_case")]
pub enum ChannelUse {
    /// Its messages are read as this role.
    Used(Role),
    /// Not read, for this reason.
    NotUsed(String),
}

/// One channel of the log, as the reader saw it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChannelReport {
    /// The channel id.
    pub id: u16,
    /// The topic.
    pub topic: String,
    /// The message encoding (`json`, `cdr`, ...).
    pub message_encoding: String,
    /// The schema's name, when the channel has a schema.
    pub schema_name: Option<String>,
    /// The schema's encoding (`jsonschema`, `ros2msg`, ...).
    pub schema_encoding: Option<String>,
    /// Messages read on the channel.
    pub messages: u64,
    /// Messages the file's statistics record declares, when it has one.
    pub declared_messages: Option<u64>,
    /// Whether replay uses the channel, and if not why.
    pub usage: ChannelUse,
    /// Messages decoded into events.
    pub decoded: u64,
    /// Messages that could not be decoded (skipped).
    pub errors: u64,
    /// Why the first of them could not be decoded.
    pub first_error: Option<String>,
}

/// Messages of a used channel that could not be decoded, for one cause.
///
/// An undecodable message on the actions channel still comes out of the reader, as a
/// chunk with no actions (see [`EventReader`]); one on the pose or decision channel is
/// skipped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Undecodable {
    /// The channel's topic.
    pub topic: String,
    /// What the channel is read as.
    pub role: Role,
    /// Why they could not be decoded (the decoder's message; causes past the first
    /// [`MAX_CAUSES`] of a reader are counted as `other causes`).
    pub cause: String,
    /// How many messages.
    pub count: u64,
    /// Log time of the first of them, ns.
    pub first_log_time: u64,
}

/// Distinct causes of undecodable messages a reader tells apart.
pub const MAX_CAUSES: usize = 32;

/// Events produced, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EventCounts {
    /// Action chunks.
    pub chunks: u64,
    /// Poses.
    pub poses: u64,
    /// Decisions.
    pub decisions: u64,
}

impl EventCounts {
    /// All events.
    pub fn total(&self) -> u64 {
        self.chunks + self.poses + self.decisions
    }
}

/// What reading a log found: channels, event counts, skipped damage, and how it ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReadReport {
    /// Bytes read from the input.
    pub bytes_read: u64,
    /// How reading ended; `None` while it goes on.
    pub ending: Option<Ending>,
    /// Damaged records and chunks that were skipped.
    pub damaged: Vec<Damage>,
    /// Messages of used channels that could not be decoded, by channel and cause, in the
    /// order first seen.
    #[serde(default)]
    pub undecodable: Vec<Undecodable>,
    /// Every channel, in the order the log declares them.
    pub channels: Vec<ChannelReport>,
    /// Events produced so far.
    pub events: EventCounts,
    /// Events that came out earlier in log time than an event before them (the reorder
    /// window was too small for how the log interleaves its chunks).
    pub out_of_order: u64,
    /// Log times of the first and last message read, in nanoseconds.
    pub time_range: Option<(u64, u64)>,
    /// The episode's `adp` metadata record(s), merged.
    pub metadata: Option<LogMetadata>,
    /// Names of the other metadata records.
    pub other_metadata: Vec<String>,
    /// Frame and rotation names found in action chunks.
    pub conventions: ChunkConventions,
    /// The MCAP header's profile and library.
    pub profile: String,
    /// The MCAP header's library.
    pub library: String,
    /// Other things worth knowing (conflicting records, messages on unknown channels,
    /// topics asked for but absent, ...).
    pub notes: Vec<String>,
}

impl ReadReport {
    /// The channel used for `role`, if any.
    pub fn channel_for(&self, role: Role) -> Option<&ChannelReport> {
        self.channels
            .iter()
            .find(|c| c.usage == ChannelUse::Used(role))
    }

    /// When the log produced no events, one line saying why; `None` otherwise.
    pub fn no_events_reason(&self) -> Option<String> {
        if self.events.total() > 0 {
            return None;
        }
        if let Some(Ending::EndedEarly(e)) = &self.ending {
            if self.channels.is_empty() {
                return Some(e.reason.to_string());
            }
        }
        if self.channels.is_empty() {
            return Some("the log has no channels".into());
        }
        if let Some(c) = self
            .channels
            .iter()
            .find(|c| matches!(c.usage, ChannelUse::Used(_)))
        {
            return Some(match &c.first_error {
                Some(e) if c.errors > 0 => format!(
                    "{} messages on {} could not be decoded: {e}",
                    c.errors, c.topic
                ),
                _ => format!(
                    "the channels replay uses hold no messages (e.g. {})",
                    c.topic
                ),
            });
        }
        let why: Vec<String> = self
            .channels
            .iter()
            .take(3)
            .map(|c| match &c.usage {
                ChannelUse::NotUsed(r) => format!("{}: {r}", c.topic),
                ChannelUse::Used(r) => format!("{}: {r}", c.topic),
            })
            .collect();
        let more = self.channels.len().saturating_sub(3);
        let tail = if more > 0 {
            format!(" (and {more} more)")
        } else {
            String::new()
        };
        Some(format!(
            "no channel holds actions, poses or decisions: {}{tail}",
            why.join("; ")
        ))
    }
}
