//! The one error type of the replay library.
//!
//! Every variant but one is bad input or a bad setting (the CLI's exit code 2): damage
//! inside a log is not an error, it is what [`FileReport::integrity`](crate::FileReport)
//! says, unless the damage left nothing to replay ([`ReplayError::NothingIntact`], a
//! damaged file: exit code 3).
//! Messages read as `adp-cli` prints them (`Error: {e:#}`): a variant with a `source`
//! names what failed, and the source says why.

use std::path::PathBuf;

/// What an [`Observer`](crate::Observer) may fail with (a renderer's write, a signal
/// in the host process).
pub type ObserverError = Box<dyn std::error::Error + Send + Sync>;

/// Why a replay, or its options, failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// `adp-core` refuses a setting: a preset's name, a config file or one of its keys
    /// (`adp_core::Error::Config`), a keep ratio outside (0, 1].
    #[error(transparent)]
    Core(#[from] adp_core::Error),
    /// Another setting is wrong: the FLOPs model, the audit's tolerance, a field's role.
    #[error("{0}")]
    Setting(String),
    /// The gate's configuration does not build a gate.
    #[error("invalid gate config")]
    InvalidGate(#[source] adp_core::Error),
    /// A file or stream could not be opened or read (`cannot open x.mcap`).
    #[error("{what}")]
    Io {
        /// What was being done.
        what: String,
        /// Why it failed.
        #[source]
        source: std::io::Error,
    },
    /// A path names a directory.
    #[error("{}: is a directory, not an MCAP log", .0.display())]
    Directory(PathBuf),
    /// The log cannot be read at all (not MCAP, a version this reader does not know), or
    /// a field path is malformed.
    #[error(transparent)]
    Log(#[from] adp_log::Error),
    /// The gate refused an input: a `hypot` distance needs orientations the log lacks.
    #[error("the gate refused a {what}")]
    Refused {
        /// `chunk` or `pose`.
        what: &'static str,
        /// The gate's reason.
        #[source]
        source: adp_core::Error,
    },
    /// With [`ReplayOptions::strict`](crate::ReplayOptions::strict): a message of a used
    /// channel could not be decoded.
    #[error("{0}")]
    Strict(String),
    /// The log holds nothing this replay can use: no action chunks or poses, no window
    /// length for a log of poses only, no chunk that decodes, or no window that closed.
    #[error("{0}")]
    NothingToReplay(String),
    /// An action chunk or a pose came out of log-time order: the log's chunks overlap in
    /// time more than the reader holds, and replaying on would cut different windows.
    #[error("{0}")]
    OutOfOrder(String),
    /// The log needs a second reading (its first events do not decide the source of
    /// motion) and its input cannot be read again (a pipe, a terminal, a device).
    #[error(
        "{0} cannot be read a second time (it is a pipe, a terminal or a device), and its \
         first events do not decide what to replay (chunks or poses only): save it to a \
         file and replay that"
    )]
    NotRewindable(String),
    /// The log is damaged (cut, or its chunks skipped) and what is intact holds nothing
    /// to replay: a damaged file (the CLI's exit code 3), not a failed one.
    #[error("{why}; {damage}")]
    NothingIntact {
        /// Why nothing could be replayed.
        why: String,
        /// Where the data ended and what was skipped, as
        /// [`Integrity::Damaged`](crate::Integrity) says it.
        damage: String,
    },
    /// An observer failed; its error as it is.
    #[error(transparent)]
    Observer(#[from] ObserverError),
}

impl ReplayError {
    /// Whether a configuration error is behind this one (the wheel raises
    /// `adp.ConfigError` for it).
    pub fn is_config(&self) -> bool {
        matches!(
            self,
            ReplayError::Core(adp_core::Error::Config(_))
                | ReplayError::InvalidGate(adp_core::Error::Config(_))
        )
    }

    /// Where the data of a damaged log ended, when damage left nothing to replay.
    pub fn damage(&self) -> Option<&str> {
        match self {
            ReplayError::NothingIntact { damage, .. } => Some(damage),
            _ => None,
        }
    }

    /// The I/O error of an observer that failed writing (a closed pipe), if that is what
    /// this is.
    pub fn observer_io(&self) -> Option<&std::io::Error> {
        match self {
            ReplayError::Observer(e) => e.downcast_ref::<std::io::Error>(),
            _ => None,
        }
    }
}

/// A result of the replay library.
pub type Result<T, E = ReplayError> = std::result::Result<T, E>;
