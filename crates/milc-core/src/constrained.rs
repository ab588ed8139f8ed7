//! Constrained ILC: the norm-optimal and basis-function updates (II.4–II.14) subject to
//! per-channel amplitude and rate limits on the next feedforward, and optionally on the
//! predicted error of the next trial, as a convex QP.
//!
//! Both laws minimise the cost (II.4) of the next trial, a convex quadratic
//! `½xᵀHx − gᵀx + const` in their variables x (θ with `H = A` (V.1) for basis ILC, f with
//! `H = K = JᵀWeJ + Wf + WΔf` for norm-optimal ILC), whose unconstrained minimiser `x*` is
//! the update of the unconstrained law; so `g = H x*`. The limits are linear in x through the
//! lifted map `f = Ψx` (Ψ = I for norm-optimal ILC) and the predicted error
//! `e_{j+1} = e_j − J(f_{j+1} − f_j)` (II.1):
//!
//! ```text
//! |f_c(t)| <= amplitude_c                   0 <= t < n
//! |f_c(t) − f_c(t−1)| <= step_c             1 <= t < n
//! |e_{j+1,c}(t)| <= error_c                 0 <= t < n   (rows J·Ψ, centre e_j + J f_j)
//! ```
//!
//! every one a row `|c·x − centre| <= bound`. When `x*` satisfies them it is returned
//! unchanged (the unconstrained update, exactly); otherwise the QP is solved by the
//! interior-point solver Clarabel, and its active set is made exact by a primal-dual
//! active-set iteration (Hintermüller, Ito & Kunisch, SIAM J. Optim. 13, 2003): solve the
//! KKT equations with the active rows as equalities (`[H Caᵀ; Ca 0][x; ν] = [g; da]`, the
//! variables fixed by an amplitude limit of norm-optimal ILC eliminated), then let every
//! violated row enter and every row whose multiplier has the wrong sign leave, at once, until
//! the set no longer changes. When the number of changing rows stops falling for 3 steps, or a
//! set comes back, only one row changes per step from then on (Murty's rule, the safeguard of
//! block principal pivoting, Júdice & Pires 1994); a cycle even then, or 100 steps, end it;
//! the same iteration from the violations of x* is tried next (up to 300 variables), and if
//! neither ends at a point that satisfies every limit and the KKT conditions, Clarabel's
//! answer stands (`method = "interior-point"`), scaled
//! towards `f = 0` onto the limits when only limits on f are set (f = 0 satisfies them, so
//! that QP is always feasible). A regularisation ½Σ ε_j(x_j − x*_j)², ε_j = 1e-12·H_jj, keeps
//! directions the cost does not see at x*.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

use std::collections::HashSet;
use std::sync::Arc;

use crate::basis_ilc::BasisProblem;
use crate::error::{fmt_g, At, CoreError, Result};
use crate::gram::ldexp;

/// Steps of one primal-dual active-set run (each one KKT solve) before it gives up.
const MAX_STEPS: usize = 100;
/// A row enters when it oversteps its limit by more than this fraction of the limit.
const ENTER_TOL: f64 = 1e-10;
/// A row leaves when its multiplier has the wrong sign by more than this fraction of max|g|.
const LEAVE_TOL: f64 = 1e-10;

/// `values`, one per channel (`count` of them), each > 0 or +∞, else an error naming `what`.
pub fn per_channel(what: &str, values: &[f64], count: usize, of: &str) -> Result<()> {
    if values.len() != count {
        return Err(CoreError::invalid(
            what,
            format!(
                "expected {count} limits (one per {of} channel), got {}",
                values.len()
            ),
        ));
    }
    if let Some((c, x)) = values
        .iter()
        .enumerate()
        .find(|(_, x)| x.is_nan() || **x <= 0.0)
    {
        return Err(CoreError::invalid_at(
            what,
            format!("expected limits > 0 (or inf for none), got {x}"),
            At::Channel(c),
        ));
    }
    Ok(())
}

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
        per_channel("amplitude", &amplitude, nu, "input")?;
        per_channel("rate", &step, nu, "input")?;
        Ok(Limits { amplitude, step })
    }

    /// Number of channels.
    pub fn nu(&self) -> usize {
        self.amplitude.len()
    }

    /// The first sample of a lifted f (nu·n) that breaks a limit, checked in the order: a
    /// non-finite value, then the amplitude limits, then the rate limits; within each, the
    /// earliest sample (the lowest channel at a tie). None when f meets every limit.
    pub fn first_violation(&self, f: &[f64], n: usize) -> Option<Violation> {
        let nu = self.nu();
        let at = |c: usize, t: usize| f[c * n + t];
        let first = |test: &dyn Fn(usize, usize) -> bool| {
            (0..n).find_map(|t| (0..nu).find(|&c| test(c, t)).map(|c| (c, t)))
        };
        let peak = |g: &dyn Fn(usize) -> f64| (0..n).map(g).fold(0.0f64, f64::max);
        if let Some((c, t)) = first(&|c, t| !at(c, t).is_finite()) {
            let value = at(c, t);
            return Some(Violation {
                kind: LimitKind::NonFinite,
                channel: c,
                sample: t,
                value,
                limit: f64::INFINITY,
                peak: value,
            });
        }
        if let Some((c, t)) = first(&|c, t| at(c, t).abs() > self.amplitude[c]) {
            return Some(Violation {
                kind: LimitKind::Amplitude,
                channel: c,
                sample: t,
                value: at(c, t),
                limit: self.amplitude[c],
                peak: peak(&|t| at(c, t).abs()),
            });
        }
        let change = |c: usize, t: usize| if t == 0 { 0.0 } else { at(c, t) - at(c, t - 1) };
        if let Some((c, t)) = first(&|c, t| change(c, t).abs() > self.step[c]) {
            return Some(Violation {
                kind: LimitKind::Rate,
                channel: c,
                sample: t,
                value: change(c, t),
                limit: self.step[c],
                peak: peak(&|t| change(c, t).abs()),
            });
        }
        None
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

/// Which limit a [`Violation`] breaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LimitKind {
    /// A NaN or ±Inf value (no limit can hold).
    NonFinite,
    /// `|f_c(t)| > amplitude_c`.
    Amplitude,
    /// `|f_c(t) − f_c(t−1)| > step_c`.
    Rate,
}

impl LimitKind {
    /// `"finite"`, `"amplitude"`, `"rate"`: the name of the limit, as messages start.
    pub fn name(self) -> &'static str {
        match self {
            LimitKind::NonFinite => "finite",
            LimitKind::Amplitude => "amplitude",
            LimitKind::Rate => "rate",
        }
    }
}

/// The first sample of a feedforward that breaks a [`Limits`]: which limit, where, the value
/// there (f, or the change `f(t) − f(t−1)` into sample t), the limit, and the channel's peak
/// of the same quantity.
#[derive(Clone, Debug, PartialEq)]
pub struct Violation {
    pub kind: LimitKind,
    pub channel: usize,
    pub sample: usize,
    pub value: f64,
    pub limit: f64,
    pub peak: f64,
}

impl Violation {
    /// The violation in words, without the limit's name: `"f channel 1 (fy) exceeds 150 at
    /// sample 412 (peak 169.2)"`. `names` are the channels' (none: no name); with `fs` a rate
    /// is written per second (`"/s"`), else per sample.
    pub fn describe(&self, names: &[String], fs: Option<f64>) -> String {
        let c = self.channel;
        let who = match names.get(c) {
            Some(name) => format!("f channel {c} ({name})"),
            None => format!("f channel {c}"),
        };
        let t = self.sample;
        match self.kind {
            LimitKind::NonFinite => format!("{who}, sample {t} is {}", fmt_g(self.value, 6)),
            LimitKind::Amplitude => format!(
                "{who} exceeds {} at sample {t} (peak {})",
                fmt_g(self.limit, 6),
                fmt_g(self.peak, 4)
            ),
            LimitKind::Rate => {
                let (scale, unit) = fs.map_or((1.0, " per sample"), |fs| (fs, "/s"));
                format!(
                    "{who} changes faster than {}{unit} into sample {t} (peak {}{unit})",
                    fmt_g(self.limit * scale, 6),
                    fmt_g(self.peak * scale, 4)
                )
            }
        }
    }
}

/// Per-channel limits on the predicted error of the next trial, `|centre − P x| <= bound`
/// per output channel and sample: `P` (ny·n, k) row-major maps the variables to `J f_{j+1}`
/// (J·Ψ for basis ILC, J for norm-optimal ILC) and `centre = e_j + J f_j` (II.1).
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorLimits {
    coef: Vec<f64>,
    centre: Vec<f64>,
    bound: Vec<f64>,
}

impl ErrorLimits {
    /// `coef` (ny·n × k row-major), `centre` (ny·n, lifted) and one bound per output channel
    /// (> 0 or +∞).
    pub fn new(
        ny: usize,
        n: usize,
        k: usize,
        coef: Vec<f64>,
        centre: Vec<f64>,
        bound: Vec<f64>,
    ) -> Result<Self> {
        per_channel("error", &bound, ny, "output")?;
        if coef.len() != ny * n * k || centre.len() != ny * n {
            return Err(CoreError::invalid(
                "error",
                format!(
                    "expected a map of {ny}·{n}×{k} values and {ny}·{n} centres, got {} and {}",
                    coef.len(),
                    centre.len()
                ),
            ));
        }
        if let Some(i) = coef.iter().chain(&centre).position(|v| !v.is_finite()) {
            return Err(CoreError::invalid(
                "error",
                format!("the predicted error is not finite (value {i})"),
            ));
        }
        Ok(ErrorLimits {
            coef,
            centre,
            bound,
        })
    }

    /// Number of output channels.
    pub fn ny(&self) -> usize {
        self.bound.len()
    }

    /// The worst violation `max(|centre − P x| − bound, 0)`.
    fn violation(&self, x: &[f64]) -> f64 {
        let k = x.len();
        let n = self.centre.len() / self.ny().max(1);
        let mut worst = 0.0f64;
        for (r, c) in self.centre.iter().enumerate() {
            let b = self.bound[r / n.max(1)];
            if b.is_finite() {
                let v = dot(&self.coef[r * k..(r + 1) * k], x) - c;
                worst = worst.max(v.abs() - b);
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
    /// lower one, 0 where inactive; `H x − g + Ψᵀ(ν_amp + Dᵀν_rate) + Pᵀν_err = 0`.
    pub amplitude_multipliers: Vec<f64>,
    /// Multipliers of the rate limits, lifted (nu·n), entry t for `f(t) − f(t−1)` (t = 0: 0).
    pub rate_multipliers: Vec<f64>,
    /// Multipliers of the error limits, lifted (ny·n), of the rows `P x − centre`: > 0 where
    /// the predicted error is at its lower limit (`P x − centre = +bound`).
    pub error_multipliers: Vec<f64>,
    /// Number of active limits.
    pub active: usize,
    /// `"unconstrained"` (no limit binds: x = x*), `"polished"` (exact KKT solution) or
    /// `"interior-point"` (Clarabel's answer).
    pub method: &'static str,
    /// Clarabel's iterations (0 when it did not run).
    pub iterations: u32,
    /// KKT solves of the active-set iteration.
    pub steps: usize,
}

/// One limit row: `|coef·x − centre| <= bound`, its kind (0 amplitude, 1 rate, 2 error),
/// lifted index, and the variable it fixes when it is a plain bound on one (`coef = e_j`).
struct Row {
    coef: Vec<f64>,
    centre: f64,
    bound: f64,
    kind: u8,
    at: usize,
    var: Option<usize>,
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

fn rows(
    psi: Option<&[f64]>,
    k: usize,
    n: usize,
    limits: &Limits,
    error: Option<&ErrorLimits>,
) -> Vec<Row> {
    let row = |r: usize| psi_row(psi, r, k);
    let mut out = Vec::new();
    for c in 0..limits.nu() {
        if limits.amplitude[c].is_finite() {
            for t in 0..n {
                out.push(Row {
                    coef: row(c * n + t),
                    centre: 0.0,
                    bound: limits.amplitude[c],
                    kind: 0,
                    at: c * n + t,
                    var: psi.is_none().then_some(c * n + t),
                });
            }
        }
        if limits.step[c].is_finite() {
            for t in 1..n {
                let (a, b) = (row(c * n + t), row(c * n + t - 1));
                out.push(Row {
                    coef: a.iter().zip(&b).map(|(x, y)| x - y).collect(),
                    centre: 0.0,
                    bound: limits.step[c],
                    kind: 1,
                    at: c * n + t,
                    var: None,
                });
            }
        }
    }
    if let Some(err) = error {
        for (r, &centre) in err.centre.iter().enumerate() {
            let bound = err.bound[r / n];
            if bound.is_finite() {
                out.push(Row {
                    coef: err.coef[r * k..(r + 1) * k].to_vec(),
                    centre,
                    bound,
                    kind: 2,
                    at: r,
                    var: None,
                });
            }
        }
    }
    out
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Minimise `½xᵀHx − (Hx*)ᵀx` subject to the limits on `f = Ψx` and, optionally, on the
/// predicted error.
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
    error: Option<&ErrorLimits>,
) -> Result<Constrained> {
    let k = x_star.len();
    let nu = limits.nu();
    let psi_len = psi.map_or(k * k, <[f64]>::len);
    if psi_len != nu * n * k || (psi.is_none() && k != nu * n) {
        return Err(CoreError::invalid(
            "psi",
            format!("the constrained update's Ψ has {psi_len} values for {nu}·{n}×{k}"),
        ));
    }
    let ny = error.map_or(0, ErrorLimits::ny);
    if let Some(err) = error {
        if err.coef.len() != ny * n * k {
            return Err(CoreError::invalid(
                "error",
                format!(
                    "expected a map of {ny}·{n}×{k} values, got {}",
                    err.coef.len()
                ),
            ));
        }
    }
    let f_of = |x: &[f64]| -> Vec<f64> {
        match psi {
            Some(p) => (0..nu * n)
                .map(|r| dot(&p[r * k..(r + 1) * k], x))
                .collect(),
            None => x.to_vec(),
        }
    };
    let empty = |x: Vec<f64>, method, iterations, steps| Constrained {
        x,
        amplitude_multipliers: vec![0.0; nu * n],
        rate_multipliers: vec![0.0; nu * n],
        error_multipliers: vec![0.0; ny * n],
        active: 0,
        method,
        iterations,
        steps,
    };
    let err_violation = error.map_or(0.0, |e| e.violation(x_star));
    if limits.violation(&f_of(x_star), n) <= 0.0 && err_violation <= 0.0 {
        return Ok(empty(x_star.to_vec(), "unconstrained", 0, 0));
    }
    let h = h()?;
    if h.len() != k * k {
        return Err(CoreError::invalid(
            "H",
            format!(
                "the constrained update's H has {} values for {k} variables",
                h.len()
            ),
        ));
    }
    // ½Σ ε_j (x_j − x*_j)² with ε_j = 1e-12·H_jj (1e-12·max diag(H) where H_jj = 0) pins
    // the directions the cost does not see (basis columns that are zero on the task) at x*,
    // and leaves the others unchanged to about 1e-12 relative, however many decades apart
    // the variables' scales are
    let dmax = (0..k).map(|i| h[i * k + i]).fold(0.0f64, f64::max);
    let eps: Vec<f64> = (0..k)
        .map(|i| {
            1e-12
                * if h[i * k + i] > 0.0 {
                    h[i * k + i]
                } else {
                    dmax
                }
        })
        .collect();
    let hm = Mat::from_fn(k, k, |i, j| {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        h[c * k + r] + if i == j { eps[i] } else { 0.0 }
    });
    let g: Vec<f64> = (0..k)
        .map(|i| (0..k).map(|j| hm[(i, j)] * x_star[j]).sum())
        .collect();
    let lim = rows(psi, k, n, limits, error);
    check_resolvable(&lim, x_star, n)?;
    let m = lim.len();
    let ip = interior_point(&hm, &g, x_star, &lim, error.is_some())?;
    let iterations = ip.iterations;
    let finish = |x: Vec<f64>, nu_rows: &[f64], method, steps| {
        let mut out = empty(x, method, iterations, steps);
        for (i, r) in lim.iter().enumerate() {
            if nu_rows[i] != 0.0 {
                out.active += 1;
            }
            match r.kind {
                0 => out.amplitude_multipliers[r.at] = nu_rows[i],
                1 => out.rate_multipliers[r.at] = nu_rows[i],
                _ => out.error_multipliers[r.at] = nu_rows[i],
            }
        }
        out
    };
    // the active set read from the interior-point answer (its multipliers, or on a limit)
    let zmax = ip.nu.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    let start: Vec<i8> = (0..m)
        .map(|i| {
            let v = dot(&lim[i].coef, &ip.x) - lim[i].centre;
            if ip.nu[i].abs() > 1e-7 * zmax.max(f64::MIN_POSITIVE) {
                ip.nu[i].signum() as i8
            } else if (lim[i].bound - v.abs()) <= 1e-9 * lim[i].bound {
                v.signum() as i8
            } else {
                0
            }
        })
        .collect();
    // of rows that are linearly dependent at their limits, the ones with the largest
    // multipliers
    let mut order: Vec<usize> = (0..m).filter(|&i| start[i] != 0).collect();
    order.sort_by(|&a, &b| ip.nu[b].abs().total_cmp(&ip.nu[a].abs()));
    let keep = independent_rows(&lim, &order, k);
    let mut start_set = vec![0i8; m];
    keep.iter().for_each(|&i| start_set[i] = start[i]);
    let mut steps = 0;
    let (found, more) = active_set(&hm, &g, &lim, start_set);
    steps += more;
    let found = found.or_else(|| {
        // from the rows x* oversteps (each step a dense factorisation: small problems only)
        if k > 300 {
            return None;
        }
        let (found, more) = active_set(&hm, &g, &lim, vec![0; m]);
        steps += more;
        found
    });
    if let Some((x, nu_rows)) = found {
        return Ok(finish(x, &nu_rows, "polished", steps));
    }
    let mut x_ip = ip.x;
    if error.is_none() {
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
        x_ip.iter_mut().for_each(|v| *v *= lambda);
    }
    let cleaned: Vec<f64> = (0..m)
        .map(|i| {
            let v = dot(&lim[i].coef, &x_ip) - lim[i].centre;
            if (lim[i].bound - v.abs()) <= 1e-3 * lim[i].bound && ip.nu[i] * v > 0.0 {
                ip.nu[i]
            } else {
                0.0
            }
        })
        .collect();
    Ok(finish(x_ip, &cleaned, "interior-point", steps))
}

/// The smallest limit, relative to its row's size at the unconstrained update
/// (`Σ|c_j x*_j| + |centre|`), that the QP resolves in float64; a smaller one is an error
/// naming it (the QP's rows are scaled by their limits).
pub const LIMIT_RTOL: f64 = 1e-100;

fn check_resolvable(lim: &[Row], x_star: &[f64], n: usize) -> Result<()> {
    for r in lim {
        let size = r
            .coef
            .iter()
            .zip(x_star)
            .map(|(c, x)| (c * x).abs())
            .sum::<f64>()
            + r.centre.abs();
        if r.bound < LIMIT_RTOL * size {
            let what = ["amplitude", "rate", "error"][usize::from(r.kind.min(2))];
            return Err(CoreError::invalid(
                what,
                format!(
                    "the limit {:e} at channel {} is below {LIMIT_RTOL:e} of the \
                 unconstrained update there ({size:e}), more than float64 resolves: give the \
                 limit in the units of the signal it bounds",
                    r.bound,
                    r.at / n.max(1)
                ),
            ));
        }
    }
    Ok(())
}

/// The constrained basis-ILC update of `problem`, solved in its equilibrated variables
/// `φ = Sθ` (see [`crate::basis_ilc`]) so that columns in units decades apart, and weights
/// anywhere in float64, give the answer of the unscaled problem scaled back exactly:
/// `theta_star` the unconstrained update, `psi` the next basis row-major (nu·n, k), `error`
/// the limits on the predicted error with their map in θ's units. The answer (θ and the
/// multipliers) is in the units given; an error names what float64 cannot hold.
pub fn basis_constrained_update(
    problem: &BasisProblem,
    theta_star: &[f64],
    psi: &[f64],
    limits: &Limits,
    error: Option<&ErrorLimits>,
) -> Result<Constrained> {
    let (k, n) = (problem.ntheta(), problem.n());
    let exps = problem.column_exponents();
    if theta_star.len() != k {
        return Err(CoreError::shape(
            "theta",
            format!("({k},)"),
            format!("({},)", theta_star.len()),
        ));
    }
    let per_column = |m: &[f64]| -> Vec<f64> {
        m.chunks(k)
            .flat_map(|row| row.iter().zip(exps).map(|(&v, &e)| ldexp(v, -e)))
            .collect()
    };
    let psi_s = per_column(psi);
    let error_s = error.map(|e| ErrorLimits {
        coef: per_column(&e.coef),
        centre: e.centre.clone(),
        bound: e.bound.clone(),
    });
    let x_star: Vec<f64> = theta_star
        .iter()
        .zip(exps)
        .map(|(&t, &e)| ldexp(t, e))
        .collect();
    if let Some(i) = x_star.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::invalid(
            "theta",
            format!(
                "θ[{i}] = {:e} times its column's scale overflows float64",
                theta_star[i]
            ),
        ));
    }
    let a = Arc::new(problem.equilibrated_a());
    let mut out = constrained_update(|| Ok(a), &x_star, Some(&psi_s), n, limits, error_s.as_ref())?;
    for (x, &e) in out.x.iter_mut().zip(exps) {
        *x = ldexp(*x, -e);
    }
    let p = problem.weight_exponent();
    for v in out
        .amplitude_multipliers
        .iter_mut()
        .chain(out.rate_multipliers.iter_mut())
        .chain(out.error_multipliers.iter_mut())
    {
        *v = ldexp(*v, p);
    }
    let bad = out.x.iter().position(|v| !v.is_finite());
    if let Some(i) = bad {
        return Err(CoreError::invalid(
            "theta",
            format!(
                "the constrained θ[{i}] ({:?}) overflows float64 in the units given",
                problem.names()[i]
            ),
        ));
    }
    let nonfinite = |v: &[f64]| v.iter().any(|x| !x.is_finite());
    if nonfinite(&out.amplitude_multipliers)
        || nonfinite(&out.rate_multipliers)
        || nonfinite(&out.error_multipliers)
    {
        return Err(CoreError::invalid(
            "weights",
            "the constrained update's multipliers overflow float64 in the units of the \
             weights given (the weights times the columns' scales): rescale the weights",
        ));
    }
    Ok(out)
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

/// A solution: the variables x and one multiplier per row.
type Solution = (Vec<f64>, Vec<f64>);

/// Clarabel's answer: x, the row multipliers ν (> 0 at the upper side) and its iterations.
struct InteriorPoint {
    x: Vec<f64>,
    nu: Vec<f64>,
    iterations: u32,
}

fn interior_point(
    hm: &Mat<f64>,
    g: &[f64],
    x_star: &[f64],
    lim: &[Row],
    with_error: bool,
) -> Result<InteriorPoint> {
    let k = g.len();
    let m = lim.len();
    // Clarabel's tolerances are partly absolute: the QP is handed over in units where the
    // cost's curvature is 1 in every variable and x* and the limits are of order 1 (the
    // variables of a basis can differ by many decades). x_j = s·d_j·w_j with d_j =
    // diag(H)_j^-½ and s = max_j |x*_j/d_j|, each row divided by its bound, the cost by
    // σ = s²; then ν = σ·z / bound for the multipliers z of the scaled rows.
    let d = crate::factor::jacobi_scaling(hm);
    let sx = (0..k).fold(0.0f64, |acc, j| acc.max((x_star[j] / d[j]).abs()));
    let sx = if sx > 0.0 && sx.is_finite() { sx } else { 1.0 };
    let sigma = sx * sx;
    // Clarabel: min ½wᵀPw + qᵀw, A w + s = b, s >= 0 with P = DHD, A = [C; −C]·s·D/bound,
    // b = [centre/bound + 1; 1 − centre/bound]
    let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
    for j in 0..k {
        for i in 0..=j {
            let v = hm[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(d[i] * v * d[j]);
            }
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(k, k, colptr, rowval, nzval);
    let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
    for j in 0..k {
        let cj = sx * d[j];
        for (i, r) in lim.iter().enumerate() {
            if r.coef[j] != 0.0 {
                rowval.push(i);
                nzval.push(r.coef[j] * cj / r.bound);
            }
        }
        for (i, r) in lim.iter().enumerate() {
            if r.coef[j] != 0.0 {
                rowval.push(m + i);
                nzval.push(-r.coef[j] * cj / r.bound);
            }
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(2 * m, k, colptr, rowval, nzval);
    let b: Vec<f64> = lim
        .iter()
        .map(|r| r.centre / r.bound + 1.0)
        .chain(lim.iter().map(|r| 1.0 - r.centre / r.bound))
        .collect();
    let q: Vec<f64> = (0..k).map(|j| -g[j] * d[j] / sx).collect();
    let cones = [SupportedConeT::NonnegativeConeT(2 * m)];
    // tight tolerances first (the active set is read from this answer); Clarabel's defaults
    // when that stalls
    let mut iterations = 0;
    let mut solver = None;
    for tight in [true, false] {
        let mut settings = DefaultSettingsBuilder::default();
        settings.verbose(false).max_iter(200);
        if tight {
            settings
                .tol_gap_abs(1e-11)
                .tol_gap_rel(1e-11)
                .tol_feas(1e-11)
                .tol_ktratio(1e-9);
        }
        let settings = settings.build().map_err(|e| {
            CoreError::invalid("limits", format!("the constrained update's QP: {e}"))
        })?;
        let mut run = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).map_err(|e| {
            CoreError::invalid("limits", format!("the constrained update's QP: {e:?}"))
        })?;
        run.solve();
        iterations += run.solution.iterations;
        let solved = matches!(run.solution.status, SolverStatus::Solved);
        solver = Some(run);
        if solved {
            break;
        }
    }
    let solver = solver.expect("one run");
    let sol = &solver.solution;
    if with_error
        && matches!(
            sol.status,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
        )
    {
        return Err(CoreError::invalid(
            "error",
            "no feedforward within the amplitude and rate limits keeps the predicted error \
             within its limits",
        ));
    }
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
    // multipliers of Cx <= hi and −Cx <= −lo: ν = z_hi − z_lo, in the QP's units
    Ok(InteriorPoint {
        x: sol.x.iter().zip(&d).map(|(w, dj)| w * sx * dj).collect(),
        nu: (0..m)
            .map(|i| (sol.z[i] - sol.z[m + i]) * sigma / lim[i].bound)
            .collect(),
        iterations,
    })
}

/// The primal-dual active-set iteration from `side` (per row: +1 at its upper limit, −1 at
/// its lower one, 0 inactive): the solution (x, ν per row) if it ends at a point that meets
/// every limit and the KKT conditions, and the KKT solves it took.
fn active_set(
    h: &Mat<f64>,
    g: &[f64],
    lim: &[Row],
    mut side: Vec<i8>,
) -> (Option<Solution>, usize) {
    let gmax = g.iter().fold(1e-300f64, |s, v| s.max(v.abs()));
    let mut seen: HashSet<Vec<i8>> = HashSet::new();
    let mut single_seen: HashSet<Vec<i8>> = HashSet::new();
    let (mut best, mut budget, mut single) = (usize::MAX, 3usize, false);
    for step in 1..=MAX_STEPS {
        let Some((x, nu)) = kkt_solve(h, g, lim, &side) else {
            return (None, step);
        };
        let next: Vec<i8> = lim
            .iter()
            .enumerate()
            .map(|(i, r)| {
                if side[i] != 0 {
                    // a multiplier pulling the wrong way: the row leaves
                    if nu[i] * f64::from(side[i]) < -LEAVE_TOL * gmax {
                        0
                    } else {
                        side[i]
                    }
                } else {
                    // a violated row enters
                    let v = dot(&r.coef, &x) - r.centre;
                    if v.abs() > r.bound * (1.0 + ENTER_TOL) {
                        v.signum() as i8
                    } else {
                        0
                    }
                }
            })
            .collect();
        if next == side {
            return (accept(h, g, lim, &side, x, nu), step);
        }
        // the rows that change; while their number falls, all change at once, else (or on a
        // set met before) only the last of them (Murty's rule: finite for a positive
        // definite H, Júdice & Pires' safeguard of block principal pivoting)
        let changes: Vec<usize> = (0..lim.len()).filter(|&i| next[i] != side[i]).collect();
        if changes.len() < best {
            best = changes.len();
            budget = 3;
        } else {
            budget = budget.saturating_sub(1);
        }
        if single || budget == 0 || seen.contains(&next) {
            single = true;
            let i = *changes.last().expect("a change");
            seen.insert(side.clone());
            side[i] = next[i];
            if single_seen.contains(&side) {
                return (None, step); // a cycle even one row at a time
            }
            single_seen.insert(side.clone());
        } else {
            seen.insert(std::mem::replace(&mut side, next));
        }
    }
    (None, MAX_STEPS)
}

/// The converged iterate if it meets the limits and the KKT conditions (multipliers of the
/// wrong sign within the tolerance set to 0).
fn accept(
    h: &Mat<f64>,
    g: &[f64],
    lim: &[Row],
    side: &[i8],
    x: Vec<f64>,
    mut nu: Vec<f64>,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let k = g.len();
    for (v, &s) in nu.iter_mut().zip(side) {
        if *v * f64::from(s) <= 0.0 {
            *v = 0.0;
        }
    }
    let feasible = lim.iter().all(|r| {
        let v = dot(&r.coef, &x) - r.centre;
        v.abs() <= r.bound * (1.0 + ENTER_TOL)
    });
    // stationarity H x − g + Cᵀν = 0 (a singular KKT matrix gives garbage)
    let mut grad: Vec<f64> = (0..k)
        .map(|i| (0..k).map(|j| h[(i, j)] * x[j]).sum::<f64>() - g[i])
        .collect();
    for (r, v) in lim.iter().zip(&nu) {
        if *v != 0.0 {
            grad.iter_mut().zip(&r.coef).for_each(|(a, c)| *a += c * v);
        }
    }
    // relative to the terms that make it up: |g| and |H_ij x_j|
    let mut scale = g.iter().fold(1e-300f64, |s, v| s.max(v.abs()));
    for i in 0..k {
        for j in 0..k {
            scale = scale.max((h[(i, j)] * x[j]).abs());
        }
    }
    let res = grad.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    (feasible && res <= 1e-9 * scale).then_some((x, nu))
}

/// The KKT equations `H x − g + Caᵀν = 0`, `Ca x = centre + side·bound` on the active rows:
/// (x, ν per row, 0 where inactive), None if H is not positive definite on the free
/// variables or the answer is not finite.
///
/// A row that is a plain bound (`var`) fixes its variable, which is eliminated; the other
/// active rows G are solved through the Schur complement `S = C_G H_FF⁻¹ C_Gᵀ` on the free
/// variables F, rows dependent on those before them (a pivot below 1e-12 of S's largest
/// diagonal) getting ν = 0.
fn kkt_solve(h: &Mat<f64>, g: &[f64], lim: &[Row], side: &[i8]) -> Option<(Vec<f64>, Vec<f64>)> {
    let k = g.len();
    let target = |i: usize| lim[i].centre + f64::from(side[i]) * lim[i].bound;
    let mut fixed: Vec<Option<f64>> = vec![None; k];
    let mut general = Vec::new();
    for (i, r) in lim.iter().enumerate() {
        if side[i] == 0 {
            continue;
        }
        match r.var {
            Some(j) => fixed[j] = Some(target(i)),
            None => general.push(i),
        }
    }
    let free: Vec<usize> = (0..k).filter(|&j| fixed[j].is_none()).collect();
    let nf = free.len();
    let ng = general.len();
    let mut x: Vec<f64> = fixed.iter().map(|v| v.unwrap_or(0.0)).collect();
    let mut nu = vec![0.0; lim.len()];
    if nf > 0 {
        // H_FF x_F + C_Gᵀ ν_G = g_F − H_FB x_B,  C_G x_F = target − C_GB x_B
        let rhs = Mat::from_fn(nf, 1, |a, _| {
            let i = free[a];
            g[i] - (0..k)
                .filter_map(|j| fixed[j].map(|v| h[(i, j)] * v))
                .sum::<f64>()
        });
        let cg = Mat::from_fn(ng, nf, |a, b| lim[general[a]].coef[free[b]]);
        let d: Vec<f64> = general
            .iter()
            .map(|&i| {
                target(i)
                    - (0..k)
                        .filter_map(|j| fixed[j].map(|v| lim[i].coef[j] * v))
                        .sum::<f64>()
            })
            .collect();
        let hff = Mat::from_fn(nf, nf, |a, b| h[(free[a], free[b])]);
        let llt = hff.llt(Side::Lower).ok()?;
        let w = llt.solve(cg.transpose()); // H_FF⁻¹ C_Gᵀ (nf × ng)
        let schur = Pivoted::new(&cg * &w, nf);
        // [H_FF C_Gᵀ; C_G 0][x_F; ν_G] = [r1; r2] through the Schur complement
        let block = |r1: &[f64], r2: &[f64]| -> (Vec<f64>, Vec<f64>) {
            let y = llt.solve(Mat::from_fn(nf, 1, |a, _| r1[a]));
            let rs: Vec<f64> = (0..ng)
                .map(|a| (0..nf).map(|b| cg[(a, b)] * y[(b, 0)]).sum::<f64>() - r2[a])
                .collect();
            let nug = schur.solve(&rs);
            let xf = (0..nf)
                .map(|a| y[(a, 0)] - (0..ng).map(|c| w[(a, c)] * nug[c]).sum::<f64>())
                .collect();
            (xf, nug)
        };
        let r1: Vec<f64> = (0..nf).map(|a| rhs[(a, 0)]).collect();
        let (mut xf, mut nug) = block(&r1, &d);
        // two steps of iterative refinement: the rows hold to rounding on ill-conditioned H
        for _ in 0..2 {
            let res1: Vec<f64> = (0..nf)
                .map(|a| {
                    r1[a]
                        - (0..nf).map(|b| hff[(a, b)] * xf[b]).sum::<f64>()
                        - (0..ng).map(|c| cg[(c, a)] * nug[c]).sum::<f64>()
                })
                .collect();
            let res2: Vec<f64> = (0..ng)
                .map(|c| d[c] - (0..nf).map(|b| cg[(c, b)] * xf[b]).sum::<f64>())
                .collect();
            let (dx, dn) = block(&res1, &res2);
            xf.iter_mut().zip(&dx).for_each(|(v, e)| *v += e);
            nug.iter_mut().zip(&dn).for_each(|(v, e)| *v += e);
        }
        for (c, &i) in general.iter().enumerate() {
            nu[i] = nug[c];
        }
        for (a, &j) in free.iter().enumerate() {
            x[j] = xf[a];
        }
    } else if ng > 0 {
        // every variable fixed: the other rows cannot move anything
        general.iter().for_each(|&i| nu[i] = 0.0);
    }
    // the multipliers of the bounds from stationarity on their variables
    for (i, r) in lim.iter().enumerate() {
        if let (Some(j), true) = (r.var, side[i] != 0) {
            let hx: f64 = (0..k).map(|c| h[(j, c)] * x[c]).sum();
            let cg: f64 = general.iter().map(|&q| lim[q].coef[j] * nu[q]).sum();
            nu[i] = g[j] - hx - cg;
        }
    }
    x.iter()
        .chain(&nu)
        .all(|v| v.is_finite())
        .then_some((x, nu))
}

/// `S ν = r` for a symmetric positive semi-definite S by Cholesky with diagonal pivoting; the
/// rows whose pivot falls below 1e-12 of S's largest diagonal (dependent on the rows pivoted
/// before them), and those beyond the first `max_rank`, get ν = 0.
struct Pivoted {
    a: Mat<f64>,
    perm: Vec<usize>,
    rank: usize,
}

impl Pivoted {
    fn new(mut a: Mat<f64>, max_rank: usize) -> Pivoted {
        let m = a.nrows();
        let mut perm: Vec<usize> = (0..m).collect();
        let dmax = (0..m).map(|i| a[(i, i)]).fold(0.0f64, f64::max);
        let mut rank = 0;
        while rank < m {
            let (q, piv) = (rank..m)
                .map(|i| (i, a[(i, i)]))
                .max_by(|p, q| p.1.total_cmp(&q.1))
                .expect("rows left");
            // at most one independent row per free variable
            if piv.is_nan() || piv <= 1e-12 * dmax || rank == max_rank {
                break;
            }
            if q != rank {
                perm.swap(rank, q);
                for c in 0..m {
                    let t = a[(rank, c)];
                    a[(rank, c)] = a[(q, c)];
                    a[(q, c)] = t;
                }
                for c in 0..m {
                    let t = a[(c, rank)];
                    a[(c, rank)] = a[(c, q)];
                    a[(c, q)] = t;
                }
            }
            let l = piv.sqrt();
            a[(rank, rank)] = l;
            for i in rank + 1..m {
                a[(i, rank)] /= l;
            }
            for j in rank + 1..m {
                let ljr = a[(j, rank)];
                for i in j..m {
                    let v = a[(i, rank)] * ljr;
                    a[(i, j)] -= v;
                }
                // keep the upper triangle in step for the pivot search and swaps
                for i in j + 1..m {
                    a[(j, i)] = a[(i, j)];
                }
            }
            rank += 1;
        }
        Pivoted { a, perm, rank }
    }

    /// ν for the right-hand side r: L₁₁ L₁₁ᵀ ν₁ = r₁ on the pivoted rows, 0 elsewhere.
    fn solve(&self, r: &[f64]) -> Vec<f64> {
        let (perm, rank, m) = (&self.perm, self.rank, r.len());
        let mut z: Vec<f64> = (0..rank).map(|i| r[perm[i]]).collect();
        crate::factor::cholesky_solve_in_place(&self.a, &mut z);
        let mut out = vec![0.0; m];
        for i in 0..rank {
            out[perm[i]] = z[i];
        }
        out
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
        let out =
            constrained_update(|| Ok(Arc::clone(&h)), &[2.0, 0.5], None, 1, &lim, None).unwrap();
        assert_eq!(out.method, "polished");
        assert!((out.x[0] - 1.0).abs() < 1e-14 && (out.x[1] - 0.5).abs() < 1e-14);
        assert!((out.amplitude_multipliers[0] - 1.0).abs() < 1e-10); // (1 + ε)(2 − 1)
        assert_eq!(out.active, 1);
        let free =
            constrained_update(|| Ok(Arc::clone(&h)), &[0.3, -0.2], None, 1, &lim, None).unwrap();
        assert_eq!((free.method, free.x), ("unconstrained", vec![0.3, -0.2]));
    }

    #[test]
    fn dependent_active_rows_share_one_multiplier() {
        // one variable θ, f = (θ, θ): both amplitude rows bind at θ = 1 and are the same row
        let lim = Limits::new(1, vec![1.0], vec![f64::INFINITY]).unwrap();
        let h = Arc::new(vec![2.0]);
        let psi = [1.0, 1.0];
        let out =
            constrained_update(|| Ok(Arc::clone(&h)), &[3.0], Some(&psi), 2, &lim, None).unwrap();
        assert_eq!(out.method, "polished");
        assert!((out.x[0] - 1.0).abs() < 1e-14);
        // stationarity: 2(θ − 3) + ν₀ + ν₁ = 0, one of them carries it all
        let total: f64 = out.amplitude_multipliers.iter().sum();
        assert!((total - 4.0).abs() < 1e-9, "{total}");
        assert_eq!(out.active, 1);
    }

    #[test]
    fn many_bounds_and_rates_at_once() {
        // H = I, x* alternating ±3 around a ramp: every sample at its amplitude or rate limit
        let n = 50;
        let lim = Limits::new(1, vec![1.0], vec![0.5]).unwrap();
        let x_star: Vec<f64> = (0..n)
            .map(|t| if t % 2 == 0 { 3.0 } else { -3.0 })
            .collect();
        let mut h = vec![0.0; n * n];
        (0..n).for_each(|i| h[i * n + i] = 1.0);
        let h = Arc::new(h);
        let out = constrained_update(|| Ok(Arc::clone(&h)), &x_star, None, n, &lim, None).unwrap();
        assert_eq!(out.method, "polished");
        assert!(lim.violation(&out.x, n) <= 1e-12);
        assert!(out.active >= n / 2, "{}", out.active);
        // stationarity x − x* + ν_amp + Dᵀν_rate = 0
        for t in 0..n {
            let mut r = out.x[t] - x_star[t] + out.amplitude_multipliers[t];
            r += out.rate_multipliers[t];
            if t + 1 < n {
                r -= out.rate_multipliers[t + 1];
            }
            assert!(r.abs() < 1e-9, "sample {t}: {r}");
        }
    }

    #[test]
    fn first_violation_finds_the_earliest_sample_of_each_kind_in_order() {
        let lim = Limits::new(2, vec![2.0, 1.0], vec![f64::INFINITY, 0.5]).unwrap();
        let n = 4;
        // channel 0: 0, 1, 2.5, 0; channel 1: 0, 0.2, 0.9, -0.8 (amplitude ok, steps 0.7, 1.7)
        let f = [0.0, 1.0, 2.5, 0.0, 0.0, 0.2, 0.9, -0.8];
        let v = lim.first_violation(&f, n).unwrap();
        assert_eq!(
            (v.kind, v.channel, v.sample, v.value, v.peak),
            (LimitKind::Amplitude, 0, 2, 2.5, 2.5)
        );
        let names = ["fx".to_string(), "fy".to_string()];
        assert_eq!(
            v.describe(&names, None),
            "f channel 0 (fx) exceeds 2 at sample 2 (peak 2.5)"
        );
        let f = [0.0, 1.0, 1.5, 0.0, 0.0, 0.2, 0.9, -0.8];
        let v = lim.first_violation(&f, n).unwrap();
        assert_eq!((v.kind, v.channel, v.sample), (LimitKind::Rate, 1, 2));
        assert!((v.peak - 1.7).abs() < 1e-15);
        assert_eq!(
            v.describe(&names, Some(10.0)),
            "f channel 1 (fy) changes faster than 5/s into sample 2 (peak 17/s)"
        );
        let f = [0.0, 1.0, 1.5, 0.0, 0.0, f64::NAN, 0.9, 9.0];
        let v = lim.first_violation(&f, n).unwrap();
        assert_eq!((v.kind, v.channel, v.sample), (LimitKind::NonFinite, 1, 1));
        assert_eq!(v.describe(&[], None), "f channel 1, sample 1 is nan");
        assert!(lim
            .first_violation(&[0.0, 1.0, 1.5, 1.5, 0.0, 0.2, 0.6, 0.9], n)
            .is_none());
    }

    #[test]
    fn limits_reject_bad_values() {
        assert!(Limits::new(2, vec![1.0], vec![1.0, 1.0]).is_err());
        assert!(Limits::new(1, vec![0.0], vec![1.0]).is_err());
        assert!(Limits::new(1, vec![f64::NAN], vec![1.0]).is_err());
        assert!(ErrorLimits::new(1, 2, 1, vec![1.0; 2], vec![0.0; 2], vec![-1.0]).is_err());
        assert!(ErrorLimits::new(1, 2, 1, vec![1.0; 3], vec![0.0; 2], vec![1.0]).is_err());
        assert!(ErrorLimits::new(1, 2, 1, vec![f64::NAN; 2], vec![0.0; 2], vec![1.0]).is_err());
    }
}
