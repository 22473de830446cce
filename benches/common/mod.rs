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

/// A bench binary's `main`: the criterion groups, then the paired table, which runs alone
/// with the filter `paired` (`cargo bench --bench NAME -- paired`) and is skipped by
/// `cargo test --benches` and `--list`.
pub fn main(criterion_groups: fn(), paired_table: fn()) {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let filters: Vec<&String> = args.iter().filter(|a| !a.starts_with('-')).collect();
    let testing = args.iter().any(|a| a == "--test" || a == "--list");
    let paired_only = filters.iter().any(|f| f.as_str() == "paired");
    if !paired_only {
        criterion_groups();
        criterion::Criterion::default()
            .configure_from_args()
            .final_summary();
    }
    if !testing && (filters.is_empty() || paired_only) {
        paired_table();
    }
}
