//! The exact solve of standard norm-optimal ILC (II.6) when `J` comes with a state-space
//! realisation: one Riccati sweep over the trial, `O(n·nx³)` once and `O(n·nx²)` a solve.
//!
//! **The problem.** Let `J` be the lifted response of
//!
//! ```text
//! z_{t+1} = A z_t + B u_t,   y_t = C z_t + D u_t,   z_0 = 0,
//! ```
//!
//! so that `h(0) = D` and `h(k) = C A^{k−1} B` (a closed loop's process sensitivity is one:
//! `A` the loop's state matrix, `B` where the feedforward enters, `C` the measured outputs).
//! For diagonal weights `W_t` on the outputs and `R_t = Wf + WΔf` on the inputs (constant or
//! varying over the trial), `x = K⁻¹ b` with `K = JᵀWeJ + R` is the minimiser of the
//! finite-horizon linear-quadratic problem
//!
//! ```text
//! Σ_t ½ y_tᵀ W_t y_t + ½ x_tᵀ R_t x_t − b_tᵀ x_t,   z_{t+1} = A z_t + B x_t,  z_0 = 0,
//! ```
//!
//! whose cost-to-go from sample `t` is `½ zᵀP_t z + s_tᵀz` (+ a constant), `P_n = 0`,
//! `s_n = 0`. Minimising sample by sample, backwards:
//!
//! ```text
//! H_t = R_t + DᵀW_tD + BᵀP_{t+1}B,     G_t = DᵀW_tC + BᵀP_{t+1}A,     L_t = H_t⁻¹G_t,
//! P_t = (A − BL_t)ᵀP_{t+1}(A − BL_t) + (C − DL_t)ᵀW_t(C − DL_t) + L_tᵀR_tL_t   (Joseph form),
//! g_t = b_t − Bᵀs_{t+1},     s_t = Aᵀs_{t+1} + L_tᵀg_t,
//! ```
//!
//! then forwards from `z_0 = 0`: `x_t = H_t⁻¹g_t − L_t z_t`, `z_{t+1} = A z_t + B x_t`.
//!
//! The sweep is exact: no truncation of the response, no symbol, no end effect left out (the
//! samples a delay hides from the outputs get `H_t = R_t`, the integral action's weak
//! low-frequency directions are in `P_t`). The Joseph form keeps every `P_t` symmetric
//! positive semidefinite in round-off, and the sweep works on `J`'s own (well-scaled) states,
//! never on `K`, so an ill-conditioned `K` (cond 1e16 at a small Wf) costs no extra digits
//! beyond those of the problem itself. The gains `L_t` and the factors of `H_t` are kept:
//! `n·nu·(nx + nu)` values.
//!
//! [`Realization::check`] verifies that a realisation reproduces `J`'s Markov parameters
//! before it is used (a realisation of some other system would solve some other problem).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::budget;
use crate::error::{check_finite_vector, CoreError, Result};
use crate::toeplitz::BlockToeplitz;
use crate::weights::Weight;

/// A Markov parameter of the realisation may differ from `J`'s by this fraction of the
/// largest coefficient of its block (or of the blocks of its row and column, for a block
/// that is zero in `J`).
pub const REALIZATION_RTOL: f64 = 1e-6;
/// [`Realization::check`] compares the first `max(2·nx + 64, CHECK_WORK / (nx²·nu))` lags
/// (all of them on most machines' trials).
pub const CHECK_WORK: usize = 1 << 27;

/// A state-space realisation `(A, B, C, D)` of a causal `J`: `h(0) = D`, `h(k) = C A^{k−1} B`.
#[derive(Debug, Clone, PartialEq)]
pub struct Realization {
    nx: usize,
    nu: usize,
    ny: usize,
    /// Row-major `nx × nx`, `nx × nu`, `ny × nx`, `ny × nu`.
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
}

/// A row-major matrix and its shape `[rows, columns]`.
pub type Matrix = (Vec<f64>, [usize; 2]);

impl Realization {
    /// From row-major matrices with their shapes: `A` (nx, nx), `B` (nx, nu), `C` (ny, nx),
    /// `D` (ny, nu), with `nx` from `A`, `nu` from `B` and `ny` from `C`; errors name the
    /// matrix whose shape or value is wrong.
    pub fn new(a: Matrix, b: Matrix, c: Matrix, d: Matrix) -> Result<Self> {
        let (nx, nu, ny) = (a.1[0], b.1[1], c.1[0]);
        for (what, (v, shape), want, names) in [
            ("realization A", &a, [nx, nx], "(nx, nx)"),
            ("realization B", &b, [nx, nu], "(nx, nu)"),
            ("realization C", &c, [ny, nx], "(ny, nx)"),
            ("realization D", &d, [ny, nu], "(ny, nu)"),
        ] {
            if *shape != want || v.len() != want[0] * want[1] {
                return Err(CoreError::shape(
                    what,
                    format!("{names} = ({}, {})", want[0], want[1]),
                    format!("({}, {})", shape[0], shape[1]),
                ));
            }
            check_finite_vector(what, v, None)?;
        }
        let (a, b, c, d) = (a.0, b.0, c.0, d.0);
        Ok(Realization {
            nx,
            nu,
            ny,
            a,
            b,
            c,
            d,
        })
    }

    /// Number of states.
    pub fn states(&self) -> usize {
        self.nx
    }

    /// `visit(k, h(k))` for `k` in `0..n`, `h(k)` a row-major `ny × nu` block: `D`, then
    /// `C A^{k−1} B`.
    pub fn for_each_markov(&self, n: usize, mut visit: impl FnMut(usize, &[f64])) {
        let (nx, nu, ny) = (self.nx, self.nu, self.ny);
        if n == 0 {
            return;
        }
        visit(0, &self.d);
        let mut m = self.b.clone(); // A^{k−1} B
        let mut next = vec![0.0; nx * nu];
        let mut hk = vec![0.0; ny * nu];
        for k in 1..n {
            for i in 0..ny {
                for c in 0..nu {
                    hk[i * nu + c] = (0..nx).map(|s| self.c[i * nx + s] * m[s * nu + c]).sum();
                }
            }
            visit(k, &hk);
            if k + 1 < n {
                for r in 0..nx {
                    for c in 0..nu {
                        next[r * nu + c] =
                            (0..nx).map(|s| self.a[r * nx + s] * m[s * nu + c]).sum();
                    }
                }
                std::mem::swap(&mut m, &mut next);
            }
        }
    }

    /// Check that the realisation has `J`'s channels and reproduces its Markov parameters
    /// within [`REALIZATION_RTOL`] (a causal `J`: no coefficient at a negative lag), on the
    /// first lags [`CHECK_WORK`] allows (at most `n`; `O(nx²·nu)` work a lag). A guard against
    /// a realisation of another system: the solves that use it measure their residual
    /// against `J` itself, so a realisation that differs beyond the lags checked only slows
    /// them down.
    pub fn check(&self, j: &BlockToeplitz) -> Result<()> {
        let (ny, nu, nx) = (j.ny(), j.nu(), self.nx);
        let per_lag = (nx * nx * nu).max(1);
        let n = j.n().min((2 * nx + 64).max(CHECK_WORK / per_lag));
        if (self.ny, self.nu) != (ny, nu) {
            return Err(CoreError::invalid(
                "realization",
                format!(
                    "expected {ny} outputs and {nu} inputs (J's), got C with {} rows \
                 and B with {} columns",
                    self.ny, self.nu
                ),
            ));
        }
        let stored = |i: usize, c: usize, k: i64| -> f64 {
            j.block(i, c).map_or(0.0, |(lo, h)| {
                let q = k - lo;
                if q >= 0 && (q as usize) < h.len() {
                    h[q as usize]
                } else {
                    0.0
                }
            })
        };
        for i in 0..ny {
            for c in 0..nu {
                if let Some((lo, h)) = j.block(i, c) {
                    let neg = if lo < 0 {
                        lo.unsigned_abs() as usize
                    } else {
                        0
                    };
                    if let Some(q) = h[..neg.min(h.len())].iter().position(|v| *v != 0.0) {
                        return Err(CoreError::invalid(
                            "realization",
                            format!(
                                "J has a non-causal coefficient h_{i},{c}({}) = {:e}, \
                             which no state-space realisation has",
                                lo + q as i64,
                                h[q]
                            ),
                        ));
                    }
                }
            }
        }
        // the realisation's h(k) for k in [0, n), one (ny × nu) block per lag
        let mut ours = vec![0.0; n * ny * nu];
        self.for_each_markov(n, |k, hk| {
            ours[k * ny * nu..(k + 1) * ny * nu].copy_from_slice(hk)
        });
        if let Some(q) = ours.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::invalid(
                "realization",
                format!(
                    "C·A^(k−1)·B overflows float64 at k = {} (is A unstable?)",
                    q / (ny * nu)
                ),
            ));
        }
        let mut scale = vec![0.0f64; ny * nu];
        for k in 0..n {
            for i in 0..ny {
                for c in 0..nu {
                    let s = &mut scale[i * nu + c];
                    *s = s
                        .max(stored(i, c, k as i64).abs())
                        .max(ours[k * ny * nu + i * nu + c].abs());
                }
            }
        }
        let row: Vec<f64> = (0..ny)
            .map(|i| (0..nu).map(|c| scale[i * nu + c]).fold(0.0, f64::max))
            .collect();
        let col: Vec<f64> = (0..nu)
            .map(|c| (0..ny).map(|i| scale[i * nu + c]).fold(0.0, f64::max))
            .collect();
        for i in 0..ny {
            for c in 0..nu {
                let s = scale[i * nu + c].max(REALIZATION_RTOL * (row[i] * col[c]).sqrt());
                let tol = REALIZATION_RTOL * s;
                for k in 0..n {
                    let (want, got) = (stored(i, c, k as i64), ours[k * ny * nu + i * nu + c]);
                    if (want - got).abs() > tol {
                        let formula = if k == 0 { "D" } else { "C·A^(k−1)·B" };
                        return Err(CoreError::invalid(
                            "realization",
                            format!(
                                "{formula} = {got:e} differs from J's Markov \
                             parameter h_{i},{c}({k}) = {want:e} (by {:.1e} of the block's \
                             largest coefficient {s:e}): it is not a realisation of J",
                                (want - got).abs() / s
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

/// `K⁻¹` of `K = JᵀWeJ + R` by the Riccati sweep of the module docs: the gains `L_t` and the
/// Cholesky factors of `H_t` of every sample.
#[derive(Debug, Clone)]
pub struct RiccatiSolver {
    n: usize,
    nx: usize,
    nu: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    /// `L_t`, row-major `nu × nx`, sample after sample.
    gains: Vec<f64>,
    /// Lower Cholesky factor of `H_t`, row-major `nu × nu`, sample after sample.
    h_chol: Vec<f64>,
    gain_bound: f64,
}

/// `dst = lhs·rhs` (or `+=` with `add`) for column-major faer matrices.
fn mm(dst: &mut Mat<f64>, lhs: MatRef<'_, f64>, rhs: MatRef<'_, f64>, add: bool) {
    let accum = if add { Accum::Add } else { Accum::Replace };
    matmul(dst.as_mut(), accum, lhs, rhs, 1.0, Par::Seq);
}

/// Lower Cholesky factor of the symmetric `k × k` (row-major) `h` in place; the smallest
/// pivot² (`None`: a pivot not positive).
fn cholesky_small(h: &mut [f64], k: usize) -> Option<f64> {
    let mut pmin = f64::INFINITY;
    for j in 0..k {
        let mut d = h[j * k + j];
        for q in 0..j {
            d -= h[j * k + q] * h[j * k + q];
        }
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        pmin = pmin.min(d);
        let l = d.sqrt();
        h[j * k + j] = l;
        for i in j + 1..k {
            let mut v = h[i * k + j];
            for q in 0..j {
                v -= h[i * k + q] * h[j * k + q];
            }
            h[i * k + j] = v / l;
        }
        for q in j + 1..k {
            h[j * k + q] = 0.0;
        }
    }
    Some(pmin)
}

/// `y = (LLᵀ)⁻¹ y` with the row-major lower factor `l` (`k × k`).
fn cholesky_solve_small(l: &[f64], y: &mut [f64], k: usize) {
    for i in 0..k {
        let mut v = y[i];
        for q in 0..i {
            v -= l[i * k + q] * y[q];
        }
        y[i] = v / l[i * k + i];
    }
    for i in (0..k).rev() {
        let mut v = y[i];
        for q in i + 1..k {
            v -= l[q * k + i] * y[q];
        }
        y[i] = v / l[i * k + i];
    }
}

impl RiccatiSolver {
    /// Bytes the solver keeps for a trial of `n` samples.
    pub fn bytes(r: &Realization, n: usize) -> u128 {
        budget::bytes_of(&[n, r.nu, r.nx + r.nu], 8)
    }

    /// Floating-point operations of the sweep (about `2·nx³ + 6·nx²·nu` a sample).
    pub fn build_flops(r: &Realization, n: usize) -> f64 {
        let (nx, nu, ny) = (r.nx as f64, r.nu as f64, r.ny as f64);
        n as f64 * (2.0 * nx * nx * nx + nx * nx * (6.0 * nu + 2.0 * ny))
    }

    /// Floating-point operations of one solve (both sweeps).
    pub fn solve_flops(r: &Realization, n: usize) -> f64 {
        let (nx, nu) = (r.nx as f64, r.nu as f64);
        n as f64 * (4.0 * nx * nx + 8.0 * nx * nu + 2.0 * nu * nu)
    }

    /// The sweep for `K = JᵀWeJ + R` with `we` on the `ny` outputs and `r` (`Wf + WΔf`) on
    /// the `nu` inputs of an `n`-sample trial. [`CoreError::Singular`] when an `H_t` is not
    /// safely positive definite (`K` singular to working precision); `Ok(None)` when the
    /// sweep overflows (the caller then uses another solver).
    pub fn new(real: &Realization, we: &Weight, r: &Weight, n: usize) -> Result<Option<Self>> {
        let (nx, nu, ny) = (real.nx, real.nu, real.ny);
        budget::check_bytes(
            "the Riccati solver of the realisation",
            Self::bytes(real, n),
            || format!("{n} samples of gains ({nu} × {nx}) and pivots ({nu} × {nu})"),
        )?;
        let from_rows = |v: &[f64], rows: usize, cols: usize| {
            Mat::<f64>::from_fn(rows, cols, |i, k| v[i * cols + k])
        };
        let a = from_rows(&real.a, nx, nx);
        let b = from_rows(&real.b, nx, nu);
        let c = from_rows(&real.c, ny, nx);
        let d = from_rows(&real.d, ny, nu);
        let d_zero = real.d.iter().all(|v| *v == 0.0);
        let mut gains = budget::zeros("the Riccati gains", &[n, nu, nx])?;
        let mut h_chol = budget::zeros("the Riccati pivots", &[n, nu, nu])?;
        let mut p = Mat::<f64>::zeros(nx, nx);
        let mut pb = Mat::<f64>::zeros(nx, nu);
        let mut h = Mat::<f64>::zeros(nu, nu);
        let mut g = Mat::<f64>::zeros(nu, nx);
        let mut acl = Mat::<f64>::zeros(nx, nx);
        let mut ccl = Mat::<f64>::zeros(ny, nx);
        let mut t1 = Mat::<f64>::zeros(nx, nx);
        let mut pn = Mat::<f64>::zeros(nx, nx);
        let mut lmat = Mat::<f64>::zeros(nu, nx);
        let mut hrow = vec![0.0; nu * nu];
        let mut col = vec![0.0; nu];
        for t in (0..n).rev() {
            let w: Vec<f64> = (0..ny).map(|i| we.at(i, t, n)).collect();
            // H = R + DᵀWD + BᵀPB, G = DᵀWC + BᵀPA
            mm(&mut pb, p.as_ref(), b.as_ref(), false);
            mm(&mut h, b.transpose(), pb.as_ref(), false);
            mm(&mut g, pb.transpose(), a.as_ref(), false);
            if !d_zero {
                let wd = Mat::from_fn(ny, nu, |i, k| w[i] * d[(i, k)]);
                let wc = Mat::from_fn(ny, nx, |i, k| w[i] * c[(i, k)]);
                mm(&mut h, d.transpose(), wd.as_ref(), true);
                mm(&mut g, d.transpose(), wc.as_ref(), true);
            }
            let mut hmax = 0.0f64;
            for q in 0..nu {
                for k in 0..nu {
                    hrow[q * nu + k] = 0.5 * (h[(q, k)] + h[(k, q)]);
                }
                hrow[q * nu + q] += r.at(q, t, n);
                hmax = hmax.max(hrow[q * nu + q]);
            }
            // a pivot at the round-off level of its own H_t: K singular to working precision
            match cholesky_small(&mut hrow, nu) {
                Some(pm) if pm > nu as f64 * f64::EPSILON * hmax => {}
                _ => return Err(singular_at(t)),
            }
            // L = H⁻¹ G, column by column
            for k in 0..nx {
                for q in 0..nu {
                    col[q] = g[(q, k)];
                }
                cholesky_solve_small(&hrow, &mut col, nu);
                for q in 0..nu {
                    lmat[(q, k)] = col[q];
                }
            }
            // P ← (A − BL)ᵀ P (A − BL) + (C − DL)ᵀ W (C − DL) + Lᵀ R L
            acl.copy_from(&a);
            matmul(
                acl.as_mut(),
                Accum::Add,
                b.as_ref(),
                lmat.as_ref(),
                -1.0,
                Par::Seq,
            );
            mm(&mut t1, p.as_ref(), acl.as_ref(), false);
            mm(&mut pn, acl.transpose(), t1.as_ref(), false);
            ccl.copy_from(&c);
            if !d_zero {
                matmul(
                    ccl.as_mut(),
                    Accum::Add,
                    d.as_ref(),
                    lmat.as_ref(),
                    -1.0,
                    Par::Seq,
                );
            }
            let wc = Mat::from_fn(ny, nx, |i, k| w[i] * ccl[(i, k)]);
            mm(&mut pn, ccl.transpose(), wc.as_ref(), true);
            let rl = Mat::from_fn(nu, nx, |q, k| r.at(q, t, n) * lmat[(q, k)]);
            mm(&mut pn, lmat.transpose(), rl.as_ref(), true);
            for i in 0..nx {
                for k in 0..=i {
                    let v = 0.5 * (pn[(i, k)] + pn[(k, i)]);
                    p[(i, k)] = v;
                    p[(k, i)] = v;
                }
            }
            let gt = &mut gains[t * nu * nx..(t + 1) * nu * nx];
            for q in 0..nu {
                for k in 0..nx {
                    gt[q * nx + k] = lmat[(q, k)];
                }
            }
            h_chol[t * nu * nu..(t + 1) * nu * nu].copy_from_slice(&hrow);
            if t % 64 == 0 && !(0..nx).all(|i| p[(i, i)].is_finite()) {
                return Ok(None);
            }
        }
        if !gains.iter().all(|v| v.is_finite()) {
            return Ok(None);
        }
        // ‖J‖₂ ≤ the Frobenius norm of the blocks' ℓ1 norms of h(0..n)
        let mut l1 = vec![0.0; ny * nu];
        real.for_each_markov(n, |_, hk| {
            l1.iter_mut().zip(hk).for_each(|(a, h)| *a += h.abs())
        });
        let gain_bound = l1.iter().map(|v| v * v).sum::<f64>().sqrt();
        Ok(Some(RiccatiSolver {
            n,
            nx,
            nu,
            a: real.a.clone(),
            b: real.b.clone(),
            gains,
            h_chol,
            gain_bound,
        }))
    }

    /// An upper bound of `‖J‖₂`.
    pub fn gain_bound(&self) -> f64 {
        self.gain_bound
    }

    /// `z = K⁻¹ r` for lifted `r`, `z` (`nu·n` values, channel-major).
    pub fn apply(&self, r: &[f64], z: &mut [f64]) {
        let (n, nx, nu) = (self.n, self.nx, self.nu);
        let (a, b) = (&self.a, &self.b);
        let mut s = vec![0.0; nx];
        let mut s_next = vec![0.0; nx];
        let mut g = vec![0.0; nu];
        // backwards: g_t = r_t − Bᵀs, k_t = H_t⁻¹ g_t (into z), s ← Aᵀs + L_tᵀ g_t
        for t in (0..n).rev() {
            for q in 0..nu {
                let mut v = r[q * n + t];
                for i in 0..nx {
                    v -= b[i * nu + q] * s[i];
                }
                g[q] = v;
            }
            s_next.fill(0.0);
            for i in 0..nx {
                let si = s[i];
                if si != 0.0 {
                    let row = &a[i * nx..(i + 1) * nx];
                    s_next
                        .iter_mut()
                        .zip(row)
                        .for_each(|(o, aij)| *o += aij * si);
                }
            }
            let lt = &self.gains[t * nu * nx..(t + 1) * nu * nx];
            for (q, gq) in g.iter().enumerate() {
                let row = &lt[q * nx..(q + 1) * nx];
                s_next.iter_mut().zip(row).for_each(|(o, l)| *o += l * gq);
            }
            std::mem::swap(&mut s, &mut s_next);
            cholesky_solve_small(&self.h_chol[t * nu * nu..(t + 1) * nu * nu], &mut g, nu);
            for q in 0..nu {
                z[q * n + t] = g[q];
            }
        }
        // forwards: x_t = k_t − L_t z_t, z_{t+1} = A z_t + B x_t
        let mut x = vec![0.0; nx];
        let mut x_next = vec![0.0; nx];
        let mut u = vec![0.0; nu];
        for t in 0..n {
            let lt = &self.gains[t * nu * nx..(t + 1) * nu * nx];
            for q in 0..nu {
                let row = &lt[q * nx..(q + 1) * nx];
                let lz: f64 = row.iter().zip(&x).map(|(l, xi)| l * xi).sum();
                u[q] = z[q * n + t] - lz;
                z[q * n + t] = u[q];
            }
            for i in 0..nx {
                let row = &a[i * nx..(i + 1) * nx];
                let mut v: f64 = row.iter().zip(&x).map(|(aij, xj)| aij * xj).sum();
                for q in 0..nu {
                    v += b[i * nu + q] * u[q];
                }
                x_next[i] = v;
            }
            std::mem::swap(&mut x, &mut x_next);
        }
    }
}

fn singular_at(t: usize) -> CoreError {
    CoreError::Singular {
        message: format!(
            "JᵀWeJ + Wf + WΔf (II.6) is singular to working precision (the Riccati pivot of \
             sample {t} is not safely positive): J does not excite every input sample; use \
             Wf > 0"
        ),
        groups: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toeplitz::Method;

    /// A two-state, two-input, two-output stable system with a one-sample delay on output 1
    /// (`D = 0`) or a direct feedthrough (`D ≠ 0`).
    fn system(feedthrough: bool) -> Realization {
        let a = vec![0.9, 0.2, -0.3, 0.7];
        let b = vec![1.0, 0.0, 0.5, 1.0];
        let c = vec![1.0, 0.0, 0.3, 1.0];
        let d = if feedthrough {
            vec![0.2, 0.0, 0.1, 0.4]
        } else {
            vec![0.0; 4]
        };
        Realization::new((a, [2, 2]), (b, [2, 2]), (c, [2, 2]), (d, [2, 2])).unwrap()
    }

    fn markov_of(r: &Realization, n: usize) -> Vec<f64> {
        let (nx, nu, ny) = (r.nx, r.nu, r.ny);
        let mut out = vec![0.0; ny * nu * n];
        let mut m = r.b.clone();
        for k in 0..n {
            for i in 0..ny {
                for c in 0..nu {
                    out[(i * nu + c) * n + k] = if k == 0 {
                        r.d[i * nu + c]
                    } else {
                        (0..nx).map(|s| r.c[i * nx + s] * m[s * nu + c]).sum()
                    };
                }
            }
            if k > 0 {
                let next: Vec<f64> = (0..nx * nu)
                    .map(|q| {
                        (0..nx)
                            .map(|s| r.a[(q / nu) * nx + s] * m[s * nu + q % nu])
                            .sum()
                    })
                    .collect();
                m = next;
            }
        }
        out
    }

    #[test]
    fn the_sweep_inverts_the_dense_k_for_every_weight_kind() {
        let n = 30;
        for feedthrough in [false, true] {
            let r = system(feedthrough);
            let j = BlockToeplitz::new(markov_of(&r, n), 2, 2, n, n, 0, Method::Direct).unwrap();
            r.check(&j).unwrap();
            let jd = j.to_dense();
            let len = 2 * n;
            for (we, wf) in [
                (Weight::Scalar(1.0), Weight::Scalar(1e-3)),
                (
                    Weight::Channel(vec![2.0, 0.5]),
                    Weight::Channel(vec![1e-2, 1e-4]),
                ),
                (
                    Weight::Sample((0..len).map(|q| 1.0 + (q % 7) as f64).collect()),
                    Weight::Sample((0..len).map(|q| 1e-3 * (1 + q % 3) as f64).collect()),
                ),
            ] {
                let sol = RiccatiSolver::new(&r, &we, &wf, n).unwrap().unwrap();
                let b: Vec<f64> = (0..len)
                    .map(|q| ((q * 13 % 7) as f64 - 3.0) / 3.0)
                    .collect();
                let mut x = vec![0.0; len];
                sol.apply(&b, &mut x);
                // K x by the dense J
                let jx: Vec<f64> = (0..len)
                    .map(|row| (0..len).map(|col| jd[row * len + col] * x[col]).sum())
                    .collect();
                let wjx: Vec<f64> = (0..len).map(|q| we.at(q / n, q % n, n) * jx[q]).collect();
                let mut err = 0.0f64;
                for col in 0..len {
                    let kx: f64 = (0..len)
                        .map(|row| jd[row * len + col] * wjx[row])
                        .sum::<f64>()
                        + wf.at(col / n, col % n, n) * x[col];
                    err = err.max((kx - b[col]).abs());
                }
                assert!(err <= 1e-10, "{feedthrough} {we:?}: {err:e}");
            }
        }
    }

    #[test]
    fn a_realisation_of_another_system_is_refused_naming_the_lag() {
        let n = 20;
        let r = system(false);
        let mut markov = markov_of(&r, n);
        markov[3 * n + 5] *= 1.01; // h_1,1(5)
        let j = BlockToeplitz::new(markov, 2, 2, n, n, 0, Method::Direct).unwrap();
        let err = r.check(&j).unwrap_err().to_string();
        assert!(
            err.contains("h_1,1(5)") && err.contains("not a realisation of J"),
            "{err}"
        );
        let j = BlockToeplitz::new(vec![1.0; 4 * 3], 2, 2, 3, n, -1, Method::Direct).unwrap();
        let err = r.check(&j).unwrap_err().to_string();
        assert!(err.contains("non-causal coefficient h_0,0(-1)"), "{err}");
        let bad = Realization::new(
            (vec![0.0; 6], [2, 3]),
            (vec![0.0; 2], [2, 1]),
            (vec![0.0; 2], [1, 2]),
            (vec![0.0], [1, 1]),
        )
        .unwrap_err();
        assert!(
            bad.to_string()
                .contains("realization A: expected shape (nx, nx) = (2, 2), got (2, 3)"),
            "{bad}"
        );
    }

    #[test]
    fn an_unreached_sample_without_wf_is_a_singular_pivot() {
        // D = 0: the last sample reaches no output; with R = 0 its pivot is 0
        let n = 10;
        let r = system(false);
        let err = RiccatiSolver::new(&r, &Weight::Scalar(1.0), &Weight::Scalar(0.0), n)
            .unwrap_err()
            .to_string();
        assert!(err.contains("sample 9"), "{err}");
    }
}
