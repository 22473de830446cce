//! Terminal safety: topic names and metadata from a log reach people's outputs (the
//! table, the summaries, `inspect`, stderr) with their control characters escaped, so
//! a log cannot clear the screen, retitle the terminal or fake a row; JSON Lines, CSV and
//! the report carry them exactly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Cursor;
use std::sync::Arc;

use adp_core::GateConfig;
use adp_log::LoggedDecision;
use common::*;

const TASK: &str = "pick\x1b[2J\x1b[H\rFAKE task\nFAKE row";
const PRESET: &str = "official\x1b]0;pwned\x07\u{202e}";

/// The episode's log with hostile metadata and every topic renamed with `suffix`.
fn hostile_log(suffix: &str, mismatch: bool) -> Vec<u8> {
    let e = episode(51, 12, 8);
    let mut decisions: Vec<LoggedDecision> =
        observed_decisions(&e, GateConfig::preset("official").unwrap())
            .iter()
            .map(LoggedDecision::from)
            .collect();
    if mismatch {
        decisions[5].delta = decisions[5].delta.map(|d| d + 1.0);
    }
    let json = json_log(
        &e,
        &JsonLog {
            decisions,
            metadata: vec![
                ("task".into(), TASK.into()),
                ("preset".into(), PRESET.into()),
            ],
            ..JsonLog::default()
        },
    );
    let mut w = mcap::WriteOptions::new()
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let mut channels = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&json).unwrap() {
        let mut m = m.unwrap();
        let c = channels.entry(m.channel.id).or_insert_with(|| {
            Arc::new(mcap::Channel {
                topic: format!("{}{suffix}", m.channel.topic),
                ..(*m.channel).clone()
            })
        });
        m.channel = Arc::clone(c);
        w.write(&m).unwrap();
    }
    for r in mcap::read::LinearReader::new(&json).unwrap() {
        if let mcap::records::Record::Metadata(meta) = r.unwrap() {
            w.write_metadata(&meta).unwrap();
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// No raw control character but line breaks, and no line a log wrote.
fn assert_safe(what: &str, text: &str) {
    let bad: Vec<char> = text
        .chars()
        .filter(|&c| (c.is_control() && c != '\n') || c == '\u{202e}')
        .collect();
    assert!(bad.is_empty(), "{what}: {bad:?} in\n{text}");
    assert!(
        !text.lines().any(|l| l.starts_with("FAKE")),
        "{what}: a log's line in\n{text}"
    );
}

#[test]
fn names_and_metadata_are_escaped_for_people_and_exact_for_programs() {
    let dir = TempDir::new("terminal");
    let suffix = "\x1b[31m\r\nFAKE topic";
    let f = dir.file("hostile.mcap", &hostile_log(suffix, true));
    let other = dir.file("other.mcap", &hostile_log("\u{9b}2J", false));
    let (f, other) = (f.to_str().unwrap(), other.to_str().unwrap());
    let report = dir.path("report.jsonl");
    let report_s = report.to_str().unwrap();
    for args in [
        vec!["inspect", f],
        vec!["replay", f],
        vec!["replay", f, "--json"],
        vec!["replay", f, "--csv", "--report", report_s],
        vec!["replay", f, other],
        vec!["replay", f, other, "--json", "--strict"],
    ] {
        let r = run(&args);
        assert_ne!(r.code, 2, "{args:?}: {}", r.stderr);
        assert_safe(&format!("{args:?} stderr"), &r.stderr);
        if !args.contains(&"--json") && !args.contains(&"--csv") {
            assert_safe(&format!("{args:?} stdout"), &r.stdout);
        }
    }
    // Shown escaped, so still there to read.
    let r = run(["inspect", f]);
    assert!(
        r.stdout.contains("\\x1b[31m\\r\\nFAKE topic"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("task=pick\\x1b[2J"), "{}", r.stdout);
    // Exact where programs read: the report's task, JSON Lines' values.
    let rows = json_lines(&std::fs::read_to_string(&report).unwrap());
    assert_eq!(rows[0]["task"], TASK);
    let r = run(["inspect", f, "--json"]);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    let topics: Vec<&str> = v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    assert!(
        topics.contains(&format!("/adp/actions{suffix}").as_str()),
        "{topics:?}"
    );
}

#[test]
fn argument_errors_carry_no_control_characters() {
    // clap quotes the value it refuses; adp-cli escapes it as everything else it prints.
    for args in [
        &[
            "replay",
            "x.mcap",
            "--mode",
            "x\u{1b}]0;OWNED\u{7}\u{1b}[2J\r",
        ][..],
        &["replay", "x.mcap", "--format", "\u{9b}2J\rtable"][..],
        &["replay", "x.mcap", "--bogus\u{1b}[2J"][..],
    ] {
        let r = run(args);
        assert_eq!(r.code, 2, "{args:?}");
        assert!(r.stderr.starts_with("error:"), "{}", r.stderr);
        let raw = |c: char| c.is_control() && c != '\n';
        assert!(!r.stderr.chars().any(raw), "{:?}", r.stderr);
    }
}

#[test]
fn argument_errors_on_a_terminal_carry_no_escape_sequences() {
    // On a terminal clap colours its errors and wrote the refused value raw (an OSC that
    // retitles the terminal); run under `script`, which gives adp-cli a pseudo-terminal.
    let Ok(script) = which("script") else {
        eprintln!("skipped: no `script` to run adp-cli on a pseudo-terminal");
        return;
    };
    let command = format!(
        "{} replay x.mcap --mode 'x\u{1b}]0;OWNED\u{7}'",
        env!("CARGO_BIN_EXE_adp-cli")
    );
    let out = std::process::Command::new(script)
        .args(["-qec", &command, "/dev/null"])
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("invalid value"), "{text:?}");
    assert!(
        !text.contains('\u{1b}') && !text.contains('\u{7}'),
        "{text:?}"
    );
}

/// The path of `program` on `PATH`.
fn which(program: &str) -> Result<std::path::PathBuf, ()> {
    let path = std::env::var_os("PATH").ok_or(())?;
    std::env::split_paths(&path)
        .map(|d| d.join(program))
        .find(|p| p.is_file())
        .ok_or(())
}
