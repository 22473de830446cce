//! One replayed episode as a row of a fleet's table, and the totals per task.
//!
//! An [`EpisodeReport`] is what `adp-cli replay --report FILE` writes (one JSON object per input
//! file) and what `adp.replay(...).report` holds in Python: the [`Episode`] row (counts,
//! γ, the FLOPs estimate, the audit's verdict and first divergence, how the file ended),
//! plus the details behind it (what was skipped and why, the mismatches, the reader's
//! notes). [`totals`] sums rows by task: `γ = Σ pruned / Σ windows` over the task's
//! replayed episodes, and the FLOPs saved at that γ.
//!
//! An episode's task is its log's `task` metadata entry, else the name of the folder that
//! holds it ([`task_of`]).

use std::collections::BTreeMap;
use std::path::Path;

use adp_log::ReadReport;
use serde::{Deserialize, Serialize};

use crate::audit;
use crate::cost::{self, Estimate};
use crate::outcome::Outcome;
use crate::report::{FileReport, Integrity};

/// The metadata key naming an episode's task.
pub const TASK_KEY: &str = "task";

/// The task of an episode: the `task` entry of its `adp` metadata, else the name of the
/// folder holding `path` (`bucket/pick_cube/ep_0001.mcap` → `pick_cube`), else none.
///
/// ```
/// use adp_replay::episode::task_of;
/// assert_eq!(task_of("fleet/pick_cube/ep_0001.mcap", None).as_deref(), Some("pick_cube"));
/// assert_eq!(task_of("ep_0001.mcap", None), None);
/// assert_eq!(task_of("fleet/a/ep.mcap", Some("stack")).as_deref(), Some("stack"));
/// ```
pub fn task_of(path: &str, metadata_task: Option<&str>) -> Option<String> {
    if let Some(t) = metadata_task.map(str::trim).filter(|t| !t.is_empty()) {
        return Some(t.to_string());
    }
    Path::new(path)
        .parent()
        .and_then(Path::file_name)
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| !n.is_empty())
}

/// One episode's row: a flat record of scalars (every field a column of a table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// The file (or URI, or the name given to bytes in memory).
    pub path: String,
    /// The task ([`task_of`]).
    pub task: Option<String>,
    /// `success`, `mismatch`, `damaged` or `failed` (the file could not be replayed).
    pub outcome: String,
    /// The exit code `adp-cli replay` gives this file alone.
    pub exit_code: u8,
    /// Why the file could not be replayed (outcome `failed`).
    pub error: Option<String>,
    /// The source of motion: `commanded` or `observed`.
    pub mode: Option<String>,
    /// Windows that ran.
    pub windows: u64,
    /// Of those, windows that ran pruned.
    pub pruned: u64,
    /// Decisions made (windows closed).
    pub decisions: u64,
    /// Decisions with reason `invalid_input`.
    pub invalid: u64,
    /// Decisions with reason `streak_reset`.
    pub resets: u64,
    /// Action chunks read.
    pub chunks: u64,
    /// Poses read.
    pub poses: u64,
    /// The pruned share `γ = pruned / windows`.
    pub gamma: Option<f64>,
    /// The model of the FLOPs estimate.
    pub model: Option<String>,
    /// Its keep ratio ρ.
    pub ratio: Option<f64>,
    /// `F_base / F_episode` at γ.
    pub flops_ratio: Option<f64>,
    /// `1 − F_episode / F_base`: the share of the full-vision FLOPs saved.
    pub flops_saved: Option<f64>,
    /// The audit's verdict: `agrees`, `mismatch`, or none (no decisions logged, or not
    /// audited).
    pub audit: Option<String>,
    /// Logged decisions read.
    pub logged: u64,
    /// Windows compared.
    pub compared: u64,
    /// Mismatches.
    pub mismatches: u64,
    /// The window of the first divergence.
    pub first_divergence: Option<u64>,
    /// What differs there (`state, δ`, `missing in the replay`, ...).
    pub first_divergence_what: Option<String>,
    /// Its likely cause.
    pub first_divergence_cause: Option<String>,
    /// How the file ended: `intact`, `data_intact` (every message read; summary or footer
    /// damaged) or `damaged` (data missing).
    pub ending: Option<String>,
    /// Why, when not `intact`.
    pub damage: Option<String>,
    /// Damaged parts and undecodable messages skipped.
    pub skipped: u64,
    /// Bytes read.
    pub bytes_read: u64,
}

/// What a column of the episodes' table holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnKind {
    /// Whole numbers (counts, the exit code, a window).
    Int,
    /// Real numbers (γ, ρ, the FLOPs figures).
    Float,
    /// Text (the path, the outcome, the audit's verdict, ...).
    Text,
}

impl ColumnKind {
    /// `int`, `float` or `str`.
    pub fn as_str(self) -> &'static str {
        match self {
            ColumnKind::Int => "int",
            ColumnKind::Float => "float",
            ColumnKind::Text => "str",
        }
    }
}

impl Episode {
    /// The columns of an episode's row, in order, with what each holds (any of them may
    /// be absent, `None`): read off the struct's own `Deserialize`, so that the list
    /// cannot differ from the fields. What `adp.fleet.EPISODE_COLUMNS` is.
    ///
    /// ```
    /// use adp_replay::episode::{ColumnKind, Episode};
    ///
    /// let columns = Episode::columns();
    /// assert_eq!(columns[0], ("path", ColumnKind::Text));
    /// assert!(columns.contains(&("gamma", ColumnKind::Float)));
    /// assert!(columns.contains(&("first_divergence", ColumnKind::Int)));
    /// ```
    pub fn columns() -> Vec<(&'static str, ColumnKind)> {
        fields::of::<Episode>()
    }
}

/// The fields of a struct and the kind of each, from its `Deserialize`: a deserializer
/// that hands the struct's visitor each field's name and a placeholder value, noting
/// which kind of value each field asks for.
mod fields {
    use serde::de::value::{Error, StrDeserializer};
    use serde::de::{self, DeserializeSeed, IntoDeserializer, MapAccess, Visitor};
    use serde::{Deserialize, forward_to_deserialize_any};

    use super::ColumnKind;

    /// `T`'s fields and their kinds, in declaration order (empty for a type that is not a
    /// struct of numbers, text and options of them).
    pub fn of<'de, T: Deserialize<'de>>() -> Vec<(&'static str, ColumnKind)> {
        let mut probe = Probe::default();
        match T::deserialize(&mut probe) {
            Ok(_) => probe.fields.iter().copied().zip(probe.kinds).collect(),
            Err(_) => Vec::new(),
        }
    }

    #[derive(Default)]
    struct Probe {
        fields: &'static [&'static str],
        at: usize,
        kinds: Vec<ColumnKind>,
    }

    fn refused<T>() -> Result<T, Error> {
        Err(de::Error::custom("not a column of numbers or text"))
    }

    impl<'de> de::Deserializer<'de> for &mut Probe {
        type Error = Error;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Error> {
            refused()
        }
        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _name: &'static str,
            fields: &'static [&'static str],
            visitor: V,
        ) -> Result<V::Value, Error> {
            self.fields = fields;
            visitor.visit_map(self)
        }
        forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes
            byte_buf option unit unit_struct newtype_struct seq tuple tuple_struct map enum
            identifier ignored_any
        }
    }

    impl<'de> MapAccess<'de> for &mut Probe {
        type Error = Error;
        fn next_key_seed<K: DeserializeSeed<'de>>(
            &mut self,
            seed: K,
        ) -> Result<Option<K::Value>, Error> {
            let Some(name) = self.fields.get(self.at) else {
                return Ok(None);
            };
            self.at += 1;
            let key: StrDeserializer<'_, Error> = name.into_deserializer();
            seed.deserialize(key).map(Some)
        }
        fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, Error> {
            seed.deserialize(Value(&mut self.kinds))
        }
    }

    /// One field's value: notes its kind, gives a placeholder.
    struct Value<'a>(&'a mut Vec<ColumnKind>);

    impl Value<'_> {
        fn note(self, kind: ColumnKind) {
            self.0.push(kind);
        }
    }

    impl<'de> de::Deserializer<'de> for Value<'_> {
        type Error = Error;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Error> {
            refused()
        }
        fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
            visitor.visit_some(self)
        }
        fn deserialize_u8<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
            self.note(ColumnKind::Int);
            visitor.visit_u8(0)
        }
        fn deserialize_u32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
            self.note(ColumnKind::Int);
            visitor.visit_u32(0)
        }
        fn deserialize_u64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
            self.note(ColumnKind::Int);
            visitor.visit_u64(0)
        }
        fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
            self.note(ColumnKind::Float);
            visitor.visit_f64(0.0)
        }
        fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
            self.note(ColumnKind::Text);
            visitor.visit_str("")
        }
        fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
            self.deserialize_string(visitor)
        }
        forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u16 u128 f32 char bytes byte_buf unit unit_struct
            newtype_struct seq tuple tuple_struct map struct enum identifier ignored_any
        }
    }
}

/// One skipped part of a log: where, how many, why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skipped {
    /// `damaged_record` (a record or chunk that fails its checks) or `undecodable`
    /// (messages of a used channel that do not decode).
    pub kind: String,
    /// `byte N` or the topic.
    pub at: String,
    /// How many (records, or messages).
    pub count: u64,
    /// Why (for messages: the decoder's error; one row per channel and cause).
    pub why: String,
    /// For undecodable messages: the log time of the first, ns.
    #[serde(default)]
    pub first_log_time: Option<u64>,
}

/// One mismatch of the audit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MismatchRow {
    /// The window.
    pub window: u64,
    /// `differs`, `missing_in_replay` or `missing_in_log`.
    pub kind: String,
    /// What differs.
    pub what: String,
    /// The logged state, reason and δ.
    pub logged_state: Option<String>,
    /// The logged reason.
    pub logged_reason: Option<String>,
    /// The logged δ.
    pub logged_delta: Option<f64>,
    /// The replayed state.
    pub replayed_state: Option<String>,
    /// The replayed reason.
    pub replayed_reason: Option<String>,
    /// The replayed δ.
    pub replayed_delta: Option<f64>,
}

/// An episode's row and the details behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    /// The row.
    #[serde(flatten)]
    pub episode: Episode,
    /// `Some(ω)` when a chunk-less log was cut into windows of ω poses.
    pub omega: Option<usize>,
    /// What was skipped and why.
    pub skipped_parts: Vec<Skipped>,
    /// The audit's mismatches (the first 10 000).
    pub mismatch_list: Vec<MismatchRow>,
    /// Replayed decisions after the log's last one, not compared.
    pub unlogged_tail: u64,
    /// Logged decisions beyond the intact data, not compared.
    pub beyond_damage: u64,
    /// Windows logged twice (later copies ignored).
    pub duplicates: u64,
    /// Events that came out of log-time order.
    pub out_of_order: u64,
    /// The reader's notes.
    pub notes: Vec<String>,
    /// A hint when the log names a gate other than the replay's.
    pub config_hint: Option<String>,
}

fn skipped(read: &ReadReport) -> Vec<Skipped> {
    let mut out: Vec<Skipped> = read
        .damaged
        .iter()
        .map(|d| Skipped {
            kind: "damaged_record".into(),
            at: format!("byte {}", d.offset),
            count: 1,
            why: d.reason.clone(),
            first_log_time: None,
        })
        .collect();
    for u in &read.undecodable {
        out.push(Skipped {
            kind: "undecodable".into(),
            at: u.topic.clone(),
            count: u.count,
            why: u.cause.clone(),
            first_log_time: Some(u.first_log_time),
        });
    }
    out
}

fn mismatch_row(m: &audit::Mismatch) -> MismatchRow {
    MismatchRow {
        window: m.window,
        kind: m.kind.to_string(),
        what: m.what(),
        logged_state: m.logged.map(|l| l.state.to_string()),
        logged_reason: m.logged.and_then(|l| l.reason).map(|r| r.to_string()),
        logged_delta: m.logged.and_then(|l| l.delta),
        replayed_state: m.replayed.map(|r| r.state.to_string()),
        replayed_reason: m.replayed.and_then(|r| r.reason).map(|r| r.to_string()),
        replayed_delta: m.replayed.and_then(|r| r.delta),
    }
}

impl EpisodeReport {
    /// The report of a replayed file; `estimate` is the FLOPs estimate at its γ.
    pub fn of(path: &str, report: &FileReport, estimate: Option<&Estimate>) -> Self {
        let t = &report.tally;
        let o = report.outcome();
        let metadata_task = report.read.metadata.as_ref().and_then(|m| m.get(TASK_KEY));
        let (ending, damage) = match &report.integrity {
            Integrity::Intact => ("intact", None),
            Integrity::DataIntact(why) => ("data_intact", Some(why.clone())),
            Integrity::Damaged(why) => ("damaged", Some(why.clone())),
        };
        let skipped_parts = skipped(&report.read);
        let a = report.audit.as_ref();
        let first = a.and_then(audit::AuditReport::first);
        let episode = Episode {
            path: path.to_string(),
            task: task_of(path, metadata_task),
            outcome: o.name().into(),
            exit_code: o.exit_code(),
            error: None,
            mode: Some(report.mode.to_string()),
            windows: t.windows_run,
            pruned: t.pruned_run,
            decisions: t.decisions,
            invalid: t.invalid,
            resets: t.resets,
            chunks: t.chunks,
            poses: t.poses,
            gamma: t.pruned_share(),
            model: estimate.map(|e| e.model.clone()),
            ratio: estimate.map(|e| e.ratio),
            flops_ratio: estimate.map(|e| e.flops_ratio),
            flops_saved: estimate.map(|e| e.saved),
            audit: a.map(|a| if a.agrees() { "agrees" } else { "mismatch" }.into()),
            logged: a.map_or(report.read.events.decisions, |a| a.logged),
            compared: a.map_or(0, |a| a.compared),
            mismatches: a.map_or(0, |a| a.mismatch_count),
            first_divergence: first.map(|m| m.window),
            first_divergence_what: first.map(audit::Mismatch::what),
            first_divergence_cause: first.map(audit::Mismatch::cause),
            ending: Some(ending.into()),
            damage,
            skipped: skipped_parts.iter().map(|s| s.count).sum(),
            bytes_read: report.read.bytes_read,
        };
        EpisodeReport {
            episode,
            omega: report.poses_only,
            skipped_parts,
            mismatch_list: a
                .map(|a| a.mismatches.iter().map(mismatch_row).collect())
                .unwrap_or_default(),
            unlogged_tail: a.map_or(0, |a| a.unlogged_tail),
            beyond_damage: a.map_or(0, |a| a.beyond_damage),
            duplicates: a.map_or(0, |a| a.duplicates),
            out_of_order: report.read.out_of_order,
            notes: report.read.notes.clone(),
            config_hint: report.config_hint.clone(),
        }
    }

    /// The report of a file that could not be replayed, with the error's message: a
    /// damaged one (exit code 3, `ending` and `damage` saying where the data ended) when
    /// damage left nothing to replay (`damage`, from
    /// [`ReplayError::damage`](crate::ReplayError::damage)), else a failed one.
    pub fn of_error(path: &str, error: &str, damage: Option<&str>) -> Self {
        let mut r = Self::failed(path, error);
        if let Some(damage) = damage {
            r.episode.outcome = Outcome::Damaged.name().into();
            r.episode.exit_code = Outcome::Damaged.exit_code();
            r.episode.ending = Some("damaged".into());
            r.episode.damage = Some(damage.to_string());
        }
        r
    }

    /// The report of a file that could not be replayed (exit code 2 alone).
    pub fn failed(path: &str, error: &str) -> Self {
        EpisodeReport {
            episode: Episode {
                path: path.to_string(),
                task: task_of(path, None),
                outcome: Outcome::Failed.name().into(),
                exit_code: Outcome::Failed.exit_code(),
                error: Some(error.to_string()),
                mode: None,
                windows: 0,
                pruned: 0,
                decisions: 0,
                invalid: 0,
                resets: 0,
                chunks: 0,
                poses: 0,
                gamma: None,
                model: None,
                ratio: None,
                flops_ratio: None,
                flops_saved: None,
                audit: None,
                logged: 0,
                compared: 0,
                mismatches: 0,
                first_divergence: None,
                first_divergence_what: None,
                first_divergence_cause: None,
                ending: None,
                damage: None,
                skipped: 0,
                bytes_read: 0,
            },
            omega: None,
            skipped_parts: Vec::new(),
            mismatch_list: Vec::new(),
            unlogged_tail: 0,
            beyond_damage: 0,
            duplicates: 0,
            out_of_order: 0,
            notes: Vec::new(),
            config_hint: None,
        }
    }
}

/// The totals of one task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskTotal {
    /// The task (`None`: episodes with no task).
    pub task: Option<String>,
    /// Episodes.
    pub episodes: u64,
    /// Of those, episodes that could not be replayed.
    pub failed: u64,
    /// Episodes whose audit found a mismatch.
    pub mismatched: u64,
    /// Damaged episodes (replayed what was intact).
    pub damaged: u64,
    /// Windows that ran, over the replayed episodes.
    pub windows: u64,
    /// Of those, windows that ran pruned.
    pub pruned: u64,
    /// `γ = pruned / windows`.
    pub gamma: Option<f64>,
    /// The FLOPs saved at γ (model and ρ of the episodes' estimates).
    pub flops_saved: Option<f64>,
}

/// The totals of a fleet's episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Totals {
    /// One row per task, sorted by task, episodes with no task last.
    pub tasks: Vec<TaskTotal>,
    /// All episodes together (`task` is `None`).
    pub all: TaskTotal,
}

/// Totals per task and over all episodes. FLOPs are estimated on the model and ρ of the
/// first episode that has an estimate.
pub fn totals(episodes: &[Episode]) -> Totals {
    let estimate_on = episodes
        .iter()
        .find_map(|e| Some((e.model.clone()?, e.ratio?)));
    let saved = |gamma: Option<f64>| -> Option<f64> {
        let (model, ratio) = estimate_on.as_ref()?;
        cost::estimate(model, *ratio, gamma?).ok().map(|e| e.saved)
    };
    let mut by_task: BTreeMap<(bool, String), TaskTotal> = BTreeMap::new();
    let zero = TaskTotal {
        task: None,
        episodes: 0,
        failed: 0,
        mismatched: 0,
        damaged: 0,
        windows: 0,
        pruned: 0,
        gamma: None,
        flops_saved: None,
    };
    let mut all = zero.clone();
    for e in episodes {
        let key = (e.task.is_none(), e.task.clone().unwrap_or_default());
        let t = by_task.entry(key).or_insert_with(|| TaskTotal {
            task: e.task.clone(),
            ..zero.clone()
        });
        for t in [t, &mut all] {
            t.episodes += 1;
            t.failed += u64::from(e.outcome == "failed");
            t.mismatched += u64::from(e.audit.as_deref() == Some("mismatch"));
            t.damaged += u64::from(e.ending.as_deref() == Some("damaged"));
            // Rows come from outside (a fleet's reports): sums saturate, never overflow.
            t.windows = t.windows.saturating_add(e.windows);
            t.pruned = t.pruned.saturating_add(e.pruned);
        }
    }
    let mut rows: Vec<TaskTotal> = by_task.into_values().collect();
    for t in rows.iter_mut().chain(std::iter::once(&mut all)) {
        t.gamma = (t.windows > 0).then(|| t.pruned as f64 / t.windows as f64);
        t.flops_saved = saved(t.gamma);
    }
    Totals { tasks: rows, all }
}

/// The per-task totals as a text table (after the per-file table of `adp-cli replay`).
pub fn totals_table(episodes: &[Episode]) -> String {
    use std::fmt::Write as _;
    let Totals { tasks: rows, all } = totals(episodes);
    let name = |t: &TaskTotal| t.task.clone().unwrap_or_else(|| "(no task)".into());
    let width = rows
        .iter()
        .map(|t| name(t).chars().count())
        .max()
        .unwrap_or(4)
        .clamp(5, 40);
    let num = |v: Option<f64>, pct: bool| match (v, pct) {
        (Some(v), true) => format!("{:.1} %", v * 100.0),
        (Some(v), false) => format!("{v:.3}"),
        (None, _) => "-".into(),
    };
    let mut s = format!(
        "{:<width$}  {:>8}  {:>7}  {:>7}  {:>6}  {:>7}  {:>6}  {:>10}  {:>7}\n",
        "task", "episodes", "windows", "pruned", "γ", "saved", "failed", "mismatched", "damaged"
    );
    for t in rows.iter().chain(std::iter::once(&all)) {
        let label = if std::ptr::eq(t, &all) {
            "all tasks".to_string()
        } else {
            name(t)
        };
        let _ = writeln!(
            s,
            "{:<width$}  {:>8}  {:>7}  {:>7}  {:>6}  {:>7}  {:>6}  {:>10}  {:>7}",
            label,
            t.episodes,
            t.windows,
            t.pruned,
            num(t.gamma, false),
            num(t.flops_saved, true),
            t.failed,
            t.mismatched,
            t.damaged
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_columns_are_the_fields_of_a_row_in_order() {
        let row = serde_json::to_value(EpisodeReport::failed("a/b.mcap", "why").episode).unwrap();
        let mut names: Vec<&str> = Episode::columns().iter().map(|c| c.0).collect();
        assert_eq!(names.len(), row.as_object().unwrap().len());
        assert_eq!(names[..4], ["path", "task", "outcome", "exit_code"]);
        assert_eq!(names[names.len() - 1], "bytes_read");
        names.sort_unstable();
        let keys: Vec<&str> = row
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(names, keys, "serde_json sorts its keys");
        let kind = |name: &str| {
            Episode::columns()
                .into_iter()
                .find(|c| c.0 == name)
                .unwrap()
                .1
        };
        assert_eq!(kind("exit_code"), ColumnKind::Int);
        assert_eq!(kind("flops_saved"), ColumnKind::Float);
        assert_eq!(kind("error"), ColumnKind::Text);
        assert_eq!(kind("first_divergence"), ColumnKind::Int);
        // A type that is not a struct of numbers and text has no columns.
        assert!(fields::of::<Totals>().is_empty());
    }

    #[test]
    fn totals_of_rows_at_the_limits_saturate() {
        let mut row = EpisodeReport::failed("a.mcap", "why").episode;
        row.outcome = "success".into();
        row.windows = 1 << 63;
        row.pruned = 1 << 63;
        let t = totals(&[row.clone(), row]);
        assert_eq!((t.all.windows, t.all.pruned), (u64::MAX, u64::MAX));
        assert_eq!(t.all.episodes, 2);
        assert_eq!(t.all.gamma, Some(1.0));
        assert!(totals_table(&[]).starts_with("task"));
    }
}
