//! `milc._milc.FleetPrior`: the Gaussian prior `N(θ̄, Σ)` of `milc_core::prior` behind
//! `milc.FleetPrior` (its robust estimate from many machines' θ and the health check).
//! Vectors cross as 1-D arrays, matrices and samples as 2-D arrays (copied).

use milc_core::Prior;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::error::Result;

fn matrix(m: &PyReadonlyArray2<'_, f64>) -> (Vec<f64>, usize, usize) {
    let v = m.as_array();
    let (r, c) = v.dim();
    (v.iter().copied().collect(), r, c)
}

fn check_columns(names: &[String], k: usize) -> Result<()> {
    if k != names.len() {
        return Err(milc_core::CoreError::shape(
            "samples",
            format!("(machines, {})", names.len()),
            format!("(machines, {k})"),
        )
        .into());
    }
    Ok(())
}

/// A prior N(θ̄, Σ) on named basis parameters (Σ symmetric positive definite).
#[pyclass(name = "FleetPrior", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyFleetPrior {
    pub(crate) inner: Prior,
}

#[pymethods]
impl PyFleetPrior {
    #[new]
    fn new(
        names: Vec<String>,
        mean: PyReadonlyArray1<'_, f64>,
        cov: PyReadonlyArray2<'_, f64>,
    ) -> Result<Self> {
        let (c, r, k) = matrix(&cov);
        if r != k {
            return Err(milc_core::CoreError::shape(
                "cov",
                format!("({0}, {0})", names.len()),
                format!("({r}, {k})"),
            )
            .into());
        }
        Ok(PyFleetPrior {
            inner: Prior::new(names, mean.as_array().to_vec(), c)?,
        })
    }

    /// The robust estimate from samples (machines, nθ) with shrinkage λ.
    #[staticmethod]
    fn from_samples(
        names: Vec<String>,
        samples: PyReadonlyArray2<'_, f64>,
        shrinkage: f64,
    ) -> Result<Self> {
        let (s, _, k) = matrix(&samples);
        check_columns(&names, k)?;
        Ok(PyFleetPrior {
            inner: Prior::from_samples(names, &s, shrinkage)?,
        })
    }

    /// d² of each machine of samples (machines, nθ) against the estimate from the others.
    #[staticmethod]
    fn leave_one_out<'py>(
        py: Python<'py>,
        names: Vec<String>,
        samples: PyReadonlyArray2<'_, f64>,
        shrinkage: f64,
    ) -> Result<Bound<'py, PyArray1<f64>>> {
        let (s, _, k) = matrix(&samples);
        check_columns(&names, k)?;
        let d = milc_core::prior::leave_one_out_distances(names, &s, shrinkage)?;
        Ok(d.into_pyarray(py))
    }

    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.names().to_vec()
    }

    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.mean().to_vec().into_pyarray(py)
    }

    #[getter]
    fn cov<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let k = self.inner.len();
        Array2::from_shape_vec((k, k), self.inner.cov().to_vec())
            .expect("k·k values")
            .into_pyarray(py)
    }

    /// (z (nθ,), d²) of θ (nθ,) in the prior's order.
    fn check<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArray1<'_, f64>,
    ) -> Result<(Bound<'py, PyArray1<f64>>, f64)> {
        let (z, d2) = self.inner.check(&theta.as_array().to_vec())?;
        Ok((z.into_pyarray(py), d2))
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyFleetPrior>()?;
    m.add("HUBER_CLIP", milc_core::prior::HUBER_CLIP)?;
    m.add("MAD_SCALE", milc_core::prior::MAD_SCALE)?;
    m.add("DEFAULT_SHRINKAGE", milc_core::prior::DEFAULT_SHRINKAGE)?;
    m.add("MIN_SAMPLES", milc_core::prior::MIN_SAMPLES)?;
    Ok(())
}
