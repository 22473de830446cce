//! What replaying one log yields: the [`FileReport`] (mode, counts, audit, how the file
//! ended), the [`Topics`] read and the file's [`Integrity`], and the [`Outcome`] the
//! report amounts to.

use adp_core::config::Source as MotionSource;
use adp_core::{GateConfig, State};
use adp_log::{Ending, ReadReport, Role};

use crate::audit::AuditReport;
use crate::engine::Tally;
use crate::outcome::Outcome;

/// The topics a replay reads, as far as the reader knew them when the replay started.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Topics {
    /// Action chunks.
    pub actions: Option<String>,
    /// Poses.
    pub poses: Option<String>,
    /// Logged decisions.
    pub decisions: Option<String>,
}

impl Topics {
    /// The topics of the channels a reader chose so far.
    pub fn from_report(r: &ReadReport) -> Self {
        let topic = |role| r.channel_for(role).map(|c| c.topic.clone());
        Topics {
            actions: topic(Role::Actions),
            poses: topic(Role::Poses),
            decisions: topic(Role::Decisions),
        }
    }
}

/// Whether the file's data was read whole.
#[derive(Debug, Clone, PartialEq)]
pub enum Integrity {
    /// Read to its end.
    Intact,
    /// Every message was read, but the summary or footer is damaged or missing.
    DataIntact(String),
    /// Data is missing: the file is cut or unfinished, or chunks were skipped.
    Damaged(String),
}

impl Integrity {
    /// Whether data is missing.
    pub fn is_damaged(&self) -> bool {
        matches!(self, Integrity::Damaged(_))
    }

    /// From a reader's report.
    pub fn of_report(report: &ReadReport) -> Self {
        let skipped = report.damaged.len();
        let skipped_note = || {
            let first = report
                .damaged
                .first()
                .map(|d| format!(" (first at {d})"))
                .unwrap_or_default();
            format!("{skipped} damaged part(s) skipped{first}")
        };
        match &report.ending {
            Some(Ending::EndedEarly(e)) if !e.after_data_end => {
                let mut s = format!("data ended at byte {}: {}", e.offset, e.reason);
                if skipped > 0 {
                    s.push_str("; ");
                    s.push_str(&skipped_note());
                }
                Integrity::Damaged(s)
            }
            _ if skipped > 0 => Integrity::Damaged(skipped_note()),
            Some(Ending::EndedEarly(e)) => Integrity::DataIntact(e.to_string()),
            _ => Integrity::Intact,
        }
    }
}

/// The result of replaying one log.
#[derive(Debug, Clone)]
pub struct FileReport {
    /// The source of motion used.
    pub mode: MotionSource,
    /// `Some(ω)` for a chunk-less observed replay.
    pub poses_only: Option<usize>,
    /// The topics read.
    pub topics: Topics,
    /// Counts.
    pub tally: Tally,
    /// The state window 1 ran with.
    pub initial: State,
    /// The audit, when the log holds decisions and auditing is on.
    pub audit: Option<AuditReport>,
    /// Whether the data was read whole.
    pub integrity: Integrity,
    /// The reader's report.
    pub read: ReadReport,
    /// Log time of the first event, ns.
    pub first_time: Option<u64>,
    /// When the log's metadata names the gate it ran with and that gate differs from the
    /// replay's: what to try instead.
    pub config_hint: Option<String>,
}

impl FileReport {
    /// Undecodable messages the windows depend on: action chunks (each replayed as an
    /// `invalid_input` window) when windows are cut by chunks, poses (steps missing from
    /// their window) in observed mode. Undecodable decisions only leave the audit a window
    /// short, and are not counted here.
    pub fn undecodable_in_windows(&self) -> u64 {
        self.read
            .undecodable
            .iter()
            .filter(|u| match u.role {
                Role::Actions => self.poses_only.is_none(),
                Role::Poses => self.mode == MotionSource::Observed,
                Role::Decisions => false,
            })
            .map(|u| u.count)
            .sum()
    }

    /// The outcome of the file (the exit code `adp-cli replay` gives it alone): damaged
    /// when data the windows depend on is missing, a mismatch when the audit disagrees
    /// (the more serious of the two).
    pub fn outcome(&self) -> Outcome {
        let mut o = Outcome::Success;
        if self.integrity.is_damaged() || self.undecodable_in_windows() > 0 {
            o = o.worst(Outcome::Damaged);
        }
        if self.audit.as_ref().is_some_and(|a| !a.agrees()) {
            o = o.worst(Outcome::Mismatch);
        }
        o
    }
}

/// A hint when the log's metadata names a gate other than the replay's.
pub(crate) fn config_hint(read: &ReadReport, gate: &GateConfig) -> Option<String> {
    let meta = read.metadata.as_ref()?;
    if let Some(cfg) = meta.config() {
        if let Ok(c) = adp_core::Config::from_json_str(cfg) {
            if &c.gate != gate {
                return Some(
                    "the log's metadata holds the config it ran with, and it differs from this \
                     replay's gate: save the metadata's config to a file and pass it with --config"
                        .into(),
                );
            }
            return None;
        }
    }
    let name = meta.preset()?;
    match GateConfig::preset(name) {
        Ok(g) if &g != gate => Some(format!(
            "the log's metadata says it ran with the {name} preset, whose gate differs from this \
             replay's: try --preset {name}"
        )),
        _ => None,
    }
}
