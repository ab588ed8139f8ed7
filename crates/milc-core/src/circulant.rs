//! Circulant (per-frequency `nu×nu`) approximation of `JᵀWeJ + Wf + WΔf`, used as the
//! preconditioner of the standard norm-optimal ILC solve (II.5)–(II.6).
//!
//! Every block response `h_ij(l)`, `|l| < n`, is placed on a circle of length `m` long enough
//! that no two lags of the trial overlap (`m >= n + max lag + max anticausal lag`, the
//! operator's own product length), so that the lifted `J` is exactly a principal block of the
//! block circulant; this gives block spectra `H(ω_k)` (`ny×nu`). (A circle of length `≈ n`
//! wraps the tail of a slowly decaying response onto its head: on lightly damped responses
//! that doubled the iterations, `docs/benchmarks.md`.)
//! With per-channel mean weights, the symbol is
//! `M(ω_k) = H(ω_k)ᴴ We H(ω_k) + Wf + WΔf` (Hermitian `nu×nu`), and the preconditioner is
//! `z = Eᵀ C⁻¹ E r`: pad `r` to `m` samples, multiply each frequency by `M(ω_k)⁻¹`, truncate.
//! It is symmetric positive definite (a principal block of an SPD circulant inverse), which
//! is what preconditioned CG needs. A tiny ridge (`1e-10·trace/nu`) keeps every `M(ω_k)`
//! invertible when `Wf + WΔf = 0` and `H(ω_k)` is singular.

use std::fmt;
use std::sync::Arc;

use num_complex::Complex64;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};

use crate::fft::transform_len;
use crate::toeplitz::BlockToeplitz;

const RIDGE: f64 = 1e-10;

/// Spectra (`m/2 + 1` bins) of every block `(i, j)` of `J` wrapped onto length `m`, row-major
/// over `(i, j)`; `None` for a zero block. Lags are taken modulo `m`.
pub fn block_spectra(j: &BlockToeplitz, m: usize) -> Vec<Option<Vec<Complex64>>> {
    let mut planner = RealFftPlanner::<f64>::new();
    let r2c = planner.plan_fft_forward(m);
    let mut buf = vec![0.0; m];
    let mut scratch = r2c.make_scratch_vec();
    let mut out = Vec::with_capacity(j.ny() * j.nu());
    for i in 0..j.ny() {
        for c in 0..j.nu() {
            let Some((lo, coeffs)) = j.block(i, c) else {
                out.push(None);
                continue;
            };
            buf.fill(0.0);
            for (idx, &h) in coeffs.iter().enumerate() {
                let pos = (lo + idx as i64).rem_euclid(m as i64) as usize;
                buf[pos] += h;
            }
            let mut spec = r2c.make_output_vec();
            r2c.process_with_scratch(&mut buf, &mut spec, &mut scratch)
                .expect("buffer lengths come from the plan");
            out.push(Some(spec));
        }
    }
    out
}

/// Inverse of a small Hermitian positive definite matrix (row-major), by Gauss–Jordan
/// elimination with partial pivoting.
fn invert(a: &mut [Complex64], k: usize) -> Vec<Complex64> {
    let mut inv = vec![Complex64::new(0.0, 0.0); k * k];
    for i in 0..k {
        inv[i * k + i] = Complex64::new(1.0, 0.0);
    }
    for p in 0..k {
        let piv_row = (p..k)
            .max_by(|&x, &y| a[x * k + p].norm().total_cmp(&a[y * k + p].norm()))
            .unwrap_or(p);
        if piv_row != p {
            for c in 0..k {
                a.swap(p * k + c, piv_row * k + c);
                inv.swap(p * k + c, piv_row * k + c);
            }
        }
        let piv = a[p * k + p];
        let piv = if piv.norm() == 0.0 {
            Complex64::new(f64::MIN_POSITIVE, 0.0)
        } else {
            piv
        };
        for c in 0..k {
            a[p * k + c] /= piv;
            inv[p * k + c] /= piv;
        }
        for r in 0..k {
            if r != p {
                let f = a[r * k + p];
                if f.norm() != 0.0 {
                    for c in 0..k {
                        let (ap, ip) = (a[p * k + c], inv[p * k + c]);
                        a[r * k + c] -= f * ap;
                        inv[r * k + c] -= f * ip;
                    }
                }
            }
        }
    }
    inv
}

/// The circulant preconditioner `z ≈ (JᵀWeJ + Wf + WΔf)⁻¹ r` (see the module docs).
#[derive(Clone)]
pub struct CirculantPreconditioner {
    n: usize,
    nu: usize,
    m: usize,
    r2c: Arc<dyn RealToComplex<f64>>,
    c2r: Arc<dyn ComplexToReal<f64>>,
    /// `M(ω_k)⁻¹ / m`, row-major `nu×nu` per bin.
    inv: Vec<Complex64>,
    /// `max_k ‖H(ω_k)‖_F`, an upper bound of `‖J‖₂`.
    gain_bound: f64,
}

impl fmt::Debug for CirculantPreconditioner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CirculantPreconditioner")
            .field("n", &self.n)
            .field("nu", &self.nu)
            .field("m", &self.m)
            .finish()
    }
}

impl CirculantPreconditioner {
    /// The circle length that embeds every lag of `j`'s trial without overlap.
    pub fn embedding_len(j: &BlockToeplitz) -> usize {
        let (mut lag_max, mut lag_min) = (0i64, 0i64);
        for i in 0..j.ny() {
            for c in 0..j.nu() {
                if let Some((lo, coeffs)) = j.block(i, c) {
                    lag_min = lag_min.min(lo);
                    lag_max = lag_max.max(lo + coeffs.len() as i64 - 1);
                }
            }
        }
        transform_len(j.n() + (lag_max - lag_min) as usize)
    }

    /// Build from `J`, the per-channel mean of `We` (`ny` values) and of `Wf + WΔf` (`nu`).
    pub fn new(j: &BlockToeplitz, we: &[f64], wfdf: &[f64]) -> Self {
        let (ny, nu, n) = (j.ny(), j.nu(), j.n());
        let m = Self::embedding_len(j);
        let nf = m / 2 + 1;
        let spectra = block_spectra(j, m);
        let mut inv = Vec::with_capacity(nf * nu * nu);
        let mut mk = vec![Complex64::new(0.0, 0.0); nu * nu];
        let scale = 1.0 / m as f64;
        let mut gain2 = 0.0f64;
        for k in 0..nf {
            gain2 = gain2.max(
                spectra
                    .iter()
                    .flatten()
                    .map(|h| h[k].norm_sqr())
                    .sum::<f64>(),
            );
            mk.fill(Complex64::new(0.0, 0.0));
            for i in 0..ny {
                for a in 0..nu {
                    let Some(ha) = &spectra[i * nu + a] else {
                        continue;
                    };
                    let ha = ha[k].conj() * we[i];
                    for b in 0..nu {
                        if let Some(hb) = &spectra[i * nu + b] {
                            mk[a * nu + b] += ha * hb[k];
                        }
                    }
                }
            }
            let mut trace = 0.0;
            for a in 0..nu {
                mk[a * nu + a] += wfdf[a];
                trace += mk[a * nu + a].re;
            }
            let ridge = if trace > 0.0 {
                RIDGE * trace / nu as f64
            } else {
                1.0
            };
            for a in 0..nu {
                mk[a * nu + a] += ridge;
            }
            inv.extend(invert(&mut mk, nu).into_iter().map(|v| v * scale));
        }
        let mut planner = RealFftPlanner::<f64>::new();
        CirculantPreconditioner {
            n,
            nu,
            m,
            r2c: planner.plan_fft_forward(m),
            c2r: planner.plan_fft_inverse(m),
            inv,
            gain_bound: gain2.sqrt(),
        }
    }

    /// An upper bound of `‖J‖₂`: the largest Frobenius norm of the block spectra (the lifted
    /// `J` is a principal block of the circulant whose symbol they are).
    pub fn gain_bound(&self) -> f64 {
        self.gain_bound
    }

    /// The circle length `m`.
    pub fn len(&self) -> usize {
        self.m
    }

    /// Always false.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// `z = P r` for lifted `r`, `z` of length `nu·n`.
    pub fn apply(&self, r: &[f64], z: &mut [f64]) {
        let (n, nu, m) = (self.n, self.nu, self.m);
        let nf = m / 2 + 1;
        let mut buf = vec![0.0; m];
        let mut sf = self.r2c.make_scratch_vec();
        let mut si = self.c2r.make_scratch_vec();
        let mut spec: Vec<Vec<Complex64>> = Vec::with_capacity(nu);
        for c in 0..nu {
            buf[..n].copy_from_slice(&r[c * n..(c + 1) * n]);
            buf[n..].fill(0.0);
            let mut s = self.r2c.make_output_vec();
            self.r2c
                .process_with_scratch(&mut buf, &mut s, &mut sf)
                .expect("buffer lengths come from the plan");
            spec.push(s);
        }
        let mut out = vec![Complex64::new(0.0, 0.0); nf];
        for a in 0..nu {
            for k in 0..nf {
                let row = &self.inv[(k * nu + a) * nu..(k * nu + a + 1) * nu];
                out[k] = row.iter().zip(&spec).map(|(w, s)| w * s[k]).sum();
            }
            out[0].im = 0.0;
            if m % 2 == 0 {
                out[nf - 1].im = 0.0;
            }
            self.c2r
                .process_with_scratch(&mut out, &mut buf, &mut si)
                .expect("buffer lengths come from the plan");
            z[a * n..(a + 1) * n].copy_from_slice(&buf[..n]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toeplitz::Method;

    #[test]
    fn spectra_of_a_delay_and_exact_inverse_for_a_scalar_gain() {
        let j = BlockToeplitz::new(vec![0.0, 2.0], 1, 1, 2, 6, 0, Method::Direct).unwrap();
        let s = block_spectra(&j, 6);
        let h = s[0].as_ref().unwrap();
        assert!((h[0].re - 2.0).abs() < 1e-14);
        // pure gain: the preconditioner is exactly (4 + 1)⁻¹ (ridge aside)
        let g = BlockToeplitz::new(vec![2.0], 1, 1, 1, 6, 0, Method::Direct).unwrap();
        let p = CirculantPreconditioner::new(&g, &[1.0], &[1.0]);
        assert!((p.gain_bound() - 2.0).abs() < 1e-14);
        let r = [1.0, -2.0, 3.0, 0.5, 0.0, 1.0];
        let mut z = [0.0; 6];
        p.apply(&r, &mut z);
        for (a, b) in z.iter().zip(r) {
            assert!((a - b / 5.0).abs() < 1e-9, "{a} vs {}", b / 5.0);
        }
    }
}
