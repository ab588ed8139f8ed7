//! `milc._milc.BasisILC`, `BasisProblem`, `NormOptimalILC` and their typed results
//! `ConvergenceAnalysis` and `SolveInfo`: the learning laws behind `milc.BasisILC` and
//! `milc.NormOptimalILC`. Signals cross as (n, c) arrays, weights as given (a scalar, (c,) or
//! (n, c)); inputs are copied, then the GIL is released for the work.

use milc_core::norm_optimal::SolverOptions;
use milc_core::riccati::Realization;
use milc_core::{BasisIlc, BasisProblem, BlockToeplitz, NormOptimalIlc, Solver, Unexcited, Weight};
use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyReadonlyArrayDyn,
};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::convert::{lifted_signal, signal_array, weight};
use crate::error::{Error, Result};
use crate::ints::size_arg;
use crate::operator::PyBlockToeplitz;
use crate::prior::PyFleetPrior;

fn weights(
    op: &BlockToeplitz,
    we: PyReadonlyArrayDyn<'_, f64>,
    wf: PyReadonlyArrayDyn<'_, f64>,
    wdf: PyReadonlyArrayDyn<'_, f64>,
) -> Result<(Weight, Weight, Weight)> {
    let (ny, nu, n) = (op.ny(), op.nu(), op.n());
    Ok((
        weight("We", &we, ny, n)?,
        weight("Wf", &wf, nu, n)?,
        weight("Wdf", &wdf, nu, n)?,
    ))
}

/// `(A, B, C, D)` as 2-D arrays, copied.
type PyRealization<'py> = (
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
);

fn to_realization(r: &PyRealization<'_>) -> Result<Realization> {
    let m = |x: &PyReadonlyArray2<'_, f64>| {
        let v = x.as_array();
        let (rows, cols) = v.dim();
        (v.iter().copied().collect::<Vec<f64>>(), [rows, cols])
    };
    Ok(Realization::new(m(&r.0), m(&r.1), m(&r.2), m(&r.3))?)
}

/// `milc._milc.check_realization(op, (A, B, C, D))`: ValueError unless `(A, B, C, D)` is a
/// state-space realisation of `op` (its Markov parameters, within the core's tolerance).
#[pyfunction]
fn check_realization(
    py: Python<'_>,
    op: PyRef<'_, PyBlockToeplitz>,
    realization: PyRealization<'_>,
) -> Result<()> {
    let r = to_realization(&realization)?;
    let j = op.inner.clone();
    Ok(py.detach(|| r.check(&j))?)
}

fn square(py: Python<'_>, v: Vec<f64>, k: usize) -> Bound<'_, PyArray2<f64>> {
    Array2::from_shape_vec((k, k), v)
        .expect("k·k values")
        .into_pyarray(py)
}

/// Basis-function norm-optimal ILC (II.14): J, the weights, and what updates do with
/// unexcited directions ("freeze" or "raise", tolerance `rtol`).
#[pyclass(name = "BasisILC", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyBasisIlc {
    inner: BasisIlc,
    mode: Unexcited,
    rtol: f64,
}

#[pymethods]
impl PyBasisIlc {
    #[new]
    #[pyo3(signature = (op, we, wf, wdf, unexcited="freeze", rtol=milc_core::basis_ilc::DEPENDENT_RTOL, prior=None, prior_weight=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        op: PyRef<'_, PyBlockToeplitz>,
        we: PyReadonlyArrayDyn<'_, f64>,
        wf: PyReadonlyArrayDyn<'_, f64>,
        wdf: PyReadonlyArrayDyn<'_, f64>,
        unexcited: &str,
        rtol: f64,
        prior: Option<PyRef<'_, PyFleetPrior>>,
        prior_weight: f64,
    ) -> Result<Self> {
        let mode = Unexcited::parse(unexcited)?;
        milc_core::basis_ilc::check_rtol(rtol)?;
        let (we, wf, wdf) = weights(&op.inner, we, wf, wdf)?;
        let mut inner = BasisIlc::new(op.inner.clone(), we, wf, wdf)?;
        if let Some(p) = prior {
            inner = inner.with_prior(p.inner.clone(), prior_weight)?;
        }
        Ok(PyBasisIlc { inner, mode, rtol })
    }

    /// JΨ, A and its factorisation for a basis given in lifted order (nθ, nu, n): column k,
    /// channel ch at `lifted[k, ch, :]` (how `milc.Basis` stores it), with its column names.
    fn prepare(
        &self,
        py: Python<'_>,
        lifted: PyReadonlyArray3<'_, f64>,
        names: Vec<String>,
    ) -> Result<PyBasisProblem> {
        let view = lifted.as_array();
        let (k, nu, n) = view.dim();
        let (nu0, n0) = (self.inner.operator().nu(), self.inner.operator().n());
        if (nu, n) != (nu0, n0) || k != names.len() {
            return Err(milc_core::CoreError::shape(
                "basis",
                format!("(ntheta, nu, n) = ({}, {nu0}, {n0})", names.len()),
                format!("({k}, {nu}, {n})"),
            )
            .into());
        }
        // one copy (the core owns its Ψ); the C-ordered (nθ, nu, n) source is the core's layout
        let psi = match view.as_slice() {
            Some(src) => src.to_vec(),
            None => view.iter().copied().collect(),
        };
        let inner = py.detach(|| self.inner.prepare(psi, names))?;
        Ok(PyBasisProblem {
            inner,
            mode: self.mode,
            rtol: self.rtol,
        })
    }
}

/// One basis's cached learning problem (with its learner's unexcited mode and tolerance).
#[pyclass(name = "BasisProblem", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyBasisProblem {
    pub(crate) inner: BasisProblem,
    mode: Unexcited,
    rtol: f64,
}

impl PyBasisProblem {
    fn named<T>(&self, r: milc_core::Result<T>) -> Result<T> {
        r.map_err(|e| Error::from(e).with_names(self.inner.names()))
    }
}

#[pymethods]
impl PyBasisProblem {
    /// The column names, in θ order.
    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.names().to_vec()
    }

    /// θ_{j+1} from θ_j (nθ,) and e_j (n, ny): (II.13) with "raise", the restricted law
    /// (directions at or below `rtol` kept) with "freeze".
    fn update<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArray1<'_, f64>,
        e: PyReadonlyArrayDyn<'_, f64>,
    ) -> Result<Bound<'py, PyArray1<f64>>> {
        let (mode, rtol) = (self.mode, self.rtol);
        let theta = theta.as_array().to_vec();
        let (ny, n) = (self.inner.ny(), self.inner.n());
        let e = lifted_signal("e", &e, n, ny)?;
        let out = py.detach(|| {
            self.named(match mode {
                Unexcited::Raise => self.inner.update(&theta, &e),
                Unexcited::Freeze => self.inner.update_frozen(&theta, &e, rtol),
            })
        })?;
        Ok(out.into_pyarray(py))
    }

    /// What an update with unexcited="freeze" keeps: (groups of column names, message), or
    /// None when every direction is excited (or the mode is "raise").
    fn frozen(&self) -> Result<Option<(Vec<Vec<String>>, String)>> {
        if self.mode == Unexcited::Raise {
            return Ok(None);
        }
        let fz = self.inner.frozen(self.rtol)?;
        if fz.is_empty() {
            return Ok(None);
        }
        let names = self.inner.names();
        let groups = fz
            .groups()
            .iter()
            .map(|g| g.iter().map(|&i| names[i].clone()).collect())
            .collect();
        Ok(Some((groups, self.inner.frozen_message(&fz))))
    }

    /// (Q (nθ, nθ), L (nθ, ny·n) in lifted order).
    #[allow(clippy::type_complexity)]
    fn gains<'py>(
        &self,
        py: Python<'py>,
    ) -> Result<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let (q, l) = py.detach(|| self.named(self.inner.gains()))?;
        let k = self.inner.ntheta();
        let cols = l.len() / k;
        let l = Array2::from_shape_vec((k, cols), l).expect("k·rows values");
        Ok((square(py, q, k), l.into_pyarray(py)))
    }

    /// The analysis (IV.6)–(IV.12), (V.1) of this problem's law; `rtol` (default: the
    /// learner's) the tolerance of `dependent` and of the frozen directions.
    #[pyo3(signature = (true_j=None, sr=None, rtol=None))]
    fn analyze(
        &self,
        py: Python<'_>,
        true_j: Option<PyRef<'_, PyBlockToeplitz>>,
        sr: Option<PyReadonlyArrayDyn<'_, f64>>,
        rtol: Option<f64>,
    ) -> Result<PyConvergenceAnalysis> {
        let (mode, rtol) = (self.mode, rtol.unwrap_or(self.rtol));
        let j0 = true_j.map(|j| j.inner.clone());
        let (ny, n) = (self.inner.ny(), self.inner.n());
        let sr = match sr {
            Some(s) => Some(lifted_signal("sr", &s, n, ny)?),
            None => None,
        };
        let an =
            py.detach(|| self.named(self.inner.analyze(j0.as_ref(), sr.as_deref(), rtol, mode)))?;
        let names = self.inner.names();
        let by_name = |groups: &[Vec<usize>]| -> Vec<Vec<String>> {
            groups
                .iter()
                .map(|g| g.iter().map(|&i| names[i].clone()).collect())
                .collect()
        };
        let k = names.len();
        Ok(PyConvergenceAnalysis {
            frozen: by_name(&an.frozen),
            convergence_matrix: square(py, an.convergence_matrix, k).unbind(),
            convergence_norm: an.convergence_norm,
            spectral_radius: an.spectral_radius,
            converges: an.converges,
            positive_definite: an.positive_definite,
            singular_values: an.singular_values.into_pyarray(py).unbind(),
            cond: an.cond,
            scaled_cond: an.scaled_cond,
            rank: an.rank,
            dependent: by_name(&an.dependent),
            e_inf: an.e_inf.map(|v| signal_array(py, v, n, ny).unbind()),
            theta_inf: an.theta_inf.map(|v| v.into_pyarray(py).unbind()),
            method: an.method.to_string(),
        })
    }
}

/// Result of `milc.BasisILC.analyze` (IV.6–IV.12, V.1).
///
/// Each parameter is also a read-only attribute of the same name.
///
/// Parameters
/// ----------
/// convergence_matrix : (nθ, nθ)
///     ``Q − L J0 Ψ`` (IV.6), the trial-to-trial map of θ for the true ``J0``, in raw units
///     (computed in the equilibrated variables and scaled back; ValueError when an entry
///     does not fit float64).
/// convergence_norm : float
///     ``σ̄(Q − L J0 Ψ)`` in the A-norm ``‖θ‖²_A = θᵀAθ = ‖JΨθ‖²_We + ‖Ψθ‖²_(Wf+WΔf)``
///     (the weighted size of what θ does); θ converges monotonically in that norm if < 1
///     (IV.9–IV.10). It does not depend on the units of θ (raw θ mixes kg, N·s/m, N·m/rad³).
/// spectral_radius : float
///     ``ρ(Q − L J0 Ψ)``; θ converges (possibly not monotonically) iff < 1.
/// converges : bool
///     ``convergence_norm < 1`` (IV.9–IV.10).
/// positive_definite : bool
///     ``A ≻ 0`` (IV.11) numerically: the column-scaled condition number of A is below
///     ``1e14``. With ``J0 = J`` this guarantees convergence.
/// singular_values : (nθ,)
///     Singular values of the equilibrated A_s = D A D (unit diagonal) of A =
///     Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ (V.1), descending: independent of the columns' units and the
///     weights' scale.
/// cond : float
///     ``σ_max(A)/σ_min(A)`` (V.1) of A in the units given (as in the paper's Table V.1),
///     computed as ‖A‖‖A⁻¹‖ from the equilibrated factor; ``inf`` when A is singular or
///     the figure is beyond float64.
/// scaled_cond : float
///     Condition number of the equilibrated A_s (``singular_values[0] /
///     singular_values[-1]``).
/// rank : int
///     Numerical rank of A after column scaling (tolerance: scaled cond 1e14).
/// dependent : list of lists of str
///     Groups of nearly dependent basis columns, by name (eigenvalues of the scaled A below
///     ``rtol``·λ_max).
/// e_inf : (n, ny) or None
///     Steady-state error (IV.12) for the given ``S r``; None without ``sr`` (or when
///     ``I − Q + L J0 Ψ`` is singular).
/// theta_inf : (nθ,) or None
///     The limit θ∞ = (I − Q + L J0 Ψ)⁻¹ L S r; with a prior, the fixed point of the affine
///     law θ_{j+1} = Qθ_j + L e_j + c, c = (A + wΣ⁻¹)⁻¹wΣ⁻¹θ̄.
/// method : str
///     How A was factored: ``"cholesky"`` or ``"qr-svd"`` (ill-conditioned fallback).
/// frozen : list of lists of str
///     With ``unexcited="freeze"``: the groups of columns whose directions an update keeps
///     (columns identically zero on the task, each alone, then nearly dependent groups); the
///     convergence figures above then describe the excited rest, on which the frozen
///     directions do not act. Empty with ``"raise"``.
///
/// Examples
/// --------
/// >>> import numpy as np, milc
/// >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
/// >>> basis = milc.Basis(np.linspace(0.0, 1.0, 20).reshape(20, 1, 1), ["k"])
/// >>> a = milc.BasisILC(J, Wf=1e-12).analyze(basis, sr=J.apply(basis.feedforward([3.0])))
/// >>> a.converges, a.rank, a.method, np.round(a.theta_inf, 6)
/// (True, 1, 'cholesky', array([3.]))
#[pyclass(name = "ConvergenceAnalysis", module = "milc", frozen, get_all)]
#[derive(Debug)]
pub struct PyConvergenceAnalysis {
    convergence_matrix: Py<PyArray2<f64>>,
    convergence_norm: f64,
    spectral_radius: f64,
    converges: bool,
    positive_definite: bool,
    singular_values: Py<PyArray1<f64>>,
    cond: f64,
    scaled_cond: f64,
    rank: usize,
    dependent: Vec<Vec<String>>,
    e_inf: Option<Py<PyArray2<f64>>>,
    theta_inf: Option<Py<PyArray1<f64>>>,
    method: String,
    frozen: Vec<Vec<String>>,
}

#[pymethods]
impl PyConvergenceAnalysis {
    #[new]
    #[pyo3(signature = (convergence_matrix, convergence_norm, spectral_radius, converges, positive_definite, singular_values, cond, scaled_cond, rank, dependent, e_inf, theta_inf, method, frozen=Vec::new()))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        convergence_matrix: Py<PyArray2<f64>>,
        convergence_norm: f64,
        spectral_radius: f64,
        converges: bool,
        positive_definite: bool,
        singular_values: Py<PyArray1<f64>>,
        cond: f64,
        scaled_cond: f64,
        rank: usize,
        dependent: Vec<Vec<String>>,
        e_inf: Option<Py<PyArray2<f64>>>,
        theta_inf: Option<Py<PyArray1<f64>>>,
        method: String,
        frozen: Vec<Vec<String>>,
    ) -> Self {
        PyConvergenceAnalysis {
            frozen,
            convergence_matrix,
            convergence_norm,
            spectral_radius,
            converges,
            positive_definite,
            singular_values,
            cond,
            scaled_cond,
            rank,
            dependent,
            e_inf,
            theta_inf,
            method,
        }
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let s = slf.get();
        let items: Vec<Bound<'py, PyAny>> = vec![
            s.convergence_matrix.bind(py).clone().into_any(),
            s.convergence_norm.into_pyobject(py)?.into_any(),
            s.spectral_radius.into_pyobject(py)?.into_any(),
            pyo3::types::PyBool::new(py, s.converges)
                .to_owned()
                .into_any(),
            pyo3::types::PyBool::new(py, s.positive_definite)
                .to_owned()
                .into_any(),
            s.singular_values.bind(py).clone().into_any(),
            s.cond.into_pyobject(py)?.into_any(),
            s.scaled_cond.into_pyobject(py)?.into_any(),
            s.rank.into_pyobject(py)?.into_any(),
            s.dependent.clone().into_pyobject(py)?.into_any(),
            s.e_inf
                .as_ref()
                .map(|a| a.bind(py).clone())
                .into_pyobject(py)?
                .into_any(),
            s.theta_inf
                .as_ref()
                .map(|a| a.bind(py).clone())
                .into_pyobject(py)?
                .into_any(),
            s.method.clone().into_pyobject(py)?.into_any(),
            s.frozen.clone().into_pyobject(py)?.into_any(),
        ];
        let args = PyTuple::new(py, items)?;
        Ok((slf.get_type().into_any(), args))
    }

    fn __repr__(&self) -> String {
        format!(
            "ConvergenceAnalysis(convergence_norm={:.4}, spectral_radius={:.4}, converges={}, \
             positive_definite={}, cond={:.3e}, rank={}, dependent={:?}, method={:?}, \
             frozen={:?})",
            self.convergence_norm,
            self.spectral_radius,
            if self.converges { "True" } else { "False" },
            if self.positive_definite {
                "True"
            } else {
                "False"
            },
            self.cond,
            self.rank,
            self.dependent,
            self.method,
            self.frozen
        )
    }
}

/// What the last `milc.NormOptimalILC.update` solve did.
///
/// Each parameter is also a read-only attribute of the same name.
///
/// Parameters
/// ----------
/// method : str
///     The solver whose answer was returned: ``"dense"``, ``"cg"`` or ``"riccati"``.
/// iterations : int
///     The CG iterations run (also those of a CG attempt that fell back).
/// residual : float
///     The true relative residual ``‖b − KΔ‖/‖b‖`` of the increment system of (II.6),
///     computed afresh.
/// converged : bool
///     Whether it reached ``tol``.
/// deflation : int
///     The dimension of the Krylov subspace recycled from the first CG solve (0: none).
/// fallback : str or None
///     Why CG handed over to another solver (None when it did not).
///
/// Examples
/// --------
/// >>> import numpy as np, milc
/// >>> ilc = milc.NormOptimalILC(milc.BlockToeplitz([1.0, 0.5], 20), Wf=1e-6, method="cg")
/// >>> _ = ilc.update(np.zeros((20, 1)), np.ones((20, 1)))
/// >>> info = ilc.info
/// >>> info.method, info.converged, info.fallback, info.residual < 1e-10
/// ('cg', True, None, True)
#[pyclass(
    name = "SolveInfo",
    module = "milc",
    frozen,
    get_all,
    eq,
    skip_from_py_object
)]
#[derive(Debug, Clone, PartialEq)]
pub struct PySolveInfo {
    method: String,
    iterations: usize,
    residual: f64,
    converged: bool,
    deflation: usize,
    fallback: Option<String>,
}

impl From<milc_core::SolveInfo> for PySolveInfo {
    fn from(info: milc_core::SolveInfo) -> Self {
        let method = info.method.name().to_string();
        let (its, res, conv) = (info.iterations, info.residual, info.converged);
        PySolveInfo::new(method, its, res, conv, info.deflation, info.fallback)
    }
}

#[pymethods]
impl PySolveInfo {
    #[new]
    #[pyo3(signature = (method, iterations, residual, converged, deflation=0, fallback=None))]
    fn new(
        method: String,
        iterations: usize,
        residual: f64,
        converged: bool,
        deflation: usize,
        fallback: Option<String>,
    ) -> Self {
        PySolveInfo {
            method,
            iterations,
            residual,
            converged,
            deflation,
            fallback,
        }
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let s = slf.get();
        let args = (
            s.method.clone(),
            s.iterations,
            s.residual,
            s.converged,
            s.deflation,
            s.fallback.clone(),
        )
            .into_pyobject(slf.py())?;
        Ok((slf.get_type().into_any(), args))
    }

    fn __repr__(&self) -> String {
        format!(
            "SolveInfo(method={:?}, iterations={}, residual={:e}, converged={}, deflation={}, \
             fallback={})",
            self.method,
            self.iterations,
            self.residual,
            if self.converged { "True" } else { "False" },
            self.deflation,
            match &self.fallback {
                Some(s) => format!("{s:?}"),
                None => "None".into(),
            }
        )
    }
}

/// Standard norm-optimal ILC (II.5)–(II.6).
#[pyclass(name = "NormOptimalILC", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyNormOptimalIlc {
    pub(crate) inner: NormOptimalIlc,
}

#[pymethods]
impl PyNormOptimalIlc {
    #[new]
    #[pyo3(signature = (
        op, we, wf, wdf, method="auto", tol=1e-10, maxiter=None, realization=None,
        max_dense_bytes=None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        op: PyRef<'_, PyBlockToeplitz>,
        we: PyReadonlyArrayDyn<'_, f64>,
        wf: PyReadonlyArrayDyn<'_, f64>,
        wdf: PyReadonlyArrayDyn<'_, f64>,
        method: &str,
        tol: f64,
        maxiter: Option<&Bound<'_, PyAny>>,
        realization: Option<PyRealization<'_>>,
        max_dense_bytes: Option<&Bound<'_, PyAny>>,
    ) -> Result<Self> {
        let solver = Solver::parse(method)?;
        let maxiter = match maxiter {
            Some(m) => Some(size_arg("maxiter", m, 1)?),
            None => None,
        };
        let max_dense_bytes = match max_dense_bytes {
            Some(b) => Some(size_arg("max_dense_bytes", b, 0)? as u128),
            None => None,
        };
        let realization = realization.as_ref().map(to_realization).transpose()?;
        let (we, wf, wdf) = weights(&op.inner, we, wf, wdf)?;
        let options = SolverOptions {
            solver,
            tol,
            maxiter,
            realization,
            max_dense_bytes,
        };
        let j = op.inner.clone();
        let inner = py.detach(|| NormOptimalIlc::with_options(j, we, wf, wdf, options))?;
        Ok(PyNormOptimalIlc { inner })
    }

    /// One update from f = 0 for a fixed pseudo-random error by the solver updates use (its
    /// SolveInfo, or the error an update would raise); what it builds is kept.
    fn probe(&self, py: Python<'_>) -> Result<PySolveInfo> {
        Ok(py.detach(|| self.inner.probe())?.into())
    }

    /// "dense", "cg" or "riccati": what "auto" resolves to for this problem.
    #[getter]
    fn resolved_method(&self) -> &'static str {
        self.inner.resolved_solver().name()
    }

    /// Dimension of the Krylov subspace recycled from the first CG solve (0: none yet).
    #[getter]
    fn recycled_dim(&self) -> usize {
        self.inner.recycled_dim()
    }

    /// (f_{j+1} (n, nu), SolveInfo) from f_j (n, nu) and e_j (n, ny).
    fn update<'py>(
        &self,
        py: Python<'py>,
        f: PyReadonlyArrayDyn<'_, f64>,
        e: PyReadonlyArrayDyn<'_, f64>,
    ) -> Result<(Bound<'py, PyArray2<f64>>, PySolveInfo)> {
        let op = self.inner.operator();
        let (n, nu, ny) = (op.n(), op.nu(), op.ny());
        let f = lifted_signal("f", &f, n, nu)?;
        let e = lifted_signal("e", &e, n, ny)?;
        let (out, info) = py.detach(|| self.inner.update(&f, &e))?;
        Ok((signal_array(py, out, n, nu), info.into()))
    }
}

/// Register the classes of this file.
/// `milc._milc.weight_samples(name, w, n, c)`: a weight as given (a scalar, `(c,)` or
/// `(n, c)`), checked by the core as the learning laws check it, spelled out per sample as an
/// `(n, c)` array (for laws written on top of the matrix-free operator).
#[pyfunction]
fn weight_samples<'py>(
    py: Python<'py>,
    name: &str,
    w: PyReadonlyArrayDyn<'py, f64>,
    n: Bound<'py, PyAny>,
    c: Bound<'py, PyAny>,
) -> Result<Bound<'py, PyArray2<f64>>> {
    let (n, c) = (size_arg("n", &n, 1)?, size_arg("c", &c, 1)?);
    let wt = weight(name, &w, c, n)?;
    Ok(signal_array(py, wt.diagonal(c, n), n, c))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(weight_samples, m)?)?;
    m.add_function(wrap_pyfunction!(check_realization, m)?)?;
    m.add_class::<PyBasisIlc>()?;
    m.add_class::<PyBasisProblem>()?;
    m.add_class::<PyNormOptimalIlc>()?;
    m.add_class::<PyConvergenceAnalysis>()?;
    m.add_class::<PySolveInfo>()?;
    m.add("SOLVERS", Solver::NAMES.to_vec())?;
    m.add("UNEXCITED", Unexcited::NAMES.to_vec())?;
    Ok(())
}
