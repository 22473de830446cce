//! `adp.replay` and `adp.Replay`: a log replayed through a gate and audited, by the same
//! Rust code as `adp-cli replay` (the `adp-replay` library: `ReplayOptions`, `replay`,
//! `episode`). A config's notes are raised as `adp.ConfigWarning`.
//!
//! The source is a path, `bytes` (or another buffer) or a binary file object; files and
//! streams are read in bounded pieces, and the GIL is released while the log is read and
//! replayed (a file object's `read` takes it back for each piece). Ctrl-C interrupts a
//! replay called from the main thread: the signal is checked every MiB read from a file,
//! at every read of a file object and every few thousand events.

use std::io::Read;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use adp_cli::render::text::escape;
use adp_core::config::{Note, Source as Mode};
use adp_core::{Config, State};
use adp_log::Event;
use adp_replay::columns::{Cell, Column, Kind};
use adp_replay::{
    Configured, EpisodeReport, GateChoice, LogSource, Observer, ObserverError, Opener, Record,
    Records, ReplayError, ReplayOptions,
};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyBytes, PyDict, PyList, PyString};

use crate::args;
use crate::convert::{self, type_name};
use crate::errors::{self, ConfigError, InvalidValueError, LogError};
use crate::gate::PyDecision;

/// Events between two checks for a pending signal (Ctrl-C).
const SIGNAL_EVERY: u64 = 4096;

/// A Python error raised inside the replay (a file object's `read`, a signal), kept to be
/// raised as it is once the replay has stopped.
type Held = Arc<Mutex<Option<PyErr>>>;

fn hold(held: &Held, e: PyErr) -> std::io::Error {
    let text = e.to_string();
    if let Ok(mut slot) = held.lock() {
        slot.get_or_insert(e);
    }
    std::io::Error::other(text)
}

/// Bytes read between two checks for signals (Ctrl-C) while a file is replayed.
const SIGNAL_BYTES: u64 = 1 << 20;

/// Checks for signals every [`SIGNAL_BYTES`] read from a file, whatever those bytes hold
/// (records without events included); a pending `KeyboardInterrupt` stops the read.
struct Signals {
    unchecked: std::sync::atomic::AtomicU64,
    held: Held,
}

impl adp_replay::Progress for Signals {
    fn read(&self, bytes: u64) {
        self.unchecked
            .fetch_add(bytes, std::sync::atomic::Ordering::Relaxed);
    }
    fn again(&self, _bytes: u64) {}
    fn go_on(&self) -> std::io::Result<()> {
        use std::sync::atomic::Ordering::Relaxed;
        if self.unchecked.load(Relaxed) < SIGNAL_BYTES {
            return Ok(());
        }
        self.unchecked.store(0, Relaxed);
        Python::attach(|py| py.check_signals()).map_err(|e| hold(&self.held, e))
    }
}

/// Collects the decisions ([`Records`]) and checks for signals now and then.
struct Interruptible {
    records: Records,
    events: u64,
    held: Held,
}

impl Observer for Interruptible {
    fn event(&mut self, _event: &Event) -> Result<(), ObserverError> {
        self.events += 1;
        if self.events % SIGNAL_EVERY == 0 {
            if let Err(e) = Python::attach(|py| py.check_signals()) {
                return Err(hold(&self.held, e).into());
            }
        }
        Ok(())
    }
    fn record(&mut self, record: &Record) -> Result<(), ObserverError> {
        self.records.record(record)
    }
}

/// A binary file object's `read`, one piece at a time, under the GIL. A `read(n)` that
/// returns more than `n` bytes (some wrappers do) loses nothing: the excess is kept and
/// given out first by the next reads.
struct PyReader {
    file: Py<PyAny>,
    held: Held,
    /// Bytes a `read` returned beyond what was asked, not given out yet.
    excess: Vec<u8>,
    /// How many of `excess` were given out.
    taken: usize,
}

impl Read for PyReader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.taken < self.excess.len() {
            let n = copy_into(buf, &self.excess[self.taken..]);
            self.taken += n;
            return Ok(n);
        }
        let (excess, taken) = (&mut self.excess, &mut self.taken);
        Python::attach(|py| {
            // Every read: a C-level file object (io.BufferedReader) runs no Python code
            // that would raise a pending KeyboardInterrupt, whatever its bytes hold.
            py.check_signals().map_err(|e| hold(&self.held, e))?;
            let piece = self
                .file
                .bind(py)
                .call_method1("read", (buf.len(),))
                .map_err(|e| hold(&self.held, e))?;
            let mut keep = |bytes: &[u8]| {
                let n = copy_into(buf, bytes);
                excess.clear();
                excess.extend_from_slice(&bytes[n..]);
                *taken = 0;
                n
            };
            let n = if let Ok(b) = piece.cast::<PyBytes>() {
                keep(b.as_bytes())
            } else if let Ok(b) = piece.cast::<PyByteArray>() {
                keep(&b.to_vec())
            } else if piece.is_none() {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::WouldBlock,
                    "the file object returned None (a non-blocking stream with no data)",
                ));
            } else {
                return Err(std::io::Error::other(format!(
                    "the file object's read() returned {}, not bytes (open it in binary mode, 'rb')",
                    type_name(&piece)
                )));
            };
            Ok(n)
        })
    }
}

fn copy_into(buf: &mut [u8], bytes: &[u8]) -> usize {
    let n = bytes.len().min(buf.len());
    buf[..n].copy_from_slice(&bytes[..n]);
    n
}

/// A source from a path, a buffer or a binary file object.
fn source_of(
    obj: &Bound<'_, PyAny>,
    label: Option<String>,
    held: &Held,
) -> PyResult<(LogSource, String)> {
    let py = obj.py();
    if let Ok(b) = obj.cast::<PyBytes>() {
        let label = label.unwrap_or_else(|| "<bytes>".into());
        return Ok((LogSource::Bytes(b.as_bytes().into()), label));
    }
    if let Ok(b) = obj.cast::<PyByteArray>() {
        let label = label.unwrap_or_else(|| "<bytes>".into());
        return Ok((LogSource::Bytes(b.to_vec().into()), label));
    }
    if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__").unwrap_or(false) {
        let path = py
            .import("os")?
            .call_method1("fspath", (obj,))
            .map_err(|e| errors::input_type("source", format!("os.fspath() failed: {e}")))?;
        let path: PathBuf = path.extract().map_err(|_| {
            errors::input_type("source", "a bytes path is not supported; pass a str path")
        })?;
        let label = label.unwrap_or_else(|| path.display().to_string());
        return Ok(match open_regular(&path)? {
            Some(file) => (
                LogSource::File {
                    label: path.display().to_string(),
                    file: Arc::new(file),
                },
                label,
            ),
            None => (LogSource::Path(path), label),
        });
    }
    if let Ok(view) = obj.cast::<pyo3::types::PyMemoryView>() {
        let bytes = py
            .get_type::<PyBytes>()
            .call1((view,))?
            .cast_into::<PyBytes>()?;
        let label = label.unwrap_or_else(|| "<bytes>".into());
        return Ok((LogSource::Bytes(bytes.as_bytes().into()), label));
    }
    if obj.hasattr("read")? {
        let read = obj.getattr("read")?;
        if !read.is_callable() {
            return Err(errors::input_type(
                "source",
                format!(
                    "expected a path (str or os.PathLike), bytes, or a binary file object, got \
                     {} whose read is {}, not a method",
                    type_name(obj),
                    type_name(&read)
                ),
            ));
        }
        let label = label.unwrap_or_else(|| {
            obj.getattr("name")
                .ok()
                .and_then(|n| n.extract::<String>().ok())
                .unwrap_or_else(|| "<stream>".into())
        });
        let seekable = obj
            .call_method0("seekable")
            .and_then(|s| s.is_truthy())
            .unwrap_or(false);
        let start: Option<u64> = if seekable {
            let at = obj
                .call_method0("tell")
                .map_err(|e| errors::input_type("source", format!("tell() failed: {e}")))?;
            Some(crate::args::uint(&at, "source.tell()", u64::MAX)?)
        } else {
            None
        };
        let file: Py<PyAny> = obj.clone().unbind();
        let opened = AtomicBool::new(false);
        let held = Arc::clone(held);
        let stream_label = label.clone();
        let open = move || -> std::io::Result<Box<dyn Read + Send>> {
            if opened.swap(true, Ordering::SeqCst) {
                // A second pass over the log (its first events did not decide the source of
                // motion): rewind.
                let Some(start) = start else {
                    return Err(std::io::Error::other(format!(
                        "{stream_label}: the replay must read this log twice and the stream \
                         cannot seek back; pass a path, bytes, or a seekable file object"
                    )));
                };
                Python::attach(|py| {
                    file.bind(py)
                        .call_method1("seek", (start,))
                        .map(drop)
                        .map_err(|e| hold(&held, e))
                })?;
            }
            let reader = PyReader {
                file: Python::attach(|py| file.clone_ref(py)),
                held: Arc::clone(&held),
                excess: Vec::new(),
                taken: 0,
            };
            Ok(Box::new(std::io::BufReader::with_capacity(1 << 20, reader)))
        };
        return Ok((
            LogSource::Stream(Opener {
                label: label.clone(),
                open: Arc::new(open),
            }),
            label,
        ));
    }
    Err(errors::input_type(
        "source",
        format!(
            "expected a path (str or os.PathLike), bytes, or a binary file object, got {}",
            type_name(obj)
        ),
    ))
}

/// Opens the log at `path` once, the handle the replay then reads, and refuses it when
/// it is not a regular file (after links): a named pipe, a device or a socket would
/// block the replay or be read twice. The file is opened without blocking (a named pipe
/// with no writer opens at once) and its kind is read from the open handle, so a path
/// swapped for a pipe between a check and the open cannot block the replay. Their bytes
/// can still be replayed through a file object (`open(path, "rb")`), read once. `None`
/// for a path that cannot be opened or is a folder: the replay's own error says so.
fn open_regular(path: &std::path::Path) -> PyResult<Option<std::fs::File>> {
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(rustix::fs::OFlags::NONBLOCK.bits() as i32);
    }
    let Ok(file) = options.open(path) else {
        return Ok(None);
    };
    let shown = || adp_core::error::brief(&path.display().to_string());
    match file.metadata() {
        Ok(m) if m.is_file() => {}
        Ok(m) if m.is_dir() => return Ok(None),
        _ => {
            return Err(LogError::new_err(format!(
                "{}: not a regular file (a named pipe, device or socket); adp.replay reads \
                 regular files, or a stream passed as a file object (open(path, 'rb'))",
                shown()
            )));
        }
    }
    #[cfg(unix)]
    rustix::fs::fcntl_getfl(&file)
        .and_then(|flags| rustix::fs::fcntl_setfl(&file, flags - rustix::fs::OFlags::NONBLOCK))
        .map_err(|e| LogError::new_err(format!("{}: cannot read the file: {e}", shown())))?;
    Ok(Some(file))
}

/// An error of the replay as a Python exception: a config error as `adp.ConfigError`,
/// anything else as `fallback`, with the whole chain in the message as `adp-cli` prints
/// it (`label: what: why` when `label` is given).
fn py_error(e: ReplayError, label: Option<&str>, fallback: fn(String) -> PyErr) -> PyErr {
    let config = e.is_config();
    let e = anyhow::Error::from(e);
    let text = match label {
        Some(label) => format!("{:#}", e.context(label.to_string())),
        None => format!("{e:#}"),
    };
    if config {
        ConfigError::new_err(text)
    } else {
        fallback(text)
    }
}

/// Raises each note of a config as an `adp.ConfigWarning`, attributed to the line that
/// called `adp.replay` (an exception where the warnings filter makes it one).
fn warn(py: Python<'_>, notes: &[Note]) -> PyResult<()> {
    if notes.is_empty() {
        return Ok(());
    }
    let category = py.import("adp._errors")?.getattr("ConfigWarning")?;
    let warnings = py.import("warnings")?;
    for note in notes {
        warnings.call_method1("warn", (format!("config: {note}"), &category))?;
    }
    Ok(())
}

fn log_error(text: String) -> PyErr {
    LogError::new_err(text)
}

fn value_error(text: String) -> PyErr {
    InvalidValueError::new_err(text)
}

/// `field`: `"ROLE=PATH"`, a list of them, or a dict `{role: path}`.
fn fields(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<String>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    if obj.is_instance_of::<PyString>() {
        return Ok(vec![crate::args::text(obj, "field")?]);
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut out = Vec::new();
        for (k, v) in d.iter() {
            let (k, v) = (
                crate::args::text(&k, "field")?,
                crate::args::text(&v, "field")?,
            );
            out.push(format!("{k}={v}"));
        }
        return Ok(out);
    }
    let wrong = || {
        errors::input_type(
            "field",
            format!(
                "expected 'ROLE=PATH', a list of them or a dict {{role: path}}, got {}",
                type_name(obj)
            ),
        )
    };
    if !(obj.is_instance_of::<PyList>() || obj.is_instance_of::<pyo3::types::PyTuple>()) {
        return Err(wrong());
    }
    obj.try_iter()
        .map_err(|_| wrong())?
        .map(|item| crate::args::text(&item?, "field"))
        .collect()
}

/// The config keyword: a path, or a dict in the config file's format.
fn config_of(obj: &Bound<'_, PyAny>) -> PyResult<GateChoice> {
    if let Ok(dict) = obj.cast::<PyDict>() {
        let map = convert::dict_to_json(dict, "config")?;
        let config = errors::core(Config::from_json_map(map))?;
        return Ok(GateChoice::Given {
            config,
            label: "config (dict)".into(),
        });
    }
    let path = obj
        .py()
        .import("os")?
        .call_method1("fspath", (obj,))
        .map_err(|_| {
            errors::input_type(
                "config",
                format!(
                    "expected a path (str or os.PathLike) or a dict, got {}",
                    type_name(obj)
                ),
            )
        })?;
    let path: PathBuf = path.extract().map_err(|_| {
        errors::input_type("config", "a bytes path is not supported; pass a str path")
    })?;
    Ok(GateChoice::File(path))
}

/// Replays a log through a gate and audits the decisions it holds, as `adp-cli replay`
/// does (the same Rust code): `source` is a path, `bytes`, or a binary file object
/// (seekable, or the replay may refuse a log whose first events do not tell the source
/// of motion). The keywords are the CLI's flags (`--actions-topic` → `actions_topic`);
/// `field` is `"ROLE=PATH"`, a list of them or a dict, `config` a path or a dict, `label`
/// names a source in the report (default: the path, the file object's `name`, or
/// `<bytes>`).
///
/// Damage does not raise: what was intact is replayed and `report["ending"]` says how the
/// file ended. Raises `adp.LogError` when nothing can be replayed (not an MCAP log, no
/// chunks or poses, no window closed), `adp.ConfigError` for a bad preset or config, and
/// `adp.InvalidValueError` for other bad settings; a config's keys read without effect
/// (or read specially) are `adp.ConfigWarning`s.
#[pyfunction]
#[pyo3(signature = (
    source, *, preset = String::from("official"), config = None, mode = None, omega = None,
    actions_topic = None, pose_topic = None, decision_topic = None, field = None,
    model = String::from("openvla-oft-7b"), ratio = None, tolerance = 1e-9, no_audit = false, label = None,
), text_signature = "(source, *, preset='official', config=None, mode=None, omega=None, \
    actions_topic=None, pose_topic=None, decision_topic=None, field=None, \
    model='openvla-oft-7b', ratio=None, tolerance=1e-09, no_audit=False, label=None)")]
#[allow(clippy::too_many_arguments)]
pub fn replay(
    py: Python<'_>,
    source: &Bound<'_, PyAny>,
    #[pyo3(from_py_with = args::preset)] preset: String,
    config: Option<&Bound<'_, PyAny>>,
    #[pyo3(from_py_with = args::mode)] mode: Option<String>,
    #[pyo3(from_py_with = args::omega)] omega: Option<usize>,
    #[pyo3(from_py_with = args::actions_topic)] actions_topic: Option<String>,
    #[pyo3(from_py_with = args::pose_topic)] pose_topic: Option<String>,
    #[pyo3(from_py_with = args::decision_topic)] decision_topic: Option<String>,
    field: Option<&Bound<'_, PyAny>>,
    #[pyo3(from_py_with = args::model)] model: String,
    #[pyo3(from_py_with = args::replay_ratio)] ratio: Option<f64>,
    #[pyo3(from_py_with = args::tolerance)] tolerance: f64,
    #[pyo3(from_py_with = args::no_audit)] no_audit: bool,
    #[pyo3(from_py_with = args::label)] label: Option<String>,
) -> PyResult<PyReplay> {
    let held: Held = Arc::new(Mutex::new(None));
    let (source, label) = source_of(source, label, &held)?;
    let mode: Option<Mode> = mode
        .as_deref()
        .map(|m| args::choice(m, "mode"))
        .transpose()?;
    let choice = match config.filter(|c| !c.is_none()) {
        Some(c) => config_of(c)?,
        None => GateChoice::Preset(preset.to_string()),
    };
    let Configured { mut options, notes } =
        ReplayOptions::configure(choice).map_err(|e| py_error(e, None, value_error))?;
    warn(py, &notes)?;
    options.cost.model = model.to_string();
    if let Some(ratio) = ratio {
        options.cost.ratio = ratio;
    }
    options.tolerance.rel = tolerance;
    options
        .check()
        .map_err(|e| py_error(e, None, value_error))?;
    options.omega = omega;
    options.read.actions_topic = actions_topic;
    options.read.pose_topic = pose_topic;
    options.read.decision_topic = decision_topic;
    for f in fields(field)? {
        options
            .add_field(&f)
            .map_err(|e| py_error(e, None, value_error))?;
    }
    options.mode = mode;
    options.audit = !no_audit;
    let mut observer = Interruptible {
        records: Records::default(),
        events: 0,
        held: Arc::clone(&held),
    };
    let signals = Signals {
        unchecked: std::sync::atomic::AtomicU64::new(0),
        held: Arc::clone(&held),
    };
    let result = py.detach(|| {
        adp_replay::replay_with_progress(&source, &options, &mut observer, Some(&signals))
    });
    if let Some(e) = held.lock().ok().and_then(|mut h| h.take()) {
        return Err(e);
    }
    let file = result.map_err(|e| py_error(e, Some(&label), log_error))?;
    let report = options.report(&label, &file);
    Ok(PyReplay {
        records: observer.records.0,
        report,
        initial: file.initial,
    })
}

/// The result of `adp.replay`: the decisions, the report, and the decisions as a table.
#[pyclass(frozen, module = "adp", name = "Replay")]
pub struct PyReplay {
    records: Vec<Record>,
    report: EpisodeReport,
    initial: State,
}

#[pymethods]
impl PyReplay {
    /// The replayed decisions, in window order (`adp.Decision`; window 2 first: window 1
    /// runs with the gate's initial state, `initial_state`).
    #[getter]
    fn decisions(&self) -> Vec<PyDecision> {
        self.records
            .iter()
            .map(|r| PyDecision(r.decision))
            .collect()
    }

    /// Log times of the decisions, ns (the time of the last message each depends on).
    #[getter]
    fn log_times(&self) -> Vec<u64> {
        self.records.iter().map(|r| r.log_time).collect()
    }

    /// The state window 1 ran with.
    #[getter]
    fn initial_state(&self) -> &'static str {
        self.initial.as_str()
    }

    /// The report, as `adp-cli replay --report` writes it: the episode's row (`path`,
    /// `task`, `outcome`, `exit_code`, `windows`, `pruned`, `gamma`, `flops_saved`, `audit`,
    /// `first_divergence`, `ending`, `damage`, ...) and the details (`skipped_parts`,
    /// `mismatch_list`, `notes`, ...).
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let value = serde_json::to_value(&self.report)
            .map_err(|e| errors::value("report", format!("does not serialise: {e}")))?;
        convert::json_to_py(py, &value)
    }

    /// `success`, `mismatch` (the audit disagrees) or `damaged` (data missing).
    #[getter]
    fn outcome(&self) -> &str {
        &self.report.episode.outcome
    }

    /// The exit code `adp-cli replay` gives this log: 0, 1 (mismatch) or 3 (damaged).
    #[getter]
    fn exit_code(&self) -> u8 {
        self.report.episode.exit_code
    }

    /// The decisions as NumPy arrays, one per column (`adp_replay::columns`): `window`,
    /// `closed_window`, `log_time` (uint64), `state` (str), `pruned` (bool), `reason`
    /// (str), `delta` and one per threshold (`mean`, `ema`, `max`, `min`; float64, NaN when
    /// absent), `raw` (str, `""` when absent), `streak` (uint32).
    fn to_numpy<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let np = py.import("numpy")?;
        let out = PyDict::new(py);
        for c in Column::iter() {
            let cells = self.records.iter().map(|r| c.cell(r));
            let array = match c.kind() {
                Kind::U64 => cells
                    .map(|x| if let Cell::U64(v) = x { v } else { 0 })
                    .collect::<Vec<u64>>()
                    .into_pyarray(py)
                    .into_any(),
                Kind::U32 => cells
                    .map(|x| if let Cell::U32(v) = x { v } else { 0 })
                    .collect::<Vec<u32>>()
                    .into_pyarray(py)
                    .into_any(),
                Kind::Bool => cells
                    .map(|x| matches!(x, Cell::Bool(true)))
                    .collect::<Vec<bool>>()
                    .into_pyarray(py)
                    .into_any(),
                Kind::F64 => cells
                    .map(|x| match x {
                        Cell::F64(Some(v)) => v,
                        _ => f64::NAN,
                    })
                    .collect::<Vec<f64>>()
                    .into_pyarray(py)
                    .into_any(),
                Kind::Str => {
                    let texts = cells.map(|x| match x {
                        Cell::Str(Some(v)) => v,
                        _ => "",
                    });
                    np.call_method1("array", (PyList::new(py, texts)?, "U"))?
                }
            };
            out.set_item(c.name(), array)?;
        }
        Ok(out)
    }

    /// The decisions as a `pyarrow.Table` with the columns of `to_numpy()`, absent values
    /// as nulls. Needs pyarrow (`pip install pyarrow`); raises `ImportError` without it.
    fn to_arrow<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pa = py.import("pyarrow").map_err(|e| {
            pyo3::exceptions::PyImportError::new_err(format!(
                "Replay.to_arrow() needs pyarrow, which is not installed \
                 (pip install pyarrow, or pip install \"adp-py[arrow]\"): {e}"
            ))
        })?;
        let arrays = PyDict::new(py);
        for c in Column::iter() {
            let mut values = Vec::with_capacity(self.records.len());
            for r in &self.records {
                values.push(match c.cell(r) {
                    Cell::U64(v) => v.into_pyobject(py)?.into_any(),
                    Cell::U32(v) => v.into_pyobject(py)?.into_any(),
                    Cell::Bool(v) => v.into_pyobject(py)?.to_owned().into_any(),
                    Cell::F64(v) => v.into_pyobject(py)?.into_any(),
                    Cell::Str(v) => v.into_pyobject(py)?.into_any(),
                });
            }
            let ty = match c.kind() {
                Kind::U64 => "uint64",
                Kind::U32 => "uint32",
                Kind::Bool => "bool_",
                Kind::F64 => "float64",
                Kind::Str => "string",
            };
            let kwargs = PyDict::new(py);
            kwargs.set_item("type", pa.getattr(ty)?.call0()?)?;
            let values = PyList::new(py, values)?;
            arrays.set_item(c.name(), pa.call_method("array", (values,), Some(&kwargs))?)?;
        }
        pa.call_method1("table", (arrays,))
    }

    fn __len__(&self) -> usize {
        self.records.len()
    }

    /// The summary line; the path (from a log's name or `label`) with its control
    /// characters escaped, as `adp-cli` shows names.
    fn __repr__(&self) -> String {
        let e = &self.report.episode;
        format!(
            "<adp.Replay {}: {} decisions, γ = {}, audit {}, {}>",
            escape(&e.path),
            self.records.len(),
            e.gamma.map_or("-".into(), |g| format!("{g:.3}")),
            e.audit.as_deref().unwrap_or("none"),
            e.ending.as_deref().unwrap_or("-"),
        )
    }
}

/// The report `adp-cli replay --report` writes for a file it could not replay: the row of
/// `path` with outcome `failed` and `error`.
#[pyfunction]
pub fn failed_report<'py>(
    py: Python<'py>,
    #[pyo3(from_py_with = args::path_text)] path: String,
    #[pyo3(from_py_with = args::error_text)] error: String,
) -> PyResult<Bound<'py, PyAny>> {
    let value = serde_json::to_value(EpisodeReport::failed(&path, &error))
        .map_err(|e| errors::value("report", format!("does not serialise: {e}")))?;
    convert::json_to_py(py, &value)
}

/// Totals per task of episode rows (the `report` dicts of `adp.replay`, or their row
/// fields): `{"tasks": [...], "all": {...}, "table": text}`, as the totals table
/// `adp-cli replay` prints over several files (task names with their control
/// characters escaped in `table` only). `γ = Σ pruned / Σ windows`; FLOPs saved at that
/// γ on the model and ρ of the first episode with an estimate.
#[pyfunction]
pub fn task_totals<'py>(
    py: Python<'py>,
    episodes: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut rows = Vec::new();
    let items = episodes.try_iter().map_err(|_| {
        errors::input_type(
            "episodes",
            format!(
                "expected an iterable of report rows (dicts), got {}",
                type_name(episodes)
            ),
        )
    })?;
    let (mut windows, mut pruned) = (0_u64, 0_u64);
    for (i, item) in items.enumerate() {
        // A row is no config: what py_to_json refuses (an integer past 64 bits) is a bad
        // row here.
        let value = convert::py_to_json(&item?, "episodes").map_err(|e| {
            if e.is_instance_of::<ConfigError>(py) {
                let text = e.value(py).to_string();
                let text = text.strip_prefix("config: ").unwrap_or(&text);
                errors::value("episodes", format!("row {i}: {text}"))
            } else {
                e
            }
        })?;
        let row: adp_replay::Episode = serde_json::from_value(value)
            .map_err(|e| errors::value("episodes", format!("row {i}: {e}")))?;
        if row.pruned > row.windows {
            return Err(errors::value(
                "episodes",
                format!(
                    "row {i}: pruned {} is more than its windows {}",
                    row.pruned, row.windows
                ),
            ));
        }
        // The totals add windows and pruned over every row: sums past 2⁶⁴ − 1 refused
        // here, not an overflow there.
        (windows, pruned) = match (
            windows.checked_add(row.windows),
            pruned.checked_add(row.pruned),
        ) {
            (Some(w), Some(p)) => (w, p),
            _ => {
                return Err(errors::value(
                    "episodes",
                    format!("row {i}: the windows of the rows sum past 2^64 - 1"),
                ));
            }
        };
        rows.push(row);
    }
    let totals = adp_replay::episode::totals(&rows);
    let mut value = serde_json::to_value(totals)
        .map_err(|e| errors::value("totals", format!("does not serialise: {e}")))?;
    // The table is text people read: task names (from the logs' metadata or folder
    // names) with their control characters escaped, as `adp-cli replay` prints them;
    // `tasks` and `all` keep them exactly.
    let shown: Vec<adp_replay::Episode> = rows
        .iter()
        .map(|e| adp_replay::Episode {
            task: e.task.as_deref().map(|t| escape(t).into_owned()),
            ..e.clone()
        })
        .collect();
    value["table"] = adp_replay::episode::totals_table(&shown).into();
    convert::json_to_py(py, &value)
}

/// The columns of an episode's row, in order, each with what it holds (`"int"`,
/// `"float"` or `"str"`; any may be `None`): the fields of `adp-cli replay --report`'s
/// rows, as Rust declares them.
#[pyfunction]
pub fn episode_columns() -> Vec<(&'static str, &'static str)> {
    adp_replay::Episode::columns()
        .into_iter()
        .map(|(name, kind)| (name, kind.as_str()))
        .collect()
}
