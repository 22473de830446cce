//! The audit end to end: logs holding the decisions an in-process gate made at "run time",
//! untouched (exit 0) and tampered with in one place (exit 1, and the right first
//! divergence).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use adp_core::{GateConfig, State};
use adp_log::LoggedDecision;
use common::*;

fn setup(seed: u64, windows: usize) -> (Episode, Vec<LoggedDecision>) {
    let e = episode(seed, windows, 8);
    let decisions = observed_decisions(&e, GateConfig::preset("official").unwrap())
        .iter()
        .map(LoggedDecision::from)
        .collect();
    (e, decisions)
}

fn log_with(dir: &TempDir, e: &Episode, decisions: Vec<LoggedDecision>) -> String {
    dir.file(
        "ep.mcap",
        &json_log(
            e,
            &JsonLog {
                decisions,
                metadata: vec![("preset".into(), "official".into())],
                ..JsonLog::default()
            },
        ),
    )
    .display()
    .to_string()
}

#[test]
fn untouched_log_agrees() {
    let (e, decisions) = setup(30, 40);
    let dir = TempDir::new("audit-agree");
    let log = log_with(&dir, &e, decisions);
    let r = run(["replay", &log]);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    assert!(
        r.stdout
            .contains("40 logged decisions, 40 compared: all agree"),
        "{}",
        r.stdout
    );
    // In JSON mode stdout stays JSON; the audit goes to stderr.
    let r = run(["replay", &log, "--json"]);
    assert_eq!(r.code, 0);
    assert_eq!(json_lines(&r.stdout).len(), 40);
    assert!(r.stderr.contains("all agree"), "{}", r.stderr);
    // --no-audit skips it.
    let r = run(["replay", &log, "--no-audit"]);
    assert_eq!(r.code, 0);
    assert!(!r.stdout.contains("all agree"), "{}", r.stdout);
}

#[test]
fn a_flipped_state_is_the_first_divergence() {
    let (e, mut decisions) = setup(31, 40);
    let k = 17;
    let d = &mut decisions[k - 2]; // the decision for window k
    assert_eq!(d.window, k as u64);
    d.state = match d.state {
        State::Full => State::Pruned,
        State::Pruned => State::Full,
    };
    let dir = TempDir::new("audit-state");
    let log = log_with(&dir, &e, decisions);
    let r = run(["replay", &log]);
    assert_eq!(r.code, 1, "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("1 MISMATCHES"), "{}", r.stdout);
    assert!(
        r.stdout
            .contains(&format!("first divergence: window {k} (state)")),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("likely cause: same δ"), "{}", r.stdout);
    // The same through JSON mode: exit 1, the finding on stderr.
    let r = run(["replay", &log, "--json"]);
    assert_eq!(r.code, 1);
    assert!(
        r.stderr.contains(&format!("first divergence: window {k}")),
        "{}",
        r.stderr
    );
}

#[test]
fn a_changed_delta_points_at_the_motion() {
    let (e, mut decisions) = setup(32, 30);
    let k = 9;
    let d = &mut decisions[k - 2];
    d.delta = d.delta.map(|v| v * 1.01);
    let dir = TempDir::new("audit-delta");
    let log = log_with(&dir, &e, decisions);
    let r = run(["replay", &log]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(
        r.stdout
            .contains(&format!("first divergence: window {k} (δ)")),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains("likely cause: different δ"),
        "{}",
        r.stdout
    );
    // Within the tolerance, a tiny difference agrees.
    let (e, mut decisions) = setup(32, 30);
    let d = &mut decisions[k - 2];
    d.delta = d.delta.map(|v| v * (1.0 + 1e-12));
    let log = log_with(&dir, &e, decisions);
    assert_eq!(run(["replay", &log]).code, 0);
}

#[test]
fn missing_and_extra_windows() {
    let (e, mut decisions) = setup(33, 20);
    decisions.remove(5); // window 7 never logged
    let dir = TempDir::new("audit-missing");
    let log = log_with(&dir, &e, decisions.clone());
    let r = run(["replay", &log]);
    assert_eq!(r.code, 1);
    assert!(
        r.stdout.contains("window     7: missing in the log"),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains("first divergence: window 7"),
        "{}",
        r.stdout
    );
    // The log's last decisions missing (a run that stopped at success): not a mismatch.
    let (e, mut decisions) = setup(33, 20);
    decisions.truncate(15);
    let log = log_with(&dir, &e, decisions);
    let r = run(["replay", &log]);
    assert_eq!(r.code, 0, "{}", r.stdout);
    assert!(
        r.stdout
            .contains("5 replayed after the log's last decision"),
        "{}",
        r.stdout
    );
    // A decision the replay cannot have made: the log's last window is incomplete.
    let (mut e, decisions) = setup(33, 20);
    e.poses.truncate(e.poses.len() - 1);
    e.pose_times.truncate(e.pose_times.len() - 1);
    // 19 complete windows, then the last chunk with 7 of its 8 poses.
    let log = dir.file("short.mcap", &short_log(&e, &decisions));
    let r = run(["replay", log.to_str().unwrap()]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(
        r.stdout.contains("window    21: missing in the replay"),
        "{}",
        r.stdout
    );
}

/// Like [`json_log`] but the last window holds one pose fewer than its chunk's actions.
fn short_log(e: &Episode, decisions: &[LoggedDecision]) -> Vec<u8> {
    use adp_log::EpisodeWriter;
    let mut w = EpisodeWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
    w.write_pose(e.pose_times[0], e.poses[0].0, Some(e.poses[0].1))
        .unwrap();
    for (i, chunk) in e.chunks.iter().enumerate() {
        w.write_chunk(e.chunk_times[i], chunk).unwrap();
        let mut last = e.chunk_times[i];
        for k in 1..=e.omega {
            let j = i * e.omega + k;
            if j < e.poses.len() {
                w.write_pose(e.pose_times[j], e.poses[j].0, Some(e.poses[j].1))
                    .unwrap();
                last = e.pose_times[j];
            }
        }
        if let Some(d) = decisions.iter().find(|d| d.window == i as u64 + 2) {
            w.write_decision(last + 1_000_000, d).unwrap();
        }
    }
    w.finish().unwrap().into_inner()
}

#[test]
fn another_preset_disagrees_and_the_metadata_says_which() {
    let (e, decisions) = setup(34, 30);
    let dir = TempDir::new("audit-preset");
    let log = log_with(&dir, &e, decisions);
    let r = run(["replay", &log, "--preset", "official-avg"]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(r.stdout.contains("try --preset official"), "{}", r.stdout);
    // Same δ (same motion measure), different rule: the cause says so.
    assert!(r.stdout.contains("likely cause: same δ"), "{}", r.stdout);
    let r = run(["replay", &log, "--preset", "paper"]);
    assert_eq!(r.code, 1);
    assert!(
        r.stdout.contains("likely cause: different δ"),
        "{}",
        r.stdout
    );
}

/// The audit's lines, as each way of running prints them: one file or several, a table
/// or JSON Lines. The same lines everywhere, the config hint included.
#[test]
fn every_output_prints_the_same_audit_with_its_hint() {
    let (e, decisions) = setup(36, 20);
    let dir = TempDir::new("audit-same");
    let log = log_with(&dir, &e, decisions);
    let other = dir.file("other.mcap", &std::fs::read(&log).unwrap());
    let other = other.to_str().unwrap();
    let audit_of = |text: &str| -> String {
        let start = text.find("audit  ").expect("an audit");
        let end = text[start..]
            .find("try --preset official")
            .map(|i| start + i)
            .expect("the config hint");
        let line_end = text[end..].find('\n').map_or(text.len(), |i| end + i);
        text[start..line_end].to_string()
    };
    let one_table = run(["replay", &log, "--preset", "official-avg"]);
    let one_json = run(["replay", &log, "--preset", "official-avg", "--json"]);
    let many_table = run(["replay", &log, other, "--preset", "official-avg", "-j", "1"]);
    let many_json = run(["replay", &log, other, "--preset", "official-avg", "--json"]);
    for r in [&one_table, &one_json, &many_table, &many_json] {
        assert_eq!(r.code, 1, "{}{}", r.stdout, r.stderr);
    }
    let want = audit_of(&one_table.stdout);
    assert!(
        want.contains("MISMATCHES") && want.contains("likely cause"),
        "{want}"
    );
    assert_eq!(audit_of(&one_json.stderr), want);
    assert!(
        many_table.stdout.contains(&format!("{log}:\n{want}")),
        "{}",
        many_table.stdout
    );
    assert!(
        many_json.stderr.contains(&format!("{log}:\n{want}")),
        "{}",
        many_json.stderr
    );
}

#[test]
fn many_files_mismatch_wins_over_success() {
    let dir = TempDir::new("audit-many");
    let (e, decisions) = setup(35, 12);
    let good = dir.file(
        "good.mcap",
        &json_log(
            &e,
            &JsonLog {
                decisions: decisions.clone(),
                ..JsonLog::default()
            },
        ),
    );
    let mut bad_decisions = decisions;
    bad_decisions[3].state = match bad_decisions[3].state {
        State::Full => State::Pruned,
        State::Pruned => State::Full,
    };
    let bad = dir.file(
        "bad.mcap",
        &json_log(
            &e,
            &JsonLog {
                decisions: bad_decisions,
                ..JsonLog::default()
            },
        ),
    );
    let r = run(["replay", good.to_str().unwrap(), bad.to_str().unwrap()]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    assert!(r.stdout.contains("audit agrees (12)"), "{}", r.stdout);
    assert!(
        r.stdout.contains("audit: 1 mismatches, first at window 5"),
        "{}",
        r.stdout
    );
}
