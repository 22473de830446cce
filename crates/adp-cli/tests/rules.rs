//! Every rule's thresholds reach every output: the table (a column each), the CSV and the
//! JSON Lines (the same values, bit for bit), the SVG figure (a line each, with its
//! legend), the annotated copy of the log (`--write`, read back) and the log format's
//! schema, the columns of the wheel's `Replay.to_numpy()`/`to_arrow()`, and the audit's
//! hint at a tie. The loop runs over every rule `adp-core` knows and every entry of its
//! threshold table, so a new rule with a threshold of its own is covered without
//! changing this test.
//!
//! Run with `--features probe-rule` (as the test command does), `adp-core` adds a
//! test-only rule with a threshold of its own, `probe`, defined in that crate alone: this
//! test then proves that such a rule reaches every output with no edit anywhere else.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use adp_core::config::RuleKind;
use adp_core::{GateConfig, State, Threshold};
use adp_log::{Event, ReadOptions, format::GATE_DECISION_JSONSCHEMA};
use adp_replay::audit::{Audit, Logged, Replayed, Tolerance};
use adp_replay::columns::{Cell, Column};
use adp_replay::{LogSource, Records, ReplayOptions};
use common::*;
use serde_json::Value;

/// The value of `threshold` in a JSON line.
fn json_threshold(line: &Value, threshold: Threshold) -> Option<f64> {
    let v = &line["thresholds"][threshold.name()];
    assert!(v.is_null() || v.is_f64(), "{line}");
    v.as_f64()
}

/// With `probe-rule`, the test-only rule is one of the rules, with its own threshold.
#[cfg(feature = "probe-rule")]
#[test]
fn the_probe_rule_is_among_the_rules() {
    let probe = RuleKind::ALL.iter().find(|k| k.to_string() == "probe");
    let gate = GateConfig {
        rule: *probe.expect("the probe rule"),
        ..GateConfig::default()
    };
    assert_eq!(gate.rule().thresholds(), [Threshold::Probe]);
}

#[test]
fn every_rules_thresholds_reach_the_table_csv_json_and_svg() {
    let e = episode(11, 40, 8);
    let dir = TempDir::new("rules");
    let log = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let log = log.to_str().unwrap();
    let mut with_thresholds = 0;
    for &kind in RuleKind::ALL {
        let gate = GateConfig {
            rule: kind,
            ..GateConfig::preset("official").unwrap()
        };
        let rule = gate.rule();
        let names = rule.thresholds();
        assert!(!names.is_empty() || rule.is_baseline(), "{kind}");
        let config = dir.file(
            &format!("{kind}.toml"),
            format!("rule = \"{kind}\"\n").as_bytes(),
        );
        let config = config.to_str().unwrap();
        let svg_path = dir.path(&format!("{kind}.svg"));
        let copy_path = dir.path(&format!("{kind}-annotated.mcap"));
        let replay = |extra: &[&str]| {
            let mut args = vec!["replay", log, "--config", config, "--no-audit"];
            args.extend_from_slice(extra);
            let r = run(args);
            assert_eq!(r.code, 0, "{kind}: {}", r.stderr);
            r
        };

        // JSON: the rule's thresholds are present once it compares; the others never.
        let lines = json_lines(&replay(&["--json"]).stdout);
        assert!(lines.len() >= 39, "{kind}: {} decisions", lines.len());
        for &name in Threshold::ALL {
            let present = lines
                .iter()
                .filter(|l| json_threshold(l, name).is_some())
                .count();
            if names.contains(&name) {
                assert!(present > 30, "{kind}: {name} in {present} lines");
            } else {
                assert_eq!(present, 0, "{kind}: {name}");
            }
        }

        // CSV: a column per threshold name, the same values as the JSON.
        let csv = replay(&["--csv"]).stdout;
        let mut rows = csv.lines();
        let header: Vec<&str> = rows.next().unwrap().split(',').collect();
        for (line, row) in lines.iter().zip(rows) {
            let cells: Vec<&str> = row.split(',').collect();
            assert_eq!(cells.len(), header.len(), "{kind}: {row}");
            for &name in Threshold::ALL {
                let at = header.iter().position(|h| *h == name.name()).unwrap();
                let cell = (!cells[at].is_empty()).then(|| cells[at].parse::<f64>().unwrap());
                assert_eq!(cell, json_threshold(line, name), "{kind}: {name} in {row}");
            }
        }

        // Table: a column per threshold of the rule, in its order, 6 decimals.
        let table = replay(&[
            "--plot",
            svg_path.to_str().unwrap(),
            "--write",
            copy_path.to_str().unwrap(),
        ])
        .stdout;
        let titles = table
            .lines()
            .find(|l| l.trim_start().starts_with("window"))
            .unwrap();
        let titles: Vec<&str> = titles.split_whitespace().collect();
        let first = titles.iter().position(|t| *t == "δ").unwrap() + 1;
        let named: Vec<&str> = names.iter().map(|t| t.name()).collect();
        assert_eq!(
            &titles[first..titles.len() - 1],
            named,
            "{kind}: {titles:?}"
        );
        assert!(table.contains(&rule.to_string()), "{kind}: {table}");
        let rows: Vec<&str> = table
            .lines()
            .skip_while(|l| !l.trim_start().starts_with("window"))
            .skip(1)
            .take_while(|l| !l.is_empty())
            .collect();
        assert_eq!(rows.len(), lines.len(), "{kind}");
        for (line, row) in lines.iter().zip(&rows) {
            // The thresholds are the columns before the last one (streak).
            let cells: Vec<&str> = row.split_whitespace().collect();
            let first = cells.len() - 1 - names.len();
            for (i, &name) in names.iter().enumerate() {
                let want =
                    json_threshold(line, name).map_or("-".to_string(), |v| format!("{v:.6}"));
                assert_eq!(cells[first + i], want, "{kind}: {name} in {row}");
            }
        }

        // SVG: a line and a legend entry per threshold of the rule, none for the others.
        let svg = std::fs::read_to_string(&svg_path).unwrap();
        for &name in Threshold::ALL {
            let drawn = svg.contains(&format!("data-threshold=\"{name}\""));
            assert_eq!(drawn, names.contains(&name), "{kind}: {name}");
            let meaning = name.meaning();
            assert_eq!(
                svg.contains(&format!(">{meaning}</text>")),
                names.contains(&name),
                "{kind}: legend of {name}"
            );
        }

        // The annotated copy: every threshold logged as replayed, under the schema's names.
        let options = ReadOptions {
            decision_topic: Some("/adp/replay/decision".into()),
            ..ReadOptions::default()
        };
        let (events, _) = adp_log::read_events(&copy_path, &options).unwrap();
        let logged: Vec<_> = events
            .iter()
            .filter_map(|e| match e {
                Event::Decision(d) => Some(d.decision),
                _ => None,
            })
            .collect();
        assert_eq!(logged.len(), lines.len(), "{kind}");
        for (d, line) in logged.iter().zip(&lines) {
            for &name in Threshold::ALL {
                assert_eq!(d.thresholds.get(name), json_threshold(line, name), "{kind}");
            }
        }

        // The wheel's columns: one per threshold, the same values.
        let mut records = Records::default();
        let mut options = ReplayOptions::preset("official").unwrap();
        options.gate = gate.clone();
        options.audit = false;
        adp_replay::replay(&LogSource::Path(log.into()), &options, &mut records).unwrap();
        assert_eq!(records.0.len(), lines.len(), "{kind}");
        for (r, line) in records.0.iter().zip(&lines) {
            for &name in Threshold::ALL {
                let column = Column::iter().find(|c| c.name() == name.name()).unwrap();
                assert_eq!(
                    column.cell(r),
                    Cell::F64(json_threshold(line, name)),
                    "{kind}"
                );
            }
        }

        // The audit: a state that differs where δ equals one of the rule's thresholds is
        // a tie settled differently.
        let compared = |r: &&adp_replay::Record| {
            use adp_core::Reason::*;
            matches!(r.decision.reason, Above | Below | MiddleHold | MiddlePrune)
        };
        let tie = records.0.iter().filter(compared).find_map(|r| {
            let mut values = rule.thresholds_of(&r.decision.thresholds);
            values.find_map(|(name, v)| Some((r, name, v?)))
        });
        assert_eq!(tie.is_some(), !names.is_empty(), "{kind}");
        if let Some((r, name, delta)) = tie {
            let mut tied = r.decision;
            tied.delta = Some(delta);
            let mut audit = Audit::new(Tolerance::default());
            audit.replayed(Replayed::from_decision(r.log_time, &tied));
            let mut logged = Logged::of(r.log_time, &adp_log::LoggedDecision::from(&tied));
            logged.state = match tied.state {
                State::Full => State::Pruned,
                State::Pruned => State::Full,
            };
            logged.reason = None;
            audit.logged(logged);
            let cause = audit.finish(false).first().unwrap().cause();
            assert!(cause.contains("a tie"), "{kind}: {name}: {cause}");
        }
        with_thresholds += usize::from(!names.is_empty());
    }
    assert!(with_thresholds >= 3);
    // The schema of the log format names every threshold of the table.
    let schema: Value = serde_json::from_str(&GATE_DECISION_JSONSCHEMA).unwrap();
    for &name in Threshold::ALL {
        let p = &schema["properties"]["thresholds"]["properties"][name.name()];
        assert!(p.is_object(), "{name} in the schema");
    }
}
