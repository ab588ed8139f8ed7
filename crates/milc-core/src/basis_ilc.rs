//! Norm-optimal ILC with basis functions (II.7)–(II.14) and its analysis (IV.3)–(IV.12), (V.1).
//!
//! With `f = Ψθ` the update is
//!
//! ```text
//! θ_{j+1} = Q θ_j + L e_j,
//! A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ = (JΨ)ᵀWe(JΨ) + Ψᵀ(Wf + WΔf)Ψ        (V.1)
//! Q = A⁻¹[(JΨ)ᵀWe(JΨ) + ΨᵀWΔfΨ],   L = A⁻¹(JΨ)ᵀWe               (II.14)
//! ```
//!
//! computed matrix-free: `JΨ` costs `nθ` operator products (done once per basis, see
//! [`BasisIlc::prepare`]), everything after that is `nθ×nθ` work plus one pass over `e_j`.
//! `L` is formed only on request ([`BasisProblem::gains`]).
//!
//! ## Numerics
//! * Columns are scaled, `A_s = D A D` with `D = diag(A)^(-1/2)` (a zero column keeps
//!   `d = 1`), before anything is factored.
//! * If the scaled condition number (from the eigenvalues of `A_s`) is below
//!   [`FALLBACK_COND`], `A_s` is factored by Cholesky.
//! * Otherwise the stacked whitened matrix `M_s = [We^½ JΨ; (Wf + WΔf)^½ Ψ] D` (with
//!   `M_sᵀM_s = A_s`) is reduced to its `R` factor by a streamed Householder QR (row chunks,
//!   no tall matrix is stored) and the SVD of `R` gives the spectrum of `A_s` without squaring
//!   the condition number; solves then use that SVD (semi-normal equations with the accurate
//!   `R`).
//! * `A` is singular when the scaled condition number is at least [`SINGULAR_COND`]; the
//!   columns in the span of the corresponding eigenvectors form the dependent groups (see
//!   [`dependent_groups`]).

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::{Llt, Solve};
use faer::{Accum, Mat, MatRef, Par, Side};

use crate::error::{CoreError, Result};
use crate::toeplitz::BlockToeplitz;
use crate::weights::Weight;

/// Scaled condition number of `A` above which the Cholesky path is abandoned for the QR/SVD
/// of the stacked whitened matrix.
pub const FALLBACK_COND: f64 = 1e8;
/// Scaled condition number of `A` from which it is treated as singular (`1/(100·eps)`-ish:
/// beyond it the solution has no correct digits in the weak directions).
pub const SINGULAR_COND: f64 = 1e14;
/// Default eigenvalue ratio `λ_i(A_s)/λ_max(A_s)` below which the analysis reports columns
/// as nearly dependent.
pub const DEPENDENT_RTOL: f64 = 1e-8;
/// A column belongs to a dependent group when its squared weight in the near-null space
/// (the diagonal of the projector onto it) exceeds this; two columns are in the same group
/// when their projector entry exceeds it in magnitude.
pub const GROUP_TOL: f64 = 0.01;

const CHUNK: usize = 4096;

/// Below this many lifted samples in `JΨ` (`nθ·ny·n`) the columns are computed on one
/// thread. Back to back (a Rust loop), 12 columns at n = 2000 take 275 µs on 2 threads
/// against 422 µs on one; called from a Python trial loop the pool's second worker is often
/// asleep and slow to wake on a VM, and the update was no faster (best 598 against 622 µs,
/// median 727–900 against 681–720 µs), so mid-sized problems stay on one thread.
pub const PARALLEL_MIN_WORK: usize = 1 << 18;

fn threads(work: usize) -> usize {
    if work < PARALLEL_MIN_WORK {
        return 1;
    }
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// `a · b`, with eight partial sums (vectorises; a single running sum is latency-bound).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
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
fn nonzero_runs(x: &[f64], n: usize) -> (Vec<bool>, Option<usize>) {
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
fn weighted_gram(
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
        // (splitting these by rows over two threads was slower at N = 2000: 107–170 µs
        // against 62, the worker's wake-up costs more than half the product)
        if dense.len() == c && dense.iter().all(|&(_, wv)| wv == dense[0].1) {
            // one weight for every channel: a single product over all rows (57 µs against
            // 62 for three per-channel ones at N = 2000, nθ = 12)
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
fn weighted_dot(x: &[f64], v: &[f64], n: usize, w: &Weight) -> Vec<f64> {
    let rows = v.len();
    let mut wv = vec![0.0; rows];
    w.mul(v, &mut wv, n);
    x.chunks(rows).map(|col| dot(col, &wv)).collect()
}

/// Columns in the span of the eigenvectors `v[:, i]` with `lam[i] <= thresh`, grouped.
///
/// With `V0` those eigenvectors, `P = V0 V0ᵀ` is the projector onto the near-null space (it
/// does not depend on the basis chosen inside a repeated eigenvalue). Column `i` is involved
/// when `P_ii > GROUP_TOL`; involved columns `i`, `j` are linked when `|P_ij| > GROUP_TOL`;
/// the groups are the connected components, each sorted, ordered by their first column.
pub fn dependent_groups(v: MatRef<'_, f64>, lam: &[f64], thresh: f64) -> Vec<Vec<usize>> {
    let k = v.nrows();
    let null: Vec<usize> = (0..lam.len()).filter(|&i| lam[i] <= thresh).collect();
    if null.is_empty() {
        return Vec::new();
    }
    let p = |i: usize, j: usize| -> f64 { null.iter().map(|&q| v[(i, q)] * v[(j, q)]).sum() };
    let involved: Vec<bool> = (0..k).map(|i| p(i, i) > GROUP_TOL).collect();
    let mut label = vec![usize::MAX; k];
    let mut groups = Vec::new();
    for s in 0..k {
        if !involved[s] || label[s] != usize::MAX {
            continue;
        }
        let g = groups.len();
        let mut stack = vec![s];
        label[s] = g;
        let mut members = Vec::new();
        while let Some(i) = stack.pop() {
            members.push(i);
            for j in 0..k {
                if involved[j] && label[j] == usize::MAX && p(i, j).abs() > GROUP_TOL {
                    label[j] = g;
                    stack.push(j);
                }
            }
        }
        members.sort_unstable();
        groups.push(members);
    }
    groups
}

/// The learning law's data that do not depend on a basis: `J` and the weights.
#[derive(Debug, Clone)]
pub struct BasisIlc {
    j: BlockToeplitz,
    we: Weight,
    wf: Weight,
    wdf: Weight,
}

fn check_weight(name: &str, w: &Weight, c: usize, n: usize) -> Result<()> {
    let ok = match w {
        Weight::Scalar(_) => true,
        Weight::Channel(v) => v.len() == c,
        Weight::Sample(v) => v.len() == c * n,
    };
    if ok {
        Ok(())
    } else {
        Err(CoreError::shape(
            name,
            format!("a scalar, {c} or {} values", c * n),
            "a different length",
        ))
    }
}

impl BasisIlc {
    /// `We` acts on the `ny` outputs, `Wf` and `WΔf` on the `nu` inputs.
    pub fn new(j: BlockToeplitz, we: Weight, wf: Weight, wdf: Weight) -> Result<Self> {
        let (ny, nu, n) = (j.ny(), j.nu(), j.n());
        check_weight("We", &we, ny, n)?;
        check_weight("Wf", &wf, nu, n)?;
        check_weight("Wdf", &wdf, nu, n)?;
        Ok(BasisIlc { j, we, wf, wdf })
    }

    /// The model `J`.
    pub fn operator(&self) -> &BlockToeplitz {
        &self.j
    }

    /// Compute `JΨ`, `A`, `Q`'s numerator and the factorisation for a basis `psi` given as
    /// `ntheta` lifted columns one after another (`ntheta·nu·n` values, column `k` at
    /// `psi[k·nu·n ..]`, channel-major inside). Reuse the result while `J` and `Ψ` are
    /// unchanged: updates then cost `O(nθ·(ny·n + nθ²))`.
    ///
    /// A singular `A` is not an error here (the analysis still works); [`BasisProblem::update`]
    /// and [`BasisProblem::gains`] report it.
    pub fn prepare(&self, psi: Vec<f64>, ntheta: usize) -> Result<BasisProblem> {
        let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
        let cn = nu * n;
        if ntheta == 0 || psi.len() != ntheta * cn {
            return Err(CoreError::shape(
                "psi",
                format!("ntheta >= 1 columns of nu·n = {cn} values"),
                format!("{} values for ntheta = {ntheta}", psi.len()),
            ));
        }
        let (runs, nonfinite) = nonzero_runs(&psi, n);
        if let Some(pos) = nonfinite {
            let (k, r) = (pos / cn, pos % cn);
            return Err(CoreError::InvalidArgument(format!(
                "psi is not finite in column {k} at channel {}, sample {} (value {})",
                r / n,
                r % n,
                psi[pos]
            )));
        }
        // psi's length and finiteness are checked above
        let jpsi = self
            .j
            .apply_columns_with_runs(&psi, ntheta, threads(ntheta * ny * n), &runs);
        let wfdf = self.wf.sum(&self.wdf, nu, n);
        let g_e = weighted_gram(&jpsi, &jpsi, ny * n, n, &self.we, None);
        let g_f = weighted_gram(&psi, &psi, cn, n, &wfdf, Some(&runs));
        let g_df = weighted_gram(&psi, &psi, cn, n, &self.wdf, Some(&runs));
        let a = Mat::from_fn(ntheta, ntheta, |i, j| {
            let (x, y) = (g_e[(i, j)] + g_f[(i, j)], g_e[(j, i)] + g_f[(j, i)]);
            0.5 * (x + y)
        });
        let bq = Mat::from_fn(ntheta, ntheta, |i, j| {
            0.5 * (g_e[(i, j)] + g_e[(j, i)] + g_df[(i, j)] + g_df[(j, i)])
        });
        let mut prob = BasisProblem {
            ny,
            nu,
            n,
            ntheta,
            psi,
            runs,
            jpsi,
            we: self.we.clone(),
            wfdf,
            a,
            bq,
            fac: Factor::default(),
        };
        prob.fac = prob.factor();
        Ok(prob)
    }
}

/// Factorisation of the scaled `A_s = D A D`.
#[derive(Debug)]
struct Factor {
    d: Vec<f64>,
    llt: Option<Llt<f64>>,
    /// Eigenvectors of `A_s` (columns), eigenvalues ascending in `lam`.
    v: Mat<f64>,
    lam: Vec<f64>,
    method: &'static str,
}

impl Default for Factor {
    fn default() -> Self {
        Factor {
            d: Vec::new(),
            llt: None,
            v: Mat::zeros(0, 0),
            lam: Vec::new(),
            method: "cholesky",
        }
    }
}

impl Factor {
    fn lmax(&self) -> f64 {
        self.lam.last().copied().unwrap_or(0.0)
    }
    fn cond(&self) -> f64 {
        let lmin = self.lam.first().copied().unwrap_or(0.0);
        if lmin <= 0.0 {
            f64::INFINITY
        } else {
            self.lmax() / lmin
        }
    }
    fn is_singular(&self) -> bool {
        // cond() is never NaN: it is +inf for a non-positive smallest eigenvalue
        self.cond() >= SINGULAR_COND || self.cond().is_nan()
    }
    fn rank(&self) -> usize {
        let t = self.lmax() / SINGULAR_COND;
        if self.lmax() <= 0.0 {
            return 0;
        }
        self.lam.iter().filter(|&&l| l > t).count()
    }
    /// `x = A⁻¹ rhs` in place (`rhs` is `nθ × k`); the pseudo-inverse (eigenvalues at most
    /// `λ_max/SINGULAR_COND` dropped) when `A` is singular.
    fn solve(&self, mut rhs: faer::MatMut<'_, f64>) {
        let k = self.d.len();
        for c in 0..rhs.ncols() {
            for i in 0..k {
                rhs[(i, c)] *= self.d[i];
            }
        }
        if let Some(llt) = &self.llt {
            llt.solve_in_place(rhs.as_mut());
        } else {
            let t = self.lmax() / SINGULAR_COND;
            let mut y = Mat::<f64>::zeros(k, rhs.ncols());
            matmul(
                y.as_mut(),
                Accum::Replace,
                self.v.transpose(),
                rhs.as_ref(),
                1.0,
                Par::Seq,
            );
            for i in 0..k {
                let s = if self.lam[i] > t && self.lam[i] > 0.0 {
                    1.0 / self.lam[i]
                } else {
                    0.0
                };
                for c in 0..y.ncols() {
                    y[(i, c)] *= s;
                }
            }
            matmul(
                rhs.as_mut(),
                Accum::Replace,
                self.v.as_ref(),
                y.as_ref(),
                1.0,
                Par::Seq,
            );
        }
        for c in 0..rhs.ncols() {
            for i in 0..k {
                rhs[(i, c)] *= self.d[i];
            }
        }
    }
}

/// A basis-ILC problem for one basis Ψ: cached `JΨ`, `A` and its factorisation.
#[derive(Debug)]
pub struct BasisProblem {
    ny: usize,
    nu: usize,
    n: usize,
    ntheta: usize,
    psi: Vec<f64>,
    /// Nonzero `(column, channel)` runs of `psi` (see [`nonzero_runs`]).
    runs: Vec<bool>,
    jpsi: Vec<f64>,
    we: Weight,
    wfdf: Weight,
    a: Mat<f64>,
    bq: Mat<f64>,
    fac: Factor,
}

/// The result of [`BasisProblem::analyze`] (IV.6)–(IV.12), (V.1).
#[derive(Debug, Clone)]
pub struct Analysis {
    /// `Q − L·J0·Ψ`, row-major `nθ × nθ` (IV.6).
    pub convergence_matrix: Vec<f64>,
    /// `σ̄(Q − L·J0·Ψ)` (IV.9) in the `A`-norm `‖θ‖²_A = θᵀAθ = ‖JΨθ‖²_We + ‖Ψθ‖²_(Wf+WΔf)`:
    /// the weighted size of the output and feedforward that θ produces. It does not depend on
    /// the units (or any reparametrisation) of θ, unlike a plain 2-norm of raw θ, which mixes
    /// kg, N·s/m and N·m/rad³; `< 1` proves monotonic convergence of θ in that norm.
    pub convergence_norm: f64,
    /// `ρ(Q − L·J0·Ψ)`.
    pub spectral_radius: f64,
    /// Monotonic convergence of θ in the 2-norm: `σ̄ < 1` (IV.9)–(IV.10).
    pub converges: bool,
    /// `A ≻ 0` (IV.11): the scaled condition number is below [`SINGULAR_COND`].
    pub positive_definite: bool,
    /// Singular values of `A` (unscaled), descending (V.1).
    pub singular_values: Vec<f64>,
    /// `σ_max(A)/σ_min(A)` (unscaled; infinite when `σ_min = 0`).
    pub cond: f64,
    /// Condition number of the column-scaled `A_s`.
    pub scaled_cond: f64,
    /// Numerical rank of `A` (after column scaling).
    pub rank: usize,
    /// Groups of nearly dependent columns (indices).
    pub dependent: Vec<Vec<usize>>,
    /// `e∞` (IV.12), lifted `ny·n`, when `S·r` was given and `I − Q + L·J0·Ψ` is invertible.
    pub e_inf: Option<Vec<f64>>,
    /// `θ∞` for the same case.
    pub theta_inf: Option<Vec<f64>>,
    /// `"cholesky"` or `"qr-svd"`: how `A` was factored.
    pub method: &'static str,
}

impl BasisProblem {
    /// Number of basis columns `nθ`.
    pub fn ntheta(&self) -> usize {
        self.ntheta
    }
    /// `A` (V.1), row-major.
    pub fn a(&self) -> Vec<f64> {
        row_major(self.a.as_ref())
    }
    /// `JΨ`, column after column (`nθ·ny·n` values).
    pub fn jpsi(&self) -> &[f64] {
        &self.jpsi
    }
    /// `"cholesky"` or `"qr-svd"`.
    pub fn method(&self) -> &'static str {
        self.fac.method
    }

    fn factor(&self) -> Factor {
        let k = self.ntheta;
        let d: Vec<f64> = (0..k)
            .map(|i| {
                let a = self.a[(i, i)];
                if a > 0.0 {
                    1.0 / a.sqrt()
                } else {
                    1.0
                }
            })
            .collect();
        let a_s = Mat::from_fn(k, k, |i, j| d[i] * self.a[(i, j)] * d[j]);
        let mut fac = Factor {
            d,
            ..Factor::default()
        };
        if let Ok(eig) = a_s.self_adjoint_eigen(Side::Lower) {
            fac.lam = eig.S().column_vector().iter().copied().collect();
            fac.v = eig.U().to_owned();
            fac.method = "cholesky";
            if fac.cond() < FALLBACK_COND {
                if let Ok(llt) = a_s.llt(Side::Lower) {
                    fac.llt = Some(llt);
                    return fac;
                }
            }
        }
        // Ill-conditioned: the spectrum from the stacked whitened matrix, not from A.
        let r = self.stacked_r(&fac.d);
        fac.method = "qr-svd";
        match r.svd() {
            Ok(svd) => {
                let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
                // descending σ → ascending λ = σ²
                fac.lam = s.iter().rev().map(|v| v * v).collect();
                fac.v = Mat::from_fn(k, k, |i, j| svd.V()[(i, k - 1 - j)]);
            }
            Err(_) => {
                // keep the eigen-decomposition of A_s (an SVD of a finite k×k matrix does not
                // fail in practice)
            }
        }
        fac
    }

    /// `R` of the QR factorisation of `M_s = [We^½ JΨ; (Wf+WΔf)^½ Ψ] D`, streamed by rows.
    fn stacked_r(&self, d: &[f64]) -> Mat<f64> {
        let k = self.ntheta;
        let mut r = Mat::<f64>::zeros(k, k);
        let parts: [(&[f64], usize, &Weight); 2] = [
            (&self.jpsi, self.ny * self.n, &self.we),
            (&self.psi, self.nu * self.n, &self.wfdf),
        ];
        let n = self.n;
        for (x, rows, w) in parts {
            if w.is_zero() {
                continue;
            }
            let mut r0 = 0;
            while r0 < rows {
                let r1 = (r0 + CHUNK).min(rows);
                let h = r1 - r0;
                let sw: Vec<f64> = (r0..r1).map(|q| w.at(q / n, q % n, n).sqrt()).collect();
                let block = Mat::from_fn(k + h, k, |i, j| {
                    if i < k {
                        r[(i, j)]
                    } else {
                        sw[i - k] * x[j * rows + r0 + i - k] * d[j]
                    }
                });
                r = block.qr().thin_R().to_owned();
                r0 = r1;
            }
        }
        r
    }

    fn singular_error(&self) -> CoreError {
        let groups = dependent_groups(
            self.fac.v.as_ref(),
            &self.fac.lam,
            self.fac.lmax() / SINGULAR_COND,
        );
        CoreError::Singular {
            message: format!(
                "A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ (V.1) is singular (scaled condition number {:.3e} \
                 >= {SINGULAR_COND:.0e}, rank {} of {}): the task does not excite the basis \
                 columns {groups:?} independently",
                self.fac.cond(),
                self.fac.rank(),
                self.ntheta
            ),
            groups,
        }
    }

    fn check_theta(&self, theta: &[f64]) -> Result<()> {
        if theta.len() != self.ntheta {
            return Err(CoreError::shape(
                "theta",
                format!("{} values", self.ntheta),
                format!("{} values", theta.len()),
            ));
        }
        if let Some(k) = theta.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::NonFinite {
                what: "theta".into(),
                channel: 0,
                sample: k,
                value: theta[k],
            });
        }
        Ok(())
    }

    fn check_output(&self, what: &str, e: &[f64]) -> Result<()> {
        let len = self.ny * self.n;
        if e.len() != len {
            return Err(CoreError::shape(
                what,
                format!("{len} values (ny = {} × n = {})", self.ny, self.n),
                format!("{} values", e.len()),
            ));
        }
        crate::error::check_finite(what, e, self.n)
    }

    /// `θ_{j+1} = Qθ_j + Le_j` (II.13)–(II.14), computed as
    /// `A⁻¹[(JΨ)ᵀWe(JΨθ_j + e_j) + ΨᵀWΔfΨθ_j]` without forming `L`.
    /// `e` is the lifted error (`ny·n`) of the trial that used this basis.
    pub fn update(&self, theta: &[f64], e: &[f64]) -> Result<Vec<f64>> {
        self.check_theta(theta)?;
        self.check_output("e", e)?;
        if self.fac.is_singular() {
            return Err(self.singular_error());
        }
        let g = weighted_dot(&self.jpsi, e, self.n, &self.we);
        let k = self.ntheta;
        let mut rhs = Mat::from_fn(k, 1, |i, _| {
            g[i] + (0..k).map(|l| self.bq[(i, l)] * theta[l]).sum::<f64>()
        });
        self.fac.solve(rhs.as_mut());
        Ok((0..k).map(|i| rhs[(i, 0)]).collect())
    }

    fn inverse(&self) -> Mat<f64> {
        let mut inv = Mat::<f64>::identity(self.ntheta, self.ntheta);
        self.fac.solve(inv.as_mut());
        inv
    }

    /// `(Q, L)` of (II.14): `Q` row-major `nθ×nθ`, `L` row-major `nθ × ny·n` (lifted order).
    pub fn gains(&self) -> Result<(Vec<f64>, Vec<f64>)> {
        if self.fac.is_singular() {
            return Err(self.singular_error());
        }
        let mut q = self.bq.clone();
        self.fac.solve(q.as_mut());
        let inv = self.inverse();
        let rows = self.ny * self.n;
        let k = self.ntheta;
        // Lᵀ (rows × k, column-major) = (We·JΨ)·A⁻ᵀ; its column-major data is L row-major.
        let mut wj = vec![0.0; rows * k];
        for c in 0..k {
            self.we.mul(
                &self.jpsi[c * rows..(c + 1) * rows],
                &mut wj[c * rows..(c + 1) * rows],
                self.n,
            );
        }
        let wjm = MatRef::from_column_major_slice(&wj, rows, k);
        let mut lt = Mat::<f64>::zeros(rows, k);
        matmul(
            lt.as_mut(),
            Accum::Replace,
            wjm,
            inv.transpose(),
            1.0,
            Par::Seq,
        );
        let mut l = Vec::with_capacity(rows * k);
        for c in 0..k {
            l.extend(lt.col(c).iter().copied());
        }
        Ok((row_major(q.as_ref()), l))
    }

    /// Convergence and excitation analysis (IV.6)–(IV.12), (V.1) against a true `J0`
    /// (`None`: the model `J`) and, optionally, the steady state for a lifted `S·r`.
    ///
    /// `Q − L·J0·Ψ = A⁻¹[(JΨ)ᵀWe(JΨ) + ΨᵀWΔfΨ − (JΨ)ᵀWe(J0Ψ)]`;
    /// `θ∞ = (I − Q + L·J0·Ψ)⁻¹ L·S·r`, `e∞ = S·r − J0·Ψ·θ∞` (equal to (IV.12) for `J0 = J`).
    /// A singular `A` is analysed with its pseudo-inverse (the minimum-norm update). `rtol`
    /// is the eigenvalue ratio of the scaled `A` below which columns count as dependent.
    pub fn analyze(
        &self,
        true_j: Option<&BlockToeplitz>,
        sr: Option<&[f64]>,
        rtol: f64,
    ) -> Result<Analysis> {
        if !(rtol.is_finite() && rtol >= 0.0) {
            return Err(CoreError::InvalidArgument(format!(
                "rtol: expected a finite value >= 0, got {rtol}"
            )));
        }
        let k = self.ntheta;
        let owned;
        let j0psi: &[f64] = match true_j {
            Some(j0) => {
                if (j0.ny(), j0.nu(), j0.n()) != (self.ny, self.nu, self.n) {
                    return Err(CoreError::shape(
                        "true_J",
                        format!("(ny, nu, n) = ({}, {}, {})", self.ny, self.nu, self.n),
                        format!("({}, {}, {})", j0.ny(), j0.nu(), j0.n()),
                    ));
                }
                // psi was validated by prepare, which also found its zero runs
                owned = j0.apply_columns_with_runs(
                    &self.psi,
                    k,
                    threads(k * self.ny * self.n),
                    &self.runs,
                );
                &owned
            }
            None => &self.jpsi,
        };
        if let Some(sr) = sr {
            self.check_output("sr", sr)?;
        }
        let c = weighted_gram(&self.jpsi, j0psi, self.ny * self.n, self.n, &self.we, None);
        let mut t = Mat::from_fn(k, k, |i, j| self.bq[(i, j)] - c[(i, j)]);
        self.fac.solve(t.as_mut());
        // σ̄ in the A-norm ‖θ‖²_A = θᵀAθ = ‖JΨθ‖²_We + ‖Ψθ‖²_(Wf+WΔf): the weighted size of
        // what θ does, invariant to the units and any reparametrisation of θ (raw θ mixes kg,
        // N·m/rad³, …, and a plain 2-norm there says nothing). With A_s = D A D = V Λ Vᵀ,
        // A = RᵀR for R = Λ^½ Vᵀ D⁻¹, and σ̄_A(T) = σ̄(R T R⁻¹) = σ̄(Λ^½ Vᵀ T_s V Λ^-½) with
        // T_s = D⁻¹ T D. Directions with λ below 1e-14·λ_max (a singular A) are left out.
        let d = &self.fac.d;
        let ts = Mat::from_fn(k, k, |i, j| t[(i, j)] * d[j] / d[i]);
        let v = &self.fac.v;
        let lam = &self.fac.lam;
        let lcut = self.fac.lmax() * 1e-14;
        let keep: Vec<usize> = (0..lam.len()).filter(|&q| lam[q] > lcut).collect();
        let vt_ts_v = v.transpose() * &ts * v;
        let ts = Mat::from_fn(keep.len(), keep.len(), |a, b| {
            let (p, q) = (keep[a], keep[b]);
            vt_ts_v[(p, q)] * (lam[p] / lam[q]).sqrt()
        });
        let convergence_norm = ts
            .singular_values()
            .ok()
            .and_then(|s| s.first().copied())
            .unwrap_or(f64::NAN);
        let spectral_radius = t
            .eigenvalues()
            .map(|ev| ev.iter().map(|z| z.norm()).fold(0.0, f64::max))
            .unwrap_or(f64::NAN);
        let singular_values = self.a.singular_values().unwrap_or_default();
        let smax = singular_values.first().copied().unwrap_or(0.0);
        let smin = singular_values.last().copied().unwrap_or(0.0);
        let cond = if smin > 0.0 {
            smax / smin
        } else {
            f64::INFINITY
        };
        let dependent =
            dependent_groups(self.fac.v.as_ref(), &self.fac.lam, self.fac.lmax() * rtol);
        let (mut e_inf, mut theta_inf) = (None, None);
        if let Some(sr) = sr {
            let g = weighted_dot(&self.jpsi, sr, self.n, &self.we);
            let mut ls = Mat::from_fn(k, 1, |i, _| g[i]);
            self.fac.solve(ls.as_mut());
            let m = Mat::from_fn(k, k, |i, j| f64::from(u8::from(i == j)) - t[(i, j)]);
            let th = m.full_piv_lu().solve(ls.as_ref());
            let th: Vec<f64> = (0..k).map(|i| th[(i, 0)]).collect();
            if th.iter().all(|v| v.is_finite()) {
                let rows = self.ny * self.n;
                let mut e = sr.to_vec();
                for (c, &tc) in th.iter().enumerate() {
                    for (ev, jv) in e.iter_mut().zip(&j0psi[c * rows..(c + 1) * rows]) {
                        *ev -= jv * tc;
                    }
                }
                e_inf = Some(e);
                theta_inf = Some(th);
            }
        }
        Ok(Analysis {
            convergence_matrix: row_major(t.as_ref()),
            convergence_norm,
            spectral_radius,
            converges: convergence_norm < 1.0,
            positive_definite: !self.fac.is_singular(),
            singular_values,
            cond,
            scaled_cond: self.fac.cond(),
            rank: self.fac.rank(),
            dependent,
            e_inf,
            theta_inf,
            method: self.fac.method,
        })
    }
}

fn row_major(m: MatRef<'_, f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(m.nrows() * m.ncols());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out.push(m[(i, j)]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toeplitz::Method;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn problem(n: usize, ntheta: usize, seed: u64) -> (BlockToeplitz, Vec<f64>, Vec<f64>) {
        let mut s = seed;
        let len = 9;
        let markov: Vec<f64> = (0..9 * len).map(|_| lcg(&mut s)).collect();
        let j = BlockToeplitz::new(markov, 3, 3, len, n, -3, Method::Auto).unwrap();
        let psi: Vec<f64> = (0..ntheta * 3 * n).map(|_| lcg(&mut s)).collect();
        let e: Vec<f64> = (0..3 * n).map(|_| lcg(&mut s)).collect();
        (j, psi, e)
    }

    /// Dense (II.14) with explicit matrices, solved by Gaussian elimination.
    fn dense_update(
        jd: &[f64],
        psi: &[f64],
        n3: usize,
        k: usize,
        we: f64,
        wf: f64,
        wdf: f64,
        theta: &[f64],
        e: &[f64],
    ) -> Vec<f64> {
        // JΨ (n3 × k)
        let jpsi: Vec<Vec<f64>> = (0..k)
            .map(|c| {
                (0..n3)
                    .map(|r| (0..n3).map(|s| jd[r * n3 + s] * psi[c * n3 + s]).sum())
                    .collect()
            })
            .collect();
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let pc = |c: usize| &psi[c * n3..(c + 1) * n3];
        let mut m = vec![vec![0.0; k + 1]; k];
        for i in 0..k {
            for l in 0..k {
                let je = we * dot(&jpsi[i], &jpsi[l]);
                let pp = dot(pc(i), pc(l));
                m[i][l] = je + (wf + wdf) * pp;
                m[i][k] += (je + wdf * pp) * theta[l];
            }
            m[i][k] += we * dot(&jpsi[i], e);
        }
        for p in 0..k {
            let piv = m[p][p];
            for r in 0..k {
                if r != p {
                    let f = m[r][p] / piv;
                    for c in p..=k {
                        m[r][c] -= f * m[p][c];
                    }
                }
            }
        }
        (0..k).map(|i| m[i][k] / m[i][i]).collect()
    }

    #[test]
    fn update_matches_dense_definition() {
        let (n, k) = (20, 4);
        let (j, dense_psi, e) = problem(n, k, 7);
        // columns driving one or two channels only: the Grams skip the zero runs
        let mut sparse_psi = dense_psi.clone();
        for (r, run) in sparse_psi.chunks_mut(n).enumerate() {
            if r % 3 != r / 3 % 3 && r != 4 {
                run.fill(0.0);
            }
        }
        let jd = j.to_dense();
        let theta = [0.3, -1.0, 2.0, 0.5];
        for (psi, (we, wf, wdf)) in [
            (&dense_psi, (1.0, 0.0, 0.0)),
            (&dense_psi, (2.0, 0.1, 0.5)),
            (&sparse_psi, (2.0, 0.1, 0.5)),
        ] {
            let ilc = BasisIlc::new(
                j.clone(),
                Weight::Scalar(we),
                Weight::Scalar(wf),
                Weight::Scalar(wdf),
            )
            .unwrap();
            let p = ilc.prepare(psi.clone(), k).unwrap();
            assert_eq!(p.method(), "cholesky");
            let got = p.update(&theta, &e).unwrap();
            let want = dense_update(&jd, psi, 3 * n, k, we, wf, wdf, &theta, &e);
            for (a, b) in got.iter().zip(&want) {
                assert!((a - b).abs() <= 1e-10 * b.abs().max(1.0), "{a} vs {b}");
            }
            // gains reproduce the update
            let (q, l) = p.gains().unwrap();
            for i in 0..k {
                let v: f64 = (0..k).map(|c| q[i * k + c] * theta[c]).sum::<f64>()
                    + (0..3 * n).map(|r| l[i * 3 * n + r] * e[r]).sum::<f64>();
                assert!((v - got[i]).abs() <= 1e-10 * got[i].abs().max(1.0));
            }
        }
    }

    #[test]
    fn exact_model_converges_in_one_update() {
        let (n, k) = (16, 3);
        let (j, psi, _) = problem(n, k, 3);
        let ilc = BasisIlc::new(
            j.clone(),
            Weight::Scalar(1.0),
            Weight::Scalar(0.0),
            Weight::Scalar(0.0),
        )
        .unwrap();
        let p = ilc.prepare(psi.clone(), k).unwrap();
        let an = p.analyze(None, None, DEPENDENT_RTOL).unwrap();
        assert!(an.convergence_norm < 1e-12, "{}", an.convergence_norm);
        assert!(an.converges && an.positive_definite && an.rank == k);
        assert!(an.dependent.is_empty());
    }

    #[test]
    fn proportional_and_zero_columns_are_reported() {
        let (n, k) = (16, 4);
        let (j, mut psi, e) = problem(n, k, 5);
        let cn = 3 * n;
        for r in 0..cn {
            psi[2 * cn + r] = -3.0 * psi[r];
            psi[3 * cn + r] = 0.0;
        }
        let ilc = BasisIlc::new(
            j,
            Weight::Scalar(1.0),
            Weight::Scalar(0.0),
            Weight::Scalar(0.0),
        )
        .unwrap();
        let p = ilc.prepare(psi, k).unwrap();
        assert_eq!(p.method(), "qr-svd");
        match p.update(&[0.0; 4], &e) {
            Err(CoreError::Singular { groups, .. }) => {
                assert_eq!(groups, vec![vec![0, 2], vec![3]])
            }
            other => panic!("expected Singular, got {other:?}"),
        }
        let an = p.analyze(None, None, DEPENDENT_RTOL).unwrap();
        assert_eq!(an.rank, 2);
        assert!(!an.positive_definite);
        assert_eq!(an.dependent, vec![vec![0, 2], vec![3]]);
        assert!(an.cond.is_infinite() || an.cond > 1e14);
    }

    #[test]
    fn nonfinite_inputs_are_named() {
        let (n, k) = (8, 2);
        let (j, psi, mut e) = problem(n, k, 9);
        let ilc = BasisIlc::new(
            j,
            Weight::Scalar(1.0),
            Weight::Scalar(0.0),
            Weight::Scalar(0.0),
        )
        .unwrap();
        let p = ilc.prepare(psi, k).unwrap();
        e[n + 5] = f64::NAN;
        let err = p.update(&[0.0, 0.0], &e).unwrap_err();
        assert!(matches!(
            err,
            CoreError::NonFinite {
                channel: 1,
                sample: 5,
                ..
            }
        ));
        let err = p.update(&[0.0, f64::INFINITY], &e).unwrap_err();
        assert!(matches!(err, CoreError::NonFinite { sample: 1, .. }));
    }
}
