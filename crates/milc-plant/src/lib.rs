//! # milc-plant
//!
//! The virtual wire bonder: the rigid-body model (A.1) and, later, a realistic stage with
//! friction, flexible modes and delays, under discrete feedback control.

#![forbid(unsafe_code)]

use nalgebra::Vector3;

/// Standard gravity in m/s².
pub const G: f64 = 9.80665;

/// The rigid-body inverse dynamics (A.1): the generalised forces `[Fx, Fy, a·Fz]` that move
/// the stage along `(x, y, γ)` with velocities `v` and accelerations `acc`.
///
/// `masses = [m1, m2, m3]`, `b = [b32y, b32z]`, `i3xx` the pivot inertia, `k_gamma` the pivot
/// stiffness.
pub fn rigid_inverse_dynamics(
    masses: [f64; 3],
    b: [f64; 2],
    i3xx: f64,
    k_gamma: f64,
    q: Vector3<f64>,
    v: Vector3<f64>,
    acc: Vector3<f64>,
) -> Vector3<f64> {
    let [m1, m2, m3] = masses;
    let [by, bz] = b;
    let (s, c) = q[2].sin_cos();
    let p = acc[2] * s + v[2] * v[2] * c;
    let qq = acc[2] * c - v[2] * v[2] * s;
    let vv = acc[1] * s - G * c;
    let w = acc[1] * c + G * s;
    let inertia = i3xx + m3 * (by * by + bz * bz);
    Vector3::new(
        (m1 + m2 + m3) * acc[0],
        (m2 + m3) * acc[1] + m3 * by * p + m3 * bz * qq,
        inertia * acc[2] + m3 * by * vv + m3 * bz * w + k_gamma * q[2],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_equilibrium_balances_gravity_and_spring() {
        // At rest only gravity and the spring act on γ: kγ γ = m3 g (b32y cos γ − b32z sin γ).
        let (m, b, k) = ([1.2, 0.8, 0.25], [0.015, 0.008], 1.5);
        let mut g = 0.0;
        for _ in 0..50 {
            g = 0.25 * G * (b[0] * f64::cos(g) - b[1] * f64::sin(g)) / k;
        }
        let f = rigid_inverse_dynamics(
            m,
            b,
            2e-4,
            k,
            Vector3::new(0.0, 0.0, g),
            Vector3::zeros(),
            Vector3::zeros(),
        );
        assert!(f.norm() < 1e-12, "{f}");
    }

    #[test]
    fn x_axis_is_a_pure_mass() {
        let f = rigid_inverse_dynamics(
            [1.0, 2.0, 3.0],
            [0.0, 0.0],
            0.0,
            0.0,
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::new(2.0, 0.0, 0.0),
        );
        assert_eq!(f[0], 12.0);
    }
}
