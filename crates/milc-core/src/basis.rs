//! Wire-bonder basis functions Ψ(r) (paper III.1–III.13, V.2–V.8).
//!
//! Input: the derivatives of the reference `[rx, ry, rz]`, already evaluated at the (shifted)
//! sample times, as one row-major array of shape `(5, n, 3)`: `derivs[(k·n + t)·3 + ch]` is
//! the k-th time derivative (k = 0 position … 4 snap) of channel `ch` at sample `t`.
//! The pivot angle is γ = −z/l, so rγ = −rz/l and likewise for its derivatives.
//!
//! Output: the columns as a row-major array of shape `(n, 3, nθ)` (the layout of
//! `milc.Basis.columns`): `out[(t·3 + row)·nθ + k]`. Rows are the three plant inputs: in force
//! mode `[Fx, Fy, a·Fz]` (the third is the torque about the pivot, N·m, the left-hand side of
//! A.1), in current mode (`PsiM`, `PsiL`) `[Ix, Iy, Iz]` with `Iz = a·Fz/(a·Kz)` (V.2).
//! Column order is the θ order of the paper for each basis.
//!
//! Coupling terms (III.5):
//! `p = r̈γ sin rγ + ṙγ² cos rγ`, `q = r̈γ cos rγ − ṙγ² sin rγ`,
//! `v = r̈y sin rγ − g cos rγ`, `w = r̈y cos rγ + g sin rγ`.

use crate::error::{CoreError, Result};

/// Geometry and motor constants used by the basis functions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Arm length l in m: γ = −z/l.
    pub l: f64,
    /// Pivot lever a in m: the Z motor's torque is a·Fz.
    pub a: f64,
    /// Motor constants in N/A.
    pub kx: f64,
    pub ky: f64,
    pub kz: f64,
    /// Gravity in m/s².
    pub g: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            l: 0.1,
            a: 0.08,
            kx: 1.0,
            ky: 1.0,
            kz: 1.0,
            g: 9.80665,
        }
    }
}

impl Geometry {
    /// Check that every value is finite and l, a, Kx, Ky, Kz are non-zero.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("l", self.l),
            ("a", self.a),
            ("Kx", self.kx),
            ("Ky", self.ky),
            ("Kz", self.kz),
        ] {
            if !v.is_finite() || v == 0.0 {
                return Err(CoreError::InvalidArgument(format!(
                    "params.{name}: expected a finite non-zero value, got {v}"
                )));
            }
        }
        if !self.g.is_finite() {
            return Err(CoreError::InvalidArgument(format!(
                "params.g: expected a finite value, got {}",
                self.g
            )));
        }
        Ok(())
    }
}

/// The named basis sets of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireBonderBasis {
    /// SISO-structured, block-diagonal (III.1–III.4), nθ = 8.
    Siso,
    /// Ψ1 (III.6–III.9), nθ = 6.
    Psi1,
    /// Ψ2: Ψ1 plus viscous friction (III.10–III.11), nθ = 9.
    Psi2,
    /// Ψ3: Ψ2 with a cubic pivot stiffness (III.12), nθ = 12.
    Psi3,
    /// Ψ4: Ψ3 plus snap on every axis (III.13), nθ = 15.
    Psi4,
    /// Ψm: Ψ2's structure in currents, motor constants known (V.2–V.4), nθ = 9.
    PsiM,
    /// Ψl: currents, motor constants learnt inside θ (V.6–V.8), nθ = 11.
    PsiL,
}

const NAMES_SISO: &[&str] = &[
    "m1+m2+m3",
    "m2+m3",
    "m3*b32y[y]",
    "m3*b32z[y]",
    "I",
    "kgamma",
    "m3*b32y[z]",
    "m3*b32z[z]",
];
const NAMES_PSI1: &[&str] = &["m1+m2+m3", "m2+m3", "m3*b32y", "m3*b32z", "I", "kgamma"];
const NAMES_PSI2: &[&str] = &[
    "m1+m2+m3", "kvx", "m2+m3", "kvy", "m3*b32y", "m3*b32z", "I", "kvz", "kgamma",
];
const NAMES_PSI3: &[&str] = &[
    "m1+m2+m3", "kvx", "m2+m3", "kvy", "m3*b32y", "m3*b32z", "I", "kvz", "kgamma0", "kgamma",
    "kgamma2", "kgamma3",
];
const NAMES_PSI4: &[&str] = &[
    "snap_x", "m1+m2+m3", "kvx", "snap_y", "m2+m3", "kvy", "m3*b32y", "m3*b32z", "snap_z", "I",
    "kvz", "kgamma0", "kgamma", "kgamma2", "kgamma3",
];
const NAMES_PSIL: &[&str] = &[
    "(m1+m2+m3)/Kx",
    "kvx/Kx",
    "(m2+m3)/Ky",
    "kvy/Ky",
    "m3*b32y/Ky",
    "m3*b32z/Ky",
    "m3*b32y/(a*Kz)",
    "m3*b32z/(a*Kz)",
    "I/(a*Kz)",
    "kvz/(a*Kz)",
    "kgamma/(a*Kz)",
];

impl WireBonderBasis {
    /// All bases, in the order of their names in [`WireBonderBasis::parse`].
    pub const ALL: [WireBonderBasis; 7] = [
        WireBonderBasis::Siso,
        WireBonderBasis::Psi1,
        WireBonderBasis::Psi2,
        WireBonderBasis::Psi3,
        WireBonderBasis::Psi4,
        WireBonderBasis::PsiM,
        WireBonderBasis::PsiL,
    ];

    /// "siso", "psi1", "psi2", "psi3", "psi4", "psi_m", "psi_l".
    pub fn parse(name: &str) -> Result<Self> {
        Ok(match name {
            "siso" => WireBonderBasis::Siso,
            "psi1" => WireBonderBasis::Psi1,
            "psi2" => WireBonderBasis::Psi2,
            "psi3" => WireBonderBasis::Psi3,
            "psi4" => WireBonderBasis::Psi4,
            "psi_m" => WireBonderBasis::PsiM,
            "psi_l" => WireBonderBasis::PsiL,
            other => {
                return Err(CoreError::InvalidArgument(format!(
                    "name: unknown basis {other:?}; expected one of \"siso\", \"psi1\", \
                     \"psi2\", \"psi3\", \"psi4\", \"psi_m\", \"psi_l\""
                )))
            }
        })
    }

    /// The name accepted by [`WireBonderBasis::parse`].
    pub fn name(self) -> &'static str {
        match self {
            WireBonderBasis::Siso => "siso",
            WireBonderBasis::Psi1 => "psi1",
            WireBonderBasis::Psi2 => "psi2",
            WireBonderBasis::Psi3 => "psi3",
            WireBonderBasis::Psi4 => "psi4",
            WireBonderBasis::PsiM => "psi_m",
            WireBonderBasis::PsiL => "psi_l",
        }
    }

    /// Column (θ) names, in θ order.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            WireBonderBasis::Siso => NAMES_SISO,
            WireBonderBasis::Psi1 => NAMES_PSI1,
            WireBonderBasis::Psi2 | WireBonderBasis::PsiM => NAMES_PSI2,
            WireBonderBasis::Psi3 => NAMES_PSI3,
            WireBonderBasis::Psi4 => NAMES_PSI4,
            WireBonderBasis::PsiL => NAMES_PSIL,
        }
    }

    /// nθ.
    pub fn ntheta(self) -> usize {
        self.names().len()
    }
}

/// Per-sample quantities every basis is built from.
#[derive(Debug, Clone, Copy)]
struct Sample {
    vx: f64,
    ax: f64,
    sx: f64,
    vy: f64,
    ay: f64,
    sy: f64,
    sz: f64,
    gam: f64,
    gd: f64,
    gdd: f64,
    p: f64,
    q: f64,
    v: f64,
    w: f64,
}

#[inline]
fn sample(d: &[f64], n: usize, t: usize, geo: &Geometry) -> Sample {
    let at = |k: usize, ch: usize| d[(k * n + t) * 3 + ch];
    let inv_l = -1.0 / geo.l;
    let gam = at(0, 2) * inv_l;
    let gd = at(1, 2) * inv_l;
    let gdd = at(2, 2) * inv_l;
    let ay = at(2, 1);
    let (s, c) = gam.sin_cos();
    let gd2 = gd * gd;
    Sample {
        vx: at(1, 0),
        ax: at(2, 0),
        sx: at(4, 0),
        vy: at(1, 1),
        ay,
        sy: at(4, 1),
        sz: at(4, 2),
        gam,
        gd,
        gdd,
        p: gdd * s + gd2 * c,
        q: gdd * c - gd2 * s,
        v: ay * s - geo.g * c,
        w: ay * c + geo.g * s,
    }
}

fn check_derivs(derivs: &[f64], n: usize) -> Result<()> {
    if derivs.len() != 5 * n * 3 {
        return Err(CoreError::shape(
            "derivs",
            format!("(5, {n}, 3) = {} values", 15 * n),
            format!("{} values", derivs.len()),
        ));
    }
    if let Some(pos) = derivs.iter().position(|v| !v.is_finite()) {
        let (k, rest) = (pos / (3 * n), pos % (3 * n));
        return Err(CoreError::NonFinite {
            what: format!("reference derivative of order {k}"),
            channel: rest % 3,
            sample: rest / 3,
            value: derivs[pos],
        });
    }
    Ok(())
}

/// The coupling terms (III.5) as a row-major array (4, n): rows p, q, v, w.
pub fn coupling(derivs: &[f64], n: usize, geo: &Geometry) -> Result<Vec<f64>> {
    geo.validate()?;
    check_derivs(derivs, n)?;
    let mut out = vec![0.0; 4 * n];
    for t in 0..n {
        let s = sample(derivs, n, t, geo);
        out[t] = s.p;
        out[n + t] = s.q;
        out[2 * n + t] = s.v;
        out[3 * n + t] = s.w;
    }
    Ok(out)
}

/// Evaluate basis `which` on the reference derivatives: row-major `(n, 3, nθ)`.
pub fn evaluate(
    which: WireBonderBasis,
    derivs: &[f64],
    n: usize,
    geo: &Geometry,
) -> Result<Vec<f64>> {
    geo.validate()?;
    check_derivs(derivs, n)?;
    let nt = which.ntheta();
    let mut out = vec![0.0; n * 3 * nt];
    // Row scaling into currents (V.2): 1/Kx, 1/Ky, 1/(a Kz).
    let (cx, cy, cz) = match which {
        WireBonderBasis::PsiM => (1.0 / geo.kx, 1.0 / geo.ky, 1.0 / (geo.a * geo.kz)),
        _ => (1.0, 1.0, 1.0),
    };
    for (t, block) in out.chunks_exact_mut(3 * nt).enumerate() {
        let s = sample(derivs, n, t, geo);
        let (rx, rest) = block.split_at_mut(nt);
        let (ry, rz) = rest.split_at_mut(nt);
        match which {
            WireBonderBasis::Siso => {
                rx[0] = s.ax;
                ry[1] = s.ay;
                ry[2] = s.p;
                ry[3] = s.q;
                rz[4] = s.gdd;
                rz[5] = s.gam;
                rz[6] = s.v;
                rz[7] = s.w;
            }
            WireBonderBasis::Psi1 => {
                rx[0] = s.ax;
                ry[1] = s.ay;
                ry[2] = s.p;
                rz[2] = s.v;
                ry[3] = s.q;
                rz[3] = s.w;
                rz[4] = s.gdd;
                rz[5] = s.gam;
            }
            WireBonderBasis::Psi2 | WireBonderBasis::PsiM => {
                rx[0] = cx * s.ax;
                rx[1] = cx * s.vx;
                ry[2] = cy * s.ay;
                ry[3] = cy * s.vy;
                ry[4] = cy * s.p;
                rz[4] = cz * s.v;
                ry[5] = cy * s.q;
                rz[5] = cz * s.w;
                rz[6] = cz * s.gdd;
                rz[7] = cz * s.gd;
                rz[8] = cz * s.gam;
            }
            WireBonderBasis::Psi3 => {
                rx[0] = s.ax;
                rx[1] = s.vx;
                ry[2] = s.ay;
                ry[3] = s.vy;
                ry[4] = s.p;
                rz[4] = s.v;
                ry[5] = s.q;
                rz[5] = s.w;
                rz[6] = s.gdd;
                rz[7] = s.gd;
                rz[8] = 1.0;
                rz[9] = s.gam;
                rz[10] = s.gam * s.gam;
                rz[11] = s.gam * s.gam * s.gam;
            }
            WireBonderBasis::Psi4 => {
                rx[0] = s.sx;
                rx[1] = s.ax;
                rx[2] = s.vx;
                ry[3] = s.sy;
                ry[4] = s.ay;
                ry[5] = s.vy;
                ry[6] = s.p;
                rz[6] = s.v;
                ry[7] = s.q;
                rz[7] = s.w;
                rz[8] = s.sz;
                rz[9] = s.gdd;
                rz[10] = s.gd;
                rz[11] = 1.0;
                rz[12] = s.gam;
                rz[13] = s.gam * s.gam;
                rz[14] = s.gam * s.gam * s.gam;
            }
            WireBonderBasis::PsiL => {
                rx[0] = s.ax;
                rx[1] = s.vx;
                ry[2] = s.ay;
                ry[3] = s.vy;
                ry[4] = s.p;
                ry[5] = s.q;
                rz[6] = s.v;
                rz[7] = s.w;
                rz[8] = s.gdd;
                rz[9] = s.gd;
                rz[10] = s.gam;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn derivs_const(n: usize, vals: [[f64; 3]; 5]) -> Vec<f64> {
        let mut d = vec![0.0; 15 * n];
        for k in 0..5 {
            for t in 0..n {
                for ch in 0..3 {
                    d[(k * n + t) * 3 + ch] = vals[k][ch];
                }
            }
        }
        d
    }

    #[test]
    fn names_are_distinct_and_sized() {
        let sizes = [8, 6, 9, 12, 15, 9, 11];
        for (b, &nt) in WireBonderBasis::ALL.iter().zip(sizes.iter()) {
            assert_eq!(b.ntheta(), nt, "{}", b.name());
            assert_eq!(WireBonderBasis::parse(b.name()).unwrap(), *b);
            let mut names = b.names().to_vec();
            names.sort();
            names.dedup();
            assert_eq!(names.len(), nt, "{}", b.name());
        }
        assert!(WireBonderBasis::parse("psi9").is_err());
    }

    #[test]
    fn psi1_at_rest_is_gravity_only() {
        let geo = Geometry::default();
        let d = derivs_const(2, [[0.0; 3]; 5]);
        let out = evaluate(WireBonderBasis::Psi1, &d, 2, &geo).unwrap();
        // row z, column m3*b32y: v = -g cos 0 = -g; column m3*b32z: w = g sin 0 = 0
        assert_eq!(out[2 * 6 + 2], -geo.g);
        assert_eq!(out[2 * 6 + 3], 0.0);
        assert_eq!(out.iter().filter(|v| **v != 0.0).count(), 2);
    }

    #[test]
    fn gamma_is_minus_z_over_l_and_psi_m_scales_rows() {
        let geo = Geometry {
            l: 0.2,
            a: 0.05,
            kx: 2.0,
            ky: 4.0,
            kz: 8.0,
            g: 9.81,
        };
        let d = derivs_const(
            1,
            [
                [0.0, 0.0, 0.02],
                [1.0, 2.0, 0.4],
                [3.0, 5.0, -0.6],
                [0.0; 3],
                [7.0, 8.0, 9.0],
            ],
        );
        let p2 = evaluate(WireBonderBasis::Psi2, &d, 1, &geo).unwrap();
        let pm = evaluate(WireBonderBasis::PsiM, &d, 1, &geo).unwrap();
        let nt = 9;
        assert_eq!(p2[2 * nt + 6], 3.0); // gdd = -(-0.6)/0.2
        assert_eq!(p2[2 * nt + 8], -0.1); // gamma = -0.02/0.2
        for k in 0..nt {
            assert!((pm[k] - p2[k] / 2.0).abs() < 1e-15);
            assert!((pm[nt + k] - p2[nt + k] / 4.0).abs() < 1e-15);
            assert!((pm[2 * nt + k] - p2[2 * nt + k] / (0.05 * 8.0)).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_inputs() {
        let geo = Geometry::default();
        assert!(evaluate(WireBonderBasis::Psi1, &[0.0; 14], 1, &geo).is_err());
        let mut d = vec![0.0; 15];
        d[7] = f64::NAN;
        assert!(evaluate(WireBonderBasis::Psi1, &d, 1, &geo).is_err());
        let bad = Geometry { l: 0.0, ..geo };
        assert!(coupling(&[0.0; 15], 1, &bad).is_err());
    }
}
