//! # milc-plant
//!
//! The virtual wire bonder: the rigid-body model (A.1) and a realistic stage (friction,
//! polynomial pivot stiffness, flexible modes, cross coupling, fractional input delay, force
//! ripple, encoder quantisation and seeded noise, motor-constant mismatch) under discrete
//! per-axis feedback, simulated with ZOH inputs and a fixed-step RK4; plus the exact
//! linearisation of the sampled loop (the process sensitivity J0 = S·G of (II.1)); and a
//! generic discrete LTI closed loop of one's own plant and controller models ([`lti`]).
//!
//! Inputs are `[Fx, Fy, a·Fz]` (force mode) or `[Ix, Iy, Iz]` (current mode, V.2); outputs
//! `[x, y, z]` with z = −l·γ. Signals are flat row-major (n, 3) slices.

#![forbid(unsafe_code)]

pub mod control;
pub mod error;
pub mod linear;
pub mod lti;
pub mod model;
pub mod params;
pub mod sim;

pub use error::{PlantError, Result};
pub use lti::{closed_loop_radius, ClosedLoop, LoopTrial, StateSpace};
pub use model::{rigid_inverse_dynamics, Coulomb, Fidelity, InputMode, Model, State};
pub use params::{Kind, Params, Value};
pub use sim::{Trial, WireBonder};

/// Standard gravity in m/s².
pub const G: f64 = 9.80665;
