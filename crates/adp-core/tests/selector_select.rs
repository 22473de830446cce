//! Selection (SPEC §6): the total `k`, per-view quotas, top-k, ties, order, batches,
//! errors. Expected values come from Python (`round`, `math.floor`), from hand
//! computation, or from slow reference implementations written out below.

use std::cmp::Ordering;

use adp_core::Error;
use adp_core::select::{
    BatchMode, Order, Rounding, SelectConfig, keep_count, parse_split, select, select_batch,
    view_quotas,
};
use proptest::prelude::*;

const LENS: [usize; 14] = [1, 2, 3, 5, 6, 7, 10, 14, 25, 30, 100, 256, 511, 512];
/// `(ratio, [max(1, round(ratio * L))], [math.floor(ratio * L)])` for every `L` of
/// `LENS`, as Python 3 computes them.
const TABLE: &[(f64, [usize; 14], [usize; 14])] = &[
    (
        0.05,
        [1, 1, 1, 1, 1, 1, 1, 1, 1, 2, 5, 13, 26, 26],
        [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 5, 12, 25, 25],
    ),
    (
        0.1,
        [1, 1, 1, 1, 1, 1, 1, 1, 2, 3, 10, 26, 51, 51],
        [0, 0, 0, 0, 0, 0, 1, 1, 2, 3, 10, 25, 51, 51],
    ),
    (
        0.15,
        [1, 1, 1, 1, 1, 1, 2, 2, 4, 4, 15, 38, 77, 77],
        [0, 0, 0, 0, 0, 1, 1, 2, 3, 4, 15, 38, 76, 76],
    ),
    (
        0.2,
        [1, 1, 1, 1, 1, 1, 2, 3, 5, 6, 20, 51, 102, 102],
        [0, 0, 0, 1, 1, 1, 2, 2, 5, 6, 20, 51, 102, 102],
    ),
    (
        0.25,
        [1, 1, 1, 1, 2, 2, 2, 4, 6, 8, 25, 64, 128, 128],
        [0, 0, 0, 1, 1, 1, 2, 3, 6, 7, 25, 64, 127, 128],
    ),
    (
        0.3,
        [1, 1, 1, 2, 2, 2, 3, 4, 8, 9, 30, 77, 153, 154],
        [0, 0, 0, 1, 1, 2, 3, 4, 7, 9, 30, 76, 153, 153],
    ),
    (
        0.35,
        [1, 1, 1, 2, 2, 2, 4, 5, 9, 10, 35, 90, 179, 179],
        [0, 0, 1, 1, 2, 2, 3, 4, 8, 10, 35, 89, 178, 179],
    ),
    (
        0.4,
        [1, 1, 1, 2, 2, 3, 4, 6, 10, 12, 40, 102, 204, 205],
        [0, 0, 1, 2, 2, 2, 4, 5, 10, 12, 40, 102, 204, 204],
    ),
    (
        0.45,
        [1, 1, 1, 2, 3, 3, 4, 6, 11, 14, 45, 115, 230, 230],
        [0, 0, 1, 2, 2, 3, 4, 6, 11, 13, 45, 115, 229, 230],
    ),
    (
        0.5,
        [1, 1, 2, 2, 3, 4, 5, 7, 12, 15, 50, 128, 256, 256],
        [0, 1, 1, 2, 3, 3, 5, 7, 12, 15, 50, 128, 255, 256],
    ),
    (
        0.55,
        [1, 1, 2, 3, 3, 4, 6, 8, 14, 16, 55, 141, 281, 282],
        [0, 1, 1, 2, 3, 3, 5, 7, 13, 16, 55, 140, 281, 281],
    ),
    (
        0.6,
        [1, 1, 2, 3, 4, 4, 6, 8, 15, 18, 60, 154, 307, 307],
        [0, 1, 1, 3, 3, 4, 6, 8, 15, 18, 60, 153, 306, 307],
    ),
    (
        0.65,
        [1, 1, 2, 3, 4, 5, 6, 9, 16, 20, 65, 166, 332, 333],
        [0, 1, 1, 3, 3, 4, 6, 9, 16, 19, 65, 166, 332, 332],
    ),
    (
        0.7,
        [1, 1, 2, 4, 4, 5, 7, 10, 18, 21, 70, 179, 358, 358],
        [0, 1, 2, 3, 4, 4, 7, 9, 17, 21, 70, 179, 357, 358],
    ),
    (
        0.75,
        [1, 2, 2, 4, 4, 5, 8, 10, 19, 22, 75, 192, 383, 384],
        [0, 1, 2, 3, 4, 5, 7, 10, 18, 22, 75, 192, 383, 384],
    ),
    (
        0.8,
        [1, 2, 2, 4, 5, 6, 8, 11, 20, 24, 80, 205, 409, 410],
        [0, 1, 2, 4, 4, 5, 8, 11, 20, 24, 80, 204, 408, 409],
    ),
    (
        0.85,
        [1, 2, 3, 4, 5, 6, 8, 12, 21, 26, 85, 218, 434, 435],
        [0, 1, 2, 4, 5, 5, 8, 11, 21, 25, 85, 217, 434, 435],
    ),
    (
        0.9,
        [1, 2, 3, 4, 5, 6, 9, 13, 22, 27, 90, 230, 460, 461],
        [0, 1, 2, 4, 5, 6, 9, 12, 22, 27, 90, 230, 459, 460],
    ),
    (
        0.95,
        [1, 2, 3, 5, 6, 7, 10, 13, 24, 28, 95, 243, 485, 486],
        [0, 1, 2, 4, 5, 6, 9, 13, 23, 28, 95, 243, 485, 486],
    ),
    (
        1.0,
        [1, 2, 3, 5, 6, 7, 10, 14, 25, 30, 100, 256, 511, 512],
        [1, 2, 3, 5, 6, 7, 10, 14, 25, 30, 100, 256, 511, 512],
    ),
    (
        0.125,
        [1, 1, 1, 1, 1, 1, 1, 2, 3, 4, 12, 32, 64, 64],
        [0, 0, 0, 0, 0, 0, 1, 1, 3, 3, 12, 32, 63, 64],
    ),
    (
        0.375,
        [1, 1, 1, 2, 2, 3, 4, 5, 9, 11, 38, 96, 192, 192],
        [0, 0, 1, 1, 2, 2, 3, 5, 9, 11, 37, 96, 191, 192],
    ),
    (
        0.625,
        [1, 1, 2, 3, 4, 4, 6, 9, 16, 19, 62, 160, 319, 320],
        [0, 1, 1, 3, 3, 4, 6, 8, 15, 18, 62, 160, 319, 320],
    ),
    (
        0.875,
        [1, 2, 3, 4, 5, 6, 9, 12, 22, 26, 88, 224, 447, 448],
        [0, 1, 2, 4, 5, 6, 8, 12, 21, 26, 87, 224, 447, 448],
    ),
    (
        1.0 / 3.0,
        [1, 1, 1, 2, 2, 2, 3, 5, 8, 10, 33, 85, 170, 171],
        [0, 0, 1, 1, 2, 2, 3, 4, 8, 10, 33, 85, 170, 170],
    ),
    (
        2.0 / 3.0,
        [1, 1, 2, 3, 4, 5, 7, 9, 17, 20, 67, 171, 341, 341],
        [0, 1, 2, 3, 4, 4, 6, 9, 16, 20, 66, 170, 340, 341],
    ),
];

/// Python's `round` on a double: half to even, computed from the exact remainder.
fn python_round(x: f64) -> usize {
    let floor = x.floor();
    let rest = x - floor; // exact for the magnitudes used here
    let up = rest > 0.5 || (rest == 0.5 && floor % 2.0 != 0.0);
    (if up { floor + 1.0 } else { floor }) as usize
}

/// `k` the way the two sources write it, `None` where the crate must refuse.
fn reference_k(ratio: f64, len: usize, paper: bool) -> Option<usize> {
    let k = if paper {
        (ratio * len as f64).floor() as usize
    } else {
        python_round(ratio * len as f64).max(1)
    };
    (k > 0).then_some(k)
}

/// The reference's per-view allocation, transcribed step by step (Python floats,
/// `sorted(..., reverse=True)`, the `while sum(alloc) != k` loop), with an iteration cap
/// where the reference would hang. `None` where no allocation exists.
fn reference_quotas(
    k: usize,
    sizes: &[usize],
    split: Option<&[f64]>,
    paper: bool,
) -> Option<Vec<usize>> {
    let c = sizes.len();
    let alpha: Vec<f64> = match split {
        None => vec![1.0; c],
        Some(s) if s.len() == c => s.to_vec(),
        Some(s) if s.len() == 2 && c > 2 => {
            let mut a = vec![s[0]];
            for _ in 1..c {
                a.push(s[1] / (c - 1) as f64);
            }
            a
        }
        Some(_) => return None,
    };
    let mut total = 0.0;
    for a in &alpha {
        total += a;
    }
    let p: Vec<f64> = alpha.iter().map(|a| a / total).collect();
    let mut alloc: Vec<usize>;
    if paper {
        alloc = p.iter().map(|p| (p * k as f64).floor() as usize).collect();
    } else {
        alloc = p
            .iter()
            .map(|p| python_round(k as f64 * p).max(1))
            .collect();
        let mut order: Vec<usize> = (0..c).collect();
        order.sort_by(|&a, &b| p[b].partial_cmp(&p[a]).unwrap_or(Ordering::Equal));
        let mut i = 0;
        while alloc.iter().sum::<usize>() != k {
            if i > 100_000 {
                return None;
            }
            let j = order[i % c];
            if alloc.iter().sum::<usize>() < k {
                alloc[j] += 1;
            } else if alloc[j] > 1 {
                alloc[j] -= 1;
            }
            i += 1;
        }
    }
    Some(alloc.iter().zip(sizes).map(|(&a, &n)| a.min(n)).collect())
}

/// Higher score first, then lower index; NaN never reaches here.
fn by_score(scores: &[f32]) -> impl Fn(&usize, &usize) -> Ordering + '_ {
    move |&a, &b| {
        scores[b]
            .partial_cmp(&scores[a])
            .unwrap_or(Ordering::Equal)
            .then(a.cmp(&b))
    }
}

/// Full sort of every view, first `quota` taken, then ordered.
fn reference_select(scores: &[f32], sizes: &[usize], quotas: &[usize], order: Order) -> Vec<usize> {
    let mut kept = Vec::new();
    let mut start = 0;
    for (&n, &q) in sizes.iter().zip(quotas) {
        let mut view: Vec<usize> = (start..start + n).collect();
        view.sort_by(by_score(scores));
        kept.extend_from_slice(&view[..q]);
        start += n;
    }
    match order {
        Order::Position => kept.sort(),
        Order::Score => kept.sort_by(by_score(scores)),
    }
    kept
}

fn config(ratio: f64, views: &[usize], split: Option<&[f64]>) -> SelectConfig {
    SelectConfig {
        ratio,
        views: Some(views.to_vec()),
        split: split.map(<[f64]>::to_vec),
        ..SelectConfig::default()
    }
}

#[test]
fn keep_count_matches_python_for_every_table_entry() {
    for &(ratio, official, paper) in TABLE {
        for (i, &len) in LENS.iter().enumerate() {
            assert_eq!(
                keep_count(ratio, len, Rounding::Official).unwrap(),
                official[i],
                "official {ratio}·{len}"
            );
            match keep_count(ratio, len, Rounding::Paper) {
                Ok(k) => assert_eq!(k, paper[i], "paper {ratio}·{len}"),
                Err(e) => assert_eq!(paper[i], 0, "paper {ratio}·{len}: {e}"),
            }
        }
    }
}

#[test]
fn half_way_products_round_to_even() {
    // ρ·L exactly x.5 (as doubles): 0.5·5 = 2.5, 0.5·7 = 3.5, 0.25·10 = 2.5, 0.75·2 = 1.5,
    // 0.3·5 = 1.5, 0.5·511 = 255.5, 0.125·100 = 12.5, 0.5·1 = 0.5 (then max(1, ·)).
    for (ratio, len, want) in [
        (0.5, 5, 2),
        (0.5, 7, 4),
        (0.25, 10, 2),
        (0.75, 2, 2),
        (0.3, 5, 2),
        (0.5, 511, 256),
        (0.125, 100, 12),
        (0.5, 1, 1),
    ] {
        assert_eq!(
            keep_count(ratio, len, Rounding::Official).unwrap(),
            want,
            "{ratio}·{len}"
        );
    }
    assert_eq!(keep_count(0.5, 511, Rounding::Paper).unwrap(), 255);
}

#[test]
fn ratios_outside_the_unit_interval_are_errors() {
    for ratio in [0.0, -0.1, 1.0 + 1e-12, 2.0, f64::NAN, f64::INFINITY] {
        let err = select(&[1.0, 2.0], &SelectConfig::with_ratio(ratio)).unwrap_err();
        assert!(
            matches!(err, Error::Value { name: "ratio", .. }),
            "{ratio}: {err}"
        );
    }
    assert_eq!(
        select(&[1.0, 2.0, 0.5], &SelectConfig::with_ratio(1.0)).unwrap(),
        vec![0, 1, 2]
    );
    // Paper rounding that keeps nothing is an error, not an empty selection.
    let paper = SelectConfig {
        rounding: Rounding::Paper,
        ..SelectConfig::with_ratio(0.1)
    };
    assert!(matches!(
        select(&[1.0; 5], &paper),
        Err(Error::Value { name: "ratio", .. })
    ));
}

#[test]
fn two_views_with_the_reference_split() {
    // 0.4·512 = 204.8 → 205; 205·0.4 = 82, 205·0.6 = 123.
    assert_eq!(
        view_quotas(205, &[256, 256], Some(&[0.4, 0.6]), Rounding::Official).unwrap(),
        vec![82, 123]
    );
    // 0.3·512 = 153.6 → 154; 61.6 → 62, 92.4 → 92.
    assert_eq!(
        view_quotas(154, &[256, 256], Some(&[0.4, 0.6]), Rounding::Official).unwrap(),
        vec![62, 92]
    );
    // Paper: ⌊0.3·512⌋ = 153; ⌊61.2⌋ = 61, ⌊91.8⌋ = 91 (no repair).
    assert_eq!(
        view_quotas(153, &[256, 256], Some(&[0.4, 0.6]), Rounding::Paper).unwrap(),
        vec![61, 91]
    );
    let plan = config(0.4, &[256, 256], Some(&[0.4, 0.6]))
        .plan(512)
        .unwrap();
    assert_eq!((plan.quotas(), plan.kept()), (&[82, 123][..], 205));
}

#[test]
fn repair_steps_through_views_by_descending_weight() {
    // Equal weights, 2.5 → 2 twice: one short, the first view (stable order) gets it.
    assert_eq!(
        view_quotas(5, &[9, 9], None, Rounding::Official).unwrap(),
        vec![3, 2]
    );
    // Three equal views: 10/3 → 3 each, the first gets the missing one.
    assert_eq!(
        view_quotas(10, &[9, 9, 9], None, Rounding::Official).unwrap(),
        vec![4, 3, 3]
    );
    // The heaviest view first, wherever it sits: weights 0.2, 0.5, 0.3 of 9 → 1.8, 4.5, 2.7
    // → 2, 4, 3 = 9: nothing to do; of 11 → 2.2, 5.5, 3.3 → 2, 6, 3 = 11.
    assert_eq!(
        view_quotas(9, &[9, 9, 9], Some(&[0.2, 0.5, 0.3]), Rounding::Official).unwrap(),
        vec![2, 4, 3]
    );
    assert_eq!(
        view_quotas(11, &[9, 9, 9], Some(&[0.2, 0.5, 0.3]), Rounding::Official).unwrap(),
        vec![2, 6, 3]
    );
    // Weights 0.2, 0.5, 0.3 of 7 → 1.4, 3.5, 2.1 → 1, 4, 2 = 7.
    assert_eq!(
        view_quotas(7, &[9, 9, 9], Some(&[0.2, 0.5, 0.3]), Rounding::Official).unwrap(),
        vec![1, 4, 2]
    );
    // The heaviest view is not the first: weights 0.3, 0.3, 0.4 of 8 → 2.4, 2.4, 3.2 →
    // 2, 2, 3 = 7, view 3 gets the missing one; of 9 → 2.7, 2.7, 3.6 → 3, 3, 4 = 10,
    // view 3 gives one back.
    let split = Some(&[0.3, 0.3, 0.4][..]);
    assert_eq!(
        view_quotas(8, &[9, 9, 9], split, Rounding::Official).unwrap(),
        vec![2, 2, 4]
    );
    assert_eq!(
        view_quotas(9, &[9, 9, 9], split, Rounding::Official).unwrap(),
        vec![3, 3, 3]
    );
    // 0.2, 0.5, 0.3 of 17 → 3.4, 8.5, 5.1 → 3, 8, 5 = 16: the middle view gets it; of 3 →
    // 0.6, 1.5, 0.9 → 1, 2, 1 = 4: the middle view gives it back.
    let split = Some(&[0.2, 0.5, 0.3][..]);
    assert_eq!(
        view_quotas(17, &[9, 9, 9], split, Rounding::Official).unwrap(),
        vec![3, 9, 5]
    );
    assert_eq!(
        view_quotas(3, &[9, 9, 9], split, Rounding::Official).unwrap(),
        vec![1, 1, 1]
    );
    // Too many: four views of 7/4 = 1.75 → 2 each = 8; remove one from the first.
    assert_eq!(
        view_quotas(7, &[5, 5, 5, 5], None, Rounding::Official).unwrap(),
        vec![1, 2, 2, 2]
    );
    // Removal skips views at 1: weights 0.1, 0.3, 0.3, 0.3 of 5 → max(1, 0.5 → 0) = 1,
    // 1.5 → 2, 2, 2 = 7; descending order is views 1, 2, 3, 0: remove from 1 and 2.
    assert_eq!(
        view_quotas(
            5,
            &[5, 5, 5, 5],
            Some(&[0.1, 0.3, 0.3, 0.3]),
            Rounding::Official
        )
        .unwrap(),
        vec![1, 1, 1, 2]
    );
}

#[test]
fn two_weights_over_more_than_two_views() {
    // 0.4 for view 1, 0.6 shared by three: 0.4, 0.2, 0.2, 0.2 of 10 → 4, 2, 2, 2.
    assert_eq!(
        view_quotas(10, &[9, 9, 9, 9], Some(&[0.4, 0.6]), Rounding::Official).unwrap(),
        vec![4, 2, 2, 2]
    );
    // Of 11: 4.4, 2.2, 2.2, 2.2 → 4, 2, 2, 2 = 10; view 1 is heaviest and gets the extra.
    assert_eq!(
        view_quotas(11, &[9, 9, 9, 9], Some(&[0.4, 0.6]), Rounding::Official).unwrap(),
        vec![5, 2, 2, 2]
    );
    // Paper: ⌊4.4⌋, ⌊2.2⌋, ...
    assert_eq!(
        view_quotas(11, &[9, 9, 9, 9], Some(&[0.4, 0.6]), Rounding::Paper).unwrap(),
        vec![4, 2, 2, 2]
    );
    // Three weights for four views is neither form.
    assert!(matches!(
        view_quotas(
            11,
            &[9, 9, 9, 9],
            Some(&[0.4, 0.3, 0.3]),
            Rounding::Official
        ),
        Err(Error::Value { name: "split", .. })
    ));
}

#[test]
fn fewer_tokens_than_views_is_an_error_not_a_hang() {
    let err = view_quotas(2, &[4, 4, 4], None, Rounding::Official).unwrap_err();
    assert!(matches!(err, Error::Value { .. }), "{err}");
    assert!(err.to_string().contains("3 views"), "{err}");
    // Through a config: 0.1·12 = 1.2 → 1 token for 3 views.
    assert!(select(&[0.0; 12], &config(0.1, &[4, 4, 4], None)).is_err());
    // Paper rounding gives zero quotas instead and keeps what the floors say.
    let paper = SelectConfig {
        rounding: Rounding::Paper,
        ..config(0.25, &[4, 4, 4], None)
    };
    assert_eq!(paper.plan(12).unwrap().quotas(), &[1, 1, 1]);
}

#[test]
fn quotas_are_clipped_to_the_view_size() {
    // 0.5·12 = 6; 0.9·6 = 5.4 → 5, 0.6 → 1; view 1 holds only 2.
    let plan = config(0.5, &[2, 10], Some(&[0.9, 0.1])).plan(12).unwrap();
    assert_eq!(plan.quotas(), &[2, 1]);
    let scores = [1.0, 2.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 7.0];
    assert_eq!(plan.select(&scores).unwrap(), vec![0, 1, 11]);
}

#[test]
fn views_must_cover_the_sequence() {
    for views in [vec![256, 255], vec![256, 257], vec![], vec![512, 0]] {
        let err = select(&[0.0; 512], &config(0.5, &views, None)).unwrap_err();
        assert!(
            matches!(
                err,
                Error::Shape { name: "views", .. } | Error::Value { name: "views", .. }
            ),
            "{views:?}: {err}"
        );
    }
    // Two weights for one view: neither one per view nor "first, then the rest".
    let split_only = SelectConfig {
        split: Some(vec![0.4, 0.6]),
        ..SelectConfig::with_ratio(0.5)
    };
    assert!(matches!(
        select(&[0.0; 8], &split_only),
        Err(Error::Value { name: "split", .. })
    ));
    for split in [[-0.1, 1.1], [0.0, 0.0], [f64::NAN, 1.0]] {
        assert!(
            select(&[0.0; 8], &config(0.5, &[4, 4], Some(&split))).is_err(),
            "{split:?}"
        );
    }
}

#[test]
fn ties_keep_the_lower_index() {
    let equal = [0.5_f32; 8];
    assert_eq!(
        select(&equal, &SelectConfig::with_ratio(0.5)).unwrap(),
        vec![0, 1, 2, 3]
    );
    // A tie across the boundary: 0.9 then three 0.4 for two places.
    let scores = [0.4, 0.1, 0.4, 0.9, 0.4, 0.0];
    assert_eq!(
        select(&scores, &SelectConfig::with_ratio(0.5)).unwrap(),
        vec![0, 2, 3]
    );
    // -0.0 and 0.0 are the same score.
    let zeros = [-1.0, 0.0, -0.0, -0.0, 0.0];
    assert_eq!(
        select(&zeros, &SelectConfig::with_ratio(0.4)).unwrap(),
        vec![1, 2]
    );
    // Infinities are scores like any other.
    let inf = [f32::NEG_INFINITY, 1.0, f32::INFINITY, f32::INFINITY];
    let by_score = SelectConfig {
        order: Order::Score,
        ..SelectConfig::with_ratio(0.75)
    };
    assert_eq!(select(&inf, &by_score).unwrap(), vec![2, 3, 1]);
}

#[test]
fn score_order_is_descending_with_ties_by_index() {
    let scores = [0.3, 0.7, 0.1, 0.7, 0.5, 0.2];
    let cfg = SelectConfig {
        order: Order::Score,
        ..SelectConfig::with_ratio(0.5)
    };
    assert_eq!(select(&scores, &cfg).unwrap(), vec![1, 3, 4]);
    // With views, score order runs over all kept tokens together. k = 3 over two equal
    // views: 1.5 → 2 twice, one too many, removed from the first view: quotas 1 and 2.
    let cfg = SelectConfig {
        order: Order::Score,
        ..config(0.5, &[3, 3], None)
    };
    let scores = [0.1, 0.2, 0.9, 0.3, 0.8, 0.0];
    assert_eq!(select(&scores, &cfg).unwrap(), vec![2, 4, 3]);
}

#[test]
fn nan_scores_are_errors() {
    let mut scores = vec![0.5_f32; 16];
    scores[11] = f32::NAN;
    let err = select(&scores, &SelectConfig::with_ratio(0.5)).unwrap_err();
    assert!(matches!(err, Error::Value { name: "scores", .. }), "{err}");
    assert!(err.to_string().contains("index 11"), "{err}");
    let mut batch = vec![0.0_f32; 4 * 16];
    batch[2 * 16 + 3] = f32::NAN;
    for mode in [BatchMode::Sample, BatchMode::Mean] {
        let cfg = SelectConfig {
            batch: mode,
            ..SelectConfig::with_ratio(0.5)
        };
        let err = select_batch(&batch, 4, &cfg).unwrap_err();
        assert!(err.to_string().contains("sample 2"), "{err}");
    }
}

#[test]
fn batches_select_per_sample_or_from_the_mean() {
    let len = 24;
    let batch = 6; // large enough for the parallel path
    let scores: Vec<f32> = (0..batch * len)
        .map(|i| ((i * 7919) % 97) as f32 / 97.0 - 0.5)
        .collect();
    let cfg = config(0.3, &[12, 12], Some(&[0.4, 0.6]));
    let per_sample = select_batch(&scores, batch, &cfg).unwrap();
    assert_eq!(per_sample.len(), batch);
    for (b, kept) in per_sample.iter().enumerate() {
        assert_eq!(
            kept,
            &select(&scores[b * len..(b + 1) * len], &cfg).unwrap()
        );
    }
    let mut mean = vec![0.0_f64; len];
    for row in scores.chunks(len) {
        for (m, &s) in mean.iter_mut().zip(row) {
            *m += f64::from(s) / batch as f64;
        }
    }
    let mean: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
    let cfg_mean = SelectConfig {
        batch: BatchMode::Mean,
        ..cfg.clone()
    };
    let shared = select_batch(&scores, batch, &cfg_mean).unwrap();
    let want = select(&mean, &cfg).unwrap();
    assert!(
        shared.iter().all(|kept| kept == &want),
        "{shared:?} vs {want:?}"
    );
    assert_eq!(
        cfg_mean
            .plan(len)
            .unwrap()
            .select_mean(&scores, batch)
            .unwrap(),
        want
    );
    // Shapes.
    assert!(select_batch(&scores, 5, &cfg).is_err());
    assert!(select_batch(&scores, 0, &cfg).is_err());
    assert!(
        cfg.plan(len)
            .unwrap()
            .select_batch(&scores[..len * 2], 3)
            .is_err()
    );
}

#[test]
fn config_reads_reference_style_values() {
    let cfg: SelectConfig = serde_json::from_str(
        r#"{"ratio": 0.3, "rounding": "paper", "order": "score", "split": [0.4, 0.6], "views": [256, 256], "batch": "mean"}"#,
    )
    .unwrap();
    assert_eq!(
        cfg,
        SelectConfig {
            ratio: 0.3,
            rounding: Rounding::Paper,
            order: Order::Score,
            split: Some(vec![0.4, 0.6]),
            views: Some(vec![256, 256]),
            batch: BatchMode::Mean,
        }
    );
    let text: SelectConfig = serde_json::from_str(r#"{"split": "0.4:0.6"}"#).unwrap();
    assert_eq!((text.split, text.ratio), (Some(vec![0.4, 0.6]), 0.75));
    let back: SelectConfig = serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
    assert_eq!(back, cfg);
    assert!(serde_json::from_str::<SelectConfig>(r#"{"rounding": "nearest"}"#).is_err());
    assert!(serde_json::from_str::<SelectConfig>(r#"{"keep": 0.5}"#).is_err());
    assert!(serde_json::from_str::<SelectConfig>(r#"{"split": "0.4:x"}"#).is_err());
    assert_eq!(parse_split(" 1 , 2 ").unwrap(), vec![1.0, 2.0]);
}

#[test]
fn scores_of_the_wrong_length_are_errors() {
    let plan = SelectConfig::with_ratio(0.5).plan(8).unwrap();
    assert!(matches!(
        plan.select(&[0.0; 7]),
        Err(Error::Shape { name: "scores", .. })
    ));
    assert!(select(&[], &SelectConfig::with_ratio(0.5)).is_err());
}

fn scores_strategy(len: usize) -> impl Strategy<Value = Vec<f32>> {
    prop_oneof![
        // Few distinct values: many ties.
        prop::collection::vec((-3i8..=3).prop_map(|v| v as f32 * 0.5), len),
        prop::collection::vec(
            prop_oneof![Just(0.0_f32), Just(-0.0_f32), -1.0f32..1.0],
            len
        ),
        prop::collection::vec(
            prop::num::f32::NORMAL | prop::num::f32::ZERO | prop::num::f32::INFINITE,
            len
        ),
    ]
}

fn case_strategy() -> impl Strategy<Value = (Vec<usize>, Option<Vec<f64>>, Vec<f32>)> {
    prop::collection::vec(1usize..40, 1..5).prop_flat_map(|sizes| {
        let c = sizes.len();
        let split = prop_oneof![
            Just(None),
            prop::collection::vec(0.01f64..1.0, c).prop_map(Some),
            prop::collection::vec(0.01f64..1.0, 2).prop_map(Some),
        ];
        let len = sizes.iter().sum();
        (Just(sizes), split, scores_strategy(len))
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn selection_matches_a_full_sort(
        (sizes, split, scores) in case_strategy(),
        ratio in prop_oneof![0.001f64..=1.0, Just(1.0), Just(0.5), Just(0.25), Just(0.75)],
        paper in any::<bool>(),
        by_score_order in any::<bool>(),
    ) {
        let len: usize = sizes.iter().sum();
        let order = if by_score_order { Order::Score } else { Order::Position };
        let cfg = SelectConfig {
            ratio,
            rounding: if paper { Rounding::Paper } else { Rounding::Official },
            order,
            split: split.clone(),
            views: Some(sizes.clone()),
            batch: BatchMode::Sample,
        };
        let got = select(&scores, &cfg);
        let want = reference_k(ratio, len, paper)
            .and_then(|k| reference_quotas(k, &sizes, split.as_deref(), paper))
            .map(|quotas| reference_select(&scores, &sizes, &quotas, order));
        match want {
            Some(want) => prop_assert_eq!(got.unwrap(), want),
            None => prop_assert!(got.is_err(), "expected an error, got {:?}", got),
        }
    }

    #[test]
    fn quotas_match_the_transcribed_reference(
        k in 1usize..600,
        sizes in prop::collection::vec(1usize..300, 1..6),
        weights in prop::collection::vec(0.0f64..1.0, 1..6),
        paper in any::<bool>(),
    ) {
        let rounding = if paper { Rounding::Paper } else { Rounding::Official };
        let got = view_quotas(k, &sizes, Some(&weights), rounding);
        let total: f64 = weights.iter().sum();
        let want = if total > 0.0 { reference_quotas(k, &sizes, Some(&weights), paper) } else { None };
        match want {
            Some(want) => prop_assert_eq!(got.unwrap(), want),
            None => prop_assert!(got.is_err(), "expected an error, got {:?}", got),
        }
    }

    #[test]
    fn one_view_keeps_k_and_the_best(scores in prop::collection::vec(-1e3f32..1e3, 1..600), ratio in 0.001f64..=1.0) {
        let k = reference_k(ratio, scores.len(), false).unwrap_or(1);
        let kept = select(&scores, &SelectConfig::with_ratio(ratio)).unwrap();
        prop_assert_eq!(kept.len(), k);
        prop_assert!(kept.windows(2).all(|w| w[0] < w[1]));
        let worst_kept = kept.iter().map(|&i| scores[i]).fold(f32::INFINITY, f32::min);
        for (i, &s) in scores.iter().enumerate() {
            if !kept.contains(&i) {
                prop_assert!(s <= worst_kept);
            }
        }
    }
}
