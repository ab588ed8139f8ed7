//! Standard norm-optimal ILC (Ψ = I), (II.4)–(II.6):
//!
//! ```text
//! f_{j+1} = (JᵀWeJ + Wf + WΔf)⁻¹ [(JᵀWeJ + WΔf) f_j + JᵀWe e_j]
//!         = f_j + K⁻¹ (JᵀWe e_j − Wf f_j),      K = JᵀWeJ + Wf + WΔf.
//! ```
//!
//! The increment form is solved, so the solver's relative residual is that of
//! `K Δ = JᵀWe e_j − Wf f_j`.
//!
//! **Scaling.** The solution does not change when every weight is multiplied by one factor,
//! nor when `e` and `f` are: the solvers work on the scaled system `K̂ Δ̂ = b̂` with the
//! weights divided by `ω = max(max We·max|h|², max(Wf + WΔf))`, `e`, `f` divided by their
//! largest magnitude and `b̂` normalised to unit length, so that no norm or stopping test
//! underflows or overflows whatever the units (weights of 1e-170 or 1e200 give the answer of
//! weights of 1). The reported residual `‖b̂ − K̂Δ̂‖` is the relative residual of the original
//! system.
//!
//! **Singularity.** An input sample that reaches no weighted output sample (`We·J` has a zero
//! column, e.g. the last sample under a delay) where `Wf + WΔf = 0` makes `K` singular; this
//! is found from the operator's structure before any solve and raised as
//! [`CoreError::Singular`], naming the channel and sample. A numerically singular `K` is
//! raised by the dense factorisation (a pivot below `len·ε` of the largest diagonal) and by
//! the Riccati sweep (a pivot below `nu·ε` of its sample's).
//!
//! Three solvers:
//! * **riccati** (a `J` given with a state-space realisation, [`SolverOptions::realization`]):
//!   the exact `K⁻¹` of the realisation by one Riccati sweep over the trial
//!   ([`crate::riccati`]; `O(n·nx³)` once, `O(n·nx²)` a solve, cached), used as the
//!   preconditioner of CG on the matrix-free `K`, so that the answer and its residual are
//!   those of the `J` given; for an exact realisation one iteration reaches round-off,
//!   whatever the conditioning of `K` (delays, notches, integral action, Wf = 1e-8);
//! * **dense**: `K̂` formed from the Markov parameters by the displacement recursion of
//!   [`crate::normal`] (a `We` constant in time) or column by column from the matrix-free
//!   products (a per-sample `We`), factored by Cholesky on every core once per object
//!   (cached: every trial solves the same `K`); solves are refined against the matrix-free
//!   residual until it reaches `tol` or stops improving;
//! * **cg**: preconditioned conjugate gradients with the matrix-free `J` and the causal
//!   spectral-factor preconditioner `P = T_N(V)T_N(V)ᵀ`, `V = L⁻¹`, `Φ = LᴴL` of
//!   [`crate::spectral::FactorPreconditioner`] (cached; the circulant preconditioner of
//!   [`crate::circulant::CirculantPreconditioner`] where the factorisation fails). The first
//!   solve keeps its Lanczos vectors; the outlying eigenvectors of the preconditioned
//!   operator found there are recycled by every later solve ([`crate::recycle`]). CG stops
//!   when the true residual (computed afresh, never the recursive one) reaches `tol`, and
//!   gives up on a breakdown (`pᵀKp` not safely positive: below `len·ε·‖K‖·‖p‖²`, or below
//!   half of `min(Wf + WΔf)·‖p‖²` where that is smaller, its exact lower bound: `K` is
//!   singular to working precision along `p`), on stagnation (the best residual has not
//!   halved for as many iterations as it took to reach it, at least [`STAGNATION_MIN`]), at
//!   `maxiter`, when it has spent the work of its fallback, or early when its rate of
//!   convergence so far predicts far more iterations than that budget. It then falls back to the Riccati
//!   solver where `J` has a realisation, else to the dense solver where `K` fits the dense
//!   limit, else raises [`CoreError::Singular`] stating the residual reached and how to
//!   proceed. [`SolveInfo`] says what ran.
//!
//! **Memory.** The dense `K` (`(nu·n)²` values) is built only within the dense limit:
//! [`SolverOptions::max_dense_bytes`] where given, else the memory available when it is
//! needed ([`budget::available_memory`], read afresh). [`NormOptimalIlc::probe`] runs one
//! solve on a fixed right-hand side, so that a problem no method can solve is reported
//! before the first trial.
//!
//! [`Solver::Auto`] uses the Riccati solver where `J` has a realisation whose sweep costs at
//! most [`RICCATI_AUTO_ITERATIONS`] CG iterations, else dense while `nu·n <=
//! DENSE_AUTO_MAX`, else CG.

use std::sync::{Arc, Mutex, OnceLock};

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::solve as llt_solve;
use faer::{Mat, MatMut, MatRef, Par};

use crate::budget;
use crate::circulant::CirculantPreconditioner;
use crate::error::{check_finite, checked_len, human_bytes, CoreError, Result};
use crate::gram::{dot, max_abs, norm};
use crate::normal::toeplitz_normal;
use crate::parallel::{
    available_threads, cholesky_in_place, par_map, run_spread, threads_for_work,
    PARALLEL_FACTOR_MIN,
};
use crate::recycle::{Deflation, LanczosStore, MAX_BYTES as RECYCLE_MAX_BYTES, MAX_VECTORS};
use crate::riccati::{Realization, RiccatiSolver};
use crate::spectral::{FactorPreconditioner, Preconditioner};
use crate::toeplitz::BlockToeplitz;
use crate::weights::{Weight, Weights};

/// Largest number of lifted unknowns `nu·n` for which [`Solver::Auto`] uses the dense path.
pub const DENSE_AUTO_MAX: usize = 768;
/// Default iteration cap of the CG solver.
pub const DEFAULT_MAXITER: usize = 5000;
/// Default relative residual at which CG stops (‖r‖ ≤ tol·‖b‖).
pub const DEFAULT_TOL: f64 = 1e-10;
/// [`Solver::Auto`] uses the Riccati solver where its sweep costs at most this many CG
/// iterations (more states than that make CG, with the Riccati solver as its fallback, the
/// cheaper first choice).
pub const RICCATI_AUTO_ITERATIONS: f64 = 500.0;
/// Fewest iterations of the stagnation window.
pub const STAGNATION_MIN: usize = 100;
/// CG gives up early when its rate of convergence predicts more than this many times its
/// budget of iterations.
const PREDICTION_MARGIN: f64 = 4.0;
/// Dense refinement steps at most.
const REFINE_STEPS: usize = 4;
/// Cost of one dense Cholesky flop in units of one flop of a CG iteration's transforms (the
/// dense factor runs near peak, the transforms do not): the measured ratio is in
/// `docs/benchmarks.md` (hard operators).
const DENSE_FLOP_COST: f64 = 0.5;

/// How the `nu·n` linear system is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solver {
    /// Riccati where `J` has a cheap realisation, else dense for `nu·n <= DENSE_AUTO_MAX`,
    /// else CG (module docs).
    Auto,
    /// Dense Cholesky of `K`.
    Dense,
    /// Spectral-factor-preconditioned conjugate gradients with recycling; Riccati or dense
    /// fallback.
    Cg,
    /// CG preconditioned by the exact Riccati solve of `J`'s state-space realisation.
    Riccati,
}

impl Solver {
    /// The names [`Solver::parse`] accepts, in the order of the variants.
    pub const NAMES: [&'static str; 4] = ["auto", "dense", "cg", "riccati"];

    /// Parse `"auto"`, `"dense"`, `"cg"` or `"riccati"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(Solver::Auto),
            "dense" => Ok(Solver::Dense),
            "cg" => Ok(Solver::Cg),
            "riccati" => Ok(Solver::Riccati),
            other => Err(CoreError::invalid(
                "method",
                format!("expected one of {:?}, got {other:?}", Solver::NAMES),
            )),
        }
    }

    /// The name accepted by [`Solver::parse`].
    pub fn name(self) -> &'static str {
        Solver::NAMES[self as usize]
    }
}

/// What the last solve did.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveInfo {
    /// [`Solver::Dense`], [`Solver::Cg`] or [`Solver::Riccati`]: the solver whose answer was
    /// returned.
    pub method: Solver,
    /// CG iterations run (those of the Riccati-preconditioned CG, plus those of a CG attempt
    /// that fell back; 0 for dense without such an attempt).
    pub iterations: usize,
    /// True relative residual `‖b − KΔ‖/‖b‖` of the returned answer (0 when `b = 0`).
    pub residual: f64,
    /// Whether `residual <= tol`.
    pub converged: bool,
    /// Dimension of the recycled Krylov subspace the CG solve used (0: none).
    pub deflation: usize,
    /// Why CG handed over to another solver, when it did.
    pub fallback: Option<String>,
}

/// How a [`NormOptimalIlc`] solves, beyond its weights.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverOptions {
    /// Which solver.
    pub solver: Solver,
    /// The relative residual the solve must reach.
    pub tol: f64,
    /// CG iteration cap (default [`DEFAULT_MAXITER`]).
    pub maxiter: Option<usize>,
    /// A state-space realisation of `J` (checked against its Markov parameters).
    pub realization: Option<Realization>,
    /// The largest dense `K` (bytes) the dense solver builds (default: the memory available
    /// when it is needed).
    pub max_dense_bytes: Option<u128>,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            solver: Solver::Auto,
            tol: DEFAULT_TOL,
            maxiter: None,
            realization: None,
            max_dense_bytes: None,
        }
    }
}

/// Why a CG run stopped short of `tol`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stop {
    Converged,
    MaxIter,
    Budget,
    Stagnated,
    Predicted(usize),
    Breakdown,
    RoundOff,
}

impl Stop {
    /// Why, for a CG run with `maxiter`, `budget` iterations and the fallback that budget
    /// was measured against (`"the dense solve"`, `"the Riccati sweep"`).
    fn describe(self, maxiter: usize, budget: usize, fallback: &str) -> String {
        match self {
            Stop::Converged => "converged".into(),
            Stop::MaxIter => format!("maxiter = {maxiter} reached"),
            Stop::Budget => format!(
                "slower than {fallback}: {budget} iterations cost at least as much as {fallback}"
            ),
            Stop::Stagnated => "stagnated: the residual stopped decreasing".into(),
            Stop::Predicted(p) => format!(
                "its rate of convergence needs about {p} iterations, over {}",
                if budget < maxiter {
                    format!("the cost of {fallback} ({budget} iterations)")
                } else {
                    format!("maxiter = {maxiter}")
                }
            ),
            Stop::Breakdown => {
                "K is singular to working precision along a search direction (pᵀKp at the \
                 round-off level of the products)"
                    .into()
            }
            Stop::RoundOff => "the residual reached the round-off floor of the products".into(),
        }
    }
}

/// A dense Cholesky factor of the scaled `K̂` (lower triangle of a column-major `len × len`).
struct DenseFactor {
    l: Vec<f64>,
    len: usize,
}

impl std::fmt::Debug for DenseFactor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DenseFactor")
            .field("len", &self.len)
            .finish()
    }
}

/// Standard norm-optimal ILC on a matrix-free `J`.
#[derive(Debug)]
pub struct NormOptimalIlc {
    j: BlockToeplitz,
    /// `We/ω`, `Wf/ω`, `(Wf + WΔf)/ω` (module docs).
    we: Weight,
    wf: Weight,
    wfdf: Weight,
    /// ω, the common factor the weights were divided by.
    omega: f64,
    solver: Solver,
    tol: f64,
    maxiter: usize,
    realization: Option<Realization>,
    max_dense_bytes: Option<u128>,
    structure: OnceLock<Result<()>>,
    riccati: OnceLock<Result<Option<Arc<Preconditioner>>>>,
    dense: OnceLock<Result<Arc<DenseFactor>>>,
    /// K itself, kept once asked for by [`Self::dense_k_shared`].
    k_shared: OnceLock<Result<Arc<Vec<f64>>>>,
    precond: OnceLock<Arc<Preconditioner>>,
    recycled: Mutex<Option<Arc<Deflation>>>,
}

impl NormOptimalIlc {
    /// `We` on the `ny` outputs, `Wf`, `WΔf` on the `nu` inputs; `tol` is the relative
    /// residual the solve must reach; `maxiter` caps CG iterations (default
    /// [`DEFAULT_MAXITER`]). No realisation, the default dense limit.
    pub fn new(
        j: BlockToeplitz,
        we: Weight,
        wf: Weight,
        wdf: Weight,
        solver: Solver,
        tol: f64,
        maxiter: Option<usize>,
    ) -> Result<Self> {
        let options = SolverOptions {
            solver,
            tol,
            maxiter,
            ..SolverOptions::default()
        };
        Self::with_options(j, we, wf, wdf, options)
    }

    /// [`Self::new`] with every option: a realisation of `J` is checked against its Markov
    /// parameters ([`Realization::check`]); [`Solver::Riccati`] without one is an error.
    pub fn with_options(
        j: BlockToeplitz,
        we: Weight,
        wf: Weight,
        wdf: Weight,
        options: SolverOptions,
    ) -> Result<Self> {
        let SolverOptions {
            solver,
            tol,
            maxiter,
            realization,
            max_dense_bytes,
        } = options;
        let Weights { we, wf, wdf } = Weights::new(&j, we, wf, wdf)?;
        match &realization {
            Some(r) => r.check(&j)?,
            None if solver == Solver::Riccati => {
                return Err(CoreError::invalid(
                    "J",
                    "method=\"riccati\" needs J with a state-space realisation (J from \
                     ClosedLoop.process_sensitivity or BlockToeplitz.from_lti, or \
                     BlockToeplitz(..., realization=(A, B, C, D)))",
                ))
            }
            None => {}
        }
        if !(tol.is_finite() && tol > 0.0) {
            return Err(CoreError::invalid(
                "tol",
                format!("expected a finite value > 0, got {tol}"),
            ));
        }
        if maxiter == Some(0) {
            return Err(CoreError::invalid(
                "maxiter",
                "expected an integer >= 1, got 0",
            ));
        }
        let (nu, n) = (j.nu(), j.n());
        let hmax = (0..j.ny())
            .flat_map(|i| (0..nu).map(move |c| (i, c)))
            .filter_map(|(i, c)| j.block(i, c).map(|(_, h)| max_abs(h)))
            .fold(0.0f64, f64::max);
        let omega = (we.max_value() * hmax * hmax)
            .max(wf.max_value())
            .max(wdf.max_value());
        if !omega.is_finite() {
            return Err(CoreError::invalid(
                "We",
                format!(
                    "the weights times max|h|² = {hmax:e}² overflow float64 (largest We {:e}); \
                     rescale the weights",
                    we.max_value()
                ),
            ));
        }
        let inv = if omega > 0.0 { 1.0 / omega } else { 1.0 };
        let (we, wf, wdf) = (we.scaled(inv), wf.scaled(inv), wdf.scaled(inv));
        let wfdf = wf.sum(&wdf, nu, n);
        Ok(NormOptimalIlc {
            j,
            we,
            wf,
            wfdf,
            omega: 1.0 / inv,
            solver,
            tol,
            maxiter: maxiter.unwrap_or(DEFAULT_MAXITER),
            realization,
            max_dense_bytes,
            structure: OnceLock::new(),
            riccati: OnceLock::new(),
            dense: OnceLock::new(),
            k_shared: OnceLock::new(),
            precond: OnceLock::new(),
            recycled: Mutex::new(None),
        })
    }

    /// ω: the internal weights are the given ones divided by it (see [`Self::dense_k`]).
    pub fn weight_scale(&self) -> f64 {
        self.omega
    }

    /// The model `J`.
    pub fn operator(&self) -> &BlockToeplitz {
        &self.j
    }

    /// The solver [`Solver::Auto`] resolves to for this problem (module docs).
    pub fn resolved_solver(&self) -> Solver {
        match self.solver {
            Solver::Auto if self.riccati_is_cheap() => Solver::Riccati,
            Solver::Auto if self.j.nu() * self.j.n() <= DENSE_AUTO_MAX => Solver::Dense,
            Solver::Auto => Solver::Cg,
            s => s,
        }
    }

    /// Whether `J` has a realisation whose sweep costs at most [`RICCATI_AUTO_ITERATIONS`]
    /// CG iterations.
    fn riccati_is_cheap(&self) -> bool {
        self.realization.as_ref().is_some_and(|r| {
            RiccatiSolver::build_flops(r, self.j.n())
                <= RICCATI_AUTO_ITERATIONS * self.cg_iteration_flops(None)
        })
    }

    /// Floating-point operations of one CG iteration with the spectral preconditioner
    /// (`pc`, or an estimate of it before it is built).
    fn cg_iteration_flops(&self, pc: Option<&Preconditioner>) -> f64 {
        let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
        let (mf, per_channel) = match pc {
            Some(p) => (p.len() as f64, p.transforms_per_channel()),
            None => (CirculantPreconditioner::embedding_len(&self.j) as f64, 4),
        };
        // J and Jᵀ (nu + ny forward, ny + nu inverse transforms), and P's
        let transforms = (2 * (nu + ny) + per_channel * nu) as f64;
        transforms * 2.5 * mf * mf.log2().max(1.0) + 8.0 * (nu * n) as f64
    }

    /// The largest dense `K` the dense solver builds now: the option, else the memory
    /// available; and a sentence saying which it is and how to raise it.
    fn dense_limit(&self) -> (u128, String) {
        match self.max_dense_bytes {
            Some(b) => (
                b,
                format!(
                    "max_dense_bytes = {}; pass a larger max_dense_bytes",
                    human_bytes(b)
                ),
            ),
            None => {
                let b = budget::available_memory();
                (
                    b,
                    format!(
                        "the memory available now, {}; pass max_dense_bytes to allow more",
                        human_bytes(b)
                    ),
                )
            }
        }
    }

    /// Dimension of the Krylov subspace recycled from the first CG solve (0: none yet).
    pub fn recycled_dim(&self) -> usize {
        self.recycled
            .lock()
            .ok()
            .and_then(|g| g.as_ref().map(|d| d.dim()))
            .unwrap_or(0)
    }

    /// Bytes of the dense `K` (its Cholesky factor is built in place).
    fn dense_bytes(&self) -> u128 {
        let len = (self.j.nu() * self.j.n()) as u128;
        len * len * 8
    }

    /// `y = K̂ x` (matrix-free; `tmp`, `tmp2` have `ny·n` values).
    fn kmul(&self, x: &[f64], y: &mut [f64], tmp: &mut [f64], tmp2: &mut [f64], seq: bool) {
        let n = self.j.n();
        if seq {
            self.j.apply_into_seq(x, tmp, false);
        } else {
            self.j.apply_into(x, tmp, false);
        }
        self.we.mul(tmp, tmp2, n);
        if seq {
            self.j.apply_into_seq(tmp2, y, true);
        } else {
            self.j.apply_into(tmp2, y, true);
        }
        if !self.wfdf.is_zero() {
            self.wfdf.mul_add(x, y, n);
        }
    }

    /// `‖b − K̂x‖` into `r`.
    fn residual(&self, b: &[f64], x: &[f64], r: &mut [f64]) -> f64 {
        let (ny, n) = (self.j.ny(), self.j.n());
        let mut t1 = vec![0.0; ny * n];
        let mut t2 = vec![0.0; ny * n];
        self.kmul(x, r, &mut t1, &mut t2, false);
        r.iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
        norm(r)
    }

    /// Which input samples reach a weighted output sample (`We·J` column nonzero), lifted.
    fn reached(&self) -> Vec<bool> {
        let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
        let mut hit = vec![false; nu * n];
        for i in 0..ny {
            for c in 0..nu {
                let Some((lo, h)) = self.j.block(i, c) else {
                    continue;
                };
                let hit_c = &mut hit[c * n..(c + 1) * n];
                // prefix counts of nonzero coefficients, and of positive weights of output i
                let mut hc = vec![0usize; h.len() + 1];
                for (k, v) in h.iter().enumerate() {
                    hc[k + 1] = hc[k] + usize::from(*v != 0.0);
                }
                // per-sample weights and a response with interior zeros: a direct scan, when
                // it is cheap enough (else the sample counts as reached)
                let dense_h = hc[h.len()] == h.len() || n.saturating_mul(h.len()) > 1 << 27;
                let wpos: Option<Vec<usize>> = match &self.we {
                    Weight::Scalar(w) if *w > 0.0 => None,
                    Weight::Channel(w) if w[i] > 0.0 => None,
                    Weight::Scalar(_) | Weight::Channel(_) => continue,
                    Weight::Sample(w) => {
                        let mut wc = vec![0usize; n + 1];
                        for t in 0..n {
                            wc[t + 1] = wc[t] + usize::from(w[i * n + t] > 0.0);
                        }
                        Some(wc)
                    }
                };
                let hi = lo + h.len() as i64 - 1;
                for (s, flag) in hit_c.iter_mut().enumerate() {
                    if *flag {
                        continue;
                    }
                    let si = s as i64;
                    // outputs t in [0, n) see lag t − s in [lo, hi]
                    let (t0, t1) = ((si + lo).max(0), (si + hi).min(n as i64 - 1));
                    if t0 > t1 {
                        continue;
                    }
                    *flag = match &wpos {
                        None => hc[(t1 - si - lo) as usize + 1] > hc[(t0 - si - lo) as usize],
                        Some(wc) if dense_h => wc[t1 as usize + 1] > wc[t0 as usize],
                        Some(_) => {
                            let w = match &self.we {
                                Weight::Sample(w) => &w[i * n..(i + 1) * n],
                                _ => unreachable!("wpos is only built for per-sample weights"),
                            };
                            (t0..=t1)
                                .any(|t| w[t as usize] > 0.0 && h[(t - si - lo) as usize] != 0.0)
                        }
                    };
                }
            }
        }
        hit
    }

    /// [`CoreError::Singular`] when an input sample neither reaches a weighted output nor
    /// carries a weight `Wf + WΔf > 0` (cached).
    fn check_structure(&self) -> Result<()> {
        self.structure
            .get_or_init(|| {
                let n = self.j.n();
                let hit = self.reached();
                let idle: Vec<usize> = (0..hit.len())
                    .filter(|&q| !hit[q] && self.wfdf.at(q / n, q % n, n) == 0.0)
                    .collect();
                match idle.first() {
                    None => Ok(()),
                    Some(&q) => Err(CoreError::Singular {
                        message: format!(
                            "JᵀWeJ + Wf + WΔf (II.6) is singular: input channel {}, sample {} \
                             reaches no weighted output sample (We·J is zero there) and has \
                             Wf + WΔf = 0 ({} such input samples); use Wf > 0",
                            q / n,
                            q % n,
                            idle.len()
                        ),
                        groups: Vec::new(),
                    }),
                }
            })
            .clone()
    }

    /// The dense `K = JᵀWeJ + Wf + WΔf` (II.6) of the internally rescaled weights (the
    /// weights divided by ω = [`Self::weight_scale`], which leaves every minimiser unchanged),
    /// column-major (`nu·n` columns); its lower triangle is the one read. A `We` constant in
    /// time forms it from the Markov parameters by the displacement recursion of
    /// [`crate::normal`] (the upper triangle is the mirror image); a per-sample `We` from the
    /// `nu·n` matrix-free columns `K̂ e_s`, symmetrised into the lower triangle.
    pub fn dense_k(&self) -> Result<Vec<f64>> {
        let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
        let len = nu * n;
        let (limit, how) = self.dense_limit();
        checked_len("the dense K = JᵀWeJ + Wf + WΔf", &[len, len], 8, limit).map_err(
            |e| match e {
                CoreError::TooLarge {
                    what,
                    bytes,
                    detail,
                } => CoreError::TooLarge {
                    what,
                    bytes,
                    detail: format!("{detail}; over the dense limit, {how}"),
                },
                other => other,
            },
        )?;
        let we_channels = match &self.we {
            Weight::Scalar(w) => Some(vec![*w; ny]),
            Weight::Channel(w) => Some(w.clone()),
            Weight::Sample(_) => None,
        };
        if let Some(we) = we_channels {
            // time-constant We: the displacement recursion on the Markov parameters
            let d = self.wfdf.diagonal(nu, n);
            let threads = threads_for_work(len.saturating_mul(n).saturating_mul(ny));
            return Ok(toeplitz_normal(&self.j, &we, &d, threads));
        }
        // per-sample We: columns K̂ e_s, spread over the cores in chunks of columns
        let mut k = vec![0.0; len * len];
        let chunk = 32usize;
        let items: Vec<(usize, &mut [f64])> = k
            .chunks_mut(chunk * len)
            .enumerate()
            .map(|(q, c)| (q * chunk, c))
            .collect();
        let threads = threads_for_work(len * ny * n / 64);
        run_spread(items, threads, |(first, cols)| {
            let (mut e, mut t1, mut t2) = (vec![0.0; len], vec![0.0; ny * n], vec![0.0; ny * n]);
            for (q, col) in cols.chunks_mut(len).enumerate() {
                let s = first + q;
                e[s] = 1.0;
                self.kmul(&e, col, &mut t1, &mut t2, true);
                e[s] = 0.0;
            }
        });
        // the symmetric part of the computed columns, in the lower triangle
        for c in 0..len {
            for r in c + 1..len {
                k[c * len + r] = 0.5 * (k[c * len + r] + k[r * len + c]);
            }
        }
        Ok(k)
    }

    /// [`Self::dense_k`], formed on first use and kept: the constrained update solves a QP
    /// with this K at every trial that hits a limit.
    pub fn dense_k_shared(&self) -> Result<Arc<Vec<f64>>> {
        self.k_shared
            .get_or_init(|| self.dense_k().map(Arc::new))
            .clone()
    }

    fn dense_factor(&self) -> Result<Arc<DenseFactor>> {
        self.dense
            .get_or_init(|| {
                let len = self.j.nu() * self.j.n();
                let mut k = self.dense_k()?;
                let dmax = (0..len).map(|i| k[i * len + i]).fold(0.0f64, f64::max);
                let singular = |detail: String| CoreError::Singular {
                    message: format!(
                        "JᵀWeJ + Wf + WΔf (II.6) is singular to working precision ({detail}): \
                         J does not excite every input sample; use Wf > 0"
                    ),
                    groups: Vec::new(),
                };
                let factored = cholesky_in_place(&mut k, len);
                if !factored {
                    return Err(singular("a Cholesky pivot is not positive".into()));
                }
                let pmin = (0..len)
                    .map(|i| k[i * len + i] * k[i * len + i])
                    .fold(f64::MAX, f64::min);
                let floor = len as f64 * f64::EPSILON * dmax;
                if pmin.is_nan() || pmin <= floor {
                    return Err(singular(format!(
                        "smallest Cholesky pivot {:.1e} of the largest diagonal entry",
                        pmin / dmax
                    )));
                }
                Ok(Arc::new(DenseFactor { l: k, len }))
            })
            .clone()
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
        self.check_structure()?;
        let method = self.resolved_solver();
        let zero = |method| {
            (
                f.to_vec(),
                SolveInfo {
                    method,
                    iterations: 0,
                    residual: 0.0,
                    converged: true,
                    deflation: 0,
                    fallback: None,
                },
            )
        };
        // b̂ = JᵀŴe ê − Ŵf f̂ with ê, f̂ scaled by their largest magnitude
        let s = max_abs(e).max(max_abs(f));
        if s == 0.0 {
            return Ok(zero(method));
        }
        let inv = 1.0 / s;
        let es: Vec<f64> = e.iter().map(|v| v * inv).collect();
        let mut we_e = vec![0.0; ny * n];
        self.we.mul(&es, &mut we_e, n);
        let mut b = vec![0.0; nu * n];
        self.j.apply_into(&we_e, &mut b, true);
        let fs: Vec<f64> = f.iter().map(|v| v * inv).collect();
        let mut wf_f = vec![0.0; nu * n];
        self.wf.mul(&fs, &mut wf_f, n);
        b.iter_mut().zip(&wf_f).for_each(|(x, y)| *x -= y);
        let beta = norm(&b);
        if beta == 0.0 {
            return Ok(zero(method));
        }
        b.iter_mut().for_each(|v| *v /= beta);
        let (delta, info) = self.solve(&b, method)?;
        // Δ = s·β·Δ̂
        let out: Vec<f64> = f
            .iter()
            .zip(&delta)
            .map(|(a, d)| a + s * (beta * d))
            .collect();
        check_finite("the updated f (f + Δ overflows float64)", &out, n)?;
        Ok((out, info))
    }

    fn solve_dense(
        &self,
        b: &[f64],
        iterations: usize,
        fallback: Option<String>,
    ) -> Result<(Vec<f64>, SolveInfo)> {
        let fac = self.dense_factor()?;
        let len = b.len();
        let solve = |v: &mut [f64]| {
            llt_solve::solve_in_place(
                MatRef::from_column_major_slice(&fac.l, fac.len, fac.len),
                MatMut::from_column_major_slice_mut(v, len, 1),
                Par::Seq,
                MemStack::new(&mut MemBuffer::new(StackReq::EMPTY)),
            );
        };
        let mut x = b.to_vec();
        solve(&mut x);
        let mut r = vec![0.0; len];
        let mut res = self.residual(b, &x, &mut r);
        // refinement against the matrix-free K̂ (the factor is of K̂ formed in round-off)
        for _ in 0..REFINE_STEPS {
            if res <= self.tol {
                break;
            }
            let mut d = r.clone();
            solve(&mut d);
            let trial: Vec<f64> = x.iter().zip(&d).map(|(a, b)| a + b).collect();
            let mut r2 = vec![0.0; len];
            let res2 = self.residual(b, &trial, &mut r2);
            if res2 >= res {
                break;
            }
            (x, r, res) = (trial, r2, res2);
        }
        Ok((
            x,
            SolveInfo {
                method: Solver::Dense,
                iterations,
                residual: res,
                converged: res <= self.tol,
                deflation: 0,
                fallback,
            },
        ))
    }

    fn preconditioner(&self) -> Arc<Preconditioner> {
        Arc::clone(self.precond.get_or_init(|| {
            let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
            let we = self.we.channel_means(ny, n);
            let wfdf = self.wfdf.channel_means(nu, n);
            if let Ok(Some(p)) = FactorPreconditioner::new(&self.j, &we, &wfdf) {
                return Arc::new(Preconditioner::Factor(p));
            }
            Arc::new(Preconditioner::Circulant(CirculantPreconditioner::new(
                &self.j, &we, &wfdf,
            )))
        }))
    }

    /// CG iterations that cost about as much as building and factoring the dense `K̂`, at
    /// least [`STAGNATION_MIN`] (small problems, where the dense solve is cheap in absolute
    /// terms, stay with the solver asked for while it converges).
    fn dense_budget(&self, pc: &Preconditioner) -> usize {
        let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
        let len = (nu * n) as f64;
        let iter_flops = self.cg_iteration_flops(Some(pc));
        let build = match self.we {
            // the recursion: about 2·ny + 1 flops per entry of the lower triangle
            Weight::Scalar(_) | Weight::Channel(_) => {
                (2 * ny + 1) as f64 * len * len / 2.0 / iter_flops
            }
            // column by column: about half an iteration per column
            Weight::Sample(_) => 0.5 * len,
        };
        let threads = if (len as usize) < PARALLEL_FACTOR_MIN {
            1.0
        } else {
            available_threads() as f64
        };
        let factor = DENSE_FLOP_COST * len * len * len / 3.0 / threads / iter_flops;
        (build + factor)
            .max(STAGNATION_MIN as f64)
            .min(usize::MAX as f64 / 2.0) as usize
    }

    /// `K̂ Δ̂ = b̂` (`‖b̂‖ = 1`) by `method` (resolved).
    fn solve(&self, b: &[f64], method: Solver) -> Result<(Vec<f64>, SolveInfo)> {
        match method {
            Solver::Dense => self.solve_dense(b, 0, None),
            Solver::Riccati => self.solve_riccati(b, 0, None),
            _ => self.solve_cg(b),
        }
    }

    /// One update from `f = 0` for a fixed error `e` (deterministic pseudo-random samples on
    /// every output), by the solver a trial's update uses: its [`SolveInfo`] (which solver
    /// answered, its iterations and residual), or the error an update would raise. What it
    /// builds (the preconditioner, a factor, the recycled Krylov space) is kept for the
    /// trials, so a problem no method can solve is reported before the first trial at the
    /// cost of one update.
    pub fn probe(&self) -> Result<SolveInfo> {
        let (ny, nu, n) = (self.j.ny(), self.j.nu(), self.j.n());
        // splitmix64
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let e: Vec<f64> = (0..ny * n)
            .map(|_| {
                state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
                z ^= z >> 31;
                (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect();
        self.update(&vec![0.0; nu * n], &e).map(|(_, info)| info)
    }

    /// The Riccati preconditioner of the realisation (built once; `None` without a
    /// realisation or when the sweep overflows).
    fn riccati_preconditioner(&self) -> Result<Option<Arc<Preconditioner>>> {
        self.riccati
            .get_or_init(|| {
                let Some(r) = &self.realization else {
                    return Ok(None);
                };
                Ok(RiccatiSolver::new(r, &self.we, &self.wfdf, self.j.n())?
                    .map(|s| Arc::new(Preconditioner::Riccati(s))))
            })
            .clone()
    }

    /// CG preconditioned by the Riccati solve; `its` iterations already spent by a CG
    /// attempt that handed over (`fallback` says why). Not converged: the dense solver where
    /// `K` fits the dense limit and CG stopped short of the round-off floor of the products,
    /// else the answer reached (`converged = false`).
    fn solve_riccati(
        &self,
        b: &[f64],
        its: usize,
        fallback: Option<String>,
    ) -> Result<(Vec<f64>, SolveInfo)> {
        let Some(pc) = self.riccati_preconditioner()? else {
            let why = "the Riccati sweep of the realisation overflows float64 (is A unstable?)";
            return match fallback {
                None => self.solve_cg(b),
                Some(f) => self.last_resort(b, its, format!("{f}; {why}")),
            };
        };
        let (x, more, res, stop, _) = self.pcg(b, &pc, None, self.maxiter, true);
        let info = SolveInfo {
            method: Solver::Riccati,
            iterations: its + more,
            residual: res,
            converged: stop == Stop::Converged,
            deflation: 0,
            fallback,
        };
        // at the round-off floor of the products the dense solve (refined against the same
        // products) cannot do better
        if info.converged || stop == Stop::RoundOff || self.dense_bytes() > self.dense_limit().0 {
            return Ok((x, info));
        }
        let why = format!(
            "the Riccati-preconditioned cg stopped at relative residual {res:.3e} > tol = \
             {:.1e} after {more} iterations: {}",
            self.tol,
            stop.describe(self.maxiter, self.maxiter, "the dense solve")
        );
        self.solve_dense(b, info.iterations, Some(why))
    }

    /// After CG gave up (`why`): the dense solver where `K` fits the dense limit, else an
    /// error saying what was reached and how to proceed.
    fn last_resort(&self, b: &[f64], its: usize, why: String) -> Result<(Vec<f64>, SolveInfo)> {
        let (limit, how) = self.dense_limit();
        if self.dense_bytes() <= limit {
            return self.solve_dense(b, its, Some(why));
        }
        let realise = if self.realization.is_none() {
            "give J a state-space realisation (J from ClosedLoop.process_sensitivity or \
             BlockToeplitz.from_lti, or BlockToeplitz(..., realization=(A, B, C, D))), "
        } else {
            ""
        };
        Err(CoreError::Singular {
            message: format!(
                "NormOptimalILC: {why}; the dense fallback needs {}, over the dense limit \
                 ({how}); {realise}or raise Wf, tol or maxiter",
                human_bytes(self.dense_bytes()),
            ),
            groups: Vec::new(),
        })
    }

    fn solve_cg(&self, b: &[f64]) -> Result<(Vec<f64>, SolveInfo)> {
        if let Some(Ok(_)) = self.dense.get() {
            // an earlier fallback left the factor: a dense solve is the cheapest
            return self.solve_dense(
                b,
                0,
                Some("the dense factor of an earlier fallback is cached".into()),
            );
        }
        if let Some(Ok(Some(_))) = self.riccati.get() {
            // an earlier fallback built the Riccati solver: the cheapest from now on
            return self.solve_riccati(
                b,
                0,
                Some("the Riccati solver of an earlier fallback is cached".into()),
            );
        }
        let fits = self.dense_bytes() <= self.dense_limit().0;
        let pc = self.preconditioner();
        let defl = self.recycled.lock().ok().and_then(|g| g.clone());
        // give up once CG has cost about as much as the cheapest fallback
        let iter_flops = self.cg_iteration_flops(Some(&pc));
        let (fallback_cost, fallback) = [
            fits.then(|| (self.dense_budget(&pc) as f64, "the dense solve")),
            self.realization.as_ref().map(|r| {
                let its = RiccatiSolver::build_flops(r, self.j.n()) / iter_flops;
                (its, "the Riccati sweep")
            }),
        ]
        .into_iter()
        .flatten()
        .fold((f64::INFINITY, "the dense solve"), |a, b| {
            if b.0 < a.0 {
                b
            } else {
                a
            }
        });
        let may_fall_back = fallback_cost.is_finite();
        let budget = if may_fall_back {
            (fallback_cost.max(STAGNATION_MIN as f64) as usize).min(self.maxiter)
        } else {
            self.maxiter
        };
        let (x, its, res, stop, store) = self.pcg(b, &pc, defl.as_deref(), budget, may_fall_back);
        if stop == Stop::Converged {
            if defl.is_none() {
                self.recycle(store, its);
            }
            return Ok((
                x,
                SolveInfo {
                    method: Solver::Cg,
                    iterations: its,
                    residual: res,
                    converged: true,
                    deflation: defl.map_or(0, |d| d.dim()),
                    fallback: None,
                },
            ));
        }
        let why = format!(
            "cg stopped at relative residual {res:.3e} > tol = {:.1e} after {its} iterations: {}",
            self.tol,
            stop.describe(self.maxiter, budget, fallback)
        );
        if self.realization.is_some() {
            return self.solve_riccati(b, its, Some(why));
        }
        self.last_resort(b, its, why)
    }

    /// Keep the outlying Ritz vectors of a first solve (once per object).
    fn recycle(&self, store: Option<LanczosStore>, its: usize) {
        let Some(store) = store else { return };
        if its < crate::recycle::MIN_LANCZOS {
            return;
        }
        let len = self.j.nu() * self.j.n();
        let k_max = MAX_VECTORS.min(RECYCLE_MAX_BYTES / Deflation::bytes(len, 1));
        let Some(w) = store.outlying_ritz_vectors(k_max) else {
            return;
        };
        drop(store);
        let (ny, n) = (self.j.ny(), self.j.n());
        // the products K̂ w_c, one column per thread
        let threads = threads_for_work(len.saturating_mul(w.ncols()));
        let cols = par_map(w.ncols(), threads, |c| {
            let col: Vec<f64> = w.col(c).iter().copied().collect();
            let (mut t1, mut t2) = (vec![0.0; ny * n], vec![0.0; ny * n]);
            let mut out = vec![0.0; len];
            self.kmul(&col, &mut out, &mut t1, &mut t2, true);
            out
        });
        let kw = Mat::<f64>::from_fn(len, w.ncols(), |r, c| cols[c][r]);
        if let Some(d) = Deflation::new(w, kw) {
            if let Ok(mut g) = self.recycled.lock() {
                if g.is_none() {
                    *g = Some(Arc::new(d));
                }
            }
        }
    }

    /// Preconditioned CG on `K̂ x = b` (`‖b‖ = 1`): the answer, iterations, true residual,
    /// why it stopped, and (first solves) the Lanczos vectors.
    fn pcg(
        &self,
        b: &[f64],
        pc: &Preconditioner,
        defl: Option<&Deflation>,
        budget: usize,
        may_fall_back: bool,
    ) -> (Vec<f64>, usize, f64, Stop, Option<LanczosStore>) {
        let (ny, n) = (self.j.ny(), self.j.n());
        let len = b.len();
        let (mut t1, mut t2) = (vec![0.0; ny * n], vec![0.0; ny * n]);
        let mut scratch = vec![0.0; len];
        let precond = |r: &[f64], z: &mut [f64], u: &mut [f64]| match defl {
            Some(d) => d.apply(r, z, u, |a, o| pc.apply(a, o)),
            None => pc.apply(r, z),
        };
        let recycling = defl.is_none() && !matches!(pc, Preconditioner::Riccati(_));
        let mut store = recycling.then(|| LanczosStore::new(len));
        let mut x = vec![0.0; len];
        let mut r = b.to_vec();
        if let Some(d) = defl {
            d.start(b, &mut x, &mut r);
        }
        let mut z = vec![0.0; len];
        let mut q = vec![0.0; len];
        let knorm = {
            let g = pc.gain_bound();
            self.we.max_value() * g * g + self.wfdf.max_value()
        };
        // pᵀKp ≥ min(Wf + WΔf)·‖p‖² exactly: below half of that (or at the round-off level of
        // the products where that bound is 0) the computed curvature is round-off
        let tiny = {
            let (floor, bound) = (len as f64 * f64::EPSILON * knorm, self.wfdf.min_value());
            if bound > 0.0 {
                floor.min(0.5 * bound)
            } else {
                floor
            }
        };
        let target = self.tol;
        let mut it = 0;
        let mut res = norm(&r);
        let (mut mark_res, mut mark_it) = (res, 0usize);
        let mut stop: Stop;
        // Outer loop: restart from the true residual whenever the recursive one says "done".
        'outer: loop {
            precond(&r, &mut z, &mut scratch);
            let mut p = z.clone();
            let mut rz = dot(&r, &z);
            let mut rec = norm(&r);
            if let Some(s) = store.as_mut() {
                s.push_vector(&z, rz);
            }
            while rec > target {
                if it >= budget {
                    stop = if it >= self.maxiter {
                        Stop::MaxIter
                    } else {
                        Stop::Budget
                    };
                    break 'outer;
                }
                self.kmul(&p, &mut q, &mut t1, &mut t2, false);
                let pq = dot(&p, &q);
                let pp = dot(&p, &p);
                if !pq.is_finite() || pq <= tiny * pp || rz.is_nan() || rz <= 0.0 {
                    stop = Stop::Breakdown;
                    break 'outer;
                }
                let alpha = rz / pq;
                x.iter_mut().zip(&p).for_each(|(xi, pi)| *xi += alpha * pi);
                r.iter_mut().zip(&q).for_each(|(ri, qi)| *ri -= alpha * qi);
                it += 1;
                rec = norm(&r);
                if rec < 0.5 * mark_res {
                    (mark_res, mark_it) = (rec, it);
                } else if may_fall_back && it - mark_it > STAGNATION_MIN.max(mark_it) {
                    stop = Stop::Stagnated;
                    break 'outer;
                }
                if it % STAGNATION_MIN == 0 && it >= 2 * STAGNATION_MIN && mark_res < 1.0 {
                    // log-linear extrapolation of the best residual so far (pessimistic for
                    // CG's superlinear phase, hence the margin)
                    let predicted = it as f64 * target.ln() / mark_res.ln();
                    if predicted > PREDICTION_MARGIN * budget as f64 {
                        stop = Stop::Predicted(predicted.min(1e18) as usize);
                        break 'outer;
                    }
                }
                if rec <= target {
                    if let Some(s) = store.as_mut() {
                        s.push_coefficients(alpha, 0.0);
                    }
                    break;
                }
                precond(&r, &mut z, &mut scratch);
                let rz_new = dot(&r, &z);
                let beta = rz_new / rz;
                if let Some(s) = store.as_mut() {
                    s.push_coefficients(alpha, beta);
                    s.push_vector(&z, rz_new);
                }
                rz = rz_new;
                p.iter_mut()
                    .zip(&z)
                    .for_each(|(pi, zi)| *pi = zi + beta * *pi);
            }
            if let Some(s) = store.as_mut() {
                s.close();
            }
            let prev = res;
            res = self.residual(b, &x, &mut r);
            if res <= target {
                stop = Stop::Converged;
                break;
            }
            if res >= 0.5 * prev {
                stop = Stop::RoundOff;
                break;
            }
        }
        if stop != Stop::Converged {
            res = self.residual(b, &x, &mut r);
            if res <= target {
                stop = Stop::Converged;
            }
        }
        (x, it, res, stop, store)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toeplitz::Method;

    fn problem(n: usize) -> (BlockToeplitz, Vec<f64>, Vec<f64>) {
        let len = 12;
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
        (j, f, e)
    }

    fn ilc(j: &BlockToeplitz, w: f64, s: Solver) -> NormOptimalIlc {
        NormOptimalIlc::new(
            j.clone(),
            Weight::Channel(vec![w, 2.0 * w, 0.5 * w]),
            Weight::Scalar(1e-3 * w),
            Weight::Scalar(0.1 * w),
            s,
            1e-12,
            None,
        )
        .unwrap()
    }

    #[test]
    fn cg_and_dense_agree_and_match_the_closed_form() {
        let (j, f, e) = problem(40);
        let (fd, id) = ilc(&j, 1.0, Solver::Dense).update(&f, &e).unwrap();
        let (fc, ic) = ilc(&j, 1.0, Solver::Cg).update(&f, &e).unwrap();
        assert_eq!(id.method, Solver::Dense);
        assert_eq!(ic.method, Solver::Cg);
        assert!(ic.converged && ic.iterations > 0, "{ic:?}");
        let scale = norm(&fd);
        for (a, b) in fd.iter().zip(&fc) {
            assert!((a - b).abs() <= 1e-9 * scale, "{a} vs {b}");
        }
        assert_eq!(ilc(&j, 1.0, Solver::Auto).resolved_solver(), Solver::Dense);
    }

    #[test]
    fn weights_scaled_by_one_factor_give_the_same_update() {
        let (j, f, e) = problem(40);
        for s in [Solver::Dense, Solver::Cg] {
            let (want, _) = ilc(&j, 1.0, s).update(&f, &e).unwrap();
            for w in [1e-170, 1e-300, 1e200, 1e300] {
                let (got, info) = ilc(&j, w, s).update(&f, &e).unwrap();
                assert!(info.converged && info.residual > 0.0, "{w}: {info:?}");
                let d = norm(
                    &got.iter()
                        .zip(&want)
                        .map(|(a, b)| a - b)
                        .collect::<Vec<_>>(),
                );
                assert!(d <= 1e-9 * norm(&want), "{s:?} {w}: {d}");
            }
        }
    }

    #[test]
    fn an_unreached_sample_without_wf_is_singular_for_every_solver() {
        // two-sample delay: the last two inputs reach no output
        let j = BlockToeplitz::new(vec![0.0, 0.0, 1.0], 1, 1, 3, 50, 0, Method::Auto).unwrap();
        for s in [Solver::Dense, Solver::Cg] {
            let ilc = NormOptimalIlc::new(
                j.clone(),
                Weight::Scalar(1.0),
                Weight::Scalar(0.0),
                Weight::Scalar(0.0),
                s,
                1e-10,
                None,
            )
            .unwrap();
            let err = ilc.update(&[0.0; 50], &[1.0; 50]).unwrap_err();
            assert!(
                err.to_string()
                    .contains("input channel 0, sample 48 reaches no weighted output sample")
                    && err.to_string().contains("(2 such input samples)"),
                "{err}"
            );
        }
    }
}
