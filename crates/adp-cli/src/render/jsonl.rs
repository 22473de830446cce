//! JSON Lines: one object per decision, with the field names of the gate's `Decision`
//! (so a decision reads the same in Rust, Python, logs and here), plus `closed_window` and
//! `log_time` (ns). `delta` is `null` when the window's input was invalid; a `file` key
//! leads each object when several files are replayed.

use std::io::Write;

use adp_core::{Reason, State, Thresholds};
use adp_replay::{Observer, ObserverError, Record};
use serde::Serialize;

/// One line's object.
#[derive(Debug, Serialize)]
pub struct Line<'a> {
    /// The file, when several are replayed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<&'a str>,
    /// The window the decision is for.
    pub window: u64,
    /// The window whose motion it was made from.
    pub closed_window: u64,
    /// Log time, ns.
    pub log_time: u64,
    /// The state.
    pub state: State,
    /// Why.
    pub reason: Reason,
    /// δ of the closed window (`null`: invalid input).
    pub delta: Option<f64>,
    /// Thresholds δ was compared with.
    pub thresholds: Thresholds,
    /// The rule's raw answer.
    pub raw: Option<State>,
    /// Consecutive pruned decisions up to and including this one.
    pub streak: u32,
}

impl<'a> Line<'a> {
    /// The line of a record.
    pub fn of(record: &Record, file: Option<&'a str>) -> Self {
        let d = &record.decision;
        Line {
            file,
            window: d.window,
            closed_window: d.closed_window(),
            log_time: record.log_time,
            state: d.state,
            reason: d.reason,
            delta: d.delta,
            thresholds: d.thresholds,
            raw: d.raw,
            streak: d.streak,
        }
    }
}

/// Writes one record as a JSON line.
pub fn write_line(
    out: &mut impl Write,
    record: &Record,
    file: Option<&str>,
) -> std::io::Result<()> {
    serde_json::to_writer(&mut *out, &Line::of(record, file))?;
    out.write_all(b"\n")
}

/// An observer that writes JSON Lines.
pub struct JsonLines<W> {
    out: W,
    file: Option<String>,
}

impl<W: Write> JsonLines<W> {
    /// Writes to `out`; `file` names the file in each line.
    pub fn new(out: W, file: Option<String>) -> Self {
        JsonLines { out, file }
    }

    /// The writer back.
    pub fn into_inner(self) -> W {
        self.out
    }
}

impl<W: Write> Observer for JsonLines<W> {
    fn record(&mut self, record: &Record) -> Result<(), ObserverError> {
        Ok(write_line(&mut self.out, record, self.file.as_deref())?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use adp_core::Decision;

    #[test]
    fn field_names_of_the_decision() {
        let record = Record {
            log_time: 42,
            decision: Decision {
                window: 5,
                state: State::Pruned,
                reason: Reason::Above,
                delta: Some(0.25),
                thresholds: Thresholds::default()
                    .with(adp_core::Threshold::Max, 0.2)
                    .with(adp_core::Threshold::Min, 0.1),
                raw: Some(State::Pruned),
                streak: 2,
            },
        };
        let mut out = Vec::new();
        write_line(&mut out, &record, None).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(
            text,
            "{\"window\":5,\"closed_window\":4,\"log_time\":42,\"state\":\"pruned\",\
             \"reason\":\"above\",\"delta\":0.25,\"thresholds\":{\"mean\":null,\"ema\":null,\
             \"max\":0.2,\"min\":0.1},\"raw\":\"pruned\",\"streak\":2}\n"
        );
        // The gate's own serialisation has the same names for the shared fields.
        let own = serde_json::to_value(record.decision).unwrap();
        let line: serde_json::Value = serde_json::from_str(&text).unwrap();
        for (k, v) in own.as_object().unwrap() {
            assert_eq!(&line[k], v, "{k}");
        }
    }
}
