//! The one error type of `milc-core`, and the checks whose messages every layer shares.
//!
//! Every fallible function of the crate returns [`Result`]. Messages are written here, once,
//! and name the culprit in one order: argument, then channel, then sample. The variants keep
//! those parts as fields (the argument's name, an [`At`] for where in it), so the Python
//! bridge hands them on as attributes: [`CoreError::Shape`] becomes `milc.ShapeError`,
//! [`CoreError::NonFinite`] and [`CoreError::Overflow`] `milc.NonFiniteError`,
//! [`CoreError::InvalidArgument`] `milc.InvalidArgumentError` (all `ValueError`s),
//! [`CoreError::TooLarge`] `milc.MemoryBudgetError` (a `MemoryError`) and
//! [`CoreError::Singular`] `milc.ExcitationError` (a `numpy.linalg.LinAlgError`).

use std::fmt;

use thiserror::Error;

/// Where in an argument the offending value sits: the "at …" of a message.
#[derive(Debug, Clone, PartialEq)]
pub enum At {
    /// A sample of one channel of a signal: `channel 1, sample 5`.
    Signal { channel: usize, sample: usize },
    /// The value of one channel: `channel 2`.
    Channel(usize),
    /// A sample of a one-channel signal: `sample 7`.
    Sample(usize),
    /// An entry of a vector, with its name where known: `index 3`, `index 3 ("c1")`.
    Index { index: usize, name: Option<String> },
    /// An entry of an n-dimensional array, as NumPy indexes it: `[0, 1, 2]`.
    Element(Vec<usize>),
    /// An entry of one row of coefficients: `row 0, index 1`.
    Row { row: usize, index: usize },
    /// A sample of one channel of a basis column: `column 3 ("acc_x"), channel 1, sample 5`.
    Column {
        column: usize,
        name: Option<String>,
        channel: usize,
        sample: usize,
    },
    /// A scalar: `its value`.
    Value,
}

impl At {
    /// The channel, where the place is on a signal's (or a value's) channel.
    pub fn channel(&self) -> Option<usize> {
        match self {
            At::Signal { channel, .. } | At::Column { channel, .. } | At::Channel(channel) => {
                Some(*channel)
            }
            _ => None,
        }
    }

    /// The sample (time index), where the place is on a signal.
    pub fn sample(&self) -> Option<usize> {
        match self {
            At::Signal { sample, .. } | At::Column { sample, .. } | At::Sample(sample) => {
                Some(*sample)
            }
            _ => None,
        }
    }
}

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let named =
            |name: &Option<String>| name.as_ref().map_or(String::new(), |s| format!(" ({s:?})"));
        match self {
            At::Signal { channel, sample } => write!(f, "channel {channel}, sample {sample}"),
            At::Channel(channel) => write!(f, "channel {channel}"),
            At::Sample(sample) => write!(f, "sample {sample}"),
            At::Index { index, name } => write!(f, "index {index}{}", named(name)),
            At::Element(index) => {
                let parts: Vec<String> = index.iter().map(|k| k.to_string()).collect();
                write!(f, "[{}]", parts.join(", "))
            }
            At::Row { row, index } => write!(f, "row {row}, index {index}"),
            At::Column {
                column,
                name,
                channel,
                sample,
            } => write!(
                f,
                "column {column}{}, channel {channel}, sample {sample}",
                named(name)
            ),
            At::Value => write!(f, "its value"),
        }
    }
}

/// Errors raised by `milc-core`. Messages name the offending argument.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// An array had the wrong shape.
    #[error("{what}: expected shape {expected}, got {got}{hint}")]
    Shape {
        /// The argument.
        what: String,
        expected: String,
        got: String,
        /// A likely fix, with a leading space, or empty.
        hint: String,
    },
    /// An array contained NaN or ±Inf.
    #[error("{what} is not finite at {at} (value {value})")]
    NonFinite {
        /// The argument.
        what: String,
        at: At,
        value: f64,
    },
    /// A result computed from finite inputs is beyond `f64`.
    #[error("{what} overflows float64 at {at} (value {value}): the inputs are too large")]
    Overflow {
        /// The result (`J·u`, say).
        what: String,
        at: At,
        value: f64,
    },
    /// A scalar argument or option had an impossible value: `"{what}: {message}"`, then
    /// `" at {at}"` where the place is known.
    #[error("{}", invalid_message(what.as_deref(), message, at.as_ref()))]
    InvalidArgument {
        /// The argument, or `None` for a call whose arguments disagree with each other.
        what: Option<String>,
        message: String,
        at: Option<At>,
    },
    /// An allocation the arguments imply would not fit in memory (or in `usize`).
    #[error("{what}: needs {} of memory ({detail})", human_bytes(*bytes))]
    TooLarge {
        what: String,
        /// Bytes the allocation needs (saturating).
        bytes: u128,
        detail: String,
    },
    /// A linear system could not be solved because it is (numerically) singular.
    #[error("{message}")]
    Singular {
        message: String,
        /// Groups of indices (e.g. basis columns) that are nearly linearly dependent.
        groups: Vec<Vec<usize>>,
    },
}

fn invalid_message(what: Option<&str>, message: &str, at: Option<&At>) -> String {
    let mut s = match what {
        Some(what) => format!("{what}: {message}"),
        None => message.to_string(),
    };
    if let Some(at) = at {
        s.push_str(&format!(" at {at}"));
    }
    s
}

/// `Result` alias of `milc-core`.
pub type Result<T> = std::result::Result<T, CoreError>;

impl CoreError {
    /// A shape error without a hint.
    pub fn shape(what: &str, expected: impl Into<String>, got: impl Into<String>) -> Self {
        CoreError::Shape {
            what: what.to_string(),
            expected: expected.into(),
            got: got.into(),
            hint: String::new(),
        }
    }

    /// An invalid argument: `"{what}: {message}"`.
    pub fn invalid(what: &str, message: impl std::fmt::Display) -> Self {
        CoreError::InvalidArgument {
            what: Some(what.to_string()),
            message: message.to_string(),
            at: None,
        }
    }

    /// An invalid value of an argument at a known place: `"{what}: {message} at {at}"`.
    pub fn invalid_at(what: &str, message: impl std::fmt::Display, at: At) -> Self {
        CoreError::InvalidArgument {
            what: Some(what.to_string()),
            message: message.to_string(),
            at: Some(at),
        }
    }

    /// The argument (or result) the error names first, where there is one.
    pub fn argument(&self) -> Option<&str> {
        match self {
            CoreError::Shape { what, .. }
            | CoreError::NonFinite { what, .. }
            | CoreError::Overflow { what, .. }
            | CoreError::TooLarge { what, .. } => Some(what),
            CoreError::InvalidArgument { what, .. } => what.as_deref(),
            CoreError::Singular { .. } => None,
        }
    }

    /// Where in the argument, when the error names a place.
    pub fn at(&self) -> Option<&At> {
        match self {
            CoreError::NonFinite { at, .. } | CoreError::Overflow { at, .. } => Some(at),
            CoreError::InvalidArgument { at, .. } => at.as_ref(),
            _ => None,
        }
    }
}

/// An integer argument outside `[lo, hi]`; `got` is the value as the caller wrote it (it may
/// not fit any Rust integer).
pub fn integer_out_of_range(what: &str, got: &str, lo: i128, hi: i128) -> CoreError {
    let bound = |v: i128| match v {
        v if v == u64::MAX as i128 => "2**64 - 1".to_string(),
        v if v == i64::MAX as i128 => "2**63 - 1".to_string(),
        v if v == i64::MIN as i128 => "-2**63".to_string(),
        v => v.to_string(),
    };
    let range = match (lo == i128::MIN, hi == i128::MAX) {
        (_, true) => format!(">= {}", bound(lo)),
        (true, false) => format!("<= {}", bound(hi)),
        (false, false) => format!("in [{}, {}]", bound(lo), bound(hi)),
    };
    CoreError::invalid(what, format!("expected an integer {range}, got {got}"))
}

/// Levenshtein distance between two names.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let (a, b): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for i in 1..=a.len() {
        let mut cur = vec![i; b.len() + 1];
        for j in 1..=b.len() {
            let sub = prev[j - 1] + usize::from(a[i - 1] != b[j - 1]);
            cur[j] = sub.min(prev[j] + 1).min(cur[j - 1] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// `" (did you mean a, b?)"` for the (at most three) `candidates` close to `name`: one or two
/// edits away (two only for longer names), or containing it; empty when none is.
pub fn did_you_mean<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> String {
    let limit = 1 + usize::from(name.chars().count() > 4);
    let close: Vec<&str> = candidates
        .into_iter()
        .filter(|k| edit_distance(k, name) <= limit || (name.len() > 2 && k.contains(name)))
        .take(3)
        .collect();
    if close.is_empty() {
        String::new()
    } else {
        format!(" (did you mean {}?)", close.join(", "))
    }
}

/// `x` as C's `%.{sig}g` writes it (Python's `f"{x:.{sig}g}"`): `sig` significant digits,
/// trailing zeros dropped, scientific notation (`1e-06`) for exponents below −4 or from `sig`
/// on; `nan`, `inf`, `-inf` for the non-finite.
pub fn fmt_g(x: f64, sig: usize) -> String {
    if x.is_nan() {
        return "nan".to_string();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf" } else { "-inf" }.to_string();
    }
    let sig = sig.max(1);
    if x == 0.0 {
        return if x.is_sign_negative() { "-0" } else { "0" }.to_string();
    }
    // the exponent after rounding to `sig` digits (9.9999 rounds up to 1e+01)
    let sci = format!("{x:.*e}", sig - 1);
    let (mantissa, exp) = sci.split_once('e').expect("`{:e}` writes an exponent");
    let exp: i32 = exp.parse().expect("an integer exponent");
    let trim = |s: &str| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s.to_string()
        }
    };
    if exp < -4 || exp >= sig as i32 {
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{}e{sign}{:02}", trim(mantissa), exp.abs())
    } else {
        let decimals = (sig as i32 - 1 - exp).max(0) as usize;
        trim(&format!("{x:.decimals$}"))
    }
}

/// `1.5 GiB`-style size.
pub fn human_bytes(bytes: u128) -> String {
    let units = ["bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{bytes} bytes")
    } else {
        format!("{v:.1} {}", units[u])
    }
}

/// A shape as Python writes it: `(3,)`, `(2000, 3)`, `()`.
pub fn fmt_shape(shape: &[usize]) -> String {
    match shape {
        [] => "()".to_string(),
        [a] => format!("({a},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Check that an array of shape `shape` is a signal of `n` samples and `c` channels,
/// `(n, c)`, with a hint for the usual mistakes (a 1-D SISO signal, a transposed one).
pub fn check_signal_shape(what: &str, shape: &[usize], n: usize, c: usize) -> Result<()> {
    if shape == [n, c] {
        return Ok(());
    }
    let hint = if shape.len() == 1 && c == 1 && shape[0] == n {
        " (a SISO signal is 2-D: use x.reshape(-1, 1))"
    } else if shape == [c, n] && c != n {
        " (time runs along axis 0: did you mean x.T?)"
    } else {
        ""
    };
    Err(CoreError::Shape {
        what: what.to_string(),
        expected: fmt_shape(&[n, c]),
        got: fmt_shape(shape),
        hint: hint.to_string(),
    })
}

/// Check that a tolerance or fraction `v` is finite and in `[0, 1)`.
pub fn check_fraction(what: &str, v: f64) -> Result<()> {
    if v.is_finite() && (0.0..1.0).contains(&v) {
        Ok(())
    } else {
        Err(CoreError::invalid(
            what,
            format!("expected a finite value in [0, 1), got {v}"),
        ))
    }
}

/// Check that a channel-major lifted signal (`channels` blocks of `n` samples) is finite.
///
/// Returns [`CoreError::NonFinite`] naming the first bad channel and sample.
pub fn check_finite(what: &str, data: &[f64], n: usize) -> Result<()> {
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(pos) => {
            let (channel, sample) = pos.checked_div(n).map_or((0, pos), |c| (c, pos % n));
            Err(CoreError::NonFinite {
                what: what.to_string(),
                at: At::Signal { channel, sample },
                value: data[pos],
            })
        }
    }
}

/// Check that a result computed from finite inputs is finite: a value beyond `f64` is an
/// [`CoreError::Overflow`], naming channel and sample.
pub fn check_overflow(what: &str, data: &[f64], n: usize) -> Result<()> {
    check_finite(what, data, n).map_err(|e| match e {
        CoreError::NonFinite { what, at, value } => CoreError::Overflow { what, at, value },
        other => other,
    })
}

/// Check that a row-major `(n, c)` signal (time along the first axis) is finite; the error
/// names the channel and the sample.
pub fn check_finite_rows(what: &str, data: &[f64], c: usize) -> Result<()> {
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(pos) => Err(CoreError::NonFinite {
            what: what.to_string(),
            at: At::Signal {
                channel: pos % c.max(1),
                sample: pos / c.max(1),
            },
            value: data[pos],
        }),
    }
}

/// Check that a vector is finite; the error names the index (and its name when given).
pub fn check_finite_vector(what: &str, data: &[f64], names: Option<&[String]>) -> Result<()> {
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(k) => Err(CoreError::NonFinite {
            what: what.to_string(),
            at: At::Index {
                index: k,
                name: names.and_then(|nm| nm.get(k)).cloned(),
            },
            value: data[k],
        }),
    }
}

/// Elements of an array of `dims`, checked against overflow and against a memory budget of
/// `max_bytes` for `elem_bytes`-byte elements: the error states what would be needed.
pub fn checked_len(
    what: &str,
    dims: &[usize],
    elem_bytes: usize,
    max_bytes: u128,
) -> Result<usize> {
    let count: u128 = dims.iter().map(|&d| d as u128).product();
    let bytes = count.saturating_mul(elem_bytes as u128);
    if bytes > max_bytes || count > usize::MAX as u128 {
        return Err(CoreError::TooLarge {
            what: what.to_string(),
            bytes,
            detail: format!(
                "{} elements of {elem_bytes} bytes for shape {}",
                count,
                fmt_shape(dims)
            ),
        });
    }
    Ok(count as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fmt_g_writes_as_python_does() {
        let cases = [
            (1e-6, 6, "1e-06"),
            (1000.0, 6, "1000"),
            (123.456, 4, "123.5"),
            (0.0001234, 4, "0.0001234"),
            (1.234e-5, 4, "1.234e-05"),
            (9.99999, 3, "10"),
            (99999.9, 3, "1e+05"),
            (-2.5, 6, "-2.5"),
            (1.69e2, 4, "169"),
            (1e300, 4, "1e+300"),
            (f64::NAN, 4, "nan"),
            (f64::NEG_INFINITY, 4, "-inf"),
            (0.0, 4, "0"),
        ];
        for (x, sig, want) in cases {
            assert_eq!(fmt_g(x, sig), want, "{x} at {sig} digits");
        }
    }

    #[test]
    fn messages_name_argument_channel_sample() {
        let e = check_finite("e", &[0.0, 1.0, f64::NAN, 0.0], 2).unwrap_err();
        assert_eq!(
            e.to_string(),
            "e is not finite at channel 1, sample 0 (value NaN)"
        );
        let e = check_finite_rows("r", &[0.0, 1.0, 2.0, f64::INFINITY], 2).unwrap_err();
        assert_eq!(
            e.to_string(),
            "r is not finite at channel 1, sample 1 (value inf)"
        );
        let e = check_signal_shape("u", &[3, 100], 100, 3).unwrap_err();
        assert!(e.to_string().ends_with("did you mean x.T?)"), "{e}");
        let e = check_signal_shape("u", &[100], 100, 1).unwrap_err();
        assert!(
            e.to_string().contains("(100,)") && e.to_string().contains("SISO"),
            "{e}"
        );
        let e = checked_len("J", &[1 << 40, 1 << 40], 8, 1 << 40).unwrap_err();
        assert!(
            e.to_string().contains("EiB") || e.to_string().contains("PiB"),
            "{e}"
        );
        assert_eq!(fmt_shape(&[]), "()");
    }

    #[test]
    fn fields_keep_argument_channel_and_sample() {
        let e = check_finite(
            "e",
            &[0.0; 7]
                .iter()
                .chain(&[f64::NAN])
                .copied()
                .collect::<Vec<_>>(),
            3,
        )
        .unwrap_err();
        assert_eq!(e.argument(), Some("e"));
        assert_eq!(e.at().and_then(At::channel), Some(2));
        assert_eq!(e.at().and_then(At::sample), Some(1));
        let e = check_overflow("J·u", &[0.0, f64::INFINITY], 1).unwrap_err();
        assert_eq!(
            e.to_string(),
            "J·u overflows float64 at channel 1, sample 0 (value inf): the inputs are too large"
        );
        assert_eq!(e.argument(), Some("J·u"));
        let e = check_finite_vector("theta", &[0.0, f64::NAN], Some(&["a".into(), "b".into()]))
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "theta is not finite at index 1 (\"b\") (value NaN)"
        );
        assert_eq!(e.at().and_then(At::channel), None);
        let e = CoreError::invalid_at("We", "weights must be finite and >= 0", At::Channel(2));
        assert_eq!(
            e.to_string(),
            "We: weights must be finite and >= 0 at channel 2"
        );
        assert_eq!(
            (e.argument(), e.at().and_then(At::channel)),
            (Some("We"), Some(2))
        );
        let e = integer_out_of_range("n", "-1", 1, i128::MAX);
        assert_eq!(e.to_string(), "n: expected an integer >= 1, got -1");
        assert_eq!(e.argument(), Some("n"));
        let singular = CoreError::Singular {
            message: "singular".into(),
            groups: vec![],
        };
        assert_eq!((singular.argument(), singular.at()), (None, None));
    }

    #[test]
    fn places_read_as_before() {
        let name = Some("acc_x".to_string());
        let cases = [
            (
                At::Signal {
                    channel: 1,
                    sample: 5,
                },
                "channel 1, sample 5",
                Some(1),
                Some(5),
            ),
            (At::Channel(2), "channel 2", Some(2), None),
            (At::Sample(7), "sample 7", None, Some(7)),
            (
                At::Index {
                    index: 3,
                    name: None,
                },
                "index 3",
                None,
                None,
            ),
            (
                At::Index {
                    index: 3,
                    name: name.clone(),
                },
                "index 3 (\"acc_x\")",
                None,
                None,
            ),
            (At::Element(vec![0, 1, 2]), "[0, 1, 2]", None, None),
            (At::Row { row: 0, index: 1 }, "row 0, index 1", None, None),
            (
                At::Column {
                    column: 3,
                    name,
                    channel: 1,
                    sample: 5,
                },
                "column 3 (\"acc_x\"), channel 1, sample 5",
                Some(1),
                Some(5),
            ),
            (At::Value, "its value", None, None),
        ];
        for (at, text, channel, sample) in cases {
            assert_eq!(at.to_string(), text);
            assert_eq!((at.channel(), at.sample()), (channel, sample), "{text}");
        }
    }
}
