//! Criterion benchmarks of the lifted block-Toeplitz operator.
//!
//! * `apply` / `apply_transpose`: 3×3 blocks, L = N, N ∈ {10³, 10⁴, 10⁵, 10⁶}.
//! * `crossover`: direct vs FFT at N = 10⁴ for short responses; the measured crossover is
//!   `milc_core::toeplitz::DIRECT_MAX_LEN`.
//!
//! Run with `cargo bench -p milc-core --bench operators` (add `-- crossover` for one group).

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use milc_core::{BlockToeplitz, Method};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random(len: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..len).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// A decaying 3×3 response with a non-causal part: L = n coefficients starting at −n/4.
fn operator(n: usize, len: usize, method: Method) -> BlockToeplitz {
    let mut m = random(9 * len, 1);
    for (q, v) in m.iter_mut().enumerate() {
        let k = (q % len) as f64;
        *v *= (-k / (len as f64 / 8.0 + 1.0)).exp();
    }
    let start = -((len / 4) as i64);
    BlockToeplitz::new(m, 3, 3, len, n, start, method).expect("valid operator")
}

fn products(c: &mut Criterion) {
    let mut group = c.benchmark_group("apply");
    for &n in &[1_000usize, 10_000, 100_000, 1_000_000] {
        let op = operator(n, n, Method::Fft);
        let u = random(3 * n, 2);
        let mut y = vec![0.0; 3 * n];
        if n >= 100_000 {
            group
                .sample_size(10)
                .measurement_time(Duration::from_secs(8));
        }
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("J_u", n), &n, |b, _| {
            b.iter(|| op.apply_into(black_box(&u), &mut y, false))
        });
        group.bench_with_input(BenchmarkId::new("Jt_e", n), &n, |b, _| {
            b.iter(|| op.apply_into(black_box(&u), &mut y, true))
        });
    }
    group.finish();
}

fn crossover(c: &mut Criterion) {
    let mut group = c.benchmark_group("crossover");
    group
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));
    let n = 10_000;
    let u = random(3 * n, 3);
    let mut y = vec![0.0; 3 * n];
    for &len in &[8usize, 16, 32, 48, 64, 96, 128, 256] {
        for method in [Method::Direct, Method::Fft] {
            let op = operator(n, len, method);
            group.bench_with_input(BenchmarkId::new(method.name(), len), &len, |b, _| {
                b.iter(|| op.apply_into(black_box(&u), &mut y, false))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, products, crossover);
criterion_main!(benches);
