//! The project's JSON format: writer → reader round trips, Foxglove poses, versions.
#![allow(clippy::unwrap_used)]

mod common;

use std::io::Cursor;

use adp_core::{Reason, State, Threshold, Thresholds};

use adp_log::{
    ChannelUse, ChunkCompression, EpisodeWriter, Event, LogMetadata, LoggedDecision, ReadOptions,
    Role, WriterOptions,
};
use common::{build_mcap, channel, message, read};
use proptest::prelude::*;

fn writer(options: WriterOptions) -> EpisodeWriter<Cursor<Vec<u8>>> {
    EpisodeWriter::with_options(Cursor::new(Vec::new()), options).unwrap()
}

#[test]
fn episode_round_trip_all_compressions() {
    for compression in [
        ChunkCompression::None,
        ChunkCompression::Lz4,
        ChunkCompression::Zstd,
    ] {
        let opts = WriterOptions {
            compression,
            chunk_size: 4096,
            ..WriterOptions::default()
        };
        let bytes = common::episode(50, 8, opts, false);
        let (events, report) = read(&bytes, &ReadOptions::default());
        assert!(report.ending.as_ref().unwrap().is_complete(), "{report:?}");
        assert_eq!(report.events.chunks, 50);
        assert_eq!(report.events.poses, 50 * 8 + 1);
        assert_eq!(report.events.decisions, 50);
        assert!(report.damaged.is_empty());
        assert_eq!(report.out_of_order, 0);
        let times: Vec<u64> = events.iter().map(Event::log_time).collect();
        assert!(times.windows(2).all(|w| w[0] <= w[1]));
        let meta = report.metadata.clone().unwrap();
        assert_eq!(meta.format_version, Some(1));
        assert_eq!(meta.preset(), Some("official"));
        assert_eq!(meta.omega(), Some(8));
        for role in [Role::Actions, Role::Poses, Role::Decisions] {
            assert!(report.channel_for(role).is_some(), "{role}");
        }
    }
}

#[test]
fn values_survive_bit_for_bit_and_nan_reads_as_nan() {
    let mut w = writer(WriterOptions {
        chunk_frame: Some("body".into()),
        chunk_rotation: Some("euler_xyz".into()),
        ..WriterOptions::default()
    });
    let actions = [
        [0.1, -0.2, 1e-300, 5e-324, -0.0, 123456.789012345, 1.0],
        [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.3,
            0.7,
            1.0 / 3.0,
            -1.0,
        ],
    ];
    assert_eq!(w.write_chunk(5, &actions).unwrap(), 1);
    assert_eq!(w.write_pose(6, [0.1, 0.2, 0.3], None).unwrap(), 0);
    assert_eq!(
        w.write_pose(
            7,
            [f64::NAN, 2.0, 3.0],
            Some([
                0.0,
                0.0,
                std::f64::consts::FRAC_1_SQRT_2,
                std::f64::consts::FRAC_1_SQRT_2
            ])
        )
        .unwrap(),
        1
    );
    let d = LoggedDecision {
        window: 3,
        closed_window: 2,
        state: State::Pruned,
        reason: Reason::MiddlePrune,
        delta: Some(0.012345678901234567),
        thresholds: Thresholds::default()
            .with(Threshold::Max, 0.02)
            .with(Threshold::Min, 0.001),
        raw: Some(State::Pruned),
        streak: Some(2),
    };
    w.write_decision(8, &d).unwrap();
    let bytes = w.finish().unwrap().into_inner();
    let (events, report) = read(&bytes, &ReadOptions::default());
    assert_eq!(events.len(), 4);
    let Event::Chunk(c) = &events[0] else {
        panic!()
    };
    assert_eq!(c.index, Some(1));
    for (got, want) in c.actions[0].iter().zip(actions[0]) {
        assert_eq!(got.to_bits(), want.to_bits());
    }
    assert!(c.actions[1][..3].iter().all(|v| v.is_nan()));
    assert_eq!(c.actions[1][5].to_bits(), (1.0f64 / 3.0).to_bits());
    let Event::Pose(p0) = &events[1] else {
        panic!()
    };
    assert_eq!(p0.step, Some(0));
    assert_eq!(p0.orientation, None);
    let Event::Pose(p1) = &events[2] else {
        panic!()
    };
    assert!(p1.position[0].is_nan());
    assert_eq!(p1.orientation.unwrap()[3], std::f64::consts::FRAC_1_SQRT_2);
    let Event::Decision(got) = &events[3] else {
        panic!()
    };
    assert_eq!(got.decision, d);
    assert_eq!(got.log_time, 8);
    assert_eq!(report.conventions.frame.as_deref(), Some("body"));
    assert_eq!(report.conventions.rotation.as_deref(), Some("euler_xyz"));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn random_values_round_trip(values in proptest::collection::vec(proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO, 7..70)) {
        let omega = values.len() / 7;
        let actions: Vec<[f64; 7]> = values.chunks_exact(7).map(|r| {
            let mut a = [0.0; 7];
            a.copy_from_slice(r);
            a
        }).collect();
        let mut w = writer(WriterOptions::default());
        w.write_chunk(1, &actions).unwrap();
        w.write_pose(2, [values[0], values[1], values[2]], Some([values[3], values[4], values[5], values[6]])).unwrap();
        let bytes = w.finish().unwrap().into_inner();
        let (events, _) = read(&bytes, &ReadOptions::default());
        let Event::Chunk(c) = &events[0] else { panic!() };
        prop_assert_eq!(c.omega(), omega);
        for (row, want) in c.actions.iter().zip(&actions) {
            for (g, w) in row.iter().zip(want) {
                prop_assert_eq!(g.to_bits(), w.to_bits());
            }
        }
        let Event::Pose(p) = &events[1] else { panic!() };
        prop_assert_eq!(p.position[2].to_bits(), values[2].to_bits());
        prop_assert_eq!(p.orientation.unwrap()[3].to_bits(), values[6].to_bits());
    }
}

#[test]
fn writer_rejects_bad_shapes_and_works_after_errors() {
    let mut w = writer(WriterOptions::default());
    assert!(w.write_chunk(1, &[]).is_err());
    assert!(w.write_chunk_flat(1, &[0.0; 8]).is_err());
    assert!(w.write_chunk_numbered(1, 0, &[[0.0; 7]]).is_err());
    assert!(
        w.write_decision(1, &LoggedDecision::new(0, State::Full, Reason::ColdStart))
            .is_err()
    );
    assert_eq!(w.write_chunk_flat(2, &[0.5; 14]).unwrap(), 1);
    w.write_chunk_numbered(3, 10, &[[0.0; 7]]).unwrap();
    assert_eq!(w.write_chunk(4, &[[0.0; 7]]).unwrap(), 11);
    let bytes = w.finish().unwrap().into_inner();
    let (events, _) = read(&bytes, &ReadOptions::default());
    let idx: Vec<Option<u64>> = events
        .iter()
        .map(|e| match e {
            Event::Chunk(c) => c.index,
            _ => None,
        })
        .collect();
    assert_eq!(idx, [Some(1), Some(10), Some(11)]);
}

#[test]
fn metadata_records_merge() {
    let mut w = writer(WriterOptions::default());
    w.write_metadata(
        &LogMetadata::new()
            .with("preset", "paper")
            .with("omega", "8"),
    )
    .unwrap();
    w.write_metadata(&LogMetadata::default().with("preset", "official"))
        .unwrap();
    let bytes = w.finish().unwrap().into_inner();
    let (_, report) = read(&bytes, &ReadOptions::default());
    let m = report.metadata.unwrap();
    assert_eq!(m.preset(), Some("official"));
    assert_eq!(m.omega(), Some(8));
    assert_eq!(m.format_version, Some(1));
}

#[test]
fn foxglove_poses_and_custom_topics() {
    let bytes = build_mcap(None, None, |w| {
        let a = channel(
            w,
            "/pif",
            "foxglove.PoseInFrame",
            "jsonschema",
            "{}",
            "json",
        );
        message(
            w,
            a,
            10,
            br#"{"timestamp":{"sec":0,"nsec":10},"frame_id":"base","pose":{"position":{"x":1,"y":2,"z":3},"orientation":{"x":0,"y":0,"z":0,"w":1}}}"#,
        );
    });
    let (events, report) = read(&bytes, &ReadOptions::default());
    assert_eq!(events.len(), 1);
    let Event::Pose(p) = &events[0] else { panic!() };
    assert_eq!(p.position, [1.0, 2.0, 3.0]);
    assert_eq!(p.orientation, Some([0.0, 0.0, 0.0, 1.0]));
    assert_eq!(report.channels[0].usage, ChannelUse::Used(Role::Poses));

    let bytes = build_mcap(None, None, |w| {
        let a = channel(w, "/p", "foxglove.Pose", "jsonschema", "", "json");
        message(
            w,
            a,
            11,
            br#"{"position":{"x":1.5,"y":null,"z":3},"orientation":{"x":0,"y":0,"z":1,"w":0}}"#,
        );
        message(w, a, 12, br#"{"orientation":{}}"#);
    });
    let (events, report) = read(&bytes, &ReadOptions::default());
    assert_eq!(events.len(), 1);
    let Event::Pose(p) = &events[0] else { panic!() };
    assert!(p.position[1].is_nan());
    assert_eq!(report.channels[0].errors, 1);
    assert!(report.channels[0].first_error.is_some());
}

#[test]
fn unknown_schema_version_is_rejected_with_a_reason() {
    let schema = r#"{"$id":"urn:adp:schema:adp.ActionChunk:2","version":2,"type":"object"}"#;
    let bytes = build_mcap(None, None, |w| {
        let a = channel(
            w,
            "/adp/actions",
            "adp.ActionChunk",
            "jsonschema",
            schema,
            "json",
        );
        message(
            w,
            a,
            1,
            br#"{"index":1,"omega":1,"actions":[[0,0,0,0,0,0,0]]}"#,
        );
    });
    let (events, report) = read(&bytes, &ReadOptions::default());
    assert!(events.is_empty());
    let ChannelUse::NotUsed(why) = &report.channels[0].usage else {
        panic!()
    };
    assert!(why.contains("version 2 is not supported"), "{why}");
    let line = report.no_events_reason().unwrap();
    assert!(line.contains("version 2"), "{line}");
    assert!(!line.contains('\n'));
}

#[test]
fn malformed_chunks_are_counted_not_fatal() {
    let bytes = build_mcap(None, None, |w| {
        let a = channel(w, "/a", "adp.ActionChunk", "jsonschema", "", "json");
        message(
            w,
            a,
            1,
            br#"{"index":1,"omega":2,"actions":[[0,0,0,0,0,0,0]]}"#,
        );
        message(w, a, 2, br#"{"index":2,"actions":[[0,0,0,0,0,0]]}"#);
        message(w, a, 3, br#"not json"#);
        message(w, a, 4, br#"{"index":3,"actions":[]}"#);
        message(w, a, 5, br#"{"index":4,"actions":[[1,2,3,4,5,6,7]]}"#);
    });
    let (events, report) = read(&bytes, &ReadOptions::default());
    // The 4 undecodable chunks come out with no actions, at their log times.
    assert_eq!(events.len(), 5);
    for (i, e) in events.iter().enumerate() {
        let Event::Chunk(c) = e else { panic!() };
        assert_eq!(c.log_time, i as u64 + 1);
        assert_eq!(c.actions.is_empty(), i < 4, "{c:?}");
    }
    assert_eq!(report.events.chunks, 1);
    assert_eq!(report.undecodable.len(), 4, "{:?}", report.undecodable);
    assert_eq!(report.undecodable[0].first_log_time, 1);
    assert_eq!(report.channels[0].errors, 4);
    assert!(
        report.channels[0]
            .first_error
            .as_deref()
            .unwrap()
            .contains("omega is 2")
    );
}

#[test]
fn schemaless_json_with_field_paths() {
    let bytes = build_mcap(None, None, |w| {
        let a = channel(w, "/cmd", "", "", "", "json");
        let p = channel(w, "/ee", "", "", "", "json");
        message(
            w,
            a,
            1,
            br#"{"cmd":{"values":[[1,2,3,4,5,6,7],[8,9,10,11,12,13,14]]}}"#,
        );
        message(w, p, 2, br#"{"state":{"ee":[0.1,0.2,0.3]}}"#);
        message(w, p, 3, br#"{"state":{"ee":[0.1,0.2,0.3,0,0,0,1]}}"#);
        message(w, p, 4, br#"{"state":{"ee":[0.1,0.2]}}"#);
    });
    let opts = ReadOptions {
        actions_topic: Some("/cmd".into()),
        actions_field: Some("cmd.values".into()),
        pose_topic: Some("/ee".into()),
        pose_field: Some("state.ee".into()),
        ..ReadOptions::default()
    };
    let (events, report) = read(&bytes, &opts);
    assert_eq!(events.len(), 3, "{report:#?}");
    let Event::Chunk(c) = &events[0] else {
        panic!()
    };
    assert_eq!(c.actions[1][6], 14.0);
    let Event::Pose(p) = &events[2] else { panic!() };
    assert_eq!(p.orientation, Some([0.0, 0.0, 0.0, 1.0]));
    assert_eq!(report.channels[1].errors, 1);
}

#[test]
fn json_multiarray_like_messages() {
    let bytes = build_mcap(None, None, |w| {
        let a = channel(w, "/cmd", "", "", "", "json");
        message(
            w,
            a,
            1,
            br#"{"layout":{"dim":[{"label":"w","size":2,"stride":14},{"label":"a","size":7,"stride":7}],"data_offset":1},"data":[99,1,2,3,4,5,6,7,8,9,10,11,12,13,14]}"#,
        );
    });
    let opts = ReadOptions {
        actions_topic: Some("/cmd".into()),
        actions_field: Some("".into()),
        ..ReadOptions::default()
    };
    let (events, report) = read(&bytes, &opts);
    assert_eq!(events.len(), 1, "{report:#?}");
    let Event::Chunk(c) = &events[0] else {
        panic!()
    };
    assert_eq!(
        c.actions,
        vec![
            [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
            [8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0]
        ]
    );
}

#[test]
fn schema_texts_are_what_the_writer_stores() {
    let bytes = common::episode(1, 8, WriterOptions::default(), false);
    let stream = mcap::MessageStream::new(&bytes).unwrap();
    let mut names = Vec::new();
    for m in stream {
        let m = m.unwrap();
        let s = m.channel.schema.as_ref().unwrap();
        assert_eq!(s.encoding, "jsonschema");
        let v: serde_json::Value = serde_json::from_slice(&s.data).unwrap();
        assert_eq!(v["version"], 1);
        assert_eq!(m.channel.message_encoding, "json");
        // Every message is valid JSON with the schema's required keys.
        let msg: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        for k in v["required"].as_array().unwrap() {
            assert!(
                msg.get(k.as_str().unwrap()).is_some(),
                "{} lacks {k}",
                s.name
            );
        }
        names.push((m.channel.topic.clone(), s.name.clone()));
    }
    names.dedup();
    assert!(names.contains(&("/adp/actions".into(), "adp.ActionChunk".into())));
    assert!(names.contains(&("/adp/ee_pose".into(), "adp.EndEffectorPose".into())));
    assert!(names.contains(&("/adp/decision".into(), "adp.GateDecision".into())));
}

#[test]
fn an_unknown_reason_or_state_is_an_error_never_a_fallback() {
    let d = |state: &str, reason: &str| {
        format!(
            r#"{{"window": 3, "state": "{state}", "reason": "{reason}", "delta": 0.1, "thresholds": {{"max": 0.2}}}}"#
        )
    };
    let bytes = build_mcap(None, None, |w| {
        let c = channel(
            w,
            "/adp/decision",
            "adp.GateDecision",
            "jsonschema",
            "",
            "json",
        );
        message(w, c, 1, d("pruned", "above").as_bytes());
        message(w, c, 2, d("pruned", "between").as_bytes());
        message(w, c, 3, d("half", "above").as_bytes());
        message(w, c, 4, d("full", "Baseline").as_bytes());
    });
    let (events, report) = read(&bytes, &ReadOptions::default());
    // Only the first decision is read; each of the others is a counted decode error.
    assert_eq!(events.len(), 1);
    let Event::Decision(first) = &events[0] else {
        panic!("{events:?}")
    };
    assert_eq!(
        (first.decision.state, first.decision.reason),
        (State::Pruned, Reason::Above)
    );
    assert_eq!(first.decision.thresholds.get(Threshold::Max), Some(0.2));
    assert_eq!(first.decision.closed_window, 2);
    assert_eq!(report.channels[0].errors, 3);
    let why = report.channels[0].first_error.as_deref().unwrap();
    assert!(why.contains("between"), "{why}");
}

#[test]
fn decisions_convert_to_the_log_record_and_back() {
    use adp_core::{Decision, Gate, GateConfig};

    let mut gate = Gate::new(GateConfig::preset("official").unwrap()).unwrap();
    let deltas = [
        0.01,
        0.02,
        f64::NAN,
        0.03,
        0.005,
        0.04,
        0.04,
        0.04,
        0.04,
        0.001,
    ];
    for d in deltas {
        let decision = gate.decide(Some(d));
        let logged = LoggedDecision::from(&decision);
        assert_eq!(logged.closed_window, decision.window - 1);
        assert_eq!(logged.streak, Some(decision.streak));
        assert_eq!(Decision::try_from(&logged).unwrap(), decision);
        // Through the format's JSON too.
        let text = serde_json::to_string(&logged).unwrap();
        let back: LoggedDecision = serde_json::from_str(&text).unwrap();
        assert_eq!(Decision::try_from(back).unwrap(), decision);
    }
    // A record the gate could not have made is an error, not a guess.
    let mut no_streak = LoggedDecision::new(4, State::Full, Reason::Below);
    assert!(
        Decision::try_from(&no_streak)
            .unwrap_err()
            .to_string()
            .contains("streak")
    );
    no_streak.streak = Some(0);
    assert!(Decision::try_from(&no_streak).is_ok());
    no_streak.closed_window = 7;
    assert!(
        Decision::try_from(&no_streak)
            .unwrap_err()
            .to_string()
            .contains("closed_window")
    );
}

#[test]
fn a_log_and_a_copy_can_be_written_to_a_device() {
    // /dev/null accepts every seek and answers position 0; the MCAP writer measures its
    // chunks by positions, which the writer now counts itself (an overflow before).
    let null = || {
        std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/null")
            .unwrap()
    };
    let mut w = EpisodeWriter::new(std::io::BufWriter::new(null())).unwrap();
    w.write_metadata(&LogMetadata::new().with("omega", "8"))
        .unwrap();
    for i in 0..50u64 {
        w.write_chunk(10 * i, &[[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 8])
            .unwrap();
        w.flush().unwrap();
    }
    w.finish().unwrap();
    let log = common::episode(20, 8, WriterOptions::default(), true);
    let decisions = Vec::new();
    adp_log::copy_with_decisions(log.as_slice(), null(), decisions, &Default::default()).unwrap();
}

/// `bytes` rewritten without chunks, then with the record of the channel on `topic` moved
/// after the first `after` messages on it.
fn channel_record_late(bytes: &[u8], topic: &str, after: usize) -> Vec<u8> {
    let messages: Vec<mcap::Message<'_>> = mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    let mut w = mcap::WriteOptions::new()
        .use_chunks(false)
        .create(Cursor::new(Vec::new()))
        .unwrap();
    for m in &messages {
        w.write(m).unwrap();
    }
    w.finish().unwrap();
    let flat = w.into_inner().into_inner();
    let id = messages
        .iter()
        .find(|m| m.channel.topic == topic)
        .unwrap()
        .channel
        .id;
    // Top-level records: opcode, u64 length, body; the magic before and after.
    let mut records: Vec<&[u8]> = Vec::new();
    let mut at = 8;
    while at + 9 <= flat.len() - 8 {
        let len = u64::from_le_bytes(flat[at + 1..at + 9].try_into().unwrap()) as usize;
        records.push(&flat[at..at + 9 + len]);
        at += 9 + len;
    }
    let is_channel = |r: &[u8]| r[0] == 0x04 && r[9..11] == id.to_le_bytes();
    let is_message = |r: &[u8]| r[0] == 0x05 && r[9..11] == id.to_le_bytes();
    let channel = records.iter().position(|r| is_channel(r)).unwrap();
    let record = records.remove(channel);
    let mut seen = 0;
    let place = records
        .iter()
        .position(|r| {
            seen += usize::from(is_message(r));
            seen > after
        })
        .unwrap();
    records.insert(place, record);
    let mut out = flat[..8].to_vec();
    for r in records {
        out.extend_from_slice(r);
    }
    out.extend_from_slice(&flat[flat.len() - 8..]);
    out
}

#[test]
fn messages_before_their_channel_record_are_skipped_parts_not_missing() {
    let bytes = common::episode(6, 8, WriterOptions::default(), false);
    let late = channel_record_late(&bytes, "/adp/ee_pose", 10);
    let (events, report) = common::read(&late, &ReadOptions::default());
    let (all, _) = common::read(&bytes, &ReadOptions::default());
    assert_eq!(
        all.len() - events.len(),
        10,
        "the ten early poses are not read"
    );
    let skipped: Vec<_> = report
        .undecodable
        .iter()
        .filter(|u| u.cause == "logged before its channel record")
        .collect();
    assert_eq!(skipped.len(), 1, "{:?}", report.undecodable);
    assert_eq!(
        (skipped[0].topic.as_str(), skipped[0].count),
        ("/adp/ee_pose", 10)
    );
    assert!(
        report.notes.iter().all(|n| !n.contains("never declared")),
        "{:?}",
        report.notes
    );
}

#[test]
fn bytes_after_the_closing_magic_are_noted_not_read() {
    let one = common::episode(4, 8, WriterOptions::default(), false);
    let (events, report) = common::read(&one, &ReadOptions::default());
    assert!(!report.notes.iter().any(|n| n.contains("closing magic")));
    for tail in [one.clone(), b"x".to_vec()] {
        let mut two = one.clone();
        two.extend_from_slice(&tail);
        let (again, report) = common::read(&two, &ReadOptions::default());
        assert_eq!(again, events, "the first log only");
        assert!(
            report
                .notes
                .iter()
                .any(|n| n.contains("bytes follow the log's closing magic")),
            "{:?}",
            report.notes
        );
    }
}

#[test]
fn chunks_before_their_channel_record_are_invalid_windows_in_place() {
    // Dropped, they renumbered every later window; each is an invalid chunk at its time.
    let bytes = common::episode(6, 8, WriterOptions::default(), false);
    let late = channel_record_late(&bytes, "/adp/actions", 2);
    let chunks = |bytes: &[u8]| -> Vec<(u64, usize)> {
        common::read(bytes, &ReadOptions::default())
            .0
            .into_iter()
            .filter_map(|e| match e {
                Event::Chunk(c) => Some((c.log_time, c.actions.len())),
                _ => None,
            })
            .collect()
    };
    let (plain, moved) = (chunks(&bytes), chunks(&late));
    assert_eq!(plain.len(), moved.len(), "every window is still there");
    for (i, (p, m)) in plain.iter().zip(&moved).enumerate() {
        assert_eq!(p.0, m.0, "chunk {i} at its own time");
        assert_eq!(m.1, if i < 2 { 0 } else { p.1 }, "chunk {i}");
    }
}
