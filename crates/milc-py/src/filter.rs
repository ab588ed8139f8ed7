//! `milc._milc.filter_check`, `filter_cascade` and `filter_response`: the discrete LTI
//! filters of `milc_core::filter` behind `milc.Filter`. Sections arrive as `(b, a)` lists of
//! one channel's coefficients; signals as `(n, k)` float64 arrays (copied, then the GIL is
//! released for the work).

use milc_core::filter::{self, Section};
use num_complex::Complex64;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::error::Result;

fn to_sections(s: Vec<(Vec<f64>, Vec<f64>)>) -> Vec<Section> {
    s.into_iter().map(|(b, a)| Section { b, a }).collect()
}

/// `filter_check(what, row, b, a)`: refuse a section that is not realisable or not stable
/// (`milc_core::filter::check_section`), naming its poles.
#[pyfunction]
#[pyo3(signature = (what, row, b, a))]
fn filter_check(what: &str, row: Option<usize>, b: Vec<f64>, a: Vec<f64>) -> Result<()> {
    Ok(filter::check_section(what, row, &b, &a)?)
}

/// `filter_cascade(sections, x)`: the cascade from rest along axis 0 of x (n, k).
#[pyfunction]
fn filter_cascade<'py>(
    py: Python<'py>,
    sections: Vec<(Vec<f64>, Vec<f64>)>,
    x: PyReadonlyArray2<'_, f64>,
) -> Result<Bound<'py, PyArray2<f64>>> {
    let view = x.as_array();
    let (n, k) = view.dim();
    let data: Vec<f64> = match view.as_slice() {
        Some(s) => s.to_vec(),
        None => view.iter().copied().collect(),
    };
    let secs = to_sections(sections);
    let out = py.detach(|| filter::cascade(&secs, &data, n, k))?;
    Ok(Array2::from_shape_vec((n, k), out)
        .expect("n·k values")
        .into_pyarray(py))
}

/// `filter_response(sections, w)`: Πₛ bₛ(e^{−jω})/aₛ(e^{−jω}) at ω = `w` (rad per sample).
#[pyfunction]
fn filter_response<'py>(
    py: Python<'py>,
    sections: Vec<(Vec<f64>, Vec<f64>)>,
    w: Vec<f64>,
) -> Bound<'py, PyArray1<Complex64>> {
    filter::frequency_response(&to_sections(sections), &w).into_pyarray(py)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(filter_check, m)?)?;
    m.add_function(wrap_pyfunction!(filter_cascade, m)?)?;
    m.add_function(wrap_pyfunction!(filter_response, m)?)
}
