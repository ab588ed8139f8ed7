//! `milc._milc.evaluate_basis`, `check_terms`, `term_names`, `evaluate_constant`, `check_columns`,
//! `check_signal`: the term language of `milc-core` behind `milc.BasisBuilder`, `milc.Basis`
//! and the argument checks of the Python package.

use std::borrow::Cow;

use milc_core::terms::{BasisSpec, Scope, Term};
use milc_core::At;
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray3, PyReadonlyArray1, PyReadonlyArray3, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::convert::{check_ndim, contiguous};
use crate::error::Result;

pub type Column = (String, Vec<Option<String>>);

fn parse_all<'a>(items: impl Iterator<Item = &'a str>) -> Result<Vec<Term>> {
    Ok(items.map(Term::parse).collect::<milc_core::Result<_>>()?)
}

/// A basis spec from its rows, definitions `(name, term)` and columns `(name, one term or
/// None per row)`, every term parsed.
pub fn parse_spec(
    rows: Vec<String>,
    definitions: &[(String, String)],
    columns: &[Column],
) -> Result<BasisSpec> {
    Ok(BasisSpec {
        rows,
        definitions: definitions
            .iter()
            .map(|(k, t)| Ok((k.clone(), Term::parse(t)?)))
            .collect::<milc_core::Result<_>>()?,
        columns: columns
            .iter()
            .map(|(name, terms)| {
                let parsed = terms
                    .iter()
                    .map(|t| t.as_deref().map(Term::parse).transpose())
                    .collect::<milc_core::Result<_>>()?;
                Ok((name.clone(), parsed))
            })
            .collect::<milc_core::Result<_>>()?,
    })
}

/// Evaluate a basis spec on a reference: `derivs` (5, n, c) are the reference's derivatives
/// 0..4 at the (shifted) sample times, channel `k` named `channels[k]`; `signals` are extra
/// named signals (n,), `constants` named numbers; `definitions` derived signals in order;
/// `columns` `(name, one term or None per row)`. Returns the columns in lifted order
/// (nθ, nu, n).
#[pyfunction]
#[pyo3(signature = (derivs, channels, rows, definitions, columns, signals, constants))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate_basis<'py>(
    py: Python<'py>,
    derivs: PyReadonlyArray3<'_, f64>,
    channels: Vec<String>,
    rows: Vec<String>,
    definitions: Vec<(String, String)>,
    columns: Vec<Column>,
    signals: Vec<(String, PyReadonlyArray1<'_, f64>)>,
    constants: Vec<(String, f64)>,
) -> Result<Bound<'py, PyArray3<f64>>> {
    let view = derivs.as_array();
    let (five, n, c) = view.dim();
    if five != 5 || c != channels.len() {
        return Err(milc_core::CoreError::shape(
            "derivs",
            format!("(5, n, {})", channels.len()),
            format!("({five}, {n}, {c})"),
        )
        .into());
    }
    let d = match view.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(view.iter().copied().collect()),
    };
    let extra: Vec<(String, Vec<f64>)> = signals
        .into_iter()
        .map(|(k, v)| (k, v.as_array().to_vec()))
        .collect();
    let spec = parse_spec(rows, &definitions, &columns)?;
    let (k, nu) = (spec.columns.len(), spec.rows.len());
    let out = py.detach(|| -> milc_core::Result<Vec<f64>> {
        let mut scope = Scope::from_derivatives(&d, n, &channels)?;
        for (name, v) in extra {
            scope.add_signal(&name, v)?;
        }
        for (name, v) in constants {
            scope.add_constant(&name, v)?;
        }
        spec.evaluate(&mut scope)
    })?;
    Ok(Array3::from_shape_vec((k, nu, n), out)
        .expect("k·nu·n values")
        .into_pyarray(py))
}

/// Parse `terms` and check that every name they use is in `names` (None: parse only, any
/// name); returns the names each term uses.
#[pyfunction]
#[pyo3(signature = (terms, names=None))]
pub fn check_terms(terms: Vec<String>, names: Option<Vec<String>>) -> Result<Vec<Vec<String>>> {
    let parsed = parse_all(terms.iter().map(String::as_str))?;
    let mut scope = Scope::new(0);
    for nm in names.iter().flatten() {
        scope.add_constant(nm, 0.0)?;
    }
    let mut out = Vec::new();
    for t in &parsed {
        if names.is_some() {
            scope.check(t)?;
        }
        out.push(t.names());
    }
    Ok(out)
}

/// Parse `terms`; returns the names each uses (whether they exist is not checked).
#[pyfunction]
pub fn term_names(terms: Vec<String>) -> Result<Vec<Vec<String>>> {
    Ok(parse_all(terms.iter().map(String::as_str))?
        .iter()
        .map(Term::names)
        .collect())
}

/// The value of a constant expression over named `constants`.
#[pyfunction]
pub fn evaluate_constant(term: &str, constants: Vec<(String, f64)>) -> Result<f64> {
    let t = Term::parse(term)?;
    let mut scope = Scope::new(0);
    for (name, v) in constants {
        scope.add_constant(&name, v)?;
    }
    Ok(t.evaluate_scalar(&scope)?)
}

/// Check that basis columns in lifted order (nθ, nu, n) are finite; the error names the
/// column, channel and sample.
#[pyfunction]
pub fn check_columns(
    what: &str,
    lifted: PyReadonlyArray3<'_, f64>,
    names: Vec<String>,
) -> Result<()> {
    let view = lifted.as_array();
    let (_, nu, n) = view.dim();
    let data = match view.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(view.iter().copied().collect()),
    };
    Ok(milc_core::basis_ilc::check_columns(
        what, &data, n, nu, &names,
    )?)
}

/// Check that `x` is a finite signal of shape (n, c); `n = None` accepts any length.
#[pyfunction]
#[pyo3(signature = (what, x, n, c))]
pub fn check_signal(
    what: &str,
    x: PyReadonlyArrayDyn<'_, f64>,
    n: Option<usize>,
    c: usize,
) -> Result<()> {
    let view = x.as_array();
    let shape = view.shape();
    let n = match n {
        Some(n) => n,
        None => {
            check_ndim(what, shape, 2, &format!("(n, {c})"))?;
            shape[0]
        }
    };
    milc_core::error::check_signal_shape(what, shape, n, c)?;
    let data = contiguous(&view);
    Ok(milc_core::error::check_finite_rows(what, &data, c)?)
}

/// Check that an array is finite; the error names the first bad index (and, for a vector
/// with `names`, its name).
#[pyfunction]
#[pyo3(signature = (what, x, names=None))]
pub fn check_finite(
    what: &str,
    x: PyReadonlyArrayDyn<'_, f64>,
    names: Option<Vec<String>>,
) -> Result<()> {
    let view = x.as_array();
    let data = contiguous(&view);
    if let Some(names) = names {
        return Ok(milc_core::error::check_finite_vector(
            what,
            &data,
            Some(&names),
        )?);
    }
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(pos) => {
            // the row-major multi-index of the flat position
            let shape = view.shape();
            let mut idx = vec![0; shape.len()];
            let mut rest = pos;
            for (k, &d) in shape.iter().enumerate().rev() {
                idx[k] = rest % d.max(1);
                rest /= d.max(1);
            }
            Err(milc_core::CoreError::NonFinite {
                what: what.to_string(),
                at: match idx.len() {
                    0 => At::Value,
                    1 => At::Index {
                        index: idx[0],
                        name: None,
                    },
                    _ => At::Element(idx),
                },
                value: data[pos],
            }
            .into())
        }
    }
}

/// Register the functions of this file.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(evaluate_basis, m)?)?;
    m.add_function(wrap_pyfunction!(check_terms, m)?)?;
    m.add_function(wrap_pyfunction!(term_names, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_constant, m)?)?;
    m.add_function(wrap_pyfunction!(check_columns, m)?)?;
    m.add_function(wrap_pyfunction!(check_signal, m)?)?;
    m.add_function(wrap_pyfunction!(check_finite, m)?)?;
    m.add("FUNCTIONS", milc_core::terms::FUNCTIONS.to_vec())?;
    m.add("ORDERS", milc_core::terms::ORDERS.to_vec())?;
    Ok(())
}
