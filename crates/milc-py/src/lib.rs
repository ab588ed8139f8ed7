//! # milc-py: the extension module `milc._milc`
//!
//! A thin bridge: conversions and the one error mapping ([`error`]), nothing else. Logic,
//! checks and their messages live in `milc-core` and `milc-plant`; the Python package
//! (`python/milc`) is the public API and converts Python types (dtypes, sequences) before it
//! calls in here.
//!
//! ## GIL strategy
//! Every NumPy input is copied into an owned Rust buffer while the GIL is held (a borrowed
//! array could be mutated by another Python thread), then heavy work runs inside
//! `py.detach(..)` with the GIL released, so several Python threads can share one operator.
//! Results are handed back to NumPy without a further copy (`into_pyarray`). The one
//! exception: a closed-loop trial with a Python force law holds the GIL, since it calls back
//! into Python at every sample.
//!
//! ## Type mapping
//! | Python                                       | Rust                                      |
//! |----------------------------------------------|-------------------------------------------|
//! | `numpy.ndarray[float64]` (n, c) signal       | `Vec<f64>`, lifted channel-major while copied (shape checked by the core) |
//! | `numpy.ndarray[float64]` (n, c) result       | a transposed view of the lifted `Vec<f64>` |
//! | weight: scalar, (c,) or (n, c)               | `milc_core::Weight` (`Weight::from_array`) |
//! | `numpy.ndarray[float64]` (ny, nu, L)         | `Vec<f64>`, row-major                     |
//! | `str` option names                           | `Method`, `Solver`, `Fidelity`, `InputMode`, `Coulomb` (parsed by the crates) |
//! | `int` sizes, seeds                           | `usize`/`u64`, range-checked (`ValueError`, never `OverflowError`) |
//! | `milc.wirebonder.Params`                     | `milc_plant::Params` (generated from its table) |
//! | `(A, B, C, D, dt)` of a discrete LTI model   | `milc_plant::StateSpace` (`nalgebra::DMatrix`) and its sample time |
//! | a Python `force(t, y, v)` callable           | a closure called back with the GIL held (`milc_plant::ClosedLoop::run_with_force`) |
//! | `milc.ConvergenceAnalysis`, `milc.SolveInfo` | `milc_core::Analysis`, `milc_core::SolveInfo` |
//! | `milc.MilcError` and its subclasses (defined in `milc._errors`)       | `CoreError`, `PlantError` (see [`error`]) |

mod codegen;
mod constrained;
mod convert;
mod error;
mod filter;
mod ident;
mod ilc;
mod ints;
mod lti;
mod operator;
mod plant;
mod prior;
mod rational;
mod select;
mod terms;

use pyo3::prelude::*;

/// mimalloc keeps freed pages for reuse: with the system allocator every large temporary (a
/// lifted JΨ, FFT buffers) is a fresh mapping whose first touch page-faults, a measurable
/// part of a basis update (see `docs/benchmarks.md`).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// The compiled core of milc. Use the public API in `milc` instead of this module.
#[pymodule]
fn _milc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    milc_core::parallel::faer_sequential_by_default();
    error::register(m)?;
    m.add_class::<operator::PyBlockToeplitz>()?;
    m.add_function(wrap_pyfunction!(operator::filter_ilc_norm, m)?)?;
    m.add_function(wrap_pyfunction!(operator::weighted_norm, m)?)?;
    m.add("METHODS", milc_core::Method::NAMES.to_vec())?;
    // defaults the Python signatures read, so they are written once, here in the core
    m.add("DEPENDENT_RTOL", milc_core::factor::DEPENDENT_RTOL)?;
    m.add("SOLVER_TOL", milc_core::norm_optimal::DEFAULT_TOL)?;
    m.add("SOLVER_MAXITER", milc_core::norm_optimal::DEFAULT_MAXITER)?;
    m.add("SELECTION_TOL", milc_core::select::DEFAULT_TOL)?;
    m.add("SELECTION_PATIENCE", milc_core::select::DEFAULT_PATIENCE)?;
    m.add("RATIONAL_INNER", milc_core::rational::DEFAULT_INNER)?;
    m.add("RATIONAL_TOL", milc_core::rational::DEFAULT_TOL)?;
    m.add_function(wrap_pyfunction!(ints::check_int, m)?)?;
    m.add_function(wrap_pyfunction!(ints::check_size, m)?)?;
    ilc::register(m)?;
    plant::register(m)?;
    lti::register(m)?;
    terms::register(m)?;
    constrained::register(m)?;
    rational::register(m)?;
    filter::register(m)?;
    ident::register(m)?;
    codegen::register(m)?;
    select::register(m)?;
    prior::register(m)?;
    Ok(())
}
