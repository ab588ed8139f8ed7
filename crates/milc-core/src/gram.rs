//! Weighted Gram products of tall lifted matrices (`XᵀWY`, `XᵀWv`) and the dot product they
//! are built from; the only nθ-independent work of a basis update besides the `JΨ` products.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::weights::Weight;

/// Rows per chunk when a per-sample weight is streamed.
const CHUNK: usize = 4096;

/// `a · b`, with eight partial sums (vectorises; a single running sum is latency-bound).
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (xa, xb) in ca.zip(cb) {
        for q in 0..8 {
            acc[q] += xa[q] * xb[q];
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// Which runs of `n` values of `x` hold a nonzero: for `k` lifted columns of `c` channels one
/// after another, `nz[col·c + ch]`; and the first non-finite value's position, if any.
pub fn nonzero_runs(x: &[f64], n: usize) -> (Vec<bool>, Option<usize>) {
    let mut nz = Vec::with_capacity(x.len() / n);
    let mut bad = false;
    for run in x.chunks_exact(n) {
        let (mut any, mut nonfinite) = (false, false);
        for &v in run {
            any |= v != 0.0;
            nonfinite |= !v.is_finite();
        }
        nz.push(any);
        bad |= nonfinite;
    }
    debug_assert_eq!(nz.len() * n, x.len());
    let first = if bad {
        x.iter().position(|v| !v.is_finite())
    } else {
        None
    };
    (nz, first)
}

/// `Xᵀ W Y` for column-major tall matrices `x` (`rows × kx`) and `y` (`rows × ky`) whose
/// rows are lifted samples of `c = rows / n` channels, `W` diagonal. Streams row chunks.
///
/// `same_runs`: `x` and `y` are the same matrix and these are its nonzero `(column,
/// channel)` runs (from [`nonzero_runs`]); with scalar or per-channel weights a channel's
/// zero runs are skipped (a basis column usually drives one or two channels only).
pub fn weighted_gram(
    x: &[f64],
    y: &[f64],
    rows: usize,
    n: usize,
    w: &Weight,
    same_runs: Option<&[bool]>,
) -> Mat<f64> {
    let (kx, ky) = (x.len() / rows, y.len() / rows);
    let mut out = Mat::<f64>::zeros(kx, ky);
    if w.is_zero() {
        return out;
    }
    // Scalar and per-channel weights: one product per channel block, no copies.
    let per_channel: Option<Vec<f64>> = match w {
        Weight::Scalar(v) => Some(vec![*v; rows / n]),
        Weight::Channel(v) => Some(v.clone()),
        Weight::Sample(_) => None,
    };
    if let Some(wc) = per_channel {
        let c = rows / n;
        let mut dense: Vec<(usize, f64)> = Vec::with_capacity(c);
        for (ch, &wv) in wc.iter().enumerate() {
            if wv == 0.0 {
                continue;
            }
            if let Some(nz) = same_runs {
                let used: Vec<usize> = (0..kx).filter(|&col| nz[col * c + ch]).collect();
                if used.len() < kx {
                    let run = |col: usize| &x[col * rows + ch * n..col * rows + (ch + 1) * n];
                    for (a, &i) in used.iter().enumerate() {
                        for &j in &used[..=a] {
                            let v = wv * dot(run(i), run(j));
                            out[(i, j)] += v;
                            if i != j {
                                out[(j, i)] += v;
                            }
                        }
                    }
                    continue;
                }
            }
            dense.push((ch, wv));
        }
        // (splitting these by rows over two threads is slower at the sizes of a basis
        // update: the worker's wake-up costs more than half the product)
        if dense.len() == c && dense.iter().all(|&(_, wv)| wv == dense[0].1) {
            // one weight for every channel: a single product over all rows (faster than one
            // per channel)
            let xc = MatRef::from_column_major_slice(x, rows, kx);
            let yc = MatRef::from_column_major_slice(y, rows, ky);
            matmul(
                out.as_mut(),
                Accum::Add,
                xc.transpose(),
                yc,
                dense[0].1,
                Par::Seq,
            );
            return out;
        }
        for (ch, wv) in dense {
            let xc = MatRef::from_column_major_slice_with_stride(&x[ch * n..], n, kx, rows);
            let yc = MatRef::from_column_major_slice_with_stride(&y[ch * n..], n, ky, rows);
            matmul(out.as_mut(), Accum::Add, xc.transpose(), yc, wv, Par::Seq);
        }
        return out;
    }
    let mut wy = Mat::<f64>::zeros(CHUNK.min(rows), ky);
    let mut wv = vec![0.0; CHUNK.min(rows)];
    let mut r0 = 0;
    while r0 < rows {
        let r1 = (r0 + CHUNK).min(rows);
        let h = r1 - r0;
        for (q, v) in wv[..h].iter_mut().enumerate() {
            let r = r0 + q;
            *v = w.at(r / n, r % n, n);
        }
        if wv[..h].iter().any(|v| *v != 0.0) {
            for l in 0..ky {
                let col = &y[l * rows + r0..l * rows + r1];
                for q in 0..h {
                    wy[(q, l)] = wv[q] * col[q];
                }
            }
            let xc = MatRef::from_column_major_slice_with_stride(&x[r0..], h, kx, rows);
            matmul(
                out.as_mut(),
                Accum::Add,
                xc.transpose(),
                wy.as_ref().subrows(0, h),
                1.0,
                Par::Seq,
            );
        }
        r0 = r1;
    }
    out
}

/// `Xᵀ (W v)` for a column-major `x` (`rows × k`) and a lifted vector `v`.
pub fn weighted_dot(x: &[f64], v: &[f64], n: usize, w: &Weight) -> Vec<f64> {
    let rows = v.len();
    let mut wv = vec![0.0; rows];
    w.mul(v, &mut wv, n);
    x.chunks(rows).map(|col| dot(col, &wv)).collect()
}

/// Largest magnitude of `v` (0 for an empty slice).
pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, x| a.max(x.abs()))
}

/// Exponent bound of [`binary_exponent`]: `2^±EXPONENT_BOUND` is a normal float64, and so is
/// its reciprocal.
pub const EXPONENT_BOUND: i32 = 1000;

/// The exponent `e` with `m / 2^e` in `[0.5, 1)` for a finite `m > 0` (C's `frexp`), clamped
/// to `±EXPONENT_BOUND`; 0 for 0 or a non-finite `m`. Scaling by `2^-e` ([`pow2`]) is exact.
pub fn binary_exponent(m: f64) -> i32 {
    let m = m.abs();
    if m == 0.0 || !m.is_finite() {
        return 0;
    }
    let (m, shift) = if m < f64::MIN_POSITIVE {
        (m * pow2(64), 64)
    } else {
        (m, 0)
    };
    let biased = ((m.to_bits() >> 52) & 0x7ff) as i32;
    (biased - 1022 - shift).clamp(-EXPONENT_BOUND, EXPONENT_BOUND)
}

/// `2^e` exactly, for `|e| <= 1022`.
pub fn pow2(e: i32) -> f64 {
    debug_assert!(e.abs() <= 1022);
    f64::from_bits(((e + 1023) as u64) << 52)
}

/// `x·2^e`, exact unless the result leaves float64's normal range (in steps of at most
/// `2^±EXPONENT_BOUND`, each a normal float64).
pub fn ldexp(mut x: f64, mut e: i32) -> f64 {
    while e > EXPONENT_BOUND {
        x *= pow2(EXPONENT_BOUND);
        e -= EXPONENT_BOUND;
    }
    while e < -EXPONENT_BOUND {
        x *= pow2(-EXPONENT_BOUND);
        e += EXPONENT_BOUND;
    }
    x * pow2(e)
}

/// Euclidean norm of `v` without overflow or underflow: scaled by its largest magnitude.
pub fn norm(v: &[f64]) -> f64 {
    let m = v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    let inv = 1.0 / m;
    let s: f64 = v.iter().map(|x| (x * inv) * (x * inv)).sum();
    m * s.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_and_norm() {
        let a: Vec<f64> = (0..19).map(f64::from).collect();
        assert_eq!(dot(&a, &a), (0..19).map(|k| (k * k) as f64).sum::<f64>());
        assert!((norm(&[3e200, 4e200]) - 5e200).abs() < 1e186);
        assert!((norm(&[3e-200, 4e-200]) - 5e-200).abs() < 1e-214);
        assert_eq!(norm(&[0.0, 0.0]), 0.0);
    }

    #[test]
    fn binary_exponents_scale_exactly() {
        for m in [1.0, 0.75, 3.0, 1e160, 1e-160, 5e-320, 1e300] {
            let e = binary_exponent(m);
            let r = m * pow2(-e);
            assert!(
                (0.5..1.0).contains(&r) || e.abs() == EXPONENT_BOUND,
                "{m} {e} {r}"
            );
        }
        assert_eq!(binary_exponent(0.0), 0);
        assert_eq!(binary_exponent(f64::NAN), 0);
        assert_eq!(pow2(-3), 0.125);
        assert_eq!(ldexp(1e-300, 1500), 1e-300 * pow2(1000) * pow2(500));
        assert_eq!(ldexp(3.0, -2), 0.75);
        assert_eq!(max_abs(&[1.0, -4.0, 2.0]), 4.0);
    }
}
