//! # milc-py: the extension module `milc._milc`
//!
//! A thin bridge: conversions, error mapping and nothing else. Logic lives in `milc-core` and
//! `milc-plant`; argument checking with user-facing messages lives in the Python package
//! (`python/milc`), which is the public API. The core re-checks everything it relies on.
//!
//! ## GIL strategy
//! Every NumPy input is copied into an owned Rust buffer while the GIL is held (a borrowed
//! array could be mutated by another Python thread), then heavy work runs inside
//! `py.detach(..)` with the GIL released, so several Python threads can share one operator.
//! Results are handed back to NumPy without a further copy (`into_pyarray`).
//!
//! ## Type mapping
//! | Python                                   | Rust                                   |
//! |------------------------------------------|----------------------------------------|
//! | `numpy.ndarray[float64]` (n, c) signal   | `Vec<f64>`, lifted channel-major while copied |
//! | `numpy.ndarray[float64]` (n·c,) lifted   | `Vec<f64>`, channel-major              |
//! | `numpy.ndarray[float64]` (ny, nu, L)     | `Vec<f64>`, row-major                  |
//! | `str` method names                       | `milc_core::Method`                    |
//! | `ValueError`                             | `CoreError::{Shape, NonFinite, InvalidArgument}` |
//! | `milc.ExcitationError` (a `LinAlgError`) | `CoreError::Singular`                  |

mod basis;
mod error;
mod ilc;
mod operator;
mod plant;

use pyo3::prelude::*;

/// mimalloc keeps freed pages for reuse: with glibc's allocator every large temporary (a
/// lifted JΨ, FFT buffers) is a fresh mmap whose first touch page-faults, which cost ~0.3 ms of
/// a 0.9 ms basis update at N = 2000 (measured with `examples/prof_prepare.rs`).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// The compiled core of milc. Use the public API in `milc` instead of this module.
#[pymodule]
fn _milc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<operator::PyBlockToeplitz>()?;
    m.add_function(wrap_pyfunction!(operator::direct_max_len, m)?)?;
    basis::register(m)?;
    ilc::register(m)?;
    plant::register(m)?;
    Ok(())
}
