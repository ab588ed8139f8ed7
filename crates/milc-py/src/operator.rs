//! `milc._milc.BlockToeplitz`: the core operator behind `milc.BlockToeplitz`.

use milc_core::lifted::{self, FilterIlcMap, Stage};
use milc_core::{BlockToeplitz, Method};
use numpy::ndarray::Array3;
use numpy::{
    IntoPyArray, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray3, PyReadonlyArrayDyn,
};
use pyo3::prelude::*;

use crate::convert::{contiguous, lifted_signal, signal_array};
use crate::error::Result;
use crate::ints::{int_arg, size_arg};

/// Matrix-free lifted block-Toeplitz operator (IV.1–IV.2). Signals are (n, channels)
/// float64 arrays. Build it through `milc.BlockToeplitz`.
#[pyclass(name = "BlockToeplitz", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyBlockToeplitz {
    pub inner: BlockToeplitz,
}

#[pymethods]
impl PyBlockToeplitz {
    #[new]
    #[pyo3(signature = (markov, n, start=None, method="auto"))]
    fn new(
        py: Python<'_>,
        markov: PyReadonlyArray3<'_, f64>,
        n: &Bound<'_, PyAny>,
        start: Option<&Bound<'_, PyAny>>,
        method: &str,
    ) -> Result<Self> {
        let method = Method::parse(method)?;
        let n = size_arg("n", n, 1)?;
        let start = match start {
            Some(s) => int_arg("start", s, i64::MIN as i128, i64::MAX as i128)? as i64,
            None => 0,
        };
        let view = markov.as_array();
        let (ny, nu, len) = view.dim();
        let data: Vec<f64> = view.iter().copied().collect();
        let inner = py.detach(|| BlockToeplitz::new(data, ny, nu, len, n, start, method))?;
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
    /// "fft" or "direct": the engine in use.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method().name()
    }
    /// The FFT length, or None for direct convolution.
    #[getter]
    fn fft_len(&self) -> Option<usize> {
        self.inner.fft_len()
    }
    #[getter]
    fn nonzero_blocks(&self) -> usize {
        self.inner.nonzero_blocks()
    }

    /// The Markov parameters (ny, nu, L), a new array.
    fn markov<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let (ny, nu, len) = (self.inner.ny(), self.inner.nu(), self.inner.len());
        Array3::from_shape_vec((ny, nu, len), self.inner.markov().to_vec())
            .expect("ny·nu·L values")
            .into_pyarray(py)
    }

    /// y = J·u for a signal u of shape (n, nu); returns y (n, ny).
    fn apply<'py>(
        &self,
        py: Python<'py>,
        u: PyReadonlyArrayDyn<'_, f64>,
    ) -> Result<Bound<'py, PyArray2<f64>>> {
        let (n, nu, ny) = (self.inner.n(), self.inner.nu(), self.inner.ny());
        let u = lifted_signal("u", &u, n, nu)?;
        let y = py.detach(|| self.inner.apply(&u))?;
        Ok(signal_array(py, y, n, ny))
    }

    /// J on every column of a stack x (n, nu, m) (a basis' columns); returns (n, ny, m).
    fn apply_stack<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray3<'_, f64>,
    ) -> Result<Bound<'py, PyArray3<f64>>> {
        let (n, nu, ny) = (self.inner.n(), self.inner.nu(), self.inner.ny());
        let view = x.as_array();
        let (nx, nux, m) = view.dim();
        if (nx, nux) != (n, nu) {
            return Err(milc_core::CoreError::shape(
                "x",
                format!("(n, nu, m) = ({n}, {nu}, m)"),
                format!("({nx}, {nux}, {m})"),
            )
            .into());
        }
        let data = contiguous(&view.into_dyn());
        let y = py.detach(|| self.inner.apply_stack(&data, m))?;
        Ok(Array3::from_shape_vec((n, ny, m), y)
            .expect("n·ny·m values")
            .into_pyarray(py))
    }

    /// x = Jᵀ·e for a signal e of shape (n, ny); returns x (n, nu).
    fn apply_transpose<'py>(
        &self,
        py: Python<'py>,
        e: PyReadonlyArrayDyn<'_, f64>,
    ) -> Result<Bound<'py, PyArray2<f64>>> {
        let (n, nu, ny) = (self.inner.n(), self.inner.nu(), self.inner.ny());
        let e = lifted_signal("e", &e, n, ny)?;
        let x = py.detach(|| self.inner.apply_transpose(&e))?;
        Ok(signal_array(py, x, n, nu))
    }

    /// The dense lifted matrix (ny·n, nu·n) (IV.2).
    fn to_dense<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyArray2<f64>>> {
        let (rows, cols) = (
            self.inner.ny() * self.inner.n(),
            self.inner.nu() * self.inner.n(),
        );
        let d = py.detach(|| self.inner.try_to_dense())?;
        Ok(numpy::ndarray::Array2::from_shape_vec((rows, cols), d)
            .expect("rows·cols values")
            .into_pyarray(py))
    }

    /// The block-diagonal part (off-diagonal blocks dropped), sharing cached spectra.
    fn block_diagonal(&self) -> Self {
        PyBlockToeplitz {
            inner: self.inner.block_diagonal(),
        }
    }
}

/// A filter stage: the operator and whether it runs zero-phase (`TᵀT`).
fn stage<'a>(op: &'a (PyRef<'_, PyBlockToeplitz>, bool)) -> Stage<'a> {
    if op.1 {
        Stage::ZeroPhase(&op.0.inner)
    } else {
        Stage::Convolution(&op.0.inner)
    }
}

/// σ̄ of the lifted map of filter ILC, `Q(I − L·J0)`, or `Q·L` without J0
/// (`milc_core::lifted::FilterIlcMap`); Q and L as `(operator, zero_phase)`. GIL released.
#[pyfunction]
#[pyo3(signature = (q, l, j0=None))]
pub fn filter_ilc_norm(
    py: Python<'_>,
    q: Option<(PyRef<'_, PyBlockToeplitz>, bool)>,
    l: (PyRef<'_, PyBlockToeplitz>, bool),
    j0: Option<PyRef<'_, PyBlockToeplitz>>,
) -> Result<f64> {
    let map = FilterIlcMap::new(
        q.as_ref().map(stage),
        stage(&l),
        j0.as_ref().map(|j| &j.inner),
    )?;
    Ok(py.detach(|| map.norm())?)
}

/// σ̄(diag(sw)·J·diag(su)) for lifted weights (`milc_core::lifted::weighted_norm`). GIL
/// released.
#[pyfunction]
pub fn weighted_norm(
    py: Python<'_>,
    j: PyRef<'_, PyBlockToeplitz>,
    sw: PyReadonlyArray1<'_, f64>,
    su: PyReadonlyArray1<'_, f64>,
) -> Result<f64> {
    let (sw, su) = (sw.as_array().to_vec(), su.as_array().to_vec());
    let op = &j.inner;
    Ok(py.detach(|| lifted::weighted_norm(op, &sw, &su))?)
}
