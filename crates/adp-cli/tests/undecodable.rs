//! Replay of logs holding messages that cannot be decoded (issue 12, item 5): an
//! undecodable chunk is an `invalid_input` window (SPEC §4), never a merge of its
//! neighbours, and replay says what it skipped.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Cursor;

use adp_core::{Decision, Gate, GateConfig, Reason, State};
use adp_log::format::{ACTIONS_TOPIC, POSE_TOPIC};
use common::{Episode, JsonLog, TempDir, episode, json_lines, json_log, run, window_poses};

/// The episode's JSON log with the data of some messages replaced: `bad(topic, n, data)`
/// returns the new data of the `n`-th message (0-based) on `topic`, or `None` to keep it.
fn rewrite(log: &[u8], bad: impl Fn(&str, usize, &str) -> Option<String>) -> Vec<u8> {
    let mut out = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    let mut seen: std::collections::HashMap<String, usize> = Default::default();
    for m in mcap::MessageStream::new(log).unwrap() {
        let mut m = m.unwrap();
        let n = seen.entry(m.channel.topic.clone()).or_default();
        let text = std::str::from_utf8(&m.data).unwrap();
        if let Some(new) = bad(&m.channel.topic, *n, text) {
            m.data = new.into_bytes().into();
        }
        *n += 1;
        out.write(&m).unwrap();
    }
    out.finish().unwrap();
    out.into_inner().into_inner()
}

/// The first number of a chunk's `actions` replaced by `1e999` (out of range for f64).
fn overflow(chunk: &str) -> String {
    let at = chunk.find("\"actions\":[[").unwrap() + "\"actions\":[[".len();
    let end = at + chunk[at..].find(',').unwrap();
    format!("{}1e999{}", &chunk[..at], &chunk[end..])
}

const BAD: usize = 4;

fn episode_with_bad_chunk() -> (Episode, Vec<u8>) {
    let e = episode(12, 10, 8);
    let log = json_log(&e, &JsonLog::default());
    let log = rewrite(&log, |topic, n, data| {
        (topic == ACTIONS_TOPIC && n == BAD).then(|| overflow(data))
    });
    (e, log)
}

fn paper() -> GateConfig {
    GateConfig::preset("paper").unwrap()
}

fn assert_same(lines: &[serde_json::Value], expected: &[Decision]) {
    assert_eq!(lines.len(), expected.len(), "window count");
    for (l, d) in lines.iter().zip(expected) {
        assert_eq!(l["window"], d.window, "{l}");
        assert_eq!(l["reason"], d.reason.to_string(), "window {}", d.window);
        assert_eq!(l["state"], d.state.to_string(), "window {}", d.window);
        match d.delta {
            None => assert!(l["delta"].is_null(), "window {}: {l}", d.window),
            Some(x) => {
                let got = l["delta"].as_f64().unwrap();
                assert!((got - x).abs() <= 1e-12 * x.abs().max(1.0), "{got} vs {x}");
            }
        }
    }
}

#[test]
fn an_undecodable_chunk_is_an_invalid_window_in_commanded_mode() {
    let (e, log) = episode_with_bad_chunk();
    let dir = TempDir::new("undecodable-commanded");
    let path = dir.file("bad.mcap", &log);
    let r = run([
        "replay",
        path.to_str().unwrap(),
        "--preset",
        "paper",
        "--mode",
        "commanded",
        "--json",
        "--no-audit",
    ]);
    // The reference: the same gate, failing safe on the chunk that cannot be read.
    let mut gate = Gate::new(paper()).unwrap();
    let expected: Vec<Decision> = e
        .chunks
        .iter()
        .enumerate()
        .map(|(i, c)| match i {
            BAD => gate.decide(None),
            _ => gate.step(c.as_flattened()).unwrap(),
        })
        .collect();
    let lines = json_lines(&r.stdout);
    assert_same(&lines, &expected);
    let bad = &lines[BAD];
    assert_eq!(bad["reason"], "invalid_input");
    assert_eq!(bad["state"], "full");
    assert_eq!(bad["streak"], 0);
    // The neighbours keep their own windows: δ of the chunk before and after.
    assert!(lines[BAD - 1]["delta"].is_f64() && lines[BAD + 1]["delta"].is_f64());
}

#[test]
fn an_undecodable_chunk_is_an_invalid_window_in_observed_mode() {
    let (e, log) = episode_with_bad_chunk();
    let dir = TempDir::new("undecodable-observed");
    let path = dir.file("bad.mcap", &log);
    let cfg = GateConfig::preset("official").unwrap();
    let r = run([
        "replay",
        path.to_str().unwrap(),
        "--preset",
        "official",
        "--mode",
        "observed",
        "--json",
        "--no-audit",
    ]);
    let mut gate = Gate::new(cfg).unwrap();
    gate.observe(e.poses[0].0, Some(e.poses[0].1)).unwrap();
    let expected: Vec<Decision> = (0..e.chunks.len())
        .map(|w| {
            for (p, q) in window_poses(&e, w) {
                gate.observe(*p, Some(*q)).unwrap();
            }
            match w {
                BAD => gate.close_window_invalid(),
                _ => gate.close_window(),
            }
        })
        .collect();
    assert_eq!(expected[BAD].reason, Reason::InvalidInput);
    assert_eq!(expected[BAD].state, State::Full);
    let lines = json_lines(&r.stdout);
    assert_same(&lines, &expected);
    // The window after the invalid one starts from its last pose, as the gate carries it:
    // its δ is the one of its own 8 steps, not of 16.
    let mut alone = Gate::new(GateConfig::preset("official").unwrap()).unwrap();
    alone
        .observe(
            window_poses(&e, BAD)[e.omega - 1].0,
            Some([0.0, 0.0, 0.0, 1.0]),
        )
        .unwrap();
    for (p, q) in window_poses(&e, BAD + 1) {
        alone.observe(*p, Some(*q)).unwrap();
    }
    let d = alone.close_window();
    let got = lines[BAD + 1]["delta"].as_f64().unwrap();
    assert!(
        (got - d.delta.unwrap()).abs() <= 1e-12,
        "{got} vs {:?}",
        d.delta
    );
}

#[test]
fn replay_says_what_it_skipped_and_exits_3() {
    let (e, log) = episode_with_bad_chunk();
    // A second cause: a 6-wide row in chunk 8, and a pose that is not JSON.
    let log = rewrite(&log, |topic, n, data| match (topic, n) {
        (ACTIONS_TOPIC, 7) => Some(data.replacen(",1.0]", "]", 1)),
        (POSE_TOPIC, 3) => Some("not json".into()),
        _ => None,
    });
    let dir = TempDir::new("undecodable-report");
    let path = dir.file("bad.mcap", &log);
    let report = dir.path("report.jsonl");
    let r = run([
        "replay",
        path.to_str().unwrap(),
        "--preset",
        "paper",
        "--mode",
        "commanded",
        "--json",
        "--no-audit",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert_eq!(json_lines(&r.stdout).len(), e.chunks.len());
    let warnings: Vec<&str> = r
        .stderr
        .lines()
        .filter(|l| l.contains("could not be decoded"))
        .collect();
    // One line per channel and cause, with its count and first log time.
    assert_eq!(warnings.len(), 3, "{}", r.stderr);
    let first = format!("at log time {} ns", e.chunk_times[BAD]);
    let overflow = warnings.iter().find(|w| w.contains(&first)).unwrap();
    assert!(
        overflow.contains("1 message(s) on /adp/actions"),
        "{overflow}"
    );
    assert!(overflow.contains("invalid_input window"), "{overflow}");
    assert!(
        warnings.iter().any(|w| w.contains(POSE_TOPIC)),
        "{}",
        r.stderr
    );
    let row: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&report).unwrap().trim()).unwrap();
    assert_eq!(row["exit_code"], 3);
    assert_eq!(row["invalid"], 2);
    assert_eq!(row["skipped"], 3);
    let parts = row["skipped_parts"].as_array().unwrap();
    assert_eq!(parts.len(), 3, "{parts:?}");
    let times: Vec<u64> = parts
        .iter()
        .map(|p| p["first_log_time"].as_u64().unwrap())
        .collect();
    assert_eq!(
        times,
        [e.pose_times[3], e.chunk_times[BAD], e.chunk_times[7]]
    );
    assert_eq!(parts[1]["at"], ACTIONS_TOPIC);
}

#[test]
fn strict_stops_at_the_first_undecodable_message() {
    let (_, log) = episode_with_bad_chunk();
    let dir = TempDir::new("undecodable-strict");
    let path = dir.file("bad.mcap", &log);
    let r = run([
        "replay",
        path.to_str().unwrap(),
        "--preset",
        "paper",
        "--strict",
    ]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("--strict") && r.stderr.contains("/adp/actions"),
        "{}",
        r.stderr
    );
    // A clean log replays alike with and without --strict.
    let clean = dir.file(
        "clean.mcap",
        &json_log(&episode(12, 10, 8), &JsonLog::default()),
    );
    let a = run(["replay", clean.to_str().unwrap(), "--json", "--strict"]);
    let b = run(["replay", clean.to_str().unwrap(), "--json"]);
    assert_eq!((a.code, &a.stdout), (b.code, &b.stdout));
    assert_eq!(a.code, 0, "{}", a.stderr);
}

#[test]
fn an_undecodable_decision_is_reported_and_changes_no_window() {
    let e = episode(12, 6, 4);
    let cfg = GateConfig::preset("official").unwrap();
    let decisions: Vec<adp_log::LoggedDecision> = common::observed_decisions(&e, cfg)
        .iter()
        .map(adp_log::LoggedDecision::from)
        .collect();
    let log = json_log(
        &e,
        &JsonLog {
            decisions,
            ..JsonLog::default()
        },
    );
    let log = rewrite(&log, |topic, n, _| {
        (topic == adp_log::format::DECISION_TOPIC && n == 1).then(|| "{".into())
    });
    let dir = TempDir::new("undecodable-decision");
    let path = dir.file("bad.mcap", &log);
    let r = run(["replay", path.to_str().unwrap(), "--json", "--no-audit"]);
    let clean = dir.file("clean.mcap", &json_log(&e, &JsonLog::default()));
    let want = run(["replay", clean.to_str().unwrap(), "--json"]);
    assert_eq!(r.stdout, want.stdout);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr
            .contains("1 message(s) on /adp/decision (decisions) could not be decoded"),
        "{}",
        r.stderr
    );
}

#[test]
fn chunks_that_never_decode_are_named_not_a_hint_to_give_omega() {
    let e = episode(12, 6, 4);
    let log = json_log(&e, &JsonLog::default());
    // Strings where the numbers are, in every chunk.
    let log = rewrite(&log, |topic, _, data| {
        (topic == ACTIONS_TOPIC).then(|| data.replace("1.0]", "\"open\"]"))
    });
    let dir = TempDir::new("undecodable-all");
    let path = dir.file("bad.mcap", &log);
    for mode in ["observed", "commanded"] {
        let r = run(["replay", path.to_str().unwrap(), "--mode", mode]);
        assert_eq!(r.code, 2, "{}", r.stderr);
        assert!(!r.stderr.contains("--omega"), "{}", r.stderr);
        assert!(
            r.stderr
                .contains("none of the 6 action chunks on /adp/actions could be decoded"),
            "{}",
            r.stderr
        );
    }
}
