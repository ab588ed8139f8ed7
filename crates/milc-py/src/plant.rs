//! `milc._milc.Params` and `milc._milc.WireBonderCore`: the virtual wire bonder of
//! `milc-plant` behind `milc.wirebonder`. `Params` is generated from the plant's parameter
//! table (`milc_plant::for_each_param!`): names, kinds, defaults, docs and range checks are
//! the plant's. The GIL is released around every simulation.

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::path::PathBuf;

use milc_plant::{Coulomb, Fidelity, InputMode, Kind, Params, Value, WireBonder};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArrayDyn};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyTuple, PyType};

use crate::convert::contiguous;
use crate::error::Result;
use crate::ints::int_arg;

fn value_to_py<'py>(py: Python<'py>, v: Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Float(x) => x.into_pyobject(py)?.into_any(),
        Value::Int(i) => i.into_pyobject(py)?.into_any(),
        Value::Bool(b) => PyBool::new(py, b).to_owned().into_any(),
    })
}

/// A Python value for parameter `name`: bools (Python's or NumPy's), integers, numbers.
fn py_to_value(name: &str, v: &Bound<'_, PyAny>) -> PyResult<Value> {
    let ty = v.get_type();
    let tname = ty.name()?.to_string();
    let numpy_bool =
        (tname == "bool_" || tname == "bool") && ty.module()?.to_string().starts_with("numpy");
    if v.is_instance_of::<PyBool>() || numpy_bool {
        return Ok(Value::Bool(v.is_truthy()?));
    }
    if v.is_instance_of::<PyInt>() || (!v.is_instance_of::<PyFloat>() && v.hasattr("__index__")?) {
        if let Ok(i) = v.call_method0("__index__")?.extract::<i64>() {
            return Ok(Value::Int(i));
        }
        return Ok(Value::Float(v.extract::<f64>()?));
    }
    if v.is_instance_of::<PyFloat>() || v.hasattr("__float__")? {
        return Ok(Value::Float(v.extract::<f64>()?));
    }
    Err(PyTypeError::new_err(format!(
        "parameter {name}: expected a number or a bool, got {tname} {}",
        v.repr()?
    )))
}

fn apply_kwargs(mut p: Params, kwargs: Option<&Bound<'_, PyDict>>) -> Result<Params> {
    if let Some(kw) = kwargs {
        for (k, v) in kw.iter() {
            let name: String = k.extract()?;
            let value = py_to_value(&name, &v)?;
            p.set(&name, value)?;
        }
    }
    p.validate()?;
    Ok(p)
}

fn kind_name(k: Kind) -> &'static str {
    match k {
        Kind::Float => "float",
        Kind::Int => "int",
        Kind::Bool => "bool",
    }
}

macro_rules! py_params {
    ($( #[doc = $doc:literal] $name:ident : $ty:ty = $default:expr ),* $(,)?) => {
        /// Every parameter of the virtual wire bonder (SI units), immutable.
        ///
        /// ``Params()`` are the defaults :data:`milc.wirebonder.AB383_LIKE`: *illustrative*
        /// values of an AB383-like bonder, physically consistent but not the real machine's
        /// (those are confidential). ``Params(m1=2.0, flexible_on=False)`` overrides some.
        /// The rigid model (A.1) uses the masses ``m1, m2, m3``, the rocker geometry
        /// ``b32y, b32z``, the inertia ``i3xx``, the pivot stiffness ``k_gamma``, the lever
        /// ``a`` and the tip distance ``l``; motor constants ``kx, ky, kz`` enter in current
        /// mode (V.2). The ``*_on`` switches act only in the realistic fidelity.
        ///
        /// Change values with :meth:`replace` (unknown names are rejected), load them from
        /// TOML with :meth:`from_toml`; every range is checked on construction (``ValueError``
        /// naming the parameter). :meth:`fields` lists names, kinds, defaults and docs.
        ///
        /// Parameters
        /// ----------
        /// **kwargs
        ///     Values by parameter name (the attributes; :meth:`fields` lists them), the
        ///     others the defaults.
        ///
        /// Raises
        /// ------
        /// ValueError
        ///     An unknown name or an impossible value (naming the parameter).
        ///
        /// Examples
        /// --------
        /// >>> from milc.wirebonder import Params
        /// >>> p = Params(m1=2.0, flexible_on=False)
        /// >>> p.m1, p.flexible_on, p == Params()
        /// (2.0, False, False)
        #[pyclass(name = "Params", module = "milc.wirebonder", frozen, skip_from_py_object)]
        #[derive(Debug, Clone)]
        pub struct PyParams {
            pub inner: Params,
        }

        #[pymethods]
        impl PyParams {
            $(
                #[doc = $doc]
                #[getter]
                fn $name(&self) -> $ty {
                    self.inner.$name
                }
            )*

            #[new]
            #[pyo3(signature = (**kwargs))]
            fn new(kwargs: Option<&Bound<'_, PyDict>>) -> Result<Self> {
                Ok(PyParams { inner: apply_kwargs(Params::default(), kwargs)? })
            }

            /// A copy with ``changes`` applied.
            ///
            /// Parameters
            /// ----------
            /// **changes
            ///     New values by parameter name.
            ///
            /// Returns
            /// -------
            /// Params
            ///
            /// Raises
            /// ------
            /// ValueError
            ///     An unknown name or an impossible value (naming the parameter).
            ///
            /// Examples
            /// --------
            /// >>> from milc.wirebonder import Params
            /// >>> Params().replace(m1=2.0).m1
            /// 2.0
            #[pyo3(signature = (**changes))]
            fn replace(&self, changes: Option<&Bound<'_, PyDict>>) -> Result<Self> {
                Ok(PyParams { inner: apply_kwargs(self.inner.clone(), changes)? })
            }

            /// All parameters as a plain dict, in declaration order.
            ///
            /// Returns
            /// -------
            /// dict
            ///     Name → value (float, int or bool), SI units.
            ///
            /// Examples
            /// --------
            /// >>> from milc.wirebonder import Params
            /// >>> d = Params().as_dict()
            /// >>> list(d)[:4], d["m1"]
            /// (['fs', 'm1', 'm2', 'm3'], 1.2)
            fn as_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
                let d = PyDict::new(py);
                for &(name, _, _) in Params::FIELDS {
                    if let Some(v) = self.inner.get(name) {
                        d.set_item(name, value_to_py(py, v)?)?;
                    }
                }
                Ok(d)
            }

            /// Parameters from a TOML file of ``name = value`` lines on top of ``base``.
            ///
            /// Parameters
            /// ----------
            /// path : str or path
            ///     The TOML file.
            /// base : Params, optional
            ///     The values of the names the file does not set (default
            ///     :data:`milc.wirebonder.AB383_LIKE`).
            ///
            /// Returns
            /// -------
            /// Params
            ///
            /// Raises
            /// ------
            /// ValueError
            ///     A file that does not parse, an unknown name or an impossible value (the
            ///     message names the file and the parameter).
            /// OSError
            ///     The file cannot be read.
            ///
            /// Examples
            /// --------
            /// >>> import pathlib, tempfile
            /// >>> from milc.wirebonder import Params
            /// >>> path = pathlib.Path(tempfile.mkdtemp()) / "bonder.toml"
            /// >>> _ = path.write_text("m1 = 2.0\n")
            /// >>> Params.from_toml(path).m1
            /// 2.0
            #[staticmethod]
            #[pyo3(signature = (path, base=None))]
            fn from_toml(path: PathBuf, base: Option<PyRef<'_, Self>>) -> Result<Self> {
                let base = base.map_or_else(Params::default, |b| b.inner.clone());
                Ok(PyParams { inner: base.override_toml_file(&path)? })
            }

            /// The parameters as TOML text (read back by :meth:`from_toml`).
            ///
            /// Returns
            /// -------
            /// str
            ///     One ``name = value`` line per parameter.
            ///
            /// Examples
            /// --------
            /// >>> from milc.wirebonder import Params
            /// >>> Params().to_toml().splitlines()[:2]
            /// ['fs = 10000.0', 'm1 = 1.2']
            fn to_toml(&self) -> String {
                self.inner.to_toml_string()
            }

            /// ``(name, kind, default, doc)`` of every parameter; kind is ``"float"``,
            /// ``"int"`` or ``"bool"``.
            ///
            /// Returns
            /// -------
            /// list of tuple
            ///     In declaration order.
            ///
            /// Examples
            /// --------
            /// >>> from milc.wirebonder import Params
            /// >>> Params.fields()[0]
            /// ('fs', 'float', 10000.0, 'Sample rate of the feedback loop in Hz.')
            #[classmethod]
            fn fields<'py>(cls: &Bound<'py, PyType>) -> PyResult<Vec<Bound<'py, PyTuple>>> {
                let py = cls.py();
                let d = Params::default();
                Params::FIELDS
                    .iter()
                    .map(|&(name, kind, doc)| {
                        let v = value_to_py(py, d.get(name).expect("a known field"))?;
                        (name, kind_name(kind), v, doc).into_pyobject(py)
                    })
                    .collect()
            }

            fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
                other
                    .cast::<PyParams>()
                    .is_ok_and(|o| o.get().inner == self.inner)
            }

            fn __hash__(&self) -> u64 {
                let mut h = DefaultHasher::new();
                for &(name, _, _) in Params::FIELDS {
                    match self.inner.get(name) {
                        Some(Value::Float(x)) => (x + 0.0).to_bits().hash(&mut h),
                        Some(Value::Int(i)) => i.hash(&mut h),
                        Some(Value::Bool(b)) => b.hash(&mut h),
                        None => {}
                    }
                }
                h.finish()
            }

            fn __getnewargs_ex__<'py>(
                &self,
                py: Python<'py>,
            ) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
                Ok((PyTuple::empty(py), self.as_dict(py)?))
            }

            fn __repr__(&self) -> String {
                let d = Params::default();
                let changed: Vec<String> = Params::FIELDS
                    .iter()
                    .filter_map(|&(name, _, _)| {
                        let v = self.inner.get(name)?;
                        (Some(v) != d.get(name)).then(|| match v {
                            Value::Float(x) => format!("{name}={x:?}"),
                            Value::Int(i) => format!("{name}={i}"),
                            Value::Bool(b) => {
                                format!("{name}={}", if b { "True" } else { "False" })
                            }
                        })
                    })
                    .collect();
                format!("Params({})", changed.join(", "))
            }
        }
    };
}

milc_plant::for_each_param!(py_params);

/// Positions `(n, 3)` (time along axis 0) copied row-major, checked by the core.
fn rows3(what: &str, x: &PyReadonlyArrayDyn<'_, f64>) -> Result<Vec<f64>> {
    let view = x.as_array();
    let shape = view.shape();
    let n = match shape {
        [n, 3] => *n,
        [3, n] => *n,
        [n, ..] => *n,
        [] => 0,
    };
    milc_core::error::check_signal_shape(what, shape, n, 3)?;
    let data = contiguous(&view);
    milc_core::error::check_finite_rows(what, &data, 3)?;
    Ok(data)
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
    #[pyo3(signature = (params, fidelity="rigid", input="force", seed=None))]
    fn new(
        params: PyRef<'_, PyParams>,
        fidelity: &str,
        input: &str,
        seed: Option<&Bound<'_, PyAny>>,
    ) -> Result<Self> {
        let fid = Fidelity::parse(fidelity)?;
        let inp = InputMode::parse(input)?;
        let seed = match seed {
            Some(s) => int_arg("seed", s, 0, u64::MAX as i128)? as u64,
            None => 0,
        };
        let inner = WireBonder::new(params.inner.clone(), fid, inp, seed)?;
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

    /// The plant's physical parameters by name as they act in this fidelity (see
    /// `milc_plant::Model::physical_parameters`).
    fn physical_parameters(&self) -> Vec<(&'static str, f64)> {
        self.inner.model().physical_parameters()
    }

    /// One closed-loop trial: returns (y, e, u), each (n, 3).
    #[allow(clippy::type_complexity)]
    fn run<'py>(
        &self,
        py: Python<'py>,
        r: PyReadonlyArrayDyn<'_, f64>,
        f: PyReadonlyArrayDyn<'_, f64>,
        trial: &Bound<'_, PyAny>,
    ) -> Result<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        let r = rows3("reference", &r)?;
        let n = r.len() / 3;
        let fv = f.as_array();
        milc_core::error::check_signal_shape("f", fv.shape(), n, 3)?;
        let f = contiguous(&fv);
        let trial = int_arg("trial", trial, 0, u64::MAX as i128)? as u64;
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
        u: PyReadonlyArrayDyn<'_, f64>,
        x0: [f64; 6],
    ) -> Result<Bound<'py, PyArray2<f64>>> {
        let u = rows3("u", &u)?;
        let n = u.len() / 3;
        let y = py.detach(|| self.inner.simulate_open_loop(&u, x0))?;
        Ok(Array2::from_shape_vec((n + 1, 3), y)
            .expect("(n+1) × 3")
            .into_pyarray(py))
    }

    /// Markov parameters (3, 3, n) of J0 = S·G linearised at `position` [x, y, z], Coulomb
    /// friction as `coulomb` ("sliding" or "rest") says.
    fn process_sensitivity<'py>(
        &self,
        py: Python<'py>,
        n: &Bound<'_, PyAny>,
        position: [f64; 3],
        coulomb: &str,
    ) -> Result<Bound<'py, PyArray3<f64>>> {
        let n = crate::ints::size_arg("n", n, 1)?;
        let pos = nalgebra::Vector3::from(position);
        let c = Coulomb::parse(coulomb)?;
        let h = py.detach(|| self.inner.process_sensitivity(n, &pos, c))?;
        Ok(Array3::from_shape_vec((3, 3, n), h)
            .expect("3 × 3 × n")
            .into_pyarray(py))
    }

    /// Spectral radius of the linearised sampled loop at `position`, Coulomb friction as
    /// `coulomb` says.
    fn spectral_radius(&self, py: Python<'_>, position: [f64; 3], coulomb: &str) -> Result<f64> {
        let pos = nalgebra::Vector3::from(position);
        let c = Coulomb::parse(coulomb)?;
        Ok(py.detach(|| self.inner.spectral_radius(&pos, c))?)
    }
}

/// Register the plant's classes in `milc._milc`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyParams>()?;
    m.add_class::<PyWireBonder>()?;
    m.add("FIDELITIES", Fidelity::NAMES.to_vec())?;
    m.add("INPUTS", InputMode::NAMES.to_vec())?;
    m.add("COULOMB", Coulomb::NAMES.to_vec())?;
    m.add("MAX_TOML_BYTES", milc_plant::params::MAX_TOML_BYTES)?;
    m.add("MAX_TOML_DEPTH", milc_plant::params::MAX_TOML_DEPTH)?;
    Ok(())
}
