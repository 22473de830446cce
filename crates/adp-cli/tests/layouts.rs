//! Valid logs laid out unusually (the same messages, other chunks): per-topic chunks
//! that overlap in time replay exactly as the time-ordered log, or are refused as not
//! replayable in order (exit 2), never replayed differently; decisions stored after
//! everything else pair with their windows by number.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Cursor;

use adp_core::GateConfig;
use adp_log::LoggedDecision;
use common::*;

/// The messages of `bytes`, in file order.
fn messages(bytes: &[u8]) -> Vec<mcap::Message<'_>> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .collect()
}

/// Writes `groups` of messages, each group ending its chunk (`chunk_size` bytes at most
/// within a group).
fn relaid(groups: &[Vec<&mcap::Message<'_>>], chunk_size: u64) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .chunk_size(Some(chunk_size))
        .compression(Some(mcap::Compression::Lz4))
        .create(Cursor::new(Vec::new()))
        .unwrap();
    for g in groups {
        for m in g {
            w.write(m).unwrap();
        }
        w.flush().unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

fn on<'a, 'b>(all: &'a [mcap::Message<'b>], topic: &str) -> Vec<&'a mcap::Message<'b>> {
    all.iter().filter(|m| m.channel.topic == topic).collect()
}

/// The episode as a time-ordered JSON log with its run-time decisions, and them.
fn ordered_log(e: &Episode) -> (Vec<u8>, Vec<adp_core::Decision>) {
    let decisions = observed_decisions(e, GateConfig::preset("official").unwrap());
    let bytes = json_log(
        e,
        &JsonLog {
            decisions: decisions.iter().map(LoggedDecision::from).collect(),
            ..JsonLog::default()
        },
    );
    (bytes, decisions)
}

fn replay_json(dir: &TempDir, name: &str, bytes: &[u8]) -> Run {
    let f = dir.file(name, bytes);
    run(["replay", f.to_str().unwrap(), "--json"])
}

#[test]
fn per_topic_chunks_overlapping_in_time_replay_as_the_ordered_log() {
    let dir = TempDir::new("layout-topics");
    // 5 000 windows of 8: 40 001 poses, more than the 32 768 events once held.
    let (ordered, decisions) = ordered_log(&episode(41, 5000, 8));
    let all = messages(&ordered);
    let (poses, chunks, logged) = (
        on(&all, "/adp/ee_pose"),
        on(&all, "/adp/actions"),
        on(&all, "/adp/decision"),
    );
    assert_eq!(poses.len() + chunks.len() + logged.len(), all.len());
    // One chunk per topic, the decisions' last: every chunk spans the whole episode.
    let per_topic = relaid(&[poses.clone(), chunks.clone(), logged.clone()], 1 << 30);
    let r = replay_json(&dir, "per-topic.mcap", &per_topic);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines = json_lines(&r.stdout);
    assert_eq!(lines.len(), decisions.len());
    for (l, d) in lines.iter().zip(&decisions) {
        assert_line(l, d);
    }
    assert!(!r.stderr.contains("out of"), "{}", r.stderr);

    // Chunks that start before events already handed out (the poses' second half is
    // stored before the first action chunk): refused, never replayed differently.
    let half = poses.len() / 2;
    let late = relaid(
        &[
            poses[..half].to_vec(),
            poses[half..].to_vec(),
            chunks.clone(),
        ],
        1 << 30,
    );
    let r = replay_json(&dir, "late.mcap", &late);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("cannot be replayed in log-time order"),
        "{}",
        r.stderr
    );
    // Held within a budget too small for it: refused as well, saying so.
    let f = dir.file("small.mcap", &per_topic);
    let r = run(["replay", f.to_str().unwrap(), "--max-memory", "1"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("memory budget of 1 MiB"), "{}", r.stderr);
}

#[test]
fn decisions_stored_after_everything_pair_by_window_number() {
    let dir = TempDir::new("layout-decisions");
    // More windows than the audit once held unmatched (65 536).
    let (ordered, decisions) = ordered_log(&episode(42, 66_000, 2));
    let all = messages(&ordered);
    let inputs: Vec<_> = all
        .iter()
        .filter(|m| m.channel.topic != "/adp/decision")
        .collect();
    let logged = on(&all, "/adp/decision");
    // Inputs in small time-ordered chunks, then one chunk of every decision.
    let bytes = relaid(&[inputs, logged], 64 << 10);
    let f = dir.file("late-decisions.mcap", &bytes);
    let report = dir.path("report.jsonl");
    let r = run([
        "replay",
        f.to_str().unwrap(),
        "--json",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rows = json_lines(&std::fs::read_to_string(&report).unwrap());
    assert_eq!(rows[0]["mismatches"], 0, "{}", rows[0]);
    assert_eq!(rows[0]["compared"], decisions.len() as u64, "{}", rows[0]);
    assert_eq!(rows[0]["audit"], "agrees");
}
