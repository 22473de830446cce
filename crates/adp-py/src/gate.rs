//! `adp.Gate` and `adp.Decision`: the ADP gate (SPEC §1–4) over `adp_core::Gate`.

use std::sync::{Mutex, MutexGuard};

use adp_core::config::{Config, GateConfig, Note, SelectorSettings};
use adp_core::{Decision, Gate, Reason, State, Threshold, Thresholds};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList, PyTuple};
use serde_json::{Value, json};

use crate::args;
use crate::convert::{self, Floats};
use crate::errors::{self, core};

/// Decisions a new gate keeps in `history` unless told otherwise.
pub const DEFAULT_HISTORY_LIMIT: usize = 10_000;

/// Version of the pickled state (`Gate.__getstate__`).
const STATE_VERSION: u64 = 1;

/// Everything a Python gate holds.
#[derive(Clone)]
struct Inner {
    gate: Gate,
    selector: SelectorSettings,
    notes: Vec<Note>,
    history_limit: usize,
}

/// The ADP gate of one episode: after each window (action chunk) it decides whether the
/// next window runs with full or pruned vision (SPEC §1–4).
///
/// Two sources of motion, either one with any preset:
///
/// - commanded: `gate.step(actions)` with the window's `ω × 7` actions
///   `[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]`, composed by forward kinematics (the paper);
/// - observed: `gate.observe(position)` at the window's start and after each executed
///   action, then `gate.close_window()` (the reference code).
///
/// Each returns the `Decision` for the next window. A NaN or infinite action or position
/// never raises: that window's decision is full with reason `invalid_input` (SPEC §4).
///
/// `Gate(preset="official", **overrides)`: presets `official`, `official-avg`, `paper`;
/// every key of `Gate.keys()` can be overridden by keyword, checked as a config file's
/// key is. `history_limit` (keyword) bounds `gate.history` (default 10 000, 0 keeps none).
#[pyclass(frozen, module = "adp", name = "Gate")]
pub struct PyGate {
    inner: Mutex<Inner>,
}

impl PyGate {
    /// The gate's configuration as JSON text (the project's format).
    pub fn config_json(&self) -> PyResult<String> {
        serde_json::to_string(self.lock().gate.config())
            .map_err(|e| errors::config(format!("does not serialise: {e}")))
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic inside the core cannot leave the gate half-updated in a way that
        // matters more than losing the gate: keep serving it.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn with_config(config: Config, history_limit: usize) -> PyResult<Self> {
        let gate = core(Gate::new(config.gate))?.with_history(history_limit);
        Ok(PyGate {
            inner: Mutex::new(Inner {
                gate,
                selector: config.selector,
                notes: config.notes,
                history_limit,
            }),
        })
    }
}

fn config_from_object(obj: &Bound<'_, PyAny>) -> PyResult<Config> {
    if let Ok(dict) = obj.cast::<PyDict>() {
        let map = convert::dict_to_json(dict, "config")?;
        return core(Config::from_json_map(map));
    }
    let os = obj.py().import("os")?;
    let path = os.call_method1("fspath", (obj,)).map_err(|_| {
        errors::input_type(
            "config",
            format!(
                "expected a path (str or os.PathLike) or a dict, got {}",
                convert::type_name(obj)
            ),
        )
    })?;
    let path: std::path::PathBuf = path.extract().map_err(|_| {
        errors::input_type("config", "a bytes path is not supported; pass a str path")
    })?;
    core(Config::from_path(path))
}

fn history_limit(limit: Option<usize>) -> usize {
    limit.unwrap_or(DEFAULT_HISTORY_LIMIT)
}

#[pymethods]
impl PyGate {
    #[new]
    #[pyo3(
        signature = (preset = String::from("official"), *, history_limit = None, **overrides),
        text_signature = "(preset='official', *, history_limit=None, **overrides)"
    )]
    fn new(
        #[pyo3(from_py_with = args::preset)] preset: String,
        #[pyo3(from_py_with = args::history_limit)] history_limit: Option<usize>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let mut gate = core(GateConfig::preset(&preset))?;
        if let Some(overrides) = overrides {
            for (key, value) in overrides.iter() {
                let key = args::text(&key, "overrides")?;
                let value = convert::py_to_json(&value, &key)?;
                core(gate.set(&key, value))?;
            }
        }
        PyGate::with_config(
            Config {
                gate,
                ..Config::default()
            },
            self::history_limit(history_limit),
        )
    }

    /// A gate from a config: a path to a `.toml` or `.json` file, or a dict. The project's
    /// format names a `preset` and overrides keys of it, with a `selector` table; the
    /// reference implementation's `prune_v2_config.json` keys are read as the reference
    /// reads them (SPEC §4), and keys it ignores are listed in `gate.notes`.
    #[staticmethod]
    #[pyo3(signature = (config, *, history_limit = None))]
    fn from_config(
        config: &Bound<'_, PyAny>,
        #[pyo3(from_py_with = args::history_limit)] history_limit: Option<usize>,
    ) -> PyResult<Self> {
        let config = config_from_object(config)?;
        PyGate::with_config(config, self::history_limit(history_limit))
    }

    /// The keys a gate config (and `Gate(**overrides)`) accepts.
    #[staticmethod]
    fn keys() -> Vec<String> {
        GateConfig::keys()
    }

    /// The preset names.
    #[staticmethod]
    fn presets() -> Vec<&'static str> {
        adp_core::config::PRESETS.to_vec()
    }

    /// The state of the window running now (`"full"` or `"pruned"`): before any window
    /// closes, window 1's; after a decision, the decided one.
    #[getter]
    fn state(&self) -> &'static str {
        self.lock().gate.state().as_str()
    }

    /// Whether the window running now is pruned.
    #[getter]
    fn pruned(&self) -> bool {
        self.lock().gate.state().is_pruned()
    }

    /// The number of the window running now, from 1.
    #[getter]
    fn window(&self) -> u64 {
        self.lock().gate.window()
    }

    /// Consecutive pruned windows up to the one running now.
    #[getter]
    fn streak(&self) -> u32 {
        self.lock().gate.streak()
    }

    /// Valid deltas the rule has seen.
    #[getter]
    fn deltas_seen(&self) -> u64 {
        self.lock().gate.deltas_seen()
    }

    /// Poses in the open observed window, its shared start pose included.
    #[getter]
    fn open_poses(&self) -> usize {
        self.lock().gate.open_poses()
    }

    /// The gate's configuration as a dict (every key of `Gate.keys()`).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let value = serde_json::to_value(self.lock().gate.config())
            .map_err(|e| errors::config(format!("does not serialise: {e}")))?;
        convert::json_to_py(py, &value)
    }

    /// The selector settings the config carried: `ratio`, `split`, `layer`.
    #[getter]
    fn selector<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let value = serde_json::to_value(&self.lock().selector)
            .map_err(|e| errors::config(format!("does not serialise: {e}")))?;
        convert::json_to_py(py, &value)
    }

    /// Keys of the config accepted without effect or read specially: `{key: message}`.
    #[getter]
    fn notes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let notes = self.lock().notes.clone();
        let dict = PyDict::new(py);
        for note in notes {
            dict.set_item(note.key, note.message)?;
        }
        Ok(dict)
    }

    /// The kept decisions, oldest first (at most `history_limit`).
    #[getter]
    fn history(&self) -> Vec<PyDecision> {
        let decisions: Vec<Decision> = self.lock().gate.history().copied().collect();
        decisions.into_iter().map(PyDecision).collect()
    }

    /// How many decisions `history` keeps.
    #[getter]
    fn history_limit(&self) -> usize {
        self.lock().history_limit
    }

    /// Changes how many decisions `history` keeps (the oldest go first).
    fn set_history_limit(&self, #[pyo3(from_py_with = args::limit)] limit: usize) {
        let mut inner = self.lock();
        inner.gate.set_history_limit(limit);
        inner.history_limit = limit;
    }

    /// The kept decisions as a NumPy structured array, one row per decision, fields
    /// `window`, `closed_window` (int64), `state` (str), `pruned` (bool), `reason` (str),
    /// `delta`, then one per threshold name (`mean`, `ema`, `max`, `min`; float64, NaN
    /// where absent), `raw` (str,
    /// `""` where absent), `streak` (int64).
    fn history_array<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let decisions: Vec<Decision> = self.lock().gate.history().copied().collect();
        let rows = PyList::empty(py);
        let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
        for d in &decisions {
            let mut row: Vec<Bound<'py, PyAny>> = vec![
                d.window.into_pyobject(py)?.into_any(),
                d.closed_window().into_pyobject(py)?.into_any(),
                d.state.as_str().into_pyobject(py)?.into_any(),
                d.state.is_pruned().into_pyobject(py)?.to_owned().into_any(),
                d.reason.as_str().into_pyobject(py)?.into_any(),
                nan(d.delta).into_pyobject(py)?.into_any(),
            ];
            for (_, v) in d.thresholds.iter() {
                row.push(nan(v).into_pyobject(py)?.into_any());
            }
            row.push(
                d.raw
                    .map_or("", State::as_str)
                    .into_pyobject(py)?
                    .into_any(),
            );
            row.push(d.streak.into_pyobject(py)?.into_any());
            rows.append(PyTuple::new(py, row)?)?;
        }
        let mut dtype = vec![
            ("window", "<i8"),
            ("closed_window", "<i8"),
            ("state", "<U6"),
            ("pruned", "?"),
            ("reason", "<U20"),
            ("delta", "<f8"),
        ];
        dtype.extend(Threshold::ALL.iter().map(|t| (t.name(), "<f8")));
        dtype.extend([("raw", "<U6"), ("streak", "<i8")]);
        let kwargs = PyDict::new(py);
        kwargs.set_item("dtype", dtype)?;
        py.import("numpy")?
            .getattr("array")?
            .call((rows,), Some(&kwargs))
    }

    /// Commanded mode (SPEC §2): closes the window whose actions are `actions`
    /// (`ω × 7`, rows `[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]`), composed from the pose where the
    /// previous chunk ended (identity at first, or `start_position` /
    /// `start_orientation` `[x, y, z, w]` when given), and returns the next window's
    /// decision. Raises `ShapeError` for a bad shape; NaN or ±Inf (in the actions or the
    /// start pose, or an all-zero start quaternion) gives a full, `invalid_input`
    /// decision.
    #[pyo3(signature = (actions, *, start_position = None, start_orientation = None))]
    fn step(
        &self,
        actions: &Bound<'_, PyAny>,
        start_position: Option<&Bound<'_, PyAny>>,
        start_orientation: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyDecision> {
        let chunk = Floats::read(actions, "actions")?;
        match chunk.shape() {
            [w, 7] if *w >= 1 => {}
            shape => {
                return Err(errors::shape(
                    "actions",
                    "an array of shape (ω, 7) with ω ≥ 1",
                    format!("shape {}", convert::shape_str(shape)),
                ));
            }
        }
        let start = match (start_position, start_orientation) {
            (None, None) => None,
            (Some(p), q) => {
                let p = convert::floats::<3>(p, "start_position", "[x, y, z] (metres)")?;
                let q = match q {
                    Some(q) => {
                        convert::floats::<4>(q, "start_orientation", "[x, y, z, w] (quaternion)")?
                    }
                    None => [0.0, 0.0, 0.0, 1.0],
                };
                Some((p, q))
            }
            (None, Some(_)) => {
                return Err(errors::value(
                    "start_orientation",
                    "needs start_position as well",
                ));
            }
        };
        let mut inner = self.lock();
        let gate = &mut inner.gate;
        let decision = match (&chunk, start) {
            (Floats::F32(a), None) => gate.step(a.slice("actions")?),
            (Floats::F64(a), None) => gate.step(a.slice("actions")?),
            (Floats::F32(a), Some((p, q))) => gate.step_from_quaternion(a.slice("actions")?, p, q),
            (Floats::F64(a), Some((p, q))) => gate.step_from_quaternion(a.slice("actions")?, p, q),
        };
        core(decision).map(PyDecision)
    }

    /// Observed mode (SPEC §2): reports the measured end-effector `position` `[x, y, z]`
    /// (metres) and optionally its `orientation` quaternion `[x, y, z, w]`: once at the
    /// window's start (the previous window's last pose serves when there is one) and
    /// after each executed action. NaN or ±Inf marks the window invalid; it never raises.
    #[pyo3(signature = (position, orientation = None))]
    fn observe(
        &self,
        position: &Bound<'_, PyAny>,
        orientation: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let p = convert::floats::<3>(position, "position", "[x, y, z] (metres)")?;
        let q = match orientation {
            Some(q) => Some(convert::floats::<4>(
                q,
                "orientation",
                "[x, y, z, w] (quaternion)",
            )?),
            None => None,
        };
        core(self.lock().gate.observe(p, q))
    }

    /// Observed mode: closes the open window, computes its δ from the observed poses
    /// (SPEC §2) and returns the next window's decision (SPEC §3–4). A window nothing was
    /// observed for is full, `invalid_input`.
    ///
    /// `close_window(poses)` takes the whole window in one call: `poses` its positions
    /// `(n, 3)` (start first, `n ≥ 1`; `ω + 1` rows for a chunk of ω actions),
    /// `orientations` their quaternions `(n, 4)` `[x, y, z, w]` when the distance needs
    /// them. The same as `observe` for each row into an empty window, then
    /// `close_window()`: the first row replaces the start pose the previous window
    /// left, NaN or ±Inf gives a full, `invalid_input` decision, and the last row starts
    /// the next window. `float64` or `float32` C-contiguous arrays are read in place.
    /// Raises `ShapeError` for a bad shape and `InvalidValueError` when poses were
    /// reported with `observe` since the last close (nothing changes then).
    #[pyo3(signature = (poses = None, orientations = None))]
    fn close_window(
        &self,
        poses: Option<&Bound<'_, PyAny>>,
        orientations: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyDecision> {
        let Some(poses) = poses.filter(|p| !p.is_none()) else {
            if orientations.is_some_and(|o| !o.is_none()) {
                return Err(errors::value("orientations", "needs poses as well"));
            }
            return Ok(PyDecision(self.lock().gate.close_window()));
        };
        let positions = window_array(poses, "poses", 3, None)?;
        let rows = positions.shape()[0];
        let orientations = match orientations.filter(|o| !o.is_none()) {
            Some(o) => Some(window_array(o, "orientations", 4, Some(rows))?),
            None => None,
        };
        let mut inner = self.lock();
        let gate = &mut inner.gate;
        let (p, q) = ("poses", "orientations");
        let decision = match (&positions, &orientations) {
            (Floats::F64(a), None) => gate.close_window_from::<f64, f64>(a.slice(p)?, None),
            (Floats::F32(a), None) => gate.close_window_from::<f32, f64>(a.slice(p)?, None),
            (Floats::F64(a), Some(Floats::F64(b))) => {
                gate.close_window_from(a.slice(p)?, Some(b.slice(q)?))
            }
            (Floats::F64(a), Some(Floats::F32(b))) => {
                gate.close_window_from(a.slice(p)?, Some(b.slice(q)?))
            }
            (Floats::F32(a), Some(Floats::F64(b))) => {
                gate.close_window_from(a.slice(p)?, Some(b.slice(q)?))
            }
            (Floats::F32(a), Some(Floats::F32(b))) => {
                gate.close_window_from(a.slice(p)?, Some(b.slice(q)?))
            }
        };
        core(decision).map(PyDecision)
    }

    /// Decides the next window from a δ computed elsewhere (`None` or NaN: invalid
    /// input, a full decision).
    #[pyo3(signature = (delta))]
    fn decide(&self, #[pyo3(from_py_with = args::delta)] delta: Option<f64>) -> PyDecision {
        PyDecision(self.lock().gate.decide(delta))
    }

    /// Starts the episode over with the same configuration (`history_limit` kept, the
    /// history emptied).
    fn reset(&self) {
        self.lock().gate.reset();
    }

    fn __repr__(&self) -> String {
        let inner = self.lock();
        let g = &inner.gate;
        let c = g.config();
        format!(
            "Gate(window={}, state='{}', rule='{}', source='{}', distance='{}')",
            g.window(),
            g.state(),
            name(serde_json::to_value(c.rule)),
            name(serde_json::to_value(c.source)),
            name(serde_json::to_value(c.distance)),
        )
    }

    fn __copy__(&self) -> Self {
        PyGate {
            inner: Mutex::new(self.lock().clone()),
        }
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.__copy__()
    }

    /// The whole gate (state, configuration, history, notes) as bytes (JSON).
    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let inner = self.lock().clone();
        let state = json!({
            "version": STATE_VERSION,
            "gate": inner.gate,
            "selector": inner.selector,
            "notes": inner.notes,
            "history_limit": inner.history_limit,
        });
        let bytes = serde_json::to_vec(&state)
            .map_err(|e| errors::value("state", format!("does not serialise: {e}")))?;
        Ok(PyBytes::new(py, &bytes))
    }

    /// Restores what `__getstate__` returned, after checking that it is a state a gate
    /// can be in (`Gate::validate`); a rejected state changes nothing.
    fn __setstate__(&self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let state = state.cast::<PyBytes>().map_err(|_| {
            errors::input_type(
                "state",
                format!("expected bytes, got {}", convert::type_name(state)),
            )
        })?;
        let bad =
            |e: &dyn std::fmt::Display| errors::value("state", format!("not a gate state: {e}"));
        let value: Value = serde_json::from_slice(state.as_bytes()).map_err(|e| bad(&e))?;
        if value.get("version").and_then(Value::as_u64) != Some(STATE_VERSION) {
            return Err(bad(&format!("expected version {STATE_VERSION}")));
        }
        let field = |k: &str| value.get(k).cloned().unwrap_or(Value::Null);
        let mut inner = Inner {
            gate: serde_json::from_value(field("gate")).map_err(|e| bad(&e))?,
            selector: serde_json::from_value(field("selector")).map_err(|e| bad(&e))?,
            notes: serde_json::from_value(field("notes")).map_err(|e| bad(&e))?,
            history_limit: serde_json::from_value(field("history_limit")).map_err(|e| bad(&e))?,
        };
        inner.gate.validate().map_err(|e| bad(&e))?;
        inner.selector.validate().map_err(|e| bad(&e))?;
        inner.gate.set_history_limit(inner.history_limit);
        *self.lock() = inner;
        Ok(())
    }

    fn __getnewargs__<'py>(&self, py: Python<'py>) -> Bound<'py, PyTuple> {
        PyTuple::empty(py)
    }
}

/// Reads argument `name` of `close_window` as an `(n, width)` array of floats with
/// `n ≥ 1` (`n = rows` when given), in place when it is a C-contiguous `float32` or
/// `float64` array.
fn window_array<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    width: usize,
    rows: Option<usize>,
) -> PyResult<Floats<'py>> {
    let array = Floats::read(obj, name)?;
    match (array.shape(), rows) {
        ([n, w], None) if *n >= 1 && *w == width => Ok(array),
        ([n, w], Some(r)) if *n == r && *w == width => Ok(array),
        (shape, _) => {
            let what = if width == 3 {
                "positions, the window's start first"
            } else {
                "quaternions [x, y, z, w], one per position"
            };
            let expected = match rows {
                None => format!("an array of shape (n, {width}) with n ≥ 1 ({what})"),
                Some(r) => format!("an array of shape ({r}, {width}) ({what})"),
            };
            Err(errors::shape(
                name,
                expected,
                format!("shape {}", convert::shape_str(shape)),
            ))
        }
    }
}

/// The name of a config enum value, as it appears in a config.
fn name(value: serde_json::Result<Value>) -> String {
    match value {
        Ok(Value::String(s)) => s,
        Ok(other) => other.to_string(),
        Err(_) => "?".into(),
    }
}

/// One gate decision: the state of window `window`, decided when window
/// `closed_window = window − 1` closed (SPEC §4). `delta` is that window's motion
/// (`None` when its input was invalid), the thresholds are what δ was compared with
/// (`mean`, `ema`, `max`, `min`; `None` where the rule has none), `raw` the rule's answer
/// before cold start and the consecutive-prune reset, `streak` the pruned streak
/// including this decision.
#[pyclass(frozen, eq, module = "adp", name = "Decision")]
#[derive(Clone, PartialEq)]
pub struct PyDecision(pub Decision);

fn thresholds_dict<'py>(py: Python<'py>, t: &Thresholds) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    for (threshold, value) in t.iter() {
        dict.set_item(threshold.name(), value)?;
    }
    Ok(dict)
}

#[pymethods]
impl PyDecision {
    /// Builds a decision record (as `to_dict()` describes it), e.g. to compare with.
    #[new]
    #[pyo3(signature = (window, state, reason, delta = None, thresholds = None, raw = None, streak = 0))]
    fn new(
        #[pyo3(from_py_with = args::window)] window: u64,
        #[pyo3(from_py_with = args::state)] state: String,
        #[pyo3(from_py_with = args::reason)] reason: String,
        #[pyo3(from_py_with = args::delta)] delta: Option<f64>,
        thresholds: Option<&Bound<'_, PyAny>>,
        #[pyo3(from_py_with = args::raw)] raw: Option<String>,
        #[pyo3(from_py_with = args::streak)] streak: u32,
    ) -> PyResult<Self> {
        let (state, reason, raw) = (state.as_str(), reason.as_str(), raw.as_deref());
        let reason: Reason = args::choice(reason, "reason")?;
        let mut t = Thresholds::default();
        if let Some(d) = thresholds.filter(|d| !d.is_none()) {
            let d = d.cast::<PyDict>().map_err(|_| {
                errors::input_type(
                    "thresholds",
                    format!("expected a dict, got {}", convert::type_name(d)),
                )
            })?;
            for (k, v) in d.iter() {
                let k = args::text(&k, "thresholds")?;
                let v = match v.is_none() {
                    true => None,
                    false => Some(args::float(&v, "thresholds")?),
                };
                let threshold: Threshold = args::choice(&k, "thresholds")?;
                t.set(threshold, v);
            }
        }
        Ok(PyDecision(Decision {
            window,
            state: args::choice(state, "state")?,
            reason,
            delta,
            thresholds: t,
            raw: raw.map(|r| args::choice(r, "raw")).transpose()?,
            streak,
        }))
    }

    /// The 1-based number of the window this state is for (the first decision is for
    /// window 2).
    #[getter]
    fn window(&self) -> u64 {
        self.0.window
    }

    /// The window whose motion decided, `window − 1`.
    #[getter]
    fn closed_window(&self) -> u64 {
        self.0.closed_window()
    }

    /// `"full"` or `"pruned"`.
    #[getter]
    fn state(&self) -> &'static str {
        self.0.state.as_str()
    }

    /// Whether window `window` runs pruned.
    #[getter]
    fn pruned(&self) -> bool {
        self.0.is_pruned()
    }

    /// Why: `cold_start`, `insufficient_history`, `above`, `below`, `middle_hold`,
    /// `middle_prune`, `streak_reset`, `invalid_input` or `baseline`.
    #[getter]
    fn reason(&self) -> &'static str {
        self.0.reason.as_str()
    }

    /// The motion δ of the closed window; `None` when its input was invalid.
    #[getter]
    fn delta(&self) -> Option<f64> {
        self.0.delta
    }

    /// `{"mean": …, "ema": …, "max": …, "min": …}`, `None` where the rule has none.
    #[getter]
    fn thresholds<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        thresholds_dict(py, &self.0.thresholds)
    }

    /// The cumulative mean (`mean` rule).
    #[getter]
    fn mean(&self) -> Option<f64> {
        self.0.thresholds.get(Threshold::Mean)
    }

    /// The exponential moving average (`ema` rule).
    #[getter]
    fn ema(&self) -> Option<f64> {
        self.0.thresholds.get(Threshold::Ema)
    }

    /// `max(P)` over the previous deltas (`extrema` rule).
    #[getter]
    fn max(&self) -> Option<f64> {
        self.0.thresholds.get(Threshold::Max)
    }

    /// `min(P)` over the previous deltas (`extrema` rule).
    #[getter]
    fn min(&self) -> Option<f64> {
        self.0.thresholds.get(Threshold::Min)
    }

    /// The threshold δ had to reach to prune: `max`, else `ema`, else `mean`.
    #[getter]
    fn upper(&self) -> Option<f64> {
        self.0.thresholds.upper()
    }

    /// The threshold below which δ keeps full vision: `min`, else `ema`, else `mean`.
    #[getter]
    fn lower(&self) -> Option<f64> {
        self.0.thresholds.lower()
    }

    /// The rule's answer before cold start and the reset (`None`: not consulted).
    #[getter]
    fn raw(&self) -> Option<&'static str> {
        self.0.raw.map(State::as_str)
    }

    /// Consecutive pruned decisions up to and including this one.
    #[getter]
    fn streak(&self) -> u32 {
        self.0.streak
    }

    /// The record as a dict: `window`, `closed_window`, `state`, `pruned`, `reason`,
    /// `delta`, `thresholds` (a dict), `raw`, `streak`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = &self.0;
        let dict = PyDict::new(py);
        dict.set_item("window", d.window)?;
        dict.set_item("closed_window", d.closed_window())?;
        dict.set_item("state", d.state.as_str())?;
        dict.set_item("pruned", d.is_pruned())?;
        dict.set_item("reason", d.reason.as_str())?;
        dict.set_item("delta", d.delta)?;
        dict.set_item("thresholds", thresholds_dict(py, &d.thresholds)?)?;
        dict.set_item("raw", d.raw.map(State::as_str))?;
        dict.set_item("streak", d.streak)?;
        Ok(dict)
    }

    fn __repr__(&self) -> String {
        let d = &self.0;
        let mut parts = vec![
            format!("window={}", d.window),
            format!("state='{}'", d.state),
            format!("reason='{}'", d.reason),
            match d.delta {
                Some(x) => format!("delta={}", py_float(x)),
                None => "delta=None".into(),
            },
        ];
        for (threshold, v) in d.thresholds.iter() {
            if let Some(v) = v {
                parts.push(format!("{threshold}={}", py_float(v)));
            }
        }
        parts.push(format!("streak={}", d.streak));
        format!("Decision({})", parts.join(", "))
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let d = &self.0;
        let args = (
            d.window,
            d.state.as_str(),
            d.reason.as_str(),
            d.delta,
            thresholds_dict(py, &d.thresholds)?,
            d.raw.map(State::as_str),
            d.streak,
        );
        (py.get_type::<PyDecision>(), args).into_pyobject(py)
    }
}

/// A float as Rust's shortest round-trip form (`0.25`, `1e-5`).
fn py_float(x: f64) -> String {
    format!("{x:?}")
}
