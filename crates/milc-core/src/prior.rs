//! A fleet's θ as a Gaussian prior `N(θ̄, Σ)` on the basis parameters: the prior-weighted
//! basis update and the health check of a machine against its siblings.
//!
//! Learning with a prior adds `w·(θ − θ̄)ᵀΣ⁻¹(θ − θ̄)` to the cost of the basis update
//! (II.13)–(II.14): the normal matrix `A` (V.1) gains `w·Σ⁻¹` and the right-hand side
//! `w·Σ⁻¹θ̄` (see [`crate::basis_ilc::BasisIlc::with_prior`]). Directions of θ a task does
//! not excite are then held at the prior's conditional mean instead of left undetermined.
//!
//! The robust estimate from many machines ([`Prior::from_samples`]), in two steps:
//!
//! ```text
//! 1. m_k = median_i θ_ik                                 (initial centre)
//!    s_k = 1.4826·median_i |θ_ik − m_k|                  (MAD, consistent for a normal law)
//!    u_ik = clip((θ_ik − m_k)/s_k, −c, c),  c = HUBER_CLIP  (winsorised standard scores)
//!    Σ0 = S·((1 − λ)corr(u) + λI)·S,  S = diag(s)         (shrunk toward the diagonal)
//! 2. inliers: the machines with (θ_i − m)ᵀΣ0⁻¹(θ_i − m) <= χ²_nθ(0.975)
//!    θ̄ = mean of the inliers' θ,  C = their sample covariance
//!    Σ = D·((1 − λ)R + λI)·D,  D = diag(√C_kk), R = D⁻¹CD⁻¹
//! ```
//!
//! A few faulty machines move neither the median nor the MAD much, and their winsorised
//! scores bound their pull on the first correlation; the reweighting step drops them and
//! returns a centre that lies where the machines lie (the per-parameter median of strongly
//! correlated parameters need not: it is not affine equivariant). The fixed shrinkage `λ`
//! keeps `Σ` well conditioned with few machines. The χ² quantile is Wilson and Hilferty's
//! approximation; the inliers' variances are not corrected for the truncation (a few per
//! cent low). When fewer than `nθ + 2` machines are inliers, or their covariance is not
//! positive definite, the first step's estimate is returned.
//!
//! The check ([`Prior::check`]): per-parameter `z_k = (θ_k − θ̄_k)/√Σ_kk` and the squared
//! Mahalanobis distance `d² = (θ − θ̄)ᵀΣ⁻¹(θ − θ̄)`, χ²-distributed with `nθ` degrees of
//! freedom for a healthy machine of a normal fleet whose `Σ` is known.
//!
//! With `Σ` estimated from `m` machines (robustly, shrunk) a new machine's `d²` is not χ²:
//! [`leave_one_out_distances`] gives the law's calibration, the `d²` of each machine against
//! the estimate from the `m − 1` others — a healthy machine the prior was not built from.

use faer::{Mat, Side};

use crate::error::{check_finite_vector, At, CoreError, Result};

/// `1/Φ⁻¹(3/4)`: the MAD of a normal sample times this estimates its standard deviation.
pub const MAD_SCALE: f64 = 1.482_602_218_505_602;
/// Standard scores are winsorised at `±HUBER_CLIP` before the correlation is formed.
pub const HUBER_CLIP: f64 = 2.5;
/// Default shrinkage `λ` of the correlation toward the identity.
pub const DEFAULT_SHRINKAGE: f64 = 0.2;
/// Fewest machines a prior is estimated from.
pub const MIN_SAMPLES: usize = 3;
/// The probability of the χ² ellipsoid whose machines are the inliers of the reweighting.
pub const INLIER_PROBABILITY: f64 = 0.975;
/// `Φ⁻¹(INLIER_PROBABILITY)`.
const INLIER_Z: f64 = 1.959_963_984_540_054;

/// Wilson and Hilferty's χ² quantile with `dof` degrees of freedom at the standard normal
/// quantile `z`: `dof·(1 − 2/(9 dof) + z·√(2/(9 dof)))³` (relative error below 1 % from 3
/// degrees of freedom on, at z ≈ 2).
pub fn chi2_quantile_wh(dof: usize, z: f64) -> f64 {
    let d = dof as f64;
    let a = 2.0 / (9.0 * d);
    d * (1.0 - a + z * a.sqrt()).powi(3)
}

/// A Gaussian prior `N(θ̄, Σ)` on named basis parameters, `Σ` symmetric positive definite.
#[derive(Debug, Clone)]
pub struct Prior {
    names: Vec<String>,
    mean: Vec<f64>,
    cov: Vec<f64>,
    /// Lower Cholesky factor `L` of `Σ = L Lᵀ`.
    chol: Mat<f64>,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let m = v.len();
    if m % 2 == 1 {
        v[m / 2]
    } else {
        0.5 * (v[m / 2 - 1] + v[m / 2])
    }
}

impl Prior {
    /// A prior with mean `mean` (`nθ`) and covariance `cov` (row-major `nθ × nθ`), both
    /// finite, `cov` symmetric (to `1e-12` relative) and positive definite.
    pub fn new(names: Vec<String>, mean: Vec<f64>, cov: Vec<f64>) -> Result<Self> {
        let k = names.len();
        if k == 0 {
            return Err(CoreError::invalid(
                "names",
                "expected at least one parameter",
            ));
        }
        if let Some(dup) = (0..k).find(|&i| names[..i].contains(&names[i])) {
            return Err(CoreError::invalid(
                "names",
                format!("{:?} appears more than once", names[dup]),
            ));
        }
        if mean.len() != k {
            return Err(CoreError::shape(
                "mean",
                format!("({k},) (one per name)"),
                format!("({},)", mean.len()),
            ));
        }
        if cov.len() != k * k {
            return Err(CoreError::shape(
                "cov",
                format!("({k}, {k})"),
                format!("{} values", cov.len()),
            ));
        }
        check_finite_vector("mean", &mean, Some(&names))?;
        if let Some(p) = cov.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::NonFinite {
                what: "cov".into(),
                at: At::Element(vec![p / k, p % k]),
                value: cov[p],
            });
        }
        for i in 0..k {
            for j in 0..i {
                let (a, b) = (cov[i * k + j], cov[j * k + i]);
                let scale = (cov[i * k + i] * cov[j * k + j]).abs().sqrt();
                if (a - b).abs() > 1e-12 * scale.max(a.abs()).max(b.abs()) {
                    return Err(CoreError::invalid_at(
                        "cov",
                        format!("not symmetric ({a:e} vs {b:e} at its transpose)"),
                        At::Element(vec![i, j]),
                    ));
                }
            }
        }
        let sym = Mat::from_fn(k, k, |i, j| 0.5 * (cov[i * k + j] + cov[j * k + i]));
        let chol = match sym.llt(Side::Lower) {
            Ok(llt) => llt.L().to_owned(),
            Err(_) => {
                let bad = (0..k).find(|&i| sym[(i, i)] <= 0.0);
                let why = match bad {
                    Some(i) => format!(
                        "the variance of {:?} is {:e}, not positive",
                        names[i],
                        sym[(i, i)]
                    ),
                    None => "it has a non-positive eigenvalue (a combination of the \
                             parameters with no spread)"
                        .to_string(),
                };
                return Err(CoreError::invalid(
                    "cov",
                    format!("expected a symmetric positive definite covariance: {why}"),
                ));
            }
        };
        Ok(Prior {
            names,
            mean,
            cov: (0..k * k).map(|p| sym[(p / k, p % k)]).collect(),
            chol,
        })
    }

    /// The robust estimate from `m` machines' θ (`samples` row-major `m × nθ`, one machine per
    /// row) with shrinkage `λ` in `[0, 1]` (see the module's documentation).
    pub fn from_samples(names: Vec<String>, samples: &[f64], shrinkage: f64) -> Result<Self> {
        let k = names.len();
        if k == 0 || samples.len() % k != 0 {
            return Err(CoreError::shape(
                "samples",
                format!("(machines, {k})"),
                format!("{} values", samples.len()),
            ));
        }
        let m = samples.len() / k;
        if m < MIN_SAMPLES {
            return Err(CoreError::invalid(
                "samples",
                format!("expected at least {MIN_SAMPLES} machines, got {m}"),
            ));
        }
        if !(0.0..=1.0).contains(&shrinkage) {
            return Err(CoreError::invalid(
                "shrinkage",
                format!("expected a value in [0, 1], got {shrinkage}"),
            ));
        }
        if let Some(p) = samples.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::NonFinite {
                what: "samples".into(),
                at: At::Row {
                    row: p / k,
                    index: p % k,
                },
                value: samples[p],
            });
        }
        let col = |j: usize| -> Vec<f64> { (0..m).map(|i| samples[i * k + j]).collect() };
        let mut centre = Vec::with_capacity(k);
        let mut spread = Vec::with_capacity(k);
        for j in 0..k {
            let mut c = col(j);
            let med = median(&mut c);
            let mut dev: Vec<f64> = c.iter().map(|v| (v - med).abs()).collect();
            let s = MAD_SCALE * median(&mut dev);
            if s <= 0.0 || !s.is_finite() {
                return Err(CoreError::invalid(
                    "samples",
                    format!(
                        "parameter {:?} has no spread across the machines (more than half \
                         share the value {med:e}): a prior needs a positive spread for each",
                        names[j]
                    ),
                ));
            }
            centre.push(med);
            spread.push(s);
        }
        let u: Vec<Vec<f64>> = (0..k)
            .map(|j| {
                col(j)
                    .iter()
                    .map(|v| ((v - centre[j]) / spread[j]).clamp(-HUBER_CLIP, HUBER_CLIP))
                    .collect()
            })
            .collect();
        let mu: Vec<f64> = u.iter().map(|x| x.iter().sum::<f64>() / m as f64).collect();
        let cross = |a: usize, b: usize| -> f64 {
            u[a].iter()
                .zip(&u[b])
                .map(|(x, y)| (x - mu[a]) * (y - mu[b]))
                .sum()
        };
        let var: Vec<f64> = (0..k).map(|j| cross(j, j)).collect();
        let mut cov = vec![0.0; k * k];
        for a in 0..k {
            for b in 0..k {
                let r = if a == b {
                    1.0
                } else if var[a] > 0.0 && var[b] > 0.0 {
                    (1.0 - shrinkage) * cross(a, b) / (var[a] * var[b]).sqrt()
                } else {
                    0.0
                };
                cov[a * k + b] = r * spread[a] * spread[b];
            }
        }
        let first = Prior::new(names, centre, cov)?;
        // 2. one reweighting step
        let cut = chi2_quantile_wh(k, INLIER_Z);
        let mut inl = Vec::new();
        for i in 0..m {
            let (_, d2) = first.check(&samples[i * k..(i + 1) * k])?;
            if d2 <= cut {
                inl.push(i);
            }
        }
        let q = inl.len();
        if q < k + 2 {
            return Ok(first);
        }
        let mean: Vec<f64> = (0..k)
            .map(|j| inl.iter().map(|&i| samples[i * k + j]).sum::<f64>() / q as f64)
            .collect();
        let c = |a: usize, b: usize| -> f64 {
            inl.iter()
                .map(|&i| (samples[i * k + a] - mean[a]) * (samples[i * k + b] - mean[b]))
                .sum::<f64>()
                / (q - 1) as f64
        };
        let var: Vec<f64> = (0..k).map(|j| c(j, j)).collect();
        if var.iter().any(|&v| v <= 0.0 || !v.is_finite()) {
            return Ok(first);
        }
        let mut cov = vec![0.0; k * k];
        for a in 0..k {
            for b in 0..k {
                cov[a * k + b] = if a == b {
                    var[a]
                } else {
                    (1.0 - shrinkage) * c(a, b)
                };
            }
        }
        Ok(Prior::new(first.names.clone(), mean, cov).unwrap_or(first))
    }

    /// The parameter names, in θ order.
    pub fn names(&self) -> &[String] {
        &self.names
    }
    /// `θ̄`.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    /// `Σ`, row-major.
    pub fn cov(&self) -> &[f64] {
        &self.cov
    }
    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.names.len()
    }
    /// Always false (a prior has at least one parameter).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// `L⁻¹` (lower triangular): `(L⁻¹)ᵀL⁻¹ = Σ⁻¹`.
    pub fn inverse_root(&self) -> Mat<f64> {
        let k = self.len();
        let l = &self.chol;
        let mut x = Mat::<f64>::zeros(k, k);
        for c in 0..k {
            for i in c..k {
                let mut s = if i == c { 1.0 } else { 0.0 };
                for j in c..i {
                    s -= l[(i, j)] * x[(j, c)];
                }
                x[(i, c)] = s / l[(i, i)];
            }
        }
        x
    }

    /// The precision `Σ⁻¹`.
    pub fn precision(&self) -> Mat<f64> {
        let r = self.inverse_root();
        r.transpose() * &r
    }

    fn check_theta(&self, theta: &[f64]) -> Result<()> {
        if theta.len() != self.len() {
            return Err(CoreError::shape(
                "theta",
                format!("({},)", self.len()),
                format!("({},)", theta.len()),
            ));
        }
        check_finite_vector("theta", theta, Some(&self.names))
    }

    /// `(z, d²)` of a machine's θ: `z_k = (θ_k − θ̄_k)/√Σ_kk` and the squared Mahalanobis
    /// distance `(θ − θ̄)ᵀΣ⁻¹(θ − θ̄)`.
    pub fn check(&self, theta: &[f64]) -> Result<(Vec<f64>, f64)> {
        self.check_theta(theta)?;
        let k = self.len();
        let dev: Vec<f64> = theta.iter().zip(&self.mean).map(|(t, m)| t - m).collect();
        let z = (0..k)
            .map(|i| dev[i] / self.cov[i * k + i].sqrt())
            .collect();
        // d² = ‖L⁻¹(θ − θ̄)‖²: one forward substitution L y = θ − θ̄ (no inverse formed)
        let l = &self.chol;
        let mut y = vec![0.0; k];
        for i in 0..k {
            let s: f64 = (0..i).map(|j| l[(i, j)] * y[j]).sum();
            y[i] = (dev[i] - s) / l[(i, i)];
        }
        let d2 = y.iter().map(|v| v * v).sum();
        Ok((z, d2))
    }

    /// Positions of this prior's parameters in `names` (the same set, any order); an error
    /// naming what is missing and what is unexpected otherwise.
    pub fn positions(&self, names: &[String]) -> Result<Vec<usize>> {
        let missing: Vec<&String> = self.names.iter().filter(|n| !names.contains(n)).collect();
        let extra: Vec<&String> = names.iter().filter(|n| !self.names.contains(n)).collect();
        if !missing.is_empty() || !extra.is_empty() {
            return Err(CoreError::invalid(
                "prior",
                format!(
                    "its parameters do not match the basis' columns: missing from the basis \
                     {missing:?}, not in the prior {extra:?}"
                ),
            ));
        }
        Ok(names
            .iter()
            .map(|n| self.names.iter().position(|p| p == n).expect("checked"))
            .collect())
    }
}

/// The squared Mahalanobis distance of each of `m` machines (`samples` row-major `m × nθ`)
/// to the estimate ([`Prior::from_samples`], shrinkage `λ`) from the other `m − 1`: `m`
/// distances of healthy machines not used to build their prior, the calibration of the
/// health check's threshold. Needs `m − 1 >= MIN_SAMPLES`.
pub fn leave_one_out_distances(
    names: Vec<String>,
    samples: &[f64],
    shrinkage: f64,
) -> Result<Vec<f64>> {
    let k = names.len();
    // validates names, shape, finiteness, shrinkage and the spread of the whole fleet
    Prior::from_samples(names.clone(), samples, shrinkage)?;
    let m = samples.len() / k;
    if m <= MIN_SAMPLES {
        return Err(CoreError::invalid(
            "samples",
            format!(
                "expected at least {} machines to calibrate the check by leaving one out, got {m}",
                MIN_SAMPLES + 1
            ),
        ));
    }
    (0..m)
        .map(|i| {
            let rest: Vec<f64> = samples[..i * k]
                .iter()
                .chain(&samples[(i + 1) * k..])
                .copied()
                .collect();
            let p = Prior::from_samples(names.clone(), &rest, shrinkage)?;
            Ok(p.check(&samples[i * k..(i + 1) * k])?.1)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(k: usize) -> Vec<String> {
        (0..k).map(|i| format!("p{i}")).collect()
    }

    #[test]
    fn check_is_mahalanobis_and_z() {
        let cov = vec![4.0, 1.0, 1.0, 2.0];
        let p = Prior::new(names(2), vec![1.0, -1.0], cov).unwrap();
        let (z, d2) = p.check(&[3.0, 0.0]).unwrap();
        assert!((z[0] - 1.0).abs() < 1e-15 && (z[1] - 1.0 / 2f64.sqrt()).abs() < 1e-15);
        // inverse of [[4, 1], [1, 2]] is [[2, -1], [-1, 4]] / 7
        let want = (2.0 * 4.0 - 2.0 * 2.0 + 4.0 * 1.0) / 7.0;
        assert!((d2 - want).abs() < 1e-13, "{d2} vs {want}");
        let pr = p.precision();
        assert!((pr[(0, 1)] + 1.0 / 7.0).abs() < 1e-15);
    }

    #[test]
    fn bad_covariances_are_named() {
        let e = Prior::new(names(2), vec![0.0; 2], vec![1.0, 2.0, 2.0, 1.0]).unwrap_err();
        assert!(e.to_string().contains("positive definite"), "{e}");
        let e = Prior::new(names(2), vec![0.0; 2], vec![1.0, 0.5, 0.4, 1.0]).unwrap_err();
        assert!(e.to_string().contains("not symmetric"), "{e}");
        let e = Prior::new(names(2), vec![0.0; 2], vec![-1.0, 0.0, 0.0, 1.0]).unwrap_err();
        assert!(e.to_string().contains("\"p0\""), "{e}");
        let e = Prior::new(names(2), vec![0.0, f64::NAN], vec![1.0, 0.0, 0.0, 1.0]).unwrap_err();
        assert!(e.to_string().contains("\"p1\""), "{e}");
    }

    #[test]
    fn robust_estimate_ignores_a_faulty_machine() {
        // 9 machines on a line θ1 = 2θ0 (plus a little scatter) and one far off
        let mut s = Vec::new();
        for i in 0..9 {
            let x = i as f64 - 4.0;
            s.extend([10.0 + x, 20.0 + 2.0 * x + 0.1 * (i % 3) as f64]);
        }
        s.extend([1000.0, -500.0]);
        let p = Prior::from_samples(names(2), &s, 0.0).unwrap();
        // the reweighting drops the faulty machine: the centre is the others' mean
        assert!((p.mean()[0] - 10.0).abs() < 1e-12, "{:?}", p.mean());
        assert!((p.mean()[1] - 20.1).abs() < 1e-12, "{:?}", p.mean());
        let c = p.cov();
        let r = c[1] / (c[0] * c[3]).sqrt();
        assert!(r > 0.8, "correlation {r}");
        let (_, d2) = p.check(&[1000.0, -500.0]).unwrap();
        assert!(d2 > 1e3);
        let e = Prior::from_samples(names(2), &[1.0, 2.0, 1.0, 3.0, 1.0, 4.0], 0.2).unwrap_err();
        assert!(e.to_string().contains("\"p0\" has no spread"), "{e}");
    }

    #[test]
    fn leave_one_out_is_each_machine_against_the_others() {
        let s: Vec<f64> = (0..12)
            .flat_map(|i| {
                let x = i as f64;
                [1.0 + 0.1 * (x * 1.3).sin(), 2.0 + 0.2 * (x * 0.7).cos()]
            })
            .collect();
        let d = leave_one_out_distances(names(2), &s, 0.2).unwrap();
        assert_eq!(d.len(), 12);
        let rest: Vec<f64> = s[2..].to_vec();
        let p = Prior::from_samples(names(2), &rest, 0.2).unwrap();
        assert_eq!(d[0], p.check(&s[..2]).unwrap().1);
        let e = leave_one_out_distances(names(2), &s[..6], 0.2).unwrap_err();
        assert!(e.to_string().contains("at least 4 machines"), "{e}");
    }
}
