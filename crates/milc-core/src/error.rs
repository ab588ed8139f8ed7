//! The one error type of `milc-core`.
//!
//! Every fallible function of the crate returns [`Result`]. The Python bridge maps
//! [`CoreError::Shape`], [`CoreError::NonFinite`] and [`CoreError::InvalidArgument`] to
//! `ValueError` and [`CoreError::Singular`] to `milc.ExcitationError` (a `LinAlgError`).

use thiserror::Error;

/// Errors raised by `milc-core`. Messages name the offending argument.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// An array had the wrong shape.
    #[error("{what}: expected shape {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },
    /// An array contained NaN or ±Inf.
    #[error("{what} is not finite at channel {channel}, sample {sample} (value {value})")]
    NonFinite {
        what: String,
        channel: usize,
        sample: usize,
        value: f64,
    },
    /// A scalar argument or option had an impossible value.
    #[error("{0}")]
    InvalidArgument(String),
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
    pub(crate) fn shape(what: &str, expected: impl Into<String>, got: impl Into<String>) -> Self {
        CoreError::Shape {
            what: what.to_string(),
            expected: expected.into(),
            got: got.into(),
        }
    }
}

/// Check that a channel-major lifted signal (`channels` blocks of `n` samples) is finite.
///
/// Returns [`CoreError::NonFinite`] naming the first bad channel and sample.
pub fn check_finite(what: &str, data: &[f64], n: usize) -> Result<()> {
    if let Some(pos) = data.iter().position(|v| !v.is_finite()) {
        let (channel, sample) = pos.checked_div(n).map_or((0, pos), |c| (c, pos % n));
        return Err(CoreError::NonFinite {
            what: what.to_string(),
            channel,
            sample,
            value: data[pos],
        });
    }
    Ok(())
}
