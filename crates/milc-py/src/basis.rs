//! `milc._milc.wb_basis`, `wb_coupling`, `wb_basis_names`: the wire-bonder basis functions
//! (III.1–III.13, V.2–V.8) behind `milc._wb_basis.basis` and `milc.BasisBuilder`.
//!
//! `derivs` is a float64 array (5, n, 3): derivative order 0..4 of [rx, ry, rz] at the
//! (shifted) sample times; `geometry` is (l, a, Kx, Ky, Kz, g). Inputs are copied, then the
//! evaluation runs with the GIL released.

use milc_core::basis::{self, Geometry, WireBonderBasis};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::error::PyCoreError;

type Geo = (f64, f64, f64, f64, f64, f64);

fn to_geometry(g: Geo) -> Geometry {
    Geometry {
        l: g.0,
        a: g.1,
        kx: g.2,
        ky: g.3,
        kz: g.4,
        g: g.5,
    }
}

fn copy_derivs(derivs: &PyReadonlyArray3<'_, f64>) -> PyResult<(Vec<f64>, usize)> {
    let view = derivs.as_array();
    let sh = view.shape();
    if sh[0] != 5 || sh[2] != 3 {
        return Err(PyValueError::new_err(format!(
            "derivs: expected shape (5, n, 3), got {sh:?}"
        )));
    }
    let data = match view.as_slice() {
        Some(s) => s.to_vec(),
        None => view.iter().copied().collect(),
    };
    Ok((data, sh[1]))
}

/// Columns (n, 3, nθ) of the named basis.
#[pyfunction]
pub fn wb_basis<'py>(
    py: Python<'py>,
    name: &str,
    derivs: PyReadonlyArray3<'_, f64>,
    geometry: Geo,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let which = WireBonderBasis::parse(name).map_err(PyCoreError)?;
    let (d, n) = copy_derivs(&derivs)?;
    let geo = to_geometry(geometry);
    let out = py
        .detach(|| basis::evaluate(which, &d, n, &geo))
        .map_err(PyCoreError)?;
    out.into_pyarray(py).reshape([n, 3, which.ntheta()])
}

/// Coupling terms (4, n): rows p, q, v, w (III.5).
#[pyfunction]
pub fn wb_coupling<'py>(
    py: Python<'py>,
    derivs: PyReadonlyArray3<'_, f64>,
    geometry: Geo,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (d, n) = copy_derivs(&derivs)?;
    let geo = to_geometry(geometry);
    let out = py
        .detach(|| basis::coupling(&d, n, &geo))
        .map_err(PyCoreError)?;
    out.into_pyarray(py).reshape([4, n])
}

/// Column names of the named basis, in θ order.
#[pyfunction]
pub fn wb_basis_names(name: &str) -> PyResult<Vec<&'static str>> {
    Ok(WireBonderBasis::parse(name)
        .map_err(PyCoreError)?
        .names()
        .to_vec())
}

/// Add this file's functions to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(wb_basis, m)?)?;
    m.add_function(wrap_pyfunction!(wb_coupling, m)?)?;
    m.add_function(wrap_pyfunction!(wb_basis_names, m)?)?;
    Ok(())
}
