//! `milc._milc.WireBonderCore`: the virtual wire bonder of `milc-plant` behind
//! `milc.wirebonder.WireBonder`, plus parameter helpers. Errors of `milc-plant` become
//! `ValueError`s (they name the parameter, argument, axis or sample). The GIL is released
//! around every simulation.

use milc_plant::{Coulomb, Fidelity, InputMode, Kind, Params, PlantError, Value, WireBonder};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyInt};

/// A plant error on its way to Python.
#[derive(Debug)]
pub struct PyPlantError(pub PlantError);

impl From<PlantError> for PyPlantError {
    fn from(e: PlantError) -> Self {
        PyPlantError(e)
    }
}

impl From<PyPlantError> for PyErr {
    fn from(e: PyPlantError) -> PyErr {
        PyValueError::new_err(e.0.to_string())
    }
}

type PlantResult<T> = Result<T, PyPlantError>;

fn value_to_py<'py>(py: Python<'py>, v: Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Float(x) => x.into_pyobject(py)?.into_any(),
        Value::Int(i) => i.into_pyobject(py)?.into_any(),
        Value::Bool(b) => PyBool::new(py, b).to_owned().into_any(),
    })
}

fn params_to_dict<'py>(py: Python<'py>, p: &Params) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for &(name, _, _) in Params::FIELDS {
        if let Some(v) = p.get(name) {
            d.set_item(name, value_to_py(py, v)?)?;
        }
    }
    Ok(d)
}

fn params_from_dict(d: &Bound<'_, PyDict>) -> PyResult<Params> {
    let mut p = Params::default();
    for (k, v) in d.iter() {
        let name: String = k.extract()?;
        let value = if v.is_instance_of::<PyBool>() {
            Value::Bool(v.extract()?)
        } else if v.is_instance_of::<PyInt>() {
            Value::Int(v.extract()?)
        } else {
            Value::Float(v.extract()?)
        };
        p.set(&name, value).map_err(PyPlantError)?;
    }
    p.validate().map_err(PyPlantError)?;
    Ok(p)
}

/// The default (AB383-like, illustrative) parameters as a dict.
#[pyfunction]
pub fn plant_default_params(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    params_to_dict(py, &Params::default())
}

/// `{name: (kind, doc)}` of every parameter; kind is "float", "int" or "bool".
#[pyfunction]
pub fn plant_param_docs(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    for &(name, kind, doc) in Params::FIELDS {
        let k = match kind {
            Kind::Float => "float",
            Kind::Int => "int",
            Kind::Bool => "bool",
        };
        d.set_item(name, (k, doc))?;
    }
    Ok(d)
}

/// Parameters from TOML text on top of `base` (unknown names rejected), as a dict.
#[pyfunction]
pub fn plant_params_from_toml<'py>(
    py: Python<'py>,
    text: &str,
    base: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyDict>> {
    let p = params_from_dict(base)?
        .override_toml(text)
        .map_err(PyPlantError)?;
    params_to_dict(py, &p)
}

/// Core of `milc.wirebonder.WireBonder`. Signals are float64 arrays of shape (n, 3).
#[pyclass(name = "WireBonderCore", module = "milc._milc", frozen)]
#[derive(Debug)]
pub struct PyWireBonder {
    inner: WireBonder,
}

#[pymethods]
impl PyWireBonder {
    #[new]
    #[pyo3(signature = (params, fidelity="rigid", input="force", seed=0))]
    fn new(params: &Bound<'_, PyDict>, fidelity: &str, input: &str, seed: u64) -> PyResult<Self> {
        let p = params_from_dict(params)?;
        let fid = Fidelity::parse(fidelity).ok_or_else(|| {
            PyValueError::new_err(format!(
                "fidelity: expected 'rigid' or 'realistic', got {fidelity:?}"
            ))
        })?;
        let inp = InputMode::parse(input).ok_or_else(|| {
            PyValueError::new_err(format!(
                "input: expected 'force' or 'current', got {input:?}"
            ))
        })?;
        let inner = WireBonder::new(p, fid, inp, seed).map_err(PyPlantError)?;
        Ok(PyWireBonder { inner })
    }

    #[getter]
    fn fs(&self) -> f64 {
        self.inner.fs()
    }
    /// Input delay in samples actually simulated.
    #[getter]
    fn delay(&self) -> f64 {
        self.inner.delay()
    }
    /// Saturation limits of u, in input units.
    #[getter]
    fn saturation(&self) -> [f64; 3] {
        self.inner.saturation()
    }

    fn equilibrium_z(&self) -> f64 {
        self.inner.equilibrium_z()
    }

    /// One closed-loop trial: returns (y, e, u), each (n, 3).
    #[allow(clippy::type_complexity)]
    fn run<'py>(
        &self,
        py: Python<'py>,
        r: PyReadonlyArray2<'_, f64>,
        f: PyReadonlyArray2<'_, f64>,
        trial: u64,
    ) -> PlantResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        let r: Vec<f64> = r.as_array().iter().copied().collect();
        let f: Vec<f64> = f.as_array().iter().copied().collect();
        let n = r.len() / 3;
        let t = py.detach(|| self.inner.run(&r, &f, trial))?;
        let shape = |v: Vec<f64>| Array2::from_shape_vec((n, 3), v).expect("n × 3");
        Ok((
            shape(t.y).into_pyarray(py),
            shape(t.e).into_pyarray(py),
            shape(t.u).into_pyarray(py),
        ))
    }

    /// Open loop from x0 = [x, y, γ, ẋ, ẏ, γ̇]: outputs at t = k·Ts, shape (n + 1, 3).
    fn simulate_open_loop<'py>(
        &self,
        py: Python<'py>,
        u: PyReadonlyArray2<'_, f64>,
        x0: PyReadonlyArray1<'_, f64>,
    ) -> PlantResult<Bound<'py, PyArray2<f64>>> {
        let u: Vec<f64> = u.as_array().iter().copied().collect();
        let x: Vec<f64> = x0.as_array().iter().copied().collect();
        let mut x0 = [0.0; 6];
        if x.len() != 6 {
            return Err(PlantError::InvalidArgument {
                name: "x0".into(),
                message: format!("expected 6 values, got {}", x.len()),
            }
            .into());
        }
        x0.copy_from_slice(&x);
        let n = u.len() / 3;
        let y = py.detach(|| self.inner.simulate_open_loop(&u, x0))?;
        Ok(Array2::from_shape_vec((n + 1, 3), y)
            .expect("(n+1) × 3")
            .into_pyarray(py))
    }

    /// Markov parameters (3, 3, n) of J0 = S·G linearised at rest at `position` [x, y, z],
    /// Coulomb friction as `coulomb` ("sliding" or "rest") says.
    fn process_sensitivity<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        position: [f64; 3],
        coulomb: &str,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let pos = nalgebra::Vector3::from(position);
        let c = coulomb_arg(coulomb)?;
        let h = py
            .detach(|| self.inner.process_sensitivity(n, &pos, c))
            .map_err(PyPlantError)?;
        Ok(Array3::from_shape_vec((3, 3, n), h)
            .expect("3 × 3 × n")
            .into_pyarray(py))
    }

    /// Spectral radius of the linearised sampled loop at rest at `position`, Coulomb friction
    /// as `coulomb` says.
    fn spectral_radius(&self, py: Python<'_>, position: [f64; 3], coulomb: &str) -> PyResult<f64> {
        let pos = nalgebra::Vector3::from(position);
        let c = coulomb_arg(coulomb)?;
        Ok(py.detach(|| self.inner.spectral_radius(&pos, c)))
    }
}

fn coulomb_arg(s: &str) -> PyResult<Coulomb> {
    Coulomb::parse(s).ok_or_else(|| {
        PyValueError::new_err(format!("coulomb: expected 'sliding' or 'rest', got {s:?}"))
    })
}

/// Register the plant's classes and functions in `milc._milc`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyWireBonder>()?;
    m.add_function(wrap_pyfunction!(plant_default_params, m)?)?;
    m.add_function(wrap_pyfunction!(plant_param_docs, m)?)?;
    m.add_function(wrap_pyfunction!(plant_params_from_toml, m)?)?;
    Ok(())
}
