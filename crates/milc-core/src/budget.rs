//! The memory budget: the one place where sizes implied by arguments are checked before
//! anything is allocated.
//!
//! Every constructor or entry point whose allocation grows with an argument (a trial length,
//! a response length, a number of periods) computes the bytes it will need with
//! [`bytes_of`] (in `u128`, so the arithmetic cannot overflow) and checks them with
//! [`check_bytes`] (or [`budget_len`] / [`zeros`] for one array) *before* allocating. A size
//! above the budget is a [`CoreError::TooLarge`] (Python's `MemoryError`) stating the bytes
//! needed; an allocation within the budget that the system still refuses is the same error,
//! never an abort ([`zeros`] reserves fallibly).
//!
//! The budget is the machine's physical memory (`MemTotal` of `/proc/meminfo`), or
//! [`DEFAULT_BUDGET_BYTES`] where that cannot be read. Optional work that could be done
//! another way (a dense fallback of an iterative solve) is held to [`available_memory`], the
//! memory the system can give now without swapping.

use std::sync::OnceLock;

use crate::error::{fmt_shape, human_bytes, CoreError, Result};

/// The budget where the physical memory cannot be read (64 GiB).
pub const DEFAULT_BUDGET_BYTES: u128 = 1 << 36;

/// Indices stay below `2^62` whatever the budget: lags and sample counts also fit `i64` with
/// room for sums of two of them.
pub const MAX_INDEX: u128 = 1 << 62;

/// The memory budget in bytes (read once).
pub fn memory_budget() -> u128 {
    static BUDGET: OnceLock<u128> = OnceLock::new();
    *BUDGET.get_or_init(|| meminfo("MemTotal:").unwrap_or(DEFAULT_BUDGET_BYTES))
}

/// The memory the system can give now without swapping (`MemAvailable` of
/// `/proc/meminfo`, read afresh at every call; at most [`memory_budget`]), or
/// [`memory_budget`] where that cannot be read.
pub fn available_memory() -> u128 {
    meminfo("MemAvailable:").map_or(memory_budget(), |b| b.min(memory_budget()))
}

/// A field of `/proc/meminfo` in bytes.
fn meminfo(field: &str) -> Option<u128> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with(field))?;
    let kib: u128 = line.split_whitespace().nth(1)?.parse().ok()?;
    (kib > 0).then_some(kib * 1024)
}

/// Bytes of `count` elements of `elem_bytes` bytes, from factors that may each be huge.
pub fn bytes_of(dims: &[usize], elem_bytes: usize) -> u128 {
    dims.iter()
        .fold(elem_bytes as u128, |acc, &d| acc.saturating_mul(d as u128))
}

/// Check that `bytes` fit in the budget (and every index in `usize`); the error states the
/// bytes needed and `detail` (what they are made of).
pub fn check_bytes(what: &str, bytes: u128, detail: impl FnOnce() -> String) -> Result<()> {
    if bytes > memory_budget() {
        return Err(CoreError::TooLarge {
            what: what.to_string(),
            bytes,
            detail: format!(
                "{}; the memory budget is {}",
                detail(),
                human_bytes(memory_budget())
            ),
        });
    }
    Ok(())
}

/// Check that a count (samples, a length) can be indexed: below [`MAX_INDEX`].
pub fn check_count(what: &str, count: u128) -> Result<usize> {
    if count >= MAX_INDEX || count > usize::MAX as u128 {
        return Err(CoreError::invalid(
            what,
            format!("{count} is too large to index (the limit is 2**62)"),
        ));
    }
    Ok(count as usize)
}

/// Elements of an array of shape `dims` of `elem_bytes`-byte elements, checked against the
/// budget.
pub fn budget_len(what: &str, dims: &[usize], elem_bytes: usize) -> Result<usize> {
    let len = crate::error::checked_len(what, dims, elem_bytes, memory_budget())?;
    check_count(what, len as u128)
}

/// A zero-filled `f64` array of shape `dims`, checked against the budget and reserved
/// fallibly (an allocation the system refuses is [`CoreError::TooLarge`], not an abort).
pub fn zeros(what: &str, dims: &[usize]) -> Result<Vec<f64>> {
    let len = budget_len(what, dims, 8)?;
    let mut v: Vec<f64> = Vec::new();
    v.try_reserve_exact(len).map_err(|_| CoreError::TooLarge {
        what: what.to_string(),
        bytes: bytes_of(dims, 8),
        detail: format!("the system refused an array of shape {}", fmt_shape(dims)),
    })?;
    v.resize(len, 0.0);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_beyond_the_budget_are_errors_stating_bytes() {
        let e = zeros("J", &[1 << 40, 1 << 40]).unwrap_err();
        assert!(matches!(e, CoreError::TooLarge { .. }), "{e}");
        assert!(e.to_string().contains("EiB"), "{e}");
        let e = check_bytes("K", 1 << 80, || "a test".into()).unwrap_err();
        assert!(e.to_string().contains("memory budget"), "{e}");
        let e = budget_len("x", &[usize::MAX, usize::MAX], 8).unwrap_err();
        assert!(matches!(e, CoreError::TooLarge { .. }), "{e}");
        assert_eq!(zeros("x", &[3, 2]).unwrap(), vec![0.0; 6]);
        assert!(check_count("n", 1 << 62).is_err());
        assert_eq!(bytes_of(&[usize::MAX, 4], 8), (usize::MAX as u128) * 32);
        let avail = available_memory();
        assert!(avail > 0 && avail <= memory_budget(), "{avail}");
    }
}
