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

use num_complex::Complex64;

use crate::fft::{transform_len, RealPlans};
use crate::toeplitz::BlockToeplitz;

const RIDGE: f64 = 1e-10;

/// Spectra (`m/2 + 1` bins) of every block `(i, j)` of `J` wrapped onto length `m`, row-major
/// over `(i, j)`; `None` for a zero block. Lags are taken modulo `m`.
pub fn block_spectra(j: &BlockToeplitz, m: usize) -> Vec<Option<Vec<Complex64>>> {
    let plans = RealPlans::new(m);
    let mut buf = vec![0.0; m];
    let mut scratch = plans.scratch();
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
            let mut spec = vec![Complex64::new(0.0, 0.0); plans.bins()];
            plans.forward(&mut buf, &mut spec, &mut scratch);
            out.push(Some(spec));
        }
    }
    out
}

/// The symbol `M(ω_k) = H(ω_k)ᴴ We H(ω_k) + Wf + WΔf` (row-major `nu×nu`, into `mk`) at bin
/// `k` of `spectra` ([`block_spectra`]), with the ridge that keeps it invertible; returns
/// `‖H(ω_k)‖_F²`.
pub(crate) fn symbol(
    spectra: &[Option<Vec<Complex64>>],
    k: usize,
    we: &[f64],
    wfdf: &[f64],
    ny: usize,
    nu: usize,
    mk: &mut [Complex64],
) -> f64 {
    let gain2 = spectra
        .iter()
        .flatten()
        .map(|h| h[k].norm_sqr())
        .sum::<f64>();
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
    gain2
}

/// `inv = a⁻¹` for a small nonsingular row-major `k×k` matrix (`a` is overwritten): the
/// adjugate over the determinant for `k <= 3` (unless the determinant is zero or not
/// finite), else Gauss–Jordan elimination with partial pivoting.
pub(crate) fn invert_into(a: &mut [Complex64], inv: &mut [Complex64], k: usize) {
    if k <= 3 && small_inverse(a, inv, k) {
        return;
    }
    inv.fill(Complex64::new(0.0, 0.0));
    for i in 0..k {
        inv[i * k + i] = Complex64::new(1.0, 0.0);
    }
    for p in 0..k {
        let mut piv_row = p;
        for r in p + 1..k {
            if a[r * k + p].norm_sqr() > a[piv_row * k + p].norm_sqr() {
                piv_row = r;
            }
        }
        if piv_row != p {
            for c in 0..k {
                a.swap(p * k + c, piv_row * k + c);
                inv.swap(p * k + c, piv_row * k + c);
            }
        }
        let piv = a[p * k + p];
        let piv = if piv.norm_sqr() == 0.0 {
            Complex64::new(f64::MIN_POSITIVE, 0.0)
        } else {
            piv
        };
        let rp = piv.inv();
        for c in 0..k {
            a[p * k + c] *= rp;
            inv[p * k + c] *= rp;
        }
        for r in 0..k {
            if r != p {
                let f = a[r * k + p];
                if f.norm_sqr() != 0.0 {
                    for c in 0..k {
                        let (ap, ip) = (a[p * k + c], inv[p * k + c]);
                        a[r * k + c] -= f * ap;
                        inv[r * k + c] -= f * ip;
                    }
                }
            }
        }
    }
}

/// `inv = a⁻¹` by the adjugate for `k <= 3`; false (nothing written) when `det a` is zero or
/// not finite.
fn small_inverse(a: &[Complex64], inv: &mut [Complex64], k: usize) -> bool {
    let ok = |d: Complex64| d.norm_sqr() > 0.0 && d.re.is_finite() && d.im.is_finite();
    match k {
        1 => {
            if !ok(a[0]) {
                return false;
            }
            inv[0] = a[0].inv();
        }
        2 => {
            let det = a[0] * a[3] - a[1] * a[2];
            if !ok(det) {
                return false;
            }
            let r = det.inv();
            inv[0] = a[3] * r;
            inv[1] = -a[1] * r;
            inv[2] = -a[2] * r;
            inv[3] = a[0] * r;
        }
        3 => {
            let c00 = a[4] * a[8] - a[5] * a[7];
            let c01 = a[5] * a[6] - a[3] * a[8];
            let c02 = a[3] * a[7] - a[4] * a[6];
            let det = a[0] * c00 + a[1] * c01 + a[2] * c02;
            if !ok(det) {
                return false;
            }
            let r = det.inv();
            inv[0] = c00 * r;
            inv[1] = (a[2] * a[7] - a[1] * a[8]) * r;
            inv[2] = (a[1] * a[5] - a[2] * a[4]) * r;
            inv[3] = c01 * r;
            inv[4] = (a[0] * a[8] - a[2] * a[6]) * r;
            inv[5] = (a[2] * a[3] - a[0] * a[5]) * r;
            inv[6] = c02 * r;
            inv[7] = (a[1] * a[6] - a[0] * a[7]) * r;
            inv[8] = (a[0] * a[4] - a[1] * a[3]) * r;
        }
        _ => return false,
    }
    true
}

/// The circulant preconditioner `z ≈ (JᵀWeJ + Wf + WΔf)⁻¹ r` (see the module docs).
#[derive(Clone)]
pub struct CirculantPreconditioner {
    n: usize,
    nu: usize,
    /// The circle's plans (length `m`).
    plans: RealPlans,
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
            .field("m", &self.plans.len)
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
        let mut ik = mk.clone();
        let scale = 1.0 / m as f64;
        let mut gain2 = 0.0f64;
        for k in 0..nf {
            gain2 = gain2.max(symbol(&spectra, k, we, wfdf, ny, nu, &mut mk));
            invert_into(&mut mk, &mut ik, nu);
            inv.extend(ik.iter().map(|v| v * scale));
        }
        CirculantPreconditioner {
            n,
            nu,
            plans: RealPlans::new(m),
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
        self.plans.len
    }

    /// Always false.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// `z = P r` for lifted `r`, `z` of length `nu·n`.
    pub fn apply(&self, r: &[f64], z: &mut [f64]) {
        let (n, nu) = (self.n, self.nu);
        let nf = self.plans.bins();
        let mut buf = vec![0.0; self.plans.len];
        let mut scratch = self.plans.scratch();
        let mut spec = vec![Complex64::new(0.0, 0.0); nu * nf];
        for (c, s) in spec.chunks_mut(nf).enumerate() {
            buf[..n].copy_from_slice(&r[c * n..(c + 1) * n]);
            buf[n..].fill(0.0);
            self.plans.forward(&mut buf, s, &mut scratch);
        }
        let mut out = vec![Complex64::new(0.0, 0.0); nf];
        for a in 0..nu {
            for (k, o) in out.iter_mut().enumerate() {
                let row = &self.inv[(k * nu + a) * nu..(k * nu + a + 1) * nu];
                *o = row.iter().zip(spec.chunks(nf)).map(|(w, s)| w * s[k]).sum();
            }
            self.plans.inverse(&mut out, &mut buf, &mut scratch);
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
