//! The stable inverse of a rational basis' denominator, applied per input row in one pass.
//!
//! A row's denominator a(q) is factored (by the caller) into `gain · causal(q⁻¹) ·
//! anticausal(q) · q^(−shift)`, both polynomials monic: its roots inside the unit circle
//! (`causal`, applied forwards in time) and the reciprocals of those outside (`anticausal`,
//! applied backwards), with zero initial and final conditions. [`apply_stable_inverse`]
//! applies, per row, `x ↦ q^shift · anticausal⁻¹ · causal⁻¹ · x / gain` to every column of an
//! `(n, nu, k)` stack at once: the same recursions as `scipy.signal.lfilter([1/gain], causal,
//! x)` and the time-reversed `lfilter([1], anticausal, ·)`, then the shift.

use crate::error::{At, CoreError, Result};

/// The factored inverse of one row's denominator (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct StableInverse {
    /// The gain g; the row is divided by it.
    pub gain: f64,
    /// Monic `[1, c1, …, cp]`: `y[t] = v[t] − Σ c_i y[t − i]`.
    pub causal: Vec<f64>,
    /// Monic `[1, d1, …, dm]`: `y[t] = v[t] − Σ d_i y[t + i]`.
    pub anticausal: Vec<f64>,
    /// `q^shift`: `out[t] = y[t + shift]`, zero outside the trial.
    pub shift: i64,
}

impl StableInverse {
    fn check(&self, row: usize) -> Result<()> {
        if !(self.gain.is_finite() && self.gain != 0.0) {
            return Err(CoreError::invalid(
                "gains",
                format!(
                    "row {row}: expected a finite non-zero gain, got {}",
                    self.gain
                ),
            ));
        }
        for (what, p) in [("causal", &self.causal), ("anticausal", &self.anticausal)] {
            if p.first() != Some(&1.0) {
                return Err(CoreError::invalid(
                    what,
                    format!("row {row}: expected a monic polynomial [1, …], got {p:?}"),
                ));
            }
            if let Some(i) = p.iter().position(|v| !v.is_finite()) {
                return Err(CoreError::NonFinite {
                    what: what.to_string(),
                    at: At::Row { row, index: i },
                    value: p[i],
                });
            }
        }
        Ok(())
    }
}

/// Per row `r` of `nu`, the stable inverse `rows[r]` applied along time to the `k` columns of
/// `x`, a row-major `(n, nu, k)` stack (`x[(t·nu + r)·k + c]`); returns the same layout.
pub fn apply_stable_inverse(
    x: &[f64],
    n: usize,
    nu: usize,
    k: usize,
    rows: &[StableInverse],
) -> Result<Vec<f64>> {
    let len = n.checked_mul(nu).and_then(|v| v.checked_mul(k));
    if len != Some(x.len()) {
        return Err(CoreError::shape(
            "x",
            format!(
                "({n}, {nu}, {k}): {} values",
                len.map_or("too many".into(), |v| v.to_string())
            ),
            format!("{} values", x.len()),
        ));
    }
    if rows.len() != nu {
        return Err(CoreError::shape(
            "rows",
            format!("{nu} rows (one per input)"),
            format!("{}", rows.len()),
        ));
    }
    for (r, inv) in rows.iter().enumerate() {
        inv.check(r)?;
    }
    let stride = nu * k;
    let mut out = vec![0.0; x.len()];
    let mut h = vec![0.0; n * k];
    for (r, inv) in rows.iter().enumerate() {
        let scale = 1.0 / inv.gain;
        for t in 0..n {
            let src = &x[t * stride + r * k..t * stride + (r + 1) * k];
            for (d, s) in h[t * k..(t + 1) * k].iter_mut().zip(src) {
                *d = scale * s;
            }
        }
        // forwards: y[t] = v[t] − Σ c_i y[t − i]
        for t in 1..n {
            let (past, now) = h.split_at_mut(t * k);
            let now = &mut now[..k];
            for (i, &c) in inv.causal.iter().enumerate().skip(1).take(t) {
                let prev = &past[(t - i) * k..(t - i + 1) * k];
                for (y, p) in now.iter_mut().zip(prev) {
                    *y -= c * p;
                }
            }
        }
        // backwards: y[t] = v[t] − Σ d_i y[t + i]
        for t in (0..n.saturating_sub(1)).rev() {
            let (now, later) = h.split_at_mut((t + 1) * k);
            let now = &mut now[t * k..];
            for (i, &d) in inv.anticausal.iter().enumerate().skip(1).take(n - 1 - t) {
                let next = &later[(i - 1) * k..i * k];
                for (y, p) in now.iter_mut().zip(next) {
                    *y -= d * p;
                }
            }
        }
        for t in 0..n {
            let from = t as i64 + inv.shift;
            if from < 0 || from >= n as i64 {
                continue; // zero outside the trial (out starts at zero)
            }
            let from = from as usize;
            out[t * stride + r * k..t * stride + (r + 1) * k]
                .copy_from_slice(&h[from * k..(from + 1) * k]);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[f64], inv: &StableInverse) -> Vec<f64> {
        let n = x.len();
        let mut y: Vec<f64> = x.iter().map(|v| v / inv.gain).collect();
        for t in 0..n {
            for i in 1..inv.causal.len() {
                if t >= i {
                    y[t] -= inv.causal[i] * y[t - i];
                }
            }
        }
        for t in (0..n).rev() {
            for i in 1..inv.anticausal.len() {
                if t + i < n {
                    y[t] -= inv.anticausal[i] * y[t + i];
                }
            }
        }
        (0..n)
            .map(|t| {
                let s = t as i64 + inv.shift;
                if (0..n as i64).contains(&s) {
                    y[s as usize]
                } else {
                    0.0
                }
            })
            .collect()
    }

    #[test]
    fn matches_the_scalar_recursions_per_row_and_column() {
        let (n, nu, k) = (37, 2, 3);
        let x: Vec<f64> = (0..n * nu * k)
            .map(|i| ((i * 7919) % 101) as f64 - 50.0)
            .collect();
        let rows = vec![
            StableInverse {
                gain: 2.0,
                causal: vec![1.0, -1.2, 0.5],
                anticausal: vec![1.0],
                shift: -1,
            },
            StableInverse {
                gain: -0.5,
                causal: vec![1.0, -0.3],
                anticausal: vec![1.0, -0.6, 0.1],
                shift: 2,
            },
        ];
        let out = apply_stable_inverse(&x, n, nu, k, &rows).unwrap();
        for (r, inv) in rows.iter().enumerate() {
            for c in 0..k {
                let col: Vec<f64> = (0..n).map(|t| x[(t * nu + r) * k + c]).collect();
                let want = naive(&col, inv);
                for t in 0..n {
                    let got = out[(t * nu + r) * k + c];
                    assert!(
                        (got - want[t]).abs() <= 1e-12 * (1.0 + want[t].abs()),
                        "{r} {c} {t}"
                    );
                }
            }
        }
    }

    #[test]
    fn rejects_bad_shapes_and_filters() {
        let ok = StableInverse {
            gain: 1.0,
            causal: vec![1.0],
            anticausal: vec![1.0],
            shift: 0,
        };
        assert!(apply_stable_inverse(&[0.0; 5], 3, 1, 2, std::slice::from_ref(&ok)).is_err());
        assert!(apply_stable_inverse(&[0.0; 6], 3, 1, 2, &[]).is_err());
        let mut bad = ok.clone();
        bad.gain = 0.0;
        let e = apply_stable_inverse(&[0.0; 6], 3, 1, 2, &[bad]).unwrap_err();
        assert!(e.to_string().starts_with("gains: row 0"), "{e}");
        let mut bad = ok.clone();
        bad.causal = vec![2.0, 1.0];
        assert!(apply_stable_inverse(&[0.0; 6], 3, 1, 2, &[bad]).is_err());
        let mut bad = ok;
        bad.anticausal = vec![1.0, f64::NAN];
        let e = apply_stable_inverse(&[0.0; 6], 3, 1, 2, &[bad]).unwrap_err();
        assert!(e.to_string().contains("row 0, index 1"), "{e}");
    }
}
