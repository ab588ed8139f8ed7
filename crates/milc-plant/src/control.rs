//! Discrete per-axis feedback designed from a bandwidth: PID (PI × lead) with a second-order
//! low-pass, each section discretised by the bilinear (Tustin) transform.
//!
//! `C(s) = k · (s + ωi)/s · (1 + s/ωz)/(1 + s/ωp) · ωlp²/(s² + 2ζ ωlp s + ωlp²)` with
//! ωi = int_ratio·ωc, ωz = ωc/lead_ratio, ωp = ωc·lead_ratio, ωlp = lp_ratio·ωc, and k such
//! that |C(jωc)·G(jωc)| = 1 for the nominal rigid axis G(s) = g/s² (g < 0 for Z since
//! z = −l·γ, so the Z gain is negative).

use nalgebra::Complex;

/// A biquad section in transposed direct form II: y = n0 x + s1; s1' = n1 x − d1 y + s2;
/// s2' = n2 x − d2 y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    pub n: [f64; 3],
    pub d: [f64; 2],
}

impl Biquad {
    /// Tustin transform of `(b2 s² + b1 s + b0)/(a2 s² + a1 s + a0)` at sample time `ts`.
    pub fn tustin(b: [f64; 3], a: [f64; 3], ts: f64) -> Self {
        let k = 2.0 / ts;
        let k2 = k * k;
        let [b0, b1, b2] = b;
        let [a0, a1, a2] = a;
        let n = [
            b2 * k2 + b1 * k + b0,
            2.0 * (b0 - b2 * k2),
            b2 * k2 - b1 * k + b0,
        ];
        let d = [
            a2 * k2 + a1 * k + a0,
            2.0 * (a0 - a2 * k2),
            a2 * k2 - a1 * k + a0,
        ];
        Biquad {
            n: [n[0] / d[0], n[1] / d[0], n[2] / d[0]],
            d: [d[1] / d[0], d[2] / d[0]],
        }
    }

    /// Tustin transform of the first-order `(b1 s + b0)/(a1 s + a0)` (`b = [b0, b1, _]`).
    pub fn tustin1(b: [f64; 3], a: [f64; 3], ts: f64) -> Self {
        let k = 2.0 / ts;
        let n = [b[1] * k + b[0], b[0] - b[1] * k];
        let d = [a[1] * k + a[0], a[0] - a[1] * k];
        Biquad {
            n: [n[0] / d[0], n[1] / d[0], 0.0],
            d: [d[1] / d[0], 0.0],
        }
    }
}

/// Continuous frequency response of `(b2 s² + b1 s + b0)/(a2 s² + a1 s + a0)` at s = jω.
fn cont_response(b: [f64; 3], a: [f64; 3], w: f64) -> Complex<f64> {
    let s = Complex::new(0.0, w);
    (s * s * b[2] + s * b[1] + b[0]) / (s * s * a[2] + s * a[1] + a[0])
}

/// The discrete controller of one axis with its state.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisController {
    pub gain: f64,
    pub sections: [Biquad; 3],
    pub state: [[f64; 2]; 3],
}

/// Design knobs shared by the axes.
#[derive(Debug, Clone, Copy)]
pub struct Design {
    pub lead_ratio: f64,
    pub int_ratio: f64,
    pub lp_ratio: f64,
    pub lp_zeta: f64,
}

impl AxisController {
    /// Design for crossover `bw_hz` on the axis G(s) = plant_gain/s² at sample time `ts`.
    pub fn design(bw_hz: f64, plant_gain: f64, d: &Design, ts: f64) -> Self {
        let wc = std::f64::consts::TAU * bw_hz;
        let wi = d.int_ratio * wc;
        let wz = wc / d.lead_ratio;
        let wp = wc * d.lead_ratio;
        let wl = d.lp_ratio * wc;
        let pi = ([wi, 1.0, 0.0], [0.0, 1.0, 0.0]);
        let lead = ([1.0, 1.0 / wz, 0.0], [1.0, 1.0 / wp, 0.0]);
        let lp = ([wl * wl, 0.0, 0.0], [wl * wl, 2.0 * d.lp_zeta * wl, 1.0]);
        let c0 = cont_response(pi.0, pi.1, wc)
            * cont_response(lead.0, lead.1, wc)
            * cont_response(lp.0, lp.1, wc);
        let gain = plant_gain.signum() / (plant_gain.abs() / (wc * wc) * c0.norm());
        AxisController {
            gain,
            sections: [
                Biquad::tustin1(pi.0, pi.1, ts),
                Biquad::tustin1(lead.0, lead.1, ts),
                Biquad::tustin(lp.0, lp.1, ts),
            ],
            state: [[0.0; 2]; 3],
        }
    }

    /// One sample: error in, controller output out.
    #[inline]
    pub fn step(&mut self, e: f64) -> f64 {
        let mut x = self.gain * e;
        for (sec, st) in self.sections.iter().zip(self.state.iter_mut()) {
            let y = sec.n[0] * x + st[0];
            st[0] = sec.n[1] * x - sec.d[0] * y + st[1];
            st[1] = sec.n[2] * x - sec.d[1] * y;
            x = y;
        }
        x
    }

    /// Put the controller at rest (zero error) with constant output `u`: the PI section
    /// (integrator) outputs `u`, the lead and the low-pass pass it at unit DC gain.
    pub fn set_rest_output(&mut self, u: f64) {
        // PI section: input 0, output u.
        let mut x = 0.0;
        let mut y = u;
        for (sec, st) in self.sections.iter().zip(self.state.iter_mut()) {
            st[0] = y - sec.n[0] * x;
            st[1] = sec.n[2] * x - sec.d[1] * y;
            x = y;
            y = u;
        }
    }

    pub fn reset(&mut self) {
        self.state = [[0.0; 2]; 3];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_output_is_a_fixed_point() {
        let d = Design {
            lead_ratio: 3.0,
            int_ratio: 0.15,
            lp_ratio: 6.0,
            lp_zeta: 0.7,
        };
        let mut c = AxisController::design(150.0, 1.0 / 2.25, &d, 1e-4);
        c.set_rest_output(1.7);
        for _ in 0..100 {
            assert!((c.step(0.0) - 1.7).abs() < 1e-12);
        }
    }

    #[test]
    fn crossover_gain_is_one() {
        let d = Design {
            lead_ratio: 3.0,
            int_ratio: 0.15,
            lp_ratio: 6.0,
            lp_zeta: 0.7,
        };
        let g = -0.1 / 2.7e-4;
        let c = AxisController::design(250.0, g, &d, 1e-5);
        assert!(c.gain < 0.0);
        // Discrete response at ωc, times the rigid axis: close to 1 for a fast sample rate.
        let w = std::f64::consts::TAU * 250.0;
        let z = Complex::from_polar(1.0, w * 1e-5);
        let zi = z.inv();
        let mut h = Complex::new(c.gain, 0.0);
        for s in &c.sections {
            h *= (zi * zi * s.n[2] + zi * s.n[1] + s.n[0]) / (zi * zi * s.d[1] + zi * s.d[0] + 1.0);
        }
        let l = h * (g / (w * w));
        assert!((l.norm() - 1.0).abs() < 1e-3, "{}", l.norm());
    }
}
