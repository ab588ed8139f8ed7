//! `milc._milc.frf_welch` and `frf_multisine`: the FRF estimates of `milc_core::welch` and
//! `milc_core::multisine` behind `milc.ident.frf_welch` and `milc.ident.estimate_frf`. Records
//! arrive as float64 arrays (copied, then the GIL is released for the work); estimates leave
//! as `(ny, nu, lines)` arrays.

use milc_core::multisine::{self, Design};
use milc_core::welch;
use num_complex::Complex64;
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray1, PyArray3, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;

use crate::convert::contiguous as values;
use crate::error::Result;

type Estimate<'py> = (
    Bound<'py, PyArray3<Complex64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray3<f64>>,
);

fn arrays<'py>(
    py: Python<'py>,
    dim: (usize, usize, usize),
    h: Vec<Complex64>,
    a: Vec<f64>,
    b: Vec<f64>,
) -> Estimate<'py> {
    let h = Array3::from_shape_vec(dim, h).expect("ny·nu·lines values");
    let a = Array3::from_shape_vec(dim, a).expect("ny·nu·lines values");
    let b = Array3::from_shape_vec(dim, b).expect("ny·nu·lines values");
    (h.into_pyarray(py), a.into_pyarray(py), b.into_pyarray(py))
}

/// `frf_welch(f, y, window, noverlap)`: the H1 estimate of `milc_core::welch` from f (n, nu)
/// and y (n, ny): (H, coherence, sigma) each (ny, nu, lines), the determined lines and the
/// number of segments averaged. GIL released.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn frf_welch<'py>(
    py: Python<'py>,
    f: PyReadonlyArray2<'_, f64>,
    y: PyReadonlyArray2<'_, f64>,
    window: Vec<f64>,
    noverlap: usize,
) -> Result<(
    Bound<'py, PyArray3<Complex64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray1<bool>>,
    usize,
)> {
    let (nu, ny) = (f.as_array().dim().1, y.as_array().dim().1);
    let (fd, yd) = (
        values(&f.as_array().into_dyn()),
        values(&y.as_array().into_dyn()),
    );
    let est = py.detach(|| welch::frf_welch(&fd, nu, &yd, ny, &window, noverlap))?;
    let (h, c, s) = arrays(py, (ny, nu, est.lines), est.h, est.coherence, est.sigma);
    Ok((h, c, s, est.determined.into_pyarray(py), est.averages))
}

/// `frf_multisine(f, y, period, periods, transient, lines, excited, patterns, fs)`: the
/// estimate of `milc_core::multisine` from f (nexp, n, nu) and y (nexp, n, ny): (H, sigma,
/// coherence), each (ny, nu, lines). GIL released.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn frf_multisine<'py>(
    py: Python<'py>,
    f: PyReadonlyArray3<'_, f64>,
    y: PyReadonlyArray3<'_, f64>,
    period: usize,
    periods: usize,
    transient: usize,
    lines: Vec<usize>,
    excited: PyReadonlyArray2<'_, bool>,
    patterns: usize,
    fs: f64,
) -> Result<Estimate<'py>> {
    let (nexp, _, nu) = f.as_array().dim();
    let ny = y.as_array().dim().2;
    let (fd, yd) = (
        values(&f.as_array().into_dyn()),
        values(&y.as_array().into_dyn()),
    );
    let ex: Vec<bool> = excited.as_array().iter().copied().collect();
    let design = Design {
        period,
        periods,
        transient,
        lines: &lines,
        excited: &ex,
        patterns,
        fs,
    };
    let est = py.detach(|| multisine::frf_multisine(&fd, &yd, nexp, nu, ny, &design))?;
    Ok(arrays(
        py,
        (ny, nu, lines.len()),
        est.h,
        est.sigma,
        est.coherence,
    ))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(frf_welch, m)?)?;
    m.add_function(wrap_pyfunction!(frf_multisine, m)?)?;
    m.add("WELCH_COND_LIMIT", welch::COND_LIMIT)
}
