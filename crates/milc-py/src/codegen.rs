//! `milc._milc.generate_code`: a basis spec and θ as real-time C99 or `no_std` Rust
//! (`milc_core::codegen`) behind `milc.export`.

use milc_core::codegen::{generate, Denominator, Export, Lang, NLAG};
use milc_core::CoreError;
use pyo3::prelude::*;

use crate::error::Result;
use crate::terms::{parse_spec, Column};

/// A rational basis' denominator: θ_a names, what each multiplies, per row the constant
/// coefficients, per θ_a and row its coefficients (lags −2 … 2).
type DenominatorArgs = (Vec<String>, Vec<String>, Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>);

fn lags(what: &str, v: Vec<f64>) -> milc_core::Result<[f64; NLAG]> {
    let n = v.len();
    v.try_into()
        .map_err(|_| CoreError::shape(what, format!("({NLAG},) (lags -2 … 2)"), format!("({n},)")))
}

/// `generate_code(lang, prefix, rows, channels, definitions, columns, constants, shift, theta,
/// units, spec_hash, denominator)`: the generated files as `(name, text)`; nothing is written.
#[pyfunction]
#[pyo3(signature = (lang, prefix, rows, channels, definitions, columns, constants, shift, theta,
                    units, spec_hash, denominator=None))]
#[allow(clippy::too_many_arguments)]
pub fn generate_code(
    lang: &str,
    prefix: &str,
    rows: Vec<String>,
    channels: Vec<String>,
    definitions: Vec<(String, String)>,
    columns: Vec<Column>,
    constants: Vec<(String, f64)>,
    shift: f64,
    theta: Vec<f64>,
    units: Vec<String>,
    spec_hash: &str,
    denominator: Option<DenominatorArgs>,
) -> Result<Vec<(String, String)>> {
    let lang = Lang::parse(lang)?;
    let basis = parse_spec(rows, &definitions, &columns)?;
    let den = match denominator {
        None => None,
        Some((names, described, base, cols)) => Some(Denominator {
            names,
            described,
            base: base
                .into_iter()
                .map(|v| lags("denominator base", v))
                .collect::<milc_core::Result<_>>()?,
            columns: cols
                .into_iter()
                .map(|col| {
                    col.into_iter()
                        .map(|v| lags("denominator column", v))
                        .collect()
                })
                .collect::<milc_core::Result<_>>()?,
        }),
    };
    let e = Export {
        basis: &basis,
        channels: &channels,
        constants: &constants,
        shift,
        theta: &theta,
        units: &units,
        spec_hash,
        denominator: den.as_ref(),
    };
    Ok(generate(&e, lang, prefix)?
        .into_iter()
        .map(|f| (f.name, f.text))
        .collect())
}

/// Register the functions of this file.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(generate_code, m)?)?;
    m.add("LANGS", Lang::NAMES.to_vec())?;
    Ok(())
}
