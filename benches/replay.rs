//! Replay throughput, in windows per second, beside the floor of reading the same file.
//!
//! Logs of 10 000 windows (ω = 8) are generated here, in memory: the project's JSON format
//! (through adp-log's writer) and ROS 2 CDR (`Float64MultiArray` chunks, `PoseStamped`
//! poses). Each replay (read → decode → window → gate → record, no output) is measured
//! beside `read/…`: the same bytes through the mcap crate's message stream, every message
//! record visited and none decoded.
//!
//! ```text
//! cargo bench --bench replay            # criterion rows, then the paired table
//! cargo bench --bench replay -- paired  # the paired table only
//! ```
//!
//! The paired table times each replay and its floor in alternation and takes the median of
//! the per-round ratios, so load from other processes hits both sides of a ratio alike.

#![allow(clippy::unwrap_used)] // benchmark set-up on fixed inputs

use std::collections::BTreeMap;
mod common;

use std::hint::black_box;
use std::io::Cursor;
use std::sync::Arc;
use std::time::Duration;

use adp::core::config::Source as Motion;
use adp::log::{EpisodeWriter, WriterOptions};
use adp_replay::engine::{Engine, Input};
use adp_replay::{Ignore, LogSource, ReplayOptions, replay};
use adp_testkit::cdr::{float64_multiarray, pose_stamped};
use adp_testkit::ros2::{multiarray_definition, pose_stamped_definition};
use criterion::{Criterion, Throughput, criterion_group};

const WINDOWS: usize = 10_000;
const OMEGA: usize = 8;

/// Chunks and observed positions of a random episode (speeds that rise and fall).
fn episode() -> (Vec<Vec<[f64; 7]>>, Vec<[f64; 3]>) {
    let e = adp_testkit::synthetic::random(1, WINDOWS, OMEGA);
    (e.chunks, e.poses.iter().map(|(p, _)| *p).collect())
}

fn time(i: usize) -> u64 {
    1_000_000_000 + i as u64 * 10_000_000
}

fn json_log() -> Vec<u8> {
    let (chunks, poses) = episode();
    let mut w =
        EpisodeWriter::with_options(Cursor::new(Vec::new()), WriterOptions::default()).unwrap();
    let mut t = 0;
    w.write_pose(time(t), poses[0], Some([0.0, 0.0, 0.0, 1.0]))
        .unwrap();
    for (i, c) in chunks.iter().enumerate() {
        t += 1;
        w.write_chunk(time(t), c).unwrap();
        for p in &poses[i * OMEGA + 1..=(i + 1) * OMEGA] {
            t += 1;
            w.write_pose(time(t), *p, Some([0.0, 0.0, 0.0, 1.0]))
                .unwrap();
        }
    }
    w.finish().unwrap().into_inner()
}

fn cdr_log(with_poses: bool) -> Vec<u8> {
    let (chunks, poses) = episode();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Lz4))
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let none = BTreeMap::new();
    let sa = w
        .add_schema(
            "std_msgs/msg/Float64MultiArray",
            "ros2msg",
            multiarray_definition("float64").as_bytes(),
        )
        .unwrap();
    let sp = w
        .add_schema(
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            pose_stamped_definition().as_bytes(),
        )
        .unwrap();
    let ca = w.add_channel(sa, "/policy/actions", "cdr", &none).unwrap();
    let cp = w.add_channel(sp, "/robot/ee_pose", "cdr", &none).unwrap();
    let mut seq = 0u32;
    let mut put = |w: &mut mcap::Writer<Cursor<Vec<u8>>>, ch: u16, t: u64, data: &[u8]| {
        seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: seq,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&header, data).unwrap();
    };
    let pose = |t: u64, p: [f64; 3]| {
        let (sec, nanosec) = ((t / 1_000_000_000) as i32, (t % 1_000_000_000) as u32);
        pose_stamped(false, sec, nanosec, "world", p, [0.0, 0.0, 0.0, 1.0])
    };
    let mut t = 0;
    if with_poses {
        put(&mut w, cp, time(t), &pose(time(t), poses[0]));
    }
    for (i, chunk) in chunks.iter().enumerate() {
        t += 1;
        let dims = [("steps", OMEGA as u32, OMEGA as u32 * 7), ("action", 7, 7)];
        let data = chunk.as_flattened();
        put(
            &mut w,
            ca,
            time(t),
            &float64_multiarray(false, &dims, 0, data),
        );
        if with_poses {
            for p in &poses[i * OMEGA + 1..=(i + 1) * OMEGA] {
                t += 1;
                put(&mut w, cp, time(t), &pose(time(t), *p));
            }
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// Every message record visited, none decoded: the floor of any replay of `bytes`.
fn read_only(bytes: &[u8]) -> usize {
    let mut n = 0;
    for m in mcap::read::RawMessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        n += m.data.len() & 1;
        black_box(&m.header);
    }
    n
}

fn bench(c: &mut Criterion) {
    let logs = logs();
    let official = ReplayOptions::preset("official").unwrap();
    let paper = ReplayOptions::preset("paper").unwrap();
    let mut g = c.benchmark_group("replay");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .throughput(Throughput::Elements(WINDOWS as u64));
    for (name, bytes) in &logs {
        // Check once that each replay decides every window.
        g.bench_function(format!("read/{name}"), |b| {
            b.iter(|| read_only(black_box(bytes)))
        });
        let cases: &[(&str, &ReplayOptions)] = if name.ends_with("chunks-only") {
            &[("commanded", &paper)]
        } else {
            &[("observed", &official), ("commanded", &paper)]
        };
        for (mode, setup) in cases {
            let source = LogSource::Bytes(Arc::clone(bytes));
            let report = replay(&source, setup, &mut Ignore).unwrap();
            assert_eq!(report.tally.decisions, WINDOWS as u64, "{name}/{mode}");
            assert_eq!(
                report.mode,
                if *mode == "observed" {
                    Motion::Observed
                } else {
                    Motion::Commanded
                }
            );
            g.bench_function(format!("{mode}/{name}"), |b| {
                b.iter(|| replay(black_box(&source), setup, &mut Ignore).unwrap())
            });
        }
    }
    // The gate loop alone, on events decoded beforehand: what replay adds to the reader.
    let events: Vec<adp::log::Event> =
        adp::log::EventReader::new(&logs[1].1[..], &adp::log::ReadOptions::default())
            .unwrap()
            .collect();
    for (mode, preset) in [(Motion::Observed, "official"), (Motion::Commanded, "paper")] {
        g.bench_function(format!("loop/{mode}"), |b| {
            b.iter(|| {
                let mut engine = Engine::new(adp::core::Gate::preset(preset).unwrap(), mode, None);
                let mut n = 0u64;
                for e in &events {
                    let Some(input) = Input::of(e) else {
                        continue;
                    };
                    if let Some(r) = engine.push(input).unwrap() {
                        n += u64::from(black_box(r).decision.state.is_pruned());
                    }
                }
                n + engine.finish().unwrap().map_or(0, |_| 1)
            })
        });
    }
    g.finish();
}

/// Times `op` and `floor` in alternation for `rounds` rounds; prints the medians, the
/// replay's windows per second and the median of the per-round ratios as one table row.
fn paired<A, B>(name: &str, rounds: usize, op: impl FnMut() -> A, floor: impl FnMut() -> B) {
    let common::Paired { op, floor, ratio } = common::paired(rounds, op, floor);
    let rate = |t: f64| {
        let w = WINDOWS as f64 / t;
        if w >= 1e6 {
            format!("{:.2} M/s", w / 1e6)
        } else {
            format!("{:.0} k/s", w / 1e3)
        }
    };
    println!(
        "| {name} | {:.2} ms | {} | {:.2} ms | {} | {ratio:.2} |",
        op * 1e3,
        rate(op),
        floor * 1e3,
        rate(floor)
    );
}

fn paired_table() {
    let logs = logs();
    let official = ReplayOptions::preset("official").unwrap();
    let paper = ReplayOptions::preset("paper").unwrap();
    println!(
        "\n| paired, {WINDOWS} windows of ω = {OMEGA}, medians | replay | windows/s | read only | windows/s | replay / read |"
    );
    println!("|---|---|---|---|---|---|");
    for (name, bytes) in &logs {
        let source = LogSource::Bytes(Arc::clone(bytes));
        let cases: &[(&str, &ReplayOptions)] = if name.ends_with("chunks-only") {
            &[("commanded", &paper)]
        } else {
            &[("observed", &official), ("commanded", &paper)]
        };
        for (mode, setup) in cases {
            paired(
                &format!("{mode}/{name}"),
                15,
                || replay(black_box(&source), setup, &mut Ignore).unwrap(),
                || read_only(black_box(bytes)),
            );
        }
    }
}

fn logs() -> [(&'static str, Arc<[u8]>); 3] {
    [
        ("json", json_log().into()),
        ("cdr", cdr_log(true).into()),
        ("cdr-chunks-only", cdr_log(false).into()),
    ]
}

criterion_group!(benches, bench);

fn main() {
    common::main(benches, paired_table);
}
