//! The one place where errors of the Rust crates become Python exceptions.
//!
//! | Rust | Python |
//! |---|---|
//! | `CoreError::{Shape, NonFinite, InvalidArgument}` | `ValueError` |
//! | `CoreError::TooLarge` | `MemoryError` |
//! | `CoreError::Singular` | `milc.ExcitationError` (a `numpy.linalg.LinAlgError`), `.groups` |
//! | `PlantError::{InvalidParameter, InvalidArgument, Toml}` | `ValueError` |
//! | `PlantError::{UnstableLoop, Diverged, LoopDiverged}` | `milc.SimulationError` (a `RuntimeError`) |
//!
//! Messages are the crates' own (`Display`); nothing here rewords them. `.groups` of an
//! `ExcitationError` holds the column names of each group when the caller knows them.

use milc_core::CoreError;
use milc_plant::PlantError;
use pyo3::exceptions::{PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

pyo3::import_exception!(numpy.linalg, LinAlgError);

pyo3::create_exception!(
    milc,
    ExcitationError,
    LinAlgError,
    "The learning problem is singular: the task does not excite every basis column.\n\n\
     Raised when A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ (V.1) is (numerically) singular: a basis column \
     that is identically zero on the task, or nearly dependent columns (with Wf = 0), or when \
     JᵀWeJ + Wf + WΔf (II.6) is not positive definite. ``groups`` lists the groups of columns \
     concerned, by name where the names are known, else by index; the message says which \
     remedy applies to which group."
);

pyo3::create_exception!(
    milc,
    ExcitationWarning,
    pyo3::exceptions::PyUserWarning,
    "A basis ILC update keeps directions of θ the trial does not excite (unexcited=\"freeze\"):\n\n\
     columns identically zero on the task, or combinations of nearly dependent columns. The \
     message names them and says which is which."
);

pyo3::create_exception!(
    milc,
    SimulationError,
    PyRuntimeError,
    "A simulation cannot run or did not finish: the closed loop is unstable, or a trial \
     diverged (the message names the axis and the sample)."
);

/// An error of one of the crates on its way to Python.
#[derive(Debug)]
pub enum Error {
    /// From `milc-core`, with the column names of the problem when known.
    Core(CoreError, Option<Vec<String>>),
    /// From `milc-plant`.
    Plant(PlantError),
    /// Already a Python exception (e.g. a failed conversion).
    Py(PyErr),
}

impl From<PyErr> for Error {
    fn from(e: PyErr) -> Self {
        Error::Py(e)
    }
}

impl From<CoreError> for Error {
    fn from(e: CoreError) -> Self {
        Error::Core(e, None)
    }
}

impl From<PlantError> for Error {
    fn from(e: PlantError) -> Self {
        match e {
            PlantError::Core(c) => Error::Core(c, None),
            other => Error::Plant(other),
        }
    }
}

impl Error {
    /// Attach the names of the columns a `Singular` error's groups index into.
    pub fn with_names(self, names: &[String]) -> Self {
        match self {
            Error::Core(e, _) => Error::Core(e, Some(names.to_vec())),
            other => other,
        }
    }
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e {
            Error::Core(CoreError::Singular { message, groups }, names) => Python::attach(|py| {
                let err = ExcitationError::new_err(message);
                let value = err.value(py);
                let set = match names {
                    Some(names) => {
                        let named: Vec<Vec<String>> = groups
                            .iter()
                            .map(|g| {
                                g.iter()
                                    .map(|&k| names.get(k).cloned().unwrap_or(k.to_string()))
                                    .collect()
                            })
                            .collect();
                        value.setattr("groups", named)
                    }
                    None => value.setattr("groups", groups),
                };
                match set {
                    Ok(()) => err,
                    Err(e) => e,
                }
            }),
            Error::Core(e @ CoreError::TooLarge { .. }, _) => PyMemoryError::new_err(e.to_string()),
            Error::Core(e, _) => PyValueError::new_err(e.to_string()),
            Error::Plant(
                e @ (PlantError::UnstableLoop { .. }
                | PlantError::Diverged { .. }
                | PlantError::LoopDiverged { .. }),
            ) => SimulationError::new_err(e.to_string()),
            Error::Plant(e) => PyValueError::new_err(e.to_string()),
            Error::Py(e) => e,
        }
    }
}

/// `Result` of bridge functions.
pub type Result<T> = std::result::Result<T, Error>;

/// Register the exception types in the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let exc = py.get_type::<ExcitationError>();
    exc.setattr("groups", pyo3::types::PyTuple::empty(py))?;
    m.add("ExcitationError", exc)?;
    m.add("SimulationError", py.get_type::<SimulationError>())?;
    m.add("ExcitationWarning", py.get_type::<ExcitationWarning>())?;
    Ok(())
}
