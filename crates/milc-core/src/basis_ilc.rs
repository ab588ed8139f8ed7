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
//! `L` is formed only on request ([`BasisProblem::gains`]). How `A` is factored, and when it
//! counts as singular, is in [`crate::factor`]; the Gram products in [`crate::gram`].
//!
//! Equilibration: every column of Ψ is scaled by a power of two `2^-e_k` to a largest
//! magnitude in `[0.5, 1)`, and the three weights by one common power of two, before `JΨ`
//! and `A` are formed; the problem is solved in `φ = Sθ` (`S = diag(2^e_k)`) and θ scaled
//! back. Powers of two are exact, so a column given in other units (scaled by any factor
//! within float64) changes θ by exactly the inverse factor, to rounding, and nothing
//! overflows on the way: the weights may lie anywhere in float64 and the columns' scales
//! decades apart. A result that float64 cannot hold is an error naming its cause.

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par};

use crate::error::{check_finite, check_finite_vector, check_overflow, CoreError, Result};
use crate::factor::{dependent_groups, Factor, Stack, SINGULAR_COND};
use crate::gram::{
    binary_exponent, ldexp, max_abs, nonzero_runs, pow2, weighted_dot, weighted_gram,
    EXPONENT_BOUND,
};
use crate::parallel::threads_for_work;
use crate::prior::Prior;
use crate::toeplitz::BlockToeplitz;
use crate::weights::{Weight, Weights};

pub use crate::factor::{DEPENDENT_RTOL, FALLBACK_COND, GROUP_TOL};

/// How a basis update treats the directions of θ the trial does not excite: columns that are
/// identically zero on the task, and the near-null directions of `A` (V.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unexcited {
    /// Keep them: update θ only in the excited directions ([`BasisProblem::update_frozen`]).
    Freeze,
    /// A singular `A` is an error ([`CoreError::Singular`]); ill-conditioned ones are solved.
    Raise,
}

impl Unexcited {
    /// The names [`Unexcited::parse`] accepts.
    pub const NAMES: [&'static str; 2] = ["freeze", "raise"];

    /// Parse `"freeze"` or `"raise"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "freeze" => Ok(Unexcited::Freeze),
            "raise" => Ok(Unexcited::Raise),
            other => Err(CoreError::invalid(
                "unexcited",
                format!("expected one of {:?}, got {other:?}", Unexcited::NAMES),
            )),
        }
    }
}

/// What an update with [`Unexcited::Freeze`] keeps, for one basis and tolerance.
#[derive(Debug, Clone, PartialEq)]
pub struct Frozen {
    /// Columns identically zero on the task: their θ are kept exactly.
    pub zero: Vec<usize>,
    /// Groups of nearly dependent columns: the combinations of their θ in the near-null space
    /// of the scaled `A` are kept.
    pub dependent: Vec<Vec<usize>>,
    /// Eigen-indices (of the scaled `A`) that are updated.
    keep: Vec<usize>,
    ntheta: usize,
}

impl Frozen {
    fn none(ntheta: usize) -> Self {
        Frozen {
            zero: Vec::new(),
            dependent: Vec::new(),
            keep: (0..ntheta).collect(),
            ntheta,
        }
    }

    /// True when every direction is excited (the update is exactly (II.13)).
    pub fn is_empty(&self) -> bool {
        self.keep.len() == self.ntheta
    }

    /// The zero columns as groups of one, then the dependent groups.
    pub fn groups(&self) -> Vec<Vec<usize>> {
        if self.is_empty() {
            return Vec::new();
        }
        self.zero
            .iter()
            .map(|&k| vec![k])
            .chain(self.dependent.iter().cloned())
            .collect()
    }
}

/// Check a tolerance `rtol` of [`BasisProblem::frozen`] and [`BasisProblem::analyze`]: finite,
/// in `[0, 1)`.
pub fn check_rtol(rtol: f64) -> Result<()> {
    crate::error::check_fraction("rtol", rtol)
}

/// The learning law's data that do not depend on a basis: `J` and the weights.
#[derive(Debug, Clone)]
pub struct BasisIlc {
    j: BlockToeplitz,
    w: Weights,
    /// A prior `N(θ̄, Σ)` and its weight ([`BasisIlc::with_prior`]).
    prior: Option<(Prior, f64)>,
}

impl BasisIlc {
    /// `We` acts on the `ny` outputs, `Wf` and `WΔf` on the `nu` inputs.
    pub fn new(j: BlockToeplitz, we: Weight, wf: Weight, wdf: Weight) -> Result<Self> {
        let w = Weights::new(&j, we, wf, wdf)?;
        Ok(BasisIlc { j, w, prior: None })
    }

    /// Learn with a prior `N(θ̄, Σ)` weighted by `weight` (finite, `>= 0`): the cost of every
    /// update gains `weight·(θ − θ̄)ᵀΣ⁻¹(θ − θ̄)`, so `A` (V.1) gains `weight·Σ⁻¹` and the
    /// right-hand side `weight·Σ⁻¹θ̄`:
    ///
    /// ```text
    /// θ_{j+1} = (A + wΣ⁻¹)⁻¹[(JΨ)ᵀWe(JΨθ_j + e_j) + ΨᵀWΔfΨθ_j + wΣ⁻¹θ̄]
    /// ```
    ///
    /// Directions a task does not excite are then held at the prior (its conditional mean
    /// given the excited ones), not left undetermined. The prior's names must be the basis'
    /// column names (in any order), checked by [`prepare`](Self::prepare).
    pub fn with_prior(mut self, prior: Prior, weight: f64) -> Result<Self> {
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(CoreError::invalid(
                "prior_weight",
                format!("expected a finite value >= 0, got {weight}"),
            ));
        }
        self.prior = Some((prior, weight));
        Ok(self)
    }

    /// The prior and its weight, if any.
    pub fn prior(&self) -> Option<(&Prior, f64)> {
        self.prior.as_ref().map(|(p, w)| (p, *w))
    }

    /// The model `J`.
    pub fn operator(&self) -> &BlockToeplitz {
        &self.j
    }

    /// The weights.
    pub fn weights(&self) -> &Weights {
        &self.w
    }

    /// Compute `JΨ`, `A`, `Q`'s numerator and the factorisation for a basis `psi` of named
    /// columns given one after another (`names.len()·nu·n` values, column `k` at
    /// `psi[k·nu·n ..]`, channel-major inside). Reuse the result while `J` and `Ψ` are
    /// unchanged: updates then cost `O(nθ·(ny·n + nθ²))`.
    ///
    /// A singular `A` is not an error here (the analysis still works); [`BasisProblem::update`]
    /// and [`BasisProblem::gains`] report it.
    pub fn prepare(&self, psi: Vec<f64>, names: Vec<String>) -> Result<BasisProblem> {
        let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
        let cn = nu * n;
        let ntheta = names.len();
        if ntheta == 0 || psi.len() != ntheta * cn {
            return Err(CoreError::shape(
                "psi",
                format!("ntheta >= 1 columns of nu·n = {cn} values"),
                format!("{} values for ntheta = {ntheta}", psi.len()),
            ));
        }
        check_columns("psi", &psi, n, nu, &names)?;
        let positions = match &self.prior {
            Some((pr, _)) => Some(pr.positions(&names)?),
            None => None,
        };
        let (runs, _) = nonzero_runs(&psi, n);
        // equilibrate the columns: ψ̃_k = 2^-e_k ψ_k with max|ψ̃_k| in [0.5, 1) (exact)
        let exps: Vec<i32> = psi
            .chunks_exact(cn)
            .map(|c| binary_exponent(max_abs(c)))
            .collect();
        let mut psi = psi;
        for (col, &e) in psi.chunks_exact_mut(cn).zip(&exps) {
            if e != 0 {
                let f = pow2(-e);
                col.iter_mut().for_each(|v| *v *= f);
            }
        }
        // psi's length and finiteness are checked above
        let jpsi =
            self.j
                .apply_columns_with_runs(&psi, ntheta, threads_for_work(ntheta * ny * n), &runs);
        check_overflow("J·Ψ (columns scaled to max 1)", &jpsi, n)?;
        // and the weights, by one power of two: the largest of We·max|JΨ̃|² and Wf + WΔf
        // (max|Ψ̃| < 1) near 1, so that A's entries are O(n) whatever the weights' scale
        let we0 = self.w.we.max_value();
        let wfdf0 = self.w.wf.max_value().max(self.w.wdf.max_value());
        let jmax = max_abs(&jpsi);
        let mut p = i32::MIN;
        if we0 > 0.0 && jmax > 0.0 {
            p = p.max(binary_exponent(we0) + 2 * binary_exponent(jmax));
        }
        if wfdf0 > 0.0 {
            p = p.max(binary_exponent(wfdf0));
        }
        let p = if p == i32::MIN {
            0
        } else {
            p.clamp(-EXPONENT_BOUND, EXPONENT_BOUND)
        };
        let inv = pow2(-p);
        let we = self.w.we.scaled(inv);
        let wdf = self.w.wdf.scaled(inv);
        let wfdf = self.w.wf.scaled(inv).sum(&wdf, nu, n);
        let g_e = weighted_gram(&jpsi, &jpsi, ny * n, n, &we, None);
        let g_f = weighted_gram(&psi, &psi, cn, n, &wfdf, Some(&runs));
        let g_df = weighted_gram(&psi, &psi, cn, n, &wdf, Some(&runs));
        let prior = match (&self.prior, positions) {
            (Some((pr, w)), Some(pos)) => Some(PriorTerm::new(pr, *w, &pos, &exps, p)?),
            _ => None,
        };
        let a = Mat::from_fn(ntheta, ntheta, |i, j| {
            let (x, y) = (g_e[(i, j)] + g_f[(i, j)], g_e[(j, i)] + g_f[(j, i)]);
            0.5 * (x + y) + prior.as_ref().map_or(0.0, |t| t.precision[(i, j)])
        });
        let bq = Mat::from_fn(ntheta, ntheta, |i, j| {
            0.5 * (g_e[(i, j)] + g_e[(j, i)] + g_df[(i, j)] + g_df[(j, i)])
        });
        let unit = Weight::Scalar(1.0);
        let mut parts = vec![(&jpsi[..], ny * n, &we), (&psi[..], cn, &wfdf)];
        if let Some(t) = &prior {
            parts.push((&t.root[..], ntheta, &unit));
        }
        let fac = Factor::new(&a, &Stack { parts, n });
        Ok(BasisProblem {
            ny,
            nu,
            n,
            names,
            psi,
            runs,
            jpsi,
            we,
            exps,
            weight_exp: p,
            a,
            bq,
            fac,
            prior,
        })
    }
}

/// The prior's term of one basis problem, in its equilibrated variables `φ = Sθ` and with
/// the weights' common scale `2^-p` (so that it adds to the equilibrated `A` directly).
#[derive(Debug)]
struct PriorTerm {
    /// `w·2^-p S⁻¹Σ⁻¹S⁻¹`, in the basis' column order.
    precision: Mat<f64>,
    /// Its root `√(w·2^-p)·L⁻¹S⁻¹` (column-major `nθ × nθ`, `Σ = LLᵀ`), for the stack of
    /// the ill-conditioned fallback.
    root: Vec<f64>,
    /// `w·2^-p S⁻¹Σ⁻¹θ̄`: the prior's part of the right-hand side.
    rhs: Vec<f64>,
    /// `φ̄ = Sθ̄`.
    mean: Vec<f64>,
    /// `w > 0`.
    active: bool,
}

impl PriorTerm {
    /// `pos[i]`: the prior's index of basis column `i`; `exps` the column exponents and `p`
    /// the weights' exponent of the problem.
    fn new(pr: &Prior, w: f64, pos: &[usize], exps: &[i32], p: i32) -> Result<Self> {
        let k = pos.len();
        let prec = pr.precision();
        let root = pr.inverse_root();
        let mean = pr.mean();
        let precision = Mat::from_fn(k, k, |i, j| {
            ldexp(w * prec[(pos[i], pos[j])], -p - exps[i] - exps[j])
        });
        // √(w·2^-p) = √w·2^-(p/2) (exact halves; an odd p leaves a factor 2^∓½)
        let half = match p % 2 {
            1 => std::f64::consts::FRAC_1_SQRT_2,
            -1 => std::f64::consts::SQRT_2,
            _ => 1.0,
        };
        let c = ldexp(w.sqrt(), -(p / 2)) * half;
        let mut rt = Vec::with_capacity(k * k);
        for (i, &e) in exps.iter().enumerate() {
            rt.extend((0..k).map(|r| c * ldexp(root[(r, pos[i])], -e)));
        }
        let rhs: Vec<f64> = (0..k)
            .map(|i| {
                let v: f64 = (0..k).map(|j| prec[(pos[i], pos[j])] * mean[pos[j]]).sum();
                ldexp(w * v, -p - exps[i])
            })
            .collect();
        let phi: Vec<f64> = (0..k).map(|i| ldexp(mean[pos[i]], exps[i])).collect();
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let pm: Vec<f64> = (0..k * k).map(|q| precision[(q / k, q % k)]).collect();
        if !(finite(&pm) && finite(&rt) && finite(&rhs) && finite(&phi)) {
            return Err(CoreError::invalid(
                "prior",
                "its precision prior_weight·Σ⁻¹ (or its mean) is beyond float64 in the units                  of this basis' columns: check the units of the prior against the basis",
            ));
        }
        Ok(PriorTerm {
            precision,
            root: rt,
            rhs,
            mean: phi,
            active: w > 0.0,
        })
    }
}

/// `v·2^-q` with max|v·2^-q| in `[0.5, 1)`, and `q`.
fn normalised(v: &[f64]) -> (Vec<f64>, i32) {
    let q = binary_exponent(max_abs(v));
    let f = pow2(-q);
    (v.iter().map(|x| x * f).collect(), q)
}

/// Check that `ntheta` lifted basis columns (`nu` channels of `n` samples each, one after
/// another) are finite; the error names the column (index and name), channel and sample.
pub fn check_columns(what: &str, psi: &[f64], n: usize, nu: usize, names: &[String]) -> Result<()> {
    let cn = nu * n;
    match psi.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(pos) => {
            let (k, r) = (pos / cn, pos % cn);
            Err(CoreError::NonFinite {
                what: what.into(),
                at: crate::error::At::Column {
                    column: k,
                    name: names.get(k).cloned(),
                    channel: r / n,
                    sample: r % n,
                },
                value: psi[pos],
            })
        }
    }
}

/// A basis-ILC problem for one basis Ψ: cached `JΨ`, `A` and its factorisation.
#[derive(Debug)]
pub struct BasisProblem {
    ny: usize,
    nu: usize,
    n: usize,
    names: Vec<String>,
    psi: Vec<f64>,
    /// Nonzero `(column, channel)` runs of `psi` (see [`nonzero_runs`]).
    runs: Vec<bool>,
    /// `JΨ̃`: J times the equilibrated columns.
    jpsi: Vec<f64>,
    /// `We·2^-weight_exp`.
    we: Weight,
    /// Column exponents: `ψ̃_k = 2^-e_k ψ_k`, `θ_k = 2^-e_k φ_k`.
    exps: Vec<i32>,
    /// The weights' common exponent: every weight is divided by `2^weight_exp`.
    weight_exp: i32,
    /// `A` of the equilibrated problem, `2^-weight_exp S⁻¹ A S⁻¹`, and `Q`'s numerator likewise.
    a: Mat<f64>,
    bq: Mat<f64>,
    fac: Factor,
    /// The prior's term ([`BasisIlc::with_prior`]), if any.
    prior: Option<PriorTerm>,
}

/// The result of [`BasisProblem::analyze`] (IV.6)–(IV.12), (V.1).
#[derive(Debug, Clone)]
pub struct Analysis {
    /// The groups of columns whose directions an update with [`Unexcited::Freeze`] keeps
    /// (columns identically zero on the task, each alone, then nearly dependent groups); empty
    /// for [`Unexcited::Raise`]. The convergence figures then describe the excited rest.
    pub frozen: Vec<Vec<usize>>,
    /// `Q − L·J0·Ψ`, row-major `nθ × nθ` (IV.6), in the units of θ.
    pub convergence_matrix: Vec<f64>,
    /// `σ̄(Q − L·J0·Ψ)` (IV.9) in the `A`-norm `‖θ‖²_A = θᵀAθ = ‖JΨθ‖²_We + ‖Ψθ‖²_(Wf+WΔf)`:
    /// the weighted size of the output and feedforward that θ produces. It does not depend on
    /// the units (or any reparametrisation) of θ, unlike a plain 2-norm of raw θ, which mixes
    /// kg, N·s/m and N·m/rad³; `< 1` proves monotonic convergence of θ in that norm.
    pub convergence_norm: f64,
    /// `ρ(Q − L·J0·Ψ)`.
    pub spectral_radius: f64,
    /// Monotonic convergence of θ in the `A`-norm: `σ̄ < 1` (IV.9)–(IV.10).
    pub converges: bool,
    /// `A ≻ 0` (IV.11): the scaled condition number is below [`SINGULAR_COND`].
    pub positive_definite: bool,
    /// Singular values of the equilibrated `A_s = D A D` (unit diagonal), descending (V.1):
    /// they do not depend on the units of the columns or the scale of the weights.
    pub singular_values: Vec<f64>,
    /// `σ_max(A)/σ_min(A)` of `A` in the units given (unscaled, the figure of the paper's
    /// Table V.1); `+∞` when `A` is singular or the figure is beyond float64.
    pub cond: f64,
    /// Condition number of the equilibrated `A_s` (`singular_values[0] / singular_values[-1]`):
    /// invariant to the columns' units.
    pub scaled_cond: f64,
    /// Numerical rank of `A` (after column scaling).
    pub rank: usize,
    /// Groups of nearly dependent columns (indices).
    pub dependent: Vec<Vec<usize>>,
    /// `e∞` (IV.12), lifted `ny·n`, when `S·r` was given and `I − Q + L·J0·Ψ` is invertible.
    pub e_inf: Option<Vec<f64>>,
    /// `θ∞` for the same case (with a prior, the fixed point of the affine law).
    pub theta_inf: Option<Vec<f64>>,
    /// `"cholesky"` or `"qr-svd"`: how `A` was factored.
    pub method: &'static str,
}

impl BasisProblem {
    /// Number of basis columns `nθ`.
    pub fn ntheta(&self) -> usize {
        self.names.len()
    }
    /// Number of output channels of `J`.
    pub fn ny(&self) -> usize {
        self.ny
    }
    /// Number of input channels (rows of Ψ).
    pub fn nu(&self) -> usize {
        self.nu
    }
    /// Trial length in samples.
    pub fn n(&self) -> usize {
        self.n
    }
    /// The column names, in θ order.
    pub fn names(&self) -> &[String] {
        &self.names
    }
    /// `A` (V.1) of the equilibrated problem, row-major: `2^-p S⁻¹ A S⁻¹` with `S` the
    /// [`column_exponents`](Self::column_exponents) and `p` the
    /// [`weight_exponent`](Self::weight_exponent). Its entries are O(n) whatever the units.
    pub fn equilibrated_a(&self) -> Vec<f64> {
        row_major(self.a.as_ref())
    }
    /// `e_k` of the column scaling `S = diag(2^e_k)`: the equilibrated variables are
    /// `φ = Sθ`, the equilibrated columns `Ψ S⁻¹`.
    pub fn column_exponents(&self) -> &[i32] {
        &self.exps
    }
    /// `p`: every weight of the equilibrated problem is the given one times `2^-p`.
    pub fn weight_exponent(&self) -> i32 {
        self.weight_exp
    }
    /// `"cholesky"` or `"qr-svd"`.
    pub fn method(&self) -> &'static str {
        self.fac.method
    }

    /// Columns whose every channel is identically zero on this task.
    pub fn zero_columns(&self) -> Vec<usize> {
        (0..self.ntheta())
            .filter(|&k| !self.runs[k * self.nu..(k + 1) * self.nu].iter().any(|&r| r))
            .collect()
    }

    /// What an update with [`Unexcited::Freeze`] keeps at tolerance `rtol` (the eigenvalue
    /// ratio `λ/λ_max` of the scaled `A` at or below which a direction is not excited, as in
    /// [`Analysis::dependent`]).
    pub fn frozen(&self, rtol: f64) -> Result<Frozen> {
        check_rtol(rtol)?;
        Ok(self.frozen_set(rtol))
    }

    fn frozen_set(&self, rtol: f64) -> Frozen {
        let k = self.ntheta();
        // a prior of positive weight determines the θ of a zero column (its conditional mean)
        let zero = if self.prior_active() {
            Vec::new()
        } else {
            self.zero_columns()
        };
        let cut = self.fac.lmax() * rtol;
        let lam = &self.fac.lam;
        let keep: Vec<usize> = (0..k).filter(|&q| lam[q] > cut && lam[q] > 0.0).collect();
        if keep.len() == k {
            return Frozen::none(k);
        }
        let dependent = dependent_groups(self.fac.v.as_ref(), lam, cut)
            .into_iter()
            .filter(|g| !g.iter().all(|c| zero.contains(c)))
            .collect();
        Frozen {
            zero,
            dependent,
            keep,
            ntheta: k,
        }
    }

    fn prior_active(&self) -> bool {
        self.prior.as_ref().is_some_and(|t| t.active)
    }

    /// The prior's part of the right-hand side (equilibrated), zero without a prior.
    fn prior_rhs(&self, i: usize) -> f64 {
        self.prior.as_ref().map_or(0.0, |t| t.rhs[i])
    }

    /// True when the law learns with a prior ([`BasisIlc::with_prior`]).
    pub fn has_prior(&self) -> bool {
        self.prior.is_some()
    }

    /// The warning text for what `frozen` keeps (names, causes and what it means).
    pub fn frozen_message(&self, frozen: &Frozen) -> String {
        let mut parts = Vec::new();
        if !frozen.zero.is_empty() {
            parts.push(format!(
                "columns {} are identically zero on this task: their θ are kept",
                self.quoted(&frozen.zero)
            ));
        }
        if !frozen.dependent.is_empty() {
            let gs: Vec<String> = frozen.dependent.iter().map(|g| self.quoted(g)).collect();
            parts.push(format!(
                "the task does not excite the columns of each group [{}] independently: the \
                 combinations of their θ it cannot see are kept",
                gs.join(", ")
            ));
        }
        format!(
            "basis ILC updates θ only in the directions this task excites ({} of {}): {}",
            frozen.keep.len(),
            self.ntheta(),
            parts.join("; ")
        )
    }

    /// `δφ = P r` with `P = D V_keep Λ_keep⁻¹ V_keepᵀ D`, the inverse of the equilibrated
    /// `A` on the excited directions (zero on the frozen ones; exactly zero on the zero
    /// columns), in the equilibrated variables φ.
    fn restricted_step(&self, r: &[f64], fz: &Frozen) -> Vec<f64> {
        let (d, v, lam) = (&self.fac.d, &self.fac.v, &self.fac.lam);
        let k = self.ntheta();
        let dr: Vec<f64> = (0..k).map(|i| d[i] * r[i]).collect();
        let mut out = vec![0.0; k];
        for &q in &fz.keep {
            let y = (0..k).map(|i| v[(i, q)] * dr[i]).sum::<f64>() / lam[q];
            for i in 0..k {
                out[i] += d[i] * v[(i, q)] * y;
            }
        }
        fz.zero.iter().for_each(|&i| out[i] = 0.0);
        out
    }

    /// The update with unexcited directions kept: θ_{j+1} = θ_j + P(b_j − Aθ_j), with
    /// b_j = (JΨ)ᵀWe(JΨθ_j + e_j) + ΨᵀWΔfΨθ_j (so that P = A⁻¹ gives (II.13)) and `P` the
    /// inverse of `A` on the directions the task excites (see [`BasisProblem::frozen`]).
    ///
    /// It minimises the cost (II.4) over the θ that differ from θ_j only in excited
    /// directions: with φ = D⁻¹θ, A_s = D A D = V Λ Vᵀ and θ = θ_j + D V_keep δ, the cost is
    /// ½δᵀΛ_keep δ − δᵀV_keepᵀD(b_j − Aθ_j) + const, minimal at δ = Λ_keep⁻¹V_keepᵀD(b_j − Aθ_j).
    /// The components of φ along the frozen eigenvectors, and the θ of zero columns, keep
    /// their values exactly. With every direction excited this is exactly [`update`](Self::update).
    pub fn update_frozen(&self, theta: &[f64], e: &[f64], rtol: f64) -> Result<Vec<f64>> {
        check_rtol(rtol)?;
        let fz = self.frozen_set(rtol);
        if fz.is_empty() {
            return self.update(theta, e);
        }
        self.check_theta(theta)?;
        self.check_output("e", e)?;
        let k = self.ntheta();
        let phi = self.equilibrated_theta(theta)?;
        // b − Aθ = (JΨ)ᵀWe e + (bq − A) θ, the two parts solved apart (e scaled to max 1)
        let (eh, q) = normalised(e);
        let g = weighted_dot(&self.jpsi, &eh, self.n, &self.we);
        let r: Vec<f64> = (0..k)
            .map(|i| {
                (0..k)
                    .map(|l| (self.bq[(i, l)] - self.a[(i, l)]) * phi[l])
                    .sum::<f64>()
                    + self.prior_rhs(i)
            })
            .collect();
        let from_theta = self.restricted_step(&r, &fz);
        let from_e = self.restricted_step(&g, &fz);
        let next: Vec<f64> = (0..k)
            .map(|i| phi[i] + from_theta[i] + ldexp(from_e[i], q))
            .collect();
        self.theta_of(next, e)
    }

    /// `φ = Sθ`, the equilibrated variables; an error when `Ψθ` overflows float64.
    fn equilibrated_theta(&self, theta: &[f64]) -> Result<Vec<f64>> {
        let phi: Vec<f64> = theta
            .iter()
            .zip(&self.exps)
            .map(|(&t, &e)| ldexp(t, e))
            .collect();
        match phi.iter().position(|v| !v.is_finite()) {
            None => Ok(phi),
            Some(i) => Err(CoreError::invalid(
                "theta",
                format!(
                    "θ[{i}] ({:?}) = {:e} times its column (max |ψ| near 2^{}) overflows \
                 float64: the feedforward Ψθ cannot be represented",
                    self.names[i], theta[i], self.exps[i]
                ),
            )),
        }
    }

    /// `θ = S⁻¹φ` of an update computed from `e`; an error naming the index when float64
    /// cannot hold it.
    fn theta_of(&self, phi: Vec<f64>, e: &[f64]) -> Result<Vec<f64>> {
        let theta: Vec<f64> = phi
            .iter()
            .zip(&self.exps)
            .map(|(&p, &x)| ldexp(p, -x))
            .collect();
        match theta.iter().position(|v| !v.is_finite()) {
            None => Ok(theta),
            Some(i) => Err(CoreError::invalid(
                "e",
                format!(
                    "the updated θ[{i}] ({:?}) overflows float64: the error (max |e| = {:e}) asks \
                 for a feedforward the weights and units cannot represent; check the units of \
                 e and of that column",
                    self.names[i],
                    max_abs(e)
                ),
            )),
        }
    }

    fn quoted(&self, idx: &[usize]) -> String {
        let names: Vec<String> = idx
            .iter()
            .map(|&k| format!("{:?}", self.names[k]))
            .collect();
        format!("[{}]", names.join(", "))
    }

    /// The singular-`A` error: which columns are identically zero on this task and which
    /// are nearly dependent, each with the remedy that applies to it.
    fn singular_error(&self) -> CoreError {
        let groups = dependent_groups(
            self.fac.v.as_ref(),
            &self.fac.lam,
            self.fac.lmax() / SINGULAR_COND,
        );
        let zero = self.zero_columns();
        let (zero_groups, dep_groups): (Vec<_>, Vec<_>) = groups
            .iter()
            .cloned()
            .partition(|g| g.iter().all(|k| zero.contains(k)));
        let mut causes = Vec::new();
        if !zero_groups.is_empty() {
            let cols: Vec<usize> = zero_groups.iter().flatten().copied().collect();
            causes.push(format!(
                "columns {} are identically zero on this task, so no trial of it can learn \
                 them (a larger Wf does not help): drop them, or learn them on a task that \
                 moves what they describe",
                self.quoted(&cols)
            ));
        }
        if !dep_groups.is_empty() {
            let gs: Vec<String> = dep_groups.iter().map(|g| self.quoted(g)).collect();
            causes.push(format!(
                "the columns of each group [{}] are nearly linearly dependent on this task: \
                 add Wf > 0 (it picks the smallest θ), change the reference so that it \
                 excites them independently, or drop one column of each group",
                gs.join(", ")
            ));
        }
        CoreError::Singular {
            message: format!(
                "A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ (V.1) is singular (scaled condition number {:.3e} \
                 >= {SINGULAR_COND:.0e}, rank {} of {}): {}",
                self.fac.cond(),
                self.fac.rank(),
                self.ntheta(),
                causes.join("; ")
            ),
            groups,
        }
    }

    fn check_theta(&self, theta: &[f64]) -> Result<()> {
        if theta.len() != self.ntheta() {
            return Err(CoreError::shape(
                "theta",
                format!("({},)", self.ntheta()),
                format!("({},)", theta.len()),
            ));
        }
        check_finite_vector("theta", theta, Some(&self.names))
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
        check_finite(what, e, self.n)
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
        let phi = self.equilibrated_theta(theta)?;
        let (eh, q) = normalised(e);
        let g = weighted_dot(&self.jpsi, &eh, self.n, &self.we);
        let k = self.ntheta();
        // two right-hand sides: the error's part (e scaled to max 1) and θ's
        let mut rhs = Mat::from_fn(k, 2, |i, c| {
            if c == 0 {
                g[i]
            } else {
                (0..k).map(|l| self.bq[(i, l)] * phi[l]).sum::<f64>() + self.prior_rhs(i)
            }
        });
        self.fac.solve(rhs.as_mut());
        let next = (0..k)
            .map(|i| rhs[(i, 1)] + ldexp(rhs[(i, 0)], q))
            .collect();
        self.theta_of(next, e)
    }

    fn inverse(&self) -> Mat<f64> {
        let mut inv = Mat::<f64>::identity(self.ntheta(), self.ntheta());
        self.fac.solve(inv.as_mut());
        inv
    }

    /// `(Q, L)` of (II.14): `Q` row-major `nθ×nθ`, `L` row-major `nθ × ny·n` (lifted order),
    /// in the units of θ: `Q = S⁻¹Q̃S`, `L = S⁻¹L̃` from the equilibrated problem's `Q̃`, `L̃`
    /// (an error when an entry overflows float64).
    pub fn gains(&self) -> Result<(Vec<f64>, Vec<f64>)> {
        if self.fac.is_singular() {
            return Err(self.singular_error());
        }
        let mut q = self.bq.clone();
        self.fac.solve(q.as_mut());
        let inv = self.inverse();
        let rows = self.ny * self.n;
        let k = self.ntheta();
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
            let e = self.exps[c];
            l.extend(lt.col(c).iter().map(|&v| ldexp(v, -e)));
        }
        let q = self.in_theta_units(q.as_ref());
        let bad = q
            .iter()
            .position(|v| !v.is_finite())
            .map(|p| ("Q", p / k, p % k));
        let bad = bad.or_else(|| {
            l.iter()
                .position(|v| !v.is_finite())
                .map(|p| ("L", p / rows, p % rows))
        });
        if let Some((what, i, j)) = bad {
            return Err(self.units_overflow(what, i, j));
        }
        Ok((q, l))
    }

    /// `S⁻¹ M S` row-major: a map of the equilibrated variables φ as a map of θ.
    fn in_theta_units(&self, m: MatRef<'_, f64>) -> Vec<f64> {
        let k = self.ntheta();
        let mut out = Vec::with_capacity(k * k);
        for i in 0..k {
            for j in 0..k {
                out.push(ldexp(m[(i, j)], self.exps[j] - self.exps[i]));
            }
        }
        out
    }

    /// The error for a matrix in θ's units that float64 cannot hold.
    fn units_overflow(&self, what: &str, i: usize, j: usize) -> CoreError {
        let col = if what == "L" {
            format!("sample {j} of the lifted error")
        } else {
            format!("column {j} ({:?})", self.names[j])
        };
        CoreError::invalid(
            what,
            format!(
                "entry ({i}, {j}) overflows float64 in the units of θ: column {i} ({:?}) \
             and {col} differ in scale by more than float64 holds (2^{} apart); express the \
             columns in units closer to each other",
                self.names[i],
                (self.exps[i] - if what == "L" { 0 } else { self.exps[j] }).abs()
            ),
        )
    }

    /// `σ_max(A)/σ_min(A)` of the unscaled `A = 2^p S Ã S` (the scale `2^p` cancels), as
    /// `‖A‖₂‖A⁻¹‖₂` with `A⁻¹ = 2^-p S⁻¹ Ã⁻¹ S⁻¹` from the factor: the largest singular
    /// values of the two graded matrices (each scaled by a power of two to max 1) are
    /// accurate where σ_min of `A` itself is not. `+∞` when `A` is singular or the figure is
    /// beyond float64.
    fn unscaled_cond(&self) -> f64 {
        if self.fac.is_singular() {
            return f64::INFINITY;
        }
        let k = self.ntheta();
        let top = self.exps.iter().copied().max().unwrap_or(0);
        let bot = self.exps.iter().copied().min().unwrap_or(0);
        let x = &self.exps;
        let m = Mat::from_fn(k, k, |i, j| ldexp(self.a[(i, j)], x[i] + x[j] - 2 * top));
        let inv = self.inverse();
        let mi = Mat::from_fn(k, k, |i, j| ldexp(inv[(i, j)], 2 * bot - x[i] - x[j]));
        let largest = |m: &Mat<f64>| {
            m.singular_values()
                .ok()
                .and_then(|s| s.first().copied())
                .unwrap_or(f64::NAN)
        };
        let c = ldexp(largest(&m) * largest(&mi), 2 * (top - bot));
        if c.is_finite() {
            c
        } else {
            f64::INFINITY
        }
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
        unexcited: Unexcited,
    ) -> Result<Analysis> {
        check_rtol(rtol)?;
        let k = self.ntheta();
        let fz = match unexcited {
            Unexcited::Freeze => self.frozen_set(rtol),
            Unexcited::Raise => Frozen::none(k),
        };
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
                    threads_for_work(k * self.ny * self.n),
                    &self.runs,
                );
                check_overflow("true_J·Ψ (columns scaled to max 1)", &owned, self.n)?;
                &owned
            }
            None => &self.jpsi,
        };
        if let Some(sr) = sr {
            self.check_output("sr", sr)?;
        }
        // everything below is in the equilibrated variables φ = Sθ (T_φ = S T S⁻¹)
        let c = weighted_gram(&self.jpsi, j0psi, self.ny * self.n, self.n, &self.we, None);
        // (IV.6): T = A⁻¹(bq − C0) = Q − L·J0·Ψ; with frozen directions the restricted law
        // θ_{j+1} = θ_j + P(b_j − Aθ_j) gives T = I + P(bq − C0 − A) (see `update_frozen`)
        let t = if fz.is_empty() {
            let mut t = Mat::from_fn(k, k, |i, j| self.bq[(i, j)] - c[(i, j)]);
            self.fac.solve(t.as_mut());
            t
        } else {
            let mut t = Mat::<f64>::identity(k, k);
            for j in 0..k {
                let col: Vec<f64> = (0..k)
                    .map(|i| self.bq[(i, j)] - c[(i, j)] - self.a[(i, j)])
                    .collect();
                for (i, dv) in self.restricted_step(&col, &fz).into_iter().enumerate() {
                    t[(i, j)] += dv;
                }
            }
            t
        };
        // σ̄ in the A-norm ‖θ‖²_A = θᵀAθ = ‖JΨθ‖²_We + ‖Ψθ‖²_(Wf+WΔf): the weighted size of
        // what θ does, invariant to the units and any reparametrisation of θ (raw θ mixes kg,
        // N·m/rad³, …, and a plain 2-norm there says nothing). With A_s = D A D = V Λ Vᵀ,
        // A = RᵀR for R = Λ^½ Vᵀ D⁻¹, and σ̄_A(T) = σ̄(R T R⁻¹) = σ̄(Λ^½ Vᵀ T_s V Λ^-½) with
        // T_s = D⁻¹ T D. Directions with λ below 1e-14·λ_max (a singular A) are left out, and
        // the frozen ones: T acts as the identity on them, and the figures are those of the
        // excited block, which they do not feed (T is block-triangular in the eigenbasis).
        let d = &self.fac.d;
        let ts = Mat::from_fn(k, k, |i, j| t[(i, j)] * d[j] / d[i]);
        let v = &self.fac.v;
        let lam = &self.fac.lam;
        let lcut = self.fac.lmax() * 1e-14;
        let keep: Vec<usize> = if fz.is_empty() {
            (0..lam.len()).filter(|&q| lam[q] > lcut).collect()
        } else {
            fz.keep.clone()
        };
        let vt_ts_v = v.transpose() * &ts * v;
        let block = Mat::from_fn(keep.len(), keep.len(), |a, b| vt_ts_v[(keep[a], keep[b])]);
        let weighted = Mat::from_fn(keep.len(), keep.len(), |a, b| {
            let (p, q) = (keep[a], keep[b]);
            vt_ts_v[(p, q)] * (lam[p] / lam[q]).sqrt()
        });
        let convergence_norm = weighted
            .singular_values()
            .ok()
            .and_then(|s| s.first().copied())
            .unwrap_or(f64::NAN);
        let radius_of = |m: &Mat<f64>| {
            m.eigenvalues()
                .map(|ev| ev.iter().map(|z| z.norm()).fold(0.0, f64::max))
                .unwrap_or(f64::NAN)
        };
        let spectral_radius = if fz.is_empty() {
            radius_of(&t)
        } else {
            radius_of(&block)
        };
        // the equilibrated A_s = D A D (unit diagonal) has the eigenvalues of the factor
        let singular_values: Vec<f64> = self.fac.lam.iter().rev().map(|&l| l.max(0.0)).collect();
        let cond = self.unscaled_cond();
        let dependent =
            dependent_groups(self.fac.v.as_ref(), &self.fac.lam, self.fac.lmax() * rtol);
        let (mut e_inf, mut theta_inf) = (None, None);
        if let Some(sr) = sr {
            // linear in S·r: solved for S·r scaled to max 1, scaled back at the end
            let (srh, q) = normalised(sr);
            // the prior's constant part, in the frame of S·r scaled by 2^-q
            let g: Vec<f64> = weighted_dot(&self.jpsi, &srh, self.n, &self.we)
                .into_iter()
                .enumerate()
                .map(|(i, v)| v + ldexp(self.prior_rhs(i), -q))
                .collect();
            let ph: Vec<f64> = if fz.is_empty() {
                let mut ls = Mat::from_fn(k, 1, |i, _| g[i]);
                self.fac.solve(ls.as_mut());
                let m = Mat::from_fn(k, k, |i, j| f64::from(u8::from(i == j)) - t[(i, j)]);
                let th = m.full_piv_lu().solve(ls.as_ref());
                (0..k).map(|i| th[(i, 0)]).collect()
            } else {
                // the frozen directions stay where θ0 put them (θ0 = θ̄ with a prior, else 0);
                // with φ = φ0 + D V_keep z the excited ones solve (I − T11) z =
                // Λ⁻¹ V_keepᵀ D (g + (bq − C0 − A)φ0) in the eigenbasis
                let nk = keep.len();
                let phi0: Vec<f64> = match &self.prior {
                    Some(t) => t.mean.iter().map(|&m| ldexp(m, -q)).collect(),
                    None => vec![0.0; k],
                };
                let res: Vec<f64> = (0..k)
                    .map(|i| {
                        g[i] + (0..k)
                            .map(|l| (self.bq[(i, l)] - c[(i, l)] - self.a[(i, l)]) * phi0[l])
                            .sum::<f64>()
                    })
                    .collect();
                let h = Mat::from_fn(nk, 1, |a, _| {
                    let q = keep[a];
                    (0..k).map(|i| v[(i, q)] * d[i] * res[i]).sum::<f64>() / lam[q]
                });
                let m = Mat::from_fn(nk, nk, |a, b| f64::from(u8::from(a == b)) - block[(a, b)]);
                let z = m.full_piv_lu().solve(h.as_ref());
                let mut th: Vec<f64> = (0..k)
                    .map(|i| {
                        phi0[i] + d[i] * (0..nk).map(|a| v[(i, keep[a])] * z[(a, 0)]).sum::<f64>()
                    })
                    .collect();
                fz.zero.iter().for_each(|&i| th[i] = phi0[i]);
                th
            };
            if ph.iter().all(|v| v.is_finite()) {
                let rows = self.ny * self.n;
                let mut e = srh;
                for (c, &tc) in ph.iter().enumerate() {
                    for (ev, jv) in e.iter_mut().zip(&j0psi[c * rows..(c + 1) * rows]) {
                        *ev -= jv * tc;
                    }
                }
                let e: Vec<f64> = e.into_iter().map(|x| ldexp(x, q)).collect();
                let phi: Vec<f64> = ph.into_iter().map(|x| ldexp(x, q)).collect();
                check_overflow("e_inf", &e, self.n)?;
                theta_inf = Some(self.theta_of(phi, sr)?);
                e_inf = Some(e);
            }
        }
        let convergence_matrix = self.in_theta_units(t.as_ref());
        if let Some(p) = convergence_matrix.iter().position(|v| !v.is_finite()) {
            return Err(self.units_overflow("convergence_matrix", p / k, p % k));
        }
        let frozen = fz.groups();
        Ok(Analysis {
            frozen,
            convergence_matrix,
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

    /// A basis law with scalar weights.
    fn law(j: BlockToeplitz, we: f64, wf: f64, wdf: f64) -> BasisIlc {
        BasisIlc::new(
            j,
            Weight::Scalar(we),
            Weight::Scalar(wf),
            Weight::Scalar(wdf),
        )
        .unwrap()
    }

    fn names(k: usize) -> Vec<String> {
        (0..k).map(|i| format!("c{i}")).collect()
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

    /// Dense (II.14) with explicit matrices, solved by Gaussian elimination; with a prior
    /// `(precision row-major, mean, weight)` the normal equations gain `w·P` and `w·P·θ̄`.
    #[allow(clippy::too_many_arguments)]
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
        prior: Option<(&[f64], &[f64], f64)>,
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
            if let Some((p, mean, w)) = prior {
                for l in 0..k {
                    m[i][l] += w * p[i * k + l];
                    m[i][k] += w * p[i * k + l] * mean[l];
                }
            }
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
            let ilc = law(j.clone(), we, wf, wdf);
            let p = ilc.prepare(psi.clone(), names(k)).unwrap();
            assert_eq!(p.method(), "cholesky");
            let got = p.update(&theta, &e).unwrap();
            let want = dense_update(&jd, psi, 3 * n, k, we, wf, wdf, &theta, &e, None);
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
        let ilc = law(j.clone(), 1.0, 0.0, 0.0);
        let p = ilc.prepare(psi.clone(), names(k)).unwrap();
        let an = p
            .analyze(None, None, DEPENDENT_RTOL, Unexcited::Raise)
            .unwrap();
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
        let ilc = law(j, 1.0, 0.0, 0.0);
        let p = ilc.prepare(psi, names(k)).unwrap();
        assert_eq!(p.method(), "qr-svd");
        match p.update(&[0.0; 4], &e) {
            Err(CoreError::Singular { groups, .. }) => {
                assert_eq!(groups, vec![vec![0, 2], vec![3]])
            }
            other => panic!("expected Singular, got {other:?}"),
        }
        let an = p
            .analyze(None, None, DEPENDENT_RTOL, Unexcited::Raise)
            .unwrap();
        assert_eq!(an.rank, 2);
        assert!(!an.positive_definite);
        assert_eq!(an.dependent, vec![vec![0, 2], vec![3]]);
        assert!(an.cond.is_infinite() || an.cond > 1e14);
    }

    #[test]
    fn freezing_keeps_zero_columns_and_unexcited_directions() {
        let (n, k) = (16, 4);
        let (j, mut psi, e) = problem(n, k, 11);
        let cn = 3 * n;
        for r in 0..cn {
            psi[2 * cn + r] = 2.0 * psi[r]; // column 2 = 2 × column 0
            psi[3 * cn + r] = 0.0; // column 3 is zero
        }
        let ilc = law(j, 1.0, 0.0, 0.0);
        let p = ilc.prepare(psi, names(k)).unwrap();
        let fz = p.frozen(DEPENDENT_RTOL).unwrap();
        assert_eq!(fz.zero, vec![3]);
        assert_eq!(fz.dependent, vec![vec![0, 2]]);
        assert_eq!(fz.groups(), vec![vec![3], vec![0, 2]]);
        let msg = p.frozen_message(&fz);
        assert!(
            msg.contains("\"c3\"") && msg.contains("[\"c0\", \"c2\"]"),
            "{msg}"
        );
        let theta = [0.5, -1.0, 2.0, 7.0];
        let next = p.update_frozen(&theta, &e, DEPENDENT_RTOL).unwrap();
        assert_eq!(next[3], 7.0);
        // column 2 = 2·column 0: the scaled columns are equal, the task sees u0 + u2
        // (u = D⁻¹Sθ) and the near-null direction u0 − u2 is kept
        let (d0, d2) = (p.fac.d[0], p.fac.d[2]);
        let (e0, e2) = (p.exps[0], p.exps[2]);
        let kept = |t: &[f64]| ldexp(t[0], e0) / d0 - ldexp(t[2], e2) / d2;
        assert!((kept(&next) - kept(&theta)).abs() < 1e-9 * kept(&theta).abs().max(1.0));
        assert!(matches!(
            p.update(&theta, &e),
            Err(CoreError::Singular { .. })
        ));
        let an = p
            .analyze(None, None, DEPENDENT_RTOL, Unexcited::Freeze)
            .unwrap();
        assert_eq!(an.frozen, vec![vec![3], vec![0, 2]]);
        assert!(an.convergence_norm < 1e-9, "{}", an.convergence_norm);
        assert!(an.spectral_radius < 1e-9, "{}", an.spectral_radius);
    }

    #[test]
    fn freezing_with_everything_excited_is_the_plain_update() {
        let (n, k) = (16, 3);
        let (j, psi, e) = problem(n, k, 13);
        let ilc = law(j, 1.0, 0.1, 0.2);
        let p = ilc.prepare(psi, names(k)).unwrap();
        assert!(p.frozen(DEPENDENT_RTOL).unwrap().is_empty());
        let theta = [0.3, 0.2, -0.1];
        assert_eq!(
            p.update_frozen(&theta, &e, DEPENDENT_RTOL).unwrap(),
            p.update(&theta, &e).unwrap()
        );
        assert!(p.frozen(1.0).is_err() && p.frozen(f64::NAN).is_err());
    }

    #[test]
    fn nonfinite_inputs_are_named() {
        let (n, k) = (8, 2);
        let (j, psi, mut e) = problem(n, k, 9);
        let ilc = law(j, 1.0, 0.0, 0.0);
        let p = ilc.prepare(psi, names(k)).unwrap();
        e[n + 5] = f64::NAN;
        let err = p.update(&[0.0, 0.0], &e).unwrap_err();
        assert!(matches!(
            err,
            CoreError::NonFinite { ref at, .. } if at.to_string() == "channel 1, sample 5"
        ));
        let err = p.update(&[0.0, f64::INFINITY], &e).unwrap_err();
        assert!(err.to_string().contains("index 1 (\"c1\")"), "{err}");
    }

    /// An SPD covariance with correlations, row-major, from a seed.
    fn covariance(k: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        let b: Vec<f64> = (0..k * k).map(|_| lcg(&mut s)).collect();
        (0..k * k)
            .map(|q| {
                let (i, j) = (q / k, q % k);
                (0..k).map(|l| b[i * k + l] * b[j * k + l]).sum::<f64>()
                    + if i == j { 0.5 } else { 0.0 }
            })
            .collect()
    }

    /// `Σ⁻¹` by Gaussian elimination (independent of the prior's Cholesky).
    fn dense_inverse(c: &[f64], k: usize) -> Vec<f64> {
        let mut m: Vec<Vec<f64>> = (0..k)
            .map(|i| {
                let mut r = c[i * k..(i + 1) * k].to_vec();
                r.extend((0..k).map(|j| f64::from(u8::from(i == j))));
                r
            })
            .collect();
        for p in 0..k {
            let piv = m[p][p];
            for r in 0..k {
                if r != p {
                    let f = m[r][p] / piv;
                    for q in 0..2 * k {
                        m[r][q] -= f * m[p][q];
                    }
                }
            }
        }
        (0..k * k)
            .map(|q| m[q / k][k + q % k] / m[q / k][q / k])
            .collect()
    }

    #[test]
    fn prior_update_matches_dense_normal_equations() {
        let (n, k) = (20, 4);
        let (j, mut psi, e) = problem(n, k, 21);
        // column 2 in other units: the equilibration must carry the prior's term along
        psi[2 * 3 * n..3 * 3 * n].iter_mut().for_each(|v| *v *= 1e5);
        let jd = j.to_dense();
        let cov = covariance(k, 4);
        let mean = [0.5, -0.2, 3e-5, 1.0];
        // the prior lists the parameters in another order
        let order = [2usize, 0, 3, 1];
        let pn: Vec<String> = order.iter().map(|&i| format!("c{i}")).collect();
        let pm: Vec<f64> = order.iter().map(|&i| mean[i]).collect();
        let pc: Vec<f64> = (0..k * k)
            .map(|q| cov[order[q / k] * k + order[q % k]])
            .collect();
        let prior = Prior::new(pn, pm, pc).unwrap();
        let theta = [0.3, -1.0, 2e-5, 0.5];
        let prec = dense_inverse(&cov, k);
        for (we, wf, wdf, w) in [
            (1.0, 0.0, 0.0, 1.0),
            (2.0, 0.1, 0.5, 30.0),
            (1e6, 0.0, 0.0, 1e-3),
        ] {
            let ilc = law(j.clone(), we, wf, wdf)
                .with_prior(prior.clone(), w)
                .unwrap();
            let p = ilc.prepare(psi.clone(), names(k)).unwrap();
            let got = p.update(&theta, &e).unwrap();
            let want = dense_update(
                &jd,
                &psi,
                3 * n,
                k,
                we,
                wf,
                wdf,
                &theta,
                &e,
                Some((&prec, &mean, w)),
            );
            for (a, b) in got.iter().zip(&want) {
                assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-5), "{a} vs {b}");
            }
            assert_eq!(p.update_frozen(&theta, &e, DEPENDENT_RTOL).unwrap(), got);
        }
        // weight 0 is the plain law
        let p0 = law(j.clone(), 2.0, 0.1, 0.5)
            .with_prior(prior.clone(), 0.0)
            .unwrap()
            .prepare(psi.clone(), names(k))
            .unwrap();
        let plain = law(j, 2.0, 0.1, 0.5).prepare(psi, names(k)).unwrap();
        assert_eq!(
            p0.update(&theta, &e).unwrap(),
            plain.update(&theta, &e).unwrap()
        );
    }

    #[test]
    fn prior_holds_an_unexcited_direction() {
        let (n, k) = (16, 3);
        let (j, mut psi, e) = problem(n, k, 17);
        psi[2 * 3 * n..].fill(0.0); // column 2 does not move on this task
        let jd = j.to_dense();
        let cov = covariance(k, 8);
        let mean = [1.0, 2.0, -4.0];
        let prior = Prior::new(names(k), mean.to_vec(), cov.clone()).unwrap();
        let ilc = law(j.clone(), 1.0, 0.0, 0.0)
            .with_prior(prior, 1.0)
            .unwrap();
        let p = ilc.prepare(psi.clone(), names(k)).unwrap();
        assert!(p.frozen(DEPENDENT_RTOL).unwrap().is_empty());
        let theta = [0.0; 3];
        let got = p.update(&theta, &e).unwrap();
        let prec = dense_inverse(&cov, k);
        let want = dense_update(
            &jd,
            &psi,
            3 * n,
            k,
            1.0,
            0.0,
            0.0,
            &theta,
            &e,
            Some((&prec, &mean, 1.0)),
        );
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{a} vs {b}");
        }
        // the unexcited θ_2 is the prior's conditional mean given the learnt θ_0, θ_1:
        // θ̄_2 + Σ_2,01 Σ_01,01⁻¹ (θ_01 − θ̄_01)
        let s = |i: usize, l: usize| cov[i * k + l];
        let det = s(0, 0) * s(1, 1) - s(0, 1) * s(1, 0);
        let (d0, d1) = (got[0] - mean[0], got[1] - mean[1]);
        let w0 = (s(1, 1) * d0 - s(0, 1) * d1) / det;
        let w1 = (-s(1, 0) * d0 + s(0, 0) * d1) / det;
        let cond = mean[2] + s(2, 0) * w0 + s(2, 1) * w1;
        assert!((got[2] - cond).abs() < 1e-9, "{} vs {cond}", got[2]);
        // without the prior the task cannot determine θ_2
        let plain = law(j, 1.0, 0.0, 0.0).prepare(psi, names(k)).unwrap();
        assert!(matches!(
            plain.update(&theta, &e),
            Err(CoreError::Singular { .. })
        ));
    }

    #[test]
    fn prior_analysis_matches_iterated_updates() {
        let (n, k) = (16, 3);
        let (j, mut psi, sr) = problem(n, k, 23);
        psi[2 * 3 * n..].fill(0.0);
        let cov = covariance(k, 2);
        let prior = Prior::new(names(k), vec![0.3, -0.7, 1.5], cov.clone()).unwrap();
        for w in [1.0, 1e-12] {
            let ilc = law(j.clone(), 1.0, 1e-3, 0.0)
                .with_prior(prior.clone(), w)
                .unwrap();
            let p = ilc.prepare(psi.clone(), names(k)).unwrap();
            let an = p
                .analyze(None, Some(&sr), DEPENDENT_RTOL, Unexcited::Freeze)
                .unwrap();
            assert!(an.converges, "{}", an.convergence_norm);
            // iterate the law on the repeating task from θ̄
            let mut theta = prior.mean().to_vec();
            let jd = j.to_dense();
            for _ in 0..200 {
                let f: Vec<f64> = (0..3 * n)
                    .map(|r| (0..k).map(|c| psi[c * 3 * n + r] * theta[c]).sum())
                    .collect();
                let e: Vec<f64> = (0..3 * n)
                    .map(|r| sr[r] - (0..3 * n).map(|s| jd[r * 3 * n + s] * f[s]).sum::<f64>())
                    .collect();
                theta = p.update_frozen(&theta, &e, DEPENDENT_RTOL).unwrap();
            }
            let ti = an.theta_inf.unwrap();
            for (a, b) in ti.iter().zip(&theta) {
                assert!(
                    (a - b).abs() <= 1e-8 * b.abs().max(1.0),
                    "w {w}: {a} vs {b}"
                );
            }
            // the unexcited θ_2 is the prior's conditional mean given θ_0, θ_1, whatever the
            // weight: θ̄_2 + Σ_2,01 Σ_01,01⁻¹ (θ_01 − θ̄_01)
            let s = |i: usize, l: usize| cov[i * k + l];
            let det = s(0, 0) * s(1, 1) - s(0, 1) * s(1, 0);
            let (d0, d1) = (ti[0] - 0.3, ti[1] + 0.7);
            let w0 = (s(1, 1) * d0 - s(0, 1) * d1) / det;
            let w1 = (-s(1, 0) * d0 + s(0, 0) * d1) / det;
            let cond = 1.5 + s(2, 0) * w0 + s(2, 1) * w1;
            assert!((ti[2] - cond).abs() < 1e-8, "w {w}: {} vs {cond}", ti[2]);
        }
    }

    #[test]
    fn prior_inputs_are_checked() {
        let (n, k) = (8, 2);
        let (j, psi, _) = problem(n, k, 9);
        let prior = Prior::new(names(k), vec![0.0; 2], vec![1.0, 0.0, 0.0, 1.0]).unwrap();
        for w in [-1.0, f64::NAN, f64::INFINITY] {
            let err = law(j.clone(), 1.0, 0.0, 0.0)
                .with_prior(prior.clone(), w)
                .unwrap_err();
            assert!(err.to_string().starts_with("prior_weight:"), "{err}");
        }
        let other = Prior::new(
            vec!["c0".into(), "x".into()],
            vec![0.0; 2],
            vec![1.0, 0.0, 0.0, 1.0],
        )
        .unwrap();
        let err = law(j, 1.0, 0.0, 0.0)
            .with_prior(other, 1.0)
            .unwrap()
            .prepare(psi, names(k))
            .unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("[\"x\"]") && msg.contains("[\"c1\"]"), "{msg}");
    }
}
