//! Compositions of lifted operators over one trial and their 2-norm, matrix-free.
//!
//! Filter-based ILC `f_{j+1} = Q(f_j + L e_j)` runs, on a repeating task with the true `J0`,
//! the trial-to-trial map `Q(I − L·J0)` (IV.1–IV.2); its largest singular value decides
//! monotone convergence over a finite trial. Q and L are finite-time filters: a causal or
//! non-causal convolution `T` (a [`BlockToeplitz`]) or a zero-phase one `TᵀT` (forward from
//! rest, then backward from rest). [`FilterIlcMap`] applies the map and its transpose with
//! the operators' own products; [`largest_singular_value`] finds σ̄ of any such map by
//! Golub–Kahan–Lanczos bidiagonalisation, never forming the matrix.

use faer::Mat;

use crate::error::{CoreError, Result};
use crate::gram::{binary_exponent, dot, ldexp, max_abs, norm};
use crate::toeplitz::BlockToeplitz;

/// One filter of a lifted composition.
#[derive(Clone, Copy, Debug)]
pub enum Stage<'a> {
    /// The finite-time convolution `T` (ny·n × nu·n).
    Convolution(&'a BlockToeplitz),
    /// The zero-phase filter `TᵀT` (nu·n × nu·n): `T` forward, then its transpose.
    ZeroPhase(&'a BlockToeplitz),
}

impl<'a> Stage<'a> {
    fn op(&self) -> &'a BlockToeplitz {
        match *self {
            Stage::Convolution(t) | Stage::ZeroPhase(t) => t,
        }
    }

    /// Output channels.
    pub fn outputs(&self) -> usize {
        match self {
            Stage::Convolution(t) => t.ny(),
            Stage::ZeroPhase(t) => t.nu(),
        }
    }

    /// Input channels.
    pub fn inputs(&self) -> usize {
        self.op().nu()
    }

    /// `stage·x` (or `stageᵀ·x`) of a lifted vector, unchecked (an overflow gives ±inf).
    fn apply(&self, x: &[f64], transpose: bool) -> Vec<f64> {
        let t = self.op();
        let n = t.n();
        match self {
            Stage::Convolution(_) => {
                let rows = if transpose { t.nu() } else { t.ny() };
                let mut y = vec![0.0; rows * n];
                t.apply_into(x, &mut y, transpose);
                y
            }
            Stage::ZeroPhase(_) => {
                let mut y = vec![0.0; t.ny() * n];
                t.apply_into(x, &mut y, false);
                let mut z = vec![0.0; t.nu() * n];
                t.apply_into(&y, &mut z, true);
                z
            }
        }
    }
}

/// The lifted trial-to-trial map of filter ILC, `Q(I − L·J0)` (nu·n square), or the gain
/// `Q·L` (ny·n → nu·n) from a model error when there is no `J0`; no Q is `Q = I`.
#[derive(Clone, Copy, Debug)]
pub struct FilterIlcMap<'a> {
    q: Option<Stage<'a>>,
    l: Stage<'a>,
    j0: Option<&'a BlockToeplitz>,
    n: usize,
}

impl<'a> FilterIlcMap<'a> {
    /// The map of `q`, `l` and `j0`: every operator over the same trial length, L from
    /// `ny` to `nu` channels, J0 from `nu` to `ny`, Q square on `nu`.
    pub fn new(q: Option<Stage<'a>>, l: Stage<'a>, j0: Option<&'a BlockToeplitz>) -> Result<Self> {
        let n = l.op().n();
        let (nu, ny) = (l.outputs(), l.inputs());
        // (name, its channels and trial length, the channels it needs)
        let q_dims = q.map(|s| (s.outputs(), s.inputs(), s.op().n()));
        let j_dims = j0.map(|j| (j.ny(), j.nu(), j.n()));
        let checks = [
            ("Q", q_dims, (nu, nu), "L's outputs"),
            ("J0", j_dims, (ny, nu), "L's inputs × L's outputs"),
        ];
        for (what, dims, (rows, cols), whose) in checks {
            let Some((o, i, len)) = dims else { continue };
            if len != n {
                return Err(CoreError::shape(
                    what,
                    format!("a trial of {n} samples (that of L)"),
                    format!("{len} samples"),
                ));
            }
            if (o, i) != (rows, cols) {
                return Err(CoreError::shape(
                    what,
                    format!("{rows} outputs × {cols} inputs ({whose})"),
                    format!("{o} outputs × {i} inputs"),
                ));
            }
        }
        Ok(FilterIlcMap { q, l, j0, n })
    }

    /// Rows of the lifted map (nu·n).
    pub fn rows(&self) -> usize {
        self.l.outputs() * self.n
    }

    /// Columns of the lifted map (nu·n with J0, else ny·n).
    pub fn cols(&self) -> usize {
        match self.j0 {
            Some(_) => self.rows(),
            None => self.l.inputs() * self.n,
        }
    }

    /// The map applied to a lifted vector of [`cols`](Self::cols) values, unchecked.
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        let d = match self.j0 {
            Some(j) => {
                let mut w = vec![0.0; j.ny() * self.n];
                j.apply_into(x, &mut w, false);
                let z = self.l.apply(&w, false);
                x.iter().zip(&z).map(|(a, b)| a - b).collect()
            }
            None => self.l.apply(x, false),
        };
        match self.q {
            Some(q) => q.apply(&d, false),
            None => d,
        }
    }

    /// The transposed map applied to a lifted vector of [`rows`](Self::rows) values.
    pub fn apply_transpose(&self, x: &[f64]) -> Vec<f64> {
        let w = match self.q {
            Some(q) => q.apply(x, true),
            None => x.to_vec(),
        };
        let z = self.l.apply(&w, true);
        match self.j0 {
            Some(j) => {
                let mut v = vec![0.0; j.nu() * self.n];
                j.apply_into(&z, &mut v, true);
                w.iter().zip(&v).map(|(a, b)| a - b).collect()
            }
            None => z,
        }
    }

    /// σ̄ of the lifted map ([`largest_singular_value`]).
    pub fn norm(&self) -> Result<f64> {
        largest_singular_value(
            "the filter ILC's lifted map",
            self.rows(),
            self.cols(),
            |x| self.apply(x),
            |x| self.apply_transpose(x),
        )
    }
}

/// σ̄(diag(sw)·J·diag(su)) for lifted weights `sw` (ny·n) and `su` (nu·n): the step bound of
/// gradient ILC.
pub fn weighted_norm(j: &BlockToeplitz, sw: &[f64], su: &[f64]) -> Result<f64> {
    let (rows, cols) = (j.ny() * j.n(), j.nu() * j.n());
    for (what, w, len) in [("sw", sw, rows), ("su", su, cols)] {
        if w.len() != len {
            return Err(CoreError::shape(
                what,
                format!("{len} values"),
                format!("{} values", w.len()),
            ));
        }
    }
    let mv = |x: &[f64]| -> Vec<f64> {
        let u: Vec<f64> = x.iter().zip(su).map(|(a, b)| a * b).collect();
        let mut y = vec![0.0; rows];
        j.apply_into(&u, &mut y, false);
        y.iter().zip(sw).map(|(a, b)| a * b).collect()
    };
    let rmv = |x: &[f64]| -> Vec<f64> {
        let e: Vec<f64> = x.iter().zip(sw).map(|(a, b)| a * b).collect();
        let mut y = vec![0.0; cols];
        j.apply_into(&e, &mut y, true);
        y.iter().zip(su).map(|(a, b)| a * b).collect()
    };
    largest_singular_value("the weighted J", rows, cols, mv, rmv)
}

/// Relative residual `‖Aᵀu − σv‖ / σ` at which σ̄ counts as converged.
const RESIDUAL_TOL: f64 = 1e-11;
/// Relative growth of the estimate between checks below which it counts as converged (the
/// estimate grows monotonically towards σ̄; a cluster of nearly equal singular values slows the
/// residual, not the value).
const STAGNATION_TOL: f64 = 1e-14;
/// Lanczos vectors kept per side (then an explicit restart from the best right vector),
/// bounded by this many values.
const BASIS_VALUES: usize = 1 << 24;
/// Restarts before giving up.
const MAX_RESTARTS: usize = 200;

/// A deterministic start vector with components spread over [−1, 1] (never orthogonal to a
/// singular vector by symmetry, as a constant vector can be).
fn start_vector(len: usize) -> Vec<f64> {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    (0..len)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

/// `x ← x − Σ (bᵀx) b` over the (orthonormal) `basis` (full reorthogonalisation, classical
/// Gram–Schmidt), repeated once when the pass removed most of `x` (the Daniel–Gragg–Kaufman–
/// Stewart criterion: "twice is enough").
fn orthogonalise(x: &mut [f64], basis: &[Vec<f64>]) {
    for _ in 0..2 {
        let before = norm(x);
        let c: Vec<f64> = basis.iter().map(|b| dot(b, x)).collect();
        for (b, c) in basis.iter().zip(c) {
            x.iter_mut().zip(b).for_each(|(v, w)| *v -= c * w);
        }
        if norm(x) > std::f64::consts::FRAC_1_SQRT_2 * before {
            return;
        }
    }
}

/// `x / ‖x‖` and `‖x‖` (scaled: no overflow or underflow of the squares, so a map of norm
/// 1e200 or 1e-170 is measured, not taken for zero), or None for a zero vector. A non-finite
/// `‖x‖` is returned as it is, for the caller's overflow check.
fn normalise(mut x: Vec<f64>) -> Option<(Vec<f64>, f64)> {
    let nrm = norm(&x);
    if nrm == 0.0 {
        return None;
    }
    if nrm.is_finite() {
        x.iter_mut().for_each(|v| *v /= nrm);
    }
    Some((x, nrm))
}

/// The largest singular value of the `rows × cols` linear map `mv` (`rmv` its transpose),
/// matrix-free: Golub–Kahan–Lanczos bidiagonalisation with full reorthogonalisation, σ̄ of the
/// small bidiagonal `B_k` checked as it grows, explicitly restarted from the best right
/// singular vector when its basis would exceed a fixed size. Exact (to rounding) when the
/// Krylov space fills the domain; else stopped when the residual `β_k|x_k|` is below
/// `1e-11·σ` or the estimate stops growing. `what` names the map in errors.
pub fn largest_singular_value(
    what: &str,
    rows: usize,
    cols: usize,
    mv: impl Fn(&[f64]) -> Vec<f64>,
    rmv: impl Fn(&[f64]) -> Vec<f64>,
) -> Result<f64> {
    let keep = (BASIS_VALUES / rows.max(cols).max(1)).max(16);
    bidiagonal_norm(what, rows, cols, mv, rmv, keep)
}

/// [`largest_singular_value`] keeping at most `keep` Lanczos vectors per side.
fn bidiagonal_norm(
    what: &str,
    rows: usize,
    cols: usize,
    mv: impl Fn(&[f64]) -> Vec<f64>,
    rmv: impl Fn(&[f64]) -> Vec<f64>,
    keep: usize,
) -> Result<f64> {
    let dim = rows.min(cols);
    if dim == 0 {
        return Ok(0.0);
    }
    let keep = dim.min(keep);
    let mut start = start_vector(cols);
    let mut last = 0.0f64;
    for _ in 0..MAX_RESTARTS {
        let (v1, _) = match normalise(start) {
            Some(v) => v,
            None => return Ok(0.0),
        };
        let (mut us, mut vs): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (Vec::new(), vec![v1]);
        let (mut alpha, mut beta): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
        let mut next_check = 8.min(keep);
        loop {
            let k = alpha.len();
            let mut p = mv(&vs[k]);
            if let (Some(u), Some(b)) = (us.last(), beta.last()) {
                p.iter_mut().zip(u).for_each(|(x, y)| *x -= b * y);
            }
            orthogonalise(&mut p, &us);
            let (u, a) = normalise(p).unwrap_or_else(|| (vec![0.0; rows], 0.0));
            check_value(what, a)?;
            alpha.push(a);
            us.push(u);
            let k = alpha.len();
            let mut r = rmv(&us[k - 1]);
            r.iter_mut().zip(&vs[k - 1]).for_each(|(x, y)| *x -= a * y);
            orthogonalise(&mut r, &vs);
            let (v, b) = match normalise(r) {
                Some(vb) => vb,
                None => (vec![0.0; cols], 0.0),
            };
            check_value(what, b)?;
            let scale = max_abs(&alpha);
            let exhausted = k == dim || b <= f64::EPSILON * scale;
            if k >= next_check || exhausted || k == keep {
                let (sigma, x_last, y) = top_triplet(&alpha, &beta)?;
                let residual = b * x_last.abs();
                let grown = sigma - last;
                last = sigma;
                if exhausted || residual <= RESIDUAL_TOL * sigma || grown <= STAGNATION_TOL * sigma
                {
                    return Ok(sigma);
                }
                if k == keep {
                    let mut s = vec![0.0; cols];
                    for (c, vk) in y.iter().zip(&vs) {
                        s.iter_mut().zip(vk).for_each(|(x, w)| *x += c * w);
                    }
                    start = s;
                    break;
                }
                next_check = keep.min(k + (k / 4).max(4));
            }
            beta.push(b);
            vs.push(v);
        }
    }
    Err(CoreError::invalid(
        what,
        format!("its largest singular value did not converge in {MAX_RESTARTS} restarts"),
    ))
}

fn check_value(what: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(CoreError::invalid(
            what,
            format!("a product overflows the float range ({v})"),
        ))
    }
}

/// σ̄ of the upper bidiagonal `B_k` (diagonal `alpha`, superdiagonal `beta`, one shorter),
/// the last component of its left singular vector and its right singular vector.
fn top_triplet(alpha: &[f64], beta: &[f64]) -> Result<(f64, f64, Vec<f64>)> {
    let k = alpha.len();
    // scaled by a power of two (exact) so that the SVD works near 1 whatever the map's norm
    let e = binary_exponent(max_abs(alpha).max(max_abs(beta)));
    let to_unit = ldexp(1.0, -e);
    let b = Mat::<f64>::from_fn(k, k, |i, j| {
        if i == j {
            alpha[i] * to_unit
        } else if j == i + 1 {
            beta[i] * to_unit
        } else {
            0.0
        }
    });
    let svd = b
        .svd()
        .map_err(|_| CoreError::invalid("B_k", "the bidiagonal SVD did not converge"))?;
    // the top triplet: the largest singular value and its vectors' column
    let s = svd.S().column_vector();
    let top = (0..k).fold(0, |best, i| if s[i] > s[best] { i } else { best });
    let y = (0..k).map(|i| svd.V()[(i, top)]).collect();
    Ok((ldexp(s[top], e), svd.U()[(k - 1, top)], y))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toeplitz::Method;

    fn dense_norm(rows: usize, cols: usize, mv: impl Fn(&[f64]) -> Vec<f64>) -> f64 {
        let mut m = Mat::<f64>::zeros(rows, cols);
        for c in 0..cols {
            let mut e = vec![0.0; cols];
            e[c] = 1.0;
            let col = mv(&e);
            for r in 0..rows {
                m[(r, c)] = col[r];
            }
        }
        m.singular_values().unwrap().into_iter().fold(0.0, f64::max)
    }

    fn op(ny: usize, nu: usize, len: usize, n: usize, start: i64, seed: u64) -> BlockToeplitz {
        let v = start_vector(ny * nu * len + seed as usize);
        let data = v[seed as usize..]
            .iter()
            .enumerate()
            .map(|(i, x)| x * 0.8f64.powi((i % len) as i32))
            .collect();
        BlockToeplitz::new(data, ny, nu, len, n, start, Method::Auto).unwrap()
    }

    #[test]
    fn filter_ilc_norm_matches_the_dense_svd() {
        let n = 40;
        let (q, l, j0) = (
            op(2, 2, 6, n, 0, 1),
            op(2, 2, 5, n, -2, 3),
            op(2, 2, 8, n, 0, 7),
        );
        for qs in [
            None,
            Some(Stage::Convolution(&q)),
            Some(Stage::ZeroPhase(&q)),
        ] {
            for ls in [Stage::Convolution(&l), Stage::ZeroPhase(&l)] {
                for j in [None, Some(&j0)] {
                    let map = FilterIlcMap::new(qs, ls, j).unwrap();
                    let want = dense_norm(map.rows(), map.cols(), |x| map.apply(x));
                    let got = map.norm().unwrap();
                    assert!((got - want).abs() <= 1e-10 * want, "{got} vs {want}");
                }
            }
        }
    }

    #[test]
    fn transpose_is_the_adjoint() {
        let n = 30;
        let (q, l, j0) = (
            op(3, 3, 4, n, 0, 2),
            op(3, 2, 5, n, -1, 5),
            op(2, 3, 6, n, 0, 9),
        );
        let map = FilterIlcMap::new(
            Some(Stage::ZeroPhase(&q)),
            Stage::Convolution(&l),
            Some(&j0),
        )
        .unwrap();
        let (x, y) = (
            start_vector(map.cols()),
            start_vector(map.rows() + 3)[3..].to_vec(),
        );
        let lhs = dot(&map.apply(&x), &y);
        let rhs = dot(&x, &map.apply_transpose(&y));
        assert!((lhs - rhs).abs() <= 1e-12 * lhs.abs().max(1.0));
    }

    #[test]
    fn restarted_iteration_agrees_with_the_full_one() {
        let n = 300;
        let j = op(1, 1, 30, n, 0, 4);
        let full = largest_singular_value(
            "J",
            n,
            n,
            |x| j.apply(x).unwrap(),
            |x| j.apply_transpose(x).unwrap(),
        )
        .unwrap();
        let want = dense_norm(n, n, |x| j.apply(x).unwrap());
        assert!((full - want).abs() <= 1e-10 * want);
        let w = weighted_norm(&j, &vec![2.0; n], &vec![0.5; n]).unwrap();
        assert!((w - want).abs() <= 1e-10 * want);
        // one heavily weighted sample: a top singular value well apart from the rest, which
        // a basis of 20 vectors, restarted, finds as the full iteration does
        let mut sw = vec![1.0; n];
        sw[40] = 30.0;
        let mv = |x: &[f64]| -> Vec<f64> {
            let y = j.apply(x).unwrap();
            y.iter().zip(&sw).map(|(a, b)| a * b).collect()
        };
        let rmv = |x: &[f64]| -> Vec<f64> {
            let e: Vec<f64> = x.iter().zip(&sw).map(|(a, b)| a * b).collect();
            j.apply_transpose(&e).unwrap()
        };
        let want = dense_norm(n, n, mv);
        let restarted = bidiagonal_norm("J", n, n, mv, rmv, 20).unwrap();
        assert!(
            (restarted - want).abs() <= 1e-9 * want,
            "{restarted} vs {want}"
        );
    }

    #[test]
    fn huge_and_tiny_maps_are_measured_not_taken_for_zero() {
        let n = 20;
        for scale in [1e200, 1e-170] {
            let j = BlockToeplitz::new(vec![scale, scale], 1, 1, 2, n, 0, Method::Auto).unwrap();
            let got = weighted_norm(&j, &[1.0; 20], &[1.0; 20]).unwrap();
            let unit = BlockToeplitz::new(vec![1.0, 1.0], 1, 1, 2, n, 0, Method::Auto).unwrap();
            let want = weighted_norm(&unit, &[1.0; 20], &[1.0; 20]).unwrap() * scale;
            assert!((got / want - 1.0).abs() < 1e-12, "{scale}: {got} vs {want}");
        }
    }

    #[test]
    fn mismatched_operators_are_named() {
        let (a, b) = (op(2, 2, 3, 10, 0, 1), op(3, 3, 3, 10, 0, 1));
        let e = FilterIlcMap::new(Some(Stage::Convolution(&b)), Stage::Convolution(&a), None)
            .unwrap_err();
        assert_eq!(e.argument(), Some("Q"));
        let c = op(2, 2, 3, 12, 0, 1);
        let e = FilterIlcMap::new(None, Stage::Convolution(&a), Some(&c)).unwrap_err();
        assert_eq!(e.argument(), Some("J0"));
        assert_eq!(
            weighted_norm(&a, &[1.0; 3], &[1.0; 20])
                .unwrap_err()
                .argument(),
            Some("sw")
        );
    }
}
