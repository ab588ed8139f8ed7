//! The error type of milc-plant: every failure is a value, never a panic.

use thiserror::Error;

/// Names of the three axes, in the order of inputs and outputs.
pub const AXES: [&str; 3] = ["X", "Y", "Z"];

/// Everything that can go wrong when building or running the virtual wire bonder.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlantError {
    /// A parameter is out of its valid range, of the wrong kind, or unknown.
    #[error("parameter {name}: {message}")]
    InvalidParameter { name: String, message: String },
    /// An argument (signal, position, option) has a wrong shape or value.
    #[error("{name}: {message}")]
    InvalidArgument { name: String, message: String },
    /// The linearised closed loop is unstable (feedback gains, delay and modes do not fit).
    #[error(
        "the closed loop is unstable at position {position:?} m: spectral radius {radius:.6} \
         of the linearised sampled loop; the growing mode shows mostly on axis {axis} \
         (check bw_x/bw_y/bw_z, lead_ratio, int_ratio, lp_ratio against the delay and the \
         flexible modes)"
    )]
    UnstableLoop {
        axis: &'static str,
        radius: f64,
        position: [f64; 3],
    },
    /// The simulation diverged or produced a non-finite state.
    #[error(
        "the simulation diverged on axis {axis} at sample {sample}: {message} \
         (unstable loop, saturation or a too large feedforward)"
    )]
    Diverged {
        axis: &'static str,
        sample: usize,
        message: String,
    },
    /// A closed loop of one's own models ([`crate::lti::ClosedLoop`]) left the floating-point
    /// range: `signal` names the first output or input that is not finite at `sample`.
    #[error(
        "the closed loop diverged at sample {sample}: {signal} is not finite (a too large \
         feedforward, reference or force)"
    )]
    LoopDiverged { sample: usize, signal: String },
    /// A TOML parameter file (or text) could not be read.
    #[error("{file}: {message}")]
    Toml { file: String, message: String },
    /// An error of the numerical core (a shape or non-finite signal, say).
    #[error(transparent)]
    Core(#[from] milc_core::CoreError),
}

/// `Result` with [`PlantError`].
pub type Result<T> = std::result::Result<T, PlantError>;

pub(crate) fn invalid_param(name: &str, message: impl Into<String>) -> PlantError {
    PlantError::InvalidParameter {
        name: name.to_string(),
        message: message.into(),
    }
}

pub(crate) fn invalid_arg(name: &str, message: impl Into<String>) -> PlantError {
    PlantError::InvalidArgument {
        name: name.to_string(),
        message: message.into(),
    }
}
