//! Factorisation of the basis-ILC matrix `A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ` (V.1): column scaling,
//! Cholesky where it is well conditioned, else the spectrum and solves from a streamed QR/SVD
//! of the whitened stack `[We^½ JΨ; (Wf + WΔf)^½ Ψ]` (no squaring of the condition number);
//! the singularity threshold and the grouping of nearly dependent columns.

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::{Llt, Solve};
use faer::{Accum, Mat, MatRef, Par, Side};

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

/// Rows per chunk of the streamed QR.
const CHUNK: usize = 4096;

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

/// Factorisation of the scaled `A_s = D A D`.
#[derive(Debug)]
pub(crate) struct Factor {
    pub(crate) d: Vec<f64>,
    llt: Option<Llt<f64>>,
    /// Eigenvectors of `A_s` (columns), eigenvalues ascending in `lam`.
    pub(crate) v: Mat<f64>,
    pub(crate) lam: Vec<f64>,
    pub(crate) method: &'static str,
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

/// `d_i = a_ii^-½` (1 where `a_ii <= 0`): `D·A·D` has a unit diagonal wherever A's is
/// positive, so that variables whose scales lie decades apart weigh alike.
pub(crate) fn jacobi_scaling(a: &Mat<f64>) -> Vec<f64> {
    (0..a.nrows())
        .map(|i| {
            let v = a[(i, i)];
            if v > 0.0 {
                1.0 / v.sqrt()
            } else {
                1.0
            }
        })
        .collect()
}

/// `y ← (L·Lᵀ)⁻¹ y` for the lower triangle `L` of the leading `y.len()` rows and columns of
/// `l` (a Cholesky factor stored in its lower triangle).
pub(crate) fn cholesky_solve_in_place(l: &Mat<f64>, y: &mut [f64]) {
    let k = y.len();
    for i in 0..k {
        let mut s = y[i];
        for j in 0..i {
            s -= l[(i, j)] * y[j];
        }
        y[i] = s / l[(i, i)];
    }
    for i in (0..k).rev() {
        let mut s = y[i];
        for j in i + 1..k {
            s -= l[(j, i)] * y[j];
        }
        y[i] = s / l[(i, i)];
    }
}

impl Factor {
    /// Scale, analyse and factor `A`; `stack` gives the whitened stack for the fallback.
    pub(crate) fn new(a: &Mat<f64>, stack: &Stack<'_>) -> Factor {
        let k = a.nrows();
        let d = jacobi_scaling(a);
        let a_s = Mat::from_fn(k, k, |i, j| d[i] * a[(i, j)] * d[j]);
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
        let r = stack.r_factor(&fac.d, k);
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

    pub(crate) fn lmax(&self) -> f64 {
        self.lam.last().copied().unwrap_or(0.0)
    }
    pub(crate) fn cond(&self) -> f64 {
        let lmin = self.lam.first().copied().unwrap_or(0.0);
        if lmin <= 0.0 {
            f64::INFINITY
        } else {
            self.lmax() / lmin
        }
    }
    pub(crate) fn is_singular(&self) -> bool {
        // cond() is never NaN: it is +inf for a non-positive smallest eigenvalue
        self.cond() >= SINGULAR_COND || self.cond().is_nan()
    }
    pub(crate) fn rank(&self) -> usize {
        let t = self.lmax() / SINGULAR_COND;
        if self.lmax() <= 0.0 {
            return 0;
        }
        self.lam.iter().filter(|&&l| l > t).count()
    }
    /// `x = A⁻¹ rhs` in place (`rhs` is `nθ × k`); the pseudo-inverse (eigenvalues at most
    /// `λ_max/SINGULAR_COND` dropped) when `A` is singular.
    pub(crate) fn solve(&self, mut rhs: faer::MatMut<'_, f64>) {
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

/// The whitened stack `[We^½ JΨ; (Wf + WΔf)^½ Ψ]` (its parts as column-major tall matrices
/// of lifted rows and their weights; a prior adds the root of its scaled precision), read
/// only by the ill-conditioned fallback.
#[derive(Debug)]
pub(crate) struct Stack<'a> {
    pub(crate) parts: Vec<(&'a [f64], usize, &'a Weight)>,
    pub(crate) n: usize,
}

impl Stack<'_> {
    /// `R` of the QR factorisation of `M_s = [We^½ JΨ; (Wf+WΔf)^½ Ψ] D`, streamed by rows.
    fn r_factor(&self, d: &[f64], k: usize) -> Mat<f64> {
        let mut r = Mat::<f64>::zeros(k, k);
        let n = self.n;
        for &(x, rows, w) in &self.parts {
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
}
