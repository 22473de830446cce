//! Shared test helpers: in-memory MCAP builders, and the CDR encoder and ROS 2 message
//! definitions of `adp-testkit`, and a shared in-memory stream.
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

/// A tiny deterministic generator for tests that want noise without proptest.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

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
    let mut rng = Rng(0x9e3779b97f4a7c15);
    let mut t = 1_000u64;
    let mut p = [0.4, 0.0, 0.2];
    w.write_pose(t, p, Some([0.0, 0.0, 0.0, 1.0])).unwrap();
    for i in 0..windows {
        t += 10;
        let actions: Vec<[f64; 7]> = (0..omega)
            .map(|_| {
                let mut a = [0.0; 7];
                for v in &mut a {
                    *v = rng.f64() * 0.02 - 0.01;
                }
                a
            })
            .collect();
        w.write_chunk(t, &actions).unwrap();
        for a in &actions {
            t += 10;
            p = [p[0] + a[0], p[1] + a[1], p[2] + a[2]];
            w.write_pose(t, p, Some([0.0, 0.0, 0.0, 1.0])).unwrap();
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
