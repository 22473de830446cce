//! Gate benchmarks: one window of ω = 8, commanded (`step`) and observed (`observe` × 8 +
//! `close_window`), in ns per window.
//!
//! ```text
//! cargo bench --bench gate
//! ```

#![allow(clippy::unwrap_used)] // benchmark set-up on fixed inputs

use std::hint::black_box;
use std::time::Duration;

use adp::core::motion::Distance;
use adp::core::{Gate, GateConfig};
use criterion::{Criterion, criterion_group, criterion_main};

const OMEGA: usize = 8;
const CHUNKS: usize = 64;

fn chunks() -> Vec<Vec<f64>> {
    (0..CHUNKS)
        .map(|i| {
            (0..OMEGA * 7)
                .map(|j| ((i * 56 + j) as f64 * 0.37).sin() * 0.02)
                .collect()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let chunks = chunks();
    let mut group = c.benchmark_group("gate/window");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));

    let configs = [
        ("commanded/paper-arc", GateConfig::preset("paper").unwrap()),
        ("commanded/body-net-fk", {
            let mut c = GateConfig::preset("paper").unwrap();
            c.distance = Distance::Net;
            c
        }),
    ];
    for (name, cfg) in configs {
        let mut gate = Gate::new(cfg).unwrap();
        let mut i = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                i = (i + 1) % CHUNKS;
                black_box(gate.step(black_box(&chunks[i])).unwrap())
            })
        });
    }

    let mut gate = Gate::preset("official").unwrap();
    let mut p = [0.0f64; 3];
    gate.observe(p, None).unwrap();
    let mut i = 0;
    group.bench_function("observed/official-net", |b| {
        b.iter(|| {
            i = (i + 1) % CHUNKS;
            for s in chunks[i].chunks_exact(7) {
                p = [p[0] + s[0], p[1] + s[1], p[2] + s[2]];
                gate.observe(black_box(p), None).unwrap();
            }
            black_box(gate.close_window())
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
