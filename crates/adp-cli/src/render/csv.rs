//! CSV: the columns of the decisions' table ([`Column`]) but `pruned` (the `state`
//! says it), thresholds flattened (a column per entry of the threshold table, whatever
//! the rule, so files of different rules share columns), empty cells for absent values;
//! numbers in their shortest exact form.

use std::io::Write;

use adp_replay::columns::{Cell, Column};
use adp_replay::{Observer, ObserverError, Record};

/// The columns of a row (without the `file` column).
fn row_columns() -> impl Iterator<Item = Column> {
    Column::iter().filter(|c| *c != Column::Pruned)
}

/// The header row's columns (without a `file` column).
pub fn columns() -> Vec<&'static str> {
    row_columns().map(Column::name).collect()
}

/// A file name as a CSV field (quoted when it needs to be).
pub fn field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// One record as a CSV row (with a leading file column when `file` is given). Writes
/// straight to `out`, allocating nothing.
pub fn write_row(out: &mut impl Write, record: &Record, file: Option<&str>) -> std::io::Result<()> {
    if let Some(f) = file {
        write!(out, "{},", field(f))?;
    }
    for (i, c) in row_columns().enumerate() {
        if i > 0 {
            out.write_all(b",")?;
        }
        match c.cell(record) {
            Cell::U64(v) => write!(out, "{v}")?,
            Cell::U32(v) => write!(out, "{v}")?,
            Cell::Bool(v) => write!(out, "{v}")?,
            Cell::F64(Some(v)) => write!(out, "{v}")?,
            Cell::Str(Some(v)) => out.write_all(v.as_bytes())?,
            Cell::F64(None) | Cell::Str(None) => {}
        }
    }
    out.write_all(b"\n")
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
    use adp_core::{Decision, Reason, State, Threshold, Thresholds};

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
        let mut out = Vec::new();
        let record = Record {
            decision: Decision {
                state: State::Pruned,
                reason: Reason::Above,
                delta: Some(0.25),
                thresholds: Thresholds::default()
                    .with(Threshold::Max, 0.2)
                    .with(Threshold::Min, 1e-7),
                raw: Some(State::Pruned),
                streak: 3,
                ..record.decision
            },
            ..record
        };
        write_row(&mut out, &record, None).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "2,1,7,pruned,above,0.25,,,0.2,0.0000001,pruned,3\n"
        );
    }
}
