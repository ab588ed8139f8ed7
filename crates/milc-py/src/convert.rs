//! Conversions between NumPy arrays and the crates' buffers. Every input is copied into an
//! owned buffer here, while the GIL is held; shapes and values are checked by the crates
//! (their messages), not here.

use milc_core::error::{check_finite, check_signal_shape, fmt_shape};
use milc_core::{CoreError, Weight};
use numpy::ndarray::{Array2, ArrayViewD, Ix2};
use numpy::{IntoPyArray, PyArray2, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::error::Result;

/// A signal `(n, c)` (time along axis 0) copied into a channel-major lifted buffer, after the
/// core's shape check (with its hints for 1-D and transposed signals) and finiteness check.
pub fn lifted_signal(
    what: &str,
    x: &PyReadonlyArrayDyn<'_, f64>,
    n: usize,
    c: usize,
) -> Result<Vec<f64>> {
    let view = x.as_array();
    check_signal_shape(what, view.shape(), n, c)?;
    // a fixed-dimension view: iterating a dynamic-dimension one costs an index vector per
    // element
    let view = view
        .into_dimensionality::<Ix2>()
        .expect("the shape was checked");
    let mut out = Vec::with_capacity(n * c);
    for col in view.columns() {
        out.extend(col.iter().copied());
    }
    check_finite(what, &out, n)?;
    Ok(out)
}

/// A lifted buffer of `c` channels back to a signal `(n, c)` (a transposed view of the
/// channel-major data: no copy).
pub fn signal_array<'py>(
    py: Python<'py>,
    v: Vec<f64>,
    n: usize,
    c: usize,
) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_vec((c, n), v)
        .expect("c·n values")
        .reversed_axes()
        .into_pyarray(py)
}

/// A weight as given (a scalar, `(c,)` or `(n, c)`), checked by the core.
pub fn weight(name: &str, w: &PyReadonlyArrayDyn<'_, f64>, c: usize, n: usize) -> Result<Weight> {
    let view = w.as_array();
    let values = contiguous(&view);
    Ok(Weight::from_array(name, &values, view.shape(), c, n)?)
}

/// The elements of an array view in row-major order.
pub fn contiguous(view: &ArrayViewD<'_, f64>) -> Vec<f64> {
    match view.as_slice() {
        Some(s) => s.to_vec(),
        None => match view.view().into_dimensionality::<Ix2>() {
            // rows one after another, without a dynamic index per element
            Ok(v2) => v2.rows().into_iter().flat_map(|r| r.to_vec()).collect(),
            Err(_) => view.iter().copied().collect(),
        },
    }
}

/// Check that an array has `want` dimensions; the message gives its shape.
pub fn check_ndim(what: &str, shape: &[usize], want: usize, expected: &str) -> Result<()> {
    if shape.len() == want {
        Ok(())
    } else {
        Err(CoreError::shape(what, expected, fmt_shape(shape)).into())
    }
}
