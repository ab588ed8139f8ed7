//! Criterion benchmarks of the learning laws.
//!
//! * `basis/prepare`: `JΨ`, `A` and its factorisation for a new basis (3×3, L = N, nθ = 12).
//! * `basis/update`: one update `θ_{j+1} = Qθ_j + Le_j` with the cached problem.
//! * `norm_optimal/cg`: one standard norm-optimal update (II.6), Wf = 1e-6·σ̄(J)² (σ̄ ≈ 2.5).
//!
//! Run with `cargo bench -p milc-core --bench learning`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use milc_core::{BasisIlc, NormOptimalIlc, Solver, Weight};

mod common;
use common::operator;

/// nθ = 12 columns, 4 per input channel (smooth signals), lifted one after another.
fn basis(n: usize) -> Vec<f64> {
    let mut psi = vec![0.0; 12 * 3 * n];
    for c in 0..12 {
        let ch = c / 4;
        for t in 0..n {
            let s = t as f64 / n as f64;
            psi[(c * 3 + ch) * n + t] = (std::f64::consts::PI * s * (c % 4 + 1) as f64)
                .sin()
                .powi(3);
        }
    }
    psi
}

fn learning(c: &mut Criterion) {
    let mut group = c.benchmark_group("basis");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_millis(500));
    for &n in &[2_000usize, 100_000] {
        let ilc = BasisIlc::new(
            operator(n),
            Weight::Scalar(1.0),
            Weight::Scalar(1e-12),
            Weight::Scalar(0.0),
        )
        .expect("weights");
        let psi = basis(n);
        let names: Vec<String> = (0..12).map(|k| format!("theta{k}")).collect();
        let e: Vec<f64> = (0..3 * n).map(|q| (q as f64 * 0.01).sin() * 1e-6).collect();
        group.bench_with_input(BenchmarkId::new("prepare", n), &n, |b, _| {
            b.iter(|| {
                ilc.prepare(black_box(psi.clone()), names.clone())
                    .expect("prepare")
            })
        });
        let prob = ilc.prepare(psi.clone(), names.clone()).expect("prepare");
        let theta = [1e-3; 12];
        group.bench_with_input(BenchmarkId::new("update", n), &n, |b, _| {
            b.iter(|| {
                prob.update(black_box(&theta), black_box(&e))
                    .expect("update")
            })
        });
    }
    group.finish();
    let mut group = c.benchmark_group("norm_optimal");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_millis(500));
    let n = 2_000;
    let nilc = NormOptimalIlc::new(
        operator(n),
        Weight::Scalar(1.0),
        Weight::Scalar(1e-6 * 2.5 * 2.5),
        Weight::Scalar(0.0),
        Solver::Cg,
        1e-10,
        None,
    )
    .expect("weights");
    let f = vec![0.0; 3 * n];
    let e: Vec<f64> = (0..3 * n).map(|q| (q as f64 * 0.01).sin()).collect();
    group.bench_function(BenchmarkId::new("cg", n), |b| {
        b.iter(|| nilc.update(black_box(&f), black_box(&e)).expect("update"))
    });
    group.finish();
}

criterion_group!(benches, learning);
criterion_main!(benches);
