//! Where a log's bytes come from ([`LogSource`]: a file, bytes in memory, a stream the
//! caller opens), and who is told how many were read ([`Progress`]).
//!
//! A file is opened once ([`open_file`]): a replay reads it through that one handle,
//! and a second pass (when the first events do not decide the source of motion) rewinds
//! it. A pipe, a terminal or a device cannot be rewound: such an input is read once, and
//! a replay that would need a second pass says so ([`ReplayError::NotRewindable`]).

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use adp_log::{EventReader, ReadOptions};

use crate::error::{ReplayError, Result};

/// Opens a stream of a log's bytes from its start (called again when the replay reads the
/// log a second time).
pub type OpenFn = dyn Fn() -> std::io::Result<Box<dyn Read + Send>> + Send + Sync;

/// A named stream a replay opens itself (a caller's file object, a network stream, ...).
#[derive(Clone)]
pub struct Opener {
    /// How the stream is named in reports.
    pub label: String,
    /// Opens it from the log's start.
    pub open: Arc<OpenFn>,
}

impl std::fmt::Debug for Opener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Opener")
            .field("label", &self.label)
            .finish()
    }
}

/// Where a log's bytes come from.
#[derive(Debug, Clone)]
pub enum LogSource {
    /// A file, opened once by the replay.
    Path(PathBuf),
    /// A file the caller opened ([`open_file`]), read from where it stands (its start,
    /// when just opened) and rewound for a second pass where it is a regular file.
    File {
        /// How the file is named in reports.
        label: String,
        /// The open file (shared: `&File` reads and seeks).
        file: Arc<File>,
    },
    /// Bytes in memory.
    Bytes(Arc<[u8]>),
    /// A stream, opened on demand.
    Stream(Opener),
}

/// Told of the bytes a replay reads (a progress bar), and asked after each read whether
/// to go on (the wheel checks for Ctrl-C there: by bytes read, so a run of records that
/// yields no events is interrupted as promptly as any other).
pub trait Progress: Send + Sync {
    /// `bytes` more were read.
    fn read(&self, bytes: u64);
    /// The file is read a second time: `bytes` more will come.
    fn again(&self, bytes: u64);
    /// Whether the replay goes on after a read: an error stops the reading there (the
    /// replay fails with it). Goes on by default.
    ///
    /// # Errors
    /// The reason to stop, as the read's error.
    fn go_on(&self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A directory opens like a file on Unix and fails only when read, which the reader
/// would report as a damaged log; it is bad input.
///
/// # Errors
/// [`ReplayError::Directory`] when `file`, opened from `path`, is a directory.
pub fn refuse_directory(path: &Path, file: &File) -> Result<()> {
    if file.metadata().is_ok_and(|m| m.is_dir()) {
        return Err(ReplayError::Directory(path.to_path_buf()));
    }
    Ok(())
}

/// Opens a log file for reading, refusing a directory.
///
/// # Errors
/// [`ReplayError::Io`] when it cannot be opened, [`ReplayError::Directory`] for a
/// directory.
pub fn open_file(path: &Path) -> Result<File> {
    let file = File::open(path).map_err(|source| ReplayError::Io {
        what: format!("cannot open {}", path.display()),
        source,
    })?;
    refuse_directory(path, &file)?;
    Ok(file)
}

/// The length of a regular file, from its metadata; `None` for anything else (a pipe, a
/// device, a stream of unknown length) and when there is none.
pub fn regular_len(meta: std::io::Result<std::fs::Metadata>) -> Option<u64> {
    meta.ok()
        .filter(std::fs::Metadata::is_file)
        .map(|m| m.len())
}

/// Whether `file` is a regular file (which can be read again from its start).
pub fn rewindable(file: &File) -> bool {
    file.metadata().is_ok_and(|m| m.is_file())
}

/// Which reading of a log: the first, or a second one from its start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Pass {
    First,
    Again,
}

/// The readers a replay's loop reads from.
pub(crate) type Events<'p> = EventReader<Box<dyn Read + Send + 'p>>;

impl LogSource {
    /// How the source is named in reports.
    pub fn label(&self) -> String {
        match self {
            LogSource::Path(p) => p.display().to_string(),
            LogSource::File { label, .. } => label.clone(),
            LogSource::Bytes(_) => "<memory>".into(),
            LogSource::Stream(o) => o.label.clone(),
        }
    }

    /// The size of a file, for a progress bar (0 when unknown).
    pub(crate) fn size(&self) -> u64 {
        match self {
            LogSource::Path(_) | LogSource::File { .. } => self.regular_size().unwrap_or(0),
            _ => 0,
        }
    }

    /// The source a replay reads: a [`LogSource::Path`] opened (once), the others as
    /// they are.
    pub(crate) fn opened(&self) -> Result<LogSource> {
        Ok(match self {
            LogSource::Path(p) => LogSource::File {
                label: p.display().to_string(),
                file: Arc::new(open_file(p)?),
            },
            other => other.clone(),
        })
    }

    /// The log's events from its start (`Pass::Again`: a second time).
    pub(crate) fn events<'p>(
        &self,
        options: &ReadOptions,
        progress: Option<&'p dyn Progress>,
        pass: Pass,
    ) -> Result<Events<'p>> {
        let input: Box<dyn Read + Send + 'p> = match self {
            LogSource::Path(_) => return self.opened()?.events(options, progress, pass),
            LogSource::File { label, file } => {
                if pass == Pass::Again {
                    if !rewindable(file) {
                        return Err(ReplayError::NotRewindable(label.clone()));
                    }
                    (&**file)
                        .seek(SeekFrom::Start(0))
                        .map_err(|source| ReplayError::Io {
                            what: format!("cannot read {label} a second time"),
                            source,
                        })?;
                }
                let file = Shared(Arc::clone(file));
                match progress {
                    Some(progress) => Box::new(Counting {
                        inner: file,
                        progress,
                    }),
                    None => Box::new(file),
                }
            }
            LogSource::Bytes(b) => Box::new(std::io::Cursor::new(Arc::clone(b))),
            LogSource::Stream(o) => (o.open)().map_err(|source| ReplayError::Io {
                what: format!("cannot read {}", o.label),
                source,
            })?,
        };
        let options = options.for_input(self.regular_size());
        Ok(EventReader::new(input, &options)?)
    }

    /// The length of a regular file or of bytes in memory; `None` for a stream.
    fn regular_size(&self) -> Option<u64> {
        match self {
            LogSource::Bytes(b) => Some(b.len() as u64),
            LogSource::Stream(_) => None,
            LogSource::File { file, .. } => regular_len(file.metadata()),
            LogSource::Path(p) => regular_len(std::fs::metadata(p)),
        }
    }
}

/// An open file shared with its owner, read through `&File` (one offset for both).
struct Shared(Arc<File>);

impl Read for Shared {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        (&*self.0).read(buf)
    }
}

/// A reader that tells a [`Progress`] the bytes it reads.
struct Counting<'p, R> {
    inner: R,
    progress: &'p dyn Progress,
}

impl<R: Read> Read for Counting<'_, R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.progress.read(n as u64);
        self.progress.go_on()?;
        Ok(n)
    }
}
