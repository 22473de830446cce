//! The table people read: a header naming the file, the gate, the mode and the topics,
//! then one row per decision. The header is written with the first row, so a replay that
//! decides nothing writes nothing.

use std::fmt::Write as _;
use std::io::Write;

use adp_core::Threshold;
use adp_core::config::Source;
use adp_replay::{Observer, ObserverError, Record, Start};

use crate::render::number::opt;
use crate::render::text::escape;

/// Decimals of δ and thresholds (metres: micrometre resolution).
pub const DIGITS: usize = 6;

/// The header lines of a replay.
pub fn header(start: &Start<'_>) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "replay  {}", escape(start.label));
    let _ = writeln!(s, "gate    {}: {}", escape(start.gate_label), start.gate);
    let topic = |t: &Option<String>| {
        t.as_deref()
            .map_or("(none)".into(), |t| escape(t).into_owned())
    };
    let mode = match (start.mode, start.poses_only) {
        (Source::Commanded, _) => {
            format!("commanded: δ from the chunks ({})", start.gate.kinematics())
        }
        (Source::Observed, Some(omega)) => {
            format!("observed: δ from the poses, windows of ω = {omega} steps")
        }
        (Source::Observed, None) => "observed: δ from the poses, a window per chunk".to_string(),
    };
    let _ = writeln!(s, "mode    {mode} ({})", start.mode_why);
    let _ = writeln!(
        s,
        "topics  actions {}, poses {}, decisions {}",
        topic(&start.topics.actions),
        topic(&start.topics.poses),
        topic(&start.topics.decisions)
    );
    let _ = writeln!(
        s,
        "each row: the state decided for `window` from the δ of the window before it; \
         window 1 runs {}\nt in seconds from the first message; δ and thresholds in metres",
        start.initial
    );
    s
}

/// The column titles, with a column per threshold of the rule (in its order).
pub fn column_titles(columns: &[Threshold]) -> String {
    let mut s = format!(
        "{:>6}  {:>9}  {:<6}  {:<20}  {:>10}",
        "window", "t (s)", "state", "reason", "δ"
    );
    for c in columns {
        let _ = write!(s, "  {:>10}", c.name());
    }
    let _ = write!(s, "  {:>6}", "streak");
    s
}

/// One row.
pub fn row(record: &Record, t0: u64, columns: &[Threshold]) -> String {
    let d = &record.decision;
    let t = record.log_time.saturating_sub(t0) as f64 * 1e-9;
    let mut s = format!(
        "{:>6}  {:>9.3}  {:<6}  {:<20}  {:>10}",
        d.window,
        t,
        d.state.as_str(),
        d.reason.as_str(),
        opt(d.delta, DIGITS)
    );
    for c in columns {
        let _ = write!(s, "  {:>10}", opt(d.thresholds.get(*c), DIGITS));
    }
    let _ = write!(s, "  {:>6}", d.streak);
    s
}

/// An observer that writes the table.
pub struct Table<W> {
    out: W,
    pending: Option<String>,
    columns: &'static [Threshold],
    t0: u64,
}

impl<W: Write> Table<W> {
    /// Writes to `out`.
    pub fn new(out: W) -> Self {
        Table {
            out,
            pending: None,
            columns: &[],
            t0: 0,
        }
    }

    /// Whether any row was written.
    pub fn started(&self) -> bool {
        self.pending.is_none()
    }

    /// The writer back.
    pub fn into_inner(self) -> W {
        self.out
    }
}

impl<W: Write> Observer for Table<W> {
    fn start(&mut self, start: &Start<'_>) -> Result<(), ObserverError> {
        self.columns = start.gate.rule().thresholds();
        self.t0 = start.first_time.unwrap_or(0);
        self.pending = Some(format!(
            "{}\n{}\n",
            header(start),
            column_titles(self.columns)
        ));
        Ok(())
    }

    fn record(&mut self, record: &Record) -> Result<(), ObserverError> {
        if let Some(h) = self.pending.take() {
            self.out.write_all(h.as_bytes())?;
        }
        writeln!(self.out, "{}", row(record, self.t0, self.columns))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use adp_core::{Decision, Reason, State, Thresholds};

    #[test]
    fn row_aligns_with_titles() {
        let record = Record {
            log_time: 1_500_000_000,
            decision: Decision {
                window: 12,
                state: State::Pruned,
                reason: Reason::MiddlePrune,
                delta: Some(0.0123456),
                thresholds: Thresholds::default()
                    .with(Threshold::Max, 0.02)
                    .with(Threshold::Min, 0.01),
                raw: Some(State::Pruned),
                streak: 1,
            },
        };
        let cols = [Threshold::Max, Threshold::Min];
        let titles = column_titles(&cols);
        let r = row(&record, 500_000_000, &cols);
        assert_eq!(titles.chars().count(), r.chars().count(), "\n{titles}\n{r}");
        assert!(r.contains("1.000"), "{r}");
        assert!(r.contains("0.012346"), "{r}");
        assert!(r.contains("middle_prune"), "{r}");
    }
}
