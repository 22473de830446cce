//! Writes the bundled synthetic pick-and-place episode as an MCAP log in the project's
//! format, the way a policy loop logs a run:
//!
//! - an `adp` metadata record (`preset = official`, `omega = 8`, the episode's name);
//! - the end effector's start pose, then for each window its action chunk (when the policy
//!   decodes it) and the pose observed after each executed action (20 Hz control);
//! - after each window, the decision an `official` gate made from the observed poses, at
//!   run time, before the next chunk is decoded.
//!
//! Replaying the log with the same preset reproduces every logged decision, so the audit
//! agrees:
//!
//! ```text
//! cargo run --example generate_pick_place -- examples/pick_place.mcap
//! cargo run -p adp-cli --release -- replay examples/pick_place.mcap
//! ```

use adp::core::Gate;
use adp::log::{EpisodeWriter, LogMetadata, LoggedDecision, WriterOptions};
use adp_testkit::synthetic::pick_and_place;

/// Nanoseconds per control step (20 Hz).
const STEP_NS: u64 = 50_000_000;
/// Time the policy takes to decode a chunk.
const DECODE_NS: u64 = 30_000_000;
/// Time the gate takes to decide, after the window's last pose.
const DECIDE_NS: u64 = 1_000_000;
/// The episode starts at this log time (an arbitrary wall-clock instant).
const START_NS: u64 = 1_700_000_000_000_000_000;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "examples/pick_place.mcap".to_string());
    let seed = 7;
    let episode = pick_and_place(seed);
    let options = WriterOptions {
        chunk_frame: Some("body".into()),
        chunk_rotation: Some("euler_xyz".into()),
        ..WriterOptions::default()
    };
    let mut w = EpisodeWriter::create_with(&path, options)?;
    w.write_metadata(
        &LogMetadata::new()
            .with("preset", "official")
            .with("omega", episode.omega.to_string())
            .with(
                "episode",
                format!("synthetic pick-and-place, seed {seed} (adp_testkit::synthetic)"),
            ),
    )?;
    let mut gate = Gate::preset("official")?;
    let mut t = START_NS;
    let start = episode.poses[0];
    w.write_pose(t, start.position, Some(start.orientation))?;
    gate.observe(start.position, Some(start.orientation))?;
    let mut pruned = 0;
    for (i, chunk) in episode.chunks.iter().enumerate() {
        t += DECODE_NS;
        w.write_chunk_flat(t, chunk)?;
        pruned += usize::from(gate.state().is_pruned());
        for p in &episode.poses[i * episode.omega + 1..=(i + 1) * episode.omega] {
            t += STEP_NS;
            w.write_pose(t, p.position, Some(p.orientation))?;
            gate.observe(p.position, Some(p.orientation))?;
        }
        let decision = gate.close_window();
        t += DECIDE_NS;
        w.write_decision(t, &LoggedDecision::from(&decision))?;
    }
    w.finish()?;
    println!(
        "wrote {path}: {} windows of ω = {}, {} poses, {} ran pruned (official gate, observed poses)",
        episode.chunks.len(),
        episode.omega,
        episode.poses.len(),
        pruned
    );
    Ok(())
}
