//! Rendering replays: a table people read, JSON Lines and CSV for programs, an SVG figure,
//! and the summaries. Renderers only read records; the text ones are [`Observer`]s that
//! write as the replay goes, and the pure functions here are what tests call.
//!
//! What a rule is and which thresholds it compares δ with come from `adp-core`
//! ([`Rule`](adp_core::rule::Rule)'s description and [`Rule::thresholds`], the gate's
//! `Display`): no renderer knows the rules itself.
//!
//! [`Rule::thresholds`]: adp_core::rule::Rule::thresholds
//! [`Observer`]: crate::replay::Observer

pub mod csv;
pub mod jsonl;
pub mod summary;
pub mod svg;
pub mod table;

/// A number with `digits` decimals, or `-` when absent.
pub fn opt(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(v) => format!("{v:.digits$}"),
        None => "-".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absent_numbers_read_as_a_dash() {
        assert_eq!(opt(None, 3), "-");
        assert_eq!(opt(Some(0.5), 2), "0.50");
    }
}
