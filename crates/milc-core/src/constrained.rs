//! Constrained ILC: the norm-optimal and basis-function updates (II.4–II.14) subject to
//! per-channel amplitude and rate limits on the next feedforward, as a convex QP.
//!
//! Both laws minimise the cost (II.4) of the next trial, a convex quadratic
//! `½xᵀHx − gᵀx + const` in their variables x (θ with `H = A` (V.1) for basis ILC, f with
//! `H = K = JᵀWeJ + Wf + WΔf` for norm-optimal ILC), whose unconstrained minimiser `x*` is
//! the update of the unconstrained law; so `g = H x*`. The limits are linear in x through the
//! lifted map `f = Ψx` (Ψ = I for norm-optimal ILC):
//!
//! ```text
//! |f_c(t)| <= amplitude_c                   0 <= t < n
//! |f_c(t) − f_c(t−1)| <= step_c             1 <= t < n
//! ```
//!
//! When `x*` satisfies them it is returned unchanged (the unconstrained update, exactly);
//! otherwise the QP is solved by the interior-point solver Clarabel and its answer polished:
//! the active set read from Clarabel's duals is solved exactly from the KKT equations
//! `[H Caᵀ; Ca 0][x; ν] = [g; da]`, kept when it is feasible with multipliers of the right
//! signs (it then satisfies the KKT conditions to rounding), else Clarabel's answer stands.
//! `f = 0` always satisfies the limits, so the QP is always feasible (and an interior-point
//! answer that oversteps a limit by the solver's tolerance is scaled towards it). A regularisation
//! ½ε‖x − x*‖², ε = 1e-12·max diag(H), keeps directions the cost does not see at x*.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use faer::linalg::solvers::Solve;
use faer::Mat;

use std::sync::Arc;

use crate::error::{CoreError, Result};

/// Per-channel limits on a feedforward of `nu` channels (`f64::INFINITY`: none).
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    amplitude: Vec<f64>,
    step: Vec<f64>,
}

impl Limits {
    /// `amplitude` and `step` (the largest change from one sample to the next), one value
    /// per channel, each > 0 (or +∞).
    pub fn new(nu: usize, amplitude: Vec<f64>, step: Vec<f64>) -> Result<Self> {
        for (what, v) in [("amplitude", &amplitude), ("rate", &step)] {
            if v.len() != nu {
                return Err(CoreError::InvalidArgument(format!(
                    "{what}: expected {nu} limits (one per input channel), got {}",
                    v.len()
                )));
            }
            if let Some((c, x)) = v.iter().enumerate().find(|(_, x)| x.is_nan() || **x <= 0.0) {
                return Err(CoreError::InvalidArgument(format!(
                    "{what}: expected limits > 0 (or inf for none), got {x} at channel {c}"
                )));
            }
        }
        Ok(Limits { amplitude, step })
    }

    /// Number of channels.
    pub fn nu(&self) -> usize {
        self.amplitude.len()
    }

    /// The worst violation `max(|f| − amplitude, |Δf| − step, 0)` of a lifted f (nu·n).
    pub fn violation(&self, f: &[f64], n: usize) -> f64 {
        let mut worst = 0.0f64;
        for c in 0..self.nu() {
            let x = &f[c * n..(c + 1) * n];
            for t in 0..n {
                worst = worst.max(x[t].abs() - self.amplitude[c]);
                if t > 0 {
                    worst = worst.max((x[t] - x[t - 1]).abs() - self.step[c]);
                }
            }
        }
        worst
    }
}

/// The answer of a constrained update.
#[derive(Clone, Debug)]
pub struct Constrained {
    /// The variables x (θ or lifted f).
    pub x: Vec<f64>,
    /// Multipliers of the amplitude limits, lifted (nu·n): > 0 at an upper limit, < 0 at a
    /// lower one, 0 where inactive; `H x − g + Ψᵀ(ν_amp + Dᵀν_rate) = 0`.
    pub amplitude_multipliers: Vec<f64>,
    /// Multipliers of the rate limits, lifted (nu·n), entry t for `f(t) − f(t−1)` (t = 0: 0).
    pub rate_multipliers: Vec<f64>,
    /// Number of active limits.
    pub active: usize,
    /// `"unconstrained"` (no limit binds: x = x*), `"polished"` (exact KKT solution) or
    /// `"interior-point"` (Clarabel's answer).
    pub method: &'static str,
    /// Clarabel's iterations (0 when it did not run).
    pub iterations: u32,
}

/// One limit row: `lo <= row·x <= hi`, its kind (0 amplitude, 1 rate) and lifted index.
struct Row {
    coef: Vec<f64>,
    bound: f64,
    kind: u8,
    at: usize,
}

/// Row `r` of Ψ (row-major (nu·n, k): row ch·n + t is f_ch(t)'s coefficients); `None` is the
/// identity (norm-optimal ILC: the variables are f itself).
fn psi_row(psi: Option<&[f64]>, r: usize, k: usize) -> Vec<f64> {
    match psi {
        Some(p) => p[r * k..(r + 1) * k].to_vec(),
        None => {
            let mut e = vec![0.0; k];
            e[r] = 1.0;
            e
        }
    }
}

fn rows(psi: Option<&[f64]>, k: usize, n: usize, limits: &Limits) -> Vec<Row> {
    let row = |r: usize| psi_row(psi, r, k);
    let mut out = Vec::new();
    for c in 0..limits.nu() {
        if limits.amplitude[c].is_finite() {
            for t in 0..n {
                out.push(Row {
                    coef: row(c * n + t),
                    bound: limits.amplitude[c],
                    kind: 0,
                    at: c * n + t,
                });
            }
        }
        if limits.step[c].is_finite() {
            for t in 1..n {
                let (a, b) = (row(c * n + t), row(c * n + t - 1));
                out.push(Row {
                    coef: a.iter().zip(&b).map(|(x, y)| x - y).collect(),
                    bound: limits.step[c],
                    kind: 1,
                    at: c * n + t,
                });
            }
        }
    }
    out
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Minimise `½xᵀHx − (Hx*)ᵀx` subject to the limits on `f = Ψx`.
///
/// `h` gives H (k×k, symmetric; its lower triangle is read, column-major), asked for only
/// when a limit binds; `x_star` is the unconstrained minimiser, `psi` the lifted map
/// row-major (nu·n, k), `None` for Ψ = I (k = nu·n).
pub fn constrained_update(
    h: impl FnOnce() -> Result<Arc<Vec<f64>>>,
    x_star: &[f64],
    psi: Option<&[f64]>,
    n: usize,
    limits: &Limits,
) -> Result<Constrained> {
    let k = x_star.len();
    let nu = limits.nu();
    let psi_len = psi.map_or(k * k, <[f64]>::len);
    if psi_len != nu * n * k || (psi.is_none() && k != nu * n) {
        return Err(CoreError::InvalidArgument(format!(
            "constrained update: Ψ has {psi_len} values for {nu}·{n}×{k}"
        )));
    }
    let f_of = |x: &[f64]| -> Vec<f64> {
        match psi {
            Some(p) => (0..nu * n)
                .map(|r| dot(&p[r * k..(r + 1) * k], x))
                .collect(),
            None => x.to_vec(),
        }
    };
    let empty = |x: Vec<f64>, method, iterations, active| Constrained {
        x,
        amplitude_multipliers: vec![0.0; nu * n],
        rate_multipliers: vec![0.0; nu * n],
        active,
        method,
        iterations,
    };
    if limits.violation(&f_of(x_star), n) <= 0.0 {
        return Ok(empty(x_star.to_vec(), "unconstrained", 0, 0));
    }
    let h = h()?;
    if h.len() != k * k {
        return Err(CoreError::InvalidArgument(format!(
            "constrained update: H has {} values for {k} variables",
            h.len()
        )));
    }
    // ½ε‖x − x*‖² with ε = 1e-12·max diag(H) pins the directions the cost does not see
    // (basis columns that are zero on the task) at x*, and leaves the others unchanged to
    // about 1e-12 relative
    let dmax = (0..k).map(|i| h[i * k + i]).fold(0.0f64, f64::max);
    let eps = 1e-12 * dmax;
    let hm = Mat::from_fn(k, k, |i, j| {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        h[c * k + r] + if i == j { eps } else { 0.0 }
    });
    let g: Vec<f64> = (0..k)
        .map(|i| (0..k).map(|j| hm[(i, j)] * x_star[j]).sum())
        .collect();
    let lim = rows(psi, k, n, limits);
    let m = lim.len();
    // Clarabel: min ½xᵀPx + qᵀx, A x + s = b, s >= 0 with A = [C; −C], b = [hi; −lo]
    let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
    for j in 0..k {
        for i in 0..=j {
            let v = hm[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(k, k, colptr, rowval, nzval);
    let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
    for j in 0..k {
        for (i, r) in lim.iter().enumerate() {
            if r.coef[j] != 0.0 {
                rowval.push(i);
                nzval.push(r.coef[j]);
            }
        }
        for (i, r) in lim.iter().enumerate() {
            if r.coef[j] != 0.0 {
                rowval.push(m + i);
                nzval.push(-r.coef[j]);
            }
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(2 * m, k, colptr, rowval, nzval);
    let b: Vec<f64> = lim.iter().chain(lim.iter()).map(|r| r.bound).collect();
    let q: Vec<f64> = g.iter().map(|x| -x).collect();
    let cones = [SupportedConeT::NonnegativeConeT(2 * m)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .build()
        .map_err(|e| CoreError::InvalidArgument(format!("constrained update: {e}")))?;
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
        .map_err(|e| CoreError::InvalidArgument(format!("constrained update: {e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    if !matches!(
        sol.status,
        SolverStatus::Solved
            | SolverStatus::AlmostSolved
            | SolverStatus::MaxIterations
            | SolverStatus::InsufficientProgress
    ) {
        return Err(CoreError::Singular {
            message: format!(
                "constrained update: the QP solver stopped with status {:?}",
                sol.status
            ),
            groups: Vec::new(),
        });
    }
    let iterations = sol.iterations;
    let x_ip = sol.x.clone();
    // multipliers of Cx <= hi and −Cx <= −lo: ν = z_hi − z_lo
    let nu_ip: Vec<f64> = (0..m).map(|i| sol.z[i] - sol.z[m + i]).collect();
    let zmax = nu_ip.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    let mut candidates: Vec<usize> = (0..m)
        .filter(|&i| {
            let cx = dot(&lim[i].coef, &x_ip);
            let scale = lim[i].bound;
            nu_ip[i].abs() > 1e-7 * zmax.max(f64::MIN_POSITIVE)
                || (lim[i].bound - cx.abs()) <= 1e-9 * scale
        })
        .collect();
    // largest multipliers first; keep a linearly independent set of rows (dependent active
    // rows, e.g. a symmetric profile at both of its peaks, get multiplier 0)
    candidates.sort_by(|&a, &b| nu_ip[b].abs().total_cmp(&nu_ip[a].abs()));
    let active = independent_rows(&lim, &candidates, k);
    let finish = |x: Vec<f64>, nu_rows: &[f64], method| {
        let mut out = empty(x, method, iterations, 0);
        for (i, r) in lim.iter().enumerate() {
            if nu_rows[i] != 0.0 {
                out.active += 1;
            }
            match r.kind {
                0 => out.amplitude_multipliers[r.at] = nu_rows[i],
                _ => out.rate_multipliers[r.at] = nu_rows[i],
            }
        }
        out
    };
    // the active set read from the interior-point answer, else built up from none (the
    // most violated row enters, a row pulling the wrong way leaves): cheap for basis ILC
    let from_none = if k <= 300 { 8 * k + 16 } else { 0 };
    let found = polish(&hm, &g, &lim, &active, &x_ip, None)
        .or_else(|| polish(&hm, &g, &lim, &[], x_star, Some(from_none)));
    if let Some((x, nu_rows)) = found {
        return Ok(finish(x, &nu_rows, "polished"));
    }
    let cleaned: Vec<f64> = (0..m)
        .map(|i| if active.contains(&i) { nu_ip[i] } else { 0.0 })
        .collect();
    // the interior-point answer meets the limits to the solver's tolerance only: scaled
    // towards f = 0 (feasible, the limits are symmetric) until it meets every one exactly
    let lambda = lim
        .iter()
        .map(|r| {
            let cx = dot(&r.coef, &x_ip).abs();
            if cx > r.bound {
                r.bound / cx
            } else {
                1.0
            }
        })
        .fold(1.0f64, f64::min);
    let x_ip: Vec<f64> = x_ip.iter().map(|v| v * lambda).collect();
    Ok(finish(x_ip, &cleaned, "interior-point"))
}

/// The rows of `order`, in that order, that are linearly independent of those kept before
/// them (modified Gram–Schmidt on the coefficient vectors; at most `k`).
fn independent_rows(lim: &[Row], order: &[usize], k: usize) -> Vec<usize> {
    let mut basis: Vec<Vec<f64>> = Vec::new();
    let mut keep = Vec::new();
    for &i in order {
        if keep.len() == k {
            break;
        }
        let mut v = lim[i].coef.clone();
        let norm0 = dot(&v, &v).sqrt();
        if norm0 == 0.0 {
            continue;
        }
        for q in &basis {
            let c = dot(q, &v);
            v.iter_mut().zip(q).for_each(|(x, y)| *x -= c * y);
        }
        let norm = dot(&v, &v).sqrt();
        if norm > 1e-9 * norm0 {
            v.iter_mut().for_each(|x| *x /= norm);
            basis.push(v);
            keep.push(i);
        }
    }
    keep
}

/// The exact solution of the equality-constrained problem on an active set, refined by a few
/// primal active-set steps from the interior-point guess (a row whose multiplier pulls the
/// wrong way leaves, the most violated row enters), if it ends feasible with multipliers of
/// the right signs.
fn polish(
    h: &Mat<f64>,
    g: &[f64],
    lim: &[Row],
    active: &[usize],
    x_ip: &[f64],
    steps: Option<usize>,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let k = g.len();
    let gmax = g.iter().fold(1e-300f64, |s, v| s.max(v.abs()));
    // (row, side) with the side of each active row from the interior-point answer
    let mut act: Vec<(usize, f64)> = active
        .iter()
        .map(|&i| (i, dot(&lim[i].coef, x_ip).signum()))
        .collect();
    // each step is a dense LU of the KKT matrix: few steps where it is large
    let steps = steps.unwrap_or(if k + active.len() > 300 {
        3
    } else {
        (4 + 2 * active.len()).min(64)
    });
    for _ in 0..steps {
        let (x, nu) = kkt_solve(h, g, lim, &act)?;
        // a multiplier pulling the wrong way: that row leaves
        let worst = act
            .iter()
            .zip(&nu)
            .enumerate()
            .map(|(a, ((_, side), v))| (a, v * side))
            .min_by(|p, q| p.1.total_cmp(&q.1));
        if let Some((a, v)) = worst {
            if v < -1e-9 * gmax {
                act.remove(a);
                continue;
            }
        }
        // the most violated inactive row enters
        let mut enter: Option<(usize, f64, f64)> = None;
        for (i, r) in lim.iter().enumerate() {
            if act.iter().any(|&(row, _)| row == i) {
                continue; // on its limit by construction (to rounding)
            }
            let cx = dot(&r.coef, &x);
            let over = cx.abs() / r.bound - 1.0;
            if over > 1e-12 && enter.is_none_or(|(_, _, o)| over > o) {
                enter = Some((i, cx.signum(), over));
            }
        }
        if let Some((i, side, _)) = enter {
            if act.len() >= k {
                return None;
            }
            act.push((i, side));
            continue;
        }
        // stationarity residual of the solve (a singular KKT matrix gives garbage)
        let (mut res, mut scale) = (0.0f64, gmax);
        for i in 0..k {
            let mut r = -g[i];
            for j in 0..k {
                r += h[(i, j)] * x[j];
                scale = scale.max((h[(i, j)] * x[j]).abs());
            }
            for (&(row, _), v) in act.iter().zip(&nu) {
                r += lim[row].coef[i] * v;
            }
            res = res.max(r.abs());
        }
        if res.is_nan() || res > 1e-9 * scale {
            return None;
        }
        let mut nu_rows = vec![0.0; lim.len()];
        for (&(row, _), v) in act.iter().zip(&nu) {
            nu_rows[row] = *v;
        }
        return Some((x, nu_rows));
    }
    None
}

/// `[H Caᵀ; Ca 0][x; ν] = [g; side·bound]` on the rows `act`: (x, ν), None if not finite.
fn kkt_solve(
    h: &Mat<f64>,
    g: &[f64],
    lim: &[Row],
    act: &[(usize, f64)],
) -> Option<(Vec<f64>, Vec<f64>)> {
    let k = g.len();
    let dim = k + act.len();
    let kkt = Mat::from_fn(dim, dim, |i, j| match (i < k, j < k) {
        (true, true) => h[(i, j)],
        (true, false) => lim[act[j - k].0].coef[i],
        (false, true) => lim[act[i - k].0].coef[j],
        (false, false) => 0.0,
    });
    let rhs = Mat::from_fn(dim, 1, |i, _| {
        if i < k {
            g[i]
        } else {
            let (row, side) = act[i - k];
            side * lim[row].bound
        }
    });
    let sol = kkt.partial_piv_lu().solve(&rhs);
    let x: Vec<f64> = (0..k).map(|i| sol[(i, 0)]).collect();
    let nu: Vec<f64> = (0..act.len()).map(|a| sol[(k + a, 0)]).collect();
    if x.iter().chain(&nu).all(|v| v.is_finite()) {
        Some((x, nu))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_qp_clips_a_diagonal_problem() {
        // H = I, x* = (2, 0.5), |x| <= 1: the answer is (1, 0.5), ν = (1, 0)
        let lim = Limits::new(2, vec![1.0, 1.0], vec![f64::INFINITY; 2]).unwrap();
        let h = Arc::new(vec![1.0, 0.0, 0.0, 1.0]);
        let out = constrained_update(|| Ok(Arc::clone(&h)), &[2.0, 0.5], None, 1, &lim).unwrap();
        assert_eq!(out.method, "polished");
        assert!((out.x[0] - 1.0).abs() < 1e-14 && (out.x[1] - 0.5).abs() < 1e-14);
        assert!((out.amplitude_multipliers[0] - 1.0).abs() < 1e-10); // (1 + ε)(2 − 1)
        assert_eq!(out.active, 1);
        let free = constrained_update(|| Ok(Arc::clone(&h)), &[0.3, -0.2], None, 1, &lim).unwrap();
        assert_eq!((free.method, free.x), ("unconstrained", vec![0.3, -0.2]));
    }

    #[test]
    fn limits_reject_bad_values() {
        assert!(Limits::new(2, vec![1.0], vec![1.0, 1.0]).is_err());
        assert!(Limits::new(1, vec![0.0], vec![1.0]).is_err());
        assert!(Limits::new(1, vec![f64::NAN], vec![1.0]).is_err());
    }
}
