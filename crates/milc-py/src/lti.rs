//! `milc._milc.ClosedLoopCore`, `closed_loop_radius` and `ss_markov`: the generic discrete
//! LTI closed loop of `milc-plant` (`milc_plant::lti`) behind `milc.plants.ClosedLoop`, and
//! the Markov parameters of a state-space model behind `milc.markov_parameters`.
//!
//! Models arrive as `(A, B, C, D, dt)` tuples (`milc._operators.state_space`). A trial
//! without a force law runs with the GIL released; with one, the loop holds the GIL and calls
//! the Python `force(t, y, v)` at every sample (fresh `y`, `v` arrays each call), its values
//! checked by the core.

use milc_core::error::check_signal_shape;
use milc_plant::{ClosedLoop, StateSpace};
use nalgebra::DMatrix;
use numpy::ndarray::{Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn,
};
use pyo3::prelude::*;

use crate::convert::{check_ndim, contiguous};
use crate::error::Result;

/// A 2-D float64 array as a matrix (`what` and `name` for the error).
fn matrix(what: &str, name: &str, x: &PyReadonlyArrayDyn<'_, f64>) -> Result<DMatrix<f64>> {
    let view = x.as_array();
    check_ndim(&format!("{what}: {name}"), view.shape(), 2, "(rows, cols)")?;
    let (rows, cols) = (view.shape()[0], view.shape()[1]);
    Ok(DMatrix::from_row_slice(rows, cols, &contiguous(&view)))
}

/// `(A, B, C, D, dt)` as a model and its sample time.
fn model(what: &str, sys: &Bound<'_, PyAny>) -> Result<(StateSpace, f64)> {
    type Tuple<'py> = (
        PyReadonlyArrayDyn<'py, f64>,
        PyReadonlyArrayDyn<'py, f64>,
        PyReadonlyArrayDyn<'py, f64>,
        PyReadonlyArrayDyn<'py, f64>,
        f64,
    );
    let (a, b, c, d, dt): Tuple<'_> = sys.extract()?;
    Ok((state_space(what, [&a, &b, &c, &d])?, dt))
}

/// The model of the arrays `[A, B, C, D]`.
fn state_space(what: &str, abcd: [&PyReadonlyArrayDyn<'_, f64>; 4]) -> Result<StateSpace> {
    let [a, b, c, d] = abcd;
    Ok(StateSpace::new(
        what,
        matrix(what, "A", a)?,
        matrix(what, "B", b)?,
        matrix(what, "C", c)?,
        matrix(what, "D", d)?,
    )?)
}

/// Markov parameters (ny, nu, n) flat row-major as an array.
fn markov_array(
    py: Python<'_>,
    h: Vec<f64>,
    dims: (usize, usize, usize),
) -> Bound<'_, PyArray3<f64>> {
    Array3::from_shape_vec(dims, h)
        .expect("ny × nu × n")
        .into_pyarray(py)
}

/// A signal (n, c) copied row-major after the core's shape check.
fn rows(what: &str, x: &PyReadonlyArrayDyn<'_, f64>, n: usize, c: usize) -> Result<Vec<f64>> {
    let view = x.as_array();
    check_signal_shape(what, view.shape(), n, c)?;
    Ok(contiguous(&view))
}

/// A trial's (y, u) as arrays.
type OutputsAndInputs<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// Core of `milc.plants.ClosedLoop`: `ClosedLoopCore((A, B, C, D, dt) of G, (…) of C)`.
#[pyclass(name = "ClosedLoopCore", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyClosedLoop {
    inner: ClosedLoop,
}

#[pymethods]
impl PyClosedLoop {
    #[new]
    fn new(g: &Bound<'_, PyAny>, c: &Bound<'_, PyAny>) -> Result<Self> {
        let (g, dt_g) = model("G", g)?;
        let (c, dt_c) = model("C", c)?;
        Ok(PyClosedLoop {
            inner: ClosedLoop::new(&g, &c, dt_g, dt_c)?,
        })
    }

    #[getter]
    fn fs(&self) -> f64 {
        self.inner.fs()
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
    fn nx(&self) -> usize {
        self.inner.nx()
    }
    #[getter]
    fn spectral_radius(&self) -> f64 {
        self.inner.spectral_radius()
    }

    /// (A_cl, B_f, C_y, D) of J0 = (I + GC)⁻¹G: the realisation of `ClosedLoop.process_sensitivity`.
    fn sensitivity_state_space<'py>(&self, py: Python<'py>) -> [Bound<'py, PyArray2<f64>>; 4] {
        self.inner.sensitivity().matrices().map(|m| {
            Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
        })
    }

    /// One trial: returns (y, u), (n, ny) and (n, nu).
    #[pyo3(signature = (r, f, noise, t0, force=None))]
    fn run<'py>(
        &self,
        py: Python<'py>,
        r: PyReadonlyArrayDyn<'_, f64>,
        f: PyReadonlyArrayDyn<'_, f64>,
        noise: Option<PyReadonlyArrayDyn<'_, f64>>,
        t0: f64,
        force: Option<Bound<'py, PyAny>>,
    ) -> Result<OutputsAndInputs<'py>> {
        let (ny, nu) = (self.inner.ny(), self.inner.nu());
        let n = r.as_array().shape().first().copied().unwrap_or(0);
        let r = rows("reference", &r, n, ny)?;
        let f = rows("f", &f, n, nu)?;
        let noise = noise.map(|v| rows("noise", &v, n, ny)).transpose()?;
        let core = &self.inner;
        let trial = match force {
            None => py.detach(|| core.run(&r, &f, noise.as_deref(), t0))?,
            Some(law) => {
                let asarray = py.import("numpy")?.getattr("asarray")?;
                core.run_with_force(&r, &f, noise.as_deref(), t0, |t, y, v| -> Result<_> {
                    let y = PyArray1::from_slice(py, y);
                    let v = PyArray1::from_slice(py, v);
                    let w = law.call1((t, y, v))?;
                    // a float64 array as it is; anything else through numpy.asarray
                    let w = match w.cast_into::<PyArrayDyn<f64>>() {
                        Ok(w) => w,
                        Err(e) => asarray
                            .call1((e.into_inner(), "float64"))?
                            .cast_into::<PyArrayDyn<f64>>()
                            .map_err(PyErr::from)?,
                    };
                    let w = w.readonly();
                    let view = w.as_array();
                    let values = contiguous(&view);
                    core.check_force(t, view.shape(), &values)?;
                    Ok(values)
                })?
            }
        };
        let shape = |v: Vec<f64>, c: usize| Array2::from_shape_vec((n, c), v).expect("n × c");
        Ok((
            shape(trial.y, ny).into_pyarray(py),
            shape(trial.u, nu).into_pyarray(py),
        ))
    }
}

/// The spectral radius of the loop of G and C, `(A, B, C, D, dt)` each, stable or not.
#[pyfunction]
fn closed_loop_radius(g: &Bound<'_, PyAny>, c: &Bound<'_, PyAny>) -> Result<f64> {
    let (g, dt_g) = model("G", g)?;
    let (c, dt_c) = model("C", c)?;
    Ok(milc_plant::closed_loop_radius(&g, &c, dt_g, dt_c)?)
}

/// Markov parameters h(0..n−1) (ny, nu, n) of the discrete model (A, B, C, D).
#[pyfunction]
fn ss_markov<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'_, f64>,
    b: PyReadonlyArrayDyn<'_, f64>,
    c: PyReadonlyArrayDyn<'_, f64>,
    d: PyReadonlyArrayDyn<'_, f64>,
    n: &Bound<'_, PyAny>,
) -> Result<Bound<'py, PyArray3<f64>>> {
    let n = crate::ints::size_arg("n", n, 1)?;
    let ss = state_space("sys", [&a, &b, &c, &d])?;
    let h = py.detach(|| ss.markov(n))?;
    Ok(markov_array(py, h, (ss.ny(), ss.nu(), n)))
}

/// Register the closed loop's class and functions in `milc._milc`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyClosedLoop>()?;
    m.add_function(wrap_pyfunction!(closed_loop_radius, m)?)?;
    m.add_function(wrap_pyfunction!(ss_markov, m)?)?;
    Ok(())
}
