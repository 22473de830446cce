//! Shared by the benchmarks: timing an operation beside its floor in alternation.

use std::hint::black_box;
use std::time::Instant;

/// Medians of a paired timing, in seconds, and the median of the per-round ratios.
pub struct Paired {
    /// Median time of the operation.
    pub op: f64,
    /// Median time of its floor.
    pub floor: f64,
    /// Median of `op / floor` over the rounds.
    pub ratio: f64,
}

/// Times `op` and `floor` in alternation for `rounds` rounds, so that load from other
/// processes hits both sides of each ratio alike.
pub fn paired<A, B>(
    rounds: usize,
    mut op: impl FnMut() -> A,
    mut floor: impl FnMut() -> B,
) -> Paired {
    let (mut ops, mut floors, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds {
        let start = Instant::now();
        black_box(op());
        let t_op = start.elapsed().as_secs_f64();
        let start = Instant::now();
        black_box(floor());
        let t_floor = start.elapsed().as_secs_f64();
        ops.push(t_op);
        floors.push(t_floor);
        ratios.push(t_op / t_floor);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Paired {
        op: median(&mut ops),
        floor: median(&mut floors),
        ratio: median(&mut ratios),
    }
}
