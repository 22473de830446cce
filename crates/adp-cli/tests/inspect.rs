//! `adp-cli inspect` end to end: channels, schemas, whether replay uses each and why not.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;

#[test]
fn project_log_channels_are_used() {
    let e = episode(50, 6, 8);
    let dir = TempDir::new("inspect-json");
    let f = dir.file("ep.mcap", &json_log(&e, &JsonLog::default()));
    let r = run(["inspect", f.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let out = &r.stdout;
    assert!(out.contains("read      "), "{out}");
    assert!(out.contains("complete"), "{out}");
    assert!(
        out.contains("events    6 chunks, 49 poses, 0 decisions"),
        "{out}"
    );
    for (topic, schema, role) in [
        (
            "/adp/actions",
            "adp.ActionChunk (jsonschema, json)",
            "used: actions",
        ),
        (
            "/adp/ee_pose",
            "adp.EndEffectorPose (jsonschema, json)",
            "used: poses",
        ),
        (
            "/adp/decision",
            "adp.GateDecision (jsonschema, json)",
            "used: decisions",
        ),
    ] {
        let line = out
            .lines()
            .find(|l| l.contains(topic))
            .unwrap_or_else(|| panic!("{topic} missing:\n{out}"));
        assert!(line.contains(schema) && line.contains(role), "{line}");
    }
    assert!(
        out.contains("can replay in observed or commanded mode"),
        "{out}"
    );
    // JSON for programs.
    let r = run(["inspect", f.to_str().unwrap(), "--json"]);
    assert_eq!(r.code, 0);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert_eq!(v["channels"].as_array().unwrap().len(), 3);
    assert_eq!(v["events"]["chunks"], 6);
}

#[test]
fn ros2_log_and_topic_overrides() {
    let e = episode(51, 6, 8);
    let dir = TempDir::new("inspect-cdr");
    let f = dir.file("ros2.mcap", &cdr_log(&e));
    let r = run(["inspect", f.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("profile ros2"), "{}", r.stdout);
    assert!(
        r.stdout
            .contains("std_msgs/msg/Float64MultiArray (ros2msg, cdr)"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("used: actions"), "{}", r.stdout);
    // Naming the pose topic for actions: it cannot be read as actions, and says why.
    let r = run([
        "inspect",
        f.to_str().unwrap(),
        "--actions-topic",
        "/robot/ee_pose",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let line = r
        .stdout
        .lines()
        .find(|l| l.contains("/robot/ee_pose"))
        .unwrap()
        .to_string();
    assert!(!line.contains("used: poses"), "{}", r.stdout);
}

#[test]
fn damaged_and_bad_files() {
    let e = episode(52, 10, 8);
    let bytes = json_log(
        &e,
        &JsonLog {
            chunk_size: Some(1024),
            ..JsonLog::default()
        },
    );
    let dir = TempDir::new("inspect-bad");
    let cut = dir.file("cut.mcap", &bytes[..bytes.len() / 2]);
    let r = run(["inspect", cut.to_str().unwrap()]);
    assert_eq!(r.code, 3, "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("ended early at byte"), "{}", r.stdout);
    assert!(r.stderr.starts_with("warning: "), "{}", r.stderr);
    let junk = dir.file("junk.mcap", b"junk");
    let r = run(["inspect", junk.to_str().unwrap()]);
    assert_eq!(r.code, 2);
    assert_eq!(r.stderr.lines().count(), 1, "{}", r.stderr);
    assert!(r.stderr.starts_with("Error: "), "{}", r.stderr);
    let r = run(["inspect", dir.path("missing.mcap").to_str().unwrap()]);
    assert_eq!(r.code, 2);
}
