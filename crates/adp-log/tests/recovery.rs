//! Damaged, cut and unfinished logs: every intact event comes out, then a structured
//! "ended early" outcome; nothing panics or hangs.
#![allow(clippy::unwrap_used)]

mod common;

use adp_log::{
    ChunkCompression, EndReason, Ending, EpisodeWriter, Event, ReadOptions, WriterOptions,
};
use common::{Rng, SharedBuf, build_mcap, channel, message, read};

fn opts(compression: ChunkCompression, chunk_size: u64) -> WriterOptions {
    WriterOptions {
        compression,
        chunk_size,
        ..WriterOptions::default()
    }
}

const COMPRESSIONS: [ChunkCompression; 3] = [
    ChunkCompression::None,
    ChunkCompression::Lz4,
    ChunkCompression::Zstd,
];

fn ended_early(ending: &Option<Ending>) -> &adp_log::EndedEarly {
    match ending {
        Some(Ending::EndedEarly(e)) => e,
        other => panic!("expected an early end, got {other:?}"),
    }
}

#[test]
fn truncation_at_every_offset_yields_a_prefix() {
    for compression in COMPRESSIONS {
        let bytes = common::episode(6, 8, opts(compression, 1024), false);
        let (all, report) = read(&bytes, &ReadOptions::default());
        assert!(report.ending.as_ref().unwrap().is_complete());
        let stride = if bytes.len() > 12_000 { 3 } else { 1 };
        let mut last_count = 0;
        for cut in (0..bytes.len()).step_by(stride) {
            let (events, report) = read(&bytes[..cut], &ReadOptions::default());
            assert!(
                events.len() <= all.len() && events[..] == all[..events.len()],
                "{compression:?} cut at {cut}: not a prefix"
            );
            assert!(
                events.len() >= last_count,
                "fewer events for a longer prefix"
            );
            last_count = events.len();
            let e = ended_early(&report.ending);
            assert!(e.offset <= cut as u64, "offset {} past cut {cut}", e.offset);
            match cut {
                0 => assert_eq!(e.reason, EndReason::Empty),
                1..8 => assert!(matches!(e.reason, EndReason::NotMcap { .. })),
                _ => assert!(
                    matches!(
                        e.reason,
                        EndReason::Truncated { .. } | EndReason::Unfinished
                    ),
                    "{compression:?} cut at {cut}: {:?}",
                    e.reason
                ),
            }
            if e.after_data_end {
                assert_eq!(events.len(), all.len());
            }
            // One line for the CLI.
            let line = Ending::EndedEarly(e.clone()).to_string();
            assert!(line.starts_with("ended early at byte ") && !line.contains('\n'));
        }
        assert_eq!(last_count, all.len());
    }
}

#[test]
fn a_crash_after_flush_loses_nothing_flushed() {
    for compression in COMPRESSIONS {
        let buf = SharedBuf::default();
        let mut w = EpisodeWriter::with_options(buf.clone(), opts(compression, 1 << 20)).unwrap();
        let mut written = 0;
        w.write_pose(0, [0.0; 3], None).unwrap();
        written += 1;
        for i in 0..5u64 {
            w.write_chunk(10 * i + 1, &[[0.001 * i as f64; 7]; 8])
                .unwrap();
            written += 1;
            for s in 0..8 {
                w.write_pose(10 * i + 2 + s, [0.001 * s as f64; 3], None)
                    .unwrap();
                written += 1;
            }
            w.flush().unwrap();
            // The file as a crash right now would leave it.
            let (events, report) = read(&buf.snapshot(), &ReadOptions::default());
            assert_eq!(events.len(), written, "{compression:?} window {i}");
            let e = ended_early(&report.ending);
            assert_eq!(e.reason, EndReason::Unfinished);
            assert!(report.no_events_reason().is_none());
        }
        // Writes after the last flush are in a chunk the writer has not finished.
        w.write_chunk(1000, &[[0.0; 7]; 8]).unwrap();
        w.write_pose(1001, [0.0; 3], None).unwrap();
        let (events, report) = read(&buf.snapshot(), &ReadOptions::default());
        assert_eq!(events.len(), written);
        let e = ended_early(&report.ending);
        assert_eq!(e.reason, EndReason::UnfinishedChunk, "{compression:?}");
        assert!(e.to_string().contains("being written"));
        drop(w);
        // Dropping the writer finishes the file.
        let (events, report) = read(&buf.snapshot(), &ReadOptions::default());
        assert_eq!(events.len(), written + 2);
        assert!(report.ending.unwrap().is_complete());
    }
}

#[test]
fn a_chunk_with_a_bad_crc_is_skipped_and_reading_goes_on() {
    let bytes = common::episode(10, 8, opts(ChunkCompression::None, 512), false);
    let (all, _) = read(&bytes, &ReadOptions::default());
    // Change one digit of chunk 5's index inside its (uncompressed) chunk.
    let needle = br#""index":5,"#;
    let at = bytes
        .windows(needle.len())
        .position(|w| w == needle)
        .unwrap();
    let mut damaged = bytes.clone();
    damaged[at + 8] = b'6';
    let (events, report) = read(&damaged, &ReadOptions::default());
    assert!(report.ending.as_ref().unwrap().is_complete());
    assert_eq!(report.damaged.len(), 1, "{:?}", report.damaged);
    assert!(report.damaged[0].reason.contains("CRC mismatch"));
    assert!(events.len() < all.len());
    // Everything that was kept is intact and in order.
    let mut rest = all.iter();
    for e in &events {
        assert!(rest.any(|x| x == e), "an event changed");
    }
}

#[test]
fn bit_flips_never_panic() {
    for compression in COMPRESSIONS {
        let bytes = common::episode(4, 8, opts(compression, 700), true);
        let mut rng = Rng::new(0xdead_beef ^ compression as u64);
        for _ in 0..1500 {
            let mut b = bytes.clone();
            let flips = 1 + rng.below(3);
            for _ in 0..flips {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
            let (events, report) = read(&b, &ReadOptions::default());
            assert!(report.ending.is_some());
            assert!(events.len() < 10_000);
        }
    }
}

#[test]
fn garbage_and_hostile_lengths_never_panic() {
    let mut rng = Rng::new(42);
    for n in [0usize, 1, 7, 8, 9, 17, 100, 5000] {
        for _ in 0..50 {
            let mut b: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            if n >= 8 && rng.below(2) == 0 {
                b[..8].copy_from_slice(b"\x89MCAP0\r\n");
            }
            let (events, report) = read(&b, &ReadOptions::default());
            assert!(events.is_empty());
            assert!(report.ending.is_some());
            assert!(report.no_events_reason().is_some());
        }
    }
    // A record claiming 2^63 bytes, and one claiming just over the limit.
    for len in [1u64 << 63, (256u64 << 20) + 1] {
        let mut b = b"\x89MCAP0\r\n".to_vec();
        b.push(0x05);
        b.extend_from_slice(&len.to_le_bytes());
        b.extend_from_slice(&[0; 64]);
        let (_, report) = read(&b, &ReadOptions::default());
        let e = ended_early(&report.ending);
        assert!(matches!(e.reason, EndReason::Damaged(_)), "{:?}", e.reason);
        assert_eq!(e.offset, 8);
    }
}

#[test]
fn overlapping_chunks_come_out_in_log_time_order() {
    let schema = adp_log::format::END_EFFECTOR_POSE_JSONSCHEMA;
    let bytes = build_mcap(Some(mcap::Compression::Zstd), Some(1 << 20), |w| {
        let c = channel(
            w,
            "/adp/ee_pose",
            "adp.EndEffectorPose",
            "jsonschema",
            schema,
            "json",
        );
        for chunk in [[50u64, 10, 30], [40, 90, 60], [80, 100, 120]] {
            for t in chunk {
                let msg = format!(r#"{{"pose":{{"position":{{"x":{t},"y":0,"z":0}}}}}}"#);
                message(w, c, t, msg.as_bytes());
            }
            w.flush().unwrap();
        }
        // A private record inside and outside chunks, and an attachment: skipped.
        w.write_private_record(0x90, b"private", Default::default())
            .unwrap();
        w.attach(&mcap::Attachment {
            log_time: 1,
            create_time: 1,
            name: "a.bin".into(),
            media_type: "application/octet-stream".into(),
            data: std::borrow::Cow::Borrowed(b"abc"),
        })
        .unwrap();
    });
    let (events, report) = read(&bytes, &ReadOptions::default());
    let times: Vec<u64> = events.iter().map(Event::log_time).collect();
    assert_eq!(times, [10, 30, 40, 50, 60, 80, 90, 100, 120]);
    assert_eq!(report.out_of_order, 0);
    assert!(report.ending.unwrap().is_complete());
    for e in &events {
        let Event::Pose(p) = e else { panic!() };
        assert_eq!(p.position[0] as u64, p.log_time);
    }
}

#[test]
fn unchunked_logs_and_logs_without_summary() {
    let schema = adp_log::format::END_EFFECTOR_POSE_JSONSCHEMA;
    let opts = mcap::WriteOptions::new()
        .use_chunks(false)
        .emit_summary_records(false)
        .emit_summary_offsets(false)
        .emit_statistics(false);
    let mut w = opts.create(std::io::Cursor::new(Vec::new())).unwrap();
    let c = channel(
        &mut w,
        "/ee",
        "adp.EndEffectorPose",
        "jsonschema",
        schema,
        "json",
    );
    for t in [0u64, 2, 1, 3, 3, 5, 4, 7, 8, 9] {
        let msg = format!(r#"{{"pose":{{"position":{{"x":{t},"y":0,"z":0}}}}}}"#);
        message(&mut w, c, t, msg.as_bytes());
    }
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    let (events, report) = read(&bytes, &ReadOptions::default());
    let times: Vec<u64> = events.iter().map(Event::log_time).collect();
    assert_eq!(times, [0, 1, 2, 3, 3, 4, 5, 7, 8, 9]);
    assert!(report.ending.unwrap().is_complete());
    assert_eq!(report.channels[0].declared_messages, None);
}

#[test]
fn small_read_sizes_and_limits() {
    let bytes = common::episode(3, 8, opts(ChunkCompression::Zstd, 600), false);
    let (all, _) = read(&bytes, &ReadOptions::default());
    for read_size in [1, 7, 64, 4096] {
        let o = ReadOptions {
            read_size,
            ..ReadOptions::default()
        };
        let (events, report) = read(&bytes, &o);
        assert_eq!(events, all);
        assert!(report.ending.unwrap().is_complete());
    }
    // A record limit below the chunk size: the chunk is reported, not a panic.
    let o = ReadOptions {
        max_record_bytes: 100,
        ..ReadOptions::default()
    };
    let (events, report) = read(&bytes, &o);
    assert!(events.len() < all.len());
    assert!(matches!(
        ended_early(&report.ending).reason,
        EndReason::Damaged(_)
    ));
    assert!(
        adp_log::EventReader::new(
            bytes.as_slice(),
            &ReadOptions {
                read_size: 0,
                ..ReadOptions::default()
            }
        )
        .is_err()
    );
}
