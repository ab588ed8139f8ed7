//! `milc._milc.basis_update_limited` and `norm_optimal_update_limited`: the constrained
//! updates of `milc.ConstrainedBasisILC` and `milc.ConstrainedNormOptimalILC`. The
//! unconstrained update comes in (computed by the learner), the limits are per channel
//! (`inf`: none); inputs are copied, then the GIL is released for the QP.

use std::sync::Arc;

use milc_core::constrained::{constrained_update, Constrained, Limits};
use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArrayDyn,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::convert::{lifted_signal, signal_array};
use crate::error::{Error, Result};
use crate::ilc::{PyBasisProblem, PyNormOptimalIlc};

/// (x, amplitude multipliers (n, nu), rate multipliers (n, nu), active limits, method,
/// iterations).
type Answer<'py, X> = (
    Bound<'py, X>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    usize,
    &'static str,
    u32,
);

fn multipliers<'py>(
    py: Python<'py>,
    c: &Constrained,
    n: usize,
    nu: usize,
) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>) {
    (
        signal_array(py, c.amplitude_multipliers.clone(), n, nu),
        signal_array(py, c.rate_multipliers.clone(), n, nu),
    )
}

/// θ_{j+1} of basis ILC under the limits on f_{j+1} = Ψ_next θ_{j+1}: `theta_star` the
/// unconstrained update, `psi` the next basis lifted (nu·n, nθ).
#[pyfunction]
pub fn basis_update_limited<'py>(
    py: Python<'py>,
    problem: PyRef<'_, PyBasisProblem>,
    theta_star: PyReadonlyArray1<'_, f64>,
    psi: PyReadonlyArray2<'_, f64>,
    amplitude: Vec<f64>,
    rate: Vec<f64>,
) -> Result<Answer<'py, PyArray1<f64>>> {
    let inner = &problem.inner;
    let (n, nu, k) = (inner.n(), inner.nu(), inner.ntheta());
    if psi.shape() != [nu * n, k] {
        return Err(Error::from(milc_core::CoreError::InvalidArgument(format!(
            "basis_next: expected a lifted basis of shape ({}, {k}), got {:?}",
            nu * n,
            psi.shape()
        ))));
    }
    let psi = psi.as_array().iter().copied().collect::<Vec<f64>>();
    let x_star = theta_star.as_array().to_vec();
    let limits = Limits::new(nu, amplitude, rate)?;
    let a = inner.a(); // row-major = column-major (symmetric)
    let a = Arc::new(a);
    let out = py.detach(|| constrained_update(|| Ok(a), &x_star, Some(&psi), n, &limits))?;
    let (am, rm) = multipliers(py, &out, n, nu);
    Ok((
        out.x.clone().into_pyarray(py),
        am,
        rm,
        out.active,
        out.method,
        out.iterations,
    ))
}

/// f_{j+1} of norm-optimal ILC under the limits: `f_star` (n, nu) the unconstrained update.
#[pyfunction]
pub fn norm_optimal_update_limited<'py>(
    py: Python<'py>,
    ilc: PyRef<'_, PyNormOptimalIlc>,
    f_star: PyReadonlyArrayDyn<'_, f64>,
    amplitude: Vec<f64>,
    rate: Vec<f64>,
) -> Result<Answer<'py, PyArray2<f64>>> {
    let inner = &ilc.inner;
    let op = inner.operator();
    let (n, nu) = (op.n(), op.nu());
    let x_star = lifted_signal("f", &f_star, n, nu)?;
    let limits = Limits::new(nu, amplitude, rate)?;
    let out = py.detach(|| -> milc_core::Result<Constrained> {
        constrained_update(|| inner.dense_k_shared(), &x_star, None, n, &limits)
    })?;
    // the multipliers of the cost with the given weights (K was computed with weights / ω)
    let omega = inner.weight_scale();
    let mut out = out;
    for v in out
        .amplitude_multipliers
        .iter_mut()
        .chain(out.rate_multipliers.iter_mut())
    {
        *v *= omega;
    }
    let (am, rm) = multipliers(py, &out, n, nu);
    let x = Array2::from_shape_vec((nu, n), out.x.clone())
        .expect("nu·n values")
        .reversed_axes()
        .into_pyarray(py);
    Ok((x, am, rm, out.active, out.method, out.iterations))
}

/// Register the functions of this file.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(basis_update_limited, m)?)?;
    m.add_function(wrap_pyfunction!(norm_optimal_update_limited, m)?)?;
    Ok(())
}
