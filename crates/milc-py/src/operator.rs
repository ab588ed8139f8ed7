//! `milc._milc.BlockToeplitz`: the core operator behind `milc.BlockToeplitz`.

use milc_core::{BlockToeplitz, CoreError, Method};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;

use crate::error::PyCoreResult;

/// Matrix-free lifted block-Toeplitz operator (IV.1–IV.2). Lifted vectors are flat,
/// channel-major float64 arrays. Build it through `milc.BlockToeplitz`.
#[pyclass(name = "BlockToeplitz", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyBlockToeplitz {
    pub inner: BlockToeplitz,
}

#[pymethods]
impl PyBlockToeplitz {
    #[new]
    #[pyo3(signature = (markov, n, start=0, method="auto"))]
    fn new(
        py: Python<'_>,
        markov: PyReadonlyArray3<'_, f64>,
        n: usize,
        start: i64,
        method: &str,
    ) -> PyCoreResult<Self> {
        let method = Method::parse(method)?;
        let view = markov.as_array();
        let shape = view.shape().to_vec();
        let data: Vec<f64> = view.iter().copied().collect();
        let inner =
            py.detach(|| BlockToeplitz::new(data, shape[0], shape[1], shape[2], n, start, method))?;
        Ok(PyBlockToeplitz { inner })
    }

    #[getter]
    fn ny(&self) -> usize {
        self.inner.ny()
    }
    #[getter]
    fn nu(&self) -> usize {
        self.inner.nu()
    }
    #[getter]
    fn n(&self) -> usize {
        self.inner.n()
    }
    #[getter]
    fn start(&self) -> i64 {
        self.inner.start()
    }
    #[getter]
    fn len(&self) -> usize {
        self.inner.len()
    }
    /// "fft" or "direct": the engine in use.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method().name()
    }
    #[getter]
    fn fft_len(&self) -> Option<usize> {
        self.inner.fft_len()
    }
    #[getter]
    fn nonzero_blocks(&self) -> usize {
        self.inner.nonzero_blocks()
    }

    /// The Markov parameters as given, flat row-major (ny·nu·L,).
    fn markov_flat<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.markov().to_vec().into_pyarray(py)
    }

    /// y = J·u for a signal u of shape (n, nu); returns the lifted output (ny·n,).
    fn apply<'py>(
        &self,
        py: Python<'py>,
        u: PyReadonlyArray2<'_, f64>,
    ) -> PyCoreResult<Bound<'py, PyArray1<f64>>> {
        let u = lifted("u", &u, self.inner.n(), self.inner.nu())?;
        let y = py.detach(|| self.inner.apply(&u))?;
        Ok(y.into_pyarray(py))
    }

    /// x = Jᵀ·e for a signal e of shape (n, ny); returns the lifted result (nu·n,).
    fn apply_transpose<'py>(
        &self,
        py: Python<'py>,
        e: PyReadonlyArray2<'_, f64>,
    ) -> PyCoreResult<Bound<'py, PyArray1<f64>>> {
        let e = lifted("e", &e, self.inner.n(), self.inner.ny())?;
        let x = py.detach(|| self.inner.apply_transpose(&e))?;
        Ok(x.into_pyarray(py))
    }

    /// The dense lifted matrix, flat row-major ((ny·n)·(nu·n),).
    fn to_dense_flat<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let d = py.detach(|| self.inner.to_dense());
        d.into_pyarray(py)
    }

    /// The block-diagonal part (off-diagonal blocks dropped), sharing cached spectra.
    fn block_diagonal(&self) -> Self {
        PyBlockToeplitz {
            inner: self.inner.block_diagonal(),
        }
    }

    /// The same operator with another engine ("auto", "fft" or "direct").
    fn with_method(&self, py: Python<'_>, method: &str) -> PyCoreResult<Self> {
        let method = Method::parse(method)?;
        let inner = py.detach(|| self.inner.with_method(method));
        Ok(PyBlockToeplitz { inner })
    }
}

/// Copy a signal (n, c) into an owned channel-major lifted buffer: the one copy made before
/// the GIL is released (it also does the lifting, so Python need not transpose first).
fn lifted(what: &str, x: &PyReadonlyArray2<'_, f64>, n: usize, c: usize) -> PyCoreResult<Vec<f64>> {
    let view = x.as_array();
    if view.dim() != (n, c) {
        return Err(CoreError::Shape {
            what: what.to_string(),
            expected: format!("({n}, {c})"),
            got: format!("{:?}", view.dim()),
        }
        .into());
    }
    Ok(view.t().iter().copied().collect())
}

/// The measured crossover: direct convolution while every block has at most this many
/// coefficients.
#[pyfunction]
pub fn direct_max_len() -> usize {
    milc_core::toeplitz::DIRECT_MAX_LEN
}
