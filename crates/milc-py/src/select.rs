//! `milc._milc.select_basis` and its result `SelectionPath`: the forward–backward greedy
//! selection of `milc_core::select` behind `milc.select_basis`. Candidates cross as the lifted
//! (K, nu, n) arrays `milc.Basis` stores, f and e as (n, c) signals; inputs are copied, then
//! the GIL is released for the work.

use milc_core::select::{select, SelectionTrial, Settings};
use numpy::{PyReadonlyArray3, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::convert::{lifted_signal, weight};
use crate::error::Result;
use crate::ints::size_arg;
use crate::operator::PyBlockToeplitz;

type PyTrial<'py> = (
    PyReadonlyArray3<'py, f64>,
    PyReadonlyArrayDyn<'py, f64>,
    PyReadonlyArrayDyn<'py, f64>,
);

/// The path of a selection: per forward step the candidate added, those removed after it,
/// those that became dependent before it, the training and validation errors and cond(A);
/// the selected state (after `best` steps), its columns and θ, the baseline and the
/// unexcited candidates. Indices are candidate columns.
#[pyclass(name = "SelectionPath", module = "milc._milc", frozen, get_all)]
#[derive(Debug)]
pub struct PySelectionPath {
    added: Vec<usize>,
    removed: Vec<Vec<usize>>,
    dependent: Vec<Vec<usize>>,
    train_error: Vec<f64>,
    validation_error: Vec<f64>,
    cond: Vec<f64>,
    best: usize,
    selected: Vec<usize>,
    theta: Vec<f64>,
    baseline: f64,
    unexcited: Vec<usize>,
}

fn trials(
    what: &str,
    data: Vec<PyTrial<'_>>,
    k: &mut Option<usize>,
    nu: usize,
    ny: usize,
    n: usize,
) -> Result<Vec<SelectionTrial>> {
    let mut out = Vec::with_capacity(data.len());
    for (t, (psi, f, e)) in data.into_iter().enumerate() {
        let view = psi.as_array();
        let (kc, nuc, nc) = view.dim();
        let want = k.unwrap_or(kc);
        if (kc, nuc, nc) != (want, nu, n) {
            return Err(milc_core::CoreError::shape(
                &format!("{what}[{t}]: the candidates"),
                format!("(K, nu, n) = ({want}, {nu}, {n})"),
                format!("({kc}, {nuc}, {nc})"),
            )
            .into());
        }
        *k = Some(kc);
        let psi = match view.as_slice() {
            Some(s) => s.to_vec(),
            None => view.iter().copied().collect(),
        };
        out.push(SelectionTrial {
            psi,
            f: lifted_signal(&format!("{what}[{t}].f"), &f, n, nu)?,
            e: lifted_signal(&format!("{what}[{t}].e"), &e, n, ny)?,
        });
    }
    Ok(out)
}

/// `select_basis(op, names, train, validate, we, wf, max_terms, tol, patience, rtol)`: the
/// candidates' names, trials as (candidates (K, nu, n), f (n, nu), e (n, ny)); `max_terms`
/// None for K.
#[pyfunction]
#[pyo3(signature = (op, names, train, validate, we, wf, max_terms, tol, patience, rtol))]
#[allow(clippy::too_many_arguments)]
pub fn select_basis(
    py: Python<'_>,
    op: PyRef<'_, PyBlockToeplitz>,
    names: Vec<String>,
    train: Vec<PyTrial<'_>>,
    validate: Vec<PyTrial<'_>>,
    we: PyReadonlyArrayDyn<'_, f64>,
    wf: PyReadonlyArrayDyn<'_, f64>,
    max_terms: Option<&Bound<'_, PyAny>>,
    tol: f64,
    patience: &Bound<'_, PyAny>,
    rtol: f64,
) -> Result<PySelectionPath> {
    let j = &op.inner;
    let (ny, nu, n) = (j.ny(), j.nu(), j.n());
    let we = weight("We", &we, ny, n)?;
    let wf = weight("Wf", &wf, nu, n)?;
    let mut k = Some(names.len());
    let train = trials("train", train, &mut k, nu, ny, n)?;
    let validate = trials("validate", validate, &mut k, nu, ny, n)?;
    let k = names.len();
    let settings = Settings {
        max_terms: match max_terms {
            Some(m) => size_arg("max_terms", m, 1)?,
            None => k.max(1),
        },
        tol,
        patience: size_arg("patience", patience, 1)?,
        rtol,
    };
    let sel = py.detach(|| select(j, &names, &train, &validate, &we, &wf, &settings))?;
    let steps = &sel.steps;
    Ok(PySelectionPath {
        added: steps.iter().map(|s| s.added).collect(),
        removed: steps.iter().map(|s| s.removed.clone()).collect(),
        dependent: steps.iter().map(|s| s.dependent.clone()).collect(),
        train_error: steps.iter().map(|s| s.train_error).collect(),
        validation_error: steps.iter().map(|s| s.validation_error).collect(),
        cond: steps.iter().map(|s| s.cond).collect(),
        best: sel.best,
        selected: sel.selected,
        theta: sel.theta,
        baseline: sel.baseline,
        unexcited: sel.unexcited,
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySelectionPath>()?;
    m.add_function(wrap_pyfunction!(select_basis, m)?)
}
