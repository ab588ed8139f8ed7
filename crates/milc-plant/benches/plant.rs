//! Criterion benchmarks of the virtual wire bonder.
//!
//! * `plant/run/{rigid,realistic}`: one closed-loop trial of 10 000 samples (1 s at 10 kHz)
//!   along a periodic move, RK4 with 2 substeps; the realistic stage with every effect on.
//! * `plant/process_sensitivity`: J0's 3×3 Markov parameters for n = 3000 (linearisation,
//!   matrix exponentials and 9 pulse responses of the linearised loop).
//!
//! Run with `cargo bench -p milc-plant --bench plant`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use milc_plant::{Coulomb, Fidelity, InputMode, Params, WireBonder};
use nalgebra::Vector3;

fn periodic_move(w: &WireBonder, n: usize) -> Vec<f64> {
    let z = w.equilibrium_z();
    (0..n)
        .flat_map(|k| {
            let s = (std::f64::consts::TAU * (k % 800) as f64 / 800.0).sin();
            [1.5e-3 * (1.0 - s), 1e-3 * s, z + 1e-3 * s]
        })
        .collect()
}

fn bench_plant(c: &mut Criterion) {
    let mut g = c.benchmark_group("plant");
    g.sample_size(20).measurement_time(Duration::from_secs(4));
    for fid in [Fidelity::Rigid, Fidelity::Realistic] {
        let w = WireBonder::new(Params::default(), fid, InputMode::Force, 0)
            .expect("default parameters are valid");
        let r = periodic_move(&w, 10_000);
        let f = vec![0.0; r.len()];
        g.bench_function(format!("run/{}", fid.name()), |b| {
            b.iter(|| black_box(w.run(black_box(&r), &f, 0).expect("stable")))
        });
    }
    let w = WireBonder::new(Params::default(), Fidelity::Realistic, InputMode::Force, 0)
        .expect("default parameters are valid");
    let pos = Vector3::new(0.0, 0.0, w.equilibrium_z());
    g.bench_function("process_sensitivity", |b| {
        b.iter(|| {
            black_box(
                w.process_sensitivity(3000, &pos, Coulomb::Sliding)
                    .expect("stable"),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench_plant);
criterion_main!(benches);
