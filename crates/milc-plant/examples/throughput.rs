//! Closed-loop throughput of the realistic wire bonder (RK4, 2 substeps), pure Rust.
//! Run: cargo run --release -p milc-plant --example throughput

use milc_plant::{Fidelity, InputMode, Params, WireBonder};
use std::time::Instant;

fn main() {
    // Optional overrides for experiments, e.g. MILC_PLANT_TOML="noise_on = false".
    let p = match std::env::var("MILC_PLANT_TOML") {
        Ok(t) => Params::default()
            .override_toml(&t)
            .expect("valid TOML overrides"),
        Err(_) => Params::default(),
    };
    let w = WireBonder::new(p, Fidelity::Realistic, InputMode::Force, 0)
        .expect("default parameters are valid");
    let n = 2_000_000;
    let z = w.equilibrium_z();
    let r: Vec<f64> = (0..n)
        .flat_map(|k| {
            let t = (k % 800) as f64 / 800.0;
            let s = (std::f64::consts::TAU * t).sin();
            [1.5e-3 * (1.0 - s), 1e-3 * s, z + 1e-3 * s]
        })
        .collect();
    let f = vec![0.0; r.len()];
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t0 = Instant::now();
        let out = w.run(&r, &f, 0).expect("stable");
        best = best.min(t0.elapsed().as_secs_f64());
        std::hint::black_box(out);
    }
    println!(
        "{:.3} M samples/s ({:.0} ns/sample)",
        n as f64 / best / 1e6,
        best / n as f64 * 1e9
    );
}
