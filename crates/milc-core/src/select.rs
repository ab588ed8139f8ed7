//! Basis selection from trial data (II.8, II.13–II.14, V.1): which columns of a candidate
//! library belong in Ψ, by forward–backward greedy selection on the whitened lifted problem.
//!
//! With `e₀ = e + J f` the error a trial would have without feedforward, the fit of a set `S`
//! of candidates is `θ_S = argmin ‖We^½(e₀ − JΨ_S θ)‖² + ‖Wf^½ Ψ_S θ‖²` on the training
//! trials: the least squares of the whitened stack `g_k = [We^½ JΨ_k; Wf^½ Ψ_k]` of every
//! trial against `y = [We^½ e₀; 0]`, whose normal matrix is the basis-ILC `A` of (V.1) with
//! `WΔf = 0`. One product with `J` per candidate and trial ([`BlockToeplitz::apply_columns`]),
//! then every step is `O(K·M)` (K candidates, M stacked rows) plus `|S|`-sized work.
//!
//! The path (Zhang 2011, "Adaptive forward–backward greedy algorithm for learning sparse
//! representations", IEEE Trans. Inf. Theory 57(7)):
//! - **forward**: add the candidate `k` that most lowers the training residual, `δ = (g_kᵀr)²
//!   / d_k` with `r` the residual and `d_k = a_kk − a_Skᵀ A_SS⁻¹ a_Sk` the part of `‖g_k‖²`
//!   outside the span of the chosen columns (orthogonal matching pursuit). Candidates with
//!   `d_k <= rtol·a_kk` are dependent and skipped;
//! - **backward**: then remove, one at a time, every column whose removal raises the
//!   training loss by less than [`BACKWARD_RATIO`]·δ (`Δ_j = θ_j² / (A_SS⁻¹)_jj`): a column a
//!   later one has made redundant (a proxy) leaves;
//! - **choice**: every state `S` is scored by the error `v_S` its θ predicts on held-out
//!   trials, penalised per column: `v_S / (1 − tol)^|S|`, so that each column must lower the
//!   validation error by the fraction `tol` to pay for itself (small gains of several
//!   spurious columns do not add up to a new best). The selection is the state of least
//!   penalised validation error; it must be below the error without feedforward;
//! - **end**: after `patience` forward steps in a row that lower neither the training
//!   residual by the fraction `tol` nor the least penalised validation error (a step that
//!   raises the validation error, as the first of a pair of terms that help together may,
//!   does not end the path while it still fits), at `max_terms` columns, when no
//!   independent candidate is left, when the training residual vanishes, or after `2K`
//!   forward steps.

use faer::Mat;

use crate::basis_ilc::check_columns;
use crate::budget::zeros;
use crate::error::{check_finite, check_fraction, check_overflow, CoreError, Result};
use crate::factor::{Factor, Stack};
use crate::gram::{dot, nonzero_runs, norm};
use crate::parallel::threads_for_work;
use crate::toeplitz::BlockToeplitz;
use crate::weights::Weight;

/// ν of the backward step: a column leaves when its removal raises the training loss by less
/// than this fraction of what the last forward step gained (Zhang's choice).
pub const BACKWARD_RATIO: f64 = 0.5;

/// The training residual has vanished below this fraction of `‖y‖`.
const VANISHED: f64 = 1e-10;

/// One measured trial: the candidates evaluated on its reference, the feedforward applied
/// and the error measured, each lifted channel-major.
#[derive(Debug, Clone)]
pub struct SelectionTrial {
    /// `K·nu·n` values: candidate `k`, channel `ch`, sample `t` at `k·nu·n + ch·n + t`.
    pub psi: Vec<f64>,
    /// `nu·n` values.
    pub f: Vec<f64>,
    /// `ny·n` values.
    pub e: Vec<f64>,
}

/// Default [`Settings::tol`]: each column must lower the validation error by 1 %.
pub const DEFAULT_TOL: f64 = 1e-2;
/// Default [`Settings::patience`].
pub const DEFAULT_PATIENCE: usize = 3;

/// The settings of [`select`] (see the module documentation).
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// At most this many columns, >= 1.
    pub max_terms: usize,
    /// Fraction in `[0, 1)`: what each column must lower the validation error by, and what
    /// counts as an improvement of the training residual by a forward step.
    pub tol: f64,
    /// Forward steps in a row that improve neither that end the path, >= 1.
    pub patience: usize,
    /// Dependence threshold in `[0, 1)`: `d_k <= rtol·a_kk`.
    pub rtol: f64,
}

/// One forward step of the path, with the backward steps that followed it.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The candidate added.
    pub added: usize,
    /// The candidates removed after it, in order.
    pub removed: Vec<usize>,
    /// Candidates that became dependent on the chosen columns before this step.
    pub dependent: Vec<usize>,
    /// `‖y − G_S θ_S‖` on the training trials after the step.
    pub train_error: f64,
    /// `‖We^½(e₀ − JΨ_S θ_S)‖` on the validation trials.
    pub validation_error: f64,
    /// Condition number of the column-scaled `A_SS` (V.1).
    pub cond: f64,
}

/// The result of [`select`].
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Every step of the path.
    pub steps: Vec<Step>,
    /// The steps up to the selected state (`steps[best - 1]` ends in it; `best >= 1`).
    pub best: usize,
    /// The selected columns, in the order they entered.
    pub selected: Vec<usize>,
    /// Their θ on the training trials.
    pub theta: Vec<f64>,
    /// Validation error without feedforward, `‖We^½ e₀‖` on the validation trials.
    pub baseline: f64,
    /// Candidates that are zero on every training trial (never eligible).
    pub unexcited: Vec<usize>,
}

/// The whitened stack of a set of trials: `k` columns of `m` rows (column-major) and the
/// target.
#[derive(Debug)]
struct Lifted {
    g: Vec<f64>,
    y: Vec<f64>,
    m: usize,
}

impl Lifted {
    fn col(&self, k: usize) -> &[f64] {
        &self.g[k * self.m..(k + 1) * self.m]
    }

    /// `y − Σ θ_i g_{S_i}`.
    fn residual(&self, active: &[usize], theta: &[f64]) -> Vec<f64> {
        let mut r = self.y.clone();
        for (&k, &t) in active.iter().zip(theta) {
            for (ri, gi) in r.iter_mut().zip(self.col(k)) {
                *ri -= t * gi;
            }
        }
        r
    }
}

/// `[We^½ JΨ_k; Wf^½ Ψ_k]` of every trial, one above the other (the `Wf` rows only when
/// `wf` is given), and `[We^½ (e + J f); 0]`.
fn lift(
    what: &str,
    j: &BlockToeplitz,
    k: usize,
    trials: &[SelectionTrial],
    we: &Weight,
    wf: Option<&Weight>,
) -> Result<Lifted> {
    let (ny, nu, n) = (j.ny(), j.nu(), j.n());
    let (no, ni) = (ny * n, nu * n);
    let nt = trials.len();
    let m = nt * no + wf.map_or(0, |_| nt * ni);
    let mut g = zeros(&format!("{what}: the lifted candidates"), &[k, m])?;
    let mut y = vec![0.0; m];
    let swe: Vec<f64> = (0..no).map(|q| we.at(q / n, q % n, n).sqrt()).collect();
    let swf: Option<Vec<f64>> = wf.map(|w| (0..ni).map(|q| w.at(q / n, q % n, n).sqrt()).collect());
    for (t, tr) in trials.iter().enumerate() {
        let (runs, _) = nonzero_runs(&tr.psi, n);
        let jpsi = j.apply_columns_with_runs(&tr.psi, k, threads_for_work(k * no), &runs);
        let jf = j.apply(&tr.f)?;
        for q in 0..no {
            y[t * no + q] = swe[q] * (tr.e[q] + jf[q]);
        }
        for c in 0..k {
            let dst = &mut g[c * m + t * no..c * m + (t + 1) * no];
            for ((d, s), w) in dst.iter_mut().zip(&jpsi[c * no..(c + 1) * no]).zip(&swe) {
                *d = w * s;
            }
            if let Some(swf) = &swf {
                let off = c * m + nt * no + t * ni;
                let src = &tr.psi[c * ni..(c + 1) * ni];
                for ((d, s), w) in g[off..off + ni].iter_mut().zip(src).zip(swf) {
                    *d = w * s;
                }
            }
        }
    }
    Ok(Lifted { g, y, m })
}

fn check_trials(
    what: &str,
    trials: &[SelectionTrial],
    names: &[String],
    j: &BlockToeplitz,
) -> Result<()> {
    let (ny, nu, n, k) = (j.ny(), j.nu(), j.n(), names.len());
    if trials.is_empty() {
        return Err(CoreError::invalid(what, "expected at least one trial"));
    }
    for (t, tr) in trials.iter().enumerate() {
        for (part, got, want) in [
            ("psi", tr.psi.len(), k * nu * n),
            ("f", tr.f.len(), nu * n),
            ("e", tr.e.len(), ny * n),
        ] {
            if got != want {
                return Err(CoreError::shape(
                    &format!("{what}[{t}].{part}"),
                    format!("{want} values"),
                    format!("{got} values"),
                ));
            }
        }
        check_finite(&format!("{what}[{t}].f"), &tr.f, n)?;
        check_finite(&format!("{what}[{t}].e"), &tr.e, n)?;
        check_columns(
            &format!("{what}[{t}]: the candidates"),
            &tr.psi,
            n,
            nu,
            names,
        )?;
    }
    Ok(())
}

/// Check that the whitened stack is finite (large weights times large columns can overflow).
fn check_lifted(what: &str, l: &Lifted, names: &[String]) -> Result<()> {
    if let Some(pos) = l.g.iter().position(|v| !v.is_finite()) {
        let c = pos / l.m;
        return Err(CoreError::invalid(
            what,
            format!(
                "We^½·J·Ψ or Wf^½·Ψ of column {c} ({:?}) overflows float64 (value {}): \
             the weights or the candidates are too large",
                names[c], l.g[pos]
            ),
        ));
    }
    check_overflow(&format!("{what}: We^½·(e + J·f)"), &l.y, l.m)
}

/// Divide column `c` of both stacks by `scale[c]` (where it is > 0) and both targets by `sy`.
fn normalise(tr: &mut Lifted, va: &mut Lifted, scale: &[f64], sy: f64) {
    for (c, &sc) in scale.iter().enumerate() {
        if sc > 0.0 {
            for l in [&mut *tr, &mut *va] {
                let m = l.m;
                l.g[c * m..(c + 1) * m].iter_mut().for_each(|v| *v /= sc);
            }
        }
    }
    for l in [tr, va] {
        l.y.iter_mut().for_each(|v| *v /= sy);
    }
}

/// A number with about four significant digits (as Python's `:.4g`).
fn g4(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-4..1e6).contains(&a) {
        return format!("{v:.3e}");
    }
    let digits = if a == 0.0 {
        0
    } else {
        (3 - a.log10().floor() as i32).max(0) as usize
    };
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The state of the path: the chosen columns, their Gram columns and factorisation.
struct Path<'a> {
    tr: &'a Lifted,
    /// `a_kk = ‖g_k‖²`.
    diag: Vec<f64>,
    /// `b = Gᵀ y`.
    b: Vec<f64>,
    active: Vec<usize>,
    /// `A[:, S_i]` for every chosen column (all `K` rows).
    gram: Vec<Vec<f64>>,
    /// The chosen columns, contiguous (the factor's fallback reads them).
    cols: Vec<f64>,
}

/// `θ_S` and the factor of `A_SS`.
struct Fit {
    theta: Vec<f64>,
    fac: Factor,
}

impl<'a> Path<'a> {
    fn new(tr: &'a Lifted, k: usize) -> Self {
        let diag = (0..k).map(|c| dot(tr.col(c), tr.col(c))).collect();
        let b = (0..k).map(|c| dot(tr.col(c), &tr.y)).collect();
        Path {
            tr,
            diag,
            b,
            active: Vec::new(),
            gram: Vec::new(),
            cols: Vec::new(),
        }
    }

    fn add(&mut self, k: usize) {
        let g = self.tr.col(k);
        let kk = self.diag.len();
        self.gram
            .push((0..kk).map(|c| dot(self.tr.col(c), g)).collect());
        self.cols.extend_from_slice(g);
        self.active.push(k);
    }

    fn remove(&mut self, i: usize) {
        let m = self.tr.m;
        self.active.remove(i);
        self.gram.remove(i);
        self.cols.drain(i * m..(i + 1) * m);
    }

    fn fit(&self) -> Fit {
        let s = self.active.len();
        let a = Mat::from_fn(s, s, |i, j| {
            0.5 * (self.gram[j][self.active[i]] + self.gram[i][self.active[j]])
        });
        let unit = Weight::Scalar(1.0);
        let none = Weight::Scalar(0.0);
        let m = self.tr.m;
        let fac = Factor::new(
            &a,
            &Stack {
                parts: vec![(&self.cols, m, &unit), (&[], 0, &none)],
                n: m.max(1),
            },
        );
        let mut rhs = Mat::from_fn(s, 1, |i, _| self.b[self.active[i]]);
        fac.solve(rhs.as_mut());
        Fit {
            theta: (0..s).map(|i| rhs[(i, 0)]).collect(),
            fac,
        }
    }

    /// `d_k = a_kk − a_Skᵀ A_SS⁻¹ a_Sk` for every candidate (`fit` of the chosen ones, None
    /// before the first).
    fn outside(&self, fit: Option<&Fit>) -> Vec<f64> {
        let s = self.active.len();
        let kk = self.diag.len();
        let Some(fit) = fit.filter(|_| s > 0) else {
            return self.diag.clone();
        };
        let mut z = Mat::from_fn(s, kk, |i, c| self.gram[i][c]);
        fit.fac.solve(z.as_mut());
        (0..kk)
            .map(|c| self.diag[c] - (0..s).map(|i| self.gram[i][c] * z[(i, c)]).sum::<f64>())
            .collect()
    }

    /// The training-loss rise `Δ_i = θ_i² / (A_SS⁻¹)_ii` of removing each chosen column.
    fn removal_costs(&self, fit: &Fit) -> Vec<f64> {
        let s = self.active.len();
        let mut inv = Mat::<f64>::identity(s, s);
        fit.fac.solve(inv.as_mut());
        (0..s)
            .map(|i| {
                let d = inv[(i, i)];
                if d > 0.0 {
                    fit.theta[i] * fit.theta[i] / d
                } else {
                    0.0
                }
            })
            .collect()
    }
}

/// Select a basis from the candidates `names` (their values in the trials' `psi`) on
/// `train`, judged on `validate` (see the module documentation). `we` weighs the `ny`
/// outputs, `wf` the `nu` inputs.
///
/// Every column of the whitened stack is scaled to unit norm and the target too (θ and the
/// errors are scaled back), so the path does not depend on the units of the candidates or of
/// the errors.
///
/// # Errors
/// Shapes that do not match `J` and the candidates, non-finite data or a stack that
/// overflows, settings out of range, no trial, no candidate excited by the training trials,
/// or none that lowers the validation error by the fraction `tol`.
pub fn select(
    j: &BlockToeplitz,
    names: &[String],
    train: &[SelectionTrial],
    validate: &[SelectionTrial],
    we: &Weight,
    wf: &Weight,
    settings: &Settings,
) -> Result<Selection> {
    let (ny, nu, n) = (j.ny(), j.nu(), j.n());
    we.check_fits("We", ny, n)?;
    wf.check_fits("Wf", nu, n)?;
    check_fraction("tol", settings.tol)?;
    check_fraction("rtol", settings.rtol)?;
    for (what, v) in [
        ("max_terms", settings.max_terms),
        ("patience", settings.patience),
    ] {
        if v == 0 {
            return Err(CoreError::invalid(what, "expected an integer >= 1, got 0"));
        }
    }
    check_trials("train", train, names, j)?;
    check_trials("validate", validate, names, j)?;
    let k = names.len();
    if k == 0 {
        return Err(CoreError::invalid(
            "candidates",
            "expected at least one column",
        ));
    }
    let mut tr = lift("train", j, k, train, we, (!wf.is_zero()).then_some(wf))?;
    let mut va = lift("validate", j, k, validate, we, None)?;
    check_lifted("train", &tr, names)?;
    check_lifted("validate", &va, names)?;
    let scale: Vec<f64> = (0..k).map(|c| norm(tr.col(c))).collect();
    let unexcited: Vec<usize> = (0..k).filter(|&c| scale[c] == 0.0).collect();
    if unexcited.len() == k {
        return Err(CoreError::invalid(
            "candidates",
            "none is excited by the training trials (all zero)",
        ));
    }
    let baseline = norm(&va.y);
    let sy = match norm(&tr.y) {
        v if v > 0.0 => v,
        _ => 1.0,
    };
    normalise(&mut tr, &mut va, &scale, sy);

    let mut path = Path::new(&tr, k);
    let ynorm = norm(&tr.y);
    let weak_ratio = 1.0 - (1.0 - settings.tol) * (1.0 - settings.tol);
    let max_steps = 2 * k;

    let mut steps: Vec<Step> = Vec::new();
    let mut was_dependent = vec![false; k];
    // the penalised validation error of a state: ln ve − |S|·ln(1 − tol), so that every
    // column must lower the validation error by the fraction tol to pay for itself
    let penalty = -(1.0 - settings.tol).ln();
    let score = |ve: f64, size: usize| ve.ln() + size as f64 * penalty;
    let (mut best, mut best_at) = (score(baseline / sy, 0), 0usize);
    let (mut best_set, mut best_theta) = (Vec::new(), Vec::new());
    let mut fit: Option<Fit> = None;
    let mut r = tr.y.clone();
    let mut stalls = 0usize;
    while path.active.len() < settings.max_terms && steps.len() < max_steps {
        let d = path.outside(fit.as_ref());
        let mut chosen = vec![false; k];
        for &c in &path.active {
            chosen[c] = true;
        }
        let dependent: Vec<bool> = (0..k)
            .map(|c| !chosen[c] && path.diag[c] > 0.0 && d[c] <= settings.rtol * path.diag[c])
            .collect();
        let newly: Vec<usize> = (0..k)
            .filter(|&c| dependent[c] && !was_dependent[c])
            .collect();
        was_dependent = dependent.clone();
        let rn = norm(&r);
        let eligible: Vec<usize> = (0..k)
            .filter(|&c| !chosen[c] && path.diag[c] > 0.0 && !dependent[c])
            .collect();
        if eligible.is_empty() || rn <= VANISHED * ynorm {
            break;
        }
        let (mut add, mut delta) = (eligible[0], -1.0);
        for &c in &eligible {
            let v = dot(tr.col(c), &r);
            let gain = v * v / d[c];
            if gain > delta {
                (add, delta) = (c, gain);
            }
        }
        let weak = delta < weak_ratio * rn * rn;
        path.add(add);
        let mut f = path.fit();
        let mut removed = Vec::new();
        while path.active.len() > 1 {
            let cost = path.removal_costs(&f);
            let last = path.active.len() - 1; // the column just added stays
            let (i, c) = cost[..last]
                .iter()
                .copied()
                .enumerate()
                .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            if c >= BACKWARD_RATIO * delta {
                break;
            }
            removed.push(path.active[i]);
            path.remove(i);
            f = path.fit();
        }
        r = tr.residual(&path.active, &f.theta);
        let ve = norm(&va.residual(&path.active, &f.theta));
        steps.push(Step {
            added: add,
            removed,
            dependent: newly,
            train_error: sy * norm(&r),
            validation_error: sy * ve,
            cond: f.fac.cond(),
        });
        let here = score(ve, path.active.len());
        let improved = here < best;
        if improved {
            best = here;
            best_at = steps.len();
            best_set = path.active.clone();
            best_theta = f.theta.clone();
        }
        fit = Some(f);
        stalls = if weak && !improved { stalls + 1 } else { 0 };
        if stalls >= settings.patience {
            break;
        }
    }
    if best_at == 0 {
        return Err(CoreError::invalid(
            "validate",
            format!(
                "no candidate lowers the validation error of the feedforward-free trials ({}) \
                 by more than the fraction tol = {} per column",
                g4(baseline),
                settings.tol
            ),
        ));
    }
    let theta = best_set
        .iter()
        .zip(&best_theta)
        .map(|(&c, &t)| t * sy / scale[c])
        .collect();
    Ok(Selection {
        steps,
        best: best_at,
        selected: best_set,
        theta,
        baseline,
        unexcited,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toeplitz::Method;

    const N: usize = 64;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn identity() -> BlockToeplitz {
        BlockToeplitz::new(vec![1.0], 1, 1, 1, N, 0, Method::Direct).unwrap()
    }

    /// A trial of candidates `[a, b, a + b + u/2, d1, d2, d3]` (J = I) whose error is `a + b`:
    /// the third is a proxy that fits better than either true column alone.
    fn trial(seed: &mut u64) -> SelectionTrial {
        let mut draw = || (0..N).map(|_| lcg(seed)).collect::<Vec<f64>>();
        let (a, b, u, d1, d2, d3) = (draw(), draw(), draw(), draw(), draw(), draw());
        let proxy: Vec<f64> = (0..N).map(|t| a[t] + b[t] + 0.5 * u[t]).collect();
        let e: Vec<f64> = (0..N).map(|t| a[t] + b[t]).collect();
        let psi = [a, b, proxy, d1, d2, d3].concat();
        SelectionTrial {
            psi,
            f: vec![0.0; N],
            e,
        }
    }

    fn settings() -> Settings {
        Settings {
            max_terms: 6,
            tol: 1e-2,
            patience: 2,
            rtol: 1e-8,
        }
    }

    fn run(
        train: &[SelectionTrial],
        validate: &[SelectionTrial],
        s: &Settings,
    ) -> Result<Selection> {
        let w = Weight::Scalar(1.0);
        let names: Vec<String> = (0..6).map(|c| format!("c{c}")).collect();
        select(
            &identity(),
            &names,
            train,
            validate,
            &w,
            &Weight::Scalar(0.0),
            s,
        )
    }

    /// Column `c` of every trial times `by`, the errors times `ey`.
    fn rescaled(trials: &[SelectionTrial], c: usize, by: f64, ey: f64) -> Vec<SelectionTrial> {
        trials
            .iter()
            .map(|t| {
                let mut t = t.clone();
                t.psi[c * N..(c + 1) * N].iter_mut().for_each(|v| *v *= by);
                t.e.iter_mut().for_each(|v| *v *= ey);
                t
            })
            .collect()
    }

    #[test]
    fn the_path_does_not_depend_on_units() {
        let mut seed = 11;
        let train = [trial(&mut seed), trial(&mut seed)];
        let validate = [trial(&mut seed)];
        let a = run(&train, &validate, &settings()).unwrap();
        for (by, ey) in [(1e150, 1e-100), (1e-150, 1e120)] {
            let b = run(
                &rescaled(&train, 0, by, ey),
                &rescaled(&validate, 0, by, ey),
                &settings(),
            )
            .unwrap();
            assert_eq!(a.selected, b.selected);
            let added = |s: &Selection| s.steps.iter().map(|t| t.added).collect::<Vec<_>>();
            assert_eq!(added(&a), added(&b));
            for (i, (&c, (x, y))) in a
                .selected
                .iter()
                .zip(a.theta.iter().zip(&b.theta))
                .enumerate()
            {
                let want = if c == 0 { x * ey / by } else { x * ey };
                assert!(
                    (y - want).abs() <= 1e-9 * want.abs(),
                    "θ[{i}]: {y} vs {want}"
                );
            }
            let rel = b.steps[0].train_error / (ey * a.steps[0].train_error);
            assert!((rel - 1.0).abs() < 1e-9, "{rel}");
        }
    }

    #[test]
    fn a_proxy_that_entered_first_leaves() {
        let mut seed = 7;
        let train = [trial(&mut seed), trial(&mut seed)];
        let validate = [trial(&mut seed)];
        let sel = run(&train, &validate, &settings()).unwrap();
        assert_eq!(
            sel.steps[0].added, 2,
            "the proxy enters first: {:?}",
            sel.steps
        );
        assert!(sel.steps[..sel.best].iter().any(|s| s.removed == vec![2]));
        let mut got = sel.selected.clone();
        got.sort_unstable();
        assert_eq!(got, vec![0, 1]);
        for v in &sel.theta {
            assert!((v - 1.0).abs() < 1e-10, "{:?}", sel.theta);
        }
        assert!(sel.steps[sel.best - 1].validation_error < 1e-10 * sel.baseline);
    }

    #[test]
    fn errors_name_the_culprit() {
        let mut seed = 3;
        let train = [trial(&mut seed)];
        let validate = [trial(&mut seed)];
        let e = run(&[], &validate, &settings()).unwrap_err();
        assert_eq!(e.to_string(), "train: expected at least one trial");
        let bad = Settings {
            tol: 1.0,
            ..settings()
        };
        let e = run(&train, &validate, &bad).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("tol: expected a finite value in [0, 1)"),
            "{e}"
        );
        let bad = Settings {
            patience: 0,
            ..settings()
        };
        assert!(run(&train, &validate, &bad)
            .unwrap_err()
            .to_string()
            .starts_with("patience:"));
        let zero = SelectionTrial {
            psi: vec![0.0; 6 * N],
            ..train[0].clone()
        };
        let e = run(&[zero], &validate, &settings()).unwrap_err();
        assert!(e.to_string().contains("none is excited"), "{e}");
        let flat = SelectionTrial {
            e: vec![0.0; N],
            ..validate[0].clone()
        };
        let e = run(&train, &[flat], &settings()).unwrap_err();
        assert!(
            e.to_string()
                .contains("no candidate lowers the validation error"),
            "{e}"
        );
        let mut nan = train[0].clone();
        nan.psi[N + 3] = f64::NAN;
        let e = run(&[nan], &validate, &settings()).unwrap_err();
        assert!(
            e.to_string()
                .contains(r#"column 1 ("c1"), channel 0, sample 3"#),
            "{e}"
        );
        let short = SelectionTrial {
            f: vec![0.0; N - 1],
            ..train[0].clone()
        };
        let e = run(&train, &[short], &settings()).unwrap_err();
        assert!(
            e.to_string().starts_with("validate[0].f: expected shape"),
            "{e}"
        );
    }

    #[test]
    fn an_overflowing_stack_is_an_error_naming_the_column() {
        let mut seed = 5;
        let train = rescaled(&[trial(&mut seed)], 3, 1e200, 1.0);
        let validate = [trial(&mut seed)];
        let names: Vec<String> = (0..6).map(|c| format!("c{c}")).collect();
        let w = Weight::Scalar(1e300);
        let e = select(
            &identity(),
            &names,
            &train,
            &validate,
            &w,
            &Weight::Scalar(0.0),
            &settings(),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains(r#"column 3 ("c3") overflows"#),
            "{e}"
        );
    }

    #[test]
    fn four_significant_digits() {
        assert_eq!(g4(20.63), "20.63");
        assert_eq!(g4(0.012345), "0.01235");
        assert_eq!(g4(1234.6), "1235");
        assert_eq!(g4(0.0), "0");
        assert_eq!(g4(2.5e-7), "2.500e-7");
    }
}
