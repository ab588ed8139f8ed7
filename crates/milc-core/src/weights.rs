//! Diagonal weights We, Wf, WΔf of the norm-optimal cost (II.4).
//!
//! A weight is diagonal in the lifted space and given as a scalar (the same on every channel
//! and sample), one value per channel, or one value per sample and channel. Every value must
//! be finite and `>= 0`. [`Weights`] holds the three weights of one learning law, checked
//! against the operator's channels.

use crate::error::{fmt_shape, At, CoreError, Result};
use crate::toeplitz::BlockToeplitz;

/// A diagonal weight on a `c`-channel signal of `n` samples.
#[derive(Debug, Clone, PartialEq)]
pub enum Weight {
    /// `w·I`.
    Scalar(f64),
    /// One value per channel.
    Channel(Vec<f64>),
    /// One value per sample and channel, lifted channel-major (`w[ch·n + t]`).
    Sample(Vec<f64>),
}

fn check_values(name: &str, values: &[f64], at: impl Fn(usize) -> Option<At>) -> Result<()> {
    match values.iter().position(|v| !v.is_finite() || *v < 0.0) {
        None => Ok(()),
        Some(pos) => {
            let v = values[pos];
            let kind = if v.is_finite() {
                "negative"
            } else {
                "not finite"
            };
            let message = format!("weights must be finite and >= 0, got {kind} value {v}");
            Err(match at(pos) {
                Some(at) => CoreError::invalid_at(name, message, at),
                None => CoreError::invalid(name, message),
            })
        }
    }
}

impl Weight {
    /// A weight as given from an array of `shape` holding `values` (row-major): `()` or `(1,)`
    /// a scalar, `(c,)` one value per channel, `(n, c)` one per sample (time along axis 0,
    /// the signal convention). `name` is used in error messages.
    pub fn from_array(
        name: &str,
        values: &[f64],
        shape: &[usize],
        c: usize,
        n: usize,
    ) -> Result<Self> {
        let count: usize = shape.iter().product();
        if count != values.len() {
            return Err(CoreError::shape(
                name,
                format!("{count} values for shape {}", fmt_shape(shape)),
                format!("{} values", values.len()),
            ));
        }
        match shape {
            [] | [1] => {
                check_values(name, values, |_| None)?;
                Ok(Weight::Scalar(values[0]))
            }
            [k] if *k == c => {
                check_values(name, values, |p| Some(At::Channel(p)))?;
                Ok(Weight::Channel(values.to_vec()))
            }
            [t, k] if *t == n && *k == c => {
                check_values(name, values, |p| {
                    Some(At::Signal {
                        channel: p % c,
                        sample: p / c,
                    })
                })?;
                let mut lifted = vec![0.0; n * c];
                for (p, &v) in values.iter().enumerate() {
                    lifted[(p % c) * n + p / c] = v;
                }
                Ok(Weight::Sample(lifted))
            }
            _ => Err(CoreError::invalid(
                name,
                format!(
                    "expected a scalar, shape ({c},) (per channel) or ({n}, {c}) (per sample), \
                     got shape {}",
                    fmt_shape(shape)
                ),
            )),
        }
    }

    /// Build a weight from `values`: 1 value (scalar), `c` values (per channel) or `c·n`
    /// values (per sample, lifted channel-major). `name` is used in error messages.
    pub fn from_values(name: &str, values: Vec<f64>, c: usize, n: usize) -> Result<Self> {
        match values.len() {
            1 => Weight::from_array(name, &values, &[], c, n),
            l if l == c => Weight::from_array(name, &values, &[c], c, n),
            l if l == c * n => {
                check_values(name, &values, |p| {
                    Some(At::Signal {
                        channel: p / n,
                        sample: p % n,
                    })
                })?;
                Ok(Weight::Sample(values))
            }
            l => Err(CoreError::shape(
                name,
                format!("1, {c} (per channel) or {} (per sample) values", c * n),
                format!("{l} values"),
            )),
        }
    }

    /// Check that this weight fits `c` channels of `n` samples.
    pub fn check_fits(&self, name: &str, c: usize, n: usize) -> Result<()> {
        let ok = match self {
            Weight::Scalar(_) => true,
            Weight::Channel(v) => v.len() == c,
            Weight::Sample(v) => v.len() == c * n,
        };
        if ok {
            Ok(())
        } else {
            Err(CoreError::shape(
                name,
                format!("a scalar, {c} or {} values", c * n),
                "a different length",
            ))
        }
    }

    /// The weight of channel `ch` at sample `t` (trial length `n`).
    #[inline]
    pub fn at(&self, ch: usize, t: usize, n: usize) -> f64 {
        match self {
            Weight::Scalar(w) => *w,
            Weight::Channel(w) => w[ch],
            Weight::Sample(w) => w[ch * n + t],
        }
    }

    /// True when every value is zero.
    pub fn is_zero(&self) -> bool {
        match self {
            Weight::Scalar(w) => *w == 0.0,
            Weight::Channel(w) | Weight::Sample(w) => w.iter().all(|v| *v == 0.0),
        }
    }

    /// `out = W·x` for a lifted `x` of `c` channels × `n` samples.
    pub fn mul(&self, x: &[f64], out: &mut [f64], n: usize) {
        match self {
            Weight::Scalar(w) => out.iter_mut().zip(x).for_each(|(o, v)| *o = w * v),
            Weight::Channel(w) => {
                for (ch, wc) in w.iter().enumerate() {
                    let r = ch * n..(ch + 1) * n;
                    out[r.clone()]
                        .iter_mut()
                        .zip(&x[r])
                        .for_each(|(o, v)| *o = wc * v);
                }
            }
            Weight::Sample(w) => out
                .iter_mut()
                .zip(x)
                .zip(w)
                .for_each(|((o, v), wv)| *o = wv * v),
        }
    }

    /// `y += W·x` for a lifted `x` of `c` channels × `n` samples.
    pub fn mul_add(&self, x: &[f64], y: &mut [f64], n: usize) {
        match self {
            Weight::Scalar(w) => y.iter_mut().zip(x).for_each(|(a, b)| *a += w * b),
            w => {
                for (q, (a, b)) in y.iter_mut().zip(x).enumerate() {
                    *a += w.at(q / n, q % n, n) * b;
                }
            }
        }
    }

    /// The largest value (0 for an all-zero weight).
    pub fn max_value(&self) -> f64 {
        match self {
            Weight::Scalar(v) => *v,
            Weight::Channel(v) | Weight::Sample(v) => v.iter().fold(0.0, |a, b| a.max(*b)),
        }
    }

    /// The smallest value.
    pub fn min_value(&self) -> f64 {
        match self {
            Weight::Scalar(v) => *v,
            Weight::Channel(v) | Weight::Sample(v) => {
                v.iter().fold(f64::INFINITY, |a, b| a.min(*b))
            }
        }
    }

    /// `s·W`.
    pub fn scaled(&self, s: f64) -> Weight {
        match self {
            Weight::Scalar(v) => Weight::Scalar(v * s),
            Weight::Channel(v) => Weight::Channel(v.iter().map(|x| x * s).collect()),
            Weight::Sample(v) => Weight::Sample(v.iter().map(|x| x * s).collect()),
        }
    }

    /// The full lifted diagonal (`c·n` values).
    pub fn diagonal(&self, c: usize, n: usize) -> Vec<f64> {
        (0..c * n).map(|q| self.at(q / n, q % n, n)).collect()
    }

    /// The mean over samples of each channel (used by the circulant preconditioner).
    pub fn channel_means(&self, c: usize, n: usize) -> Vec<f64> {
        match self {
            Weight::Scalar(w) => vec![*w; c],
            Weight::Channel(w) => w.clone(),
            Weight::Sample(w) => (0..c)
                .map(|ch| w[ch * n..(ch + 1) * n].iter().sum::<f64>() / n as f64)
                .collect(),
        }
    }

    /// `self + other` (both on `c` channels × `n` samples).
    pub fn sum(&self, other: &Weight, c: usize, n: usize) -> Weight {
        match (self, other) {
            (Weight::Scalar(a), Weight::Scalar(b)) => Weight::Scalar(a + b),
            (Weight::Sample(_), _) | (_, Weight::Sample(_)) => Weight::Sample(
                (0..c * n)
                    .map(|q| self.at(q / n, q % n, n) + other.at(q / n, q % n, n))
                    .collect(),
            ),
            _ => Weight::Channel(
                (0..c)
                    .map(|ch| self.at(ch, 0, n) + other.at(ch, 0, n))
                    .collect(),
            ),
        }
    }
}

/// The weights of (II.4) for one operator: `We` on its `ny` outputs, `Wf` and `WΔf` on its
/// `nu` inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// Error weight We.
    pub we: Weight,
    /// Feedforward weight Wf.
    pub wf: Weight,
    /// Feedforward-change weight WΔf.
    pub wdf: Weight,
}

impl Weights {
    /// The three weights, checked against the channels and trial length of `j`.
    pub fn new(j: &BlockToeplitz, we: Weight, wf: Weight, wdf: Weight) -> Result<Self> {
        let (ny, nu, n) = (j.ny(), j.nu(), j.n());
        we.check_fits("We", ny, n)?;
        wf.check_fits("Wf", nu, n)?;
        wdf.check_fits("Wdf", nu, n)?;
        Ok(Weights { we, wf, wdf })
    }

    /// `Wf + WΔf` on `nu` channels of `n` samples.
    pub fn wf_plus_wdf(&self, nu: usize, n: usize) -> Weight {
        self.wf.sum(&self.wdf, nu, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_values_and_errors() {
        let s = Weight::from_values("We", vec![2.0], 3, 4).unwrap();
        let c = Weight::from_values("We", vec![1.0, 2.0, 3.0], 3, 4).unwrap();
        let p = Weight::from_values("We", (0..12).map(f64::from).collect(), 3, 4).unwrap();
        assert_eq!(s.at(2, 3, 4), 2.0);
        assert_eq!(c.at(2, 3, 4), 3.0);
        assert_eq!(p.at(2, 3, 4), 11.0);
        let sum = c.sum(&p, 3, 4);
        assert_eq!(sum.at(1, 1, 4), 2.0 + 5.0);
        assert_eq!(s.sum(&c, 3, 4), Weight::Channel(vec![3.0, 4.0, 5.0]));
        assert_eq!(p.channel_means(3, 4), vec![1.5, 5.5, 9.5]);
        let mut out = vec![0.0; 12];
        p.mul(&[1.0; 12], &mut out, 4);
        assert_eq!(out[5], 5.0);
        let err = Weight::from_values("Wf", vec![1.0, -1.0, 0.0], 3, 4).unwrap_err();
        assert!(err.to_string().contains("Wf") && err.to_string().contains("channel 1"));
        let err = Weight::from_values("Wdf", vec![1.0; 5], 3, 4).unwrap_err();
        assert!(matches!(err, CoreError::Shape { .. }));
        assert!(Weight::from_values("We", vec![f64::NAN], 3, 4).is_err());
    }

    #[test]
    fn arrays_as_given() {
        // (n, c) row-major: value at sample t, channel ch is t*10 + ch
        let (n, c) = (4, 3);
        let vals: Vec<f64> = (0..n * c).map(|p| ((p / c) * 10 + p % c) as f64).collect();
        let w = Weight::from_array("We", &vals, &[n, c], c, n).unwrap();
        assert_eq!(w.at(2, 3, n), 32.0);
        let mut bad = vals.clone();
        bad[2 * c + 1] = -1.0;
        let e = Weight::from_array("We", &bad, &[n, c], c, n).unwrap_err();
        assert!(e.to_string().ends_with("at channel 1, sample 2"), "{e}");
        let e = Weight::from_array("Wf", &[1.0; 2], &[2], c, n).unwrap_err();
        assert!(
            e.to_string()
                .contains("(3,) (per channel) or (4, 3) (per sample), got shape (2,)"),
            "{e}"
        );
        assert_eq!(
            Weight::from_array("We", &[2.0], &[], c, n).unwrap(),
            Weight::Scalar(2.0)
        );
    }
}
