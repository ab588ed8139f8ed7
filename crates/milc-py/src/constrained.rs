//! `milc._milc.basis_update_limited` and `norm_optimal_update_limited`: the constrained
//! updates of `milc.ConstrainedBasisILC` and `milc.ConstrainedNormOptimalILC`. The
//! unconstrained update comes in (computed by the learner), the limits are per channel
//! (`inf`: none); limits on the predicted error come as the map P (ny·n, k) of the variables
//! to J·f_{j+1}, the centre e_j + J·f_j (n, ny) and one bound per output channel. Inputs are
//! copied, then the GIL is released for the QP.

use milc_core::constrained::{
    basis_constrained_update, constrained_update, per_channel, Constrained, ErrorLimits, Limits,
};
use milc_core::error::check_signal_shape;
use numpy::ndarray::Array2;
use numpy::ndarray::Ix2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArrayDyn,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::convert::{lifted_signal, signal_array};
use crate::error::{Error, Result};
use crate::ilc::{PyBasisProblem, PyNormOptimalIlc};

/// (x, amplitude multipliers (n, nu), rate multipliers (n, nu), error multipliers (n, ny),
/// active limits, method, iterations, active-set steps).
type Answer<'py, X> = (
    Bound<'py, X>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    usize,
    &'static str,
    u32,
    usize,
);

/// The error limits' map (ny·n, k), centre (n, ny) and bounds, when given.
type ErrorRows<'a> = Option<(
    PyReadonlyArray2<'a, f64>,
    PyReadonlyArrayDyn<'a, f64>,
    Vec<f64>,
)>;

fn error_limits(rows: ErrorRows<'_>, n: usize, k: usize) -> Result<Option<ErrorLimits>> {
    let Some((p, centre, bound)) = rows else {
        return Ok(None);
    };
    let ny = bound.len();
    if p.shape() != [ny * n, k] {
        return Err(Error::from(milc_core::CoreError::invalid(
            "error",
            format!(
                "expected a map of shape ({}, {k}), got {:?}",
                ny * n,
                p.shape()
            ),
        )));
    }
    let centre = lifted_signal("e", &centre, n, ny)?;
    let p = p.as_array().iter().copied().collect::<Vec<f64>>();
    Ok(Some(ErrorLimits::new(ny, n, k, p, centre, bound)?))
}

fn answer<'py, X>(
    py: Python<'py>,
    x: Bound<'py, X>,
    c: &Constrained,
    n: usize,
    nu: usize,
) -> Answer<'py, X> {
    let ny = c.error_multipliers.len() / n.max(1);
    (
        x,
        signal_array(py, c.amplitude_multipliers.clone(), n, nu),
        signal_array(py, c.rate_multipliers.clone(), n, nu),
        signal_array(py, c.error_multipliers.clone(), n, ny),
        c.active,
        c.method,
        c.iterations,
        c.steps,
    )
}

/// θ_{j+1} of basis ILC under the limits on f_{j+1} = Ψ_next θ_{j+1}: `theta_star` the
/// unconstrained update, `psi` the next basis lifted (nu·n, nθ), `error` (J·Ψ_next, e_j +
/// J·Ψθ_j, bounds) the limits on the predicted error.
#[pyfunction]
#[pyo3(signature = (problem, theta_star, psi, amplitude, rate, error=None))]
pub fn basis_update_limited<'py>(
    py: Python<'py>,
    problem: PyRef<'_, PyBasisProblem>,
    theta_star: PyReadonlyArray1<'_, f64>,
    psi: PyReadonlyArray2<'_, f64>,
    amplitude: Vec<f64>,
    rate: Vec<f64>,
    error: ErrorRows<'_>,
) -> Result<Answer<'py, PyArray1<f64>>> {
    let inner = &problem.inner;
    let (n, nu, k) = (inner.n(), inner.nu(), inner.ntheta());
    if psi.shape() != [nu * n, k] {
        return Err(Error::from(milc_core::CoreError::invalid(
            "basis_next",
            format!(
                "expected a lifted basis of shape ({}, {k}), got {:?}",
                nu * n,
                psi.shape()
            ),
        )));
    }
    let psi = psi.as_array().iter().copied().collect::<Vec<f64>>();
    let x_star = theta_star.as_array().to_vec();
    let limits = Limits::new(nu, amplitude, rate)?;
    let error = error_limits(error, n, k)?;
    let out =
        py.detach(|| basis_constrained_update(inner, &x_star, &psi, &limits, error.as_ref()))?;
    Ok(answer(py, out.x.clone().into_pyarray(py), &out, n, nu))
}

/// f_{j+1} of norm-optimal ILC under the limits: `f_star` (n, nu) the unconstrained update,
/// `error` (dense J, e_j + J·f_j, bounds) the limits on the predicted error.
#[pyfunction]
#[pyo3(signature = (ilc, f_star, amplitude, rate, error=None))]
pub fn norm_optimal_update_limited<'py>(
    py: Python<'py>,
    ilc: PyRef<'_, PyNormOptimalIlc>,
    f_star: PyReadonlyArrayDyn<'_, f64>,
    amplitude: Vec<f64>,
    rate: Vec<f64>,
    error: ErrorRows<'_>,
) -> Result<Answer<'py, PyArray2<f64>>> {
    let inner = &ilc.inner;
    let op = inner.operator();
    let (n, nu) = (op.n(), op.nu());
    let x_star = lifted_signal("f", &f_star, n, nu)?;
    let limits = Limits::new(nu, amplitude, rate)?;
    let error = error_limits(error, n, nu * n)?;
    let out = py.detach(|| -> milc_core::Result<Constrained> {
        constrained_update(
            || inner.dense_k_shared(),
            &x_star,
            None,
            n,
            &limits,
            error.as_ref(),
        )
    })?;
    // the multipliers of the cost with the given weights (K was computed with weights / ω)
    let omega = inner.weight_scale();
    let mut out = out;
    for v in out
        .amplitude_multipliers
        .iter_mut()
        .chain(out.rate_multipliers.iter_mut())
        .chain(out.error_multipliers.iter_mut())
    {
        *v *= omega;
    }
    let x = Array2::from_shape_vec((nu, n), out.x.clone())
        .expect("nu·n values")
        .reversed_axes()
        .into_pyarray(py);
    Ok(answer(py, x, &out, n, nu))
}

/// `check_limits(what, values, of)`: each value > 0 or +∞ (the core's message naming `what`
/// and the channel; `of` is "input" or "output").
#[pyfunction]
pub fn check_limits(what: &str, values: Vec<f64>, of: &str) -> Result<()> {
    Ok(per_channel(what, &values, values.len(), of)?)
}

/// `limit_violation(f, amplitude, step, fs=None, names=None)`: the first sample of `f`
/// (n, nu) that is not finite or breaks a limit (amplitude and largest change per sample,
/// one per channel), as `(limit name, description)`; None when f meets every limit. Non-finite
/// values are reported, not raised.
#[pyfunction]
#[pyo3(signature = (f, amplitude, step, fs=None, names=None))]
pub fn limit_violation(
    f: PyReadonlyArrayDyn<'_, f64>,
    amplitude: Vec<f64>,
    step: Vec<f64>,
    fs: Option<f64>,
    names: Option<Vec<String>>,
) -> Result<Option<(&'static str, String)>> {
    let nu = amplitude.len();
    let view = f.as_array();
    let n = view.shape().first().copied().unwrap_or(0);
    check_signal_shape("f", view.shape(), n, nu)?;
    let view = view
        .into_dimensionality::<Ix2>()
        .expect("the shape was checked");
    let lifted: Vec<f64> = view
        .columns()
        .into_iter()
        .flat_map(|c| c.to_vec())
        .collect();
    let limits = Limits::new(nu, amplitude, step)?;
    Ok(limits.first_violation(&lifted, n).map(|v| {
        (
            v.kind.name(),
            v.describe(names.as_deref().unwrap_or(&[]), fs),
        )
    }))
}

/// Register the functions of this file.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(check_limits, m)?)?;
    m.add_function(wrap_pyfunction!(limit_violation, m)?)?;
    m.add_function(wrap_pyfunction!(basis_update_limited, m)?)?;
    m.add_function(wrap_pyfunction!(norm_optimal_update_limited, m)?)?;
    Ok(())
}
