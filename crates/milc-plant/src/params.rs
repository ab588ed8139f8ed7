//! Physical, control and simulation parameters of the virtual wire bonder, with the
//! illustrative defaults [`Params::ab383_like`] (the real machine's values are confidential).
//!
//! Every parameter can be set by name ([`Params::set`]) and from TOML
//! ([`Params::from_toml_str`], unknown names rejected). Switches (`*_on`) only act in the
//! realistic fidelity; the rigid fidelity is exactly (A.1) under feedback.

use serde::{Deserialize, Serialize};

use crate::error::{invalid_param, PlantError, Result};

/// The largest TOML file milc reads (parameters, bases, configurations, mappings): larger ones
/// are refused before they are read.
pub const MAX_TOML_BYTES: u64 = 4 * 1024 * 1024;
/// The deepest nesting of tables and arrays a TOML file milc reads may have.
pub const MAX_TOML_DEPTH: usize = 32;

/// A parameter value of any kind, for setting parameters by name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Float(f64),
    Int(i64),
    Bool(bool),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Float(x) => write!(f, "the number {x}"),
            Value::Int(i) => write!(f, "the integer {i}"),
            Value::Bool(b) => write!(f, "the bool {b}"),
        }
    }
}

/// The kind of a parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Float,
    Int,
    Bool,
}

trait ParamType: Sized + Copy {
    const KIND: Kind;
    fn from_value(name: &str, v: Value) -> Result<Self>;
    fn to_value(self) -> Value;
}

impl ParamType for f64 {
    const KIND: Kind = Kind::Float;
    fn from_value(name: &str, v: Value) -> Result<Self> {
        match v {
            Value::Float(x) => Ok(x),
            Value::Int(i) => Ok(i as f64),
            Value::Bool(b) => Err(invalid_param(
                name,
                format!("expected a number, got the bool {b}"),
            )),
        }
    }
    fn to_value(self) -> Value {
        Value::Float(self)
    }
}

impl ParamType for usize {
    const KIND: Kind = Kind::Int;
    fn from_value(name: &str, v: Value) -> Result<Self> {
        match v {
            Value::Int(i) if i >= 0 => Ok(i as usize),
            Value::Float(x) if x >= 0.0 && x.fract() == 0.0 && x < 1e15 => Ok(x as usize),
            _ => Err(invalid_param(
                name,
                format!("expected an integer >= 0, got {v}"),
            )),
        }
    }
    fn to_value(self) -> Value {
        Value::Int(self as i64)
    }
}

impl ParamType for bool {
    const KIND: Kind = Kind::Bool;
    fn from_value(name: &str, v: Value) -> Result<Self> {
        match v {
            Value::Bool(b) => Ok(b),
            _ => Err(invalid_param(name, format!("expected a bool, got {v}"))),
        }
    }
    fn to_value(self) -> Value {
        Value::Bool(self)
    }
}

macro_rules! params {
    ($( #[doc = $doc:literal] $name:ident : $ty:ty = $default:expr ),* $(,)?) => {
        /// All parameters of the virtual wire bonder (SI units). Defaults: [`Params::ab383_like`].
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct Params {
            $( #[doc = $doc] pub $name: $ty, )*
        }

        impl Default for Params {
            fn default() -> Self {
                Params { $( $name: $default, )* }
            }
        }

        impl Params {
            /// `(name, kind, doc)` of every parameter, in declaration order.
            pub const FIELDS: &'static [(&'static str, Kind, &'static str)] =
                &[ $( (stringify!($name), <$ty as ParamType>::KIND, $doc.trim_ascii()), )* ];

            /// The value of parameter `name`, or `None` for an unknown name.
            pub fn get(&self, name: &str) -> Option<Value> {
                match name {
                    $( stringify!($name) => Some(self.$name.to_value()), )*
                    _ => None,
                }
            }

            /// Set parameter `name` (unknown names and wrong kinds are errors; ranges are
            /// checked by [`Params::validate`]).
            pub fn set(&mut self, name: &str, v: Value) -> Result<()> {
                match name {
                    $( stringify!($name) => {
                        self.$name = <$ty as ParamType>::from_value(name, v)?;
                        Ok(())
                    } )*
                    _ => Err(unknown_param(name)),
                }
            }
        }
    };
}

/// Calls `$callback! { /// doc\n name: type = default, … }` with the table of every
/// parameter: the one place the parameters, their kinds, defaults and docs are written. The
/// Python bridge generates `milc.wirebonder.Params` from it.
#[macro_export]
macro_rules! for_each_param {
    ($callback:ident) => {
        $callback! {
        /// Sample rate of the feedback loop in Hz.
        fs: f64 = 10_000.0,
        /// X-carriage mass m1 in kg (moves in x only).
        m1: f64 = 1.2,
        /// Y-carriage mass m2 in kg (moves in x and y).
        m2: f64 = 0.8,
        /// Bond-head (Z rocker) mass m3 in kg (moves in x, y and rotates by γ).
        m3: f64 = 0.25,
        /// Centre of mass of the rocker from the pivot along y, b32y, in m.
        b32y: f64 = 0.015,
        /// Centre of mass of the rocker from the pivot along z, b32z, in m.
        b32z: f64 = 0.008,
        /// Rocker inertia about its own centre of mass, I3xx, in kg·m².
        i3xx: f64 = 2e-4,
        /// Linear pivot stiffness kγ in N·m/rad.
        k_gamma: f64 = 1.5,
        /// Lever arm a of the Z motor in m (third input is the torque a·Fz).
        a: f64 = 0.08,
        /// Distance l from the pivot to the bond tip in m (z = −l·γ).
        l: f64 = 0.1,
        /// Gravitational acceleration in m/s².
        g: f64 = 9.80665,
        /// Nominal motor constant Kx in N/A (current mode, V.2).
        kx: f64 = 25.0,
        /// Nominal motor constant Ky in N/A.
        ky: f64 = 25.0,
        /// Nominal motor constant Kz in N/A (torque = a·Kz·Iz).
        kz: f64 = 12.0,
        /// Feedback bandwidth (crossover) of X in Hz.
        bw_x: f64 = 150.0,
        /// Feedback bandwidth of Y in Hz.
        bw_y: f64 = 150.0,
        /// Feedback bandwidth of Z in Hz.
        bw_z: f64 = 250.0,
        /// Lead filter: zero at bw/lead_ratio, pole at bw·lead_ratio.
        lead_ratio: f64 = 3.0,
        /// Integrator zero at int_ratio·bw.
        int_ratio: f64 = 0.15,
        /// Second-order low-pass at lp_ratio·bw.
        lp_ratio: f64 = 6.0,
        /// Damping ratio of the low-pass.
        lp_zeta: f64 = 0.7,
        /// Saturation of the X force in N (in current mode: fx_max/Kx amperes).
        fx_max: f64 = 300.0,
        /// Saturation of the Y force in N.
        fy_max: f64 = 300.0,
        /// Saturation of the Z motor force in N (torque a·fz_max).
        fz_max: f64 = 60.0,
        /// RK4 substeps per sample (fixed step).
        substeps: usize = 2,
        /// A trial is declared diverged when the magnitude of r − y exceeds this on an axis, in m.
        max_error: f64 = 0.05,
        /// Realistic: viscous friction (kvx, kvy, kvz) on.
        friction_viscous_on: bool = true,
        /// Viscous friction of X in N·s/m.
        kvx: f64 = 8.0,
        /// Viscous friction of Y in N·s/m.
        kvy: f64 = 6.0,
        /// Viscous friction of the pivot in N·m·s/rad.
        kvz: f64 = 2e-3,
        /// Realistic: Coulomb friction on, smoothed: fc·x/√(1 + x²) with x = v/v_c.
        friction_coulomb_on: bool = true,
        /// Coulomb friction of X in N.
        fcx: f64 = 0.4,
        /// Coulomb friction of Y in N.
        fcy: f64 = 0.3,
        /// Coulomb friction of the pivot in N·m.
        fcz: f64 = 1e-3,
        /// Smoothing velocity of Coulomb friction on X and Y, in m/s.
        coulomb_v: f64 = 2e-3,
        /// Smoothing angular velocity of Coulomb friction on the pivot, in rad/s.
        coulomb_w: f64 = 2e-2,
        /// Realistic: nonlinear pivot stiffness k0 + kγ·γ + k2·γ² + k3·γ³ on.
        stiffness_poly_on: bool = true,
        /// Constant pivot torque (preload) k0 in N·m.
        k_gamma0: f64 = 5e-3,
        /// Quadratic pivot stiffness k2 in N·m/rad².
        k_gamma2: f64 = 3.0,
        /// Cubic pivot stiffness k3 in N·m/rad³.
        k_gamma3: f64 = 150.0,
        /// Realistic: one flexible mode per axis between actuator and sensor on.
        flexible_on: bool = true,
        /// Frequency of the X flexible mode in Hz.
        mode_x: f64 = 650.0,
        /// Frequency of the Y flexible mode in Hz.
        mode_y: f64 = 800.0,
        /// Frequency of the Z flexible mode in Hz.
        mode_z: f64 = 950.0,
        /// Damping ratio of the flexible modes.
        mode_zeta: f64 = 0.03,
        /// Modal participation ρ of each axis' own acceleration: sensor = rigid + η with η̈ + 2ζωη̇ + ω²η = ρ·q̈, so y/q = 1 + ρs²/(s² + 2ζωs + ω²).
        mode_rho: f64 = 0.05,
        /// Realistic: weak cross-axis flexible coupling on.
        cross_coupling_on: bool = true,
        /// Participation of the other axes' accelerations in each axis' mode.
        mode_cross: f64 = 0.01,
        /// Realistic: input delay on.
        delay_on: bool = true,
        /// Input delay in samples (fractional allowed), between controller and actuator.
        delay_samples: f64 = 0.7,
        /// Realistic: position-dependent force ripple on.
        ripple_on: bool = true,
        /// Relative force-ripple amplitude: F·(1 + ripple·sin(2π·pos/ripple_pitch + φ_axis)).
        ripple: f64 = 0.01,
        /// Magnetic pitch of the force ripple in m (position in output coordinates).
        ripple_pitch: f64 = 0.012,
        /// Realistic: cogging of the Z (pivot) motor on (off by default): an added motor force cogging_z·sin(2π·z/cogging_pitch + cogging_phase) at the bond-tip position z = −l·γ, acting on the pivot with the lever arm a.
        cogging_on: bool = false,
        /// Amplitude of the Z motor's cogging force in N.
        cogging_z: f64 = 0.5,
        /// Pitch of the Z motor's cogging in m (position in output coordinates, like ripple_pitch).
        cogging_pitch: f64 = 8e-4,
        /// Phase of the Z motor's cogging in rad (at z = 0).
        cogging_phase: f64 = 0.7,
        /// Realistic: motor constants of the plant differ from the nominal ones.
        motor_mismatch_on: bool = true,
        /// Relative error of the plant's Kx: K_plant = K·(1 + kx_mismatch).
        kx_mismatch: f64 = 0.03,
        /// Relative error of the plant's Ky.
        ky_mismatch: f64 = -0.02,
        /// Relative error of the plant's Kz.
        kz_mismatch: f64 = 0.04,
        /// Realistic: encoder quantisation on.
        quantization_on: bool = true,
        /// Encoder resolution in m (all three outputs).
        encoder_res: f64 = 5e-9,
        /// Realistic: seeded measurement noise on.
        noise_on: bool = true,
        /// Standard deviation of the measurement noise in m.
        noise_std: f64 = 2e-9,
        }
    };
}

for_each_param!(params);

/// The error for an unknown parameter name, with the closest known names.
fn unknown_param(name: &str) -> PlantError {
    let hint = milc_core::error::did_you_mean(name, Params::FIELDS.iter().map(|f| f.0));
    invalid_param(name, format!("unknown parameter{hint}"))
}

impl Params {
    /// The illustrative defaults of an AB383-like bonder: physically consistent, not the
    /// confidential values of the real machine.
    pub fn ab383_like() -> Self {
        Self::default()
    }

    /// Parse TOML (`name = value` lines, all optional, unknown names rejected) on top of the
    /// defaults; the result is validated.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        Params::default().override_toml(text)
    }

    /// These parameters with overrides read from the TOML file `path` (unknown names
    /// rejected, the result validated); errors name the file.
    pub fn override_toml_file(&self, path: &std::path::Path) -> Result<Self> {
        use std::io::Read;
        let shown = path.display().to_string();
        let io = |e: std::io::Error| PlantError::Toml {
            file: shown.clone(),
            message: e.to_string(),
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let size = file.metadata().map_err(io)?.len();
        let too_large = |size: u64| PlantError::Toml {
            file: shown.clone(),
            message: format!(
                "{size} bytes, larger than the {MAX_TOML_BYTES} bytes a TOML file may have"
            ),
        };
        if size > MAX_TOML_BYTES {
            return Err(too_large(size));
        }
        // read at most one byte more than the limit (the file may grow after the check)
        let mut text = Vec::new();
        file.take(MAX_TOML_BYTES + 1)
            .read_to_end(&mut text)
            .map_err(io)?;
        if text.len() as u64 > MAX_TOML_BYTES {
            return Err(too_large(text.len() as u64));
        }
        let text = String::from_utf8(text).map_err(|e| PlantError::Toml {
            file: shown.clone(),
            message: format!("not UTF-8 text: {e}"),
        })?;
        self.override_toml(&text).map_err(|e| match e {
            PlantError::Toml { message, .. } => PlantError::Toml {
                file: shown,
                message,
            },
            other => PlantError::Toml {
                file: shown,
                message: other.to_string(),
            },
        })
    }

    /// These parameters with overrides read from TOML text (unknown names rejected).
    pub fn override_toml(&self, text: &str) -> Result<Self> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            // the message and where, not the crate's excerpt of the line (which can be
            // the whole file)
            let at = e.span().map_or(String::new(), |s| {
                let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
                format!(" at line {line}")
            });
            PlantError::Toml {
                file: "<TOML text>".into(),
                message: format!("{}{at}", e.message().trim_end()),
            }
        })?;
        let mut p = self.clone();
        for (k, v) in table {
            let v = match v {
                toml::Value::Float(x) => Value::Float(x),
                toml::Value::Integer(i) => Value::Int(i),
                toml::Value::Boolean(b) => Value::Bool(b),
                other => {
                    return Err(invalid_param(
                        &k,
                        format!("expected a number or bool, got {other}"),
                    ))
                }
            };
            p.set(&k, v)?;
        }
        p.validate()?;
        Ok(p)
    }

    /// The parameters as TOML text (round-trips through [`Params::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Check every range; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        for &(name, kind, _) in Self::FIELDS {
            if kind == Kind::Float {
                if let Some(Value::Float(x)) = self.get(name) {
                    if !x.is_finite() {
                        return Err(invalid_param(name, format!("must be finite, got {x}")));
                    }
                }
            }
        }
        let positive = [
            ("fs", self.fs),
            ("m1", self.m1),
            ("m2", self.m2),
            ("m3", self.m3),
            ("a", self.a),
            ("l", self.l),
            ("kx", self.kx),
            ("ky", self.ky),
            ("kz", self.kz),
            ("bw_x", self.bw_x),
            ("bw_y", self.bw_y),
            ("bw_z", self.bw_z),
            ("int_ratio", self.int_ratio),
            ("lp_ratio", self.lp_ratio),
            ("lp_zeta", self.lp_zeta),
            ("fx_max", self.fx_max),
            ("fy_max", self.fy_max),
            ("fz_max", self.fz_max),
            ("max_error", self.max_error),
            ("coulomb_v", self.coulomb_v),
            ("coulomb_w", self.coulomb_w),
            ("mode_x", self.mode_x),
            ("mode_y", self.mode_y),
            ("mode_z", self.mode_z),
            ("mode_zeta", self.mode_zeta),
            ("ripple_pitch", self.ripple_pitch),
            ("cogging_pitch", self.cogging_pitch),
            ("encoder_res", self.encoder_res),
        ];
        for (name, x) in positive {
            if x <= 0.0 {
                return Err(invalid_param(name, format!("must be > 0, got {x}")));
            }
        }
        let nonneg = [
            ("i3xx", self.i3xx),
            ("k_gamma", self.k_gamma),
            ("kvx", self.kvx),
            ("kvy", self.kvy),
            ("kvz", self.kvz),
            ("fcx", self.fcx),
            ("fcy", self.fcy),
            ("fcz", self.fcz),
            ("delay_samples", self.delay_samples),
            ("ripple", self.ripple),
            ("cogging_z", self.cogging_z),
            ("noise_std", self.noise_std),
            ("g", self.g),
        ];
        for (name, x) in nonneg {
            if x < 0.0 {
                return Err(invalid_param(name, format!("must be >= 0, got {x}")));
            }
        }
        if self.lead_ratio < 1.0 {
            return Err(invalid_param(
                "lead_ratio",
                format!("must be >= 1 (1 = no lead), got {}", self.lead_ratio),
            ));
        }
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(invalid_param(
                "substeps",
                format!("must be in 1..=1000, got {}", self.substeps),
            ));
        }
        if self.delay_samples > 100.0 {
            return Err(invalid_param("delay_samples", "must be <= 100 samples"));
        }
        if self.ripple >= 0.5 {
            return Err(invalid_param(
                "ripple",
                "must be < 0.5 (relative amplitude)",
            ));
        }
        for (name, x) in [
            ("kx_mismatch", self.kx_mismatch),
            ("ky_mismatch", self.ky_mismatch),
            ("kz_mismatch", self.kz_mismatch),
        ] {
            if x <= -1.0 {
                return Err(invalid_param(name, format!("must be > -1, got {x}")));
            }
        }
        let nyq = 0.5 * self.fs;
        for (name, x) in [
            ("bw_x", self.bw_x),
            ("bw_y", self.bw_y),
            ("bw_z", self.bw_z),
        ] {
            if x * self.lp_ratio >= nyq {
                return Err(invalid_param(
                    name,
                    format!(
                        "the low-pass at lp_ratio·{name} = {} Hz must lie below the Nyquist \
                         frequency {nyq} Hz",
                        x * self.lp_ratio
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_and_unknown_names() {
        let p = Params::ab383_like();
        let q = Params::from_toml_str(&p.to_toml_string()).unwrap();
        assert_eq!(p, q);
        let r = Params::from_toml_str("m1 = 2.0\nflexible_on = false\nsubsteps = 4").unwrap();
        assert_eq!((r.m1, r.flexible_on, r.substeps), (2.0, false, 4));
        assert!(Params::from_toml_str("m_one = 2.0").is_err());
        let e = p.override_toml("bw_z = -1").unwrap_err();
        assert!(e.to_string().contains("bw_z"), "{e}");
        assert!(p.override_toml("nope = 1").is_err());
    }

    #[test]
    fn set_and_get_by_name() {
        let mut p = Params::default();
        p.set("bw_x", Value::Float(200.0)).unwrap();
        assert_eq!(p.get("bw_x"), Some(Value::Float(200.0)));
        assert!(p.set("noise_on", Value::Float(1.0)).is_err());
        assert!(p.set("unknown", Value::Float(1.0)).is_err());
        assert_eq!(
            Params::FIELDS.len(),
            Params::FIELDS
                .iter()
                .filter(|f| p.get(f.0).is_some())
                .count()
        );
    }
}
