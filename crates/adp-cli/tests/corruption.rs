//! The corruption suite: a valid log with run-time decisions, damaged as logs get damaged
//! (bytes flipped, a chunk cut out, the summary section removed), replayed end to end.
//! Never a panic or a hang; a damaged file replays what is intact (exit 3, or 1 when the
//! damage hides logged decisions from the audit) and says at which byte the data ended,
//! or exits 2 with a one-line reason. Cuts at many offsets are in `robustness.rs`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use adp_core::GateConfig;
use adp_log::LoggedDecision;
use common::*;

const MAGIC: usize = 8;
const OP_CHUNK: u8 = 0x06;
const OP_MESSAGE_INDEX: u8 = 0x07;
const OP_DATA_END: u8 = 0x0F;

/// `(opcode, start, end)` of each top-level record after the magic.
fn records(bytes: &[u8]) -> Vec<(u8, usize, usize)> {
    let mut out = Vec::new();
    let mut at = MAGIC;
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        let end = at + 9 + len;
        if end > bytes.len() {
            break;
        }
        out.push((op, at, end));
        at = end;
        if op == 0x02 {
            break; // footer
        }
    }
    out
}

fn valid_log() -> (Vec<u8>, usize) {
    let e = episode(21, 40, 8);
    let decisions = observed_decisions(&e, GateConfig::preset("official").unwrap());
    let opts = JsonLog {
        decisions: decisions.iter().map(LoggedDecision::from).collect(),
        chunk_size: Some(4096),
        ..JsonLog::default()
    };
    (json_log(&e, &opts), decisions.len())
}

fn replay(dir: &TempDir, name: &str, bytes: &[u8]) -> Run {
    let f = dir.file(name, bytes);
    run(["replay", f.to_str().unwrap(), "--json"])
}

fn decisions(r: &Run) -> Vec<serde_json::Value> {
    json_lines(&r.stdout)
}

/// The message end time of each Chunk record, with its byte range.
fn chunk_ends(bytes: &[u8]) -> Vec<(usize, usize, u64)> {
    records(bytes)
        .into_iter()
        .filter(|r| r.0 == OP_CHUNK)
        .map(|(_, start, end)| {
            // Chunk: opcode, length, message_start_time, message_end_time, …
            let at = start + 9 + 8;
            (
                start,
                end,
                u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()),
            )
        })
        .collect()
}

/// Where a chunk's records (compressed, under its CRC) lie inside the Chunk record.
fn chunk_payload(bytes: &[u8], start: usize) -> usize {
    // opcode, length, start time, end time, uncompressed size, CRC, compression string.
    let at = start + 9 + 8 + 8 + 8 + 4;
    let name = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
    at + 4 + name + 8
}

/// For each flip: the replay's decisions that depend only on data before the damaged
/// record are the intact run's, line for line. A decision for window `k` is made when
/// chunk `k`'s message closes window `k − 1`, so it is safe when that message lies in a
/// chunk that ends before the flip. A flip in a chunk's compressed records (under its CRC)
/// must be seen: the run says the file is damaged (exit 1 or 3, or 2 with nothing intact
/// before it); a flip elsewhere may go unseen only if the decisions are all the intact
/// ones.
#[test]
fn flipped_bytes_never_panic_and_keep_what_is_intact() {
    let (bytes, n) = valid_log();
    let dir = TempDir::new("flips");
    let intact = dir.file("whole.mcap", &bytes);
    let whole = run(["replay", intact.to_str().unwrap(), "--json"]);
    assert_eq!(whole.code, 0, "{}", whole.stderr);
    let whole = decisions(&whole);
    assert_eq!(whole.len(), n);
    let (events, _) = adp_log::read_events(&intact, &adp_log::ReadOptions::default()).unwrap();
    // The log time of chunk k's message, k from 1.
    let chunk_times: Vec<u64> = events
        .iter()
        .filter_map(|e| match e {
            adp_log::Event::Chunk(c) => Some(c.log_time),
            _ => None,
        })
        .collect();
    let chunks = chunk_ends(&bytes);
    assert!(chunks.len() >= 6, "{} chunks", chunks.len());
    let mut rng = Rng::new(99);
    let (mut seen, mut in_payload, mut compared) = (0, 0, 0);
    for i in 0..120 {
        let mut damaged = bytes.clone();
        let at = MAGIC + rng.below(bytes.len() - MAGIC);
        damaged[at] ^= 1 << (i % 8);
        let r = replay(&dir, "flipped.mcap", &damaged);
        assert!(
            matches!(r.code, 0..=3),
            "flip at {at}: exit {}\n{}",
            r.code,
            r.stderr
        );
        match r.code {
            2 => assert!(
                r.stderr.starts_with("Error: "),
                "flip at {at}: {}",
                r.stderr
            ),
            1 | 3 => assert!(r.stderr.contains("byte"), "flip at {at}: {}", r.stderr),
            _ => {}
        }
        seen += usize::from(r.code != 0);
        let got = decisions(&r);
        if r.code == 0 {
            // Unseen damage (the summary, a message index, a chunk's time range):
            // nothing may have changed.
            assert_eq!(got, whole, "flip at {at}");
        }
        let hit = chunks
            .iter()
            .find(|(start, end, _)| (*start..*end).contains(&at));
        if let Some(&(start, _, _)) = hit {
            if at >= chunk_payload(&bytes, start) {
                in_payload += 1;
                assert_ne!(r.code, 0, "flip at {at}, inside a chunk's records, unseen");
            }
        }
        // Everything in the chunks that end before the flip is intact.
        let intact_until = chunks
            .iter()
            .take_while(|(_, end, _)| *end <= at)
            .last()
            .map_or(0, |c| c.2);
        let safe = whole
            .iter()
            .take_while(|d| {
                let k = d["window"].as_u64().unwrap() as usize;
                chunk_times.get(k - 1).is_some_and(|&t| t <= intact_until)
            })
            .count();
        compared += safe;
        assert!(
            got.len() >= safe,
            "flip at {at}: {} of {safe} safe decisions",
            got.len()
        );
        assert_eq!(got[..safe], whole[..safe], "flip at {at}");
    }
    // The flips reach the data: most land in chunks' records, and damage is seen.
    assert!(
        in_payload >= 60,
        "{in_payload} of 120 flips in chunk records"
    );
    assert!(seen >= in_payload, "{seen} runs saw damage");
    assert!(compared >= 120 * n / 4, "{compared} decisions compared");
}

#[test]
fn a_chunk_cut_out_is_skipped_and_the_audit_says_so() {
    let (bytes, n) = valid_log();
    let recs = records(&bytes);
    let chunks: Vec<_> = recs.iter().filter(|r| r.0 == OP_CHUNK).collect();
    assert!(chunks.len() >= 6, "{} chunks", chunks.len());
    let (_, start, end) = *chunks[chunks.len() / 2];
    // Cut the chunk and the message indexes that follow it.
    let mut cut_end = end;
    for r in recs.iter().filter(|r| r.1 >= end) {
        if r.0 != OP_MESSAGE_INDEX {
            break;
        }
        cut_end = r.2;
    }
    let mut damaged = bytes[..start].to_vec();
    damaged.extend_from_slice(&bytes[cut_end..]);
    let dir = TempDir::new("cut-chunk");
    let r = replay(&dir, "cut.mcap", &damaged);
    // The poses and decisions of the cut chunk are gone: windows are missing from the
    // replay, so the audit reports the gap (1) or the file reads as damaged (3).
    assert!(matches!(r.code, 1 | 3), "exit {}: {}", r.code, r.stderr);
    let got = decisions(&r);
    assert!(!got.is_empty() && got.len() < n, "{} of {n}", got.len());
}

#[test]
fn a_log_without_its_summary_replays_every_window() {
    let (bytes, n) = valid_log();
    let recs = records(&bytes);
    let data_end = recs
        .iter()
        .find(|r| r.0 == OP_DATA_END)
        .expect("a DataEnd record");
    let dir = TempDir::new("no-summary");
    // Everything up to and including DataEnd: no summary, no footer, no closing magic.
    let r = replay(&dir, "no-summary.mcap", &bytes[..data_end.2]);
    assert!(matches!(r.code, 0 | 3), "exit {}: {}", r.code, r.stderr);
    assert_eq!(decisions(&r).len(), n, "{}", r.stderr);
    assert!(r.stderr.contains("all agree"), "{}", r.stderr);
    // Up to the last chunk's message indexes only (a recorder that died before DataEnd).
    let last_data = recs
        .iter()
        .rev()
        .find(|r| r.0 == OP_CHUNK || r.0 == OP_MESSAGE_INDEX)
        .unwrap();
    let r = replay(&dir, "unfinished.mcap", &bytes[..last_data.2]);
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert_eq!(decisions(&r).len(), n, "{}", r.stderr);
    assert!(r.stderr.contains("byte"), "{}", r.stderr);
}

/// A log with nothing intact to replay, because its first (or only) chunk was cut or
/// skipped, is a damaged file (exit 3), not a failed one: stderr and its report row say
/// where the data ended.
#[test]
fn a_log_cut_inside_its_first_chunk_says_where_the_data_ended() {
    let dir = TempDir::new("first-chunk");
    let e = episode(4, 30, 8);
    // One chunk holds everything (1 MiB chunks), so no message survives a cut inside it.
    let bytes = json_log(&e, &JsonLog::default());
    let (_, start, end) = records(&bytes)
        .into_iter()
        .find(|r| r.0 == OP_CHUNK)
        .unwrap();
    let mut flipped = bytes.clone();
    flipped[end - 20] ^= 0xff; // its only chunk fails its CRC and is skipped
    let cases = [
        ("cut-early", bytes[..start + 40].to_vec()),
        ("cut-late", bytes[..end - 7].to_vec()),
        ("skipped", flipped),
    ];
    for (name, bytes) in cases {
        let f = dir.file(&format!("{name}.mcap"), &bytes);
        let report = dir.path(&format!("{name}.jsonl"));
        let r = run([
            "replay",
            f.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ]);
        assert_eq!(r.code, 3, "{name}: {}", r.stderr);
        let rows = json_lines(&std::fs::read_to_string(&report).unwrap());
        assert_eq!(rows[0]["outcome"], "damaged", "{name}: {}", rows[0]);
        assert_eq!(rows[0]["exit_code"], 3, "{name}");
        assert_eq!(rows[0]["ending"], "damaged", "{name}");
        let damage = rows[0]["damage"].as_str().unwrap_or_default();
        assert!(damage.contains(" at byte "), "{name}: {}", rows[0]);
        assert!(r.stderr.contains(damage), "{name}: {}", r.stderr);
        // With another, intact, file beside it: the table counts it damaged.
        let good = dir.file(
            "good.mcap",
            &json_log(&episode(5, 6, 8), &JsonLog::default()),
        );
        let r = run([
            "replay",
            f.to_str().unwrap(),
            good.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ]);
        assert_eq!(r.code, 3, "{name}: {}", r.stderr);
        let rows = json_lines(&std::fs::read_to_string(&report).unwrap());
        assert_eq!(rows[0]["outcome"], "damaged", "{name}: {}", rows[0]);
        assert_eq!(rows[1]["outcome"], "success", "{name}");
    }
}

/// A log whose file goes on in zero bytes after its data (a preallocated or zero-filled
/// file): the data ends where the zeros start, said at that byte, and the zeros are not
/// read through.
#[test]
fn a_zero_tail_ends_the_data_where_the_zeros_start() {
    let dir = TempDir::new("zero-tail");
    let (bytes, n) = valid_log();
    let data_end = records(&bytes)
        .into_iter()
        .find(|r| r.0 == OP_DATA_END)
        .unwrap()
        .1;
    for (name, tail) in [("short", 4096), ("long", 16 << 20)] {
        let mut b = bytes[..data_end].to_vec();
        b.resize(data_end + tail, 0);
        let f = dir.file(&format!("{name}.mcap"), &b);
        let report = dir.path(&format!("{name}.jsonl"));
        let r = run([
            "replay",
            f.to_str().unwrap(),
            "--json",
            "--report",
            report.to_str().unwrap(),
        ]);
        assert_eq!(r.code, 3, "{name}: {}", r.stderr);
        assert_eq!(decisions(&r).len(), n, "{name}: every window replayed");
        let at = format!("data ended at byte {data_end}: zero bytes");
        assert!(r.stderr.contains(&at), "{name}: {}", r.stderr);
        let row = &json_lines(&std::fs::read_to_string(&report).unwrap())[0];
        assert_eq!(row["ending"], "damaged", "{name}");
        // The reader stops at the zeros: at most one read beyond them.
        let read = row["bytes_read"].as_u64().unwrap();
        assert!(
            read <= (data_end + (1 << 20)) as u64,
            "{name}: {read} bytes read"
        );
    }
}
