//! Discrete LTI filters `b(q⁻¹)/a(q⁻¹)` over a trial: the signal laws' Q and L filters.
//!
//! A filter is a cascade of sections `(b, a)`, coefficients in powers of `q⁻¹`. Each
//! section runs from rest (zero initial conditions), `a₀·y[t] = Σᵢ bᵢ·x[t − i] −
//! Σ_{i≥1} aᵢ·y[t − i]` (SciPy's `lfilter` convention), in the transposed direct form II.
//! [`check_section`] refuses a section that is not realisable (`a₀ = 0`) or not stable (a
//! pole on or outside the unit circle), naming the poles; [`cascade`] filters the columns
//! of a signal; [`frequency_response`] is the cascade's `Πₛ bₛ(e^{−jω})/aₛ(e^{−jω})`.

use num_complex::Complex64;

use crate::error::{fmt_g, At, CoreError, Result};
use crate::rational::roots;

/// One section of a cascade: numerator `b` and denominator `a`, in powers of `q⁻¹`.
#[derive(Clone, Debug, PartialEq)]
pub struct Section {
    /// `b₀, b₁, …`: `Σᵢ bᵢ·x[t − i]`.
    pub b: Vec<f64>,
    /// `a₀, a₁, …` with `a₀ != 0`.
    pub a: Vec<f64>,
}

/// A pole as Python writes it with `.6g`: real poles as a number, complex ones `(re±imj)`
/// (a zero part without its sign).
fn pole(z: Complex64) -> String {
    let re = fmt_g(z.re + 0.0, 6);
    if z.im == 0.0 {
        return re;
    }
    let sign = if z.im < 0.0 { "-" } else { "+" };
    format!("({re}{sign}{}j)", fmt_g(z.im.abs(), 6))
}

/// Refuses the section `b/a` unless both are non-empty and finite, `a₀ != 0` (realisable)
/// and every pole (root of `a` in `z`) lies strictly inside the unit circle. `what` names
/// the coefficients and `row` the channel row they are for, if the filter has one per
/// channel.
pub fn check_section(what: &str, row: Option<usize>, b: &[f64], a: &[f64]) -> Result<()> {
    let at = row.map_or(String::new(), |r| format!("row {r}: "));
    for (name, c) in [("b", b), ("a", a)] {
        if c.is_empty() {
            return Err(CoreError::invalid(
                what,
                format!("{at}expected at least one coefficient of {name}"),
            ));
        }
        if let Some(i) = c.iter().position(|v| !v.is_finite()) {
            let place = match row {
                Some(row) => At::Row { row, index: i },
                None => At::Index {
                    index: i,
                    name: None,
                },
            };
            return Err(CoreError::NonFinite {
                what: format!("{what} ({name})"),
                at: place,
                value: c[i],
            });
        }
    }
    if a[0] == 0.0 {
        return Err(CoreError::invalid(
            what,
            "expected a[..., 0] != 0 (the filter must be realisable)",
        ));
    }
    let out: Vec<Complex64> = if a.len() > 1 {
        roots(a)
            .into_iter()
            .filter(|z| z.norm() >= 1.0 || z.norm().is_nan())
            .collect()
    } else {
        Vec::new()
    };
    if out.is_empty() {
        return Ok(());
    }
    let shown: Vec<String> = out.into_iter().map(pole).collect();
    Err(CoreError::invalid(
        what,
        format!(
            "{at}the filter is unstable: pole(s) {} on or outside the unit circle (|p| >= 1); \
             an ILC filter must be stable, |p| < 1",
            shown.join(", ")
        ),
    ))
}

/// The cascade `sections` applied from rest along time to each of the `k` columns of `x`,
/// a row-major `(n, k)` signal (`x[t·k + c]`); the same layout back. Each section must be
/// realisable (non-empty, `a₀ != 0`); stability is [`check_section`]'s, which a filter's
/// owner runs once. Finite inputs may overflow to ±∞; the caller judges the result.
pub fn cascade(sections: &[Section], x: &[f64], n: usize, k: usize) -> Result<Vec<f64>> {
    if n.checked_mul(k) != Some(x.len()) {
        return Err(CoreError::shape(
            "x",
            format!("({n}, {k})"),
            format!("{} values", x.len()),
        ));
    }
    if let Some(i) = sections
        .iter()
        .position(|s| s.b.is_empty() || s.a.first().is_none_or(|&a0| a0 == 0.0))
    {
        return Err(CoreError::invalid(
            "sections",
            format!("section {i}: expected coefficients b and a with a[0] != 0"),
        ));
    }
    let mut y = x.to_vec();
    if n == 0 || k == 0 {
        return Ok(y);
    }
    for s in sections {
        // monic, both padded to one length of at least 3
        let m = s.b.len().max(s.a.len()).max(3);
        let coef = |c: &[f64], i: usize| c.get(i).map_or(0.0, |v| v / s.a[0]);
        let b: Vec<f64> = (0..m).map(|i| coef(&s.b, i)).collect();
        let a: Vec<f64> = (0..m).map(|i| coef(&s.a, i)).collect();
        if m == 3 {
            biquad(&mut y, k, [b[0], b[1], b[2]], [a[1], a[2]]);
            continue;
        }
        // transposed direct form II: per column, the m − 1 delayed partial sums
        let mut z = vec![0.0; k * m];
        for row in y.chunks_exact_mut(k) {
            for (c, v) in row.iter_mut().enumerate() {
                let zc = &mut z[c * m..(c + 1) * m];
                let xt = *v;
                let yt = b[0] * xt + zc[0];
                for i in 1..m {
                    zc[i - 1] = b[i] * xt - a[i] * yt + zc[i];
                }
                *v = yt;
            }
        }
    }
    Ok(y)
}

/// One section of at most second order, `b = [b0, b1, b2]`, `a = [1, a1, a2]`, in place on
/// the `k` columns of a row-major signal (transposed direct form II, two states per column).
fn biquad(y: &mut [f64], k: usize, b: [f64; 3], a: [f64; 2]) {
    let mut z1 = vec![0.0; k];
    let mut z2 = vec![0.0; k];
    for row in y.chunks_exact_mut(k) {
        for ((v, s1), s2) in row.iter_mut().zip(z1.iter_mut()).zip(z2.iter_mut()) {
            let xt = *v;
            let yt = b[0] * xt + *s1;
            *s1 = b[1] * xt - a[0] * yt + *s2;
            *s2 = b[2] * xt - a[1] * yt;
            *v = yt;
        }
    }
}

/// The cascade's frequency response `Πₛ bₛ(e^{−jω})/aₛ(e^{−jω})` at the angular
/// frequencies `w` (rad per sample; `ω = 2πf/fs`).
pub fn frequency_response(sections: &[Section], w: &[f64]) -> Vec<Complex64> {
    let poly = |c: &[f64], q: Complex64| {
        // Σᵢ cᵢ·q^i with q = e^{−jω}, by Horner from the highest power
        c.iter()
            .rev()
            .fold(Complex64::new(0.0, 0.0), |acc, &v| acc * q + v)
    };
    w.iter()
        .map(|&om| {
            let q = Complex64::from_polar(1.0, -om);
            sections.iter().fold(Complex64::new(1.0, 0.0), |h, s| {
                h * poly(&s.b, q) / poly(&s.a, q)
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sec(b: &[f64], a: &[f64]) -> Section {
        Section {
            b: b.to_vec(),
            a: a.to_vec(),
        }
    }

    /// The recursion written out, from rest: a₀·y[t] = Σ bᵢ x[t−i] − Σ_{i≥1} aᵢ y[t−i].
    fn direct(b: &[f64], a: &[f64], x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; x.len()];
        for t in 0..x.len() {
            let mut v = 0.0;
            for (i, bi) in b.iter().enumerate() {
                if t >= i {
                    v += bi * x[t - i];
                }
            }
            for (i, ai) in a.iter().enumerate().skip(1) {
                if t >= i {
                    v -= ai * y[t - i];
                }
            }
            y[t] = v / a[0];
        }
        y
    }

    #[test]
    fn cascade_is_the_recursion_of_each_section_in_turn() {
        let (s1, s2) = (
            sec(&[0.2, 0.3], &[2.0, -0.9, 0.2]),
            sec(&[1.0, -0.5, 0.25], &[1.0]),
        );
        let n = 40;
        let x: Vec<f64> = (0..2 * n).map(|i| ((i * 7 % 11) as f64) - 5.0).collect();
        let y = cascade(&[s1.clone(), s2.clone()], &x, n, 2).unwrap();
        for c in 0..2 {
            let col: Vec<f64> = (0..n).map(|t| x[t * 2 + c]).collect();
            let want = direct(&s2.b, &s2.a, &direct(&s1.b, &s1.a, &col));
            for t in 0..n {
                assert!((y[t * 2 + c] - want[t]).abs() <= 1e-13 * (1.0 + want[t].abs()));
            }
        }
    }

    #[test]
    fn a_high_order_section_is_its_recursion() {
        let s = sec(&[0.1, 0.2, 0.3, 0.1, 0.05], &[1.5, -0.3, 0.1, 0.02]);
        let n = 50;
        let x: Vec<f64> = (0..3 * n).map(|i| ((i * 5 % 13) as f64) - 6.0).collect();
        let y = cascade(std::slice::from_ref(&s), &x, n, 3).unwrap();
        for c in 0..3 {
            let col: Vec<f64> = (0..n).map(|t| x[t * 3 + c]).collect();
            let want = direct(&s.b, &s.a, &col);
            for t in 0..n {
                assert!((y[t * 3 + c] - want[t]).abs() <= 1e-13 * (1.0 + want[t].abs()));
            }
        }
    }

    #[test]
    fn frequency_response_of_a_lag_and_an_average() {
        let lag = [sec(&[0.5], &[1.0, -0.5])];
        let h = frequency_response(&lag, &[0.0, std::f64::consts::PI]);
        assert!((h[0] - Complex64::new(1.0, 0.0)).norm() < 1e-15);
        assert!((h[1] - Complex64::new(1.0 / 3.0, 0.0)).norm() < 1e-15);
        let avg = [sec(&[0.5, 0.5], &[1.0])];
        let w = 0.3_f64;
        let h = frequency_response(&avg, &[w])[0];
        let want =
            Complex64::new(0.5, 0.0) * (Complex64::new(1.0, 0.0) + Complex64::from_polar(1.0, -w));
        assert!((h - want).norm() < 1e-15);
    }

    #[test]
    fn bad_sections_are_named_with_their_poles() {
        let msg = |r: Result<()>| r.unwrap_err().to_string();
        assert!(msg(check_section("a", None, &[1.0], &[1.0, -1.5]))
            .starts_with("a: the filter is unstable: pole(s) 1.5 on or outside"));
        assert!(msg(check_section("a", None, &[1.0], &[1.0, -1.0])).contains("pole(s) 1 "));
        let m = msg(check_section("a", Some(1), &[1.0], &[1.0, 0.0, 1.21]));
        assert!(
            m.starts_with("a: row 1: the filter is unstable: pole(s) (0+1.1j), (0-1.1j)")
                || m.starts_with("a: row 1: the filter is unstable: pole(s) (0-1.1j), (0+1.1j)"),
            "{m}"
        );
        assert!(msg(check_section("a", None, &[1.0], &[0.0, 1.0])).contains("realisable"));
        assert!(msg(check_section("b", None, &[], &[1.0])).contains("at least one"));
        assert!(check_section("a", None, &[f64::NAN], &[1.0]).is_err());
        assert!(check_section("a", None, &[1.0, 2.0], &[1.0, -0.5, 0.06]).is_ok());
        assert!(cascade(&[sec(&[1.0], &[1.0])], &[1.0; 5], 2, 2).is_err());
        assert!(cascade(&[sec(&[1.0], &[0.0, 1.0])], &[1.0; 4], 2, 2).is_err());
        // no column, or no sample: nothing to filter
        let lag = [sec(&[1.0], &[1.0, -0.5])];
        assert!(cascade(&lag, &[], 5, 0).unwrap().is_empty());
        assert!(cascade(&lag, &[], 0, 3).unwrap().is_empty());
    }
}
