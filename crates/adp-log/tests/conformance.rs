//! The MCAP conformance files (third-party, beside the repository; skipped without them):
//! the stored upstream `.mcap` files read completely, with every message, and say in one
//! line why they hold no events; every variant, the `pad` ones that have no stored file
//! too, is also rebuilt from its `.json` record list with the mcap writer (every feature
//! but padding) and read back.
#![allow(clippy::unwrap_used)]

mod common;

use std::io::Cursor;
use std::path::Path;

use adp_log::{ChannelUse, CopyOptions, ReadOptions, copy_with_decisions, inspect};
use adp_testkit::{conformance_files, rebuild};
use serde_json::Value;

fn spec_of(mcap: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(mcap.with_extension("json")).unwrap()).unwrap()
}

fn count(spec: &Value, record_type: &str) -> u64 {
    spec["records"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["type"] == record_type)
        .count() as u64
}

#[test]
fn every_stored_file_reads_completely_and_says_why_in_one_line() {
    let Some(files) = conformance_files("mcap") else {
        return;
    };
    assert!(files.len() >= 208, "{} stored files", files.len());
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy();
        assert!(!name.contains("-pad"), "{name}");
        let spec = spec_of(f);
        let report = inspect(f, &ReadOptions::default()).unwrap();
        let ending = report.ending.as_ref().unwrap();
        assert!(ending.is_complete(), "{name}: {ending:?}");
        assert!(report.damaged.is_empty(), "{name}: {:?}", report.damaged);
        assert_eq!(report.events.total(), 0, "{name}");
        let messages: u64 = report.channels.iter().map(|c| c.messages).sum();
        assert_eq!(messages, count(&spec, "Message"), "{name}");
        let why = report.no_events_reason().unwrap();
        assert!(!why.is_empty() && !why.contains('\n'), "{name}: {why:?}");
        if count(&spec, "Channel") > 0 {
            assert!(why.contains("example"), "{name}: {why}");
        }
        if count(&spec, "Metadata") > 0 {
            assert_eq!(report.other_metadata, ["myMetadata"], "{name}");
        }
    }
    eprintln!("{} stored conformance files read", files.len());
}

#[test]
fn every_rebuilt_file_reads_completely_and_says_why_it_has_no_events() {
    let Some(specs) = conformance_files("json") else {
        return;
    };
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
    assert!(specs.len() >= 416, "{} variants", specs.len());
    eprintln!("{} conformance files rebuilt and read", specs.len());
}
