//! Shared helpers of the end-to-end tests: synthetic episodes, logs written in both
//! encodings (the project's JSON through adp-log's writer; ROS 2 CDR through the mcap
//! crate and adp-testkit's CDR encoder), the built binary run (a panic fails), and a gate
//! run in-process on the same inputs as the independent reference.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::io::{Cursor, Read};
use std::path::PathBuf;
use std::process::{Command, Stdio};

use adp_core::{Decision, Gate, GateConfig};
use adp_log::{ChunkCompression, EpisodeWriter, LogMetadata, LoggedDecision, WriterOptions};

#[allow(unused_imports)] // not every test file uses them
pub use adp_testkit::rng::Rng;
#[allow(unused_imports)]
pub use adp_testkit::synthetic::TimedEpisode as Episode;

/// The random episode of `adp_testkit::synthetic::random`.
pub fn episode(seed: u64, windows: usize, omega: usize) -> Episode {
    adp_testkit::synthetic::random(seed, windows, omega)
}

/// The poses of window `w` (0-based) after its start pose.
pub fn window_poses(e: &Episode, w: usize) -> &[([f64; 3], [f64; 4])] {
    e.window_poses(w)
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

/// A chunk as a `Float64MultiArray` with an `ω × 7` layout.
pub fn cdr_chunk(actions: &[[f64; 7]]) -> Vec<u8> {
    let n = actions.len() as u32;
    let dims = [("steps", n, n * 7), ("action", 7, 7)];
    adp_testkit::cdr::float64_multiarray(false, &dims, 0, actions.as_flattened())
}

/// A pose as a `PoseStamped` in frame `world`.
pub fn cdr_pose(t: u64, p: [f64; 3], q: [f64; 4]) -> Vec<u8> {
    let (sec, nanosec) = ((t / 1_000_000_000) as i32, (t % 1_000_000_000) as u32);
    adp_testkit::cdr::pose_stamped(false, sec, nanosec, "world", p, q)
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

/// Runs the built binary; a panic fails the test.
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
    // A hang is left to the harness's timeout: no verdict here depends on the clock.
    let status = child.wait().unwrap();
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

/// Waits for `child` to exit, naming `what` should waiting fail. No verdict depends on
/// the clock: a child that hangs is left to the test harness's timeout.
pub fn wait(child: &mut std::process::Child, what: &str) -> std::process::ExitStatus {
    child
        .wait()
        .unwrap_or_else(|e| panic!("{what}: cannot wait: {e}"))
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
    for (threshold, value) in d.thresholds.iter() {
        assert_eq!(t[threshold.name()].as_f64(), value, "{line}");
    }
    assert_eq!(line["raw"].as_str(), d.raw.map(|s| s.as_str()), "{line}");
    assert_eq!(line["streak"], d.streak, "{line}");
}

/// Every `.mcap` file under the conformance folder; `None` (said on stderr) without it.
pub fn conformance_files() -> Option<Vec<PathBuf>> {
    adp_testkit::conformance_files("mcap")
}
