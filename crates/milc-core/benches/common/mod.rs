//! The 3×3 stage loops the learning benchmarks and the profiling example share.

use milc_core::{BlockToeplitz, Method};

/// Damped second-order loops (ζ ≈ 0.3, 40–70 Hz at 10 kHz) on the diagonal, 5 % coupling.
pub fn operator(n: usize) -> BlockToeplitz {
    let ts = 1e-4;
    let mut m = vec![0.0; 9 * n];
    for i in 0..3 {
        for j in 0..3 {
            let (fnat, zeta, gain) = match (i, j) {
                (a, b) if a == b => (40.0 + 15.0 * a as f64, 0.3, 1.0),
                _ => (60.0, 0.3, 0.05),
            };
            let w = 2.0 * std::f64::consts::PI * fnat;
            let wd = w * (1.0f64 - zeta * zeta).sqrt();
            for k in 0..n {
                let t = k as f64 * ts;
                m[(i * 3 + j) * n + k] =
                    gain * ts * w * w / wd * (-zeta * w * t).exp() * (wd * t).sin();
            }
        }
    }
    BlockToeplitz::new(m, 3, 3, n, n, 0, Method::Auto).expect("valid operator")
}
