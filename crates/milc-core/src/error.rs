//! The one error type of `milc-core`, and the checks whose messages every layer shares.
//!
//! Every fallible function of the crate returns [`Result`]. Messages are written here, once,
//! and name the culprit in one order: argument, then channel, then sample. The Python bridge
//! maps [`CoreError::Shape`], [`CoreError::NonFinite`] and [`CoreError::InvalidArgument`] to
//! `ValueError`, [`CoreError::TooLarge`] to `MemoryError` and [`CoreError::Singular`] to
//! `milc.ExcitationError` (a `numpy.linalg.LinAlgError`).

use thiserror::Error;

/// Errors raised by `milc-core`. Messages name the offending argument.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// An array had the wrong shape.
    #[error("{what}: expected shape {expected}, got {got}{hint}")]
    Shape {
        what: String,
        expected: String,
        got: String,
        /// A likely fix, with a leading space, or empty.
        hint: String,
    },
    /// An array contained NaN or ±Inf.
    #[error("{what} is not finite at {at} (value {value})")]
    NonFinite {
        what: String,
        /// Where: e.g. `channel 1, sample 5`, or `index 3`.
        at: String,
        value: f64,
    },
    /// A scalar argument or option had an impossible value.
    #[error("{0}")]
    InvalidArgument(String),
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
        CoreError::InvalidArgument(format!("{what}: {message}"))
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
    CoreError::InvalidArgument(format!("{what}: expected an integer {range}, got {got}"))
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
                at: format!("channel {channel}, sample {sample}"),
                value: data[pos],
            })
        }
    }
}

/// Check that a result computed from finite inputs is finite: a value beyond `f64` is an
/// [`CoreError::InvalidArgument`] saying the product overflows, naming channel and sample.
pub fn check_overflow(what: &str, data: &[f64], n: usize) -> Result<()> {
    check_finite(what, data, n).map_err(|e| match e {
        CoreError::NonFinite { what, at, value } => CoreError::InvalidArgument(format!(
            "{what} overflows float64 at {at} (value {value}): the inputs are too large"
        )),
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
            at: format!("channel {}, sample {}", pos % c.max(1), pos / c.max(1)),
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
            at: match names.and_then(|nm| nm.get(k)) {
                Some(name) => format!("index {k} ({name:?})"),
                None => format!("index {k}"),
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
}
