//! Numbers as the text renderers print them.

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
