//! A replay's decisions as a table: one [`Column`] per field of a [`Record`], with a
//! column per entry of `adp-core`'s threshold table whatever the rule (so the tables of
//! different rules share their columns). The wheel's `Replay.to_numpy()` and
//! `Replay.to_arrow()` are these columns; the CSV writer's are the same without `pruned`.
//!
//! ```
//! use adp_replay::columns::Column;
//!
//! let names: Vec<&str> = Column::iter().map(Column::name).collect();
//! assert_eq!(names[..7], ["window", "closed_window", "log_time", "state", "pruned", "reason", "delta"]);
//! assert_eq!(names[7..11], ["mean", "ema", "max", "min"]);
//! assert_eq!(names[names.len() - 2..], ["raw", "streak"]);
//! ```

use adp_core::{State, Threshold};

use crate::engine::Record;

/// What a column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Unsigned 64-bit integers.
    U64,
    /// Unsigned 32-bit integers.
    U32,
    /// Booleans.
    Bool,
    /// 64-bit floats, absent where the record has none.
    F64,
    /// Text, absent where the record has none.
    Str,
}

/// One cell: a record's value in a column.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cell {
    /// A [`Kind::U64`] value.
    U64(u64),
    /// A [`Kind::U32`] value.
    U32(u32),
    /// A [`Kind::Bool`] value.
    Bool(bool),
    /// A [`Kind::F64`] value.
    F64(Option<f64>),
    /// A [`Kind::Str`] value.
    Str(Option<&'static str>),
}

/// A column of the decisions' table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Column {
    /// The window the decision is for.
    Window,
    /// The window whose motion it was made from.
    ClosedWindow,
    /// Log time, ns.
    LogTime,
    /// `full` or `pruned`.
    State,
    /// Whether the state is `pruned`.
    Pruned,
    /// Why.
    Reason,
    /// δ of the closed window (absent: invalid input).
    Delta,
    /// A threshold δ was compared with (absent where the rule has none).
    Threshold(Threshold),
    /// The rule's raw answer (absent when it was not consulted).
    Raw,
    /// Consecutive pruned decisions up to and including this one.
    Streak,
}

impl Column {
    /// Every column, in order: the record's fields, a column per threshold of the table
    /// (in table order), then `raw` and `streak`. Allocates nothing.
    pub fn iter() -> impl Iterator<Item = Column> {
        use Column::*;
        [Window, ClosedWindow, LogTime, State, Pruned, Reason, Delta]
            .into_iter()
            .chain(
                adp_core::Threshold::ALL
                    .iter()
                    .map(|&t| Column::Threshold(t)),
            )
            .chain([Raw, Streak])
    }

    /// The column's name (a threshold's column is the threshold's name).
    pub fn name(self) -> &'static str {
        match self {
            Column::Window => "window",
            Column::ClosedWindow => "closed_window",
            Column::LogTime => "log_time",
            Column::State => "state",
            Column::Pruned => "pruned",
            Column::Reason => "reason",
            Column::Delta => "delta",
            Column::Threshold(t) => t.name(),
            Column::Raw => "raw",
            Column::Streak => "streak",
        }
    }

    /// What the column holds.
    pub fn kind(self) -> Kind {
        match self {
            Column::Window | Column::ClosedWindow | Column::LogTime => Kind::U64,
            Column::State | Column::Reason | Column::Raw => Kind::Str,
            Column::Pruned => Kind::Bool,
            Column::Delta | Column::Threshold(_) => Kind::F64,
            Column::Streak => Kind::U32,
        }
    }

    /// The record's cell in this column (of this column's [`kind`](Self::kind)).
    pub fn cell(self, record: &Record) -> Cell {
        let d = &record.decision;
        match self {
            Column::Window => Cell::U64(d.window),
            Column::ClosedWindow => Cell::U64(d.closed_window()),
            Column::LogTime => Cell::U64(record.log_time),
            Column::State => Cell::Str(Some(d.state.as_str())),
            Column::Pruned => Cell::Bool(d.state == State::Pruned),
            Column::Reason => Cell::Str(Some(d.reason.as_str())),
            Column::Delta => Cell::F64(d.delta),
            Column::Threshold(t) => Cell::F64(d.thresholds.get(t)),
            Column::Raw => Cell::Str(d.raw.map(State::as_str)),
            Column::Streak => Cell::U32(d.streak),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use adp_core::{Decision, Reason, Thresholds};

    #[test]
    fn every_cell_is_of_its_columns_kind_and_every_threshold_has_a_column() {
        let record = Record {
            log_time: 9,
            decision: Decision {
                window: 4,
                state: State::Pruned,
                reason: Reason::Above,
                delta: Some(0.3),
                thresholds: Thresholds::default().with(Threshold::Max, 0.2),
                raw: None,
                streak: 1,
            },
        };
        for c in Column::iter() {
            let kind = match c.cell(&record) {
                Cell::U64(_) => Kind::U64,
                Cell::U32(_) => Kind::U32,
                Cell::Bool(_) => Kind::Bool,
                Cell::F64(_) => Kind::F64,
                Cell::Str(_) => Kind::Str,
            };
            assert_eq!(kind, c.kind(), "{c:?}");
        }
        for &t in Threshold::ALL {
            let c = Column::iter()
                .find(|c| c.name() == t.name())
                .expect("a column per threshold");
            assert_eq!(
                c.cell(&record),
                Cell::F64(record.decision.thresholds.get(t))
            );
        }
        assert_eq!(Column::Raw.cell(&record), Cell::Str(None));
        assert_eq!(Column::ClosedWindow.cell(&record), Cell::U64(3));
    }
}
