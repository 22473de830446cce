//! Rules describe themselves (name, one-line description, threshold names), and every
//! config enum names itself as the config spells it: what renderers, the log format and
//! the bindings read instead of knowing the rules themselves.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use std::collections::BTreeSet;

use adp_core::config::{GateConfig, RuleKind, Source};
use adp_core::kinematics::{EulerOrder, Frame, RotationParam};
use adp_core::motion::{Accumulation, Distance};
use adp_core::rule::{History, Middle, Rule, RuleState, Ties};
use adp_core::{Reason, State, Thresholds};
use serde::Serialize;
use strum::VariantArray;

/// The gate config of the official preset with `rule = kind`.
fn config(kind: RuleKind) -> GateConfig {
    GateConfig {
        rule: kind,
        ..GateConfig::preset("official").unwrap()
    }
}

/// The config's spelling of a value: its serde string.
fn spelled<T: Serialize>(v: &T) -> String {
    match serde_json::to_value(v).unwrap() {
        serde_json::Value::String(s) => s,
        other => panic!("not a string: {other}"),
    }
}

fn assert_display_is_config_spelling<T: Serialize + std::fmt::Display + std::fmt::Debug>(
    all: &[T],
) {
    assert!(!all.is_empty());
    for v in all {
        assert_eq!(v.to_string(), spelled(v), "{v:?}");
    }
}

#[test]
fn every_config_enum_displays_as_the_config_spells_it() {
    assert_display_is_config_spelling(RuleKind::VARIANTS);
    assert_display_is_config_spelling(Ties::VARIANTS);
    assert_display_is_config_spelling(History::VARIANTS);
    assert_display_is_config_spelling(Middle::VARIANTS);
    assert_display_is_config_spelling(Distance::VARIANTS);
    assert_display_is_config_spelling(Accumulation::VARIANTS);
    assert_display_is_config_spelling(Frame::VARIANTS);
    assert_display_is_config_spelling(EulerOrder::VARIANTS);
    assert_display_is_config_spelling(Source::VARIANTS);
    assert_display_is_config_spelling(&Reason::ALL);
    assert_display_is_config_spelling(&[State::Full, State::Pruned]);
    let rotations: Vec<RotationParam> = EulerOrder::VARIANTS
        .iter()
        .map(|&o| RotationParam::Euler(o))
        .chain([RotationParam::AxisAngle])
        .collect();
    assert_display_is_config_spelling(&rotations);
}

#[test]
fn rule_kinds_are_the_rules_without_parameters() {
    let mut names = BTreeSet::new();
    for &kind in RuleKind::VARIANTS {
        let rule = config(kind).rule();
        assert_eq!(rule.kind(), kind);
        assert_eq!(rule.name(), kind.to_string());
        // The tagged serialisation of the rule names the same kind.
        assert_eq!(serde_json::to_value(rule).unwrap()["kind"], rule.name());
        // A config with `rule = <name>` selects it.
        let mut c = GateConfig::preset("official").unwrap();
        c.set("rule", rule.name().into()).unwrap();
        assert_eq!(c.rule, kind);
        names.insert(rule.name());
    }
    assert_eq!(names.len(), RuleKind::VARIANTS.len());
    assert_eq!(RuleKind::default(), GateConfig::default().rule);
}

#[test]
fn every_rule_describes_itself_in_one_line_with_its_knobs() {
    for &kind in RuleKind::VARIANTS {
        let c = config(kind);
        let text = c.rule().to_string();
        assert!(text.starts_with(c.rule().name()), "{text}");
        assert!(!text.contains('\n'), "{text}");
    }
    let extrema = Rule::Extrema {
        tau: 5,
        ties: Ties::Paper,
        history: History::Reference,
        middle: Middle::Hold,
    };
    assert_eq!(
        extrema.to_string(),
        "extrema rule (τ = 5, paper ties, reference history, middle hold)"
    );
    assert_eq!(Rule::Ema { alpha: 0.25 }.to_string(), "ema rule (α = 0.25)");
    assert_eq!(
        Rule::Random { p: 0.3, seed: 7 }.to_string(),
        "random baseline (p = 0.3, seed 7)"
    );
    assert_eq!(
        Rule::Periodic { on: 2, off: 1 }.to_string(),
        "periodic baseline (2 pruned, 1 full)"
    );
}

#[test]
fn gate_and_kinematics_describe_themselves() {
    let official = GateConfig::preset("official").unwrap();
    assert_eq!(
        official.to_string(),
        "extrema rule (τ = 3, reference ties, reference history, middle prune), net distance, \
         cold start 0, reset after 3 pruned, window 1 full"
    );
    let mut paper = GateConfig::preset("paper").unwrap();
    paper.reset = false;
    paper.initial_state = State::Pruned;
    assert_eq!(
        paper.to_string(),
        "extrema rule (τ = 3, paper ties, paper history, middle prune), arc distance, \
         cold start 2, no reset, window 1 pruned"
    );
    assert_eq!(paper.kinematics().to_string(), "body frame, xyz rotations");
    paper.frame = Frame::Decoupled;
    paper.rotation = RotationParam::AxisAngle;
    assert_eq!(
        paper.kinematics().to_string(),
        "decoupled frame, axis-angle rotations"
    );
}

#[test]
fn threshold_names_are_spelled_once_and_in_field_order() {
    let t = Thresholds {
        mean: Some(1.0),
        ema: Some(2.0),
        max: Some(3.0),
        min: Some(4.0),
    };
    let names: Vec<_> = t.pairs().iter().map(|p| p.0).collect();
    assert_eq!(names, Thresholds::NAMES);
    // The serialised keys are the names, in the same order.
    let text = serde_json::to_string(&t).unwrap();
    let at: Vec<usize> = Thresholds::NAMES
        .iter()
        .map(|n| text.find(&format!("\"{n}\":")).unwrap())
        .collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "{text}");
    assert_eq!(
        serde_json::to_value(t).unwrap().as_object().unwrap().len(),
        Thresholds::NAMES.len()
    );
    // get and set address the same fields as the pairs.
    let mut u = Thresholds::default();
    for (name, value) in t.pairs() {
        assert_eq!(t.get(name), value);
        assert!(Thresholds::meaning(name).is_some(), "{name}");
        u.set(name, value).unwrap();
    }
    assert_eq!(u, t);
    let err = u.set("median", Some(0.0)).unwrap_err().to_string();
    assert!(
        err.contains("median") && err.contains("mean, ema, max, min"),
        "{err}"
    );
    assert_eq!(t.get("median"), None);
}

/// A reproducible stream of deltas with ties and repeats.
fn deltas(n: usize) -> Vec<f64> {
    let mut x: u64 = 0x2545_F491_4F6C_DD1D;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            ((x % 50) as f64) * 0.001
        })
        .collect()
}

#[test]
fn every_rule_fills_exactly_the_thresholds_it_names() {
    for &kind in RuleKind::VARIANTS {
        for history in [History::Reference, History::Paper] {
            let mut c = config(kind);
            c.history = history;
            let rule = c.rule();
            let named: BTreeSet<&str> = rule.thresholds().iter().copied().collect();
            assert_eq!(
                named.len(),
                rule.thresholds().len(),
                "{rule}: repeated names"
            );
            assert!(
                named.iter().all(|n| Thresholds::NAMES.contains(n)),
                "{rule}: {named:?}"
            );
            let mut state = RuleState::new(rule, State::Full).unwrap();
            let mut compared = 0;
            let (mut seen, mut ema) = (Vec::new(), None::<f64>);
            for d in deltas(200) {
                let a = state.answer(d, State::Full);
                // SPEC §3's statistics over the deltas so far, written out here.
                seen.push(d);
                let m = ema.map_or(d, |m| (1.0 - c.alpha) * m + c.alpha * d);
                ema = Some(m);
                let filled: BTreeSet<&str> = a
                    .thresholds
                    .pairs()
                    .into_iter()
                    .filter(|(_, v)| v.is_some())
                    .map(|(n, _)| n)
                    .collect();
                match a.reason {
                    Reason::InsufficientHistory | Reason::Baseline => {
                        assert!(filled.is_empty(), "{rule}: {a:?}")
                    }
                    _ => {
                        assert_eq!(filled, named, "{rule}: {a:?}");
                        compared += 1;
                    }
                }
                // The values the rule names, in its order, are those statistics.
                if matches!(a.reason, Reason::InsufficientHistory | Reason::Baseline) {
                    continue;
                }
                let prev = &seen[seen.len().saturating_sub(c.tau as usize)..seen.len() - 1];
                let want: Vec<f64> = match kind {
                    RuleKind::Mean => vec![seen.iter().sum::<f64>() / seen.len() as f64],
                    RuleKind::Ema => vec![m],
                    RuleKind::Extrema => vec![
                        prev.iter().copied().fold(f64::MIN, f64::max),
                        prev.iter().copied().fold(f64::MAX, f64::min),
                    ],
                    _ => vec![],
                };
                let of: Vec<f64> = a.thresholds.of(&rule).map(|p| p.1.unwrap()).collect();
                assert_eq!(of.len(), want.len(), "{rule}: {a:?}");
                for (got, want) in of.iter().zip(&want) {
                    assert!(
                        (got - want).abs() <= 1e-12 * want.abs(),
                        "{rule}: {got} vs {want}"
                    );
                }
            }
            assert_eq!(compared > 0, !named.is_empty(), "{rule}");
        }
    }
}
