//! Integer arguments: any Python integer (not a bool), range-checked with the core's message
//! instead of PyO3's `OverflowError`.

use milc_core::error::integer_out_of_range;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyInt};

use crate::error::Result;

/// An integer in `[lo, hi]`.
pub fn int_arg(name: &str, obj: &Bound<'_, PyAny>, lo: i128, hi: i128) -> Result<i128> {
    if obj.is_instance_of::<PyBool>()
        || !(obj.is_instance_of::<PyInt>() || obj.hasattr("__index__")?)
    {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected an integer, got {} {}",
            obj.get_type().name()?,
            obj.repr()?
        ))
        .into());
    }
    let index = obj.call_method0("__index__")?;
    match index.extract::<i128>() {
        Ok(v) if (lo..=hi).contains(&v) => Ok(v),
        _ => Err(integer_out_of_range(name, &index.repr()?.to_string(), lo, hi).into()),
    }
}

/// A size (`usize`) of at least `min`.
pub fn size_arg(name: &str, obj: &Bound<'_, PyAny>, min: usize) -> Result<usize> {
    let v = int_arg(name, obj, min as i128, i128::MAX)?;
    usize::try_from(v).map_err(|_| {
        integer_out_of_range(name, &v.to_string(), min as i128, usize::MAX as i128).into()
    })
}

/// `milc._milc.check_int(name, x, lo=None, hi=None)`: `x` as an integer in `[lo, hi]`.
#[pyfunction]
#[pyo3(signature = (name, x, lo=None, hi=None))]
pub fn check_int(
    name: &str,
    x: &Bound<'_, PyAny>,
    lo: Option<i128>,
    hi: Option<i128>,
) -> Result<i128> {
    int_arg(name, x, lo.unwrap_or(i128::MIN), hi.unwrap_or(i128::MAX))
}

/// `milc._milc.check_size(what, shape, itemsize=8)`: `MemoryError` stating the bytes when an
/// array of `shape` (non-negative integers, any size) would not fit in the core's memory
/// budget (`milc_core::budget`), `ValueError` when a dimension cannot be indexed.
#[pyfunction]
#[pyo3(signature = (what, shape, itemsize=8))]
pub fn check_size(what: &str, shape: Vec<Bound<'_, PyAny>>, itemsize: usize) -> Result<()> {
    let mut dims = Vec::with_capacity(shape.len());
    for (k, d) in shape.iter().enumerate() {
        let v = int_arg(&format!("{what}: dimension {k}"), d, 0, i128::MAX)?;
        // a dimension beyond usize saturates: the budget check then fails with its bytes
        dims.push(usize::try_from(v).unwrap_or(usize::MAX));
    }
    milc_core::budget::budget_len(what, &dims, itemsize)?;
    Ok(())
}
