//! # milc-core
//!
//! The numerical core of milc: matrix-free lifted block-Toeplitz operators (paper IV.1–IV.2),
//! diagonal weights, basis-function and standard norm-optimal ILC and their analysis, and the
//! wire-bonder basis functions Ψ(r) ([`basis`], III.1–III.13, V.2–V.8).
//!
//! Conventions (shared with the Python package): a lifted signal of `c` channels and `n`
//! samples is a channel-major slice of length `c·n`, `v[ch·n + t] = x_ch(t)`. A lifted operator
//! `J` maps `nu` input channels to `ny` output channels with
//! `J[i·n + t, j·n + s] = h_ij(t − s)`, a truncated finite-time convolution with zero initial
//! and final conditions; `h_ij` may be non-causal.

#![forbid(unsafe_code)]

pub mod basis;
pub mod basis_ilc;
pub mod circulant;
pub mod error;
pub mod norm_optimal;
pub mod toeplitz;
pub mod weights;

pub use basis_ilc::{Analysis, BasisIlc, BasisProblem};
pub use error::{CoreError, Result};
pub use norm_optimal::{NormOptimalIlc, SolveInfo, Solver};
pub use toeplitz::{BlockToeplitz, Method};
pub use weights::Weight;
