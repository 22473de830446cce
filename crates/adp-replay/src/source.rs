//! Where a log's bytes come from ([`LogSource`]: a file, bytes in memory, a stream the
//! caller opens), and who is told how many were read ([`Progress`]).

use std::fs::File;
use std::io::Read;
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
    /// A file.
    Path(PathBuf),
    /// Bytes in memory.
    Bytes(Arc<[u8]>),
    /// A stream, opened on demand.
    Stream(Opener),
}

/// Told of the bytes a replay reads (a progress bar).
pub trait Progress: Send + Sync {
    /// `bytes` more were read.
    fn read(&self, bytes: u64);
    /// The file is read a second time: `bytes` more will come.
    fn again(&self, bytes: u64);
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

/// The readers a replay's loop reads from.
pub(crate) type Events<'p> = EventReader<Box<dyn Read + Send + 'p>>;

impl LogSource {
    /// How the source is named in reports.
    pub fn label(&self) -> String {
        match self {
            LogSource::Path(p) => p.display().to_string(),
            LogSource::Bytes(_) => "<memory>".into(),
            LogSource::Stream(o) => o.label.clone(),
        }
    }

    /// The size of a file, for a progress bar (0 when unknown).
    pub(crate) fn size(&self) -> u64 {
        match self {
            LogSource::Path(p) => std::fs::metadata(p).map(|m| m.len()).unwrap_or(0),
            _ => 0,
        }
    }

    /// The log's events from its start.
    pub(crate) fn events<'p>(
        &self,
        options: &ReadOptions,
        progress: Option<&'p dyn Progress>,
    ) -> Result<Events<'p>> {
        let input: Box<dyn Read + Send + 'p> = match self {
            LogSource::Path(p) => {
                let file = File::open(p).map_err(|source| ReplayError::Io {
                    what: format!("cannot open {}", p.display()),
                    source,
                })?;
                refuse_directory(p, &file)?;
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
        Ok(EventReader::new(input, options)?)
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
        Ok(n)
    }
}
