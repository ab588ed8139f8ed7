//! The one place where errors of the Rust crates become Python exceptions.
//!
//! The exception classes are defined once, in Python (`milc._errors`; every one a
//! `milc.MilcError` that keeps its built-in base); this mapping raises them with the fields of
//! the crates' errors as attributes (`argument`, `channel`, `sample`, and per class below):
//!
//! | Rust | Python |
//! |---|---|
//! | `CoreError::Shape` | `milc.ShapeError` (a `ValueError`) |
//! | `CoreError::{NonFinite, Overflow}` | `milc.NonFiniteError` (a `ValueError`), `.value` |
//! | `CoreError::InvalidArgument` | `milc.InvalidArgumentError` (a `ValueError`) |
//! | `CoreError::TooLarge` | `milc.MemoryBudgetError` (a `MemoryError`), `.bytes` |
//! | `CoreError::Singular` | `milc.ExcitationError` (a `numpy.linalg.LinAlgError`), `.groups` |
//! | `PlantError::{InvalidParameter, InvalidArgument, Toml}` | `milc.InvalidArgumentError` |
//! | `PlantError::{UnstableLoop, Diverged, LoopDiverged}` | `milc.SimulationError` (a `RuntimeError`); `.channel` is the axis, `.sample` the sample |
//!
//! Messages are the crates' own (`Display`); nothing here rewords them. `.groups` of an
//! `ExcitationError` holds the column names of each group when the caller knows them.

use milc_core::CoreError;
use milc_plant::error::AXES;
use milc_plant::PlantError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

pyo3::import_exception!(milc._errors, ShapeError);
pyo3::import_exception!(milc._errors, NonFiniteError);
pyo3::import_exception!(milc._errors, InvalidArgumentError);
pyo3::import_exception!(milc._errors, MemoryBudgetError);
pyo3::import_exception!(milc._errors, ExcitationError);
pyo3::import_exception!(milc._errors, SimulationError);
pyo3::import_exception!(milc._errors, ExcitationWarning);

/// An error of one of the crates on its way to Python.
#[derive(Debug)]
pub enum Error {
    /// From `milc-core`, with the column names of the problem when known (boxed: the error
    /// path stays off the size of every `Result`).
    Core(Box<CoreError>, Option<Vec<String>>),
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
        Error::Core(Box::new(e), None)
    }
}

impl From<PlantError> for Error {
    fn from(e: PlantError) -> Self {
        match e {
            PlantError::Core(c) => Error::Core(Box::new(c), None),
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

/// The attributes of a Python exception, from an error's fields.
#[derive(Default)]
struct Fields<'a> {
    argument: Option<&'a str>,
    channel: Option<usize>,
    sample: Option<usize>,
}

impl<'a> Fields<'a> {
    fn of(e: &'a CoreError) -> Self {
        let at = e.at();
        Fields {
            argument: e.argument(),
            channel: at.and_then(|a| a.channel()),
            sample: at.and_then(|a| a.sample()),
        }
    }

    fn axis(axis: &str, sample: Option<usize>) -> Self {
        Fields {
            channel: AXES.iter().position(|&a| a == axis),
            sample,
            ..Fields::default()
        }
    }
}

/// `ty(message, argument=…, channel=…, sample=…, **extra)` as a raised exception.
fn raise<T: pyo3::PyTypeInfo>(
    message: String,
    fields: Fields<'_>,
    extra: impl FnOnce(&Bound<'_, PyDict>) -> PyResult<()>,
) -> PyErr {
    Python::attach(|py| {
        let made = (|| {
            let kwargs = PyDict::new(py);
            kwargs.set_item("argument", fields.argument)?;
            kwargs.set_item("channel", fields.channel)?;
            kwargs.set_item("sample", fields.sample)?;
            extra(&kwargs)?;
            py.get_type::<T>().call((message,), Some(&kwargs))
        })();
        match made {
            Ok(value) => PyErr::from_value(value),
            Err(e) => e,
        }
    })
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e {
            Error::Core(e, names) => {
                let message = e.to_string();
                let fields = Fields::of(&e);
                match e.as_ref() {
                    CoreError::Shape { .. } => raise::<ShapeError>(message, fields, |_| Ok(())),
                    CoreError::NonFinite { value, .. } | CoreError::Overflow { value, .. } => {
                        raise::<NonFiniteError>(message, fields, |k| k.set_item("value", value))
                    }
                    CoreError::InvalidArgument { .. } => {
                        raise::<InvalidArgumentError>(message, fields, |_| Ok(()))
                    }
                    CoreError::TooLarge { bytes, .. } => {
                        raise::<MemoryBudgetError>(message, fields, |k| k.set_item("bytes", bytes))
                    }
                    CoreError::Singular { groups, .. } => {
                        raise::<ExcitationError>(message, fields, |k| match &names {
                            Some(names) => {
                                let named: Vec<Vec<String>> = groups
                                    .iter()
                                    .map(|g| {
                                        g.iter()
                                            .map(|&i| {
                                                names.get(i).cloned().unwrap_or(i.to_string())
                                            })
                                            .collect()
                                    })
                                    .collect();
                                k.set_item("groups", named)
                            }
                            None => k.set_item("groups", groups),
                        })
                    }
                }
            }
            Error::Plant(e) => {
                let message = e.to_string();
                match &e {
                    PlantError::UnstableLoop { axis, .. } => {
                        raise::<SimulationError>(message, Fields::axis(axis, None), |_| Ok(()))
                    }
                    PlantError::Diverged { axis, sample, .. } => {
                        raise::<SimulationError>(message, Fields::axis(axis, Some(*sample)), |_| {
                            Ok(())
                        })
                    }
                    PlantError::LoopDiverged { sample, .. } => {
                        let fields = Fields {
                            sample: Some(*sample),
                            ..Fields::default()
                        };
                        raise::<SimulationError>(message, fields, |_| Ok(()))
                    }
                    PlantError::InvalidParameter { name, .. }
                    | PlantError::InvalidArgument { name, .. } => {
                        let fields = Fields {
                            argument: Some(name),
                            ..Fields::default()
                        };
                        raise::<InvalidArgumentError>(message, fields, |_| Ok(()))
                    }
                    PlantError::Toml { .. } => {
                        raise::<InvalidArgumentError>(message, Fields::default(), |_| Ok(()))
                    }
                    PlantError::Core(c) => PyErr::from(Error::from(c.clone())),
                }
            }
            Error::Py(e) => e,
        }
    }
}

/// `Result` of bridge functions.
pub type Result<T> = std::result::Result<T, Error>;

/// Add the exception types the Python layer takes from this module (the same classes as
/// `milc.ExcitationError`, …).
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ExcitationError", py.get_type::<ExcitationError>())?;
    m.add("SimulationError", py.get_type::<SimulationError>())?;
    m.add("ExcitationWarning", py.get_type::<ExcitationWarning>())?;
    Ok(())
}
