//! Summaries: after a table, the counts, the pruned share and the FLOPs estimate, and the
//! audit's findings; for several files, one row per file and a total.

use std::fmt::Write as _;

use adp_replay::audit::{AuditReport, Kind, Mismatch};
use adp_replay::cost::Estimate;
use adp_replay::episode::{self, Episode};
use adp_replay::{FileReport, Integrity, ReplayOptions, Tally};

use crate::render::number::opt;
use crate::render::text::escape;

/// `12 of 32 (0.375)` style pruned share.
fn share(t: &Tally) -> String {
    match t.pruned_share() {
        Some(g) => format!(
            "γ = {g:.3} ({} of {} windows ran pruned)",
            t.pruned_run, t.windows_run
        ),
        None => "γ undefined (no window ran)".into(),
    }
}

/// The FLOPs line(s) of an estimate.
pub fn flops(e: &Estimate) -> String {
    format!(
        "{} at ρ = {} (k = {} of {} vision tokens kept when pruned): {:.3}× fewer FLOPs, \
         {:.1} % saved\n              assumes {}",
        e.model,
        e.ratio,
        e.kept,
        e.vision,
        e.flops_ratio,
        e.saved * 100.0,
        e.assumes()
    )
}

/// The summary after one file's table.
pub fn file_summary(report: &FileReport, estimate: Option<&Estimate>) -> String {
    let t = &report.tally;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\nwindows       {} ran, {} decided ({} invalid input, {} streak resets); read {} chunks, {} poses",
        t.windows_run, t.decisions, t.invalid, t.resets, t.chunks, t.poses
    );
    let _ = writeln!(s, "pruned share  {}", share(t));
    if let Some(e) = estimate {
        let _ = writeln!(s, "FLOPs         {}", flops(e));
    }
    match &report.integrity {
        Integrity::Intact => {}
        Integrity::DataIntact(why) => {
            let _ = writeln!(s, "file          every message read; {why}");
        }
        Integrity::Damaged(why) => {
            let _ = writeln!(s, "file          DAMAGED, replayed what was intact: {why}");
        }
    }
    match &report.audit {
        Some(_) => s.push_str(&audit(report)),
        None if report.read.events.decisions == 0 => {
            let _ = writeln!(s, "audit         the log holds no run-time decisions");
        }
        None => {}
    }
    s
}

/// One mismatch in one line.
pub fn mismatch_line(m: &Mismatch) -> String {
    let side = |state: Option<String>, reason: Option<String>, delta: Option<f64>| {
        format!(
            "{} ({}, δ {})",
            state.unwrap_or_else(|| "-".into()),
            reason.unwrap_or_else(|| "-".into()),
            opt(delta, 6)
        )
    };
    let logged = m.logged.map(|l| {
        side(
            Some(l.state.to_string()),
            l.reason.map(|r| r.to_string()),
            l.delta,
        )
    });
    let replayed = m.replayed.map(|r| {
        side(
            Some(r.state.to_string()),
            r.reason.map(|r| r.to_string()),
            r.delta,
        )
    });
    match m.kind {
        Kind::Differs => format!(
            "window {:>5}: {} {}: logged {} · replayed {}",
            m.window,
            m.what(),
            if m.what().contains(',') {
                "differ"
            } else {
                "differs"
            },
            logged.unwrap_or_default(),
            replayed.unwrap_or_default()
        ),
        Kind::MissingInReplay => format!(
            "window {:>5}: missing in the replay: logged {}",
            m.window,
            logged.unwrap_or_default()
        ),
        Kind::MissingInLog => format!(
            "window {:>5}: missing in the log: replayed {}",
            m.window,
            replayed.unwrap_or_default()
        ),
        Kind::LoggedTwice => format!(
            "window {:>5}: logged twice with different states: later {}",
            m.window,
            logged.unwrap_or_default()
        ),
    }
}

/// A file's audit, as every output prints it: [`audit_text`], then, when it disagrees and
/// the log's metadata names another gate, what to try instead. Empty without an audit.
pub fn audit(report: &FileReport) -> String {
    let Some(a) = &report.audit else {
        return String::new();
    };
    let mut s = audit_text(a);
    if let (false, Some(hint)) = (a.agrees(), &report.config_hint) {
        let _ = writeln!(s, "  note: {}", escape(hint));
    }
    s
}

/// The audit's findings: counts, each mismatch, the first divergence and its likely cause.
pub fn audit_text(a: &AuditReport) -> String {
    let mut s = String::new();
    let mut extras = Vec::new();
    if a.unlogged_tail > 0 {
        extras.push(format!(
            "{} replayed after the log's last decision, not compared",
            a.unlogged_tail
        ));
    }
    if a.beyond_damage > 0 {
        extras.push(format!(
            "{} logged beyond the intact data, not compared",
            a.beyond_damage
        ));
    }
    if a.duplicates > 0 {
        extras.push(format!(
            "{} logged twice, later copies not compared",
            a.duplicates
        ));
    }
    let extras = if extras.is_empty() {
        String::new()
    } else {
        format!(" ({})", extras.join("; "))
    };
    if a.agrees() {
        let _ = writeln!(
            s,
            "audit         {} logged decisions, {} compared: all agree{extras}",
            a.logged, a.compared
        );
        return s;
    }
    let _ = writeln!(
        s,
        "audit         {} logged decisions, {} compared, {} MISMATCHES{extras}",
        a.logged, a.compared, a.mismatch_count
    );
    for m in &a.mismatches {
        let _ = writeln!(s, "  {}", mismatch_line(m));
    }
    let hidden = a.mismatch_count.saturating_sub(a.mismatches.len() as u64);
    if hidden > 0 {
        let _ = writeln!(s, "  … and {hidden} more");
    }
    if let Some(first) = a.first() {
        let _ = writeln!(
            s,
            "first divergence: window {} ({})\n  likely cause: {}",
            first.window,
            first.what(),
            first.cause()
        );
    }
    s
}

/// What one file contributed to a multi-file run: its report, or why it failed.
#[derive(Debug)]
pub struct FileRow<'a> {
    /// The file.
    pub label: &'a str,
    /// Its report, or the error's one-line reason.
    pub result: Result<&'a FileReport, String>,
    /// With an error: damage left nothing to replay (counted damaged, not failed).
    pub damaged: bool,
}

/// The per-file summary table of several files, and the total.
pub fn files_table(rows: &[FileRow<'_>], estimate_of: &dyn Fn(f64) -> Option<Estimate>) -> String {
    let width = rows
        .iter()
        .map(|r| escape(r.label).chars().count())
        .max()
        .unwrap_or(4)
        .clamp(5, 60);
    let mut s = format!(
        "{:<width$}  {:<9}  {:>7}  {:>7}  {:>6}  {:>7}  {}\n",
        "file", "mode", "windows", "pruned", "γ", "saved", "status"
    );
    let mut total = Tally::default();
    let (mut failed, mut mismatched, mut damaged) = (0, 0, 0);
    for r in rows {
        match &r.result {
            Ok(rep) => {
                total.add(&rep.tally);
                let t = &rep.tally;
                let saved = t
                    .pruned_share()
                    .and_then(estimate_of)
                    .map(|e| format!("{:.1} %", e.saved * 100.0))
                    .unwrap_or_else(|| "-".into());
                let mut status = Vec::new();
                match &rep.audit {
                    Some(a) if a.agrees() => status.push(format!("audit agrees ({})", a.compared)),
                    Some(a) => {
                        mismatched += 1;
                        let first = a.first().map(|m| m.window).unwrap_or(0);
                        status.push(format!(
                            "audit: {} mismatches, first at window {first}",
                            a.mismatch_count
                        ));
                    }
                    None => status.push("no decisions logged".into()),
                }
                if rep.integrity.is_damaged() {
                    damaged += 1;
                    status.push("damaged".into());
                }
                let _ = writeln!(
                    s,
                    "{:<width$}  {:<9}  {:>7}  {:>7}  {:>6}  {:>7}  {}",
                    escape(r.label),
                    <&str>::from(rep.mode),
                    t.windows_run,
                    t.pruned_run,
                    opt(t.pruned_share(), 3),
                    saved,
                    status.join(", ")
                );
            }
            Err(why) => {
                let what = if r.damaged {
                    damaged += 1;
                    "damaged"
                } else {
                    failed += 1;
                    "error"
                };
                let _ = writeln!(
                    s,
                    "{:<width$}  {:<9}  {:>7}  {:>7}  {:>6}  {:>7}  {what}: {}",
                    escape(r.label),
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    escape(why)
                );
            }
        }
    }
    let saved = total
        .pruned_share()
        .and_then(estimate_of)
        .map(|e| format!("{:.1} %", e.saved * 100.0))
        .unwrap_or_else(|| "-".into());
    let _ = writeln!(
        s,
        "{:<width$}  {:<9}  {:>7}  {:>7}  {:>6}  {:>7}  {} files: {} failed, {} with mismatches, {} damaged",
        "total",
        "",
        total.windows_run,
        total.pruned_run,
        opt(total.pruned_share(), 3),
        saved,
        rows.len(),
        failed,
        mismatched,
        damaged
    );
    s
}

/// What a table run of several files prints after its files: [`files_table`], the
/// estimate's assumptions, and the totals per task.
pub fn files_summary(
    rows: &[FileRow<'_>],
    episodes: &[Episode],
    options: &ReplayOptions,
) -> String {
    let mut s = files_table(rows, &|g| options.estimate(g));
    if let Some(e) = options.estimate(0.0) {
        let _ = writeln!(
            s,
            "saved: FLOPs share saved on {} at ρ = {} (k = {} of {}); assumes {}",
            e.model,
            e.ratio,
            e.kept,
            e.vision,
            e.assumes()
        );
    }
    // Task names come from the logs' metadata: one line each, whatever they hold.
    let shown: Vec<Episode> = episodes
        .iter()
        .map(|e| Episode {
            task: e.task.as_deref().map(|t| escape(t).into_owned()),
            ..e.clone()
        })
        .collect();
    let _ = write!(s, "\n{}", episode::totals_table(&shown));
    s
}
