//! Times JΨ and the basis-ILC preparation at N = 2000 (page faults, FFTs, Gram).
//! Run: `cargo run --release -p milc-core --example prof_prepare`
use milc_core::{BasisIlc, Weight};
use std::time::Instant;

#[path = "../benches/common/mod.rs"]
mod common;

fn main() {
    let n: usize = std::env::var("N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000);
    let op = common::operator(n);
    let mut psi = vec![0.0; 12 * 3 * n];
    for c in 0..12 {
        let ch = c / 4;
        for t in 0..n {
            psi[(c * 3 + ch) * n + t] = ((t as f64 / n as f64) * (c % 4 + 1) as f64).sin();
        }
    }
    let best = |f: &mut dyn FnMut()| {
        let mut b = f64::INFINITY;
        for _ in 0..200 {
            let t = Instant::now();
            f();
            b = b.min(t.elapsed().as_secs_f64());
        }
        b * 1e6
    };
    let t_cols = best(&mut || {
        std::hint::black_box(op.apply_columns(&psi, 12, 1).unwrap());
    });
    let t_cols_fresh = best(&mut || {
        let p2 = psi.clone();
        std::hint::black_box(op.apply_columns(&p2, 12, 1).unwrap());
    });
    let t_cols2 = best(&mut || {
        std::hint::black_box(op.apply_columns(&psi, 12, 2).unwrap());
    });
    println!("fresh input {t_cols_fresh:.1}; 12 columns on 2 threads {t_cols2:.1} µs");
    let mut out = vec![0.0; 3 * n];
    let t_one = best(&mut || {
        op.apply_into_seq(&psi[..3 * n], &mut out, false);
    });
    let ilc = BasisIlc::new(
        op.clone(),
        Weight::Scalar(1.0),
        Weight::Scalar(1e-12),
        Weight::Scalar(0.0),
    )
    .unwrap();
    let names: Vec<String> = (0..12).map(|k| format!("theta{k}")).collect();
    let t_prep = best(&mut || {
        std::hint::black_box(ilc.prepare(psi.clone(), names.clone()).unwrap());
    });
    let t_clone = best(&mut || {
        std::hint::black_box(psi.clone());
    });
    println!("fft len {:?}; one column {t_one:.1} µs, 12 columns {t_cols:.1} µs, prepare {t_prep:.1} µs, clone {t_clone:.1} µs", op.fft_len());
}
