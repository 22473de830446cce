//! Test support shared by the workspace's test suites and examples: the bundled synthetic
//! pick-and-place episode and random episodes for property tests ([`synthetic`]), a seeded
//! generator ([`rng`]), a CDR encoder ([`cdr`]), ROS 2 message
//! definitions ([`ros2`]), the MCAP conformance files that live beside the repository
//! (`../shared/testdata/mcap-conformance`, third-party data a fresh clone does not have:
//! tests that need it skip with a one-line message, [`shared_data`]), their rebuilding from
//! the record lists that come with them, and a counting allocator ([`alloc`]).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)] // test support

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use serde_json::Value;

pub mod alloc;
pub mod cdr;
pub mod rng;
pub mod ros2;
pub mod synthetic;

/// Third-party test data under `../shared` (beside the repository's root), or `None`
/// after a one-line message on stderr naming what is missing: the caller then returns,
/// which skips the test.
pub fn shared_data(relative: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared")
        .join(relative);
    if path.exists() {
        Some(path)
    } else {
        skipped(&format!(
            "third-party test data missing: ../shared/{relative} (beside the repository)"
        ));
        None
    }
}

/// Says `skipped: {why}` on the test process's stderr, past the test harness's capture, so
/// that the line shows in the output of a test that passes.
pub fn skipped(why: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "skipped: {why}");
}

/// The conformance directory, beside the repository; `None` (said on stderr) when absent.
pub fn conformance_dir() -> Option<PathBuf> {
    shared_data("testdata/mcap-conformance")
}

/// Every conformance file with extension `ext` (`"mcap"` or `"json"`), sorted; `None`
/// (said on stderr) when the conformance files are absent.
pub fn conformance_files(ext: &str) -> Option<Vec<PathBuf>> {
    fn walk(dir: &Path, ext: &str, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, ext, out);
            } else if p.extension().is_some_and(|x| x == ext) {
                out.push(p);
            }
        }
    }
    let dir = conformance_dir()?;
    let mut out = Vec::new();
    walk(&dir, ext, &mut out);
    out.sort();
    Some(out)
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

/// Rebuilds a conformance file from its `.json` record list with `mcap::Writer`, with the
/// features its variant lists (all but `pad`, padding the writer does not make): a file
/// for every variant, the 208 `pad` ones too, which have no stored `.mcap`.
pub fn rebuild(spec: &Value) -> Vec<u8> {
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
