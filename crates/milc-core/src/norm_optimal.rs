//! Standard norm-optimal ILC (Ψ = I), (II.4)–(II.6):
//!
//! ```text
//! f_{j+1} = (JᵀWeJ + Wf + WΔf)⁻¹ [(JᵀWeJ + WΔf) f_j + JᵀWe e_j]
//!         = f_j + K⁻¹ (JᵀWe e_j − Wf f_j),      K = JᵀWeJ + Wf + WΔf.
//! ```
//!
//! The increment form is solved, so the solver's relative residual is that of
//! `K Δ = JᵀWe e_j − Wf f_j`. Two solvers:
//! * **dense**: `K` formed from the dense `J` and factored by Cholesky once per object
//!   (cached), for small problems and as the reference;
//! * **cg**: preconditioned conjugate gradients with the matrix-free `J` (one `J` and one `Jᵀ`
//!   product per iteration) and the circulant preconditioner of
//!   [`crate::circulant::CirculantPreconditioner`] (cached). The recursive residual is
//!   replaced by the true one before stopping, so the reported residual is
//!   `‖b − KΔ‖/‖b‖` computed afresh.
//!
//! [`Solver::Auto`] uses dense while `nu·n <= DENSE_AUTO_MAX`.

use std::sync::{Arc, OnceLock};

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::{Llt, Solve};
use faer::{Accum, Mat, MatRef, Par, Side};

use crate::circulant::CirculantPreconditioner;
use crate::error::{check_finite, CoreError, Result};
use crate::gram::{dot, norm};
use crate::toeplitz::BlockToeplitz;
use crate::weights::{Weight, Weights};

/// Largest number of lifted unknowns `nu·n` for which [`Solver::Auto`] uses the dense path.
pub const DENSE_AUTO_MAX: usize = 768;
/// Default iteration cap of the CG solver.
pub const DEFAULT_MAXITER: usize = 5000;

/// How the `nu·n` linear system is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solver {
    /// Dense for `nu·n <= DENSE_AUTO_MAX`, CG otherwise.
    Auto,
    /// Dense Cholesky of `K`.
    Dense,
    /// Circulant-preconditioned conjugate gradients.
    Cg,
}

impl Solver {
    /// The names [`Solver::parse`] accepts, in the order of the variants.
    pub const NAMES: [&'static str; 3] = ["auto", "dense", "cg"];

    /// Parse `"auto"`, `"dense"` or `"cg"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(Solver::Auto),
            "dense" => Ok(Solver::Dense),
            "cg" => Ok(Solver::Cg),
            other => Err(CoreError::InvalidArgument(format!(
                "method: expected one of {:?}, got {other:?}",
                Solver::NAMES
            ))),
        }
    }

    /// The name accepted by [`Solver::parse`].
    pub fn name(self) -> &'static str {
        Solver::NAMES[self as usize]
    }
}

/// What the last solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveInfo {
    /// [`Solver::Dense`] or [`Solver::Cg`]: the solver that ran.
    pub method: Solver,
    /// CG iterations (0 for dense).
    pub iterations: usize,
    /// True relative residual `‖b − KΔ‖/‖b‖` (0 when `b = 0`).
    pub residual: f64,
    /// Whether `residual <= tol` (always true for dense unless `K` is badly conditioned).
    pub converged: bool,
}

/// Standard norm-optimal ILC on a matrix-free `J`.
#[derive(Debug)]
pub struct NormOptimalIlc {
    j: BlockToeplitz,
    we: Weight,
    wf: Weight,
    wfdf: Weight,
    solver: Solver,
    tol: f64,
    maxiter: usize,
    dense: OnceLock<std::result::Result<Arc<Llt<f64>>, CoreError>>,
    precond: OnceLock<Arc<CirculantPreconditioner>>,
}

impl NormOptimalIlc {
    /// `We` on the `ny` outputs, `Wf`, `WΔf` on the `nu` inputs; `tol` is the relative
    /// residual of the CG solve; `maxiter` caps CG iterations (default [`DEFAULT_MAXITER`]).
    pub fn new(
        j: BlockToeplitz,
        we: Weight,
        wf: Weight,
        wdf: Weight,
        solver: Solver,
        tol: f64,
        maxiter: Option<usize>,
    ) -> Result<Self> {
        let Weights { we, wf, wdf } = Weights::new(&j, we, wf, wdf)?;
        if !(tol.is_finite() && tol > 0.0) {
            return Err(CoreError::InvalidArgument(format!(
                "tol: expected a finite value > 0, got {tol}"
            )));
        }
        if maxiter == Some(0) {
            return Err(CoreError::InvalidArgument(
                "maxiter: expected an integer >= 1, got 0".into(),
            ));
        }
        let (nu, n) = (j.nu(), j.n());
        let wfdf = wf.sum(&wdf, nu, n);
        Ok(NormOptimalIlc {
            j,
            we,
            wf,
            wfdf,
            solver,
            tol,
            maxiter: maxiter.unwrap_or(DEFAULT_MAXITER),
            dense: OnceLock::new(),
            precond: OnceLock::new(),
        })
    }

    /// The model `J`.
    pub fn operator(&self) -> &BlockToeplitz {
        &self.j
    }

    /// The solver [`Solver::Auto`] resolves to for this problem size.
    pub fn resolved_solver(&self) -> Solver {
        match self.solver {
            Solver::Auto if self.j.nu() * self.j.n() <= DENSE_AUTO_MAX => Solver::Dense,
            Solver::Auto => Solver::Cg,
            s => s,
        }
    }

    /// `y = K x = JᵀWeJ x + (Wf + WΔf) x` (matrix-free; `tmp` has `ny·n` values).
    fn kmul(&self, x: &[f64], y: &mut [f64], tmp: &mut [f64], tmp2: &mut [f64]) {
        let n = self.j.n();
        self.j.apply_into(x, tmp, false);
        self.we.mul(tmp, tmp2, n);
        self.j.apply_into(tmp2, y, true);
        if !self.wfdf.is_zero() {
            self.wfdf.mul_add(x, y, n);
        }
    }

    fn dense_factor(&self) -> Result<Arc<Llt<f64>>> {
        self.dense
            .get_or_init(|| {
                let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
                let (rows, cols) = (ny * n, nu * n);
                let d = self.j.to_dense();
                let jd = MatRef::from_row_major_slice(&d, rows, cols);
                let we = self.we.diagonal(ny, n);
                let wj = Mat::from_fn(rows, cols, |r, c| we[r] * jd[(r, c)]);
                let mut k = Mat::<f64>::zeros(cols, cols);
                matmul(
                    k.as_mut(),
                    Accum::Replace,
                    jd.transpose(),
                    wj.as_ref(),
                    1.0,
                    Par::Seq,
                );
                let wfdf = self.wfdf.diagonal(nu, n);
                for (c, w) in wfdf.iter().enumerate() {
                    k[(c, c)] += w;
                }
                k.llt(Side::Lower)
                    .map(Arc::new)
                    .map_err(|_| CoreError::Singular {
                        message: "JᵀWeJ + Wf + WΔf (II.6) is not positive definite: J does not \
                              excite every input sample; use Wf > 0"
                            .into(),
                        groups: Vec::new(),
                    })
            })
            .clone()
    }

    fn preconditioner(&self) -> Arc<CirculantPreconditioner> {
        Arc::clone(self.precond.get_or_init(|| {
            let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
            Arc::new(CirculantPreconditioner::new(
                &self.j,
                &self.we.channel_means(ny, n),
                &self.wfdf.channel_means(nu, n),
            ))
        }))
    }

    /// `f_{j+1}` (II.6) from the lifted `f_j` (`nu·n`) and `e_j` (`ny·n`), with the solve's
    /// [`SolveInfo`]. Inputs are checked (shape, finiteness) before anything is computed.
    pub fn update(&self, f: &[f64], e: &[f64]) -> Result<(Vec<f64>, SolveInfo)> {
        let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
        for (what, v, c) in [("f", f, nu), ("e", e, ny)] {
            if v.len() != c * n {
                return Err(CoreError::shape(
                    what,
                    format!("{} values ({c} channels × n = {n})", c * n),
                    format!("{} values", v.len()),
                ));
            }
            check_finite(what, v, n)?;
        }
        // b = JᵀWe e − Wf f
        let mut we_e = vec![0.0; ny * n];
        self.we.mul(e, &mut we_e, n);
        let mut b = vec![0.0; nu * n];
        self.j.apply_into(&we_e, &mut b, true);
        let mut wf_f = vec![0.0; nu * n];
        self.wf.mul(f, &mut wf_f, n);
        b.iter_mut().zip(&wf_f).for_each(|(x, y)| *x -= y);
        let bnorm = norm(&b);
        let (delta, info) = if bnorm == 0.0 {
            let method = self.resolved_solver();
            (
                vec![0.0; nu * n],
                SolveInfo {
                    method,
                    iterations: 0,
                    residual: 0.0,
                    converged: true,
                },
            )
        } else {
            match self.resolved_solver() {
                Solver::Dense => self.solve_dense(&b, bnorm)?,
                _ => self.solve_cg(&b, bnorm),
            }
        };
        let out = f.iter().zip(&delta).map(|(a, d)| a + d).collect();
        Ok((out, info))
    }

    fn residual(&self, b: &[f64], x: &[f64], r: &mut [f64]) -> f64 {
        let (ny, n) = (self.j.ny(), self.j.n());
        let mut t1 = vec![0.0; ny * n];
        let mut t2 = vec![0.0; ny * n];
        self.kmul(x, r, &mut t1, &mut t2);
        r.iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
        norm(r)
    }

    fn solve_dense(&self, b: &[f64], bnorm: f64) -> Result<(Vec<f64>, SolveInfo)> {
        let llt = self.dense_factor()?;
        let mut x = Mat::from_fn(b.len(), 1, |i, _| b[i]);
        llt.solve_in_place(x.as_mut());
        let x: Vec<f64> = x.col(0).iter().copied().collect();
        let mut r = vec![0.0; b.len()];
        let res = self.residual(b, &x, &mut r) / bnorm;
        Ok((
            x,
            SolveInfo {
                method: Solver::Dense,
                iterations: 0,
                residual: res,
                converged: res <= self.tol.max(1e-8),
            },
        ))
    }

    fn solve_cg(&self, b: &[f64], bnorm: f64) -> (Vec<f64>, SolveInfo) {
        let (ny, n) = (self.j.ny(), self.j.n());
        let len = b.len();
        let pc = self.preconditioner();
        let (mut t1, mut t2) = (vec![0.0; ny * n], vec![0.0; ny * n]);
        let mut x = vec![0.0; len];
        let mut r = b.to_vec();
        let mut z = vec![0.0; len];
        let mut q = vec![0.0; len];
        let mut it = 0;
        let target = self.tol * bnorm;
        let mut res = bnorm;
        // Outer loop: restart from the true residual whenever the recursive one says "done".
        while it < self.maxiter {
            pc.apply(&r, &mut z);
            let mut p = z.clone();
            let mut rz = dot(&r, &z);
            let mut rec = norm(&r);
            while it < self.maxiter && rec > target {
                self.kmul(&p, &mut q, &mut t1, &mut t2);
                let pq = dot(&p, &q);
                if pq <= 0.0 || !pq.is_finite() {
                    break;
                }
                let alpha = rz / pq;
                x.iter_mut().zip(&p).for_each(|(xi, pi)| *xi += alpha * pi);
                r.iter_mut().zip(&q).for_each(|(ri, qi)| *ri -= alpha * qi);
                it += 1;
                rec = norm(&r);
                if rec <= target {
                    break;
                }
                pc.apply(&r, &mut z);
                let rz_new = dot(&r, &z);
                let beta = rz_new / rz;
                rz = rz_new;
                p.iter_mut()
                    .zip(&z)
                    .for_each(|(pi, zi)| *pi = zi + beta * *pi);
            }
            let prev = res;
            res = self.residual(b, &x, &mut r);
            if res <= target || res >= 0.5 * prev {
                // converged, or no further progress possible (round-off floor)
                break;
            }
        }
        let rel = res / bnorm;
        (
            x,
            SolveInfo {
                method: Solver::Cg,
                iterations: it,
                residual: rel,
                converged: rel <= self.tol,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toeplitz::Method;

    #[test]
    fn cg_and_dense_agree_and_match_the_closed_form() {
        let (n, len) = (40, 12);
        let markov: Vec<f64> = (0..9 * len)
            .map(|q| {
                let k = (q % len) as f64;
                let blk = q / len;
                let g = if blk % 4 == 0 { 1.0 } else { 0.2 };
                g * (-(k / 3.0)).exp() * ((q * 7 % 5) as f64 - 1.5)
            })
            .collect();
        let j = BlockToeplitz::new(markov, 3, 3, len, n, -2, Method::Auto).unwrap();
        let f: Vec<f64> = (0..3 * n).map(|q| (q as f64 * 0.3).sin()).collect();
        let e: Vec<f64> = (0..3 * n).map(|q| (q as f64 * 0.17).cos()).collect();
        let mk = |s| {
            NormOptimalIlc::new(
                j.clone(),
                Weight::Channel(vec![1.0, 2.0, 0.5]),
                Weight::Scalar(1e-3),
                Weight::Scalar(0.1),
                s,
                1e-12,
                None,
            )
            .unwrap()
        };
        let (fd, id) = mk(Solver::Dense).update(&f, &e).unwrap();
        let (fc, ic) = mk(Solver::Cg).update(&f, &e).unwrap();
        assert_eq!(id.method, Solver::Dense);
        assert_eq!(ic.method, Solver::Cg);
        assert!(ic.converged && ic.iterations > 0, "{ic:?}");
        let scale = norm(&fd);
        for (a, b) in fd.iter().zip(&fc) {
            assert!((a - b).abs() <= 1e-9 * scale, "{a} vs {b}");
        }
        assert_eq!(mk(Solver::Auto).resolved_solver(), Solver::Dense);
    }
}
