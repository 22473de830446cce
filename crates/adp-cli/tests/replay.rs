//! `adp-cli replay` end to end: logs written in the test, both modes, both encodings, every
//! output format, checked against a gate run in-process on the same inputs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use adp_core::GateConfig;
use adp_log::LoggedDecision;
use common::*;

fn official() -> GateConfig {
    GateConfig::preset("official").unwrap()
}

fn paper() -> GateConfig {
    GateConfig::preset("paper").unwrap()
}

#[test]
fn json_log_observed_matches_an_in_process_gate() {
    let e = episode(1, 40, 8);
    let dir = TempDir::new("json-observed");
    let log = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let r = run(["replay", log.to_str().unwrap(), "--format", "json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    let expected = observed_decisions(&e, official());
    assert_eq!(lines.len(), expected.len());
    for (i, (line, d)) in lines.iter().zip(&expected).enumerate() {
        assert_line(line, d);
        // Decided when the window's last pose was logged.
        assert_eq!(line["log_time"], e.pose_times[(i + 1) * e.omega]);
    }
    // Both states occur, so the comparison means something.
    assert!(expected.iter().any(|d| d.state.is_pruned()));
    assert!(expected.iter().any(|d| !d.state.is_pruned()));
}

#[test]
fn json_log_commanded_matches_an_in_process_gate() {
    let e = episode(2, 30, 8);
    let dir = TempDir::new("json-commanded");
    let log = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--preset",
        "paper",
        "--json",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    let expected = commanded_decisions(&e, paper());
    assert_eq!(lines.len(), expected.len());
    for (i, (line, d)) in lines.iter().zip(&expected).enumerate() {
        assert_line(line, d);
        assert_eq!(line["log_time"], e.chunk_times[i]);
    }
    // An observed preset forced to commanded mode reads the chunks too.
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--mode",
        "commanded",
        "--json",
    ]);
    let lines = json_lines(&r.stdout);
    for (line, d) in lines.iter().zip(&commanded_decisions(&e, official())) {
        assert_line(line, d);
    }
}

#[test]
fn cdr_log_both_modes() {
    let e = episode(3, 25, 8);
    let dir = TempDir::new("cdr");
    let log = dir.file("ros2.mcap", &cdr_log(&e));
    for (preset, expected) in [
        ("official", observed_decisions(&e, official())),
        ("paper", commanded_decisions(&e, paper())),
    ] {
        let r = run([
            "replay",
            log.to_str().unwrap(),
            "--preset",
            preset,
            "--json",
        ]);
        assert_eq!(r.code, 0, "{preset}: {}", r.stderr);
        let lines = json_lines(&r.stdout);
        assert_eq!(lines.len(), expected.len(), "{preset}");
        for (line, d) in lines.iter().zip(&expected) {
            assert_line(line, d);
        }
    }
    // The table names the ROS topics.
    let r = run(["replay", log.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("/robot/ee_pose"), "{}", r.stdout);
    assert!(r.stdout.contains("/policy/actions"), "{}", r.stdout);
}

#[test]
fn csv_has_the_json_fields() {
    let e = episode(4, 12, 8);
    let dir = TempDir::new("csv");
    let log = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let r = run(["replay", log.to_str().unwrap(), "--format", "csv"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let mut rows = r.stdout.lines();
    assert_eq!(
        rows.next().unwrap(),
        "window,closed_window,log_time,state,reason,delta,mean,ema,max,min,raw,streak"
    );
    let expected = observed_decisions(&e, official());
    let rows: Vec<Vec<&str>> = rows.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), expected.len());
    for (row, d) in rows.iter().zip(&expected) {
        assert_eq!(row[0], d.window.to_string());
        assert_eq!(row[3], d.state.as_str());
        assert_eq!(row[4], d.reason.as_str());
        assert_eq!(row[5].parse::<f64>().ok(), d.delta);
        assert_eq!(row[8].parse::<f64>().ok(), d.thresholds.max);
        assert_eq!(row[9].parse::<f64>().ok(), d.thresholds.min);
        assert_eq!(row[11], d.streak.to_string());
    }
}

#[test]
fn table_header_rows_and_summary() {
    let e = episode(5, 20, 8);
    let dir = TempDir::new("table");
    let log = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let r = run(["replay", log.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let out = &r.stdout;
    assert!(out.starts_with("replay  "), "{out}");
    assert!(out.contains("official preset: extrema rule"), "{out}");
    assert!(
        out.contains("observed: δ from the poses, a window per chunk"),
        "{out}"
    );
    assert!(
        out.contains("topics  actions /adp/actions, poses /adp/ee_pose, decisions /adp/decision"),
        "{out}"
    );
    assert!(out.contains("windows       20 ran, 20 decided"), "{out}");
    assert!(out.contains("pruned share  γ = "), "{out}");
    assert!(
        out.contains("openvla-oft-7b at ρ = 0.75 (k = 384 of 512"),
        "{out}"
    );
    assert!(out.contains("assumes one forward per window"), "{out}");
    // One row per decision, windows 2 to 21.
    let rows = out
        .lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
        .count();
    assert_eq!(rows, 20, "{out}");
    // A keep ratio of one saves nothing: scoring costs a little.
    let r = run(["replay", log.to_str().unwrap(), "--ratio", "1"]);
    assert!(r.stdout.contains("0.999× fewer FLOPs"), "{}", r.stdout);
    assert!(r.stdout.contains("no run-time decisions"), "{}", r.stdout);
}

#[test]
fn invalid_input_is_a_null_delta() {
    let mut e = episode(6, 10, 4);
    e.poses[4 * 3 + 2].0[1] = f64::NAN; // a pose inside window 4
    let dir = TempDir::new("nan");
    let log = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let r = run(["replay", log.to_str().unwrap(), "--format", "json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    let expected = observed_decisions(&e, official());
    for (line, d) in lines.iter().zip(&expected) {
        assert_line(line, d);
    }
    assert_eq!(lines[3]["reason"], "invalid_input");
    assert!(lines[3]["delta"].is_null());
    assert_eq!(lines[3]["state"], "full");
}

#[test]
fn poses_only_needs_omega() {
    let e = episode(7, 10, 8);
    let dir = TempDir::new("poses-only");
    let log = dir.file(
        "poses.mcap",
        &json_log(
            &e,
            &JsonLog {
                no_chunks: true,
                ..JsonLog::default()
            },
        ),
    );
    let r = run(["replay", log.to_str().unwrap()]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("--omega"), "{}", r.stderr);
    assert_eq!(r.stderr.lines().count(), 1, "{}", r.stderr);
    let r = run(["replay", log.to_str().unwrap(), "--omega", "8", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    let expected = observed_decisions(&e, official());
    assert_eq!(lines.len(), expected.len());
    for (line, d) in lines.iter().zip(&expected) {
        assert_line(line, d);
    }
    // ω from the log's metadata.
    let log = dir.file(
        "poses-meta.mcap",
        &json_log(
            &e,
            &JsonLog {
                no_chunks: true,
                metadata: vec![("omega".into(), "8".into())],
                ..JsonLog::default()
            },
        ),
    );
    let r = run(["replay", log.to_str().unwrap(), "--format", "json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(json_lines(&r.stdout).len(), expected.len());
}

#[test]
fn chunks_only_falls_back_to_commanded() {
    let e = episode(8, 10, 8);
    let dir = TempDir::new("chunks-only");
    let log = dir.file(
        "chunks.mcap",
        &json_log(
            &e,
            &JsonLog {
                no_poses: true,
                ..JsonLog::default()
            },
        ),
    );
    let r = run(["replay", log.to_str().unwrap(), "--format", "json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    for (line, d) in lines.iter().zip(&commanded_decisions(&e, official())) {
        assert_line(line, d);
    }
    let r = run(["replay", log.to_str().unwrap()]);
    assert!(r.stdout.contains("the log has no poses"), "{}", r.stdout);
    // Observed mode insisted on: nothing to replay.
    let r = run(["replay", log.to_str().unwrap(), "--mode", "observed"]);
    assert_eq!(r.code, 2, "{}", r.stdout);
    assert!(r.stderr.contains("no poses"), "{}", r.stderr);
    assert!(r.stdout.is_empty(), "{}", r.stdout);
}

#[test]
fn many_files_summary_and_total() {
    let dir = TempDir::new("many");
    let mut files = Vec::new();
    for seed in 0..5 {
        let e = episode(10 + seed, 15, 8);
        files.push(dir.file(
            &format!("ep{seed}.mcap"),
            &json_log(&e, &JsonLog::default()),
        ));
    }
    let mut args = vec!["replay".to_string()];
    args.extend(files.iter().map(|f| f.display().to_string()));
    let r = run(&args);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.lines().next().unwrap().starts_with("file"));
    assert!(r.stdout.contains("total"), "{}", r.stdout);
    assert!(r.stdout.contains("5 files: 0 failed"), "{}", r.stdout);
    for f in &files {
        assert!(r.stdout.contains(&f.display().to_string()));
    }
    // JSON Lines name the file; order follows the arguments.
    let mut json_args = args.clone();
    json_args.push("--json".into());
    json_args.push("-j".into());
    json_args.push("2".into());
    let r = run(&json_args);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    assert_eq!(lines.len(), 5 * 15);
    assert_eq!(lines[0]["file"], files[0].display().to_string());
    assert_eq!(lines[74]["file"], files[4].display().to_string());
    // A bad file among good ones: its row says why, and the run exits 2.
    let bad = dir.file("bad.mcap", b"not an mcap file at all");
    args.push(bad.display().to_string());
    let r = run(&args);
    assert_eq!(r.code, 2, "{}", r.stdout);
    assert!(r.stdout.contains("error: "), "{}", r.stdout);
    assert!(r.stdout.contains("1 failed"), "{}", r.stdout);
    // --plot takes one file.
    args.push("--plot".into());
    args.push(dir.path("x.svg").display().to_string());
    assert_eq!(run(&args).code, 2);
}

#[test]
fn plot_is_a_self_contained_svg() {
    let e = episode(20, 24, 8);
    let dir = TempDir::new("plot");
    let log = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let svg = dir.path("ep.svg");
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\""));
    assert!(text.trim_end().ends_with("</svg>"));
    assert!(text.contains("motion δ (mm)") && text.contains("EE speed (m/s)"));
    assert!(!text.contains("NaN") && !text.contains("href"));
    // Commanded mode without poses plots the commanded step length instead.
    let log = dir.file(
        "chunks.mcap",
        &json_log(
            &e,
            &JsonLog {
                no_poses: true,
                ..JsonLog::default()
            },
        ),
    );
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--preset",
        "paper",
        "--plot",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("commanded step (mm)"));
    assert!(text.contains("cold start"));
}

#[test]
fn write_adds_replayed_decisions() {
    let e = episode(21, 12, 8);
    let decisions: Vec<_> = observed_decisions(&e, official())
        .iter()
        .map(LoggedDecision::from)
        .collect();
    let dir = TempDir::new("write");
    let log = dir.file(
        "ep.mcap",
        &json_log(
            &e,
            &JsonLog {
                decisions,
                ..JsonLog::default()
            },
        ),
    );
    let out = dir.path("annotated.mcap");
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--preset",
        "paper",
        "--write",
        out.to_str().unwrap(),
    ]);
    // The paper preset disagrees with the logged official decisions; the copy is written.
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("wrote"), "{}", r.stderr);
    let r = run(["inspect", out.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("/adp/replay/decision"), "{}", r.stdout);
    assert!(r.stdout.contains("/adp/decision"), "{}", r.stdout);
    // The copy still audits against the run-time decisions.
    let r = run(["replay", out.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    // Never over the input.
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--write",
        log.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("overwrite"), "{}", r.stderr);
}

#[test]
fn reference_config_notes_are_warnings() {
    let e = episode(22, 10, 8);
    let dir = TempDir::new("config");
    let log = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let cfg = dir.file(
        "prune_v2_config.json",
        br#"{"decision_method": "adjacent", "L_eff": 0.15, "qk_keep_ratio": 0.5}"#,
    );
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("warning: config: L_eff"), "{}", r.stderr);
    // The selector ratio of the config is the estimate's default ρ.
    assert!(r.stdout.contains("ρ = 0.5 (k = 256"), "{}", r.stdout);
    let bad = dir.file("bad.toml", b"rule = \"sometimes\"");
    let r = run([
        "replay",
        log.to_str().unwrap(),
        "--config",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.starts_with("Error: "), "{}", r.stderr);
}

#[test]
fn usage_errors_exit_2_and_help_lists_exit_codes() {
    let r = run(["replay"]);
    assert_eq!(r.code, 2);
    let r = run(["replay", "x.mcap", "--mode", "sideways"]);
    assert_eq!(r.code, 2);
    let r = run(["replay", "x.mcap", "--json", "--csv"]);
    assert_eq!(r.code, 2);
    let r = run(["replay", "does-not-exist.mcap"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.starts_with("Error: "), "{}", r.stderr);
    let r = run(["replay", "--help"]);
    assert_eq!(r.code, 0);
    assert!(r.stdout.contains("Exit codes:"), "{}", r.stdout);
    let r = run(["replay", "x.mcap", "--model", "gpt-9"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("openvla-oft-7b"), "{}", r.stderr);
}

/// A change detector, not evidence: the bundled example agrees with the decisions the
/// same gate logged into it when it was generated; they change when the gate or the
/// example does. SPEC checks them in `bundled_example_by_hand_from_its_poses`.
#[test]
fn bundled_example_replays_and_agrees_change_detector() {
    let example = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/pick_place.mcap"
    );
    let r = run(["replay", example]);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("32 compared: all agree"), "{}", r.stdout);
    // The JSON Lines carry the logged decisions' values: δ equal to the last bit.
    let r = run(["replay", example, "--json"]);
    let lines = json_lines(&r.stdout);
    assert_eq!(lines.len(), 32);
    let (events, _) = adp_log::read_events(example, &adp_log::ReadOptions::default()).unwrap();
    let logged: Vec<_> = events
        .iter()
        .filter_map(|e| match e {
            adp_log::Event::Decision(d) => Some(d.decision),
            _ => None,
        })
        .collect();
    assert_eq!(logged.len(), 32);
    for (line, d) in lines.iter().zip(&logged) {
        assert_eq!(line["window"], d.window);
        assert_eq!(line["state"], d.state.as_str());
        assert_eq!(line["delta"].as_f64(), d.delta);
        assert_eq!(line["thresholds"]["max"].as_f64(), d.thresholds.max);
    }
}

#[test]
fn a_pose_stamped_with_the_next_chunk_still_ends_its_window() {
    // A logger on simulation time stamps the last pose of a window and the next chunk
    // alike. The pose comes first in the log: it ends its window, as a gate fed
    // observe() and close_window() at run time sees it.
    let mut e = episode(23, 12, 8);
    for i in 1..e.chunks.len() {
        e.chunk_times[i] = e.pose_times[i * e.omega];
    }
    let dir = TempDir::new("same-time");
    let log = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let r = run(["replay", log.to_str().unwrap(), "--format", "json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    let expected = observed_decisions(&e, official());
    assert_eq!(lines.len(), expected.len());
    for (line, d) in lines.iter().zip(&expected) {
        assert_line(line, d);
    }
}

/// The `official` preset's decisions on the bundled example, recomputed from the log's
/// poses with the mcap crate and SPEC §1–4 written out here: windows cut at the chunk
/// messages (window i from the last pose at or before chunk i to the last pose before
/// chunk i + 1; the last one once it holds a pose after each action), net δ in the
/// reference's float order, the extrema rule with τ = 3, the reference's ties and
/// history (3 deltas), no cold start, a reset after 3 pruned.
#[test]
fn bundled_example_by_hand_from_its_poses() {
    let example = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/pick_place.mcap"
    );
    let bytes = std::fs::read(example).unwrap();
    let mut chunks: Vec<u64> = Vec::new();
    let mut poses: Vec<(u64, [f64; 3])> = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/adp/actions" => chunks.push(m.log_time),
            "/adp/ee_pose" => {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                let p = &v["pose"]["position"];
                let xyz = ["x", "y", "z"].map(|k| p[k].as_f64().unwrap());
                poses.push((m.log_time, xyz));
            }
            _ => {}
        }
    }
    chunks.sort_unstable();
    poses.sort_by_key(|p| p.0);
    let omega = 8;
    let last_at = |t: u64, strict: bool| {
        poses
            .iter()
            .rposition(|p| if strict { p.0 < t } else { p.0 <= t })
            .unwrap()
    };
    let mut deltas = Vec::new();
    for (i, &start) in chunks.iter().enumerate() {
        let first = last_at(start, false);
        let last = match chunks.get(i + 1) {
            Some(&next) => last_at(next, true),
            None if poses.len() - 1 - first >= omega => poses.len() - 1,
            None => break,
        };
        let (a, b) = (poses[first].1, poses[last].1);
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        deltas.push(((d[0] * d[0] + d[1] * d[1]) + d[2] * d[2]).sqrt());
    }
    // (window, state, reason, δ, max, min, streak), each window deciding the next.
    let mut want = Vec::new();
    let mut streak = 0u32;
    for (i, &delta) in deltas.iter().enumerate() {
        let (mut state, mut reason, max, min) = if i + 1 < 3 {
            ("full", "insufficient_history", None, None)
        } else {
            let (hi, lo) = (
                deltas[i - 2].max(deltas[i - 1]),
                deltas[i - 2].min(deltas[i - 1]),
            );
            let (state, reason) = if delta >= hi {
                ("pruned", "above")
            } else if delta < lo {
                ("full", "below")
            } else {
                ("pruned", "middle_prune")
            };
            (state, reason, Some(hi), Some(lo))
        };
        if state == "pruned" && streak == 3 {
            (state, reason) = ("full", "streak_reset");
        }
        streak = if state == "pruned" { streak + 1 } else { 0 };
        want.push((i as u64 + 2, state, reason, delta, max, min, streak));
    }
    // (Without the audit: the logged decisions are not the reference here.)
    let r = run(["replay", example, "--json", "--no-audit"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    assert_eq!((lines.len(), want.len()), (32, 32));
    let close = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() <= 1e-12 * b.abs(),
        (a, b) => a == b,
    };
    for (line, w) in lines.iter().zip(&want) {
        assert_eq!(line["window"], w.0, "{line}");
        assert_eq!(line["state"], w.1, "{line}");
        assert_eq!(line["reason"], w.2, "{line}");
        assert_eq!(line["streak"], w.6, "{line}");
        assert!(
            close(line["delta"].as_f64(), Some(w.3)),
            "{line}: δ {}",
            w.3
        );
        assert!(
            close(line["thresholds"]["max"].as_f64(), w.4),
            "{line}: {:?}",
            w.4
        );
        assert!(
            close(line["thresholds"]["min"].as_f64(), w.5),
            "{line}: {:?}",
            w.5
        );
    }
    // Every reason of the rule and the reset occur, so no one-answer gate agrees.
    let reasons: std::collections::BTreeSet<&str> = want.iter().map(|w| w.2).collect();
    assert_eq!(reasons.len(), 5, "{reasons:?}");
}
