//! # milc-core
//!
//! The numerical core of milc: matrix-free lifted block-Toeplitz operators (paper IV.1–IV.2),
//! diagonal weights, basis-function and standard norm-optimal ILC and their analysis, and the
//! term language in which bases Ψ(r) are written ([`terms`], II.8).
//!
//! Conventions (shared with the Python package): a lifted signal of `c` channels and `n`
//! samples is a channel-major slice of length `c·n`, `v[ch·n + t] = x_ch(t)`. A lifted operator
//! `J` maps `nu` input channels to `ny` output channels with
//! `J[i·n + t, j·n + s] = h_ij(t − s)`, a truncated finite-time convolution with zero initial
//! and final conditions; `h_ij` may be non-causal.
//!
//! | module | holds |
//! |---|---|
//! | [`toeplitz`] | the operator `J` and its products (FFT or direct) |
//! | [`fft`], [`parallel`] | transform lengths, cached spectra, workspaces; the worker pool |
//! | [`weights`] | We, Wf, WΔf |
//! | [`basis_ilc`], [`factor`], [`gram`] | basis-function ILC (II.13–II.14), the factorisation of A (V.1), its Gram products |
//! | [`norm_optimal`], [`normal`], [`spectral`], [`circulant`], [`recycle`] | standard norm-optimal ILC (II.6), its dense K from the Markov parameters, its spectral-factor preconditioner (and the circulant one it falls back to), the Krylov subspace recycled across trials |
//! | [`filter`] | the signal laws' LTI filters b/a: cascades from rest, stability, frequency response |
//! | [`lifted`] | the lifted map of filter ILC, Q(I − L·J0), and the 2-norm of a matrix-free map |
//! | [`constrained`] | norm-optimal and basis updates under amplitude and rate limits (a QP, Clarabel) |
//! | [`terms`] | expressions over a reference's signals; bases evaluated from them |
//! | [`rowfilter`] | the stable inverse of a rational basis' denominator, per input row |
//! | [`rational`] | rational basis functions A(θ_a)⁻¹Ψθ_b and their inner SK/IV update (II.4) |
//! | [`codegen`] | a basis spec and θ as real-time code (C99, `no_std` Rust) |
//! | [`select`] | basis selection from trial data: the forward–backward greedy path (II.13–II.14, V.1) |
//! | [`multisine`] | the FRF of periodic multisine experiments, averaged over periods and realisations |
//! | [`welch`] | the H1 estimate of a MIMO frequency response from one record (Welch) |
//! | [`error`] | the error type and the checks whose messages every layer shares |
//! | [`budget`] | the memory budget sizes are checked against before allocating |

#![forbid(unsafe_code)]

pub mod basis_ilc;
pub mod budget;
pub mod circulant;
pub mod codegen;
pub mod constrained;
pub mod error;
pub mod factor;
pub mod fft;
pub mod filter;
pub mod gram;
pub mod lifted;
pub mod multisine;
pub mod norm_optimal;
pub mod normal;
pub mod parallel;
pub mod prior;
pub mod rational;
pub mod recycle;
pub mod riccati;
pub mod rowfilter;
pub mod select;
pub mod spectral;
pub mod terms;
pub mod toeplitz;
pub mod weights;
pub mod welch;

pub use basis_ilc::{Analysis, BasisIlc, BasisProblem, Frozen, Unexcited};
pub use error::{At, CoreError, Result};
pub use norm_optimal::{NormOptimalIlc, SolveInfo, Solver};
pub use prior::Prior;
pub use terms::{BasisSpec, Scope, Term};
pub use toeplitz::{BlockToeplitz, Method};
pub use weights::{Weight, Weights};
