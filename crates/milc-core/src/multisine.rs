//! The FRF of periodic multisine experiments, by averaging over steady-state periods.
//!
//! Each of `nexp` experiments has `T + P` periods of `N` samples; the first `T` are the
//! transient. Per excited line `k` and steady-state period `p` the DFTs `U_p(k)` (nu × nexp)
//! and `Y_p(k)` (ny × nexp) are averaged over the periods (Ū, Ȳ), and the variance of the
//! period average is `σ²_Ȳ = var_p(Y_p)/P` (`ddof = 1`). The experiments come in `R`
//! realisations of `nmix` patterns. Per realisation and line, over the inputs the design
//! excites there:
//! - `H_r(k) = Ȳ(k)·Ū(k)⁺`, and `σ²_H = Σ_e σ²_Ȳ,e·|(Ū⁺)_e|²`;
//! - `H` is the mean of the `H_r`.
//!
//! With `R >= 2`, `σ_H` is the scatter of the realisations, `√(Σ_r |H_r − H|²/(R − 1)/R)`,
//! which holds the nonlinear distortions too; else the period scatter above. The coherence of
//! each element is `|H|²/(|H|² + M·σ²)`, with M = R or P, clipped to [0, 1]. A line where the
//! excited inputs' Ū is zero or dependent (its smallest singular value at most `1e-12` of
//! the largest |Ū| of the record) is refused, named in Hz.

use faer::Mat;
use num_complex::Complex64;

use crate::error::{fmt_g, CoreError, Result};
use crate::fft::real_plans;

/// The smallest singular value of an excitation's Ū, relative to the largest |Ū| of the
/// record, below which a line's FRF is undetermined.
pub const DEPENDENT_EXCITATION: f64 = 1e-12;

/// What [`frf_multisine`] needs of a multisine design.
#[derive(Clone, Debug)]
pub struct Design<'a> {
    /// Samples per period, N.
    pub period: usize,
    /// Steady-state periods, P (>= 2).
    pub periods: usize,
    /// Transient periods, T.
    pub transient: usize,
    /// The excited DFT bins of a period (`nl` of them, each < N/2 + 1).
    pub lines: &'a [usize],
    /// Which inputs each line excites: row-major `(nu, nl)`.
    pub excited: &'a [bool],
    /// Patterns per realisation, nmix; `nexp = R·nmix`.
    pub patterns: usize,
    /// The sample rate (Hz), for the lines' frequencies in messages.
    pub fs: f64,
}

/// H, σ and the coherence at the design's lines, each row-major `(ny, nu, nl)`.
#[derive(Clone, Debug, PartialEq)]
pub struct MultisineFrf {
    /// The estimate (0 where an input is not excited at a line).
    pub h: Vec<Complex64>,
    /// Its standard deviation.
    pub sigma: Vec<f64>,
    /// The coherence, in [0, 1].
    pub coherence: Vec<f64>,
}

/// The per-period averages of one record's channels at the lines and, with `variance`, the
/// variance of each average (else empty), each `[channel][experiment][line]` flattened as
/// `(c·nexp + e)·nl + k`.
fn period_spectra(
    x: &[f64],
    nexp: usize,
    c: usize,
    d: &Design<'_>,
    variance: bool,
) -> (Vec<Complex64>, Vec<f64>) {
    let (n_per, p) = (d.period, d.periods);
    let n = n_per * (p + d.transient);
    let nl = d.lines.len();
    let zero = Complex64::new(0.0, 0.0);
    let (plan, _) = real_plans(n_per);
    let mut buf = vec![0.0; n_per];
    let mut spec = vec![zero; n_per / 2 + 1];
    let mut mean = vec![zero; c * nexp * nl];
    let mut var = vec![0.0; if variance { c * nexp * nl } else { 0 }];
    let mut per = vec![zero; p * nl];
    for e in 0..nexp {
        for ch in 0..c {
            for q in 0..p {
                let start = (d.transient + q) * n_per;
                for (t, b) in buf.iter_mut().enumerate() {
                    *b = x[(e * n + start + t) * c + ch];
                }
                plan.process(&mut buf, &mut spec)
                    .expect("buffers of the plan's lengths");
                for (k, &line) in d.lines.iter().enumerate() {
                    per[q * nl + k] = spec[line];
                }
            }
            for k in 0..nl {
                let m = (0..p).map(|q| per[q * nl + k]).sum::<Complex64>() / p as f64;
                let at = (ch * nexp + e) * nl + k;
                mean[at] = m;
                if variance {
                    let v = (0..p)
                        .map(|q| (per[q * nl + k] - m).norm_sqr())
                        .sum::<f64>()
                        / (p - 1) as f64;
                    var[at] = v / p as f64;
                }
            }
        }
    }
    (mean, var)
}

/// The estimate of the module docs from `f` (row-major `(nexp, n, nu)`) and `y`
/// (`(nexp, n, ny)`), `n = N·(T + P)`.
pub fn frf_multisine(
    f: &[f64],
    y: &[f64],
    nexp: usize,
    nu: usize,
    ny: usize,
    d: &Design<'_>,
) -> Result<MultisineFrf> {
    let n = d.period * (d.periods + d.transient);
    let nl = d.lines.len();
    if f.len() != nexp * n * nu || y.len() != nexp * n * ny {
        return Err(CoreError::shape(
            "f, y",
            format!("({nexp}, {n}, nu = {nu}) and ({nexp}, {n}, ny = {ny})"),
            format!("{} and {} values", f.len(), y.len()),
        ));
    }
    if d.periods < 2 {
        return Err(CoreError::invalid(
            "periods",
            format!(
                "at least 2 steady-state periods are needed, got {}",
                d.periods
            ),
        ));
    }
    let half = d.period / 2 + 1;
    if d.excited.len() != nu * nl || d.lines.iter().any(|&l| l >= half) {
        return Err(CoreError::invalid(
            "design",
            format!("expected lines below {half} and ({nu}, {nl}) excitation flags"),
        ));
    }
    if d.patterns == 0 || nexp % d.patterns != 0 {
        return Err(CoreError::invalid(
            "design",
            format!(
                "expected experiments in realisations of {} patterns, got {nexp}",
                d.patterns
            ),
        ));
    }
    let (um, _) = period_spectra(f, nexp, nu, d, false);
    let (ym, vy) = period_spectra(y, nexp, ny, d, true);
    let reals = nexp / d.patterns;
    let nmix = d.patterns;
    let zero = Complex64::new(0.0, 0.0);
    let scale = um.iter().fold(0.0f64, |a, z| a.max(z.norm()));
    let idx = |i: usize, j: usize, k: usize| (i * nu + j) * nl + k;
    let mut hr = vec![zero; reals * ny * nu * nl];
    let mut var_h = vec![0.0; ny * nu * nl];
    for r in 0..reals {
        for k in 0..nl {
            let on: Vec<usize> = (0..nu).filter(|&j| d.excited[j * nl + k]).collect();
            let u = Mat::<Complex64>::from_fn(on.len(), nmix, |a, e| {
                um[(on[a] * nexp + r * nmix + e) * nl + k]
            });
            let undetermined = || {
                CoreError::invalid(
                    "data.f",
                    format!(
                        "the excitation of inputs {on:?} is zero or dependent at {} Hz \
                         (realisation {r}): the FRF is undetermined there",
                        fmt_g(d.lines[k] as f64 * d.fs / d.period as f64, 6)
                    ),
                )
            };
            if on.is_empty() || scale == 0.0 {
                return Err(undetermined());
            }
            let svd = u.svd().map_err(|_| undetermined())?;
            let s = svd.S().column_vector();
            let rank = on.len().min(nmix);
            let smin = (0..rank).fold(f64::INFINITY, |m, i| m.min(s[i].re));
            if smin <= DEPENDENT_EXCITATION * scale {
                return Err(undetermined());
            }
            // Ū⁺ = V·S⁻¹·Uᴴ, (nmix, nu_on)
            let (uu, vv) = (svd.U(), svd.V());
            let pinv = Mat::<Complex64>::from_fn(nmix, on.len(), |e, a| {
                (0..rank)
                    .map(|i| vv[(e, i)] * uu[(a, i)].conj() / s[i].re)
                    .sum::<Complex64>()
            });
            for i in 0..ny {
                for (a, &j) in on.iter().enumerate() {
                    let (mut h, mut v) = (zero, 0.0);
                    for e in 0..nmix {
                        let at = (i * nexp + r * nmix + e) * nl + k;
                        h += ym[at] * pinv[(e, a)];
                        v += vy[at] * pinv[(e, a)].norm_sqr();
                    }
                    hr[r * ny * nu * nl + idx(i, j, k)] = h;
                    var_h[idx(i, j, k)] += v;
                }
            }
        }
    }
    let size = ny * nu * nl;
    let mut h = vec![zero; size];
    for r in 0..reals {
        for (o, x) in h.iter_mut().zip(&hr[r * size..(r + 1) * size]) {
            *o += x / reals as f64;
        }
    }
    let (sigma, m_avg): (Vec<f64>, f64) = if reals >= 2 {
        let s = (0..size)
            .map(|q| {
                let ss: f64 = (0..reals)
                    .map(|r| (hr[r * size + q] - h[q]).norm_sqr())
                    .sum();
                (ss / (reals - 1) as f64 / reals as f64).sqrt()
            })
            .collect();
        (s, reals as f64)
    } else {
        (var_h.iter().map(|v| v.sqrt()).collect(), d.periods as f64)
    };
    let coherence = h
        .iter()
        .zip(&sigma)
        .map(|(hq, sq)| {
            let h2 = hq.norm_sqr();
            (h2 / (h2 + m_avg * sq * sq).max(1e-300)).clamp(0.0, 1.0)
        })
        .collect();
    Ok(MultisineFrf {
        h,
        sigma,
        coherence,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_static_two_by_two_gain_is_recovered_from_two_patterns() {
        // y = G·f with G = [[2, -1], [0.5, 3]]; patterns [1, 1] and [1, -1] on one line
        let (n_per, p, t) = (16usize, 3usize, 1usize);
        let n = n_per * (p + t);
        let line = 3usize;
        let g = [[2.0, -1.0], [0.5, 3.0]];
        let mix = [[1.0, 1.0], [1.0, -1.0]];
        let mut f = vec![0.0; 2 * n * 2];
        let mut y = vec![0.0; 2 * n * 2];
        for e in 0..2 {
            for s in 0..n {
                let base =
                    (2.0 * std::f64::consts::PI * line as f64 * s as f64 / n_per as f64).cos();
                let u = [mix[e][0] * base, mix[e][1] * base];
                for j in 0..2 {
                    f[(e * n + s) * 2 + j] = u[j];
                }
                for i in 0..2 {
                    y[(e * n + s) * 2 + i] = g[i][0] * u[0] + g[i][1] * u[1];
                }
            }
        }
        let d = Design {
            period: n_per,
            periods: p,
            transient: t,
            lines: &[line],
            excited: &[true, true],
            patterns: 2,
            fs: 1000.0,
        };
        let est = frf_multisine(&f, &y, 2, 2, 2, &d).unwrap();
        for i in 0..2 {
            for j in 0..2 {
                assert!((est.h[i * 2 + j] - Complex64::new(g[i][j], 0.0)).norm() < 1e-12);
                assert!(est.sigma[i * 2 + j] < 1e-12);
            }
        }
        // the same pattern twice: dependent, refused at 187.5 Hz
        let mut same = f.clone();
        same.copy_within(0..n * 2, n * 2);
        let err = frf_multisine(&same, &y, 2, 2, 2, &d)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("inputs [0, 1] is zero or dependent at 187.5 Hz"),
            "{err}"
        );
    }
}
