//! Rendering replays: a table people read, JSON Lines and CSV for programs, an SVG figure,
//! the summaries and the diagnostics on stderr. Renderers only read records; the text
//! ones are [`Observer`]s that write as the replay goes, and the pure functions here are
//! what tests call. [`Renderer`] is the one place a run picks its renderer.
//!
//! What a rule is and which thresholds it compares δ with come from `adp-core`
//! ([`Rule`](adp_core::rule::Rule)'s description and [`Rule::thresholds`], the gate's
//! `Display`): no renderer knows the rules itself.
//!
//! [`Rule::thresholds`]: adp_core::rule::Rule::thresholds

use std::io::Write;

use adp_replay::{Observer, ObserverError, Record, Start};

use crate::cli::Format;

pub mod csv;
pub mod diagnostics;
pub mod jsonl;
pub mod number;
pub mod summary;
pub mod svg;
pub mod table;
pub mod text;

/// The decisions' renderer of one file of a run.
pub enum Renderer<W: Write> {
    /// The table (one file).
    Table(table::Table<W>),
    /// JSON Lines.
    Json(jsonl::JsonLines<W>),
    /// CSV rows.
    Csv(csv::Csv<W>),
    /// Nothing per decision: with several files the table is one row per file, after all.
    Rows,
}

impl<W: Write> Renderer<W> {
    /// The renderer of `format` writing to `out`. With `file` (a run of several files)
    /// each JSON line or CSV row names its file, the CSV header is the caller's (written
    /// once) and a table renders nothing per decision.
    pub fn new(format: Format, out: W, file: Option<String>) -> Self {
        match (format, file) {
            (Format::Table, None) => Renderer::Table(table::Table::new(out)),
            (Format::Table, Some(_)) => Renderer::Rows,
            (Format::Json, file) => Renderer::Json(jsonl::JsonLines::new(out, file)),
            (Format::Csv, file) => {
                let header = file.is_none();
                Renderer::Csv(csv::Csv::new(out, file, header))
            }
        }
    }
}

impl<W: Write> Observer for Renderer<W> {
    fn start(&mut self, start: &Start<'_>) -> Result<(), ObserverError> {
        match self {
            Renderer::Table(t) => t.start(start),
            Renderer::Json(j) => j.start(start),
            Renderer::Csv(c) => c.start(start),
            Renderer::Rows => Ok(()),
        }
    }
    fn record(&mut self, record: &Record) -> Result<(), ObserverError> {
        match self {
            Renderer::Table(t) => t.record(record),
            Renderer::Json(j) => j.record(record),
            Renderer::Csv(c) => c.record(record),
            Renderer::Rows => Ok(()),
        }
    }
}
