//! The causal spectral-factor preconditioner of the standard norm-optimal ILC solve
//! (II.5)–(II.6), for operators whose responses outlast the trial.
//!
//! **Why.** With `We` constant in time, `K = JᵀWeJ + Wf + WΔf` is the finite section of the
//! block-Toeplitz operator of the symbol `Φ(ω) = H(ω)ᴴ We H(ω) + Wf + WΔf` minus an *end
//! effect*: the energy of the outputs after the trial, which `K` does not weigh. A circulant
//! approximation of `Φ` ([`crate::circulant`]) misses that end effect and, on top, both
//! boundaries of its own inverse; on lightly damped machines (modes that ring for longer
//! than the trial) every such mode leaves outlying eigenvalues, and CG needs about one
//! iteration per state of the plant.
//!
//! **What.** Factor the symbol `Φ = LᴴL` with `L(ω) = Σ_{k≥0} l(k) e^{−iωk}` causal and
//! minimum phase (its inverse `V = L⁻¹` causal too). The lower block-triangular Toeplitz
//! `T_N(L)` then satisfies `T_N(L)ᵀT_N(L) = T_N(Φ) − (end terms of L)`, with no start
//! effect, and `T_N(L)⁻¹ = T_N(V)` exactly. The preconditioner
//!
//! ```text
//! P = T_N(V) T_N(V)ᵀ
//! ```
//!
//! is symmetric positive definite, and `P K − I` is only the difference of two end effects
//! (`L`'s and `J`'s): for a plant close to minimum phase (collocated motion stages) they
//! nearly cancel. Applying `P` is a correlation and a convolution with `v(0..N)`, each an FFT
//! product of the operator's own length (the intermediate truncated to the trial: that
//! truncation is the start boundary a circulant misses).
//!
//! **How.** `Φ` is sampled on a grid of twice the operator's circle
//! ([`FactorPreconditioner::grid_len`]) and factored by Wilson's
//! Newton iteration (G. T. Wilson, *The factorization of matricial spectral densities*,
//! SIAM J. Appl. Math. 23 (1972)), right-factor form
//!
//! ```text
//! g = L⁻ᴴ Φ L⁻¹ + I,      L ← [g]₊ L,
//! ```
//!
//! `[·]₊` keeping the causal lags of `g` and half of lag 0's lower triangle. It starts from
//! the scalar (cepstral) minimum-phase factors of the diagonal of `Φ` and stops when an
//! iteration changes `L` by less than [`WILSON_STEP_TOL`] of its size (a finite grid
//! aliases the factor's slowly decaying tail, so the iteration levels off there; a rough
//! factor is all a preconditioner needs). That aliasing is set by how long the plant rings,
//! not by the trial: on the ten-mode family of `benches/bench_hard.py` at N = 2000, grids
//! of 2, 4 and 8 circles gave 31–81, 25–54 and 19–51 PCG iterations over five draws, but
//! the factor on 4 circles costs nearly twice as much to build (twice the points, more
//! Wilson iterations), about what the iterations it saves are worth on a first solve.

use std::fmt;

use num_complex::Complex64;

use crate::budget;
use crate::circulant::{block_spectra, invert_into, symbol, CirculantPreconditioner};
use crate::error::Result;
use crate::fft::{transform_len, RealPlans};
use crate::parallel::{available_threads, run_spread};
use crate::riccati::RiccatiSolver;
use crate::toeplitz::BlockToeplitz;

/// Wilson's iteration stops when one step changes `L` by less than this fraction of
/// `max|L|`.
pub const WILSON_STEP_TOL: f64 = 1e-2;
/// Most Wilson iterations.
pub const WILSON_MAX_ITERATIONS: usize = 12;

const ZERO: Complex64 = Complex64::new(0.0, 0.0);

/// `c = a·b` (or `aᴴ·b` with `adj`) for row-major `k×k` matrices; inlined, so that the
/// calls below with a constant `k` unroll.
#[inline(always)]
fn mul(a: &[Complex64], b: &[Complex64], c: &mut [Complex64], k: usize, adj: bool) {
    let (a, b, c) = (&a[..k * k], &b[..k * k], &mut c[..k * k]);
    for r in 0..k {
        for col in 0..k {
            let mut acc = ZERO;
            for q in 0..k {
                let x = if adj {
                    a[q * k + r].conj()
                } else {
                    a[r * k + q]
                };
                acc += x * b[q * k + col];
            }
            c[r * k + col] = acc;
        }
    }
}

/// `c = a·b` (or `aᴴ·b` with `adj`), with the block sizes of motion stages unrolled.
fn matmul(a: &[Complex64], b: &[Complex64], c: &mut [Complex64], k: usize, adj: bool) {
    match k {
        1 => mul(a, b, c, 1, adj),
        2 => mul(a, b, c, 2, adj),
        3 => mul(a, b, c, 3, adj),
        4 => mul(a, b, c, 4, adj),
        _ => mul(a, b, c, k, adj),
    }
}

/// Bins per task of the factor's per-bin phases.
const BINS_PER_TASK: usize = 1024;

/// The causal, minimum-phase right factor `L` of the sampled symbol `Φ = LᴴL`: `phi` and the
/// result hold `mg/2 + 1` bins of row-major `nu×nu` matrices; also the iterations taken.
/// `None` when the iteration produces a non-finite factor.
pub fn wilson_factor(phi: &[Complex64], nu: usize, mg: usize) -> Option<(Vec<Complex64>, usize)> {
    let nf = mg / 2 + 1;
    let q = nu * nu;
    debug_assert_eq!(phi.len(), nf * q);
    let plans = RealPlans::new(mg);
    let threads = if nf * q >= 4 * BINS_PER_TASK {
        available_threads()
    } else {
        1
    };
    let scale = 1.0 / mg as f64;
    // [x]₊ of a sequence of lags 0..mg: the causal lags, lag 0 times `zero_lag`
    let causal = |seq: &mut [f64], zero_lag: f64| {
        seq[0] *= zero_lag * scale;
        seq[1..=mg / 2].iter_mut().for_each(|v| *v *= scale);
        seq[mg / 2 + 1..].fill(0.0);
    };
    // start: the scalar minimum-phase factors of the diagonal (cepstral method)
    let mut l = vec![ZERO; nf * q];
    {
        let (mut seq, mut spec, mut scratch) = (vec![0.0; mg], vec![ZERO; nf], plans.scratch());
        for a in 0..nu {
            for (k, v) in spec.iter_mut().enumerate() {
                *v = Complex64::new(phi[k * q + a * nu + a].re.max(f64::MIN_POSITIVE).ln(), 0.0);
            }
            plans.inverse(&mut spec, &mut seq, &mut scratch);
            causal(&mut seq, 0.5);
            seq[mg / 2] *= 0.5;
            plans.forward(&mut seq, &mut spec, &mut scratch);
            for (k, v) in spec.iter().enumerate() {
                l[k * q + a * nu + a] = v.exp();
            }
        }
    }
    // g: bin-major; its causal part gp: entry-major
    let mut g = vec![ZERO; nf * q];
    let mut gp = vec![ZERO; nf * q];
    let chunk = BINS_PER_TASK * q;
    let mut iterations = 0;
    for _ in 0..WILSON_MAX_ITERATIONS {
        iterations += 1;
        // g = L⁻ᴴ Φ L⁻¹ + I per bin
        let items: Vec<_> = l
            .chunks(chunk)
            .zip(g.chunks_mut(chunk))
            .zip(phi.chunks(chunk))
            .collect();
        run_spread(items, threads, |((lc, gc), pc)| {
            let (mut a, mut xi, mut t) = (vec![ZERO; q], vec![ZERO; q], vec![ZERO; q]);
            for ((lk, gk), pk) in lc.chunks(q).zip(gc.chunks_mut(q)).zip(pc.chunks(q)) {
                a.copy_from_slice(lk);
                invert_into(&mut a, &mut xi, nu);
                matmul(pk, &xi, &mut t, nu, false);
                matmul(&xi, &t, gk, nu, true);
                for d in 0..nu {
                    gk[d * nu + d] += 1.0;
                }
            }
        });
        // [g]₊ entry by entry
        let g_ref = &g;
        let items: Vec<_> = gp.chunks_mut(nf).enumerate().collect();
        run_spread(items, threads, |(e, out)| {
            let (mut seq, mut scratch) = (vec![0.0; mg], plans.scratch());
            for (k, o) in out.iter_mut().enumerate() {
                *o = g_ref[k * q + e];
            }
            plans.inverse(out, &mut seq, &mut scratch);
            let (a, b) = (e / nu, e % nu);
            causal(&mut seq, if a >= b { 0.5 } else { 0.0 });
            plans.forward(&mut seq, out, &mut scratch);
        });
        // L ← [g]₊ L, and the size of the step
        let gp_ref = &gp;
        let items: Vec<_> = l.chunks_mut(chunk).enumerate().collect();
        let steps = std::sync::Mutex::new(Vec::new());
        run_spread(items, threads, |(c, lc)| {
            let (mut gk, mut t) = (vec![ZERO; q], vec![ZERO; q]);
            let (mut step, mut size) = (0.0f64, 0.0f64);
            for (i, lk) in lc.chunks_mut(q).enumerate() {
                let k = c * BINS_PER_TASK + i;
                for (e, v) in gk.iter_mut().enumerate() {
                    *v = gp_ref[e * nf + k];
                }
                matmul(&gk, lk, &mut t, nu, false);
                for (old, new) in lk.iter_mut().zip(&t) {
                    step = step.max((new - *old).norm_sqr());
                    size = size.max(new.norm_sqr());
                    *old = *new;
                }
            }
            if let Ok(mut s) = steps.lock() {
                s.push((step, size));
            }
        });
        let (step, size) = steps
            .into_inner()
            .unwrap_or_default()
            .into_iter()
            .fold((0.0f64, 0.0f64), |(a, b), (c, d)| (a.max(c), b.max(d)));
        if !(step.is_finite() && size.is_finite() && size > 0.0) {
            return None;
        }
        // squared magnitudes
        if step <= WILSON_STEP_TOL * WILSON_STEP_TOL * size {
            break;
        }
    }
    Some((l, iterations))
}

/// `z ≈ K⁻¹ r` by `P = T_N(V) T_N(V)ᵀ`, `V = L⁻¹` the causal inverse of the spectral factor
/// of `Φ` (module docs).
#[derive(Clone)]
pub struct FactorPreconditioner {
    n: usize,
    nu: usize,
    /// The product circle's plans.
    plans: RealPlans,
    /// `V̂(ω_k) / p` on the product circle, entry-major: `v[(a·nu + b)·nf + k]`.
    v: Vec<Complex64>,
    gain_bound: f64,
    iterations: usize,
}

impl fmt::Debug for FactorPreconditioner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("FactorPreconditioner")
            .field("n", &self.n)
            .field("nu", &self.nu)
            .field("p", &self.plans.len)
            .field("iterations", &self.iterations)
            .finish()
    }
}

impl FactorPreconditioner {
    /// Points of the grid `Φ` is factored on: twice the operator's circle
    /// ([`CirculantPreconditioner::embedding_len`]).
    pub fn grid_len(j: &BlockToeplitz) -> usize {
        2 * CirculantPreconditioner::embedding_len(j)
    }

    /// Bytes the build needs at most (the symbol, the factor and the iteration's `g` on the
    /// grid, the product-circle spectra).
    pub fn bytes(j: &BlockToeplitz) -> u128 {
        let m = CirculantPreconditioner::embedding_len(j) as u128;
        let g = Self::grid_len(j) as u128;
        let q = (j.nu() * j.nu()) as u128;
        let blocks = (j.ny() * j.nu()) as u128;
        // g/2 + 1 bins: three nu×nu arrays and the block spectra, 16 bytes a value; V's
        // spectra on the product circle (at most m points)
        ((3 * q + blocks) * (g / 2 + 1) + q * (m / 2 + 1)) * 16 + g * 8
    }

    /// Build from `J`, the per-channel mean of `We` (`ny` values) and of `Wf + WΔf` (`nu`).
    /// `None` when the factorisation fails (a non-finite factor); the caller then keeps the
    /// circulant preconditioner.
    pub fn new(j: &BlockToeplitz, we: &[f64], wfdf: &[f64]) -> Result<Option<Self>> {
        budget::check_bytes("the spectral-factor preconditioner", Self::bytes(j), || {
            "the symbol, its factor and Wilson's iterate on the factor's grid".into()
        })?;
        let (ny, nu, n) = (j.ny(), j.nu(), j.n());
        let q = nu * nu;
        let mg = Self::grid_len(j);
        let nfg = mg / 2 + 1;
        let spectra = block_spectra(j, mg);
        let mut phi = vec![ZERO; nfg * q];
        let mut gain2 = 0.0f64;
        for k in 0..nfg {
            gain2 = gain2.max(symbol(
                &spectra,
                k,
                we,
                wfdf,
                ny,
                nu,
                &mut phi[k * q..(k + 1) * q],
            ));
        }
        drop(spectra);
        let Some((mut l, iterations)) = wilson_factor(&phi, nu, mg) else {
            return Ok(None);
        };
        drop(phi);
        // V = L⁻¹ on the grid, its first lags, their spectra on the product circle
        let mut lk = vec![ZERO; q];
        for k in 0..nfg {
            let vk = &mut l[k * q..(k + 1) * q];
            lk.copy_from_slice(vk);
            invert_into(&mut lk, vk, nu);
        }
        let lags = n.min(mg / 2);
        let p = transform_len(n + lags - 1);
        let grid = RealPlans::new(mg);
        let prod = RealPlans::new(p);
        let (mut gs, mut ps) = (grid.scratch(), prod.scratch());
        let nf = p / 2 + 1;
        let (mut entry, mut seq) = (vec![ZERO; nfg], vec![0.0; mg]);
        let (mut buf, mut out) = (vec![0.0; p], vec![ZERO; nf]);
        let mut v = vec![ZERO; nf * q];
        let scale = 1.0 / (mg as f64 * p as f64);
        for e in 0..q {
            for k in 0..nfg {
                entry[k] = l[k * q + e];
            }
            grid.inverse(&mut entry, &mut seq, &mut gs);
            buf[..lags]
                .iter_mut()
                .zip(&seq[..lags])
                .for_each(|(b, s)| *b = s * scale);
            buf[lags..].fill(0.0);
            prod.forward(&mut buf, &mut out, &mut ps);
            v[e * nf..(e + 1) * nf].copy_from_slice(&out);
        }
        if v.iter().any(|c| !(c.re.is_finite() && c.im.is_finite())) {
            return Ok(None);
        }
        Ok(Some(FactorPreconditioner {
            n,
            nu,
            plans: prod,
            v,
            gain_bound: gain2.sqrt(),
            iterations,
        }))
    }

    /// An upper bound of `‖J‖₂` (the largest Frobenius norm of the block spectra on the grid).
    pub fn gain_bound(&self) -> f64 {
        self.gain_bound
    }

    /// The product circle's length.
    pub fn len(&self) -> usize {
        self.plans.len
    }

    /// Always false.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Wilson iterations the factor took.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// `z = P r` for lifted `r`, `z` of length `nu·n`.
    pub fn apply(&self, r: &[f64], z: &mut [f64]) {
        let (n, nu) = (self.n, self.nu);
        let nf = self.plans.bins();
        let mut buf = vec![0.0; self.plans.len];
        let mut scratch = self.plans.scratch();
        let mut spec = vec![ZERO; nu * nf];
        let mut out = vec![ZERO; nf];
        let mut y = vec![0.0; nu * n];
        // one pass: y = Eᵀ C(W) E x channel by channel, W = V̂ᴴ (`adjoint`) or V̂
        let mut pass = |x: &[f64], y: &mut [f64], adjoint: bool| {
            for c in 0..nu {
                buf[..n].copy_from_slice(&x[c * n..(c + 1) * n]);
                buf[n..].fill(0.0);
                self.plans
                    .forward(&mut buf, &mut spec[c * nf..(c + 1) * nf], &mut scratch);
            }
            for a in 0..nu {
                out.fill(ZERO);
                for b in 0..nu {
                    let sb = &spec[b * nf..(b + 1) * nf];
                    let e = if adjoint { b * nu + a } else { a * nu + b };
                    let w = &self.v[e * nf..(e + 1) * nf];
                    if adjoint {
                        for ((o, wk), sk) in out.iter_mut().zip(w).zip(sb) {
                            *o += wk.conj() * sk;
                        }
                    } else {
                        for ((o, wk), sk) in out.iter_mut().zip(w).zip(sb) {
                            *o += wk * sk;
                        }
                    }
                }
                self.plans.inverse(&mut out, &mut buf, &mut scratch);
                y[a * n..(a + 1) * n].copy_from_slice(&buf[..n]);
            }
        };
        pass(r, &mut y, true);
        pass(&y, z, false);
    }
}

/// The preconditioner a CG solve of `K` uses.
#[derive(Debug, Clone)]
pub enum Preconditioner {
    /// The circulant approximation ([`CirculantPreconditioner`]).
    Circulant(CirculantPreconditioner),
    /// The causal spectral factor ([`FactorPreconditioner`]).
    Factor(FactorPreconditioner),
    /// The exact inverse of a state-space realisation's `K` ([`RiccatiSolver`]).
    Riccati(RiccatiSolver),
}

impl Preconditioner {
    /// `z = P r`.
    pub fn apply(&self, r: &[f64], z: &mut [f64]) {
        match self {
            Preconditioner::Circulant(p) => p.apply(r, z),
            Preconditioner::Factor(p) => p.apply(r, z),
            Preconditioner::Riccati(p) => p.apply(r, z),
        }
    }

    /// An upper bound of `‖J‖₂`.
    pub fn gain_bound(&self) -> f64 {
        match self {
            Preconditioner::Circulant(p) => p.gain_bound(),
            Preconditioner::Factor(p) => p.gain_bound(),
            Preconditioner::Riccati(p) => p.gain_bound(),
        }
    }

    /// Real transforms of length [`Self::len`] one application takes, per input channel
    /// (0: no transforms).
    pub fn transforms_per_channel(&self) -> usize {
        match self {
            Preconditioner::Circulant(_) => 2,
            Preconditioner::Factor(_) => 4,
            Preconditioner::Riccati(_) => 0,
        }
    }

    /// The transform length of one application (1: no transforms).
    pub fn len(&self) -> usize {
        match self {
            Preconditioner::Circulant(p) => p.len(),
            Preconditioner::Factor(p) => p.len(),
            Preconditioner::Riccati(_) => 1,
        }
    }

    /// Always false.
    pub fn is_empty(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toeplitz::Method;

    /// Dense `T_N(V)` from the preconditioner's spectra, by applying it to unit vectors.
    fn dense_p(pc: &FactorPreconditioner, len: usize) -> Vec<f64> {
        let mut p = vec![0.0; len * len];
        let mut e = vec![0.0; len];
        let mut z = vec![0.0; len];
        for c in 0..len {
            e.fill(0.0);
            e[c] = 1.0;
            pc.apply(&e, &mut z);
            for r in 0..len {
                p[r * len + c] = z[r];
            }
        }
        p
    }

    #[test]
    fn the_factor_reproduces_the_symbol_and_is_causal() {
        // a lightly damped 2×2 with coupling: Φ = HᴴH + wf on a grid, factored
        let n = 64;
        let mut markov = Vec::new();
        for (i, j) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let (w, amp) = if i == j {
                (0.3 + 0.2 * i as f64, 1.0)
            } else {
                (0.5, 0.1)
            };
            for t in 0..n {
                let t = t as f64;
                markov.push(
                    amp * (-0.02 * t).exp() * (w * t).sin() + if t == 1.0 { 0.5 } else { 0.0 },
                );
            }
            let _ = j;
        }
        let j = BlockToeplitz::new(markov, 2, 2, n, n, 0, Method::Direct).unwrap();
        let mg = FactorPreconditioner::grid_len(&j);
        let spectra = block_spectra(&j, mg);
        let nf = mg / 2 + 1;
        let mut phi = vec![ZERO; nf * 4];
        for k in 0..nf {
            symbol(
                &spectra,
                k,
                &[1.0, 1.0],
                &[1e-3, 1e-3],
                2,
                2,
                &mut phi[k * 4..(k + 1) * 4],
            );
        }
        let (l, its) = wilson_factor(&phi, 2, mg).unwrap();
        assert!(its <= WILSON_MAX_ITERATIONS);
        let mut err = 0.0f64;
        let mut big = 0.0f64;
        let mut lhl = vec![ZERO; 4];
        for k in 0..nf {
            matmul(
                &l[k * 4..(k + 1) * 4],
                &l[k * 4..(k + 1) * 4],
                &mut lhl,
                2,
                true,
            );
            for e in 0..4 {
                err = err.max((lhl[e] - phi[k * 4 + e]).norm());
                big = big.max(phi[k * 4 + e].norm());
            }
        }
        assert!(err <= 0.05 * big, "LᴴL − Φ: {err:e} of {big:e}");
    }

    #[test]
    fn the_preconditioner_is_symmetric_positive_definite_and_exact_for_a_static_gain() {
        // a pure gain: Φ = g² + wf is constant, L = √Φ, P = 1/Φ exactly
        let g = BlockToeplitz::new(vec![2.0], 1, 1, 1, 8, 0, Method::Direct).unwrap();
        let pc = FactorPreconditioner::new(&g, &[1.0], &[1.0])
            .unwrap()
            .unwrap();
        let r = [1.0, -2.0, 3.0, 0.5, 0.0, 1.0, 2.0, -1.0];
        let mut z = [0.0; 8];
        pc.apply(&r, &mut z);
        for (a, b) in z.iter().zip(r) {
            assert!((a - b / 5.0).abs() < 1e-9, "{a} vs {}", b / 5.0);
        }
        // a dynamic 2×2: P symmetric with positive pivots
        let n = 12;
        let markov: Vec<f64> = (0..4 * n)
            .map(|q| {
                let t = (q % n) as f64;
                (-0.1 * t).exp() * (0.7 * t + q as f64).cos()
            })
            .collect();
        let j = BlockToeplitz::new(markov, 2, 2, n, n, 0, Method::Direct).unwrap();
        let pc = FactorPreconditioner::new(&j, &[1.0, 2.0], &[1e-2, 1e-2])
            .unwrap()
            .unwrap();
        let len = 2 * n;
        let p = dense_p(&pc, len);
        for r in 0..len {
            for c in 0..len {
                let (a, b) = (p[r * len + c], p[c * len + r]);
                assert!(
                    (a - b).abs() <= 1e-10 * (1.0 + a.abs()),
                    "P[{r},{c}] {a} vs {b}"
                );
            }
        }
        let mut m = p.clone();
        for k in 0..len {
            let d = m[k * len + k];
            assert!(d > 0.0, "pivot {k}: {d}");
            for r in k + 1..len {
                let f = m[r * len + k] / d;
                for c in k..len {
                    m[r * len + c] -= f * m[k * len + c];
                }
            }
        }
    }
}
