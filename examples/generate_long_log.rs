//! Writes a long observed-and-commanded log for soak tests of `adp-cli replay`: the
//! synthetic pick-and-place episode repeated back to back (one continuous trajectory
//! of chunks and poses, no decisions), until the file reaches the requested size.
//!
//! ```text
//! cargo run --release --example generate_long_log -- OUT.mcap 3000        # ≈ 3000 MB, zstd
//! cargo run --release --example generate_long_log -- OUT.mcap 3000 lz4    # lz4 chunks
//! ```

use std::time::Instant;

use adp::log::{ChunkCompression, EpisodeWriter, WriterOptions};
use adp_testkit::synthetic::pick_and_place;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = args
        .next()
        .ok_or("usage: generate_long_log OUT.mcap [MEGABYTES]")?;
    let megabytes: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(3000);
    let compression = match args.next().as_deref() {
        None | Some("zstd") => ChunkCompression::Zstd,
        Some("lz4") => ChunkCompression::Lz4,
        Some("none") => ChunkCompression::None,
        Some(other) => return Err(format!("compression: zstd, lz4 or none, not {other:?}").into()),
    };
    let started = Instant::now();
    let options = WriterOptions {
        compression,
        ..WriterOptions::default()
    };
    let mut writer = EpisodeWriter::create_with(&out, options)?;
    let mut t = 0u64;
    let mut windows = 0u64;
    let mut offset = [0.0f64; 3];
    let mut seed = 0;
    'outer: loop {
        let episode = pick_and_place(seed);
        seed += 1;
        let first = episode.poses[0].position;
        if seed == 1 {
            writer.write_pose(t, first, Some(episode.poses[0].orientation))?;
        }
        for (i, chunk) in episode.chunks.iter().enumerate() {
            t += 1_000_000;
            writer.write_chunk_flat(t, chunk)?;
            for p in &episode.poses[i * episode.omega + 1..=(i + 1) * episode.omega] {
                t += 1_000_000;
                let pos = [
                    p.position[0] - first[0] + offset[0],
                    p.position[1] - first[1] + offset[1],
                    p.position[2] - first[2] + offset[2],
                ];
                writer.write_pose(t, pos, Some(p.orientation))?;
            }
            windows += 1;
        }
        if let Some(last) = episode.poses.last() {
            for k in 0..3 {
                offset[k] += last.position[k] - first[k];
            }
        }
        if seed % 64 == 0 {
            writer.flush()?;
            let size = std::fs::metadata(&out)?.len();
            if size >= megabytes << 20 {
                break 'outer;
            }
        }
    }
    writer.finish()?;
    let size = std::fs::metadata(&out)?.len();
    eprintln!(
        "wrote {out}: {windows} windows, {:.0} MB in {:.1} s",
        size as f64 / 1e6,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
