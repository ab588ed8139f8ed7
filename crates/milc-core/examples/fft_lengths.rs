//! Times real FFTs of 7-smooth lengths near powers of two, to choose transform lengths.
//! Run: `cargo run --release -p milc-core --example fft_lengths`

use std::time::Instant;

use realfft::RealFftPlanner;

fn main() {
    let mut planner = RealFftPlanner::<f64>::new();
    for &p in &[
        3920usize, 4000, 4050, 4096, 7840, 8000, 8192, 19600, 20000, 20480, 32768,
    ] {
        let r2c = planner.plan_fft_forward(p);
        let mut x = vec![0.5; p];
        let mut y = r2c.make_output_vec();
        let mut s = r2c.make_scratch_vec();
        let reps = (4_000_000 / p).max(10);
        let mut best = f64::INFINITY;
        for _ in 0..5 {
            let t = Instant::now();
            for _ in 0..reps {
                r2c.process_with_scratch(&mut x, &mut y, &mut s).unwrap();
            }
            best = best.min(t.elapsed().as_secs_f64() / reps as f64);
        }
        println!(
            "{p:6}: {:8.2} µs  ({:.2} ns/point)",
            best * 1e6,
            best * 1e9 / p as f64
        );
    }
}
