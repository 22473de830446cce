//! The reader's byte budget (`ReadOptions::max_memory`): events waiting to be put in
//! log-time order, schemas, channels and the adp metadata are counted in bytes, and a log that would hold
//! more stops the reader with a message naming the record that went over, never an
//! abort on a failed allocation. Real MCAP files, written through the mcap crate with
//! compressed chunks (so each is small on disk and large in memory).
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;

use adp_log::{DEFAULT_MAX_MEMORY, EventReader, ReadOptions};
use common::{build_mcap, channel, message};

const MIB: usize = 1 << 20;

fn budget(mib: usize) -> ReadOptions {
    ReadOptions {
        max_memory: mib * MIB,
        ..ReadOptions::default()
    }
}

/// Reads to the end; the events read and what went over the budget.
fn read(bytes: &[u8], opts: &ReadOptions) -> (usize, Option<String>) {
    let mut r = EventReader::new(bytes, opts).unwrap();
    let n = r.by_ref().count();
    (n, r.over_budget().map(str::to_string))
}

/// An action chunk of `n` actions as the project's JSON.
fn big_chunk(index: usize, n: usize) -> Vec<u8> {
    let row = "[0.001,0,0,0,0,0,1]";
    let rows = vec![row; n].join(",");
    format!(r#"{{"index":{index},"omega":{n},"actions":[{rows}]}}"#).into_bytes()
}

/// Chunks each starting at its own time with a small action chunk and holding a large one
/// far in the future: the large ones must wait for every later chunk (one of them could
/// start before them), so all of them wait.
fn far_future_chunks(count: usize, actions: usize) -> Vec<u8> {
    build_mcap(Some(mcap::Compression::Zstd), Some(1 << 30), |w| {
        let a = channel(
            w,
            "/adp/actions",
            "adp.ActionChunk",
            "jsonschema",
            "{}",
            "json",
        );
        for i in 0..count {
            message(w, a, i as u64, &big_chunk(2 * i + 1, 1));
            message(
                w,
                a,
                u64::MAX / 2 + i as u64,
                &big_chunk(2 * i + 2, actions),
            );
            w.flush().unwrap(); // one chunk each
        }
    })
}

#[test]
fn events_waiting_for_order_are_bounded_by_bytes() {
    // 200 chunks of 2 000 actions: about 22 MiB of actions waiting, over a 4 MiB budget.
    let bytes = far_future_chunks(200, 2000);
    let (n, over) = read(&bytes, &budget(4));
    let over = over.expect("over the budget");
    assert!(over.contains("action chunk of 2000 actions"), "{over}");
    assert!(over.contains("memory budget of 4 MiB"), "{over}");
    assert!(over.contains("--max-memory"), "{over}");
    assert!(n < 200, "the reader stopped: {n} events");
    // The same log fits a budget that holds it, and reads whole.
    let (n, over) = read(&bytes, &budget(64));
    assert_eq!((n, over), (400, None));
}

#[test]
fn schemas_are_bounded_by_bytes() {
    // 400 distinct 64 KiB schemas (25 MiB).
    let bytes = build_mcap(Some(mcap::Compression::Zstd), None, |w| {
        for i in 0..400u32 {
            let mut data = vec![b' '; 64 << 10];
            data[..4].copy_from_slice(&i.to_le_bytes());
            let sid = w.add_schema(&format!("s{i}"), "jsonschema", &data).unwrap();
            w.add_channel(sid, &format!("/t{i}"), "json", &BTreeMap::new())
                .unwrap();
        }
    });
    let (_, over) = read(&bytes, &budget(8));
    let over = over.expect("over the budget");
    assert!(over.starts_with("schema record id "), "{over}");
    assert!(over.contains("65536 bytes"), "{over}");
    let (_, over) = read(&bytes, &budget(64));
    assert_eq!(over, None);
}

#[test]
fn channels_are_bounded_by_bytes() {
    // 300 channels with 64 KiB topic names (about 38 MiB held as read).
    let bytes = build_mcap(Some(mcap::Compression::Lz4), None, |w| {
        for i in 0..300 {
            let topic = format!("/{i:05}{}", "x".repeat(64 << 10));
            w.add_channel(0, &topic, "json", &BTreeMap::new()).unwrap();
        }
    });
    let (_, over) = read(&bytes, &budget(16));
    let over = over.expect("over the budget");
    assert!(over.starts_with("channel record id "), "{over}");
    // The topic is shown short, with its length.
    assert!(over.contains("… (65542 bytes)"), "{over}");
    assert!(over.len() < 600, "{over}");
    // inspect says it as an error.
    let err = adp_log::inspect_reader(bytes.as_slice(), &budget(16)).unwrap_err();
    assert!(err.to_string().starts_with("channel record id "), "{err}");
    assert!(adp_log::inspect_reader(bytes.as_slice(), &budget(128)).is_ok());
}

#[test]
fn the_default_budget_is_256_mib() {
    assert_eq!(DEFAULT_MAX_MEMORY, 256 * MIB);
    assert_eq!(ReadOptions::default().max_memory, DEFAULT_MAX_MEMORY);
}

/// `bytes` copied by `--write`'s copy under a budget of `mib` MiB.
fn copy_under(
    bytes: &[u8],
    mib: usize,
) -> adp_log::Result<(std::io::Cursor<Vec<u8>>, adp_log::CopyReport)> {
    let options = adp_log::CopyOptions {
        read: budget(mib),
        ..adp_log::CopyOptions::default()
    };
    adp_log::copy_with_decisions(
        bytes,
        std::io::Cursor::new(Vec::new()),
        Vec::new(),
        &options,
    )
}

#[test]
fn the_copys_messages_waiting_for_order_are_bounded_by_bytes() {
    // The `--write` copy holds raw messages for reordering, as the reader holds events:
    // the same far-future chunks go over a 4 MiB budget with an error naming the message
    // (nothing half-written is returned), and copy whole within one that holds them.
    let bytes = far_future_chunks(200, 2000);
    let copy = |mib: usize| copy_under(&bytes, mib);
    let e = copy(4)
        .map(|_| ())
        .expect_err("over the budget")
        .to_string();
    assert!(e.contains("copy's memory budget of 4 MiB"), "{e}");
    assert!(e.contains("log time") && e.contains("--max-memory"), "{e}");
    let (out, report) = copy(64).unwrap();
    let copied = read(&out.into_inner(), &ReadOptions::default());
    assert_eq!(copied, (400, None), "{report:?}");
}

/// `count` metadata records named `name`, each of `entries` distinct small entries.
fn metadata_records(name: &str, count: usize, entries: usize) -> Vec<u8> {
    build_mcap(None, None, |w| {
        for r in 0..count {
            let metadata = (0..entries)
                .map(|i| (format!("{r}.{i}"), String::new()))
                .collect();
            w.write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata,
            })
            .unwrap();
        }
    })
}

#[test]
fn the_adp_metadata_is_bounded_by_bytes() {
    // 20 records of 20 000 entries, merged: a few MB on disk, about 55 MB parsed.
    let bytes = metadata_records("adp", 20, 20_000);
    let (_, over) = read(&bytes, &budget(16));
    let over = over.expect("over the budget");
    assert!(
        over.starts_with("the metadata record adp at byte "),
        "{over}"
    );
    assert!(over.contains("memory budget of 16 MiB"), "{over}");
    let (_, over) = read(&bytes, &budget(128));
    assert_eq!(over, None);
    // The copy holds one parsed record at a time: each must fit.
    let copy = |mib: usize| {
        copy_under(&bytes, mib)
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    let e = copy(1).expect_err("one record over the copy's budget");
    assert!(e.contains("the metadata record adp at byte"), "{e}");
    assert!(e.contains("copy's memory budget of 1 MiB"), "{e}");
    assert_eq!(copy(16), Ok(()));
}

#[test]
fn other_metadata_is_named_not_held() {
    // Another tool's metadata: only its name is kept (shown short), its map is not read
    // into memory, so it costs nothing of the budget however large.
    let long = format!("vendor{}", "n".repeat(10_000));
    let bytes = metadata_records(&long, 3, 50_000);
    let (_, report) = common::read(&bytes, &budget(1));
    assert_eq!(
        report.notes.iter().filter(|n| n.contains("budget")).count(),
        0
    );
    assert_eq!(report.other_metadata.len(), 3);
    for name in &report.other_metadata {
        assert!(name.starts_with("vendornnn") && name.len() < 200, "{name}");
        assert!(name.ends_with("(10006 bytes)"), "{name}");
    }
    let (_, over) = read(&bytes, &budget(1));
    assert_eq!(over, None);
}

/// A log of raw records: the magic, a header, then `records` (opcode, body) as given.
fn raw_log(records: &[(u8, Vec<u8>)]) -> Vec<u8> {
    fn string(s: &str) -> Vec<u8> {
        let mut b = (s.len() as u32).to_le_bytes().to_vec();
        b.extend_from_slice(s.as_bytes());
        b
    }
    let mut out = b"\x89MCAP0\r\n".to_vec();
    let mut header = string("");
    header.extend(string("test"));
    for (op, body) in std::iter::once(&(0x01, header)).chain(records) {
        out.push(*op);
        out.extend_from_slice(&(body.len() as u64).to_le_bytes());
        out.extend_from_slice(body);
    }
    out
}

#[test]
fn notes_on_redefined_records_quote_names_short() {
    // Schema id 9 and channel id 9 each redefined 150 times with another 1 MiB name:
    // every note says so with the names cut short, and the notes stay small.
    let string = |s: &str| {
        let mut b = (s.len() as u32).to_le_bytes().to_vec();
        b.extend_from_slice(s.as_bytes());
        b
    };
    let mut records = Vec::new();
    for i in 0..150 {
        let name = format!("{i:03}{}", "s".repeat(1 << 20));
        let mut schema = 9u16.to_le_bytes().to_vec();
        schema.extend(string(&name));
        schema.extend(string("jsonschema"));
        schema.extend(string("{}"));
        records.push((0x03, schema));
        let mut channel = 9u16.to_le_bytes().to_vec();
        channel.extend_from_slice(&9u16.to_le_bytes());
        channel.extend(string(&format!("/{name}")));
        channel.extend(string("json"));
        channel.extend_from_slice(&0u32.to_le_bytes()); // no metadata
        records.push((0x04, channel));
    }
    let bytes = raw_log(&records);
    let (_, report) = common::read(&bytes, &budget(64));
    let twice: Vec<&String> = report
        .notes
        .iter()
        .filter(|n| n.contains("is defined twice differently"))
        .collect();
    assert!(twice.len() >= 90, "{} notes", twice.len());
    assert!(twice.iter().any(|n| n.starts_with("schema id 9")));
    assert!(twice.iter().any(|n| n.starts_with("channel id 9")));
    let total: usize = report.notes.iter().map(String::len).sum();
    assert!(total < 100 * 600, "{total} bytes of notes");
    for n in &twice {
        assert!(n.len() < 600, "{n}");
        assert!(
            n.contains(if n.starts_with("schema") {
                "(1048579 bytes)"
            } else {
                "(1048580 bytes)"
            }),
            "{n}"
        );
    }
}

#[test]
fn undecodable_messages_name_a_long_topic_short() {
    // The actions channel on a 1 MiB topic, and 40 chunks each undecodable for another
    // reason: each cause kept (up to 32 per topic) names the topic short, so the causes
    // cost a few kB, not 32 copies of the topic.
    let topic = format!("/actions{}", "a".repeat(1 << 20));
    let bytes = build_mcap(Some(mcap::Compression::Zstd), None, |w| {
        let a = channel(w, &topic, "adp.ActionChunk", "jsonschema", "{}", "json");
        for k in 0..40u64 {
            let chunk = format!(
                r#"{{"index":{k},"omega":{},"actions":[[0,0,0,0,0,0,1]]}}"#,
                k + 2
            );
            message(w, a, k, chunk.as_bytes());
        }
    });
    let opts = ReadOptions {
        actions_topic: Some(topic.clone()),
        ..budget(64)
    };
    let (_, report) = common::read(&bytes, &opts);
    assert!(
        report.undecodable.len() >= 32,
        "{:?}",
        report.undecodable.len()
    );
    let held: usize = report
        .undecodable
        .iter()
        .map(|u| u.topic.len() + u.cause.len())
        .sum();
    assert!(held < 40 * 600, "{held} bytes");
    assert!(
        report
            .undecodable
            .iter()
            .all(|u| u.topic.ends_with("(1048584 bytes)"))
    );
}

#[test]
fn damage_reasons_quote_a_chunks_compression_short() {
    // 200 chunk records whose compression name is 50 000 bytes: each is damage, said
    // with the name cut short.
    let mut chunk = Vec::new();
    for field in [0u64, 0, 0] {
        chunk.extend_from_slice(&field.to_le_bytes()); // start, end, uncompressed size
    }
    chunk.extend_from_slice(&0u32.to_le_bytes()); // crc
    let name = "\u{1}".repeat(50_000);
    chunk.extend_from_slice(&(name.len() as u32).to_le_bytes());
    chunk.extend_from_slice(name.as_bytes());
    chunk.extend_from_slice(&0u64.to_le_bytes()); // no records
    let records: Vec<(u8, Vec<u8>)> = (0..200).map(|_| (0x06, chunk.clone())).collect();
    let (_, report) = common::read(&raw_log(&records), &budget(64));
    assert_eq!(report.damaged.len(), 200);
    for d in &report.damaged {
        assert!(
            d.reason.contains("is not supported") && d.reason.len() < 1000,
            "{}",
            d.reason.len()
        );
    }
}

#[test]
fn a_record_over_the_record_limit_is_read_once_the_limit_is_raised() {
    // A camera video as a 2 MiB attachment between two chunks of actions. Over a 1 MiB
    // record limit it reads as a damaged length: the chunk before it is read, and the
    // hint names the flag that raises the limit (`--max-memory`, above 256 MiB); under
    // a 4 MiB limit both chunks are read.
    let bytes = build_mcap(None, None, |w| {
        let a = channel(
            w,
            "/adp/actions",
            "adp.ActionChunk",
            "jsonschema",
            "{}",
            "json",
        );
        message(w, a, 1, &big_chunk(1, 8));
        w.flush().unwrap();
        w.attach(&mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: "camera.mp4".into(),
            media_type: "video/mp4".into(),
            data: std::borrow::Cow::Owned(vec![7u8; 2 << 20]),
        })
        .unwrap();
        message(w, a, 2, &big_chunk(2, 8));
    });
    let limit = |mib: usize| ReadOptions {
        max_record_bytes: mib * MIB,
        ..ReadOptions::default()
    };
    let (events, report) = common::read(&bytes, &limit(1));
    assert_eq!(events.len(), 1);
    let ending = format!("{:?}", report.ending);
    assert!(
        ending.contains("raise the limit with --max-memory"),
        "{ending}"
    );
    let (events, _) = common::read(&bytes, &limit(4));
    assert_eq!(events.len(), 2);
}

#[test]
fn an_adp_entry_written_again_is_counted_once() {
    // A logger that writes its task with every window: 20 000 records of one entry hold
    // one entry (3 MB counted before, over a 1 MiB budget).
    let bytes = build_mcap(None, None, |w| {
        for i in 0..20_000 {
            let metadata = [(
                "task".to_string(),
                format!("pick up the red block {}", i % 7),
            )]
            .into_iter()
            .collect();
            w.write_metadata(&mcap::records::Metadata {
                name: "adp".into(),
                metadata,
            })
            .unwrap();
        }
    });
    let (_, report) = common::read(&bytes, &budget(1));
    assert!(
        report.notes.iter().all(|n| !n.contains("budget")),
        "{:?}",
        report.notes
    );
    let (_, over) = read(&bytes, &budget(1));
    assert_eq!(over, None);
    let task = report.metadata.unwrap().entries["task"].clone();
    assert_eq!(
        task,
        format!("pick up the red block {}", 19_999 % 7),
        "the last one written"
    );
}
