//! Rendering replays: a table people read, JSON Lines and CSV for programs, an SVG figure,
//! and the summaries. Renderers only read records; the text ones are [`Observer`]s that
//! write as the replay goes, and the pure functions here are what tests call.
//!
//! [`Observer`]: crate::replay::Observer

pub mod csv;
pub mod jsonl;
pub mod summary;
pub mod svg;
pub mod table;

use adp_core::GateConfig;
use adp_core::config::RuleKind;
use serde_json::Value;

/// A number with `digits` decimals, or `-` when absent.
pub fn opt(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(v) => format!("{v:.digits$}"),
        None => "-".into(),
    }
}

/// Which thresholds a rule compares δ with, as `(name, getter)` pairs, in column order.
pub fn threshold_columns(rule: RuleKind) -> &'static [&'static str] {
    match rule {
        RuleKind::Mean => &["mean"],
        RuleKind::Ema => &["ema"],
        RuleKind::Extrema => &["max", "min"],
        RuleKind::Always | RuleKind::Never | RuleKind::Periodic | RuleKind::Random => &[],
    }
}

/// The threshold of that name.
pub fn threshold(t: &adp_core::Thresholds, name: &str) -> Option<f64> {
    match name {
        "mean" => t.mean,
        "ema" => t.ema,
        "max" => t.max,
        "min" => t.min,
        _ => None,
    }
}

fn name_of(cfg: &Value, key: &str) -> String {
    match cfg.get(key) {
        Some(Value::String(s)) => s.clone(),
        Some(v) => v.to_string(),
        None => "?".into(),
    }
}

/// The gate's configuration in one line: rule and its knobs, distance, cold start, reset.
pub fn describe_gate(gate: &GateConfig) -> String {
    let cfg = serde_json::to_value(gate).unwrap_or(Value::Null);
    let rule = match gate.rule {
        RuleKind::Mean => "mean rule".to_string(),
        RuleKind::Ema => format!("ema rule (α = {})", gate.alpha),
        RuleKind::Extrema => format!(
            "extrema rule (τ = {}, {} ties, {} history, middle {})",
            gate.tau,
            name_of(&cfg, "ties"),
            name_of(&cfg, "history"),
            name_of(&cfg, "middle"),
        ),
        RuleKind::Always => "always pruned (baseline)".into(),
        RuleKind::Never => "never pruned (baseline)".into(),
        RuleKind::Periodic => format!(
            "periodic baseline ({} pruned, {} full)",
            gate.periodic_on, gate.periodic_off
        ),
        RuleKind::Random => format!("random baseline (p = {}, seed {})", gate.p, gate.seed),
    };
    let distance = name_of(&cfg, "distance");
    let reset = if gate.reset {
        format!("reset after {} pruned", gate.reset_limit)
    } else {
        "no reset".into()
    };
    format!(
        "{rule}, {distance} distance, cold start {}, {reset}, window 1 {}",
        gate.cold_start,
        gate.initial_state.as_str()
    )
}

/// The commanded-mode kinematics in a few words (frame and rotation parameterisation).
pub fn describe_kinematics(gate: &GateConfig) -> String {
    let cfg = serde_json::to_value(gate).unwrap_or(Value::Null);
    format!(
        "{} frame, {} rotations",
        name_of(&cfg, "frame"),
        name_of(&cfg, "rotation")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describes_presets() {
        let official = describe_gate(&GateConfig::preset("official").unwrap());
        assert!(official.starts_with("extrema rule (τ = 3"), "{official}");
        assert!(official.contains("net distance"), "{official}");
        assert!(official.contains("reset after 3"), "{official}");
        let avg = describe_gate(&GateConfig::preset("official-avg").unwrap());
        assert!(avg.starts_with("ema rule (α = 0.5)"), "{avg}");
        let paper = GateConfig::preset("paper").unwrap();
        assert!(describe_gate(&paper).contains("cold start 2"));
        assert!(describe_kinematics(&paper).starts_with("body frame"));
    }

    #[test]
    fn columns_follow_the_rule() {
        assert_eq!(threshold_columns(RuleKind::Extrema), ["max", "min"]);
        assert!(threshold_columns(RuleKind::Never).is_empty());
        assert_eq!(opt(None, 3), "-");
        assert_eq!(opt(Some(0.5), 2), "0.50");
    }
}
