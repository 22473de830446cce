//! CSV: the JSON Lines fields as columns, thresholds flattened (a column per name of
//! [`Thresholds::NAMES`], whatever the rule, so files of different rules share columns),
//! empty cells for absent values; numbers in their shortest exact form.

use std::io::Write;

use adp_core::Thresholds;
use adp_replay::{Observer, ObserverError, Record};

/// The header row's columns (without a `file` column).
pub fn columns() -> Vec<&'static str> {
    let mut c = vec![
        "window",
        "closed_window",
        "log_time",
        "state",
        "reason",
        "delta",
    ];
    c.extend(Thresholds::NAMES);
    c.extend(["raw", "streak"]);
    c
}

/// A file name as a CSV field (quoted when it needs to be).
pub fn field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

fn put(out: &mut impl Write, v: Option<f64>) -> std::io::Result<()> {
    match v {
        Some(v) => write!(out, ",{v}"),
        None => out.write_all(b","),
    }
}

/// One record as a CSV row (with a leading file column when `file` is given). Writes
/// straight to `out`, allocating nothing.
pub fn write_row(out: &mut impl Write, record: &Record, file: Option<&str>) -> std::io::Result<()> {
    let d = &record.decision;
    if let Some(f) = file {
        write!(out, "{},", field(f))?;
    }
    write!(
        out,
        "{},{},{},{},{}",
        d.window,
        d.closed_window(),
        record.log_time,
        d.state,
        d.reason
    )?;
    put(out, d.delta)?;
    for (_, v) in d.thresholds.pairs() {
        put(out, v)?;
    }
    writeln!(
        out,
        ",{},{}",
        d.raw.map(|s| s.as_str()).unwrap_or(""),
        d.streak
    )?;
    Ok(())
}

/// An observer that writes CSV rows (the header once, unless `header` is false).
pub struct Csv<W> {
    out: W,
    file: Option<String>,
    header: bool,
}

impl<W: Write> Csv<W> {
    /// Writes to `out`; `file` adds a leading file column; `header` writes the header row
    /// before the first row.
    pub fn new(out: W, file: Option<String>, header: bool) -> Self {
        Csv { out, file, header }
    }

    /// The writer back.
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// The header row, with a file column when `with_file`.
pub fn header(with_file: bool) -> String {
    let columns = columns().join(",");
    if with_file {
        format!("file,{columns}")
    } else {
        columns
    }
}

impl<W: Write> Observer for Csv<W> {
    fn record(&mut self, record: &Record) -> Result<(), ObserverError> {
        if self.header {
            self.header = false;
            writeln!(self.out, "{}", header(self.file.is_some()))?;
        }
        Ok(write_row(&mut self.out, record, self.file.as_deref())?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use adp_core::{Decision, Reason, State, Thresholds};

    #[test]
    fn rows() {
        let record = Record {
            log_time: 7,
            decision: Decision {
                window: 2,
                state: State::Full,
                reason: Reason::InvalidInput,
                delta: None,
                thresholds: Thresholds::default(),
                raw: None,
                streak: 0,
            },
        };
        let mut out = Vec::new();
        write_row(&mut out, &record, Some("a,b.mcap")).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "\"a,b.mcap\",2,1,7,full,invalid_input,,,,,,,0\n"
        );
        assert_eq!(
            header(false),
            "window,closed_window,log_time,state,reason,delta,mean,ema,max,min,raw,streak"
        );
    }
}
