//! Decode throughput of adp-log's reader, in windows per second: logs built in memory, read
//! back into events and cut into windows by the windower, on one thread.
//!
//! Logs of 2 000 windows (ω = 8): ROS 2 CDR (`Float32MultiArray` chunks of 8 × 7, with or
//! without a `PoseStamped` per step) and the project's JSON (`EpisodeWriter`), each
//! uncompressed, lz4 and zstd. A window is one chunk (`chunks`) or one chunk and its 8
//! poses (`chunks+poses`).
//!
//! ```text
//! cargo bench --bench decode                 # every log
//! cargo bench --bench decode -- 'json/.*zstd' # some
//! ```

#![allow(clippy::unwrap_used)] // benchmark set-up on fixed inputs

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::hint::black_box;
use std::io::Cursor;
use std::time::Duration;

use adp::log::{
    ChunkCompression, EpisodeWriter, EventReader, ReadOptions, WindowEnd, WindowSink, Windower,
    Windowing, WriterOptions,
};
use adp_testkit::cdr::{float32_multiarray, pose_stamped};
use adp_testkit::ros2::{multiarray_definition, pose_stamped_definition};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

const WINDOWS: usize = 2_000;
const OMEGA: usize = 8;

fn mcap_compression(c: ChunkCompression) -> Option<mcap::Compression> {
    match c {
        ChunkCompression::None => None,
        ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
        ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
    }
}

fn cdr_log(poses: bool, c: ChunkCompression) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .compression(mcap_compression(c))
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let meta = BTreeMap::new();
    let s = w
        .add_schema(
            "std_msgs/msg/Float32MultiArray",
            "ros2msg",
            multiarray_definition("float32").as_bytes(),
        )
        .unwrap();
    let a = w.add_channel(s, "/actions", "cdr", &meta).unwrap();
    let s = w
        .add_schema(
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            pose_stamped_definition().as_bytes(),
        )
        .unwrap();
    let p = w.add_channel(s, "/ee", "cdr", &meta).unwrap();
    let data: Vec<f32> = (0..OMEGA * 7).map(|i| i as f32 * 1e-3).collect();
    let dims = [("chunk", OMEGA as u32, OMEGA as u32 * 7), ("action", 7, 7)];
    let chunk = float32_multiarray(false, &dims, 0, &data);
    let put = |w: &mut mcap::Writer<_>, ch: u16, t: u64, d: &[u8]| {
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 0,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&header, d).unwrap();
    };
    let pose = |t: u64, x: f64| {
        let (sec, nanosec) = ((t / 1_000_000_000) as i32, (t % 1_000_000_000) as u32);
        pose_stamped(false, sec, nanosec, "base", [x; 3], [0.0, 0.0, 0.0, 1.0])
    };
    let mut t = 0u64;
    if poses {
        put(&mut w, p, t, &pose(t, 0.0));
    }
    for _ in 0..WINDOWS {
        t += 1000;
        put(&mut w, a, t, &chunk);
        if poses {
            for s in 0..OMEGA {
                t += 1000;
                put(&mut w, p, t, &pose(t, s as f64 * 1e-3));
            }
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

fn json_log(poses: bool, c: ChunkCompression) -> Vec<u8> {
    let opts = WriterOptions {
        compression: c,
        ..WriterOptions::default()
    };
    let mut w = EpisodeWriter::with_options(Cursor::new(Vec::new()), opts).unwrap();
    let actions: Vec<[f64; 7]> = (0..OMEGA)
        .map(|i| std::array::from_fn(|j| ((i * 7 + j) as f64 * 0.123_456_789).sin() * 0.01))
        .collect();
    let mut t = 0u64;
    if poses {
        w.write_pose(t, [0.4, 0.0, 0.2], Some([0.0, 0.0, 0.0, 1.0]))
            .unwrap();
    }
    for _ in 0..WINDOWS {
        t += 1000;
        w.write_chunk(t, &actions).unwrap();
        if poses {
            for s in 0..OMEGA {
                t += 1000;
                let x = 0.4 + s as f64 * 0.001_234_567_89;
                let q = [0.0, 0.0, 0.382_683_432, 0.923_879_533];
                w.write_pose(t, [x, 0.01 * x, 0.2 - x * 0.1], Some(q))
                    .unwrap();
            }
        }
    }
    w.finish().unwrap().into_inner()
}

/// Counts the windows that end.
#[derive(Default)]
struct Count(usize);

impl WindowSink for Count {
    type Error = Infallible;
    fn end(&mut self, _: &WindowEnd) -> Result<(), Infallible> {
        self.0 += 1;
        Ok(())
    }
}

/// Reads every event and cuts the windows: what replay does before the gate.
fn read(bytes: &[u8]) -> usize {
    let reader = EventReader::new(bytes, &ReadOptions::default()).unwrap();
    let mut windower = Windower::new(Windowing::ByChunks);
    let mut count = Count::default();
    for e in reader {
        let Ok(()) = windower.push_event(black_box(&e), &mut count);
    }
    let Ok(()) = windower.finish(&mut count);
    count.0
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("decode");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2))
        .throughput(Throughput::Elements(WINDOWS as u64));
    for kind in ["cdr", "json"] {
        for poses in [false, true] {
            for compression in [
                ChunkCompression::None,
                ChunkCompression::Lz4,
                ChunkCompression::Zstd,
            ] {
                let bytes = match kind {
                    "cdr" => cdr_log(poses, compression),
                    _ => json_log(poses, compression),
                };
                assert_eq!(read(&bytes), WINDOWS, "{kind}");
                let mode = if poses { "chunks+poses" } else { "chunks" };
                let name = format!("{kind}/{mode}/{compression:?}").to_lowercase();
                g.bench_function(name, |b| b.iter(|| read(black_box(&bytes))));
            }
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
