//! Selector benchmarks at OpenVLA-OFT shapes (Llama-2-7B layer 0: D = 4096, 32 heads of
//! 128, 35 text tokens, 512 vision tokens as 2 views × 256, f32), each beside its floor:
//! a streaming sum over the same bytes (`adp_core::score::floor::stream_sum`, same SIMD and
//! threading as the scoring pass), measured in the same run.
//!
//! ```text
//! cargo bench --bench selector            # criterion rows, then the paired table
//! cargo bench --bench selector -- paired  # the paired table only
//! cargo bench --bench selector -- --quick # shorter criterion runs
//! ```
//!
//! Criterion rows (`group/function`):
//! - `selector/projections/{oft-7b,floor}`: scores from `Q`, `K`; the floor reads `K`;
//! - `selector/query/build/{oft-7b,floor}`: a query from text states and `W_Q`, `W_K`;
//!   the floor reads `W_Q` and `W_K`;
//! - `selector/query/score/{oft-7b,floor}`: one step with a built query; the floor reads
//!   the vision states;
//! - `selector/naive/hidden/oft-7b`: the naive path from hidden states (both
//!   projections and per-head `Q·Kᵀ`), against which `query/score` is compared;
//! - `selector/select/512`: selection alone on 512 scores (2 views, split 0.4:0.6,
//!   ρ = 0.5), with a prepared plan and with the plan built per call;
//! - `.../gqa-32x8` and `.../gqa-32x8/floor`: the same with 8 key heads.
//!
//! The paired table times each operation and its floor in alternation, many rounds,
//! and reports the median of the per-round ratios: on a shared machine, load from other
//! processes then hits both sides of a ratio alike.

mod common;

use std::hint::black_box;
use std::time::Duration;

use adp::core::score::floor::stream_sum;
use adp::core::score::{Heads, LayerWeights, Query, naive, score_projections};
use adp::core::select::SelectConfig;
use criterion::{BenchmarkGroup, Criterion, Throughput, criterion_group, measurement::WallTime};

const HIDDEN: usize = 4096;
const TEXT: usize = 35;
const VISION: usize = 512;
const OFT: Heads = Heads::mha(32, 128);
const GQA: Heads = Heads::gqa(32, 8, 128);

/// Deterministic values in [-scale, scale).
fn data(len: usize, seed: u64, scale: f32) -> Vec<f32> {
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..len)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

fn bytes(floats: usize) -> Throughput {
    Throughput::Bytes((floats * std::mem::size_of::<f32>()) as u64)
}

fn group<'a>(c: &'a mut Criterion, name: &str) -> BenchmarkGroup<'a, WallTime> {
    let mut group = c.benchmark_group(name);
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    group
}

struct Shapes {
    text: Vec<f32>,
    vision: Vec<f32>,
    w_q: Vec<f32>,
    w_k: Vec<f32>,
    w_k_gqa: Vec<f32>,
    gamma: Vec<f32>,
}

impl Shapes {
    fn new() -> Self {
        let scale = 1.0 / (HIDDEN as f32).sqrt();
        Self {
            text: data(TEXT * HIDDEN, 1, 1.0),
            vision: data(VISION * HIDDEN, 2, 1.0),
            w_q: data(OFT.q_dim() * HIDDEN, 3, scale),
            w_k: data(OFT.kv_dim() * HIDDEN, 4, scale),
            w_k_gqa: data(GQA.kv_dim() * HIDDEN, 5, scale),
            gamma: data(HIDDEN, 6, 0.5).iter().map(|g| 1.0 + g).collect(),
        }
    }

    fn weights(&self, gqa: bool) -> LayerWeights<'_> {
        let w_k = if gqa { &self.w_k_gqa } else { &self.w_k };
        LayerWeights::new(&self.w_q, w_k).with_norm(&self.gamma, 1e-5)
    }
}

fn bench(c: &mut Criterion) {
    let s = Shapes::new();

    // Scores from projections.
    {
        let q = data(TEXT * OFT.q_dim(), 7, 1.0);
        let k = data(VISION * OFT.kv_dim(), 8, 1.0);
        let k_gqa = data(VISION * GQA.kv_dim(), 9, 1.0);
        let mut g = group(c, "selector/projections");
        g.throughput(bytes(k.len()));
        g.bench_function("oft-7b", |b| {
            b.iter(|| score_projections(black_box(&q), TEXT, black_box(&k), VISION, OFT))
        });
        g.bench_function("floor", |b| b.iter(|| stream_sum(black_box(&k))));
        g.throughput(bytes(k_gqa.len()));
        g.bench_function("gqa-32x8", |b| {
            b.iter(|| score_projections(black_box(&q), TEXT, black_box(&k_gqa), VISION, GQA))
        });
        g.bench_function("gqa-32x8/floor", |b| {
            b.iter(|| stream_sum(black_box(&k_gqa)))
        });
        g.finish();
    }

    // Building a query from text states and one layer's weights.
    {
        let mut g = group(c, "selector/query");
        g.throughput(bytes(s.w_q.len() + s.w_k.len()));
        g.bench_function("build/oft-7b", |b| {
            b.iter(|| Query::build(black_box(&s.text), TEXT, s.weights(false), OFT))
        });
        g.bench_function("build/floor", |b| {
            b.iter(|| stream_sum(black_box(&s.w_q)) + stream_sum(black_box(&s.w_k)))
        });
        g.throughput(bytes(s.w_q.len() + s.w_k_gqa.len()));
        g.bench_function("build/gqa-32x8", |b| {
            b.iter(|| Query::build(black_box(&s.text), TEXT, s.weights(true), GQA))
        });
        g.bench_function("build/gqa-32x8/floor", |b| {
            b.iter(|| stream_sum(black_box(&s.w_q)) + stream_sum(black_box(&s.w_k_gqa)))
        });

        // One step with a built query.
        let query = Query::build(&s.text, TEXT, s.weights(false), OFT).expect("query");
        let query_gqa = Query::build(&s.text, TEXT, s.weights(true), GQA).expect("query");
        let mut out = vec![0.0_f32; VISION];
        g.throughput(bytes(s.vision.len()));
        g.bench_function("score/oft-7b", |b| {
            b.iter(|| query.score(black_box(&s.vision), VISION, &mut out))
        });
        g.bench_function("score/floor", |b| {
            b.iter(|| stream_sum(black_box(&s.vision)))
        });
        g.bench_function("score/gqa-32x8", |b| {
            b.iter(|| query_gqa.score(black_box(&s.vision), VISION, &mut out))
        });
        g.finish();
    }

    // The naive path: both projections and per-head Q·Kᵀ.
    {
        let mut g = c.benchmark_group("selector/naive");
        g.sample_size(10)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(5));
        g.bench_function("hidden/oft-7b", |b| {
            b.iter(|| {
                naive::score_hidden(
                    black_box(&s.text),
                    TEXT,
                    black_box(&s.vision),
                    VISION,
                    s.weights(false),
                    OFT,
                )
            })
        });
        g.finish();
    }

    // Selection alone.
    {
        let scores = data(VISION, 10, 1.0);
        let config = SelectConfig {
            ratio: 0.5,
            split: Some(vec![0.4, 0.6]),
            views: Some(vec![256, 256]),
            ..SelectConfig::default()
        };
        let plan = config.plan(VISION).expect("plan");
        let mut g = group(c, "selector/select");
        g.bench_function("512", |b| b.iter(|| plan.select(black_box(&scores))));
        g.bench_function("512/plan-included", |b| {
            b.iter(|| adp::core::select::select(black_box(&scores), black_box(&config)))
        });
        g.finish();
    }
}

/// Times `op` and `floor` in alternation for `rounds` rounds; prints the medians and the
/// median of the per-round ratios as one table row.
fn paired<A, B>(name: &str, rounds: usize, op: impl FnMut() -> A, floor: impl FnMut() -> B) {
    let common::Paired { op, floor, ratio } = common::paired(rounds, op, floor);
    let show = |seconds: f64| {
        if seconds >= 1e-3 {
            format!("{:.2} ms", seconds * 1e3)
        } else {
            format!("{:.1} µs", seconds * 1e6)
        }
    };
    println!("| {name} | {} | {} | {ratio:.2} |", show(op), show(floor));
}

fn paired_table() {
    let s = Shapes::new();
    let q = data(TEXT * OFT.q_dim(), 7, 1.0);
    let k = data(VISION * OFT.kv_dim(), 8, 1.0);
    let k_gqa = data(VISION * GQA.kv_dim(), 9, 1.0);
    let query = Query::build(&s.text, TEXT, s.weights(false), OFT).expect("query");
    let query_gqa = Query::build(&s.text, TEXT, s.weights(true), GQA).expect("query");
    let mut out = vec![0.0_f32; VISION];
    let mut out_gqa = vec![0.0_f32; VISION];
    println!("\n| paired: op and floor in alternation, medians | op | floor | op / floor |");
    println!("|---|---|---|---|");
    paired(
        "projections/oft-7b vs reading K",
        400,
        || score_projections(black_box(&q), TEXT, black_box(&k), VISION, OFT),
        || stream_sum(black_box(&k)),
    );
    paired(
        "projections/gqa-32x8 vs reading K",
        400,
        || score_projections(black_box(&q), TEXT, black_box(&k_gqa), VISION, GQA),
        || stream_sum(black_box(&k_gqa)),
    );
    paired(
        "query/build/oft-7b vs reading W_Q, W_K",
        40,
        || Query::build(black_box(&s.text), TEXT, s.weights(false), OFT),
        || stream_sum(black_box(&s.w_q)) + stream_sum(black_box(&s.w_k)),
    );
    paired(
        "query/build/gqa-32x8 vs reading W_Q, W_K",
        40,
        || Query::build(black_box(&s.text), TEXT, s.weights(true), GQA),
        || stream_sum(black_box(&s.w_q)) + stream_sum(black_box(&s.w_k_gqa)),
    );
    paired(
        "query/score/oft-7b vs reading the vision states",
        400,
        || query.score(black_box(&s.vision), VISION, &mut out),
        || stream_sum(black_box(&s.vision)),
    );
    paired(
        "query/score/gqa-32x8 vs reading the vision states",
        400,
        || query_gqa.score(black_box(&s.vision), VISION, &mut out_gqa),
        || stream_sum(black_box(&s.vision)),
    );
    let mut out = vec![0.0_f32; VISION];
    paired(
        "naive/hidden/oft-7b vs query/score/oft-7b",
        7,
        || {
            naive::score_hidden(
                black_box(&s.text),
                TEXT,
                black_box(&s.vision),
                VISION,
                s.weights(false),
                OFT,
            )
        },
        || query.score(black_box(&s.vision), VISION, &mut out),
    );
}

criterion_group!(benches, bench);

fn main() {
    common::main(benches, paired_table);
}
