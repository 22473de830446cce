//! The MCAP conformance files: each either produces events or one clear line saying why
//! not, with no panic and no hang. The stored `.mcap` files may be Git LFS pointers, so
//! each file is also rebuilt from its `.json` record list with the mcap writer (every
//! variant's features but padding) and read back.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use adp_log::{ChannelUse, CopyOptions, ReadOptions, copy_with_decisions, inspect};
use serde_json::Value;

fn conformance_dir() -> Option<PathBuf> {
    let dir =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/testdata/mcap-conformance");
    dir.is_dir().then_some(dir)
}

fn files(ext: &str) -> Vec<PathBuf> {
    let Some(dir) = conformance_dir() else {
        eprintln!("conformance files not found; skipping");
        return Vec::new();
    };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let sub = entry.unwrap().path();
        if sub.is_dir() {
            for f in std::fs::read_dir(&sub).unwrap() {
                let f = f.unwrap().path();
                if f.extension().is_some_and(|e| e == ext) {
                    out.push(f);
                }
            }
        }
    }
    out.sort();
    out
}

#[test]
fn every_stored_file_reads_or_says_why_in_one_line() {
    let files = files("mcap");
    for f in &files {
        let report = inspect(f, &ReadOptions::default()).unwrap();
        assert!(report.ending.is_some(), "{}", f.display());
        if report.events.total() == 0 {
            let why = report.no_events_reason().unwrap();
            assert!(
                !why.is_empty() && !why.contains('\n'),
                "{}: {why:?}",
                f.display()
            );
        }
    }
    if !files.is_empty() {
        eprintln!("{} stored conformance files read", files.len());
    }
}

fn field<'a>(record: &'a Value, name: &str) -> &'a Value {
    record["fields"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f[0] == name)
        .map(|f| &f[1])
        .unwrap_or(&Value::Null)
}

fn num(v: &Value) -> u64 {
    v.as_str().unwrap().parse().unwrap()
}

fn text(v: &Value) -> String {
    v.as_str().unwrap().to_string()
}

fn bytes(v: &Value) -> Vec<u8> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_str().unwrap().parse().unwrap())
        .collect()
}

fn map(v: &Value) -> BTreeMap<String, String> {
    v.as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), text(v)))
        .collect()
}

/// Rebuilds a conformance file from its record list.
fn rebuild(spec: &Value) -> Vec<u8> {
    let mut opts = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library("")
        .emit_summary_records(false)
        .emit_summary_offsets(false)
        .emit_statistics(false)
        .emit_chunk_indexes(false)
        .emit_attachment_indexes(false)
        .emit_metadata_indexes(false)
        .repeat_channels(false)
        .repeat_schemas(false)
        .use_chunks(false)
        .emit_message_indexes(false);
    for f in spec["meta"]["variant"]["features"].as_array().unwrap() {
        opts = match f.as_str().unwrap() {
            "ch" => opts.use_chunks(true),
            "st" => opts.emit_statistics(true),
            "sum" => opts.emit_summary_offsets(true),
            "rch" => opts.repeat_channels(true),
            "rsh" => opts.repeat_schemas(true),
            "mx" => opts.emit_message_indexes(true),
            "ax" => opts.emit_attachment_indexes(true),
            "mdx" => opts.emit_metadata_indexes(true),
            "chx" => opts.emit_chunk_indexes(true),
            _ => opts, // "pad" (extra bytes in records) is not something the writer makes
        };
    }
    let mut w = opts.create(Cursor::new(Vec::new())).unwrap();
    let mut schemas = BTreeMap::new();
    let mut channels = BTreeMap::new();
    for r in spec["records"].as_array().unwrap() {
        match r["type"].as_str().unwrap() {
            "Schema" => {
                let id = w
                    .add_schema(
                        &text(field(r, "name")),
                        &text(field(r, "encoding")),
                        &bytes(field(r, "data")),
                    )
                    .unwrap();
                schemas.insert(num(field(r, "id")), id);
            }
            "Channel" => {
                let schema = match num(field(r, "schema_id")) {
                    0 => 0,
                    s => schemas[&s],
                };
                let id = w
                    .add_channel(
                        schema,
                        &text(field(r, "topic")),
                        &text(field(r, "message_encoding")),
                        &map(field(r, "metadata")),
                    )
                    .unwrap();
                channels.insert(num(field(r, "id")), id);
            }
            "Message" => {
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channels[&num(field(r, "channel_id"))],
                        sequence: num(field(r, "sequence")) as u32,
                        log_time: num(field(r, "log_time")),
                        publish_time: num(field(r, "publish_time")),
                    },
                    &bytes(field(r, "data")),
                )
                .unwrap();
            }
            "Metadata" => w
                .write_metadata(&mcap::records::Metadata {
                    name: text(field(r, "name")),
                    metadata: map(field(r, "metadata")),
                })
                .unwrap(),
            "Attachment" => w
                .attach(&mcap::Attachment {
                    log_time: num(field(r, "log_time")),
                    create_time: num(field(r, "create_time")),
                    name: text(field(r, "name")),
                    media_type: text(field(r, "media_type")),
                    data: bytes(field(r, "data")).into(),
                })
                .unwrap(),
            _ => {} // indexes, statistics, summary, footer: written by the writer
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn every_rebuilt_file_reads_completely_and_says_why_it_has_no_events() {
    let specs = files("json");
    for path in &specs {
        let spec: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
        let records = spec["records"].as_array().unwrap();
        let count = |t: &str| records.iter().filter(|r| r["type"] == t).count() as u64;
        let bytes = rebuild(&spec);
        let name = path.file_name().unwrap().to_string_lossy();

        let (events, report) = common::read(&bytes, &ReadOptions::default());
        assert!(events.is_empty(), "{name}");
        assert!(
            report.ending.as_ref().unwrap().is_complete(),
            "{name}: {:?}",
            report.ending
        );
        assert!(report.damaged.is_empty(), "{name}");
        let messages: u64 = report.channels.iter().map(|c| c.messages).sum();
        assert_eq!(messages, count("Message"), "{name}");
        for c in &report.channels {
            assert!(matches!(c.usage, ChannelUse::NotUsed(_)), "{name}");
            if name.contains("-st") {
                assert_eq!(c.declared_messages, Some(c.messages), "{name}");
            }
        }
        if count("Metadata") > 0 {
            assert_eq!(report.other_metadata, ["myMetadata"], "{name}");
        }
        let why = report.no_events_reason().unwrap();
        assert!(!why.contains('\n'), "{name}: {why}");
        if count("Channel") > 0 {
            assert!(why.contains("example"), "{name}: {why}");
        }

        // Copying keeps every message, in log-time order.
        let (out, copy) = copy_with_decisions(
            bytes.as_slice(),
            Cursor::new(Vec::new()),
            Vec::new(),
            &CopyOptions::default(),
        )
        .unwrap();
        assert_eq!(copy.messages, count("Message"), "{name}");
        assert!(copy.ending.is_complete());
        let out = out.into_inner();
        let times: Vec<u64> = mcap::MessageStream::new(&out)
            .unwrap()
            .map(|m| m.unwrap().log_time)
            .collect();
        assert_eq!(times.len() as u64, count("Message"));
        assert!(times.windows(2).all(|w| w[0] <= w[1]), "{name}: {times:?}");
    }
    if !specs.is_empty() {
        eprintln!("{} conformance files rebuilt and read", specs.len());
    }
}
