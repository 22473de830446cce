//! The replay's hot loop (gate loop → audit → JSON or CSV line) allocates nothing per window
//! once warm (a counting allocator).
#![allow(clippy::unwrap_used)]

use adp_cli::render::{csv, jsonl};
use adp_core::Gate;
use adp_core::config::Source;
use adp_log::PoseEvent;
use adp_replay::audit::{Audit, Logged, Replayed, Tolerance};
use adp_replay::engine::{Engine, Input};

#[global_allocator]
static GLOBAL: adp_testkit::alloc::Counting = adp_testkit::alloc::Counting;

const OMEGA: usize = 8;

fn chunk(i: usize) -> [[f64; 7]; OMEGA] {
    let mut c = [[0.0; 7]; OMEGA];
    for (k, a) in c.iter_mut().enumerate() {
        let s = 0.002 + 0.02 * (i as f64 / 5.0).sin().abs();
        let phase = (i * OMEGA + k) as f64 * 0.37;
        *a = [
            s * phase.cos(),
            s * phase.sin(),
            0.1 * s,
            0.001,
            0.0,
            0.0,
            1.0,
        ];
    }
    c
}

/// Runs `windows` windows through engine, audit and writers; returns the allocations made.
fn windows(engine: &mut Engine, audit: &mut Audit, from: usize, windows: usize) -> usize {
    let before = adp_testkit::alloc::allocations();
    let mut sink = std::io::sink();
    let mut p = [0.0f64; 3];
    for i in from..from + windows {
        let c = chunk(i);
        let t = (i * (OMEGA + 1)) as u64 * 1000;
        let mut records = [None, None];
        records[0] = engine
            .push(Input::Chunk {
                log_time: t,
                index: None,
                actions: &c,
            })
            .unwrap();
        for (k, a) in c.iter().enumerate() {
            for j in 0..3 {
                p[j] += a[j];
            }
            let r = engine
                .push(Input::Pose(PoseEvent {
                    log_time: t + k as u64 + 1,
                    step: None,
                    position: p,
                    orientation: Some([0.0, 0.0, 0.0, 1.0]),
                }))
                .unwrap();
            records[1] = records[1].or(r);
        }
        for r in records.into_iter().flatten() {
            // The log's own copy of the decision arrives too, and agrees.
            audit.logged(Logged {
                window: r.decision.window,
                log_time: r.log_time,
                state: r.decision.state,
                reason: Some(r.decision.reason),
                delta: r.decision.delta,
            });
            audit.replayed(Replayed::from_decision(r.log_time, &r.decision));
            jsonl::write_line(&mut sink, &r, None).unwrap();
            csv::write_row(&mut sink, &r, None).unwrap();
        }
    }
    adp_testkit::alloc::allocations() - before
}

#[test]
fn the_hot_loop_allocates_nothing_per_window() {
    for (preset, mode) in [
        ("official", Source::Observed),
        ("official-avg", Source::Observed),
        ("paper", Source::Commanded),
        ("official", Source::Commanded),
    ] {
        let mut engine = Engine::new(Gate::preset(preset).unwrap(), mode, None);
        let mut audit = Audit::new(Tolerance::default());
        // Warm up: buffers reach their size, the seen-window bitset its first words.
        windows(&mut engine, &mut audit, 0, 64);
        let n = windows(&mut engine, &mut audit, 64, 2000);
        // The audit's bitset of logged windows grows by one word per 64 windows, in
        // amortised doublings: a handful of allocations over 2000 windows, none per window.
        assert!(n <= 8, "{preset}/{mode:?}: {n} allocations in 2000 windows");
        let report = audit.finish(false);
        assert!(report.agrees());
        // Observed windows close at the next chunk: the last one is still open.
        let closed = if mode == Source::Observed { 2063 } else { 2064 };
        assert_eq!(report.compared, closed);
    }
}
