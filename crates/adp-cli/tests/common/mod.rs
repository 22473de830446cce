//! Shared helpers of the end-to-end tests: synthetic episodes, logs written in both
//! encodings (the project's JSON through adp-log's writer; ROS 2 CDR through the mcap
//! crate and a small CDR encoder here), the built binary run with a timeout, and a gate
//! run in-process on the same inputs as the independent reference.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::io::{Cursor, Read};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use adp_core::{Decision, Gate, GateConfig};
use adp_log::{ChunkCompression, EpisodeWriter, LogMetadata, LoggedDecision, WriterOptions};

/// A synthetic episode: chunks and the poses observed while executing them.
#[derive(Debug, Clone)]
pub struct Episode {
    pub omega: usize,
    pub chunks: Vec<Vec<[f64; 7]>>,
    /// Start pose, then one after each action.
    pub poses: Vec<([f64; 3], [f64; 4])>,
    /// Log time of each chunk, ns.
    pub chunk_times: Vec<u64>,
    /// Log time of each pose, ns.
    pub pose_times: Vec<u64>,
}

/// Seeded uniform numbers in [−1, 1] (SplitMix64).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x1234_5678_9ABC_DEF0)
    }
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// An episode of `windows` chunks of ω: speeds that rise and fall in phases, so that both
/// states and streak resets occur; observed poses follow the commands with a lag.
pub fn episode(seed: u64, windows: usize, omega: usize) -> Episode {
    let mut rng = Rng::new(seed);
    let mut chunks = Vec::new();
    let mut pos = [0.4, 0.0, 0.3];
    let mut target = pos;
    let mut poses = vec![(pos, [0.0, 0.0, 0.0, 1.0])];
    let mut t = 1_000_000_000u64;
    let mut pose_times = vec![t];
    let mut chunk_times = Vec::new();
    for w in 0..windows {
        let phase = (w as f64 / 6.0).sin().abs();
        let speed = 0.002 + 0.02 * phase * (1.0 + 0.2 * rng.next());
        let dir = [rng.next(), rng.next(), 0.3 * rng.next()];
        let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2])
            .sqrt()
            .max(1e-9);
        t += 20_000_000;
        chunk_times.push(t);
        let mut chunk = Vec::new();
        for _ in 0..omega {
            let v = [
                dir[0] / n * speed + 0.0005 * rng.next(),
                dir[1] / n * speed + 0.0005 * rng.next(),
                dir[2] / n * speed + 0.0005 * rng.next(),
            ];
            chunk.push([v[0], v[1], v[2], 0.001 * rng.next(), 0.0, 0.0, 1.0]);
            for i in 0..3 {
                target[i] += v[i];
                pos[i] += 0.8 * (target[i] - pos[i]) + 0.0001 * rng.next();
            }
            t += 50_000_000;
            pose_times.push(t);
            poses.push((pos, [0.0, 0.0, 0.0, 1.0]));
        }
        chunks.push(chunk);
    }
    Episode {
        omega,
        chunks,
        poses,
        chunk_times,
        pose_times,
    }
}

/// The poses of window `w` (0-based) after its start pose.
pub fn window_poses(e: &Episode, w: usize) -> &[([f64; 3], [f64; 4])] {
    &e.poses[w * e.omega + 1..=(w + 1) * e.omega]
}

/// The gate run in-process on the episode's observed poses, window by window.
pub fn observed_decisions(e: &Episode, cfg: GateConfig) -> Vec<Decision> {
    let mut gate = Gate::new(cfg).unwrap();
    gate.observe(e.poses[0].0, Some(e.poses[0].1)).unwrap();
    (0..e.chunks.len())
        .map(|w| {
            for (p, q) in window_poses(e, w) {
                gate.observe(*p, Some(*q)).unwrap();
            }
            gate.close_window()
        })
        .collect()
}

/// The gate run in-process on the episode's commanded chunks.
pub fn commanded_decisions(e: &Episode, cfg: GateConfig) -> Vec<Decision> {
    let mut gate = Gate::new(cfg).unwrap();
    e.chunks
        .iter()
        .map(|c| gate.step(c.as_flattened()).unwrap())
        .collect()
}

/// What a JSON log holds besides chunks and poses.
#[derive(Default, Clone)]
pub struct JsonLog {
    /// Decisions logged at run time, each after its window's last pose.
    pub decisions: Vec<LoggedDecision>,
    /// Leave out the chunks (a poses-only log).
    pub no_chunks: bool,
    /// Leave out the poses.
    pub no_poses: bool,
    /// MCAP chunk size (small values make many chunks, for truncation tests).
    pub chunk_size: Option<u64>,
    /// Metadata entries.
    pub metadata: Vec<(String, String)>,
}

/// The episode as a log in the project's JSON format.
pub fn json_log(e: &Episode, opts: &JsonLog) -> Vec<u8> {
    let writer_options = WriterOptions {
        compression: ChunkCompression::Lz4,
        chunk_size: opts.chunk_size.unwrap_or(1 << 20),
        ..WriterOptions::default()
    };
    let mut w = EpisodeWriter::with_options(Cursor::new(Vec::new()), writer_options).unwrap();
    if !opts.metadata.is_empty() {
        let mut m = LogMetadata::new();
        for (k, v) in &opts.metadata {
            m = m.with(k.clone(), v.clone());
        }
        w.write_metadata(&m).unwrap();
    }
    if !opts.no_poses {
        w.write_pose(e.pose_times[0], e.poses[0].0, Some(e.poses[0].1))
            .unwrap();
    }
    for (i, chunk) in e.chunks.iter().enumerate() {
        if !opts.no_chunks {
            w.write_chunk(e.chunk_times[i], chunk).unwrap();
        }
        let mut last = e.chunk_times[i];
        if !opts.no_poses {
            for k in 1..=e.omega {
                let j = i * e.omega + k;
                w.write_pose(e.pose_times[j], e.poses[j].0, Some(e.poses[j].1))
                    .unwrap();
                last = e.pose_times[j];
            }
        }
        if let Some(d) = opts.decisions.iter().find(|d| d.window == i as u64 + 2) {
            w.write_decision(last + 1_000_000, d).unwrap();
        }
    }
    w.finish().unwrap().into_inner()
}

/// A CDR encoder with ROS 2's alignment (XCDR1, little endian).
pub struct Cdr {
    buf: Vec<u8>,
}

impl Cdr {
    pub fn new() -> Self {
        Cdr {
            buf: vec![0, 1, 0, 0],
        }
    }
    fn align(&mut self, n: usize) {
        while (self.buf.len() - 4) % n != 0 {
            self.buf.push(0);
        }
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }
    pub fn finish(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.buf)
    }
}

/// A chunk as a `Float64MultiArray` with an `ω × 7` layout.
pub fn cdr_chunk(actions: &[[f64; 7]]) -> Vec<u8> {
    let mut c = Cdr::new();
    c.u32(2);
    c.string("steps")
        .u32(actions.len() as u32)
        .u32(actions.len() as u32 * 7);
    c.string("action").u32(7).u32(7);
    c.u32(0);
    c.u32(actions.len() as u32 * 7);
    for a in actions {
        for v in a {
            c.f64(*v);
        }
    }
    c.finish()
}

/// A pose as a `PoseStamped`.
pub fn cdr_pose(t: u64, p: [f64; 3], q: [f64; 4]) -> Vec<u8> {
    let mut c = Cdr::new();
    c.i32((t / 1_000_000_000) as i32)
        .u32((t % 1_000_000_000) as u32)
        .string("world");
    for v in p {
        c.f64(v);
    }
    for v in q {
        c.f64(v);
    }
    c.finish()
}

/// The episode as a ROS 2 log: `/policy/actions` (Float64MultiArray) and `/robot/ee_pose`
/// (PoseStamped), CDR-encoded.
pub fn cdr_log(e: &Episode) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(16 * 1024))
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let s_actions = w
        .add_schema(
            "std_msgs/msg/Float64MultiArray",
            "ros2msg",
            adp_testkit::ros2::multiarray_definition("float64").as_bytes(),
        )
        .unwrap();
    let s_pose = w
        .add_schema(
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            adp_testkit::ros2::pose_stamped_definition().as_bytes(),
        )
        .unwrap();
    let none = BTreeMap::new();
    let c_actions = w
        .add_channel(s_actions, "/policy/actions", "cdr", &none)
        .unwrap();
    let c_pose = w
        .add_channel(s_pose, "/robot/ee_pose", "cdr", &none)
        .unwrap();
    let mut seq = 0;
    let mut put = |w: &mut mcap::Writer<Cursor<Vec<u8>>>, ch: u16, t: u64, data: &[u8]| {
        seq += 1;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: seq,
                log_time: t,
                publish_time: t,
            },
            data,
        )
        .unwrap();
    };
    put(
        &mut w,
        c_pose,
        e.pose_times[0],
        &cdr_pose(e.pose_times[0], e.poses[0].0, e.poses[0].1),
    );
    for (i, chunk) in e.chunks.iter().enumerate() {
        put(&mut w, c_actions, e.chunk_times[i], &cdr_chunk(chunk));
        for k in 1..=e.omega {
            let j = i * e.omega + k;
            put(
                &mut w,
                c_pose,
                e.pose_times[j],
                &cdr_pose(e.pose_times[j], e.poses[j].0, e.poses[j].1),
            );
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// A temporary directory for one test, removed when dropped.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!(
            "adp-cli-test-{name}-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
    pub fn file(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }
    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// What a run of the binary gave.
#[derive(Debug)]
pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

/// Runs the built binary with a 60 s limit; a hang or a panic fails the test.
pub fn run<I, S>(args: I) -> Run
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let args: Vec<std::ffi::OsString> = args.into_iter().map(|a| a.as_ref().into()).collect();
    let mut child = Command::new(env!("CARGO_BIN_EXE_adp-cli"))
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn adp-cli");
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        out.read_to_string(&mut s).unwrap();
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        err.read_to_string(&mut s).unwrap();
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("adp-cli {args:?} hung");
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let run = Run {
        code: status.code().unwrap_or(-1),
        stdout: t_out.join().unwrap(),
        stderr: t_err.join().unwrap(),
    };
    assert!(
        !run.stderr.contains("panicked"),
        "adp-cli {args:?} panicked:\n{}",
        run.stderr
    );
    assert_ne!(run.code, 101, "adp-cli {args:?} panicked");
    run
}

/// The JSON Lines of a run's stdout.
pub fn json_lines(stdout: &str) -> Vec<serde_json::Value> {
    stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

/// Checks one JSON line against a decision made in-process (δ and thresholds bit for bit).
pub fn assert_line(line: &serde_json::Value, d: &Decision) {
    assert_eq!(line["window"], d.window, "{line}");
    assert_eq!(line["closed_window"], d.window - 1, "{line}");
    assert_eq!(line["state"], d.state.as_str(), "{line}");
    assert_eq!(line["reason"], d.reason.as_str(), "{line}");
    assert_eq!(line["delta"].as_f64(), d.delta, "{line}");
    let t = &line["thresholds"];
    assert_eq!(t["mean"].as_f64(), d.thresholds.mean, "{line}");
    assert_eq!(t["ema"].as_f64(), d.thresholds.ema, "{line}");
    assert_eq!(t["max"].as_f64(), d.thresholds.max, "{line}");
    assert_eq!(t["min"].as_f64(), d.thresholds.min, "{line}");
    assert_eq!(line["raw"].as_str(), d.raw.map(|s| s.as_str()), "{line}");
    assert_eq!(line["streak"], d.streak, "{line}");
}

/// Every `.mcap` file under the conformance folder; `None` (said on stderr) without it.
pub fn conformance_files() -> Option<Vec<PathBuf>> {
    adp_testkit::conformance_files("mcap")
}
