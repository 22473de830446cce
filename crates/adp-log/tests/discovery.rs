//! Topic discovery, overrides, the inspect report, and copying with added decisions.
#![allow(clippy::unwrap_used)]

mod common;

use std::io::Cursor;

use adp_core::{Reason, State};

use adp_log::{
    ChannelUse, CopyOptions, DecisionEvent, EndReason, Ending, Error, Event, EventReader,
    LoggedDecision, ReadOptions, Role, WriterOptions, copy_with_decisions, inspect, read_events,
};
use common::{build_mcap, channel, message, read};

fn mixed_log() -> Vec<u8> {
    build_mcap(Some(mcap::Compression::Lz4), None, |w| {
        let actions = channel(
            w,
            "/policy/actions",
            "std_msgs/msg/Float32MultiArray",
            "ros2msg",
            &common::multiarray_definition("float32"),
            "cdr",
        );
        let ee = channel(
            w,
            "/ee",
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            &common::pose_stamped_definition(),
            "cdr",
        );
        let goal = channel(
            w,
            "/goal",
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            &common::pose_stamped_definition(),
            "cdr",
        );
        let proto = channel(
            w,
            "/pif",
            "foxglove.PoseInFrame",
            "protobuf",
            "",
            "protobuf",
        );
        let idl = channel(
            w,
            "/idl",
            "std_msgs/msg/Float64MultiArray",
            "ros2idl",
            "module std_msgs {};",
            "cdr",
        );
        let text = channel(w, "/log", "", "", "", "text");
        let q = [0.0, 0.0, 0.0, 1.0];
        message(
            w,
            ee,
            0,
            &common::pose_stamped(false, 0, 0, "base", [0.0; 3], q),
        );
        for i in 0..4u64 {
            let data: Vec<f32> = vec![0.01; 56];
            message(
                w,
                actions,
                10 * i + 1,
                &common::float32_multiarray(false, &[("chunk", 8, 56), ("action", 7, 7)], 0, &data),
            );
            for s in 0..8u64 {
                let x = (i * 8 + s + 1) as f64 * 0.01;
                message(
                    w,
                    ee,
                    10 * i + 2 + s,
                    &common::pose_stamped(false, 0, 0, "base", [x, 0.0, 0.0], q),
                );
            }
        }
        message(
            w,
            goal,
            5,
            &common::pose_stamped(false, 0, 0, "map", [1.0; 3], q),
        );
        message(w, proto, 6, b"\x08\x01");
        message(w, idl, 7, b"\x00\x01\x00\x00");
        message(w, text, 8, b"hello");
    })
}

#[test]
fn discovery_picks_known_types_and_explains_the_rest() {
    let bytes = mixed_log();
    let (events, report) = read(&bytes, &ReadOptions::default());
    assert_eq!(report.events.chunks, 4);
    assert_eq!(report.events.poses, 33);
    assert_eq!(events.len(), 37);
    let by_topic = |t: &str| report.channels.iter().find(|c| c.topic == t).unwrap();
    assert_eq!(
        by_topic("/policy/actions").usage,
        ChannelUse::Used(Role::Actions)
    );
    assert_eq!(by_topic("/ee").usage, ChannelUse::Used(Role::Poses));
    let reason = |t: &str| match &by_topic(t).usage {
        ChannelUse::NotUsed(r) => r.clone(),
        other => panic!("{t}: {other:?}"),
    };
    assert!(reason("/goal").contains("already read from /ee"));
    assert!(reason("/pif").contains("protobuf"), "{}", reason("/pif"));
    assert!(reason("/idl").contains("ros2idl"), "{}", reason("/idl"));
    assert!(reason("/log").contains("no schema"), "{}", reason("/log"));
    assert_eq!(by_topic("/goal").messages, 1);
    assert_eq!(by_topic("/ee").declared_messages, Some(33));
    assert_eq!(report.channel_for(Role::Poses).unwrap().topic, "/ee");
    assert!(report.channel_for(Role::Decisions).is_none());
    // The report is plain data the CLI can print as JSON.
    let json = serde_json::to_string(&report).unwrap();
    assert!(json.contains("\"status\":\"used\""));
}

#[test]
fn a_named_topic_wins_over_discovery() {
    let bytes = mixed_log();
    let opts = ReadOptions {
        pose_topic: Some("/goal".into()),
        actions_topic: Some("/missing".into()),
        ..ReadOptions::default()
    };
    let (events, report) = read(&bytes, &opts);
    assert_eq!(events.len(), 1);
    let Event::Pose(p) = &events[0] else { panic!() };
    assert_eq!(p.position, [1.0; 3]);
    assert!(
        report
            .notes
            .iter()
            .any(|n| n.contains("actions topic /missing is not in the log")),
        "{:?}",
        report.notes
    );
    let ee = report.channels.iter().find(|c| c.topic == "/ee").unwrap();
    assert!(matches!(&ee.usage, ChannelUse::NotUsed(r) if r.contains("/goal")));
    assert!(matches!(
        &report.channels[0].usage,
        ChannelUse::NotUsed(r) if r.contains("/missing")
    ));
}

#[test]
fn a_pose_field_on_a_discovered_channel() {
    let bytes = mixed_log();
    let opts = ReadOptions {
        pose_field: Some("pose.position".into()),
        ..ReadOptions::default()
    };
    let (events, _) = read(&bytes, &opts);
    let poses: Vec<_> = events
        .iter()
        .filter_map(|e| match e {
            Event::Pose(p) => Some(p),
            _ => None,
        })
        .collect();
    assert_eq!(poses.len(), 33);
    assert!(poses.iter().all(|p| p.orientation.is_none()));
    // A field that does not exist makes the channel unusable, with the reason.
    let opts = ReadOptions {
        pose_field: Some("pose.place".into()),
        ..ReadOptions::default()
    };
    let (_, report) = read(&bytes, &opts);
    let ee = report.channels.iter().find(|c| c.topic == "/ee").unwrap();
    let ChannelUse::NotUsed(why) = &ee.usage else {
        panic!()
    };
    assert!(why.contains("no field \"place\""), "{why}");
    // A malformed field path is the caller's error.
    let bad = ReadOptions {
        actions_field: Some("a..b".into()),
        ..ReadOptions::default()
    };
    assert!(matches!(
        EventReader::new(bytes.as_slice(), &bad),
        Err(Error::FieldPath { .. })
    ));
}

fn temp_path(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("adp-log-test-{}-{name}", std::process::id()))
}

#[test]
fn inspect_and_read_files_on_disk() {
    let path = temp_path("episode.mcap");
    {
        let mut w = adp_log::EpisodeWriter::create(&path).unwrap();
        w.write_pose(0, [0.0; 3], None).unwrap();
        w.write_chunk(1, &[[0.0; 7]; 8]).unwrap();
        w.finish().unwrap();
    }
    let report = inspect(&path, &ReadOptions::default()).unwrap();
    assert_eq!(report.channels.len(), 3);
    assert!(report.ending.as_ref().unwrap().is_complete());
    assert!(report.library.starts_with("adp-log/"));
    let decisions = report.channel_for(Role::Decisions).unwrap();
    assert_eq!(decisions.messages, 0);
    assert_eq!(decisions.declared_messages, None);
    let (events, _) = read_events(&path, &ReadOptions::default()).unwrap();
    assert_eq!(events.len(), 2);
    std::fs::remove_file(&path).unwrap();

    let missing = temp_path("missing.mcap");
    let e = inspect(&missing, &ReadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("missing.mcap"), "{e}");
    // A Git LFS pointer says so.
    let lfs = temp_path("pointer.mcap");
    std::fs::write(
        &lfs,
        "version https://git-lfs.github.com/spec/v1\noid sha256:00\nsize 190\n",
    )
    .unwrap();
    let report = inspect(&lfs, &ReadOptions::default()).unwrap();
    let Some(Ending::EndedEarly(e)) = &report.ending else {
        panic!()
    };
    assert_eq!(e.reason, EndReason::NotMcap { lfs_pointer: true });
    assert!(report.no_events_reason().unwrap().contains("Git LFS"));
    std::fs::remove_file(&lfs).unwrap();
}

#[test]
fn copy_adds_decisions_in_log_time_order() {
    let bytes = common::episode(10, 8, WriterOptions::default(), false);
    let (events, _) = read(&bytes, &ReadOptions::default());
    let chunk_times: Vec<u64> = events
        .iter()
        .filter_map(|e| match e {
            Event::Chunk(c) => Some(c.log_time),
            _ => None,
        })
        .collect();
    let replayed: Vec<DecisionEvent> = chunk_times
        .iter()
        .enumerate()
        .rev()
        .map(|(i, &t)| DecisionEvent {
            log_time: t,
            decision: LoggedDecision::new(i as u64 + 1, State::Pruned, Reason::Above),
        })
        .collect();
    let (out, copy) = copy_with_decisions(
        bytes.as_slice(),
        Cursor::new(Vec::new()),
        replayed,
        &CopyOptions::default(),
    )
    .unwrap();
    assert_eq!(copy.decisions, 10);
    assert_eq!(copy.messages as usize, events.len());
    assert!(copy.ending.is_complete());
    assert_eq!(copy.other_records, 1); // the adp metadata record
    let out = out.into_inner();

    // Read back: the logged decisions are still found by default...
    let (again, report) = read(&out, &ReadOptions::default());
    assert_eq!(again, events);
    assert_eq!(
        report.channel_for(Role::Decisions).unwrap().topic,
        "/adp/decision"
    );
    assert_eq!(report.metadata.as_ref().unwrap().preset(), Some("official"));
    // ... and the added ones by topic.
    let opts = ReadOptions {
        decision_topic: Some("/adp/replay/decision".into()),
        ..ReadOptions::default()
    };
    let (with_replayed, _) = read(&out, &opts);
    let added: Vec<&DecisionEvent> = with_replayed
        .iter()
        .filter_map(|e| match e {
            Event::Decision(d) => Some(d),
            _ => None,
        })
        .collect();
    assert_eq!(added.len(), 10);
    assert!(added.iter().all(|d| d.decision.state == State::Pruned));
    // Each added decision comes right after the input's messages of its log time.
    let stream: Vec<(String, u64)> = mcap::MessageStream::new(&out)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time)
        })
        .collect();
    assert!(stream.windows(2).all(|w| w[0].1 <= w[1].1));
    for (i, (topic, t)) in stream.iter().enumerate() {
        if topic == "/adp/replay/decision" {
            assert_eq!(stream[i - 1].0, "/adp/actions");
            assert_eq!(stream[i - 1].1, *t);
        }
    }
}

#[test]
fn copy_of_a_cut_log_is_a_whole_file() {
    let bytes = common::episode(10, 8, WriterOptions::default(), true);
    let cut = &bytes[..bytes.len() * 2 / 3];
    let (events, _) = read(cut, &ReadOptions::default());
    let (out, copy) = copy_with_decisions(
        cut,
        Cursor::new(Vec::new()),
        Vec::new(),
        &CopyOptions::default(),
    )
    .unwrap();
    assert!(matches!(copy.ending, Ending::EndedEarly(_)));
    let (again, report) = read(&out.into_inner(), &ReadOptions::default());
    assert!(report.ending.unwrap().is_complete());
    assert_eq!(again, events);
}

/// Decisions a replay added (`/adp/replay/decision`, as `copy_with_decisions` writes them)
/// are not the robot's: discovery binds `/adp/decision` whatever the channels' order, and
/// reads the replay's only when its topic is named.
#[test]
fn replayed_decisions_are_not_audited_unless_named() {
    let decision = |window: u64, state: &str| {
        format!(
            r#"{{"window": {window}, "closed_window": {}, "state": "{state}", "reason": "above", "delta": 0.1, "thresholds": {{"mean": null, "ema": null, "max": 0.1, "min": 0.0}}}}"#,
            window - 1
        )
    };
    let bytes = build_mcap(None, None, |w| {
        let replayed = channel(
            w,
            "/adp/replay/decision",
            "adp.GateDecision",
            "jsonschema",
            "{}",
            "json",
        );
        let logged = channel(
            w,
            "/adp/decision",
            "adp.GateDecision",
            "jsonschema",
            "{}",
            "json",
        );
        message(w, replayed, 10, decision(2, "full").as_bytes());
        message(w, logged, 11, decision(2, "pruned").as_bytes());
    });
    let states = |options: &ReadOptions| -> Vec<State> {
        EventReader::new(bytes.as_slice(), options)
            .unwrap()
            .filter_map(|e| match e {
                Event::Decision(d) => Some(d.decision.state),
                _ => None,
            })
            .collect()
    };
    assert_eq!(states(&ReadOptions::default()), vec![State::Pruned]);
    let named = ReadOptions {
        decision_topic: Some("/adp/replay/decision".into()),
        ..ReadOptions::default()
    };
    assert_eq!(states(&named), vec![State::Full]);
    // Alone, the replay's channel is reported as not used, with the reason.
    let only = build_mcap(None, None, |w| {
        let replayed = channel(
            w,
            "/adp/replay/decision",
            "adp.GateDecision",
            "jsonschema",
            "{}",
            "json",
        );
        message(w, replayed, 10, decision(2, "full").as_bytes());
    });
    let report = adp_log::inspect_reader(only.as_slice(), &ReadOptions::default()).unwrap();
    match &report.channels[0].usage {
        ChannelUse::NotUsed(why) => assert!(why.contains("added by a replay"), "{why}"),
        other => panic!("{other:?}"),
    }
}
