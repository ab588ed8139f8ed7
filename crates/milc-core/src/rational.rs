//! Rational basis functions `f = A(θ_a)⁻¹ Ψ θ_b` and their learning law: the inner SK/IV
//! iteration of one update (Steiglitz–McBride / Sanathanan–Koerner and instrumental
//! variables, after Bolder & Oomen 2015 and van Zundert, Bolder & Oomen 2016), minimising the
//! cost (II.4) of the next trial with the error model (II.4)–(II.6) `e(θ) = y − J f(θ)`.
//!
//! The denominator `A(θ_a) = base + Σ_k θ_a,k ξ_k` acts per input row as a Laurent polynomial
//! `a(q) = Σ_l α_l q^l`, `l = −LAG … LAG` (central-difference derivative filters). Its
//! inverse is applied as the stable filter of [`rowfilter`](crate::rowfilter): the roots of
//! `q^LAG a(q)` inside the unit circle causally, the others backwards in time.
//!
//! Layout: every signal stack is row-major `(n, nu, k)` (`x[(t·nu + r)·k + c]`), the layout
//! of the Python `Basis.columns`; a signal is `(n, c)`, a per-sample weight `(n, c)` too.

use faer::linalg::solvers::Solve;
use faer::Mat;
use num_complex::Complex64;

use crate::error::{fmt_g, CoreError, Result};
use crate::factor::SINGULAR_COND;
use crate::gram::{binary_exponent, ldexp, max_abs, norm, EXPONENT_BOUND};
use crate::rowfilter::{apply_stable_inverse, StableInverse};
use crate::toeplitz::BlockToeplitz;

/// The derivative filters span the lags `−LAG … LAG`.
pub const LAG: usize = 2;
/// Coefficients per row of a denominator: the lags `−LAG … LAG`.
pub const TAPS: usize = 2 * LAG + 1;
/// An update returns an earlier inner iterate than the last when its cost is lower by more
/// than this fraction (rounding of the cost).
pub const BEST_RTOL: f64 = 1e-9;
/// Reflected roots `1/z̄` are pulled this fraction inside the unit circle.
const REFLECT_MARGIN: f64 = 1e-9;
/// Halvings of a step towards an unstable denominator before it is abandoned.
const HALVINGS: usize = 60;

/// The inner iteration of a rational update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Steiglitz–McBride / Sanathanan–Koerner: the normal equations with the regressors Φ.
    Sk,
    /// Instrumental variables: the normal equations multiplied by the instruments `Z = JF`.
    Iv,
}

impl Method {
    /// `"sk"` or `"iv"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "sk" => Ok(Method::Sk),
            "iv" => Ok(Method::Iv),
            _ => Err(CoreError::invalid(
                "method",
                format!("expected one of ['sk', 'iv'], got {name:?}"),
            )),
        }
    }
    /// The method's name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Sk => "sk",
            Method::Iv => "iv",
        }
    }
}

/// What an update does with a denominator whose roots leave the unit circle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unstable {
    /// Reflect them to `1/z̄` and refit θ_a (or shorten the step).
    Reflect,
    /// Keep them: that factor of `A⁻¹` runs backwards in time.
    Noncausal,
}

impl Unstable {
    /// `"reflect"` or `"noncausal"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "reflect" => Ok(Unstable::Reflect),
            "noncausal" => Ok(Unstable::Noncausal),
            _ => Err(CoreError::invalid(
                "unstable",
                format!("expected one of ['reflect', 'noncausal'], got {name:?}"),
            )),
        }
    }
}

/// The denominator `A(θ_a) = base + Σ_k θ_a,k ξ_k` on `nu` rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Denominator {
    nu: usize,
    na: usize,
    /// `stencil[(k·nu + r)·TAPS + l]`: column k's coefficient of `x[t + l − LAG]` on row r.
    stencil: Vec<f64>,
    /// `base[r·TAPS + l]`: the constant part (δ0 plus the fixed terms).
    base: Vec<f64>,
}

/// The stable inverse of one row's `a(q)` and the roots of `q^LAG a(q)`.
#[derive(Clone, Debug, PartialEq)]
pub struct RowInverse {
    /// The factored inverse the row filter applies.
    pub inverse: StableInverse,
    /// The roots (z-plane): the poles of the row's feedforward filter.
    pub roots: Vec<Complex64>,
}

/// Whether a root is inside the unit circle (false for NaN).
fn inside(z: &Complex64) -> bool {
    z.norm() < 1.0
}

impl RowInverse {
    fn stable(&self) -> bool {
        self.roots.iter().all(inside)
    }
    fn causal(&self) -> bool {
        self.inverse.anticausal.len() == 1 && self.inverse.shift <= 0
    }
}

/// Monic coefficients (highest power first) of `Π (z − z_i)`, real parts (NumPy's `poly`).
fn poly_from_roots(roots: &[Complex64]) -> Vec<f64> {
    let mut c = vec![Complex64::new(1.0, 0.0)];
    for &z in roots {
        let mut next = vec![Complex64::new(0.0, 0.0); c.len() + 1];
        for (i, &v) in c.iter().enumerate() {
            next[i] += v;
            next[i + 1] -= v * z;
        }
        c = next;
    }
    c.iter().map(|v| v.re).collect()
}

/// The roots of the polynomial `poly` (highest power first, `poly[0] != 0`): the eigenvalues
/// of its companion matrix (NumPy's `roots`), trailing zero coefficients as roots at 0.
pub(crate) fn roots(poly: &[f64]) -> Vec<Complex64> {
    let zeros = poly.iter().rev().take_while(|&&v| v == 0.0).count();
    let p = &poly[..poly.len() - zeros];
    let m = p.len().saturating_sub(1);
    let mut out = Vec::with_capacity(m + zeros);
    if m > 0 {
        let a = Mat::from_fn(m, m, |i, j| {
            if i == 0 {
                -p[j + 1] / p[0]
            } else if i == j + 1 {
                1.0
            } else {
                0.0
            }
        });
        // a finite companion matrix's eigenvalues exist; a failure leaves NaN roots, which
        // every caller treats as outside the unit circle
        match a.eigenvalues() {
            Ok(ev) => out.extend(ev),
            Err(_) => out.extend(std::iter::repeat_n(Complex64::new(f64::NAN, 0.0), m)),
        }
    }
    out.extend(std::iter::repeat_n(Complex64::new(0.0, 0.0), zeros));
    out
}

/// The row's `q^LAG a(q) = p·Π(q − z_i)` split at the unit circle: roots with `|z| < 1`
/// causal, the others anti-causal; `alpha` the `TAPS` coefficients of `x[t + l]`.
pub fn row_inverse(alpha: &[f64]) -> RowInverse {
    debug_assert_eq!(alpha.len(), TAPS);
    let poly: Vec<f64> = alpha.iter().rev().copied().collect();
    let lead = poly
        .iter()
        .position(|&v| v != 0.0)
        .unwrap_or(poly.len() - 1);
    let poly = &poly[lead..];
    let roots = if poly.len() > 1 {
        roots(poly)
    } else {
        Vec::new()
    };
    let (causal, outside): (Vec<Complex64>, Vec<Complex64>) = roots.iter().partition(|z| inside(z));
    let prod = outside
        .iter()
        .fold(Complex64::new(poly[0], 0.0), |a, &z| a * (-z));
    let recip: Vec<Complex64> = outside.iter().map(|z| 1.0 / z).collect();
    RowInverse {
        inverse: StableInverse {
            gain: prod.re,
            causal: poly_from_roots(&causal),
            anticausal: poly_from_roots(&recip),
            shift: LAG as i64 - causal.len() as i64,
        },
        roots,
    }
}

/// The row's coefficients with the roots outside the unit circle reflected inside
/// (`z → 1/z̄`), scaled to the same `a(1)`; and how many roots moved.
fn reflected_alpha(alpha: &[f64]) -> (Vec<f64>, usize) {
    let poly: Vec<f64> = alpha.iter().rev().copied().collect();
    let lead = poly
        .iter()
        .position(|&v| v != 0.0)
        .unwrap_or(poly.len() - 1);
    let mut roots = row_inverse(alpha).roots;
    let mut moved = 0;
    for z in roots.iter_mut() {
        if !inside(z) {
            *z = 1.0 / z.conj() * (1.0 - REFLECT_MARGIN);
            moved += 1;
        }
    }
    if moved == 0 {
        return (alpha.to_vec(), 0);
    }
    let mut new = poly_from_roots(&roots);
    let gain = alpha.iter().sum::<f64>() / new.iter().sum::<f64>();
    new.iter_mut().for_each(|v| *v *= gain);
    let mut full = vec![0.0; TAPS];
    full[lead..].copy_from_slice(&new);
    full.reverse();
    (full, moved)
}

impl Denominator {
    /// A denominator of `na` columns on `nu` rows: `stencil` `(na, nu, TAPS)` and `base`
    /// `(nu, TAPS)`, row-major.
    pub fn new(nu: usize, na: usize, stencil: Vec<f64>, base: Vec<f64>) -> Result<Self> {
        if stencil.len() != na * nu * TAPS {
            return Err(CoreError::shape(
                "stencil",
                format!("({na}, {nu}, {TAPS})"),
                format!("{} values", stencil.len()),
            ));
        }
        if base.len() != nu * TAPS {
            return Err(CoreError::shape(
                "base",
                format!("({nu}, {TAPS})"),
                format!("{} values", base.len()),
            ));
        }
        crate::error::check_finite_vector("stencil", &stencil, None)?;
        crate::error::check_finite_vector("base", &base, None)?;
        Ok(Denominator {
            nu,
            na,
            stencil,
            base,
        })
    }

    /// Rows (inputs).
    pub fn nu(&self) -> usize {
        self.nu
    }
    /// Learnt parameters θ_a.
    pub fn na(&self) -> usize {
        self.na
    }

    /// α `(nu, TAPS)`: per row the coefficients of `x[t + l]` of `a(q)` at θ_a.
    pub fn coefficients(&self, theta_a: &[f64]) -> Vec<f64> {
        assert_eq!(theta_a.len(), self.na, "theta_a length");
        let mut alpha = self.base.clone();
        let per = self.nu * TAPS;
        for (k, &th) in theta_a.iter().enumerate() {
            for (a, s) in alpha.iter_mut().zip(&self.stencil[k * per..(k + 1) * per]) {
                *a += th * s;
            }
        }
        alpha
    }

    /// The stable inverse of every row at θ_a.
    pub fn inverse(&self, theta_a: &[f64]) -> Vec<RowInverse> {
        self.coefficients(theta_a)
            .chunks(TAPS)
            .map(row_inverse)
            .collect()
    }

    /// `ξ_k x`: column k's derivative filter on an `(n, nu, m)` stack (zero outside the trial).
    pub fn derivative(&self, k: usize, x: &[f64], n: usize, m: usize) -> Vec<f64> {
        let per = self.nu * TAPS;
        fir(&self.stencil[k * per..(k + 1) * per], x, n, self.nu, m)
    }
}

/// `out[t, r, c] = Σ_l alpha[r, l] x[t + l − LAG, r, c]` (zero outside `0 … n−1`) for an
/// `(n, nu, m)` stack and `alpha` `(nu, TAPS)`.
pub fn fir(alpha: &[f64], x: &[f64], n: usize, nu: usize, m: usize) -> Vec<f64> {
    let mut out = vec![0.0; x.len()];
    let stride = nu * m;
    for r in 0..nu {
        for (l, &a) in alpha[r * TAPS..(r + 1) * TAPS].iter().enumerate() {
            if a == 0.0 {
                continue;
            }
            for t in 0..n {
                let s = t as i64 + l as i64 - LAG as i64;
                if s < 0 || s >= n as i64 {
                    continue;
                }
                let (o, i) = (t * stride + r * m, s as usize * stride + r * m);
                for c in 0..m {
                    out[o + c] += a * x[i + c];
                }
            }
        }
    }
    out
}

/// `A(θ_a)⁻¹ x` per row for an `(n, nu, m)` stack.
pub fn apply_inverse(
    rows: &[RowInverse],
    x: &[f64],
    n: usize,
    nu: usize,
    m: usize,
) -> Result<Vec<f64>> {
    let inv: Vec<StableInverse> = rows.iter().map(|r| r.inverse.clone()).collect();
    apply_stable_inverse(x, n, nu, m, &inv)
}

/// Columns `lo..hi` of an `(rows, k)` stack times `th`: an `(rows,)` vector.
fn mul_cols(x: &[f64], k: usize, lo: usize, hi: usize, th: &[f64]) -> Vec<f64> {
    x.chunks(k)
        .map(|row| row[lo..hi].iter().zip(th).map(|(a, b)| a * b).sum())
        .collect()
}

/// Concatenate `(rows, k_i)` stacks along their columns.
fn hcat(parts: &[(&[f64], usize)], rows: usize) -> Vec<f64> {
    let k: usize = parts.iter().map(|p| p.1).sum();
    let mut out = Vec::with_capacity(rows * k);
    for i in 0..rows {
        for &(x, ki) in parts {
            out.extend_from_slice(&x[i * ki..(i + 1) * ki]);
        }
    }
    out
}

/// Columns `lo..hi` of an `(rows, k)` stack.
fn cols(x: &[f64], k: usize, lo: usize, hi: usize) -> Vec<f64> {
    x.chunks(k)
        .flat_map(|row| row[lo..hi].iter().copied())
        .collect()
}

/// The learning problem of a rational basis on one trial.
#[derive(Debug)]
pub struct RationalProblem<'a> {
    /// The model J (square: row i of the feedforward drives output i).
    pub j: &'a BlockToeplitz,
    /// The denominator (`nu` rows).
    pub den: &'a Denominator,
    /// Ψ `(n, nu, nb)`.
    pub psi: &'a [f64],
    /// JΨ `(n, ny, nb)`.
    pub jpsi: &'a [f64],
    /// θ's names, numerator's then denominator's.
    pub names: &'a [String],
    /// We, Wf, WΔf per sample, `(n, ny)`, `(n, nu)`, `(n, nu)`.
    pub we: &'a [f64],
    pub wf: &'a [f64],
    pub wdf: &'a [f64],
}

/// The default of [`Settings::inner`]: inner iterations per update.
pub const DEFAULT_INNER: usize = 5;
/// The default of [`Settings::tol`]: the scaled step at which the inner iteration stops.
pub const DEFAULT_TOL: f64 = 1e-10;

/// The inner iteration's settings.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    pub method: Method,
    /// Maximum inner iterations, >= 1.
    pub inner: usize,
    /// Stop at a scaled step <= tol.
    pub tol: f64,
    pub unstable: Unstable,
}

/// What one update did (and its θ).
#[derive(Clone, Debug)]
pub struct RationalUpdate {
    /// θ_{j+1}.
    pub theta: Vec<f64>,
    pub converged: bool,
    /// Scaled step of each inner iteration.
    pub steps: Vec<f64>,
    /// The cost at θ_j and after each inner iteration.
    pub costs: Vec<f64>,
    /// The method of each inner iteration.
    pub steps_used: Vec<Method>,
    /// Roots reflected inside the unit circle over all inner iterations.
    pub reflected: usize,
    /// One message per inner iteration whose denominator was stabilised.
    pub stabilised: Vec<String>,
    /// Per row, the roots of `q^LAG a(q)` at the returned θ_a.
    pub poles: Vec<Vec<Complex64>>,
    /// Per θ, whether some inner iteration moved it.
    pub moved: Vec<bool>,
    /// Index into `costs` of the returned θ.
    pub best: usize,
}

/// The exponent of one power of two that brings the largest weight·gain² near 1.
fn weight_exponent(pairs: &[(f64, f64)]) -> i32 {
    pairs
        .iter()
        .filter(|(w, g)| *w > 0.0 && *g > 0.0)
        .map(|&(w, g)| binary_exponent(w) + 2 * binary_exponent(g))
        .max()
        .unwrap_or(0)
        .clamp(-EXPONENT_BOUND, EXPONENT_BOUND)
}

/// Python's `repr` of a list of names.
fn name_list(names: &[&str]) -> String {
    let parts: Vec<String> = names.iter().map(|s| format!("'{s}'")).collect();
    format!("[{}]", parts.join(", "))
}

/// θ from the scaled normal equations `M θ = rhs` (`M` row-major k×k); columns with a zero
/// diagonal keep their value in `cur`. Returns (θ, the moved columns, the column scaling D).
fn solve(
    m: &[f64],
    rhs: &[f64],
    cur: &[f64],
    names: &[String],
) -> Result<(Vec<f64>, Vec<bool>, Vec<f64>)> {
    let k = cur.len();
    let diag: Vec<f64> = (0..k).map(|i| m[i * k + i].abs()).collect();
    let dmax = diag.iter().fold(0.0f64, |a, &b| a.max(b)).max(1e-300);
    let active: Vec<bool> = diag.iter().map(|&d| d > 1e-300 * dmax && d > 0.0).collect();
    let scale: Vec<f64> = (0..k)
        .map(|i| if active[i] { 1.0 / diag[i].sqrt() } else { 1.0 })
        .collect();
    let mut out = cur.to_vec();
    let idx: Vec<usize> = (0..k).filter(|&i| active[i]).collect();
    if idx.is_empty() {
        return Ok((out, active, scale));
    }
    let ka = idx.len();
    let ms = Mat::from_fn(ka, ka, |a, b| {
        m[idx[a] * k + idx[b]] * scale[idx[a]] * scale[idx[b]]
    });
    let sv = ms.singular_values().unwrap_or_default();
    let cond = match (sv.first(), sv.last()) {
        (Some(&hi), Some(&lo)) if lo > 0.0 => hi / lo,
        (Some(&hi), Some(_)) if hi.is_finite() => f64::INFINITY,
        _ => f64::NAN,
    };
    // a NaN condition number is singular too
    if cond.is_nan() || cond >= SINGULAR_COND {
        let cols: Vec<&str> = idx.iter().map(|&i| names[i].as_str()).collect();
        return Err(CoreError::Singular {
            message: format!(
                "the rational update is singular (scaled condition number {}) in the columns \
                 {}: the trial does not excite them independently",
                fmt_g(cond, 3),
                name_list(&cols)
            ),
            groups: Vec::new(),
        });
    }
    let mut r = Mat::from_fn(ka, 1, |a, _| {
        let i = idx[a];
        let fixed: f64 = (0..k)
            .filter(|&q| !active[q])
            .map(|q| m[i * k + q] * cur[q])
            .sum();
        scale[i] * (rhs[i] - fixed)
    });
    ms.partial_piv_lu().solve_in_place(r.as_mut());
    for (a, &i) in idx.iter().enumerate() {
        out[i] = scale[i] * r[(a, 0)];
    }
    Ok((out, active, scale))
}

/// Least-squares `x` of `a x = b` (`a` row-major rows×k), minimum norm through the SVD with
/// NumPy's default cut-off `eps·max(rows, k)·σ_max`.
fn lstsq(a: &[f64], rows: usize, k: usize, b: &[f64]) -> Vec<f64> {
    let am = Mat::from_fn(rows, k, |i, j| a[i * k + j]);
    let Ok(svd) = am.thin_svd() else {
        return vec![f64::NAN; k];
    };
    let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
    let cut = f64::EPSILON * rows.max(k) as f64 * s.first().copied().unwrap_or(0.0);
    let (u, v) = (svd.U(), svd.V());
    let mut x = vec![0.0; k];
    for (q, &sq) in s.iter().enumerate() {
        if sq.is_nan() || sq <= cut {
            continue;
        }
        let c: f64 = (0..rows).map(|i| u[(i, q)] * b[i]).sum::<f64>() / sq;
        for (j, xj) in x.iter_mut().enumerate() {
            *xj += v[(j, q)] * c;
        }
    }
    x
}

impl RationalProblem<'_> {
    /// nθ_b: the names less the denominator's.
    fn numerator_columns(&self) -> Result<usize> {
        let k = self.names.len();
        k.checked_sub(self.den.na()).ok_or_else(|| {
            CoreError::shape(
                "names",
                format!("at least {} names", self.den.na()),
                format!("{k}"),
            )
        })
    }

    fn check(&self, theta: &[f64], e: &[f64]) -> Result<usize> {
        let (n, nu, ny) = (self.j.n(), self.j.nu(), self.j.ny());
        if ny != nu || self.den.nu() != nu {
            return Err(CoreError::invalid(
                "J",
                format!(
                "a rational update needs a square J (ny = nu) and a denominator on its nu rows: \
                 ny = {ny}, nu = {nu}, denominator rows = {}",
                self.den.nu()
            ),
            ));
        }
        let nb = self.numerator_columns()?;
        let k = self.names.len();
        for (what, x, len) in [
            ("psi", self.psi, n * nu * nb),
            ("jpsi", self.jpsi, n * ny * nb),
            ("We", self.we, n * ny),
            ("Wf", self.wf, n * nu),
            ("Wdf", self.wdf, n * nu),
            ("theta", theta, k),
            ("e", e, n * ny),
        ] {
            if x.len() != len {
                return Err(CoreError::shape(
                    what,
                    format!("{len} values"),
                    format!("{}", x.len()),
                ));
            }
        }
        crate::error::check_finite_vector("theta", theta, Some(self.names))?;
        Ok(nb)
    }

    /// The cost (II.4) of the error `e`, feedforward `f` and previous feedforward `fj`.
    fn cost(&self, e: &[f64], f: &[f64], fj: &[f64]) -> f64 {
        let a: f64 = self.we.iter().zip(e).map(|(w, v)| w * v * v).sum();
        let b: f64 = self.wf.iter().zip(f).map(|(w, v)| w * v * v).sum();
        let c: f64 = self
            .wdf
            .iter()
            .zip(f.iter().zip(fj))
            .map(|(w, (v, p))| w * (v - p) * (v - p))
            .sum();
        a + b + c
    }

    /// The feedforward `f = A(θ_a)⁻¹ Ψ θ_b`, `(n, nu)`.
    pub fn feedforward(&self, theta: &[f64]) -> Result<Vec<f64>> {
        let (n, nu) = (self.j.n(), self.j.nu());
        let nb = self.names.len() - self.den.na();
        let f = mul_cols(self.psi, nb, 0, nb, &theta[..nb]);
        apply_inverse(&self.den.inverse(&theta[nb..]), &f, n, nu, 1)
    }

    /// The rational feedforward's tangent basis at θ: `∂f/∂θ = [A⁻¹Ψ, −A⁻¹ξ_k f]`,
    /// `(n, nu, nθ)`.
    pub fn jacobian(&self, theta: &[f64]) -> Result<Vec<f64>> {
        let (n, nu) = (self.j.n(), self.j.nu());
        let na = self.den.na();
        let nb = self.numerator_columns()?;
        for (what, x, len) in [("psi", self.psi, n * nu * nb), ("theta", theta, nb + na)] {
            if x.len() != len {
                return Err(CoreError::shape(
                    what,
                    format!("{len} values"),
                    format!("{}", x.len()),
                ));
            }
        }
        let inv = self.den.inverse(&theta[nb..]);
        let rpsi = apply_inverse(&inv, self.psi, n, nu, nb)?;
        let f = mul_cols(&rpsi, nb, 0, nb, &theta[..nb]);
        let fa = self.tangent_a(&inv, &f)?;
        Ok(hcat(&[(&rpsi, nb), (&fa, na)], n * nu))
    }

    /// `[−A⁻¹ξ_k f]` `(n, nu, na)`: the denominator's columns of `∂f/∂θ`.
    fn tangent_a(&self, inv: &[RowInverse], f: &[f64]) -> Result<Vec<f64>> {
        let (n, nu) = (self.j.n(), self.j.nu());
        let na = self.den.na();
        if na == 0 {
            return Ok(Vec::new());
        }
        let parts: Vec<Vec<f64>> = (0..na).map(|k| self.den.derivative(k, f, n, 1)).collect();
        let refs: Vec<(&[f64], usize)> = parts.iter().map(|p| (p.as_slice(), 1)).collect();
        let mut fa = apply_inverse(inv, &hcat(&refs, n * nu), n, nu, na)?;
        fa.iter_mut().for_each(|v| *v = -*v);
        Ok(fa)
    }

    /// θ with a denominator whose roots are inside the unit circle (`Unstable::Reflect`):
    /// the reflected polynomial refitted in the denominator's span, else the step from the
    /// stable `prev` shortened. Returns (θ, roots reflected, the message or empty).
    fn stabilise(
        &self,
        new: Vec<f64>,
        prev: &[f64],
        nb: usize,
        unstable: Unstable,
    ) -> (Vec<f64>, usize, String) {
        let (nu, na) = (self.den.nu(), self.den.na());
        if unstable != Unstable::Reflect || na == 0 {
            return (new, 0, String::new());
        }
        let alpha = self.den.coefficients(&new[nb..]);
        let mut goal = vec![0.0; nu * TAPS];
        let mut count = 0;
        for r in 0..nu {
            let (target, k) = reflected_alpha(&alpha[r * TAPS..(r + 1) * TAPS]);
            count += k;
            for l in 0..TAPS {
                goal[r * TAPS + l] = target[l] - self.den.base[r * TAPS + l];
            }
        }
        if count == 0 {
            return (new, 0, String::new());
        }
        // α − base = Σ_k θ_a,k stencil_k, all rows at once: the (nu·TAPS, na) system
        let rows = nu * TAPS;
        let st: Vec<f64> = (0..rows)
            .flat_map(|i| (0..na).map(move |k| (k, i)))
            .map(|(k, i)| self.den.stencil[k * rows + i])
            .collect();
        let fit = lstsq(&st, rows, na, &goal);
        let mut out = new.clone();
        out[nb..].copy_from_slice(&fit);
        if self.den.inverse(&fit).iter().all(RowInverse::stable) {
            let msg = format!("reflected {count} denominator root(s) inside the unit circle");
            return (out, count, msg);
        }
        // outside the span: shorten the step from the previous (stable) θ_a
        let mut t = 1.0;
        let mut found = false;
        for _ in 0..HALVINGS {
            t *= 0.5;
            for i in nb..new.len() {
                out[i] = prev[i] + t * (new[i] - prev[i]);
            }
            if self.den.inverse(&out[nb..]).iter().all(RowInverse::stable) {
                found = true;
                break;
            }
        }
        if !found {
            out[nb..].copy_from_slice(&prev[nb..]);
        }
        let msg = format!(
            "{count} denominator root(s) outside the unit circle; the reflected polynomial is \
             outside the denominator's span, the step was shortened to {}",
            fmt_g(t, 3)
        );
        (out, count, msg)
    }

    /// θ_{j+1} from θ_j and the trial's error `e` `(n, ny)`: the inner iteration (see the
    /// module docs); θ in the problem's name order.
    pub fn update(&self, theta: &[f64], e: &[f64], settings: &Settings) -> Result<RationalUpdate> {
        let nb = self.check(theta, e)?;
        crate::error::check_finite_rows("e", e, self.j.ny())?;
        let j = self.j;
        let (n, nu) = (j.n(), j.nu());
        let rows = n * nu;
        let na = self.den.na();
        let kt = nb + na;
        let mut inv = self.den.inverse(&theta[nb..]);
        if settings.unstable == Unstable::Reflect && !inv.iter().all(RowInverse::stable) {
            return Err(CoreError::invalid(
                "theta",
                "the denominator has roots outside the unit circle (|z| >= 1); with \
                 unstable='reflect' the applied feedforward must come from a stable one",
            ));
        }
        let fj = apply_inverse(&inv, &mul_cols(self.psi, nb, 0, nb, &theta[..nb]), n, nu, 1)?;
        let jfj = j.apply_stack(&fj, 1)?;
        let y: Vec<f64> = e.iter().zip(&jfj).map(|(a, b)| a + b).collect();
        // equilibrated numerator (exact): column k of Ψ (and of JΨ) times 2^-x_k, max |Ψ_k|
        // in [0.5, 1); θ_b is then 2^x_k θ_b,k; f, e, θ_a do not change
        let xb: Vec<i32> = (0..nb)
            .map(|c| binary_exponent(self.psi.chunks(nb).fold(0.0f64, |a, r| a.max(r[c].abs()))))
            .collect();
        let eq = |x: &[f64]| -> Vec<f64> {
            x.chunks(nb)
                .flat_map(|r| r.iter().zip(&xb).map(|(v, &s)| ldexp(*v, -s)))
                .collect()
        };
        let (psi, jpsi) = (eq(self.psi), eq(self.jpsi));
        let dy: Vec<f64> = {
            let parts: Vec<Vec<f64>> = (0..na).map(|k| self.den.derivative(k, &y, n, 1)).collect();
            let refs: Vec<(&[f64], usize)> = parts.iter().map(|p| (p.as_slice(), 1)).collect();
            hcat(&refs, rows)
        };
        // what R filters every inner iteration, in one pass: [Ψ, JΨ, ξ_k y]
        let ks = 2 * nb + na;
        let stack = hcat(&[(&psi, nb), (&jpsi, nb), (&dy, na)], rows);
        // the weights by one power of two (the update does not depend on their common scale)
        let gain = stack
            .chunks(ks)
            .fold(0.0f64, |a, r| a.max(max_abs(&r[nb..])));
        let wsum_max = self
            .wf
            .iter()
            .zip(self.wdf)
            .fold(f64::NEG_INFINITY, |a, (x, y)| a.max(x + y));
        let we_max = self.we.iter().fold(f64::NEG_INFINITY, |a, &w| a.max(w));
        let w_exp = weight_exponent(&[(we_max, gain), (wsum_max, 1.0)]);
        let we_l: Vec<f64> = self.we.iter().map(|&w| ldexp(w, -w_exp)).collect();
        let wf_l: Vec<f64> = self.wf.iter().map(|&w| ldexp(w, -w_exp)).collect();
        let wdf_l: Vec<f64> = self.wdf.iter().map(|&w| ldexp(w, -w_exp)).collect();
        let wsum_l: Vec<f64> = wf_l.iter().zip(&wdf_l).map(|(a, b)| a + b).collect();
        let f_terms = wsum_l.iter().any(|&w| w != 0.0);
        // J RΨ = R JΨ exactly when both are causal and R acts alike on every channel
        let commutes = j.start() >= 0 && nu == 1;
        let mut costs = vec![self.cost(e, &fj, &fj)];
        let mut steps = Vec::new();
        let mut used = Vec::new();
        let mut messages = Vec::new();
        let mut reflected = 0;
        let mut moved = vec![false; kt];
        let mut converged = false;
        let to_eq: Vec<i32> = xb
            .iter()
            .copied()
            .chain(std::iter::repeat_n(0, na))
            .collect();
        let mut cur: Vec<f64> = theta
            .iter()
            .zip(&to_eq)
            .map(|(&v, &s)| ldexp(v, s))
            .collect();
        let mut iterates = vec![(cur.clone(), inv.clone())];
        let mut filt = apply_inverse(&inv, &stack, n, nu, ks)?;
        for _ in 0..settings.inner {
            let rpsi = cols(&filt, ks, 0, nb);
            let f_p = mul_cols(&rpsi, nb, 0, nb, &cur[..nb]);
            let fa = self.tangent_a(&inv, &f_p)?;
            let big_f = hcat(&[(&rpsi, nb), (&fa, na)], rows); // ∂f/∂θ at θ⁽ⁱ⁾
            let fc = mul_cols(&big_f, kt, 0, kt, &cur);
            let c: Vec<f64> = f_p.iter().zip(&fc).map(|(a, b)| a - b).collect(); // f ≈ Fθ + c
                                                                                 // the SK error model ε(θ) = ε0 − Φθ with Φ = [R JΨ, −R ξ_k y] (A commuted with J)
            let phi: Vec<f64> = filt
                .chunks(ks)
                .flat_map(|r| {
                    r[nb..2 * nb]
                        .iter()
                        .copied()
                        .chain(r[2 * nb..].iter().map(|v| -v))
                })
                .collect();
            let eps0: Vec<f64> = phi
                .chunks(kt)
                .zip(&y)
                .map(|(r, yv)| {
                    yv + r[nb..]
                        .iter()
                        .zip(&cur[nb..])
                        .map(|(a, b)| a * b)
                        .sum::<f64>()
                })
                .collect();
            let mut step_method = settings.method;
            let mut z_owned = None;
            if step_method == Method::Iv {
                // instruments Z = JF
                let za = j.apply_stack(&fa, na)?;
                if na > 0 && za.iter().all(|&v| v == 0.0) {
                    step_method = Method::Sk;
                } else {
                    let zb = if commutes && inv.iter().all(RowInverse::causal) {
                        cols(&filt, ks, nb, 2 * nb)
                    } else {
                        j.apply_stack(&rpsi, nb)?
                    };
                    z_owned = Some(hcat(&[(&zb, nb), (&za, na)], rows));
                }
            }
            let z = z_owned.as_deref().unwrap_or(&phi);
            used.push(step_method);
            let mut m = vec![0.0; kt * kt];
            let mut rhs = vec![0.0; kt];
            for q in 0..rows {
                let (zr, pr) = (&z[q * kt..(q + 1) * kt], &phi[q * kt..(q + 1) * kt]);
                let w = we_l[q];
                for a in 0..kt {
                    let za = zr[a] * w;
                    for b in 0..kt {
                        m[a * kt + b] += za * pr[b];
                    }
                    rhs[a] += za * eps0[q];
                }
                if f_terms {
                    let fr = &big_f[q * kt..(q + 1) * kt];
                    let g = wdf_l[q] * (fj[q] - c[q]) - wf_l[q] * c[q];
                    for a in 0..kt {
                        let fa = fr[a] * wsum_l[q];
                        for b in 0..kt {
                            m[a * kt + b] += fa * fr[b];
                        }
                        rhs[a] += fr[a] * g;
                    }
                }
            }
            let (new, active, scale) = solve(&m, &rhs, &cur, self.names)?;
            moved.iter_mut().zip(&active).for_each(|(m, &a)| *m |= a);
            // keep the denominator stable
            let (new, n_ref, msg) = self.stabilise(new, &cur, nb, settings.unstable);
            reflected += n_ref;
            if !msg.is_empty() {
                messages.push(msg);
            }
            inv = self.den.inverse(&new[nb..]);
            let d: Vec<f64> = (0..kt).map(|i| (new[i] - cur[i]) / scale[i]).collect();
            let ns: Vec<f64> = (0..kt).map(|i| new[i] / scale[i]).collect();
            let step = norm(&d) / norm(&ns).max(1e-300);
            steps.push(step);
            cur = new;
            filt = apply_inverse(&inv, &stack, n, nu, ks)?;
            let f_new = mul_cols(&filt, ks, 0, nb, &cur[..nb]);
            let jf = if commutes && inv.iter().all(RowInverse::causal) {
                mul_cols(&filt, ks, nb, 2 * nb, &cur[..nb])
            } else {
                j.apply_stack(&f_new, 1)?
            };
            let err: Vec<f64> = y.iter().zip(&jf).map(|(a, b)| a - b).collect();
            costs.push(self.cost(&err, &f_new, &fj));
            iterates.push((cur.clone(), inv.clone()));
            if step <= settings.tol {
                converged = true;
                break;
            }
        }
        // the iterate of lowest cost (an inner iteration is not a descent method); the last
        // one unless an earlier one is lower by more than rounding
        // NumPy's argmin: the first minimum, or the first NaN
        let mut best = 0;
        for (i, &c) in costs.iter().enumerate() {
            if costs[best].is_nan() {
                break;
            }
            if c < costs[best] || c.is_nan() {
                best = i;
            }
        }
        let last = costs.len() - 1;
        if costs[last] <= costs[best] * (1.0 + BEST_RTOL) {
            best = last;
        }
        let (th_best, inv_best) = &iterates[best];
        let out: Vec<f64> = th_best
            .iter()
            .zip(&to_eq)
            .map(|(&v, &s)| ldexp(v, -s))
            .collect();
        if let Some(k) = out.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::invalid(
                "e",
                format!(
                    "the updated θ[{k}] ('{}') overflows float64: the error (max |e| = {}) asks \
                 for a feedforward the units cannot represent",
                    self.names[k],
                    fmt_g(max_abs(e), 3)
                ),
            ));
        }
        Ok(RationalUpdate {
            theta: out,
            converged,
            steps,
            costs,
            steps_used: used,
            reflected,
            stabilised: messages,
            poles: inv_best.iter().map(|r| r.roots.clone()).collect(),
            moved,
            best,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toeplitz::Method as Engine;

    /// `(nu = 1)` stencil of the central differences `vel` and `acc` at `fs`.
    fn vel_acc(fs: f64) -> Denominator {
        let st = vec![
            0.0,
            -0.5 * fs,
            0.0,
            0.5 * fs,
            0.0, // vel
            0.0,
            fs * fs,
            -2.0 * fs * fs,
            fs * fs,
            0.0, // acc
        ];
        Denominator::new(1, 2, st, vec![0.0, 0.0, 1.0, 0.0, 0.0]).unwrap()
    }

    #[test]
    fn row_inverse_splits_the_roots_at_the_unit_circle() {
        // q²a(q) = 2 (q − 0.5)(q − 4): α of x[t + l] for l = −2 … 2 is [0, 4, −9, 2, 0]
        let r = row_inverse(&[4.0, -9.0, 2.0, 0.0, 0.0]);
        let mut mags: Vec<f64> = r.roots.iter().map(|z| z.norm()).collect();
        mags.sort_by(f64::total_cmp);
        assert_eq!(mags.len(), 2);
        assert!((mags[0] - 0.5).abs() < 1e-12 && (mags[1] - 4.0).abs() < 1e-12);
        assert_eq!(r.inverse.causal.len(), 2);
        assert!((r.inverse.causal[1] + 0.5).abs() < 1e-12);
        assert!((r.inverse.anticausal[1] + 0.25).abs() < 1e-12);
        assert!((r.inverse.gain + 8.0).abs() < 1e-12); // 2·(−4)
        assert_eq!(r.inverse.shift, 1);
        assert!(!r.stable());
        // a(q) = 1: q²·1 has a double root at 0, trailing zero coefficients
        let z = row_inverse(&[0.0, 0.0, 1.0, 0.0, 0.0]);
        assert_eq!(z.roots, vec![Complex64::new(0.0, 0.0); 2]);
        assert!(z.stable() && z.causal() && z.inverse.shift == 0);
    }

    #[test]
    fn reflection_moves_the_roots_inside_and_keeps_the_dc_gain() {
        let alpha = [4.0, -9.0, 2.0, 0.0, 0.0];
        let (out, moved) = reflected_alpha(&alpha);
        assert_eq!(moved, 1);
        assert!(row_inverse(&out).stable());
        let sum = |a: &[f64]| a.iter().sum::<f64>();
        assert!((sum(&out) - sum(&alpha)).abs() < 1e-12);
        assert_eq!(reflected_alpha(&[0.0, 0.0, 1.0, 0.0, 0.0]).1, 0);
    }

    #[test]
    fn fir_is_the_central_difference() {
        let den = vel_acc(1.0);
        let x: Vec<f64> = (0..6).map(|t| (t * t) as f64).collect();
        let d = den.derivative(0, &x, 6, 1);
        // (x[t+1] − x[t−1]) / 2 = 2t inside, zero-padded at the ends
        assert_eq!(&d[1..5], &[2.0, 4.0, 6.0, 8.0]);
        assert_eq!(d[0], 0.5);
        assert_eq!(d[5], -8.0);
    }

    #[test]
    fn update_recovers_a_rational_feedforward() {
        let n = 400;
        let fs = 1000.0;
        let markov: Vec<f64> = (1..40).map(|k| 0.5f64.powi(k)).collect();
        let j = BlockToeplitz::new(markov, 1, 1, 39, n, 0, Engine::Auto).unwrap();
        let den = vel_acc(fs);
        // two smooth columns at rest near both ends
        let psi: Vec<f64> = (0..n)
            .flat_map(|t| {
                let s = (std::f64::consts::PI * t as f64 / n as f64).sin().powi(4);
                let w = 2.0 * std::f64::consts::PI * t as f64 / n as f64;
                [s * w.sin(), s * (3.0 * w).cos()]
            })
            .collect();
        let jpsi = j.apply_stack(&psi, 2).unwrap();
        let names: Vec<String> = ["b1", "b2", "a1", "a2"].map(String::from).to_vec();
        let (we, wf) = (vec![1.0; n], vec![1e-14; n]);
        let zero = vec![0.0; n];
        let p = RationalProblem {
            j: &j,
            den: &den,
            psi: &psi,
            jpsi: &jpsi,
            names: &names,
            we: &we,
            wf: &wf,
            wdf: &zero,
        };
        let truth = [2.0, 0.5, 2e-3, 1e-5];
        let e = j.apply_stack(&p.feedforward(&truth).unwrap(), 1).unwrap();
        let settings = Settings {
            method: Method::Iv,
            inner: 8,
            tol: 1e-12,
            unstable: Unstable::Reflect,
        };
        let up = p.update(&[0.0; 4], &e, &settings).unwrap();
        for (got, want) in up.theta.iter().zip(truth) {
            assert!((got - want).abs() <= 1e-8 * want.abs(), "{got} vs {want}");
        }
        assert_eq!(up.steps_used[0], Method::Sk); // θ_b = 0: no instruments yet
        assert!(up.converged && up.moved.iter().all(|&m| m));
        // a θ_a with roots outside the unit circle is refused under Reflect
        let err = p
            .update(&[0.0, 0.0, -2e-3, 1e-5], &e, &settings)
            .unwrap_err();
        assert!(err
            .to_string()
            .starts_with("theta: the denominator has roots outside"));
        // bad lengths name the argument
        let err = p.update(&[0.0; 3], &e, &settings).unwrap_err();
        assert_eq!(err.argument(), Some("theta"));
        // a J that is not square is refused, naming J
        let j2 = BlockToeplitz::new(vec![1.0, 0.5], 2, 1, 1, n, 0, Engine::Auto).unwrap();
        let p2 = RationalProblem { j: &j2, ..p };
        let err = p2.update(&[0.0; 4], &e, &settings).unwrap_err();
        assert_eq!(err.argument(), Some("J"));
    }

    #[test]
    fn singular_normal_equations_name_the_columns() {
        let m = [1.0, 1.0, 1.0, 1.0];
        let names: Vec<String> = ["p", "q"].map(String::from).to_vec();
        let err = solve(&m, &[1.0, 1.0], &[0.0, 0.0], &names).unwrap_err();
        assert!(matches!(err, CoreError::Singular { .. }));
        assert!(err.to_string().contains("in the columns ['p', 'q']"));
        // a zero diagonal keeps its value and is not moved
        let m = [4.0, 0.0, 0.0, 0.0];
        let (th, active, _) = solve(&m, &[8.0, 0.0], &[0.0, 7.0], &names).unwrap();
        assert_eq!(th, vec![2.0, 7.0]);
        assert_eq!(active, vec![true, false]);
    }

    #[test]
    fn names_parse() {
        assert_eq!(Method::parse("iv").unwrap().name(), "iv");
        assert!(Method::parse("ls").is_err());
        assert_eq!(Unstable::parse("noncausal").unwrap(), Unstable::Noncausal);
        assert!(Unstable::parse("flip").is_err());
    }
}
