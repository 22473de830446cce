//! Scoring (SPEC §5): the factorised paths against the naive path and against a slow
//! `f64` transcription of the equation, for multi-head, grouped-query and multi-query
//! attention, with and without biases and the input norm.

use adp_core::Error;
use adp_core::score::{
    Heads, LayerWeights, Query, RmsNorm, naive, score_hidden, score_projections,
    score_projections_into,
};
use adp_core::select::{SelectConfig, view_quotas};
use proptest::prelude::*;

/// splitmix64 → uniform in [-1, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }

    fn vec(&mut self, len: usize, scale: f32) -> Vec<f32> {
        (0..len).map(|_| self.next() * scale).collect()
    }

    /// `rows × dim` states shaped like a language model's: per-token scale between 0.2
    /// and 3, a shared mean direction, and a few outlier dimensions.
    fn states(&mut self, rows: usize, dim: usize) -> Vec<f32> {
        let mean = self.vec(dim, 0.5);
        let mut out = Vec::with_capacity(rows * dim);
        for _ in 0..rows {
            let scale = 1.6 + 1.4 * self.next();
            for (j, m) in mean.iter().enumerate() {
                let outlier = if j % 97 == 3 { 8.0 } else { 1.0 };
                out.push((self.next() + m) * scale * outlier);
            }
        }
        out
    }
}

/// Owned weights for one layer.
struct Layer {
    hidden: usize,
    heads: Heads,
    w_q: Vec<f32>,
    w_k: Vec<f32>,
    b_q: Option<Vec<f32>>,
    b_k: Option<Vec<f32>>,
    gamma: Option<Vec<f32>>,
    eps: f32,
}

impl Layer {
    fn new(rng: &mut Rng, hidden: usize, heads: Heads, bias: bool, norm: bool) -> Self {
        let scale = 1.0 / (hidden as f32).sqrt();
        Self {
            hidden,
            heads,
            w_q: rng.vec(heads.q_dim() * hidden, scale),
            w_k: rng.vec(heads.kv_dim() * hidden, scale),
            b_q: bias.then(|| rng.vec(heads.q_dim(), 0.5)),
            b_k: bias.then(|| rng.vec(heads.kv_dim(), 0.5)),
            gamma: norm.then(|| rng.vec(hidden, 0.5).iter().map(|g| 1.0 + g).collect()),
            eps: 1e-5,
        }
    }

    fn weights(&self) -> LayerWeights<'_> {
        LayerWeights {
            w_q: &self.w_q,
            w_k: &self.w_k,
            b_q: self.b_q.as_deref(),
            b_k: self.b_k.as_deref(),
            norm: self.gamma.as_deref().map(|weight| RmsNorm {
                weight,
                eps: self.eps,
            }),
        }
    }

    /// `n(x)·Wᵀ + b` in f64, one row.
    fn project_f64(&self, x: &[f32], w: &[f32], b: Option<&[f32]>, out_dim: usize) -> Vec<f64> {
        let d = self.hidden;
        let normed: Vec<f64> = match &self.gamma {
            Some(gamma) => {
                let ms = x.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / d as f64;
                let r = 1.0 / (ms + f64::from(self.eps)).sqrt();
                x.iter()
                    .zip(gamma)
                    .map(|(&v, &g)| f64::from(v) * r * f64::from(g))
                    .collect()
            }
            None => x.iter().map(|&v| f64::from(v)).collect(),
        };
        (0..out_dim)
            .map(|o| {
                let row = &w[o * d..(o + 1) * d];
                let dot: f64 = row
                    .iter()
                    .zip(&normed)
                    .map(|(&w, &x)| f64::from(w) * x)
                    .sum();
                dot + b.map_or(0.0, |b| f64::from(b[o]))
            })
            .collect()
    }

    /// SPEC §5 written out in f64: project every token, then the mean over heads and
    /// text tokens of `q_{t,h}·k_{v,h/(N_h/N_kv)} / √d`.
    fn scores_f64(&self, text: &[f32], vision: &[f32]) -> Vec<f64> {
        let d = self.hidden;
        let q: Vec<Vec<f64>> = text
            .chunks(d)
            .map(|x| self.project_f64(x, &self.w_q, self.b_q.as_deref(), self.heads.q_dim()))
            .collect();
        let k: Vec<Vec<f64>> = vision
            .chunks(d)
            .map(|x| self.project_f64(x, &self.w_k, self.b_k.as_deref(), self.heads.kv_dim()))
            .collect();
        projection_scores_f64(&q, &k, self.heads)
    }

    /// The same sum with every product `|q_j·k_j|` taken absolute: the size of the terms
    /// whose cancellation a float path cannot escape (its rounding error scales with it).
    fn magnitudes_f64(&self, text: &[f32], vision: &[f32]) -> Vec<f64> {
        let d = self.hidden;
        let abs = |x: &[f32], w: &[f32], b: Option<&[f32]>, out: usize| -> Vec<f64> {
            self.project_f64(x, w, b, out)
                .into_iter()
                .map(f64::abs)
                .collect()
        };
        let q: Vec<Vec<f64>> = text
            .chunks(d)
            .map(|x| abs(x, &self.w_q, self.b_q.as_deref(), self.heads.q_dim()))
            .collect();
        let k: Vec<Vec<f64>> = vision
            .chunks(d)
            .map(|x| abs(x, &self.w_k, self.b_k.as_deref(), self.heads.kv_dim()))
            .collect();
        projection_scores_f64(&q, &k, self.heads)
    }
}

fn projection_scores_f64(q: &[Vec<f64>], k: &[Vec<f64>], heads: Heads) -> Vec<f64> {
    let hd = heads.head_dim;
    let group = heads.heads / heads.kv_heads;
    k.iter()
        .map(|kv| {
            let mut total = 0.0;
            for qt in q {
                for h in 0..heads.heads {
                    let g = h / group;
                    let dot: f64 = (0..hd).map(|j| qt[h * hd + j] * kv[g * hd + j]).sum();
                    total += dot / (hd as f64).sqrt();
                }
            }
            total / (heads.heads * q.len()) as f64
        })
        .collect()
}

/// Largest `|a − b|` over the largest term magnitude `m` (see `Layer::magnitudes_f64`):
/// the error measure of a sum whose exact value may cancel to nearly 0.
fn cond_err(a: &[f32], b: &[f64], m: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = m.iter().fold(0.0_f64, |s, &x| s.max(x.abs()));
    a.iter()
        .zip(b)
        .map(|(&a, &b)| (f64::from(a) - b).abs())
        .fold(0.0, f64::max)
        / scale.max(1e-30)
}

/// Largest `|a − b|` over the largest `|b|`.
fn rel_err(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0_f64, |m, &x| m.max(x.abs()));
    a.iter()
        .zip(b)
        .map(|(&a, &b)| (f64::from(a) - b).abs())
        .fold(0.0, f64::max)
        / scale.max(1e-30)
}

fn widen(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| f64::from(v)).collect()
}

/// The kept sets must agree in every view, except where the `k`-th and `(k+1)`-th best
/// reference scores of that view lie within `1e-5` relative of each other.
fn assert_same_selection(fast: &[f32], reference: &[f32], views: &[usize], ratio: f64) {
    let cfg = SelectConfig {
        ratio,
        views: Some(views.to_vec()),
        split: Some(vec![0.4, 0.6]),
        ..SelectConfig::default()
    };
    let plan = cfg.plan(fast.len()).expect("plan");
    let a = plan.select(fast).expect("selection");
    let b = plan.select(reference).expect("selection");
    for (range, &quota) in plan.views().iter().zip(plan.quotas()) {
        let in_view = |kept: &[usize]| {
            kept.iter()
                .copied()
                .filter(|i| range.contains(i))
                .collect::<Vec<_>>()
        };
        if in_view(&a) == in_view(&b) {
            continue;
        }
        let mut sorted: Vec<f32> = reference[range.clone()].to_vec();
        sorted.sort_by(|x, y| y.total_cmp(x));
        let (kth, next) = (sorted[quota - 1], sorted[quota]);
        let gap = (kth - next).abs() / kth.abs().max(next.abs());
        assert!(
            gap <= 1e-5,
            "selections differ in view {range:?} though the boundary gap is {gap}"
        );
    }
}

#[test]
fn factorised_matches_the_equation_and_the_naive_path() {
    let mut rng = Rng(1);
    let shapes = [
        ("mha", 48, Heads::mha(4, 12)),
        ("gqa", 40, Heads::gqa(8, 2, 8)),
        ("mqa", 33, Heads::gqa(4, 1, 16)),
        ("narrow", 96, Heads::gqa(6, 3, 4)),
    ];
    for (name, hidden, heads) in shapes {
        for bias in [false, true] {
            for norm in [false, true] {
                let layer = Layer::new(&mut rng, hidden, heads, bias, norm);
                let (text_len, vision_len) = (5, 37);
                let text = rng.states(text_len, hidden);
                let vision = rng.states(vision_len, hidden);
                let want = layer.scores_f64(&text, &vision);

                let query = Query::build(&text, text_len, layer.weights(), heads).unwrap();
                let fast = query.scores(&vision, vision_len).unwrap();
                let hidden_path =
                    score_hidden(&text, text_len, &vision, vision_len, layer.weights(), heads)
                        .unwrap();
                let slow = naive::score_hidden(
                    &text,
                    text_len,
                    &vision,
                    vision_len,
                    layer.weights(),
                    heads,
                )
                .unwrap();
                let label = format!("{name} bias={bias} norm={norm}");
                assert!(
                    rel_err(&fast, &want) < 1e-5,
                    "{label}: factorised {}",
                    rel_err(&fast, &want)
                );
                assert!(
                    rel_err(&slow, &want) < 1e-5,
                    "{label}: naive {}",
                    rel_err(&slow, &want)
                );
                assert_eq!(fast, hidden_path, "{label}");
                assert_eq!(query.hidden(), hidden);
                assert_eq!(query.text_len(), text_len);
                assert_eq!(query.eps().is_some(), norm);
                assert_eq!(query.offset() != 0.0, bias);
            }
        }
    }
}

#[test]
fn projections_match_the_equation_and_the_naive_path() {
    let mut rng = Rng(2);
    for heads in [Heads::mha(4, 8), Heads::gqa(8, 2, 8), Heads::gqa(6, 1, 5)] {
        let (text_len, vision_len) = (7, 50);
        let q = rng.vec(text_len * heads.q_dim(), 2.0);
        let k = rng.vec(vision_len * heads.kv_dim(), 2.0);
        let rows = |x: &[f32], w: usize| x.chunks(w).map(widen).collect::<Vec<_>>();
        let want =
            projection_scores_f64(&rows(&q, heads.q_dim()), &rows(&k, heads.kv_dim()), heads);
        let fast = score_projections(&q, text_len, &k, vision_len, heads).unwrap();
        let slow = naive::score_projections(&q, text_len, &k, vision_len, heads).unwrap();
        assert!(
            rel_err(&fast, &want) < 1e-5,
            "{heads:?}: {}",
            rel_err(&fast, &want)
        );
        assert!(
            rel_err(&slow, &want) < 1e-5,
            "{heads:?}: {}",
            rel_err(&slow, &want)
        );
        let mut out = vec![f32::NAN; vision_len];
        score_projections_into(&q, text_len, &k, vision_len, heads, &mut out).unwrap();
        assert_eq!(out, fast);
    }
}

/// Larger shapes (D = 1024, 512 vision tokens as 2 × 256, 35 text tokens): the parallel
/// passes, the threaded matrix–vector products, and the kept indices.
#[test]
fn factorised_and_naive_agree_at_model_like_shapes() {
    let mut rng = Rng(3);
    let hidden = 1024;
    let (text_len, vision_len) = (35, 512);
    for heads in [Heads::mha(8, 128), Heads::gqa(8, 2, 128)] {
        for (bias, norm) in [(false, true), (true, true), (true, false)] {
            let layer = Layer::new(&mut rng, hidden, heads, bias, norm);
            let text = rng.states(text_len, hidden);
            let vision = rng.states(vision_len, hidden);
            let fast =
                score_hidden(&text, text_len, &vision, vision_len, layer.weights(), heads).unwrap();
            let slow =
                naive::score_hidden(&text, text_len, &vision, vision_len, layer.weights(), heads)
                    .unwrap();
            let err = rel_err(&fast, &widen(&slow));
            assert!(err < 1e-4, "{heads:?} bias={bias} norm={norm}: {err}");
            for ratio in [0.3, 0.5, 0.7] {
                assert_same_selection(&fast, &slow, &[256, 256], ratio);
            }
        }
    }
}

/// OpenVLA-OFT shapes (Llama-2-7B layer 0): D = 4096, 32 heads of 128, 35 text tokens,
/// 512 vision tokens. The module docs quote this agreement.
#[test]
fn factorised_and_naive_agree_at_openvla_oft_shapes() {
    let mut rng = Rng(7);
    let (hidden, heads, text_len, vision_len) = (4096, Heads::mha(32, 128), 35, 512);
    let layer = Layer::new(&mut rng, hidden, heads, false, true);
    let text = rng.states(text_len, hidden);
    let vision = rng.states(vision_len, hidden);
    let fast = score_hidden(&text, text_len, &vision, vision_len, layer.weights(), heads).unwrap();
    let slow =
        naive::score_hidden(&text, text_len, &vision, vision_len, layer.weights(), heads).unwrap();
    let err = rel_err(&fast, &widen(&slow));
    assert!(err < 1e-5, "{err}");
    assert_same_selection(&fast, &slow, &[256, 256], 0.5);
}

#[test]
fn a_query_is_reusable_and_shareable() {
    let mut rng = Rng(4);
    let heads = Heads::gqa(4, 2, 16);
    let layer = Layer::new(&mut rng, 64, heads, true, true);
    let text = rng.states(3, 64);
    let query = Query::build(&text, 3, layer.weights(), heads).unwrap();
    let steps: Vec<Vec<f32>> = (0..4).map(|_| rng.states(300, 64)).collect();
    let alone: Vec<Vec<f32>> = steps
        .iter()
        .map(|v| query.scores(v, 300).unwrap())
        .collect();
    let shared: Vec<Vec<f32>> = std::thread::scope(|scope| {
        let handles: Vec<_> = steps
            .iter()
            .map(|v| {
                let q = query.clone();
                scope.spawn(move || q.scores(v, 300).unwrap())
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(alone, shared);
    assert_eq!(query.scores(&steps[0], 300).unwrap(), alone[0]);
}

#[test]
fn the_norm_makes_scores_invariant_to_token_scale() {
    let mut rng = Rng(5);
    let heads = Heads::mha(2, 8);
    let layer = Layer::new(&mut rng, 16, heads, false, true);
    let query = Query::build(&rng.states(2, 16), 2, layer.weights(), heads).unwrap();
    let vision = rng.states(4, 16);
    let scaled: Vec<f32> = vision.iter().map(|v| v * 4.0).collect();
    let a = query.scores(&vision, 4).unwrap();
    let b = query.scores(&scaled, 4).unwrap();
    assert!(rel_err(&a, &widen(&b)) < 1e-5);
}

#[test]
fn shapes_are_checked() {
    let mut rng = Rng(6);
    let heads = Heads::gqa(4, 2, 4);
    let layer = Layer::new(&mut rng, 8, heads, true, true);
    let text = rng.states(2, 8);
    let w = layer.weights();
    let bad = |name: &'static str, result: Result<Query, Error>| {
        assert!(
            matches!(&result, Err(Error::Shape { name: n, .. }) if *n == name),
            "{name}: {result:?}"
        );
    };
    bad(
        "w_q",
        Query::build(
            &text,
            2,
            LayerWeights {
                w_q: &layer.w_q[1..],
                ..w
            },
            heads,
        ),
    );
    bad(
        "w_k",
        Query::build(
            &text,
            2,
            LayerWeights {
                w_k: &layer.w_q,
                ..w
            },
            heads,
        ),
    );
    bad(
        "b_q",
        Query::build(
            &text,
            2,
            LayerWeights {
                b_q: Some(&[0.0; 3]),
                ..w
            },
            heads,
        ),
    );
    bad(
        "b_k",
        Query::build(
            &text,
            2,
            LayerWeights {
                b_k: Some(&[0.0; 16]),
                ..w
            },
            heads,
        ),
    );
    let short_gamma = [1.0; 7];
    bad(
        "norm.weight",
        Query::build(
            &text,
            2,
            LayerWeights {
                norm: Some(RmsNorm {
                    weight: &short_gamma,
                    eps: 1e-5,
                }),
                ..w
            },
            heads,
        ),
    );
    bad("text", Query::build(&text[1..], 2, w, heads));
    let gamma = [1.0; 8];
    let neg = Query::build(
        &text,
        2,
        LayerWeights {
            norm: Some(RmsNorm {
                weight: &gamma,
                eps: -1.0,
            }),
            ..w
        },
        heads,
    );
    assert!(
        matches!(
            neg,
            Err(Error::Value {
                name: "norm.eps",
                ..
            })
        ),
        "{neg:?}"
    );
    assert!(matches!(
        Query::build(&text, 2, w, Heads::gqa(4, 3, 4)),
        Err(Error::Value { name: "heads", .. })
    ));

    let query = Query::build(&text, 2, w, heads).unwrap();
    let mut out = [0.0; 3];
    assert!(matches!(
        query.score(&[0.0; 24], 3, &mut out[..2]),
        Err(Error::Shape { name: "out", .. })
    ));
    assert!(matches!(
        query.score(&[0.0; 23], 3, &mut out),
        Err(Error::Shape { name: "vision", .. })
    ));
    assert!(query.score(&[], 0, &mut []).is_ok());

    let q = [0.0; 16];
    assert!(matches!(
        score_projections(&q, 1, &[0.0; 9], 1, heads),
        Err(Error::Shape { name: "k", .. })
    ));
    assert!(matches!(
        score_projections(&q, 2, &[0.0; 8], 1, heads),
        Err(Error::Shape { name: "q", .. })
    ));
    assert!(matches!(
        score_projections(&[], 0, &[0.0; 8], 1, heads),
        Err(Error::Value {
            name: "text_len",
            ..
        })
    ));
    assert!(matches!(
        naive::score_projections(&q, 1, &[0.0; 9], 1, heads),
        Err(Error::Shape { name: "k", .. })
    ));
    assert!(naive::score_hidden(&text, 2, &[0.0; 9], 1, w, heads).is_err());
}

#[test]
fn non_finite_states_give_scores_that_selection_rejects() {
    let heads = Heads::mha(1, 2);
    let w = [1.0, 0.0, 0.0, 1.0];
    let query = Query::build(&[1.0, 1.0], 1, LayerWeights::new(&w, &w), heads).unwrap();
    let scores = query
        .scores(&[1.0, 0.0, f32::NAN, 0.0, 0.0, 1.0], 3)
        .unwrap();
    assert!(scores[1].is_nan());
    assert!(adp_core::select::select(&scores, &SelectConfig::with_ratio(0.5)).is_err());
    // The quota helper is independent of scores.
    assert_eq!(
        view_quotas(2, &[3], None, adp_core::select::Rounding::Official).unwrap(),
        vec![2]
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn factorised_equals_naive_on_random_geometry(
        seed in any::<u64>(),
        kv_heads in 1usize..4,
        group in 1usize..4,
        head_dim in 1usize..10,
        hidden in 1usize..40,
        text_len in 1usize..6,
        vision_len in 1usize..30,
        bias in any::<bool>(),
        norm in any::<bool>(),
    ) {
        let mut rng = Rng(seed);
        let heads = Heads::gqa(kv_heads * group, kv_heads, head_dim);
        let layer = Layer::new(&mut rng, hidden, heads, bias, norm);
        let text = rng.states(text_len, hidden);
        let vision = rng.states(vision_len, hidden);
        let want = layer.scores_f64(&text, &vision);
        // Tiny geometries (one hidden unit, one vision token) can cancel to nearly 0: the
        // error is measured against the size of the summed terms, not of the sum.
        let size = layer.magnitudes_f64(&text, &vision);
        let fast = score_hidden(&text, text_len, &vision, vision_len, layer.weights(), heads).unwrap();
        let slow = naive::score_hidden(&text, text_len, &vision, vision_len, layer.weights(), heads).unwrap();
        prop_assert!(cond_err(&fast, &want, &size) < 1e-4, "factorised {}", cond_err(&fast, &want, &size));
        prop_assert!(cond_err(&slow, &want, &size) < 1e-4, "naive {}", cond_err(&slow, &want, &size));
    }
}
