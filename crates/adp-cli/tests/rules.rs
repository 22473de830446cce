//! Every rule's thresholds reach every output: the table (a column each), the CSV and the
//! JSON Lines (the same values, bit for bit), and the SVG figure (a line each, with its
//! legend). The loop runs over every rule `adp-core` knows and the thresholds each one
//! names, so a new rule with a threshold of its own is covered without changing this test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use adp_core::config::RuleKind;
use adp_core::{GateConfig, Thresholds};
use common::*;
use serde_json::Value;

/// The value of threshold `name` in a JSON line.
fn json_threshold(line: &Value, name: &str) -> Option<f64> {
    let v = &line["thresholds"][name];
    assert!(v.is_null() || v.is_f64(), "{line}");
    v.as_f64()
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
        let config = dir.file(
            &format!("{kind}.toml"),
            format!("rule = \"{kind}\"\n").as_bytes(),
        );
        let config = config.to_str().unwrap();
        let svg_path = dir.path(&format!("{kind}.svg"));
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
        for name in Thresholds::NAMES {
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
            for name in Thresholds::NAMES {
                let at = header.iter().position(|h| *h == name).unwrap();
                let cell = (!cells[at].is_empty()).then(|| cells[at].parse::<f64>().unwrap());
                assert_eq!(cell, json_threshold(line, name), "{kind}: {name} in {row}");
            }
        }

        // Table: a column per threshold of the rule, in its order, 6 decimals.
        let table = replay(&["--plot", svg_path.to_str().unwrap()]).stdout;
        let titles = table
            .lines()
            .find(|l| l.trim_start().starts_with("window"))
            .unwrap();
        let titles: Vec<&str> = titles.split_whitespace().collect();
        let first = titles.iter().position(|t| *t == "δ").unwrap() + 1;
        assert_eq!(
            &titles[first..titles.len() - 1],
            names,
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
            for (i, name) in names.iter().enumerate() {
                let want =
                    json_threshold(line, name).map_or("-".to_string(), |v| format!("{v:.6}"));
                assert_eq!(cells[first + i], want, "{kind}: {name} in {row}");
            }
        }

        // SVG: a line and a legend entry per threshold of the rule, none for the others.
        let svg = std::fs::read_to_string(&svg_path).unwrap();
        for name in Thresholds::NAMES {
            let drawn = svg.contains(&format!("data-threshold=\"{name}\""));
            assert_eq!(drawn, names.contains(&name), "{kind}: {name}");
            let meaning = Thresholds::meaning(name).unwrap();
            assert_eq!(
                svg.contains(&format!(">{meaning}</text>")),
                names.contains(&name),
                "{kind}: legend of {name}"
            );
        }
        with_thresholds += usize::from(!names.is_empty());
    }
    assert!(with_thresholds >= 3);
}
