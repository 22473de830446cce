//! Decode throughput of the readers: builds logs on disk, then times reading them back into
//! windows on one thread.
//!
//! ```text
//! cargo run --release -p adp-log --example decode_throughput [windows] [name filter]
//! ```
//!
//! Logs: ROS 2 CDR (`Float32MultiArray` chunks of 8 × 7, with or without a
//! `PoseStamped` per step) and the project's JSON (`EpisodeWriter`), each uncompressed, lz4
//! and zstd. A "window" is one chunk (commanded mode) or one chunk and its 8 poses
//! (observed mode).

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::time::Instant;

use adp_log::{
    ChunkCompression, EpisodeWriter, EventReader, ReadOptions, WindowCollector, Windowing,
    WriterOptions,
};

const OMEGA: usize = 8;

fn f32_multiarray(data: &[f32]) -> Vec<u8> {
    let mut b = vec![0u8, 1, 0, 0];
    let u32le = |b: &mut Vec<u8>, v: u32| {
        while (b.len() - 4) % 4 != 0 {
            b.push(0);
        }
        b.extend_from_slice(&v.to_le_bytes());
    };
    u32le(&mut b, 2);
    for (label, size, stride) in [("chunk", 8u32, 56u32), ("action", 7, 7)] {
        u32le(&mut b, label.len() as u32 + 1);
        b.extend_from_slice(label.as_bytes());
        b.push(0);
        u32le(&mut b, size);
        u32le(&mut b, stride);
    }
    u32le(&mut b, 0);
    u32le(&mut b, data.len() as u32);
    for v in data {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b
}

fn pose_stamped(t: u64, p: [f64; 3]) -> Vec<u8> {
    let mut b = vec![0u8, 1, 0, 0];
    b.extend_from_slice(&((t / 1_000_000_000) as i32).to_le_bytes());
    b.extend_from_slice(&((t % 1_000_000_000) as u32).to_le_bytes());
    b.extend_from_slice(&5u32.to_le_bytes());
    b.extend_from_slice(b"base\0");
    while (b.len() - 4) % 8 != 0 {
        b.push(0);
    }
    for v in p.into_iter().chain([0.0, 0.0, 0.0, 1.0]) {
        b.extend_from_slice(&f64::to_le_bytes(v));
    }
    b
}

const SEP: &str =
    "================================================================================";

fn multiarray_def() -> String {
    format!(
        "MultiArrayLayout layout\nfloat32[] data\n{SEP}\nMSG: std_msgs/MultiArrayLayout\n\
         MultiArrayDimension[] dim\nuint32 data_offset\n{SEP}\nMSG: std_msgs/MultiArrayDimension\n\
         string label\nuint32 size\nuint32 stride\n"
    )
}

fn pose_stamped_def() -> String {
    format!(
        "std_msgs/Header header\nPose pose\n{SEP}\nMSG: geometry_msgs/Pose\nPoint position\n\
         Quaternion orientation\n{SEP}\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
         {SEP}\nMSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n\
         {SEP}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n{SEP}\n\
         MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    )
}

fn mcap_compression(c: ChunkCompression) -> Option<mcap::Compression> {
    match c {
        ChunkCompression::None => None,
        ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
        ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
    }
}

fn cdr_log(path: &std::path::Path, windows: usize, poses: bool, c: ChunkCompression) {
    let file = BufWriter::new(std::fs::File::create(path).expect("create"));
    let mut w = mcap::WriteOptions::new()
        .compression(mcap_compression(c))
        .compression_threads(0)
        .create(file)
        .expect("writer");
    let meta = BTreeMap::new();
    let s = w
        .add_schema(
            "std_msgs/msg/Float32MultiArray",
            "ros2msg",
            multiarray_def().as_bytes(),
        )
        .expect("schema");
    let a = w.add_channel(s, "/actions", "cdr", &meta).expect("channel");
    let s = w
        .add_schema(
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            pose_stamped_def().as_bytes(),
        )
        .expect("schema");
    let p = w.add_channel(s, "/ee", "cdr", &meta).expect("channel");
    let data: Vec<f32> = (0..OMEGA * 7).map(|i| i as f32 * 1e-3).collect();
    let chunk = f32_multiarray(&data);
    let mut t = 0u64;
    let put = |w: &mut mcap::Writer<_>, ch: u16, t: u64, d: &[u8]| {
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: t,
                publish_time: t,
            },
            d,
        )
        .expect("write");
    };
    if poses {
        put(&mut w, p, t, &pose_stamped(t, [0.0; 3]));
    }
    for _ in 0..windows {
        t += 1000;
        put(&mut w, a, t, &chunk);
        if poses {
            for s in 0..OMEGA as u64 {
                t += 1000;
                put(&mut w, p, t, &pose_stamped(t, [s as f64 * 1e-3; 3]));
            }
        }
    }
    w.finish().expect("finish");
}

fn json_log(path: &std::path::Path, windows: usize, poses: bool, c: ChunkCompression) {
    let opts = WriterOptions {
        compression: c,
        ..WriterOptions::default()
    };
    let mut w = EpisodeWriter::create_with(path, opts).expect("create");
    let mut t = 0u64;
    let actions: Vec<[f64; 7]> = (0..OMEGA)
        .map(|i| {
            let mut a = [0.0; 7];
            for (j, v) in a.iter_mut().enumerate() {
                *v = ((i * 7 + j) as f64 * 0.123_456_789).sin() * 0.01;
            }
            a
        })
        .collect();
    if poses {
        w.write_pose(t, [0.4, 0.0, 0.2], Some([0.0, 0.0, 0.0, 1.0]))
            .expect("pose");
    }
    for _ in 0..windows {
        t += 1000;
        w.write_chunk(t, &actions).expect("chunk");
        if poses {
            for s in 0..OMEGA {
                t += 1000;
                let x = 0.4 + s as f64 * 0.001_234_567_89;
                w.write_pose(
                    t,
                    [x, 0.01 * x, 0.2 - x * 0.1],
                    Some([0.0, 0.0, 0.382_683_432, 0.923_879_533]),
                )
                .expect("pose");
            }
        }
    }
    w.finish().expect("finish");
}

/// Nanoseconds this thread has run on a CPU (Linux), so that a loaded machine does not
/// distort the figures; wall time elsewhere.
fn cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

fn time_read(path: &std::path::Path, observed: bool) -> (usize, f64) {
    let mut best = f64::INFINITY;
    let mut n = 0;
    for _ in 0..3 {
        let start = Instant::now();
        let cpu_start = cpu_ns();
        let reader = EventReader::open(path, &ReadOptions::default()).expect("open");
        let mut windower = WindowCollector::new(Windowing::ByChunks);
        let mut count = 0usize;
        let mut checksum = 0.0;
        for e in reader {
            if let Some(w) = windower.push(&e) {
                count += 1;
                checksum += if observed {
                    w.poses.last().map_or(0.0, |p| p.position[0])
                } else {
                    w.actions.as_ref().map_or(0.0, |a| a[0][0])
                };
            }
        }
        count += windower.finish().len();
        std::hint::black_box(checksum);
        let secs = match (cpu_start, cpu_ns()) {
            (Some(a), Some(b)) if b > a => (b - a) as f64 * 1e-9,
            _ => start.elapsed().as_secs_f64(),
        };
        best = best.min(secs);
        n = count;
    }
    (n, best)
}

fn main() {
    let windows: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200_000);
    let only = std::env::args().nth(2).unwrap_or_default();
    let dir = std::env::temp_dir();
    println!("{windows} windows of {OMEGA} actions; best of 3 reads, one thread, per CPU second");
    println!(
        "{:<34} {:>10} {:>14} {:>10}",
        "log", "MB", "windows/s", "MB/s"
    );
    for (kind, poses) in [
        ("cdr", false),
        ("cdr", true),
        ("json", false),
        ("json", true),
    ] {
        for c in [
            ChunkCompression::None,
            ChunkCompression::Lz4,
            ChunkCompression::Zstd,
        ] {
            let mode = if poses { "chunks+poses" } else { "chunks" };
            let name = format!("{kind} {mode} {c:?}");
            if !name.contains(only.as_str()) {
                continue;
            }
            let n = if kind == "json" { windows / 4 } else { windows };
            let path = dir.join(format!("adp-log-throughput-{kind}-{poses}-{c:?}.mcap"));
            if kind == "cdr" {
                cdr_log(&path, n, poses, c);
            } else {
                json_log(&path, n, poses, c);
            }
            let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0) as f64 / 1e6;
            let (count, secs) = time_read(&path, poses);
            println!(
                "{:<34} {:>10.1} {:>14.0} {:>10.0}",
                name,
                size,
                count as f64 / secs,
                size / secs
            );
            let _ = std::fs::remove_file(&path);
        }
    }
}
