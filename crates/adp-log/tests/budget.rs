//! The reader's byte budget (`ReadOptions::max_memory`): events waiting to be put in
//! log-time order, schemas and channels are counted in bytes, and a log that would hold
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

#[test]
fn the_copys_messages_waiting_for_order_are_bounded_by_bytes() {
    // The `--write` copy holds raw messages for reordering, as the reader holds events:
    // the same far-future chunks go over a 4 MiB budget with an error naming the message
    // (nothing half-written is returned), and copy whole within one that holds them.
    let bytes = far_future_chunks(200, 2000);
    let copy = |mib: usize| {
        let options = adp_log::CopyOptions {
            read: budget(mib),
            ..adp_log::CopyOptions::default()
        };
        adp_log::copy_with_decisions(
            std::io::Cursor::new(&bytes),
            std::io::Cursor::new(Vec::new()),
            Vec::new(),
            &options,
        )
    };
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
