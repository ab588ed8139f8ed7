//! Krylov-subspace recycling for the repeated solves of standard norm-optimal ILC (II.6):
//! every trial solves `K Δ = b` with the same `K` and a new `b`.
//!
//! The first conjugate-gradient solve keeps its first preconditioned residuals (the Lanczos
//! vectors of `P K`) and its coefficients. From them, Rayleigh–Ritz on the Lanczos
//! tridiagonal gives approximate eigenvectors of `P K`; the converged ones whose eigenvalues
//! lie far from 1 (the directions the circulant preconditioner `P` gets wrong: the start and
//! end of the trial, the samples a delay does not reach) span the recycled space `W`. Later
//! solves use the balancing (BNN) preconditioner
//!
//! ```text
//! P_B = (I − Q K) P (I − K Q) + Q,      Q = W (WᵀKW)⁻¹ Wᵀ,
//! ```
//!
//! symmetric positive definite for any `W` of full rank, which maps `W` exactly and leaves
//! the clustered rest of the spectrum to `P`; they start from the Galerkin solution
//! `x₀ = Q b`. Costs per iteration: four products with `nu·n × k` matrices.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};

/// Largest number of recycled vectors.
pub const MAX_VECTORS: usize = 64;
/// Memory for the Lanczos vectors kept by a first solve, and for `W` and `KW` together.
pub const MAX_BYTES: usize = 128 << 20;
/// Fewest kept Lanczos vectors worth a Rayleigh–Ritz step.
pub const MIN_LANCZOS: usize = 8;
/// Largest number of Lanczos vectors kept (bounds the `s×s` eigenproblem).
pub const MAX_LANCZOS: usize = 400;
/// A Ritz pair is kept when its residual estimate is below this fraction of its value.
const RITZ_RTOL: f64 = 1e-4;
/// Ritz values inside `[1/OUTLIER, OUTLIER]` are left to the preconditioner.
const OUTLIER: f64 = 2.0;

/// Lanczos vectors and coefficients gathered by a first CG solve.
#[derive(Debug)]
pub struct LanczosStore {
    len: usize,
    cap: usize,
    /// Normalised preconditioned residuals `z_i / √(r_iᵀz_i)`, one after another.
    z: Vec<f64>,
    alpha: Vec<f64>,
    beta: Vec<f64>,
    open: bool,
}

impl LanczosStore {
    /// A store for vectors of `len` values, within [`MAX_BYTES`] / 2 and [`MAX_LANCZOS`].
    pub fn new(len: usize) -> Self {
        let cap = (MAX_BYTES / 2 / (8 * len.max(1))).min(MAX_LANCZOS);
        LanczosStore {
            len,
            cap,
            z: Vec::new(),
            alpha: Vec::new(),
            beta: Vec::new(),
            open: cap >= MIN_LANCZOS,
        }
    }

    /// Record iteration `i`'s preconditioned residual `z` with `rz = rᵀz`, before its step.
    pub fn push_vector(&mut self, z: &[f64], rz: f64) {
        if !self.open || self.vectors() >= self.cap || rz.is_nan() || rz <= 0.0 {
            self.open = false;
            return;
        }
        let s = 1.0 / rz.sqrt();
        self.z.extend(z.iter().map(|v| v * s));
    }

    /// Record the step length `α_i` and the next `β_i = r_{i+1}ᵀz_{i+1} / r_iᵀz_i`.
    pub fn push_coefficients(&mut self, alpha: f64, beta: f64) {
        if self.open && self.alpha.len() < self.vectors() {
            self.alpha.push(alpha);
            self.beta.push(beta);
        }
    }

    /// Stop recording (a restart breaks the Lanczos relation).
    pub fn close(&mut self) {
        self.open = false;
    }

    fn vectors(&self) -> usize {
        self.z.len() / self.len.max(1)
    }

    /// Approximate eigenvectors of `P K` with outlying eigenvalues (at most `k_max`),
    /// orthonormalised, as columns of a `len × k` matrix; `None` when too few were found.
    pub fn outlying_ritz_vectors(&self, k_max: usize) -> Option<Mat<f64>> {
        let s = self.alpha.len().min(self.vectors());
        if s < MIN_LANCZOS {
            return None;
        }
        // the Lanczos tridiagonal of P K in the basis of the normalised z_i
        let mut t = Mat::<f64>::zeros(s, s);
        for i in 0..s {
            let (a, b) = (self.alpha[i], self.beta[i]);
            t[(i, i)] = 1.0 / a
                + if i > 0 {
                    self.beta[i - 1] / self.alpha[i - 1]
                } else {
                    0.0
                };
            if i + 1 < s {
                let off = -b.sqrt() / a;
                t[(i, i + 1)] = off;
                t[(i + 1, i)] = off;
            }
        }
        let next = self.beta[s - 1].sqrt() / self.alpha[s - 1];
        let eig = t.self_adjoint_eigen(Side::Lower).ok()?;
        let (vals, vecs) = (eig.S(), eig.U());
        let mut cand: Vec<(f64, usize)> = (0..s)
            .filter_map(|q| {
                let theta = vals[q];
                let resid = (next * vecs[(s - 1, q)]).abs();
                let outlying = !(1.0 / OUTLIER..=OUTLIER).contains(&theta);
                (theta > 0.0 && outlying && resid <= RITZ_RTOL * theta)
                    .then(|| (theta.ln().abs(), q))
            })
            .collect();
        cand.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut chosen: Vec<usize> = Vec::new();
        for &(_, q) in &cand {
            // a lost-orthogonality Lanczos run repeats converged values: keep one copy
            let dup = chosen
                .iter()
                .any(|&c| (vals[c] - vals[q]).abs() <= 1e-8 * vals[q].abs());
            if !dup {
                chosen.push(q);
            }
            if chosen.len() == k_max {
                break;
            }
        }
        if chosen.is_empty() {
            return None;
        }
        let z = MatRef::from_column_major_slice(&self.z[..s * self.len], self.len, s);
        let sel = Mat::from_fn(s, chosen.len(), |r, c| vecs[(r, chosen[c])]);
        let mut w = Mat::<f64>::zeros(self.len, chosen.len());
        matmul(w.as_mut(), Accum::Replace, z, sel.as_ref(), 1.0, Par::Seq);
        orthonormalise(w)
    }
}

/// Columns orthonormalised (the `Q` of a Householder QR, blocked); the columns whose
/// component orthogonal to the earlier ones is below `1e-8` of their norm (nearly dependent
/// on them) are dropped. `None` if none is left.
fn orthonormalise(w: Mat<f64>) -> Option<Mat<f64>> {
    let (len, k) = (w.nrows(), w.ncols());
    if k == 0 || len < k {
        return None;
    }
    let norms: Vec<f64> = (0..k)
        .map(|c| crate::gram::norm(&w.col(c).iter().copied().collect::<Vec<f64>>()))
        .collect();
    let qr = w.qr();
    let (q, r) = (qr.compute_thin_Q(), qr.thin_R());
    let kept: Vec<usize> = (0..k)
        .filter(|&c| norms[c].is_finite() && norms[c] > 0.0 && r[(c, c)].abs() > 1e-8 * norms[c])
        .collect();
    if kept.is_empty() {
        return None;
    }
    Some(Mat::from_fn(len, kept.len(), |i, c| q[(i, kept[c])]))
}

/// A recycled space `W` with `KW` and the Cholesky factor of `E = WᵀKW`.
#[derive(Debug)]
pub struct Deflation {
    w: Mat<f64>,
    kw: Mat<f64>,
    /// Lower Cholesky factor of `E`.
    e_chol: Mat<f64>,
}

impl Deflation {
    /// From `W` (orthonormal columns) and `KW`; `None` if `WᵀKW` is not safely positive
    /// definite (then nothing is recycled).
    pub fn new(w: Mat<f64>, kw: Mat<f64>) -> Option<Self> {
        let k = w.ncols();
        let mut e = Mat::<f64>::zeros(k, k);
        matmul(
            e.as_mut(),
            Accum::Replace,
            w.transpose(),
            kw.as_ref(),
            1.0,
            Par::Seq,
        );
        let sym = Mat::from_fn(k, k, |r, c| 0.5 * (e[(r, c)] + e[(c, r)]));
        let llt = sym.llt(Side::Lower).ok()?;
        let l = llt.L().to_owned();
        let dmax = (0..k).map(|i| sym[(i, i)]).fold(0.0f64, f64::max);
        let pmin = (0..k)
            .map(|i| l[(i, i)] * l[(i, i)])
            .fold(f64::MAX, f64::min);
        if pmin.is_nan() || pmin <= 1e-12 * dmax {
            return None;
        }
        Some(Deflation { w, kw, e_chol: l })
    }

    /// Number of recycled vectors.
    pub fn dim(&self) -> usize {
        self.w.ncols()
    }

    /// Bytes held.
    pub fn bytes(len: usize, k: usize) -> usize {
        2 * 8 * len * k
    }

    /// `y = E⁻¹ y` in place.
    fn e_solve(&self, y: &mut [f64]) {
        crate::factor::cholesky_solve_in_place(&self.e_chol, y);
    }

    fn t_mul(m: &Mat<f64>, v: &[f64], out: &mut [f64]) {
        let len = v.len();
        matmul(
            MatMut::from_column_major_slice_mut(out, out.len(), 1),
            Accum::Replace,
            m.transpose(),
            MatRef::from_column_major_slice(v, len, 1),
            1.0,
            Par::Seq,
        );
    }

    fn mul_add(m: &Mat<f64>, y: &[f64], out: &mut [f64], alpha: f64) {
        let len = out.len();
        matmul(
            MatMut::from_column_major_slice_mut(out, len, 1),
            Accum::Add,
            m.as_ref(),
            MatRef::from_column_major_slice(y, y.len(), 1),
            alpha,
            Par::Seq,
        );
    }

    /// The Galerkin start `x₀ = Q b` and its residual `r₀ = b − K x₀` (no product with K).
    pub fn start(&self, b: &[f64], x: &mut [f64], r: &mut [f64]) {
        let mut y = vec![0.0; self.dim()];
        Self::t_mul(&self.w, b, &mut y);
        self.e_solve(&mut y);
        x.fill(0.0);
        Self::mul_add(&self.w, &y, x, 1.0);
        r.copy_from_slice(b);
        Self::mul_add(&self.kw, &y, r, -1.0);
    }

    /// `z = P_B v` with the balancing preconditioner (module docs); `precond(u, z)` applies
    /// `P`, `u` is scratch of `v`'s length.
    pub fn apply(
        &self,
        v: &[f64],
        z: &mut [f64],
        u: &mut [f64],
        precond: impl Fn(&[f64], &mut [f64]),
    ) {
        let k = self.dim();
        let (mut y1, mut y2) = (vec![0.0; k], vec![0.0; k]);
        Self::t_mul(&self.w, v, &mut y1);
        self.e_solve(&mut y1);
        u.copy_from_slice(v);
        Self::mul_add(&self.kw, &y1, u, -1.0);
        precond(u, z);
        Self::t_mul(&self.kw, z, &mut y2);
        self.e_solve(&mut y2);
        y1.iter_mut().zip(&y2).for_each(|(a, b)| *a -= b);
        Self::mul_add(&self.w, &y1, z, 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balancing_preconditioner_is_exact_on_w_and_orthonormalisation_drops_dependents() {
        // K = diag(1..=6), W = span(e0, e1), P = I: P_B K w = w on W
        let len = 6;
        let kdiag: Vec<f64> = (1..=len).map(|v| v as f64).collect();
        let mut w = Mat::<f64>::zeros(len, 3);
        w[(0, 0)] = 2.0;
        w[(1, 1)] = 1.0;
        w[(1, 2)] = 1.0; // dependent on column 1
        let w = orthonormalise(w).unwrap();
        assert_eq!(w.ncols(), 2);
        let kw = Mat::from_fn(len, 2, |r, c| kdiag[r] * w[(r, c)]);
        let d = Deflation::new(w, kw).unwrap();
        let mut kv = vec![0.0; len];
        kv[1] = kdiag[1] * 1.0; // K e1
        let (mut z, mut u) = (vec![0.0; len], vec![0.0; len]);
        d.apply(&kv, &mut z, &mut u, |a, b| b.copy_from_slice(a));
        for (q, v) in z.iter().enumerate() {
            let want = if q == 1 { 1.0 } else { 0.0 };
            assert!((v - want).abs() < 1e-14, "{z:?}");
        }
        // the Galerkin start solves exactly for b in K·W
        let (mut x, mut r) = (vec![0.0; len], vec![0.0; len]);
        d.start(&kv, &mut x, &mut r);
        assert!((x[1] - 1.0).abs() < 1e-14 && r.iter().all(|v| v.abs() < 1e-14));
    }
}
