//! `milc._milc.stable_inverse`, `row_inverse`, `denominator_fir`, `rational_update` and
//! `rational_jacobian`: the rational basis' denominator (`milc_core::rowfilter`,
//! `milc_core::rational`) and its inner SK/IV update behind `milc.RationalBasisILC`. A
//! denominator crosses as its stencil (na, nu, 5) and base (nu, 5); stacks as (n, nu, k)
//! arrays; inputs are copied, then the GIL is released for the work.

use milc_core::rational::{self, Denominator, Method, RationalProblem, Settings, Unstable};
use milc_core::rowfilter::{apply_stable_inverse, StableInverse};
use num_complex::Complex64;
use numpy::ndarray::Array3;
use numpy::{
    IntoPyArray, PyArray1, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyReadonlyArrayDyn,
};
use pyo3::prelude::*;

use crate::convert::contiguous;
use crate::error::Result;
use crate::ints::size_arg;
use crate::operator::PyBlockToeplitz;

/// `stable_inverse(x, gains, causal, anticausal, shifts)`: x (n, nu, k); per row r the
/// monic causal and anti-causal factors, the gain and the shift of its denominator's inverse.
#[pyfunction]
pub fn stable_inverse<'py>(
    py: Python<'py>,
    x: PyReadonlyArray3<'_, f64>,
    gains: Vec<f64>,
    causal: Vec<Vec<f64>>,
    anticausal: Vec<Vec<f64>>,
    shifts: Vec<i64>,
) -> Result<Bound<'py, PyArray3<f64>>> {
    let view = x.as_array();
    let (n, nu, k) = view.dim();
    let data: Vec<f64> = match view.as_slice() {
        Some(s) => s.to_vec(),
        None => view.iter().copied().collect(),
    };
    let m = gains.len();
    if causal.len() != m || anticausal.len() != m || shifts.len() != m {
        return Err(milc_core::CoreError::invalid(
            "rows",
            format!(
                "expected as many causal, anticausal and shifts as gains ({m}), got {}, {}, {}",
                causal.len(),
                anticausal.len(),
                shifts.len()
            ),
        )
        .into());
    }
    let rows: Vec<StableInverse> = gains
        .into_iter()
        .zip(causal)
        .zip(anticausal)
        .zip(shifts)
        .map(|(((gain, causal), anticausal), shift)| StableInverse {
            gain,
            causal,
            anticausal,
            shift,
        })
        .collect();
    let out = py.detach(|| apply_stable_inverse(&data, n, nu, k, &rows))?;
    Ok(Array3::from_shape_vec((n, nu, k), out)
        .expect("n·nu·k values")
        .into_pyarray(py))
}

fn values3(x: &PyReadonlyArray3<'_, f64>) -> (Vec<f64>, (usize, usize, usize)) {
    let view = x.as_array();
    let dim = view.dim();
    (contiguous(&view.into_dyn()), dim)
}

fn denominator(
    stencil: &PyReadonlyArray3<'_, f64>,
    base: &PyReadonlyArray2<'_, f64>,
) -> Result<Denominator> {
    let (st, (na, nu, _)) = values3(stencil);
    let base = contiguous(&base.as_array().into_dyn());
    Ok(Denominator::new(nu, na, st, base)?)
}

/// `row_inverse(alpha)`: one row's coefficients α (5,) of x[t + l], l = −2 … 2 → (gain,
/// causal, anticausal, shift, roots): the factored stable inverse and the roots of q²a(q).
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn row_inverse<'py>(
    py: Python<'py>,
    alpha: PyReadonlyArray1<'_, f64>,
) -> Result<(
    f64,
    Vec<f64>,
    Vec<f64>,
    i64,
    Bound<'py, PyArray1<Complex64>>,
)> {
    let a = alpha.as_array().to_vec();
    if a.len() != rational::TAPS {
        return Err(milc_core::CoreError::shape(
            "alpha",
            format!("({},)", rational::TAPS),
            format!("({},)", a.len()),
        )
        .into());
    }
    milc_core::error::check_finite_vector("alpha", &a, None)?;
    let r = rational::row_inverse(&a);
    let inv = r.inverse;
    Ok((
        inv.gain,
        inv.causal,
        inv.anticausal,
        inv.shift,
        r.roots.into_pyarray(py),
    ))
}

/// `denominator_fir(alpha, x)`: per row r the central-difference filter α (nu, 5) on the
/// columns of x (n, nu, k), zero outside the trial.
#[pyfunction]
pub fn denominator_fir<'py>(
    py: Python<'py>,
    alpha: PyReadonlyArray2<'_, f64>,
    x: PyReadonlyArray3<'_, f64>,
) -> Result<Bound<'py, PyArray3<f64>>> {
    let (data, (n, nu, k)) = values3(&x);
    let a = contiguous(&alpha.as_array().into_dyn());
    if a.len() != nu * rational::TAPS {
        return Err(milc_core::CoreError::shape(
            "alpha",
            format!("({nu}, {})", rational::TAPS),
            format!("{:?}", alpha.as_array().shape()),
        )
        .into());
    }
    let out = py.detach(|| rational::fir(&a, &data, n, nu, k));
    Ok(Array3::from_shape_vec((n, nu, k), out)
        .expect("n·nu·k values")
        .into_pyarray(py))
}

/// The inner iteration of one rational update: θ_{j+1} and what it did. `steps_used` and
/// `stabilised` per inner iteration, `poles` per row, `moved` per θ.
#[pyclass(name = "RationalUpdate", module = "milc._milc", frozen, get_all)]
#[derive(Debug)]
pub struct PyRationalUpdate {
    theta: Vec<f64>,
    converged: bool,
    steps: Vec<f64>,
    costs: Vec<f64>,
    steps_used: Vec<&'static str>,
    reflected: usize,
    stabilised: Vec<String>,
    poles: Vec<Vec<(f64, f64)>>,
    moved: Vec<bool>,
    best: usize,
}

type Weights<'py> = (
    PyReadonlyArrayDyn<'py, f64>,
    PyReadonlyArrayDyn<'py, f64>,
    PyReadonlyArrayDyn<'py, f64>,
);

/// `rational_update(op, stencil, base, psi, jpsi, names, weights, theta, e, method, inner,
/// tol, unstable)`: Ψ and JΨ (n, nu, nb), the per-sample weights (We, Wf, Wdf) each (n, c),
/// θ (nb + na,) in `names` order, e (n, ny).
#[pyfunction]
#[pyo3(signature = (op, stencil, base, psi, jpsi, names, weights, theta, e, method, inner, tol, unstable))]
#[allow(clippy::too_many_arguments)]
pub fn rational_update(
    py: Python<'_>,
    op: PyRef<'_, PyBlockToeplitz>,
    stencil: PyReadonlyArray3<'_, f64>,
    base: PyReadonlyArray2<'_, f64>,
    psi: PyReadonlyArray3<'_, f64>,
    jpsi: PyReadonlyArray3<'_, f64>,
    names: Vec<String>,
    weights: Weights<'_>,
    theta: Vec<f64>,
    e: PyReadonlyArrayDyn<'_, f64>,
    method: &str,
    inner: &Bound<'_, PyAny>,
    tol: f64,
    unstable: &str,
) -> Result<PyRationalUpdate> {
    let den = denominator(&stencil, &base)?;
    let settings = Settings {
        method: Method::parse(method)?,
        inner: size_arg("inner_iterations", inner, 1)?,
        tol,
        unstable: Unstable::parse(unstable)?,
    };
    let (psi, _) = values3(&psi);
    let (jpsi, _) = values3(&jpsi);
    let w = [&weights.0, &weights.1, &weights.2].map(|w| contiguous(&w.as_array()));
    let e = contiguous(&e.as_array());
    let j = &op.inner;
    let problem = RationalProblem {
        j,
        den: &den,
        psi: &psi,
        jpsi: &jpsi,
        names: &names,
        we: &w[0],
        wf: &w[1],
        wdf: &w[2],
    };
    let up = py.detach(|| problem.update(&theta, &e, &settings))?;
    Ok(PyRationalUpdate {
        theta: up.theta,
        converged: up.converged,
        steps: up.steps,
        costs: up.costs,
        steps_used: up.steps_used.iter().map(|m| m.name()).collect(),
        reflected: up.reflected,
        stabilised: up.stabilised,
        poles: up
            .poles
            .iter()
            .map(|row| row.iter().map(|z| (z.re, z.im)).collect())
            .collect(),
        moved: up.moved,
        best: up.best,
    })
}

/// `rational_jacobian(op, stencil, base, psi, names, theta)`: the tangent basis ∂f/∂θ
/// (n, nu, nθ) at θ.
#[pyfunction]
pub fn rational_jacobian<'py>(
    py: Python<'py>,
    op: PyRef<'_, PyBlockToeplitz>,
    stencil: PyReadonlyArray3<'_, f64>,
    base: PyReadonlyArray2<'_, f64>,
    psi: PyReadonlyArray3<'_, f64>,
    names: Vec<String>,
    theta: Vec<f64>,
) -> Result<Bound<'py, PyArray3<f64>>> {
    let den = denominator(&stencil, &base)?;
    let (psi, (n, nu, _)) = values3(&psi);
    let (we, wf) = (vec![0.0; n * nu], vec![0.0; n * nu]);
    let problem = RationalProblem {
        j: &op.inner,
        den: &den,
        psi: &psi,
        jpsi: &[],
        names: &names,
        we: &we,
        wf: &wf,
        wdf: &wf,
    };
    let k = names.len();
    let out = py.detach(|| problem.jacobian(&theta))?;
    Ok(Array3::from_shape_vec((n, nu, k), out)
        .expect("n·nu·nθ values")
        .into_pyarray(py))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("DENOMINATOR_LAG", rational::LAG)?;
    m.add_class::<PyRationalUpdate>()?;
    m.add_function(wrap_pyfunction!(stable_inverse, m)?)?;
    m.add_function(wrap_pyfunction!(row_inverse, m)?)?;
    m.add_function(wrap_pyfunction!(denominator_fir, m)?)?;
    m.add_function(wrap_pyfunction!(rational_update, m)?)?;
    m.add_function(wrap_pyfunction!(rational_jacobian, m)?)
}
