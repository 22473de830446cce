//! Shared test helpers: in-memory MCAP builders; the CDR encoder, ROS 2 message
//! definitions, seeded generator and random episode of `adp-testkit`; a shared in-memory
//! stream.
#![allow(dead_code, clippy::unwrap_used)]

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::io::{Cursor, Seek, SeekFrom, Write};
use std::rc::Rc;

use adp_log::{Event, EventReader, ReadOptions, ReadReport};

#[allow(unused_imports)] // not every test file uses them
pub use adp_testkit::cdr::{Cdr, float32_multiarray, float64_multiarray, pose, pose_stamped};

#[allow(unused_imports)] // not every test file uses them
pub use adp_testkit::ros2::{multiarray_definition, pose_definition, pose_stamped_definition};

/// Builds an MCAP file in memory.
pub fn build_mcap(
    compression: Option<mcap::Compression>,
    chunk_size: Option<u64>,
    f: impl FnOnce(&mut mcap::Writer<Cursor<Vec<u8>>>),
) -> Vec<u8> {
    let opts = mcap::WriteOptions::new()
        .compression(compression)
        .chunk_size(chunk_size)
        .compression_threads(0);
    let mut w = opts.create(Cursor::new(Vec::new())).unwrap();
    f(&mut w);
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// Adds a schema and a channel; returns the channel id.
pub fn channel(
    w: &mut mcap::Writer<Cursor<Vec<u8>>>,
    topic: &str,
    schema_name: &str,
    schema_encoding: &str,
    schema: &str,
    message_encoding: &str,
) -> u16 {
    let sid = if schema_name.is_empty() {
        0
    } else {
        w.add_schema(schema_name, schema_encoding, schema.as_bytes())
            .unwrap()
    };
    w.add_channel(sid, topic, message_encoding, &BTreeMap::new())
        .unwrap()
}

/// Writes one message.
pub fn message(w: &mut mcap::Writer<Cursor<Vec<u8>>>, channel: u16, log_time: u64, data: &[u8]) {
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time,
            publish_time: log_time,
        },
        data,
    )
    .unwrap();
}

/// Reads all events of an in-memory log.
pub fn read(bytes: &[u8], opts: &ReadOptions) -> (Vec<Event>, ReadReport) {
    let mut r = EventReader::new(bytes, opts).unwrap();
    let events: Vec<Event> = r.by_ref().collect();
    (events, r.report())
}

/// A seekable in-memory stream whose bytes can be looked at while a writer owns it.
#[derive(Clone, Default)]
pub struct SharedBuf(pub Rc<RefCell<Cursor<Vec<u8>>>>);

impl SharedBuf {
    pub fn snapshot(&self) -> Vec<u8> {
        self.0.borrow().get_ref().clone()
    }
}

impl Write for SharedBuf {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for SharedBuf {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.0.borrow_mut().seek(pos)
    }
}

#[allow(unused_imports)] // not every test file uses it
pub use adp_testkit::rng::Rng;

/// An episode in the project's format: start pose, then `windows` times a chunk of
/// `omega` actions and one pose per action.
pub fn episode(
    windows: usize,
    omega: usize,
    options: adp_log::WriterOptions,
    flush_each_window: bool,
) -> Vec<u8> {
    let mut w = adp_log::EpisodeWriter::with_options(Cursor::new(Vec::new()), options).unwrap();
    w.write_metadata(
        &adp_log::LogMetadata::new()
            .with("preset", "official")
            .with("omega", omega.to_string()),
    )
    .unwrap();
    let e = adp_testkit::synthetic::random(7, windows, omega);
    let mut t = 1_000u64;
    w.write_pose(t, e.poses[0].0, Some(e.poses[0].1)).unwrap();
    for (i, actions) in e.chunks.iter().enumerate() {
        t += 10;
        w.write_chunk(t, actions).unwrap();
        for (p, q) in e.window_poses(i) {
            t += 10;
            w.write_pose(t, *p, Some(*q)).unwrap();
        }
        t += 1;
        let d = adp_log::LoggedDecision::new(
            i as u64 + 2,
            adp_core::State::Full,
            adp_core::Reason::InsufficientHistory,
        );
        w.write_decision(t, &d).unwrap();
        if flush_each_window {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap().into_inner()
}
