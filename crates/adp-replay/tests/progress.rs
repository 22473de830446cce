//! A replay asks its [`Progress`] after each read whether to go on, and an error stops the
//! reading there: the wheel checks for Ctrl-C this way, by bytes read, so a log whose
//! records yield no events (a long run of metadata, a zero tail) is interrupted as
//! promptly as any other.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

use adp_replay::{Ignore, LogSource, Progress, ReplayOptions, replay_with_progress};

/// Says stop once `limit` bytes were read, and counts what it is told afterwards.
struct StopAfter {
    limit: u64,
    read: AtomicU64,
    stops: AtomicU64,
}

impl Progress for StopAfter {
    fn read(&self, bytes: u64) {
        self.read.fetch_add(bytes, Relaxed);
    }
    fn again(&self, _bytes: u64) {}
    fn go_on(&self) -> std::io::Result<()> {
        if self.read.load(Relaxed) < self.limit {
            return Ok(());
        }
        self.stops.fetch_add(1, Relaxed);
        Err(std::io::Error::other("stopped by the progress"))
    }
}

/// A log of 2 000 windows of 8 actions (several MB, many times what one read takes),
/// written to a file of this test's own (`name`), which the test removes.
fn example(name: &str) -> PathBuf {
    {
        let e = adp_testkit::synthetic::random(11, 2000, 8);
        let options = adp_log::WriterOptions {
            compression: adp_log::ChunkCompression::None,
            chunk_size: 64 << 10,
            ..adp_log::WriterOptions::default()
        };
        let path = std::env::temp_dir().join(format!("adp-{name}-{}.mcap", std::process::id()));
        let mut w = adp_log::EpisodeWriter::create_with(&path, options).unwrap();
        w.write_pose(e.pose_times[0], e.poses[0].0, Some(e.poses[0].1))
            .unwrap();
        for (i, chunk) in e.chunks.iter().enumerate() {
            w.write_chunk(e.chunk_times[i], chunk).unwrap();
            for k in 1..=e.omega {
                let j = i * e.omega + k;
                w.write_pose(e.pose_times[j], e.poses[j].0, Some(e.poses[j].1))
                    .unwrap();
            }
        }
        w.finish().unwrap();
        path
    }
}

#[test]
fn a_progress_that_says_stop_ends_the_reading_at_once() {
    let path = example("progress-stop");
    let size = std::fs::metadata(&path).unwrap().len();
    for limit in [1, size / 4, size / 2] {
        let p = StopAfter {
            limit,
            read: AtomicU64::new(0),
            stops: AtomicU64::new(0),
        };
        let source = LogSource::Path(path.clone());
        let result =
            replay_with_progress(&source, &ReplayOptions::default(), &mut Ignore, Some(&p));
        let (read, stops) = (p.read.load(Relaxed), p.stops.load(Relaxed));
        // Asked once past the limit, and nothing read after that answer.
        assert_eq!(stops, 1, "limit {limit}: {result:?}");
        assert!(
            read >= limit && read < size,
            "limit {limit}: read {read} of {size}"
        );
        // The replay did not go on to a clean end as if nothing had been said.
        let clean = result
            .as_ref()
            .is_ok_and(|r| r.outcome() == adp_replay::Outcome::Success);
        assert!(!clean, "limit {limit}: {result:?}");
    }
    std::fs::remove_file(path).unwrap();
}

#[test]
fn a_progress_that_goes_on_reads_the_whole_file() {
    let path = example("progress-go-on");
    let size = std::fs::metadata(&path).unwrap().len();
    let p = StopAfter {
        limit: u64::MAX,
        read: AtomicU64::new(0),
        stops: AtomicU64::new(0),
    };
    let source = LogSource::Path(path.clone());
    let r =
        replay_with_progress(&source, &ReplayOptions::default(), &mut Ignore, Some(&p)).unwrap();
    assert_eq!(r.outcome(), adp_replay::Outcome::Success);
    assert_eq!(p.read.load(Relaxed), size);
    assert_eq!(p.stops.load(Relaxed), 0);
    std::fs::remove_file(path).unwrap();
}
