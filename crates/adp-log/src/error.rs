//! The crate's errors: [`Error`] for the caller's mistakes and for I/O that cannot start
//! (a file that cannot be opened, a writer that fails), and [`DecodeError`] for one message
//! that cannot be decoded.
//!
//! Damage *inside* a log is not an error: readers yield every intact event, skip the
//! messages they cannot decode, and describe both in their
//! [`ReadReport`](crate::ReadReport).

use std::path::PathBuf;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An I/O operation failed.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// A file could not be opened or created.
    #[error("cannot open {path}: {source}", path = path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The MCAP library reported an error while writing (its words are the source, next
    /// in the chain of causes: `MCAP: I/O error …: No space left on device`).
    #[error("MCAP")]
    Mcap(#[from] mcap::McapError),
    /// JSON serialization failed.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// An argument was out of range or malformed.
    #[error("invalid {name}: {message}")]
    Invalid {
        /// Which argument.
        name: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// A ROS 2 message definition (`ros2msg`) could not be parsed or resolved.
    #[error("message definition of {type_name}: {message}")]
    Definition {
        /// The type whose definition failed.
        type_name: String,
        /// What is wrong with it.
        message: String,
    },
    /// A field path does not fit the message type it is applied to.
    #[error("field path {path:?}: {message}")]
    FieldPath {
        /// The path as given.
        path: String,
        /// What is wrong with it.
        message: String,
    },
    /// Reading a log would hold more than [`ReadOptions::max_memory`](crate::ReadOptions)
    /// bytes: which record went over.
    #[error("{0}")]
    OverBudget(String),
    /// The writer was used after [`EpisodeWriter::finish`](crate::EpisodeWriter::finish) or
    /// after an earlier write failed.
    #[error("the writer is closed: {0}")]
    Closed(&'static str),
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn invalid(name: &'static str, message: impl Into<String>) -> Self {
        Error::Invalid {
            name,
            message: message.into(),
        }
    }
}

/// Why one message could not be decoded. The reader counts these per channel and keeps the
/// first message of each channel's errors; the message itself is skipped.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct DecodeError(String);

impl DecodeError {
    pub(crate) fn new(message: impl Into<String>) -> Self {
        DecodeError(message.into())
    }

    /// The explanation.
    pub fn message(&self) -> &str {
        &self.0
    }
}
