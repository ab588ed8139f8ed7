//! `milc._milc.BasisILC`, `BasisProblem`, `NormOptimalILC`: the learning laws behind
//! `milc.BasisILC` and `milc.NormOptimalILC`. Arrays cross as flat float64 vectors (lifted,
//! channel-major; matrices row-major); weights as 1 (scalar), c (per channel) or c·n (per
//! sample, lifted) values. Inputs are copied, then the GIL is released for the work.

use milc_core::{BasisIlc, BasisProblem, CoreError, NormOptimalIlc, Solver, Weight};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::error::PyCoreResult;
use crate::operator::PyBlockToeplitz;

fn weights(
    op: &milc_core::BlockToeplitz,
    we: PyReadonlyArray1<'_, f64>,
    wf: PyReadonlyArray1<'_, f64>,
    wdf: PyReadonlyArray1<'_, f64>,
) -> PyCoreResult<(Weight, Weight, Weight)> {
    let (ny, nu, n) = (op.ny(), op.nu(), op.n());
    Ok((
        Weight::from_values("We", we.as_array().to_vec(), ny, n)?,
        Weight::from_values("Wf", wf.as_array().to_vec(), nu, n)?,
        Weight::from_values("Wdf", wdf.as_array().to_vec(), nu, n)?,
    ))
}

/// Basis-function norm-optimal ILC (II.14): J and the weights.
#[pyclass(name = "BasisILC", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyBasisIlc {
    inner: BasisIlc,
}

#[pymethods]
impl PyBasisIlc {
    #[new]
    fn new(
        op: PyRef<'_, PyBlockToeplitz>,
        we: PyReadonlyArray1<'_, f64>,
        wf: PyReadonlyArray1<'_, f64>,
        wdf: PyReadonlyArray1<'_, f64>,
    ) -> PyCoreResult<Self> {
        let (we, wf, wdf) = weights(&op.inner, we, wf, wdf)?;
        Ok(PyBasisIlc {
            inner: BasisIlc::new(op.inner.clone(), we, wf, wdf)?,
        })
    }

    /// JΨ, A and its factorisation for a basis given in lifted order (nθ, nu, n): column k,
    /// channel ch at `lifted[k, ch, :]` (how `milc.Basis` stores it).
    fn prepare(
        &self,
        py: Python<'_>,
        lifted: PyReadonlyArray3<'_, f64>,
    ) -> PyCoreResult<PyBasisProblem> {
        let view = lifted.as_array();
        let (k, nu, n) = view.dim();
        let (nu0, n0) = (self.inner.operator().nu(), self.inner.operator().n());
        if (nu, n) != (nu0, n0) {
            return Err(CoreError::Shape {
                what: "lifted".into(),
                expected: format!("(ntheta, nu, n) with nu = {nu0}, n = {n0}"),
                got: format!("({k}, {nu}, {n})"),
            }
            .into());
        }
        // one copy (the core owns its Ψ); the C-ordered (nθ, nu, n) source is already the
        // core's layout
        let psi = match view.as_slice() {
            Some(src) => src.to_vec(),
            None => view.iter().copied().collect(),
        };
        let inner = py.detach(|| self.inner.prepare(psi, k))?;
        Ok(PyBasisProblem { inner })
    }
}

/// One basis's cached learning problem.
#[pyclass(name = "BasisProblem", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyBasisProblem {
    inner: BasisProblem,
}

#[pymethods]
impl PyBasisProblem {
    #[getter]
    fn ntheta(&self) -> usize {
        self.inner.ntheta()
    }
    /// "cholesky" or "qr-svd".
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method()
    }
    /// A (V.1), flat row-major.
    fn a_flat<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.a().into_pyarray(py)
    }
    /// θ_{j+1} from θ_j (nθ,) and the lifted e_j (ny·n,).
    fn update<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArray1<'_, f64>,
        e: PyReadonlyArray1<'_, f64>,
    ) -> PyCoreResult<Bound<'py, PyArray1<f64>>> {
        let theta = theta.as_array().to_vec();
        let e = e.as_array().to_vec();
        let out = py.detach(|| self.inner.update(&theta, &e))?;
        Ok(out.into_pyarray(py))
    }
    /// (Q flat row-major nθ×nθ, L flat row-major nθ×ny·n).
    #[allow(clippy::type_complexity)]
    fn gains<'py>(
        &self,
        py: Python<'py>,
    ) -> PyCoreResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
        let (q, l) = py.detach(|| self.inner.gains())?;
        Ok((q.into_pyarray(py), l.into_pyarray(py)))
    }
    /// The analysis (IV.6)–(IV.12), (V.1) as a dict.
    #[pyo3(signature = (true_j=None, sr=None, rtol=1e-8))]
    fn analyze<'py>(
        &self,
        py: Python<'py>,
        true_j: Option<PyRef<'_, PyBlockToeplitz>>,
        sr: Option<PyReadonlyArray1<'_, f64>>,
        rtol: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let j0 = true_j.map(|j| j.inner.clone());
        let sr = sr.map(|s| s.as_array().to_vec());
        let an = py
            .detach(|| self.inner.analyze(j0.as_ref(), sr.as_deref(), rtol))
            .map_err(crate::error::PyCoreError::from)?;
        let d = PyDict::new(py);
        d.set_item("convergence_matrix", an.convergence_matrix.into_pyarray(py))?;
        d.set_item("convergence_norm", an.convergence_norm)?;
        d.set_item("spectral_radius", an.spectral_radius)?;
        d.set_item("converges", an.converges)?;
        d.set_item("positive_definite", an.positive_definite)?;
        d.set_item("singular_values", an.singular_values.into_pyarray(py))?;
        d.set_item("cond", an.cond)?;
        d.set_item("scaled_cond", an.scaled_cond)?;
        d.set_item("rank", an.rank)?;
        d.set_item("dependent", an.dependent)?;
        d.set_item("e_inf", an.e_inf.map(|v| v.into_pyarray(py)))?;
        d.set_item("theta_inf", an.theta_inf.map(|v| v.into_pyarray(py)))?;
        d.set_item("method", an.method)?;
        Ok(d)
    }
}

/// Standard norm-optimal ILC (II.5)–(II.6).
#[pyclass(name = "NormOptimalILC", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyNormOptimalIlc {
    inner: NormOptimalIlc,
}

#[pymethods]
impl PyNormOptimalIlc {
    #[new]
    #[pyo3(signature = (op, we, wf, wdf, method="auto", tol=1e-10, maxiter=None))]
    fn new(
        op: PyRef<'_, PyBlockToeplitz>,
        we: PyReadonlyArray1<'_, f64>,
        wf: PyReadonlyArray1<'_, f64>,
        wdf: PyReadonlyArray1<'_, f64>,
        method: &str,
        tol: f64,
        maxiter: Option<usize>,
    ) -> PyCoreResult<Self> {
        let solver = Solver::parse(method)?;
        let (we, wf, wdf) = weights(&op.inner, we, wf, wdf)?;
        let inner = NormOptimalIlc::new(op.inner.clone(), we, wf, wdf, solver, tol, maxiter)?;
        Ok(PyNormOptimalIlc { inner })
    }

    /// "dense" or "cg": what "auto" resolves to for this problem.
    #[getter]
    fn resolved_method(&self) -> &'static str {
        match self.inner.resolved_solver() {
            Solver::Dense => "dense",
            _ => "cg",
        }
    }

    /// (f_{j+1} lifted, (method, iterations, residual, converged)).
    #[allow(clippy::type_complexity)]
    fn update<'py>(
        &self,
        py: Python<'py>,
        f: PyReadonlyArray1<'_, f64>,
        e: PyReadonlyArray1<'_, f64>,
    ) -> PyCoreResult<(Bound<'py, PyArray1<f64>>, (&'static str, usize, f64, bool))> {
        let f = f.as_array().to_vec();
        let e = e.as_array().to_vec();
        let (out, info) = py.detach(|| self.inner.update(&f, &e))?;
        Ok((
            out.into_pyarray(py),
            (info.method, info.iterations, info.residual, info.converged),
        ))
    }
}

/// Register the classes of this file.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBasisIlc>()?;
    m.add_class::<PyBasisProblem>()?;
    m.add_class::<PyNormOptimalIlc>()
}
