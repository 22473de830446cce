//! Keep counts and view quotas at the largest sizes the types accept (SPEC §6): ρ = 1
//! keeps every token, the official quotas sum to `k` before clipping, and the paper's
//! floors never sum above `k`, at sizes where `k as f64` is no longer exact.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use adp_core::select::{Rounding, keep_count, view_quotas};

/// Sizes around the points where f64 stops holding every integer, and the largest.
fn sizes() -> Vec<usize> {
    let mut out = vec![1, 2, 3, 255, 256, 257, 1 << 32];
    for e in [52_u32, 53, 54, 63] {
        let base = 1_usize << e;
        out.extend([base - 1, base, base + 1, base + 3]);
    }
    out.extend([usize::MAX - 1, usize::MAX]);
    out
}

#[test]
fn rho_one_keeps_every_token_at_every_size() {
    for len in sizes() {
        for rounding in [Rounding::Official, Rounding::Paper] {
            assert_eq!(
                keep_count(1.0, len, rounding).unwrap(),
                len,
                "{len} {rounding:?}"
            );
        }
    }
    // The case, and a neighbour.
    assert_eq!(
        keep_count(1.0, (1 << 53) + 1, Rounding::Official).unwrap(),
        (1 << 53) + 1
    );
    assert_eq!(
        keep_count(1.0, (1 << 53) + 3, Rounding::Paper).unwrap(),
        (1 << 53) + 3
    );
}

#[test]
fn a_keep_count_never_exceeds_the_tokens() {
    for len in sizes() {
        for ratio in [
            0.5,
            0.999_999_999,
            f64::MIN_POSITIVE,
            1.0 - f64::EPSILON / 2.0,
        ] {
            for rounding in [Rounding::Official, Rounding::Paper] {
                if let Ok(k) = keep_count(ratio, len, rounding) {
                    assert!((1..=len).contains(&k), "{ratio}·{len} {rounding:?}: {k}");
                }
            }
        }
    }
}

#[test]
fn quotas_sum_to_k_before_clipping_and_floors_never_above() {
    let splits: [Option<&[f64]>; 4] = [
        None,
        Some(&[0.4, 0.6]),
        Some(&[1.0, 0.0]),
        Some(&[0.1, 0.2]),
    ];
    for k in sizes() {
        for views in [1_usize, 2, 3, 5, 7] {
            // Views large enough that clipping takes nothing: the sum is the rounding's own.
            let sizes = vec![usize::MAX; views];
            for split in splits {
                let Ok(official) = view_quotas(k, &sizes, split, Rounding::Official) else {
                    let misfit = split.is_some() && views == 1;
                    assert!(
                        k < views || misfit,
                        "official refused k = {k} over {views} views"
                    );
                    continue;
                };
                let sum: u128 = official.iter().map(|&q| q as u128).sum();
                assert_eq!(sum, k as u128, "official k = {k}, {views} views, {split:?}");
                if let Ok(paper) = view_quotas(k, &sizes, split, Rounding::Paper) {
                    let sum: u128 = paper.iter().map(|&q| q as u128).sum();
                    assert!(
                        sum <= k as u128,
                        "paper k = {k}, {views} views, {split:?}: {sum}"
                    );
                    // Each floor within the float rounding of p_c·k (a cap takes back at
                    // most the excess, spread over the views).
                    assert!(
                        k as u128 - sum <= views as u128 * 4096,
                        "paper short by {}",
                        k as u128 - sum
                    );
                }
            }
        }
    }
    // The size, two views.
    let q = view_quotas(usize::MAX, &[usize::MAX, usize::MAX], None, Rounding::Paper).unwrap();
    assert!(q.iter().map(|&q| q as u128).sum::<u128>() <= usize::MAX as u128);
}

/// Below 2⁵² the cap on the paper's floors changes nothing: the floors of the products
/// as Python computes them (`math.floor(p * k)`).
#[test]
fn small_paper_quotas_are_the_plain_floors() {
    for k in [1_usize, 7, 10, 205, 512, 1 << 20] {
        let q = view_quotas(
            k,
            &[1 << 30, 1 << 30, 1 << 30],
            Some(&[0.1, 0.7, 0.2]),
            Rounding::Paper,
        )
        .unwrap();
        let total = 0.1 + 0.7 + 0.2;
        let plain: Vec<usize> = [0.1, 0.7, 0.2]
            .iter()
            .map(|w: &f64| (w / total * k as f64).floor() as usize)
            .collect();
        assert_eq!(q, plain, "k = {k}");
    }
}
