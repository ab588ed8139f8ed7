//! # milc-core
//!
//! The numerical core of milc: matrix-free lifted block-Toeplitz operators (paper IV.1–IV.2)
//! and the wire-bonder basis functions Ψ(r) ([`basis`], III.1–III.13, V.2–V.8).
//!
//! Conventions (shared with the Python package): a lifted signal of `c` channels and `n`
//! samples is a channel-major slice of length `c·n`, `v[ch·n + t] = x_ch(t)`. A lifted operator
//! `J` maps `nu` input channels to `ny` output channels with
//! `J[i·n + t, j·n + s] = h_ij(t − s)`, a truncated finite-time convolution with zero initial
//! and final conditions; `h_ij` may be non-causal.

#![forbid(unsafe_code)]

pub mod basis;
pub mod error;
pub mod toeplitz;

pub use error::{CoreError, Result};
pub use toeplitz::{BlockToeplitz, Method};
