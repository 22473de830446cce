//! Bad input end to end: the MCAP conformance files (third-party, beside the repository:
//! the stored upstream files, and every variant rebuilt from its record list, the `pad`
//! ones without a stored file too; skipped without them), logs cut at many offsets, and
//! garbage. Never a panic or a hang; exit codes as documented (0, 2 or 3; never 1 from
//! damage alone).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Cursor;

use adp_core::GateConfig;
use adp_testkit::rebuild;
use common::*;
use serde_json::Value;

/// A failed replay says why in one line on stderr, and nothing on stdout.
fn assert_one_line_reason(r: &Run, name: &str) {
    assert_eq!(r.code, 2, "{name}: {}{}", r.stdout, r.stderr);
    assert!(r.stdout.is_empty(), "{name}: {}", r.stdout);
    assert_eq!(r.stderr.lines().count(), 1, "{name}: {}", r.stderr);
    assert!(r.stderr.starts_with("Error: "), "{name}: {}", r.stderr);
}

#[test]
fn stored_conformance_files_exit_2_with_one_line() {
    let Some(files) = conformance_files() else {
        return;
    };
    assert!(files.len() >= 208, "{} stored files", files.len());
    for f in &files {
        let r = run(["replay", f.to_str().unwrap()]);
        // None holds robot actions: nothing to replay.
        assert_one_line_reason(&r, &f.display().to_string());
    }
    eprintln!("{} stored conformance files", files.len());
}

#[test]
fn rebuilt_conformance_files_exit_2_with_one_line() {
    let dir = TempDir::new("conformance");
    let Some(specs) = adp_testkit::conformance_files("json") else {
        return;
    };
    let mut inspected = 0;
    for spec_path in &specs {
        let name = spec_path.file_name().unwrap().to_string_lossy().to_string();
        let spec: Value = serde_json::from_slice(&std::fs::read(spec_path).unwrap()).unwrap();
        let file = dir.file(&name.replace(".json", ".mcap"), &rebuild(&spec));
        let r = run(["replay", file.to_str().unwrap()]);
        assert_one_line_reason(&r, &name);
        assert!(
            r.stderr.contains("nothing to replay"),
            "{name}: {}",
            r.stderr
        );
        // Those with a channel name it and say why it is not used.
        if name.starts_with("OneMessage") || name.starts_with("TenMessages") {
            let r = run(["inspect", file.to_str().unwrap()]);
            assert_eq!(r.code, 0, "{name}: {}", r.stderr);
            assert!(r.stdout.contains("example"), "{name}: {}", r.stdout);
            assert!(r.stdout.contains("not used: "), "{name}: {}", r.stdout);
            assert!(
                r.stdout.contains("nothing to replay"),
                "{name}: {}",
                r.stdout
            );
            inspected += 1;
        }
    }
    eprintln!(
        "{} rebuilt conformance files, {inspected} inspected",
        specs.len()
    );
}

/// The decisions of a `--json` run.
fn decisions_of(r: &Run) -> Vec<Value> {
    json_lines(&r.stdout)
}

fn check_cuts(name: &str, bytes: &[u8], args: &[&str], offsets: &[usize]) {
    let dir = TempDir::new(name);
    let full = dir.file("full.mcap", bytes);
    let mut full_args = vec!["replay", full.to_str().unwrap(), "--json"];
    full_args.extend_from_slice(args);
    let whole = run(&full_args);
    assert_eq!(whole.code, 0, "{name}: {}", whole.stderr);
    let whole = decisions_of(&whole);
    let (mut ok, mut damaged, mut nothing) = (0, 0, 0);
    for &cut in offsets {
        let f = dir.file(&format!("cut{cut}.mcap"), &bytes[..cut]);
        let mut a = vec!["replay", f.to_str().unwrap(), "--json"];
        a.extend_from_slice(args);
        let r = run(&a);
        match r.code {
            0 | 3 => {
                // What was intact replays as the whole log did, up to where it ended.
                let got = decisions_of(&r);
                assert!(got.len() <= whole.len(), "{name} cut at {cut}");
                assert_eq!(got[..], whole[..got.len()], "{name} cut at {cut}");
                if r.code == 3 {
                    damaged += 1;
                    assert!(
                        r.stderr.contains("data ended at byte"),
                        "{name} cut at {cut}: {}",
                        r.stderr
                    );
                } else {
                    ok += 1;
                    assert_eq!(got.len(), whole.len(), "{name} cut at {cut}");
                }
            }
            2 => {
                nothing += 1;
                assert!(r.stdout.is_empty(), "{name} cut at {cut}: {}", r.stdout);
                assert!(r.stderr.starts_with("Error: "), "{name} cut at {cut}");
            }
            other => panic!(
                "{name} cut at {cut}: exit {other}\n{}\n{}",
                r.stdout, r.stderr
            ),
        }
        // The table and inspect cope too.
        let mut t = vec!["replay", f.to_str().unwrap()];
        t.extend_from_slice(args);
        assert_eq!(run(&t).code, r.code, "{name} cut at {cut}");
        let i = run(["inspect", f.to_str().unwrap()]);
        assert!(
            matches!(i.code, 0 | 2 | 3),
            "{name} cut at {cut}: {}",
            i.stderr
        );
    }
    assert!(
        damaged > 0 && nothing > 0,
        "{name}: {ok} {damaged} {nothing}"
    );
    eprintln!(
        "{name}: {} cuts: {ok} whole, {damaged} damaged, {nothing} nothing",
        offsets.len()
    );
}

fn offsets(len: usize, n: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (0..n).map(|i| i * len / n).collect();
    // The very ends: magic, header, last bytes.
    v.extend([1, 7, 8, 9, 20, len - 1, len - 8, len - 9]);
    v.sort_unstable();
    v.dedup();
    v
}

#[test]
fn json_log_cut_anywhere() {
    let e = episode(40, 30, 8);
    let decisions = observed_decisions(&e, GateConfig::preset("official").unwrap())
        .iter()
        .map(adp_log::LoggedDecision::from)
        .collect();
    let bytes = json_log(
        &e,
        &JsonLog {
            decisions,
            chunk_size: Some(2048),
            ..JsonLog::default()
        },
    );
    check_cuts("cut-json", &bytes, &[], &offsets(bytes.len(), 60));
}

#[test]
fn cdr_log_cut_anywhere() {
    let e = episode(41, 30, 8);
    let bytes = cdr_log(&e);
    check_cuts(
        "cut-cdr",
        &bytes,
        &["--preset", "paper"],
        &offsets(bytes.len(), 40),
    );
}

#[test]
fn unfinished_log_replays_what_it_holds() {
    // A writer that crashed: chunks flushed, no summary, no footer.
    let e = episode(42, 10, 8);
    let mut w = adp_log::EpisodeWriter::new(Cursor::new(Vec::new())).unwrap();
    w.write_pose(e.pose_times[0], e.poses[0].0, None).unwrap();
    for (i, chunk) in e.chunks.iter().enumerate() {
        w.write_chunk(e.chunk_times[i], chunk).unwrap();
        for k in 1..=e.omega {
            let j = i * e.omega + k;
            w.write_pose(e.pose_times[j], e.poses[j].0, None).unwrap();
        }
        w.flush().unwrap();
    }
    // Take the bytes as they were after the last flush: the writer never finishes.
    let bytes = {
        let full = w.finish().unwrap().into_inner();
        let (_, report) = {
            let mut r =
                adp_log::EventReader::new(full.as_slice(), &adp_log::ReadOptions::default())
                    .unwrap();
            let n = r.by_ref().count();
            (n, r.report())
        };
        assert!(report.ending.unwrap().is_complete());
        // The data section ends where the DataEnd record starts (opcode 0x0F).
        let end = data_end_offset(&full);
        full[..end].to_vec()
    };
    let dir = TempDir::new("unfinished");
    let f = dir.file("crashed.mcap", &bytes);
    let r = run(["replay", f.to_str().unwrap()]);
    assert_eq!(r.code, 3, "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("10 decided"), "{}", r.stdout);
    assert!(r.stderr.contains("was not closed"), "{}", r.stderr);
}

/// Offset of the DataEnd record: walk the top-level records from the start.
fn data_end_offset(b: &[u8]) -> usize {
    let mut at = 8;
    while at + 9 <= b.len() {
        let op = b[at];
        let len = u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap()) as usize;
        if op == 0x0F {
            return at;
        }
        at += 9 + len;
    }
    panic!("no DataEnd record");
}

#[test]
fn garbage_and_empty_files() {
    let dir = TempDir::new("garbage");
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("empty.mcap", Vec::new()),
        ("text.mcap", b"hello, world\n".to_vec()),
        ("magic-only.mcap", b"\x89MCAP0\r\n".to_vec()),
        (
            "lfs.mcap",
            b"version https://git-lfs.github.com/spec/v1\noid sha256:00\nsize 5\n".to_vec(),
        ),
        ("noise.mcap", {
            let mut rng = Rng::new(9);
            let mut v = b"\x89MCAP0\r\n".to_vec();
            v.extend((0..4096).map(|_| (rng.signed() * 127.0 + 128.0) as u8));
            v
        }),
    ];
    for (name, bytes) in cases {
        let f = dir.file(name, &bytes);
        let r = run(["replay", f.to_str().unwrap()]);
        assert_one_line_reason(&r, name);
        let r = run(["replay", f.to_str().unwrap(), "--json"]);
        assert_one_line_reason(&r, name);
    }
    let r = run(["replay", dir.path("lfs.mcap").to_str().unwrap()]);
    assert!(r.stderr.contains("Git LFS"), "{}", r.stderr);
}
