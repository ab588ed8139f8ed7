//! Diagonal weights We, Wf, WΔf of the norm-optimal cost (II.4).
//!
//! A weight is diagonal in the lifted space and given as a scalar (the same on every channel
//! and sample), one value per channel, or one value per sample and channel (lifted,
//! channel-major `c·n` values). Every value must be finite and `>= 0`.

use crate::error::{CoreError, Result};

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

impl Weight {
    /// Build a weight from `values`: 1 value (scalar), `c` values (per channel) or `c·n`
    /// values (per sample, channel-major). `name` is used in error messages.
    pub fn from_values(name: &str, values: Vec<f64>, c: usize, n: usize) -> Result<Self> {
        if let Some(pos) = values.iter().position(|v| !v.is_finite() || *v < 0.0) {
            let v = values[pos];
            let kind = if v.is_finite() {
                "negative"
            } else {
                "not finite"
            };
            let at = if values.len() == 1 {
                String::new()
            } else if values.len() == c {
                format!(" at channel {pos}")
            } else if let Some(ch) = pos.checked_div(n) {
                format!(" at channel {ch}, sample {}", pos % n)
            } else {
                String::new()
            };
            return Err(CoreError::InvalidArgument(format!(
                "{name}: weights must be finite and >= 0, got {kind} value {v}{at}"
            )));
        }
        match values.len() {
            1 => Ok(Weight::Scalar(values[0])),
            l if l == c => Ok(Weight::Channel(values)),
            l if l == c * n => Ok(Weight::Sample(values)),
            l => Err(CoreError::shape(
                name,
                format!("1, {c} (per channel) or {} (per sample) values", c * n),
                format!("{l} values"),
            )),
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
}
