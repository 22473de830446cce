//! `adp.EpisodeLogger`: writes an episode (action chunks, observed poses, gate decisions)
//! in the project's MCAP format through `adp_log::EpisodeWriter`.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};
use std::time::{SystemTime, UNIX_EPOCH};

use adp_log::{ChunkCompression, EpisodeWriter, LogMetadata, LoggedDecision, WriterOptions};
use pyo3::prelude::*;
use pyo3::sync::MutexExt;
use pyo3::types::{PyDict, PyType};

use crate::args;
use crate::convert::{self, Floats};
use crate::errors::{self, log};
use crate::gate::{PyDecision, PyGate};

struct Open {
    writer: EpisodeWriter<BufWriter<File>>,
    /// The last log time written, so that automatic times strictly increase.
    last_ns: Option<u64>,
    /// The latest log time of a chunk or pose written: the next one may not be earlier.
    motion_ns: Option<u64>,
    /// Whether ω has been recorded in the metadata.
    omega_written: bool,
    /// The last chunk number (window) written, 0 before the first.
    window: u64,
}

/// Writes one episode to an MCAP file in the project's log format (schemas
/// `adp.ActionChunk` on `/adp/actions`, `adp.EndEffectorPose` on `/adp/ee_pose`,
/// `adp.GateDecision` on `/adp/decision`, JSON messages, an `adp` metadata record): the
/// files `adp-cli replay` reads, and that the `mcap` Python library and Foxglove open.
///
/// `EpisodeLogger(path, *, gate=None, metadata=None, compression="lz4", overwrite=False)`:
/// `gate` records the gate's configuration (metadata `config`, JSON); `metadata` adds
/// string entries. Use it as a context manager, or call `close()`: the summary is written
/// then. `flush()` makes everything written so far survive a crash.
///
/// An existing file is refused (`LogError`, `errno` `EEXIST`) unless `overwrite=True`:
/// a finished episode is never truncated by mistake. The path must be a regular file (or
/// a character device such as `/dev/null`); a named pipe or socket is refused at once,
/// never waited on. A write that fails (a full disk, `ENOSPC`) raises `LogError` with
/// `errno`, `filename` (the path) and `window`, the window whose record was not written
/// (the chunk's number, the decision's window, or for a pose, `flush()` and `close()`
/// the last chunk number written; `None` before the first chunk): what `flush()` wrote
/// before stays readable.
///
/// Every write takes an optional `time_ns` (log time, nanoseconds, one clock for the
/// whole episode); without it the logger uses the wall clock, nudged so that log times
/// strictly increase in the order of the calls. A chunk or pose stamped earlier than a
/// chunk or pose already written (a clock that jumped back) is refused, with nothing
/// written (`InvalidValueError` naming `time_ns`): the replay cuts windows by log time,
/// so such a log would not replay as it was written. Decisions may carry any time.
///
/// A logger holds an exclusive lock on its file (`flock`, on Unix) while it is open: a
/// second logger (in this process or another) on the same file raises `LogError`
/// before touching it. Its methods may be called from several threads; none waits for
/// the logger's lock while holding the GIL.
#[pyclass(frozen, module = "adp", name = "EpisodeLogger")]
pub struct PyEpisodeLogger {
    path: PathBuf,
    inner: Mutex<Option<Open>>,
}

/// `path`: a `str` or `os.PathLike` (as `PathBuf` extraction reads it), with adp's
/// exception when it is neither.
fn path_arg(obj: &Bound<'_, PyAny>) -> PyResult<PathBuf> {
    obj.extract::<PathBuf>().map_err(|_| {
        errors::input_type(
            "path",
            format!(
                "expected a str or os.PathLike path, got {}",
                convert::type_name(obj)
            ),
        )
    })
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

impl PyEpisodeLogger {
    /// The logger's state, locked without holding the GIL while waiting: a thread that
    /// holds the lock may release the GIL (`flush`, `close`), and one that waited for the
    /// lock holding the GIL would then deadlock with it.
    fn lock(&self, py: Python<'_>) -> MutexGuard<'_, Option<Open>> {
        self.inner
            .lock_py_attached(py)
            .unwrap_or_else(|p| p.into_inner())
    }

    /// A failed write of `what`, a record of `window` (0: before the first chunk), as the
    /// exception to raise (see [`written`]).
    fn written(&self, what: &str, window: u64, e: adp_log::Error) -> PyErr {
        written(&self.path, what, Some(window).filter(|&w| w > 0), e)
    }

    /// Like [`Self::with_open`] for a chunk or a pose: the replay reads them in log-time
    /// order and cuts windows by those times, so one stamped earlier than a chunk or pose
    /// already written (a clock reset) would change the windows it replays, or be refused
    /// there: it is refused here, with nothing written.
    fn with_motion<T>(
        &self,
        py: Python<'_>,
        time_ns: Option<u64>,
        f: impl FnOnce(&mut Open, u64) -> PyResult<T>,
    ) -> PyResult<T> {
        self.with_open(py, time_ns, |open, t| {
            if let Some(last) = open.motion_ns.filter(|&last| t < last) {
                return Err(errors::value(
                    "time_ns",
                    format!(
                        "{t} is earlier than the chunk or pose written at {last} ns: chunks and \
                         poses are replayed in log-time order, so their times may not go back"
                    ),
                ));
            }
            let out = f(open, t)?;
            open.motion_ns = Some(open.motion_ns.map_or(t, |last| last.max(t)));
            Ok(out)
        })
    }

    /// Runs `f` on the open writer with the log time to use.
    fn with_open<T>(
        &self,
        py: Python<'_>,
        time_ns: Option<u64>,
        f: impl FnOnce(&mut Open, u64) -> PyResult<T>,
    ) -> PyResult<T> {
        let mut guard = self.lock(py);
        let open = guard.as_mut().ok_or_else(|| {
            errors::LogError::new_err(format!("{}: the logger is closed", self.path.display()))
        })?;
        let t = match time_ns {
            Some(t) => t,
            None => {
                let now = now_ns();
                match open.last_ns {
                    Some(last) if now <= last => last.saturating_add(1),
                    _ => now,
                }
            }
        };
        let out = f(open, t)?;
        open.last_ns = Some(open.last_ns.map_or(t, |last| last.max(t)));
        Ok(out)
    }
}

/// The path as given, cut short: an error never echoes a whole value.
fn shown_path(path: &Path) -> String {
    adp_core::error::brief(&path.to_string_lossy())
}

/// The first I/O error in `e`'s chain of causes.
fn io_cause<'a>(e: &'a (dyn std::error::Error + 'static)) -> Option<&'a std::io::Error> {
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(c) = cause {
        if let Some(io) = c.downcast_ref::<std::io::Error>() {
            return Some(io);
        }
        cause = c.source();
    }
    None
}

/// `adp.LogError(errno, message, path)` (so that `errno`, `strerror` and `filename` are
/// set, as for Python's own `OSError`) with `window` set; without an OS error code, a
/// plain `LogError(message)` with `errno` `None`.
fn log_error(path: &Path, message: String, errno: Option<i32>, window: Option<u64>) -> PyErr {
    let shown = shown_path(path);
    let err = match errno {
        Some(code) => errors::LogError::new_err((code, message, shown)),
        None => errors::LogError::new_err(format!("{shown}: {message}")),
    };
    Python::attach(|py| {
        // Setting an attribute of a fresh exception cannot fail but for memory.
        let _ = err.value(py).setattr("window", window);
    });
    err
}

/// Opens `path` for writing, exclusively: refused when it exists (unless `overwrite`),
/// opened without blocking (a named pipe with no reader fails at once instead of
/// waiting for one), refused when it is not a regular file or a character device, and
/// locked before it is truncated, so a second logger on an open log refuses without
/// damaging it.
fn open_exclusive(path: &Path, overwrite: bool) -> PyResult<File> {
    let failed = |e: &std::io::Error, what: &str| {
        log_error(path, format!("{what}: {e}"), e.raw_os_error(), None)
    };
    let mut options = std::fs::OpenOptions::new();
    options.write(true);
    if overwrite {
        options.create(true).truncate(false);
    } else {
        options.create_new(true);
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(rustix::fs::OFlags::NONBLOCK.bits() as i32);
    }
    let file = options.open(path).map_err(|e| match e.raw_os_error() {
        Some(code) if code == rustix::io::Errno::EXIST.raw_os_error() => failed(
            &e,
            "cannot create the log: the file exists (pass overwrite=True to replace it)",
        ),
        Some(code) if code == rustix::io::Errno::NXIO.raw_os_error() => failed(
            &e,
            if is_socket(path) {
                "cannot open the log: a socket (EpisodeLogger writes regular files)"
            } else {
                "cannot open the log: a named pipe with no reader (EpisodeLogger writes regular files)"
            },
        ),
        _ => failed(&e, "cannot open the log"),
    })?;
    let kind = file
        .metadata()
        .map_err(|e| failed(&e, "cannot stat the log"))?;
    #[cfg(unix)]
    let device = {
        use std::os::unix::fs::FileTypeExt;
        kind.file_type().is_char_device()
    };
    #[cfg(not(unix))]
    let device = false;
    if !kind.is_file() && !device {
        return Err(log_error(
            path,
            "cannot open the log: not a regular file (a named pipe, socket or directory)".into(),
            None,
            None,
        ));
    }
    #[cfg(unix)]
    {
        let flags =
            rustix::fs::fcntl_getfl(&file).map_err(|e| failed(&e.into(), "cannot open the log"))?;
        rustix::fs::fcntl_setfl(&file, flags - rustix::fs::OFlags::NONBLOCK)
            .map_err(|e| failed(&e.into(), "cannot open the log"))?;
    }
    lock_exclusive(&file).map_err(|e| failed(&e, "cannot open the log"))?;
    if kind.is_file() {
        file.set_len(0)
            .map_err(|e| failed(&e, "cannot truncate the log"))?;
    }
    // A character device (`/dev/null`) answers every seek with position 0: the MCAP
    // writer counts the position itself (`adp_log`'s writers do), so a device takes a
    // whole episode as a stream.
    Ok(file)
}

/// Whether `path` (links followed) is a Unix socket, which `open` refuses with `ENXIO`
/// as it refuses a named pipe with no reader.
fn is_socket(path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        std::fs::metadata(path).is_ok_and(|m| m.file_type().is_socket())
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        false
    }
}

#[cfg(unix)]
fn lock_exclusive(file: &File) -> std::io::Result<()> {
    use rustix::fs::{FlockOperation, flock};
    flock(file, FlockOperation::NonBlockingLockExclusive).map_err(|e| {
        if e == rustix::io::Errno::WOULDBLOCK {
            std::io::Error::new(
                std::io::ErrorKind::WouldBlock,
                "another EpisodeLogger (or process) is writing this file",
            )
        } else {
            std::io::Error::from(e)
        }
    })
}

#[cfg(not(unix))]
fn lock_exclusive(_file: &File) -> std::io::Result<()> {
    Ok(())
}

/// A failed write of `what` into `path`: an invalid argument as adp's
/// `InvalidValueError` (nothing was written), an I/O failure as `LogError` with its
/// `errno`, the path and `window` (see [`log_error`]).
fn written(path: &Path, what: &str, window: Option<u64>, e: adp_log::Error) -> PyErr {
    if let adp_log::Error::Invalid { .. } = e {
        return log::<()>(Err(e))
            .err()
            .unwrap_or_else(|| errors::value("log", what));
    }
    let errno = io_cause(&e).and_then(std::io::Error::raw_os_error);
    let mut message = format!("writing {what} failed");
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(&e);
    while let Some(c) = cause {
        let text = c.to_string();
        if !message.contains(&text) {
            message.push_str(&format!(": {text}"));
        }
        cause = c.source();
    }
    if let Some(w) = window {
        message.push_str(&format!(
            " (window {w} is not written; what flush() wrote before is kept)"
        ));
    }
    log_error(path, message, errno, window)
}

/// A metadata entry: a `str` key and a value, `str` or anything `str()` gives text of.
fn entry(k: &Bound<'_, PyAny>, v: &Bound<'_, PyAny>, name: &str) -> PyResult<(String, String)> {
    let key = match k.cast::<pyo3::types::PyString>() {
        Ok(s) => convert::unicode(s, name)?,
        Err(_) => return Err(errors::input_type(name, "keys must be strings")),
    };
    let value = match v.cast::<pyo3::types::PyString>() {
        Ok(s) => convert::unicode(s, name)?,
        Err(_) => {
            let text = v
                .str()
                .map_err(|_| errors::input_type(name, "a value has no str()"))?;
            convert::unicode(&text, name)?
        }
    };
    Ok((key, value))
}

#[pymethods]
impl PyEpisodeLogger {
    #[new]
    #[pyo3(
        signature = (
            path, *, gate = None, metadata = None, compression = String::from("lz4"),
            overwrite = false,
        ),
        text_signature = "(path, *, gate=None, metadata=None, compression='lz4', overwrite=False)"
    )]
    fn new(
        py: Python<'_>,
        #[pyo3(from_py_with = path_arg)] path: PathBuf,
        gate: Option<&Bound<'_, PyAny>>,
        metadata: Option<&Bound<'_, PyAny>>,
        #[pyo3(from_py_with = args::compression)] compression: String,
        #[pyo3(from_py_with = args::overwrite)] overwrite: bool,
    ) -> PyResult<Self> {
        let gate = match gate.filter(|g| !g.is_none()) {
            None => None,
            Some(g) => Some(g.cast::<PyGate>().map_err(|_| {
                errors::input_type(
                    "gate",
                    format!("expected an adp.Gate, got {}", convert::type_name(g)),
                )
            })?),
        };
        let metadata = match metadata.filter(|m| !m.is_none()) {
            None => None,
            Some(m) => Some(m.cast::<PyDict>().map_err(|_| {
                errors::input_type(
                    "metadata",
                    format!("expected a dict, got {}", convert::type_name(m)),
                )
            })?),
        };
        let options = WriterOptions {
            compression: args::choice::<ChunkCompression>(&compression, "compression")?,
            ..WriterOptions::default()
        };
        let mut meta = LogMetadata::new();
        if let Some(gate) = gate {
            let config = gate.get().config_json()?;
            meta = meta.with(LogMetadata::CONFIG_KEY, config);
        }
        if let Some(entries) = metadata {
            for (k, v) in entries.iter() {
                let (key, value) = entry(&k, &v, "metadata")?;
                meta = meta.with(key, value);
            }
        }
        let target = path.clone();
        let writer = py.detach(move || -> PyResult<_> {
            let file = open_exclusive(&target, overwrite)?;
            let fail = |e| written(&target, "the header", None, e);
            let mut w = EpisodeWriter::with_options(BufWriter::new(file), options).map_err(fail)?;
            w.write_metadata(&meta).map_err(fail)?;
            Ok(w)
        })?;
        Ok(PyEpisodeLogger {
            path,
            inner: Mutex::new(Some(Open {
                writer,
                last_ns: None,
                motion_ns: None,
                omega_written: false,
                window: 0,
            })),
        })
    }

    /// The file being written.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// Whether `close()` was called.
    #[getter]
    fn closed(&self, py: Python<'_>) -> bool {
        self.lock(py).is_none()
    }

    /// Logs the action chunk `actions` (`ω × 7`) that the policy decoded for the next
    /// window, and returns its chunk number (1, 2, … unless `index` sets it). Non-finite
    /// values are written as JSON `null`.
    #[pyo3(signature = (actions, *, time_ns = None, index = None))]
    fn chunk(
        &self,
        actions: &Bound<'_, PyAny>,
        #[pyo3(from_py_with = args::time_ns)] time_ns: Option<u64>,
        #[pyo3(from_py_with = args::index)] index: Option<u64>,
    ) -> PyResult<u64> {
        let chunk = Floats::read(actions, "actions")?;
        let rows: Vec<[f64; 7]> = match (&chunk, chunk.shape()) {
            (Floats::F32(a), [w, 7]) if *w >= 1 => a
                .slice("actions")?
                .chunks_exact(7)
                .map(|r| std::array::from_fn(|i| f64::from(r[i])))
                .collect(),
            (Floats::F64(a), [w, 7]) if *w >= 1 => a
                .slice("actions")?
                .chunks_exact(7)
                .map(|r| std::array::from_fn(|i| r[i]))
                .collect(),
            (_, shape) => {
                return Err(errors::shape(
                    "actions",
                    "an array of shape (ω, 7) with ω ≥ 1",
                    format!("shape {}", convert::shape_str(shape)),
                ));
            }
        };
        self.with_motion(actions.py(), time_ns, |open, t| {
            let window = index.unwrap_or(open.window.saturating_add(1));
            let what = format!("chunk {window}");
            let fail = |e| self.written(&what, window, e);
            if !open.omega_written {
                let meta = LogMetadata::new().with(LogMetadata::OMEGA_KEY, rows.len().to_string());
                open.writer.write_metadata(&meta).map_err(fail)?;
                open.omega_written = true;
            }
            let n = match index {
                Some(i) => open
                    .writer
                    .write_chunk_numbered(t, i, &rows)
                    .map(|()| i)
                    .map_err(fail)?,
                None => open.writer.write_chunk(t, &rows).map_err(fail)?,
            };
            open.window = n;
            Ok(n)
        })
    }

    /// Logs an observed end-effector pose: `position` `[x, y, z]` (metres) and optionally
    /// `orientation` `[x, y, z, w]`; returns its step counter (0 for the episode's first
    /// pose, then 1, 2, … after each executed action, unless `step` sets it).
    #[pyo3(signature = (position, orientation = None, *, time_ns = None, step = None))]
    fn pose(
        &self,
        position: &Bound<'_, PyAny>,
        orientation: Option<&Bound<'_, PyAny>>,
        #[pyo3(from_py_with = args::time_ns)] time_ns: Option<u64>,
        #[pyo3(from_py_with = args::step)] step: Option<u64>,
    ) -> PyResult<u64> {
        let p = convert::floats::<3>(position, "position", "[x, y, z] (metres)")?;
        let q = orientation
            .map(|q| convert::floats::<4>(q, "orientation", "[x, y, z, w] (quaternion)"))
            .transpose()?;
        self.with_motion(position.py(), time_ns, |open, t| {
            let window = open.window;
            let fail = |e| self.written("a pose", window, e);
            match step {
                Some(s) => open
                    .writer
                    .write_pose_step(t, s, p, q)
                    .map(|()| s)
                    .map_err(fail),
                None => open.writer.write_pose(t, p, q).map_err(fail),
            }
        })
    }

    /// Logs a gate decision (what `Gate.step` or `Gate.close_window` returned).
    #[pyo3(signature = (decision, *, time_ns = None))]
    fn decision(
        &self,
        decision: &Bound<'_, PyAny>,
        #[pyo3(from_py_with = args::time_ns)] time_ns: Option<u64>,
    ) -> PyResult<()> {
        let d = decision.cast::<PyDecision>().map_err(|_| {
            errors::input_type(
                "decision",
                format!(
                    "expected an adp.Decision, got {}",
                    convert::type_name(decision)
                ),
            )
        })?;
        let record = LoggedDecision::from(&d.get().0);
        self.with_open(decision.py(), time_ns, |open, t| {
            let what = format!("the decision for window {}", record.window);
            let window = record.window;
            open.writer
                .write_decision(t, &record)
                .map_err(|e| self.written(&what, window, e))
        })
    }

    /// Adds entries to the log's `adp` metadata (later entries replace equal keys).
    fn metadata(&self, entries: &Bound<'_, PyAny>) -> PyResult<()> {
        let entries = entries.cast::<PyDict>().map_err(|_| {
            errors::input_type(
                "entries",
                format!("expected a dict, got {}", convert::type_name(entries)),
            )
        })?;
        let mut meta = LogMetadata::new();
        for (k, v) in entries.iter() {
            let (key, value) = entry(&k, &v, "entries")?;
            meta = meta.with(key, value);
        }
        self.with_open(entries.py(), Some(0), |open, _| {
            let window = open.window;
            open.writer
                .write_metadata(&meta)
                .map_err(|e| self.written("metadata", window, e))
        })
    }

    /// Ends the current MCAP chunk and flushes the file: a crash after this loses nothing
    /// written before it.
    fn flush(&self, py: Python<'_>) -> PyResult<()> {
        let mut guard = self.lock(py);
        let open = guard.as_mut().ok_or_else(|| {
            errors::LogError::new_err(format!("{}: the logger is closed", self.path.display()))
        })?;
        let window = open.window;
        let writer = &mut open.writer;
        py.detach(|| writer.flush())
            .map_err(|e| self.written("the records since the last flush", window, e))
    }

    /// Writes the summary and footer and closes the file. Closing twice does nothing.
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        let open = self.lock(py).take();
        match open {
            Some(open) => {
                let window = open.window;
                py.detach(move || open.writer.finish().map(drop))
                    .map_err(|e| self.written("the summary", window, e))
            }
            None => Ok(()),
        }
    }

    fn __enter__(slf: Bound<'_, Self>) -> Bound<'_, Self> {
        slf
    }

    #[pyo3(signature = (_exc_type = None, _exc = None, _tb = None))]
    fn __exit__(
        &self,
        py: Python<'_>,
        _exc_type: Option<&Bound<'_, PyType>>,
        _exc: Option<&Bound<'_, PyAny>>,
        _tb: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<bool> {
        self.close(py)?;
        Ok(false)
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "EpisodeLogger({:?}, closed={})",
            self.path.display().to_string(),
            if self.closed(py) { "True" } else { "False" }
        )
    }
}
