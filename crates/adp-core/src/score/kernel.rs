//! The streaming pass shared by the scoring entry points.
//!
//! One pass over a row-major `rows × dim` block of `f32`, one output per row:
//! `out[r] = scale · (x_r · w) / sqrt(mean(x_r²) + ε) + offset` (or without the
//! normalisation). The inner loops run on the widest SIMD the CPU offers (runtime
//! dispatch through `pulp`, as faer does), with four independent accumulators for the
//! dot product and four for the sum of squares; every [`BLOCK`] floats the `f32`
//! partial sums are folded into `f64`, so a 4096-wide row never accumulates more than
//! a few dozen terms in one `f32`. Rows are split over the rayon pool once the block is
//! large enough for threads to pay.

use faer::traits::pulp::{Arch, Simd, WithSimd};
use rayon::prelude::*;

/// Floats summed in `f32` lanes before the partial sums are folded into `f64`.
pub(crate) const BLOCK: usize = 1024;

/// Below this many floats a pass runs on the calling thread.
const PARALLEL_MIN_FLOATS: usize = 1 << 18;

/// Floats per rayon task once a pass runs in parallel (256 KiB of input).
const TASK_FLOATS: usize = 1 << 16;

/// What to compute for every row.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RowMap<'a> {
    /// The vector each row is dotted with; its length is the row length.
    pub weight: &'a [f32],
    /// Multiplies the (normalised) dot product.
    pub scale: f64,
    /// Added last.
    pub offset: f64,
    /// `Some(ε)`: divide the dot product by `sqrt(mean(x²) + ε)`.
    pub eps: Option<f64>,
}

/// Applies `map` to every row of `rows` (row-major, `out.len()` rows of
/// `map.weight.len()` floats). Shapes are checked by the callers.
pub(crate) fn map_rows(rows: &[f32], map: RowMap<'_>, out: &mut [f32]) {
    let dim = map.weight.len();
    if dim == 0 || out.is_empty() {
        out.fill(map.offset as f32);
        return;
    }
    debug_assert_eq!(rows.len(), dim * out.len());
    let arch = Arch::new();
    if rows.len() >= PARALLEL_MIN_FLOATS && rayon::current_num_threads() > 1 {
        let rows_per_task = (TASK_FLOATS / dim).max(1);
        out.par_chunks_mut(rows_per_task)
            .zip(rows.par_chunks(rows_per_task * dim))
            .for_each(|(out, rows)| arch.dispatch(MapRows { rows, map, out }));
    } else {
        arch.dispatch(MapRows { rows, map, out });
    }
}

/// Sums `data` in one streaming pass, with the same SIMD dispatch, blocking and
/// threading as the scoring pass.
pub(crate) fn stream_sum(data: &[f32]) -> f64 {
    let arch = Arch::new();
    if data.len() >= PARALLEL_MIN_FLOATS && rayon::current_num_threads() > 1 {
        data.par_chunks(TASK_FLOATS)
            .map(|chunk| arch.dispatch(Sum(chunk)))
            .sum()
    } else {
        arch.dispatch(Sum(data))
    }
}

/// Rows summed in `f32` lanes by [`column_sums`] before folding into `f64`.
const ROW_GROUP: usize = 16;

/// Column sums of a row-major block of rows `dim` wide (`Σ_t x_t`): `f32` lanes over
/// groups of [`ROW_GROUP`] rows, folded into `f64`.
pub(crate) fn column_sums(rows: &[f32], dim: usize) -> Vec<f64> {
    let mut total = vec![0.0_f64; dim];
    if dim > 0 {
        Arch::new().dispatch(ColumnSums {
            rows,
            dim,
            total: &mut total,
        });
    }
    total
}

struct ColumnSums<'a> {
    rows: &'a [f32],
    dim: usize,
    total: &'a mut [f64],
}

impl WithSimd for ColumnSums<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let Self { rows, dim, total } = self;
        let mut partial = vec![0.0_f32; dim];
        for group in rows.chunks(ROW_GROUP * dim) {
            partial.fill(0.0);
            for row in group.chunks_exact(dim) {
                let (ph, pt) = S::as_mut_simd_f32s(&mut partial);
                let (rh, rt) = S::as_simd_f32s(row);
                for (p, &r) in ph.iter_mut().zip(rh) {
                    *p = simd.add_f32s(*p, r);
                }
                for (p, &r) in pt.iter_mut().zip(rt) {
                    *p += r;
                }
            }
            for (t, &p) in total.iter_mut().zip(&partial) {
                *t += f64::from(p);
            }
        }
    }
}

struct MapRows<'a> {
    rows: &'a [f32],
    map: RowMap<'a>,
    out: &'a mut [f32],
}

impl WithSimd for MapRows<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let Self { rows, map, out } = self;
        let dim = map.weight.len();
        let inv_dim = 1.0 / dim as f64;
        for (row, out) in rows.chunks_exact(dim).zip(out.iter_mut()) {
            let value = match map.eps {
                Some(eps) => {
                    let (dot, squares) = dot_and_squares(simd, row, map.weight);
                    map.scale * dot / (squares * inv_dim + eps).sqrt() + map.offset
                }
                None => map.scale * dot(simd, row, map.weight) + map.offset,
            };
            *out = value as f32;
        }
    }
}

struct Sum<'a>(&'a [f32]);

impl WithSimd for Sum<'_> {
    type Output = f64;

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) -> f64 {
        let mut total = 0.0_f64;
        for block in self.0.chunks(BLOCK) {
            let (head, tail) = S::as_simd_f32s(block);
            let zero = simd.splat_f32s(0.0);
            let (mut a0, mut a1, mut a2, mut a3) = (zero, zero, zero, zero);
            let quads = head.chunks_exact(4);
            let rest = quads.remainder();
            for x in quads {
                a0 = simd.add_f32s(a0, x[0]);
                a1 = simd.add_f32s(a1, x[1]);
                a2 = simd.add_f32s(a2, x[2]);
                a3 = simd.add_f32s(a3, x[3]);
            }
            for &x in rest {
                a0 = simd.add_f32s(a0, x);
            }
            let a = simd.add_f32s(simd.add_f32s(a0, a1), simd.add_f32s(a2, a3));
            total += f64::from(simd.reduce_sum_f32s(a));
            total += tail.iter().map(|&x| f64::from(x)).sum::<f64>();
        }
        total
    }
}

/// `(x · w, x · x)` with `f32` lanes inside a block and `f64` across blocks.
#[inline(always)]
fn dot_and_squares<S: Simd>(simd: S, x: &[f32], w: &[f32]) -> (f64, f64) {
    let mut dot = 0.0_f64;
    let mut squares = 0.0_f64;
    for (xb, wb) in x.chunks(BLOCK).zip(w.chunks(BLOCK)) {
        let (xh, xt) = S::as_simd_f32s(xb);
        let (wh, wt) = S::as_simd_f32s(wb);
        let zero = simd.splat_f32s(0.0);
        let (mut d0, mut d1, mut d2, mut d3) = (zero, zero, zero, zero);
        let (mut s0, mut s1, mut s2, mut s3) = (zero, zero, zero, zero);
        let xq = xh.chunks_exact(4);
        let wq = wh.chunks_exact(4);
        let (xr, wr) = (xq.remainder(), wq.remainder());
        for (x, w) in xq.zip(wq) {
            d0 = simd.mul_add_e_f32s(x[0], w[0], d0);
            s0 = simd.mul_add_e_f32s(x[0], x[0], s0);
            d1 = simd.mul_add_e_f32s(x[1], w[1], d1);
            s1 = simd.mul_add_e_f32s(x[1], x[1], s1);
            d2 = simd.mul_add_e_f32s(x[2], w[2], d2);
            s2 = simd.mul_add_e_f32s(x[2], x[2], s2);
            d3 = simd.mul_add_e_f32s(x[3], w[3], d3);
            s3 = simd.mul_add_e_f32s(x[3], x[3], s3);
        }
        for (&x, &w) in xr.iter().zip(wr) {
            d0 = simd.mul_add_e_f32s(x, w, d0);
            s0 = simd.mul_add_e_f32s(x, x, s0);
        }
        let d = simd.add_f32s(simd.add_f32s(d0, d1), simd.add_f32s(d2, d3));
        let s = simd.add_f32s(simd.add_f32s(s0, s1), simd.add_f32s(s2, s3));
        dot += f64::from(simd.reduce_sum_f32s(d));
        squares += f64::from(simd.reduce_sum_f32s(s));
        for (&x, &w) in xt.iter().zip(wt) {
            let x = f64::from(x);
            dot += x * f64::from(w);
            squares += x * x;
        }
    }
    (dot, squares)
}

/// `x · w` with `f32` lanes inside a block and `f64` across blocks.
#[inline(always)]
fn dot<S: Simd>(simd: S, x: &[f32], w: &[f32]) -> f64 {
    let mut dot = 0.0_f64;
    for (xb, wb) in x.chunks(BLOCK).zip(w.chunks(BLOCK)) {
        let (xh, xt) = S::as_simd_f32s(xb);
        let (wh, wt) = S::as_simd_f32s(wb);
        let zero = simd.splat_f32s(0.0);
        let (mut d0, mut d1, mut d2, mut d3) = (zero, zero, zero, zero);
        let xq = xh.chunks_exact(4);
        let wq = wh.chunks_exact(4);
        let (xr, wr) = (xq.remainder(), wq.remainder());
        for (x, w) in xq.zip(wq) {
            d0 = simd.mul_add_e_f32s(x[0], w[0], d0);
            d1 = simd.mul_add_e_f32s(x[1], w[1], d1);
            d2 = simd.mul_add_e_f32s(x[2], w[2], d2);
            d3 = simd.mul_add_e_f32s(x[3], w[3], d3);
        }
        for (&x, &w) in xr.iter().zip(wr) {
            d0 = simd.mul_add_e_f32s(x, w, d0);
        }
        let d = simd.add_f32s(simd.add_f32s(d0, d1), simd.add_f32s(d2, d3));
        dot += f64::from(simd.reduce_sum_f32s(d));
        for (&x, &w) in xt.iter().zip(wt) {
            dot += f64::from(x) * f64::from(w);
        }
    }
    dot
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(n: usize, seed: u32) -> Vec<f32> {
        let mut state = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                (state as f32 / u32::MAX as f32) * 2.0 - 1.0
            })
            .collect()
    }

    #[test]
    fn rows_match_a_plain_f64_loop_at_odd_widths() {
        for &(rows, dim) in &[(1, 1), (3, 7), (5, 33), (2, 1031), (70, 4099), (9, 2048)] {
            let x = data(rows * dim, 1 + dim as u32);
            let w = data(dim, 7);
            for eps in [None, Some(1e-5)] {
                let map = RowMap {
                    weight: &w,
                    scale: 0.5,
                    offset: 0.25,
                    eps,
                };
                let mut out = vec![0.0; rows];
                map_rows(&x, map, &mut out);
                for (r, &got) in out.iter().enumerate() {
                    let row = &x[r * dim..(r + 1) * dim];
                    let dot: f64 = row
                        .iter()
                        .zip(&w)
                        .map(|(&a, &b)| f64::from(a) * f64::from(b))
                        .sum();
                    let sq: f64 = row.iter().map(|&a| f64::from(a) * f64::from(a)).sum();
                    let norm = eps.map_or(1.0, |eps| 1.0 / (sq / dim as f64 + eps).sqrt());
                    let want = 0.5 * dot * norm + 0.25;
                    assert!(
                        (f64::from(got) - want).abs() <= 1e-5 * (1.0 + want.abs()),
                        "{rows}x{dim}: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn column_sums_match_a_plain_sum() {
        for &(rows, dim) in &[(0, 3), (1, 1), (35, 4096), (17, 13), (40, 1031)] {
            let x = data(rows * dim, 5);
            let got = column_sums(&x, dim);
            for (j, &got) in got.iter().enumerate() {
                let want: f64 = (0..rows).map(|r| f64::from(x[r * dim + j])).sum();
                assert!(
                    (got - want).abs() <= 1e-5,
                    "{rows}x{dim} column {j}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn stream_sum_matches_a_plain_sum() {
        for n in [0, 1, 9, 1023, 1025, 300_001] {
            let x = data(n, 3);
            let want: f64 = x.iter().map(|&a| f64::from(a)).sum();
            assert!((stream_sum(&x) - want).abs() <= 1e-6 * (n as f64).max(1.0));
        }
    }
}
