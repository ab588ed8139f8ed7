//! `CoreError` → Python exception, through a newtype (orphan rule).

use milc_core::CoreError;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// A core error on its way to Python.
#[derive(Debug)]
pub struct PyCoreError(pub CoreError);

impl From<CoreError> for PyCoreError {
    fn from(e: CoreError) -> Self {
        PyCoreError(e)
    }
}

impl From<PyCoreError> for PyErr {
    fn from(e: PyCoreError) -> PyErr {
        match e.0 {
            CoreError::Singular { message, groups } => Python::attach(|py| {
                // milc.ExcitationError is a Python subclass of numpy.linalg.LinAlgError.
                let made = py
                    .import("milc._errors")
                    .and_then(|m| m.getattr("ExcitationError"))
                    .and_then(|cls| cls.call1((message.clone(), groups)));
                match made {
                    Ok(exc) => PyErr::from_value(exc),
                    Err(err) => err,
                }
            }),
            other => PyValueError::new_err(other.to_string()),
        }
    }
}

/// `Result` of bridge functions.
pub type PyCoreResult<T> = Result<T, PyCoreError>;
