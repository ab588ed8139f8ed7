//! The H1 estimate of a MIMO frequency response from one record, by Welch's averaging.
//!
//! The record's `n` samples of the inputs f (`nu` channels) and outputs y (`ny`) are cut into
//! segments of `w.len()` samples that overlap by `noverlap`, each multiplied by the window `w`
//! and transformed (one-sided). Per frequency line the cross spectra are summed over the
//! segments, `S_ff[a, b] = Σ conj(F_a)·F_b`, `S_yf[i, b] = Σ conj(F_b)·Y_i`,
//! `S_yy[i] = Σ |Y_i|²` (SciPy's `csd(x, y) = E[conj(X)·Y]`; a spectrum's scaling cancels in
//! everything below, so none is applied), and
//! - `H = S_yf·S_ff⁻ᵀ` (`S_ff·Hᵀ = S_yfᵀ`) where `cond₂(S_ff) < COND_LIMIT`, the line
//!   undetermined (H = 0, σ = ∞) elsewhere;
//! - the multiple coherence of output i, `γ²ᵢ = Σ_{a,b} H_ib·S_ff[a, b]·conj(H_ia) / S_yy[i]`,
//!   clipped to [0, 1], the same for every input;
//! - the standard deviation of each H_ib, `|H_ib|·√((1 − γ²ᵢ) / (2·γ²ᵢ·averages))`.

use faer::linalg::solvers::Solve;
use faer::Mat;
use num_complex::Complex64;

use crate::error::{CoreError, Result};
use crate::fft::real_plans;

/// The condition number of `S_ff` above which a line's H is undetermined.
pub const COND_LIMIT: f64 = 1e12;

/// The estimate on the lines `0, fs/m, …, ⌊m/2⌋·fs/m` of a window of `m` samples.
#[derive(Clone, Debug, PartialEq)]
pub struct WelchFrf {
    /// The number of lines, `⌊m/2⌋ + 1`.
    pub lines: usize,
    /// H, row-major `(ny, nu, lines)`.
    pub h: Vec<Complex64>,
    /// γ², row-major `(ny, nu, lines)`.
    pub coherence: Vec<f64>,
    /// σ of H, row-major `(ny, nu, lines)`; ∞ on undetermined lines.
    pub sigma: Vec<f64>,
    /// Whether each line is determined (`cond₂(S_ff) < COND_LIMIT`).
    pub determined: Vec<bool>,
    /// The number of segments averaged.
    pub averages: usize,
}

/// The H1 estimate (module docs) from `f` (row-major `(n, nu)`) and `y` (`(n, ny)`) with the
/// window `w` (its length the segment's) and `noverlap` samples of overlap.
pub fn frf_welch(
    f: &[f64],
    nu: usize,
    y: &[f64],
    ny: usize,
    w: &[f64],
    noverlap: usize,
) -> Result<WelchFrf> {
    let m = w.len();
    if nu == 0 || ny == 0 || f.len() % nu != 0 || y.len() != f.len() / nu * ny {
        return Err(CoreError::shape(
            "f, y",
            "(n, nu) and (n, ny) with the same n and nu, ny >= 1",
            format!(
                "{} and {} values for nu = {nu}, ny = {ny}",
                f.len(),
                y.len()
            ),
        ));
    }
    let n = f.len() / nu;
    if m < 2 || m > n {
        return Err(CoreError::invalid(
            "nperseg",
            format!("expected a segment of 2 to {n} samples (the record), got {m}"),
        ));
    }
    if noverlap >= m {
        return Err(CoreError::invalid(
            "noverlap",
            format!("expected fewer than the segment's {m} samples, got {noverlap}"),
        ));
    }
    let step = m - noverlap;
    let averages = (n - m) / step + 1;
    let lines = m / 2 + 1;
    let zero = Complex64::new(0.0, 0.0);
    let (plan, _) = real_plans(m);
    let mut buf = vec![0.0; m];
    let mut fs_ = vec![zero; nu * lines];
    let mut ys_ = vec![zero; ny * lines];
    let (mut sff, mut syf) = (vec![zero; lines * nu * nu], vec![zero; lines * ny * nu]);
    let mut syy = vec![0.0; lines * ny];
    let mut transform = |x: &[f64], c: usize, ch: usize, start: usize, out: &mut [Complex64]| {
        for (t, b) in buf.iter_mut().enumerate() {
            *b = x[(start + t) * c + ch] * w[t];
        }
        // straight into the channel's row of spectra (`lines` bins: the plan's output)
        plan.process(&mut buf, out)
            .expect("buffers of the plan's lengths");
    };
    for s in 0..averages {
        let start = s * step;
        for a in 0..nu {
            transform(f, nu, a, start, &mut fs_[a * lines..(a + 1) * lines]);
        }
        for i in 0..ny {
            transform(y, ny, i, start, &mut ys_[i * lines..(i + 1) * lines]);
        }
        for k in 0..lines {
            for a in 0..nu {
                let fa = fs_[a * lines + k].conj();
                for b in 0..nu {
                    sff[(k * nu + a) * nu + b] += fa * fs_[b * lines + k];
                }
            }
            for i in 0..ny {
                let yi = ys_[i * lines + k];
                syy[k * ny + i] += yi.norm_sqr();
                for b in 0..nu {
                    syf[(k * ny + i) * nu + b] += fs_[b * lines + k].conj() * yi;
                }
            }
        }
    }
    let mut out = WelchFrf {
        lines,
        h: vec![zero; ny * nu * lines],
        coherence: vec![0.0; ny * nu * lines],
        sigma: vec![f64::INFINITY; ny * nu * lines],
        determined: vec![false; lines],
        averages,
    };
    for k in 0..lines {
        let s = Mat::<Complex64>::from_fn(nu, nu, |a, b| sff[(k * nu + a) * nu + b]);
        let sv = s
            .singular_values()
            .map_err(|_| CoreError::invalid("f", "the cross spectrum's SVD did not converge"))?;
        let (hi, lo) = sv
            .iter()
            .fold((0.0f64, f64::INFINITY), |(h, l), &v| (h.max(v), l.min(v)));
        let cond = hi / lo;
        if cond.is_nan() || cond >= COND_LIMIT {
            continue;
        }
        out.determined[k] = true;
        let rhs = Mat::<Complex64>::from_fn(nu, ny, |b, i| syf[(k * ny + i) * nu + b]);
        let ht = s.partial_piv_lu().solve(&rhs); // (nu, ny): Hᵀ
        for i in 0..ny {
            let mut num = zero;
            for a in 0..nu {
                for b in 0..nu {
                    num += ht[(b, i)] * s[(a, b)] * ht[(a, i)].conj();
                }
            }
            let g = (num.re / syy[k * ny + i].max(1e-300)).clamp(0.0, 1.0);
            for b in 0..nu {
                let at = (i * nu + b) * lines + k;
                let hib = ht[(b, i)];
                out.h[at] = hib;
                out.coherence[at] = g;
                out.sigma[at] =
                    hib.norm() * ((1.0 - g) / (2.0 * g * averages as f64).max(1e-300)).sqrt();
            }
        }
    }
    if !out.determined.iter().any(|&d| d) {
        return Err(CoreError::invalid(
            "f",
            "the excitation's cross spectrum is singular at every frequency (an input is \
             zero, or inputs are dependent): the FRF is undetermined",
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hann(m: usize) -> Vec<f64> {
        (0..m)
            .map(|t| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * t as f64 / m as f64).cos())
            .collect()
    }

    /// A deterministic broadband signal (a linear congruential sequence, centred).
    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect()
    }

    #[test]
    fn a_two_input_fir_is_recovered_exactly_without_noise() {
        // y0 = 2·f0[t−1] − f1[t], y1 = 0.5·f1[t−2]: circular within no segment, so H is exact
        // only up to leakage; with a record far longer than the FIR the error is small
        let n = 8192;
        let (a, b) = (noise(n, 1), noise(n, 2));
        let f: Vec<f64> = (0..n).flat_map(|t| [a[t], b[t]]).collect();
        let y: Vec<f64> = (0..n)
            .flat_map(|t| {
                let d1 = if t >= 1 { a[t - 1] } else { 0.0 };
                let d2 = if t >= 2 { b[t - 2] } else { 0.0 };
                [2.0 * d1 - b[t], 0.5 * d2]
            })
            .collect();
        let m = 256;
        let est = frf_welch(&f, 2, &y, 2, &hann(m), m / 2).unwrap();
        assert_eq!((est.lines, est.averages), (129, 63));
        for k in [8, 40, 100] {
            let om = 2.0 * std::f64::consts::PI * k as f64 / m as f64;
            let q = |d: f64| Complex64::from_polar(1.0, -om * d);
            let want = [
                [q(1.0) * 2.0, -q(0.0)],
                [Complex64::new(0.0, 0.0), q(2.0) * 0.5],
            ];
            for i in 0..2 {
                for j in 0..2 {
                    let got = est.h[(i * 2 + j) * est.lines + k];
                    assert!((got - want[i][j]).norm() < 0.02, "{i} {j} {k}: {got}");
                }
                assert!(est.coherence[(i * 2) * est.lines + k] > 0.99);
            }
        }
    }

    #[test]
    fn dependent_or_bad_inputs_are_refused() {
        let n = 512;
        let a = noise(n, 3);
        let f: Vec<f64> = (0..n).flat_map(|t| [a[t], 2.0 * a[t]]).collect();
        let err = frf_welch(&f, 2, &a, 1, &hann(64), 32).unwrap_err();
        assert!(
            err.to_string().contains("singular at every frequency"),
            "{err}"
        );
        assert!(frf_welch(&a, 1, &a, 1, &hann(1024), 0).is_err());
        assert!(frf_welch(&a, 1, &a, 1, &hann(64), 64).is_err());
        assert!(frf_welch(&a, 1, &a[..10], 1, &hann(8), 0).is_err());
    }
}
