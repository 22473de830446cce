//! Crash-safe logging: a writer killed with SIGKILL mid-episode leaves a file from which
//! every window up to the last `flush()` is recovered, and replays to the same decisions
//! as the uninterrupted episode.
//!
//! The writer is this test binary itself, re-run as a child process (`crash_child`
//! below, active only when `ADP_CRASH_CHILD` names the output file).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use adp::core::config::Source;
use adp::core::{Decision, Gate};
use adp::log::{EpisodeWriter, EventReader, Input, ReadOptions};
use adp_replay::engine::Engine;
use adp_testkit::synthetic::pick_and_place;

/// Child: writes the synthetic episode window by window, flushing after each and
/// printing `flushed <window>`; then sleeps so that the parent can kill it mid-way.
#[test]
fn crash_child() {
    let Ok(path) = std::env::var("ADP_CRASH_CHILD") else {
        return;
    };
    let episode = pick_and_place(7);
    let mut w = EpisodeWriter::create(&path).unwrap();
    let mut t = 1_000;
    w.write_pose(
        t,
        episode.poses[0].position,
        Some(episode.poses[0].orientation),
    )
    .unwrap();
    for (i, chunk) in episode.chunks.iter().enumerate() {
        t += 1_000;
        w.write_chunk_flat(t, chunk).unwrap();
        for p in &episode.poses[i * episode.omega + 1..=(i + 1) * episode.omega] {
            t += 1_000;
            w.write_pose(t, p.position, Some(p.orientation)).unwrap();
        }
        // Unflushed data after window 20: written to the buffer, never flushed.
        if i < 20 {
            w.flush().unwrap();
            println!("flushed {}", i + 1);
        }
    }
    println!("done");
    std::thread::sleep(std::time::Duration::from_secs(60));
}

/// Replays the bytes through replay's gate loop (the windower feeding the gate).
fn replay(bytes: &[u8]) -> (Vec<Decision>, bool) {
    let mut reader = EventReader::new(bytes, &ReadOptions::default()).unwrap();
    let gate = Gate::preset("official").unwrap();
    let mut engine = Engine::new(gate, Source::Observed, None);
    let mut out = Vec::new();
    for event in reader.by_ref() {
        if let Some(input) = Input::of(&event) {
            out.extend(engine.push(input).unwrap().map(|r| r.decision));
        }
    }
    out.extend(engine.finish().unwrap().map(|r| r.decision));
    let complete = reader.report().ending.is_some_and(|e| e.is_complete());
    (out, complete)
}

#[test]
fn a_killed_writer_loses_nothing_it_flushed() {
    let dir = std::env::temp_dir().join(format!("adp-crash-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("killed.mcap");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "crash_child", "--nocapture", "--test-threads=1"])
        .env("ADP_CRASH_CHILD", &path)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    let mut flushed = 0;
    for line in stdout.lines() {
        let line = line.unwrap();
        if let Some(n) = line.strip_prefix("flushed ") {
            flushed = n.trim().parse().unwrap();
        }
        if line.starts_with("done") {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL on Unix: no destructor, no finish()
    child.wait().unwrap();
    assert_eq!(flushed, 20);

    let bytes = std::fs::read(&path).unwrap();
    let (recovered, complete) = replay(&bytes);
    assert!(!complete, "a killed writer leaves no footer");
    // Window 20's last pose was flushed, so windows 1..=19 are closed by their successors
    // and window 20 closes with its ω poses: every flushed window is recovered.
    // Nothing after the last flush reached the file (the open MCAP chunk lives in memory).
    assert_eq!(recovered.len(), 20, "recovered windows");

    // The same decisions as the uninterrupted episode, window by window.
    let episode = pick_and_place(7);
    let mut gate = Gate::preset("official").unwrap();
    gate.observe(
        episode.poses[0].position,
        Some(episode.poses[0].orientation),
    )
    .unwrap();
    for (i, d) in recovered.iter().enumerate() {
        for p in &episode.poses[i * episode.omega + 1..=(i + 1) * episode.omega] {
            gate.observe(p.position, Some(p.orientation)).unwrap();
        }
        assert_eq!(*d, gate.close_window(), "window {}", i + 1);
    }
    std::fs::remove_dir_all(&dir).ok();
}
