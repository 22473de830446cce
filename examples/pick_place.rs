//! Prints the gate's per-window decisions on the bundled synthetic pick-and-place episode
//! under the `official` preset (observed poses) and the `paper` preset (commanded chunks).
//!
//! ```text
//! cargo run --example pick_place
//! ```

use adp::core::{Decision, Gate};
use adp_testkit::synthetic::pick_and_place;

fn main() -> Result<(), adp::core::Error> {
    let episode = pick_and_place(7);
    let mut official = Gate::preset("official")?;
    let mut paper = Gate::preset("paper")?;
    println!(
        "synthetic pick-and-place: {} chunks of ω = {}",
        episode.chunks.len(),
        episode.omega
    );
    println!(
        "{:>6}  {:<9}  {:>9}  {:<7} {:<20}  {:>9}  {:<7} {:<20}",
        "window", "phase", "official δ", "next", "reason", "paper δ", "next", "reason"
    );
    let first = episode.poses[0];
    official.observe(first.position, Some(first.orientation))?;
    let (mut pruned_official, mut pruned_paper) = (0, 0);
    for (i, (chunk, phase)) in episode.chunks.iter().zip(&episode.phases).enumerate() {
        for p in &episode.poses[i * episode.omega + 1..=(i + 1) * episode.omega] {
            official.observe(p.position, Some(p.orientation))?;
        }
        pruned_official += usize::from(official.state().is_pruned());
        pruned_paper += usize::from(paper.state().is_pruned());
        let a = official.close_window();
        let b = paper.step(chunk)?;
        println!("{:>6}  {:<9}  {}  {}", i + 1, phase, cells(&a), cells(&b));
    }
    let n = episode.chunks.len() as f64;
    println!(
        "pruned share γ: official {:.2}, paper {:.2}",
        pruned_official as f64 / n,
        pruned_paper as f64 / n
    );
    Ok(())
}

fn cells(d: &Decision) -> String {
    let delta = d.delta.map_or("-".to_string(), |v| format!("{v:.5}"));
    format!(
        "{delta:>9}  {:<7} {:<20}",
        d.state.as_str(),
        d.reason.as_str()
    )
}
