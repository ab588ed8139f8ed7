//! FFT machinery of the block-Toeplitz products: the transform-length policy, the planned
//! engine with its cached block spectra, and the per-thread workspace of the products.

use std::fmt;
use std::sync::Arc;

use num_complex::Complex64;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};

/// FFT length from which one product spreads its channel transforms over threads
/// (below it, thread start-up costs more than it saves).
pub const PARALLEL_MIN_FFT_LEN: usize = 1 << 16;

/// The forward and inverse real FFT plans of length `len`, from one planner per process
/// (plans, with their twiddle factors, are made once per length and shared).
pub fn real_plans(len: usize) -> (Arc<dyn RealToComplex<f64>>, Arc<dyn ComplexToReal<f64>>) {
    static PLANNER: std::sync::OnceLock<std::sync::Mutex<RealFftPlanner<f64>>> =
        std::sync::OnceLock::new();
    let planner = PLANNER.get_or_init(|| std::sync::Mutex::new(RealFftPlanner::new()));
    match planner.lock() {
        Ok(mut p) => (p.plan_fft_forward(len), p.plan_fft_inverse(len)),
        Err(_) => {
            let mut p = RealFftPlanner::new();
            (p.plan_fft_forward(len), p.plan_fft_inverse(len))
        }
    }
}

/// The real FFT plans of one length, with the calls every preconditioner makes.
#[derive(Clone)]
pub(crate) struct RealPlans {
    pub(crate) len: usize,
    r2c: Arc<dyn RealToComplex<f64>>,
    c2r: Arc<dyn ComplexToReal<f64>>,
}

impl RealPlans {
    pub(crate) fn new(len: usize) -> Self {
        let (r2c, c2r) = real_plans(len);
        RealPlans { len, r2c, c2r }
    }

    /// Bins of a spectrum: `len/2 + 1`.
    pub(crate) fn bins(&self) -> usize {
        self.len / 2 + 1
    }

    /// One scratch buffer long enough for both directions.
    pub(crate) fn scratch(&self) -> Vec<Complex64> {
        let (f, i) = (self.r2c.get_scratch_len(), self.c2r.get_scratch_len());
        vec![Complex64::new(0.0, 0.0); f.max(i)]
    }

    /// Forward transform of `x` (overwritten) into `out`.
    pub(crate) fn forward(&self, x: &mut [f64], out: &mut [Complex64], scratch: &mut [Complex64]) {
        let need = self.r2c.get_scratch_len();
        self.r2c
            .process_with_scratch(x, out, &mut scratch[..need])
            .expect("buffer lengths come from the plan");
    }

    /// Unnormalised inverse of `spec` (overwritten) into `out`; the imaginary parts a real
    /// sequence cannot have (at bin 0 and, for even lengths, the last) are dropped.
    pub(crate) fn inverse(
        &self,
        spec: &mut [Complex64],
        out: &mut [f64],
        scratch: &mut [Complex64],
    ) {
        spec[0].im = 0.0;
        if self.len % 2 == 0 {
            let last = spec.len() - 1;
            spec[last].im = 0.0;
        }
        let need = self.c2r.get_scratch_len();
        self.c2r
            .process_with_scratch(spec, out, &mut scratch[..need])
            .expect("buffer lengths come from the plan");
    }
}

/// Smallest `m >= p` with `m = 2^a·3^b·5^c·7^d`, `a >= 1` (even lengths suit real FFTs).
pub fn fast_len(p: usize) -> usize {
    let p = p.max(2);
    let mut best = usize::MAX;
    let mut f7 = 1usize;
    while f7 < best {
        let mut f5 = f7;
        while f5 < best {
            let mut f3 = f5;
            while f3 < best {
                let mut f2 = f3 * 2;
                while f2 < p {
                    f2 *= 2;
                }
                best = best.min(f2);
                f3 *= 3;
            }
            f5 *= 5;
        }
        f7 *= 7;
    }
    best
}

/// The FFT length used for products needing at least `need` points: the next power of two
/// when it is at most 30 % longer than the smallest 7-smooth length, else that length.
/// Powers of two are enough faster per point than mixed radices (measured by
/// `cargo run --release -p milc-core --example fft_lengths`, figures in `docs/benchmarks.md`)
/// to win up to a ~1.3× longer transform.
pub fn transform_len(need: usize) -> usize {
    let smooth = fast_len(need);
    let pow2 = need.max(2).next_power_of_two();
    if pow2 as f64 <= 1.3 * smooth as f64 {
        pow2
    } else {
        smooth
    }
}

/// Reusable buffers of the FFT products of [`crate::BlockToeplitz`], one set per thread.
#[derive(Default)]
pub(crate) struct Workspace {
    pub(crate) buf: Vec<f64>,
    pub(crate) acc: Vec<Complex64>,
    pub(crate) scratch: Vec<Complex64>,
    pub(crate) spectra: Vec<Complex64>,
}

thread_local! {
    pub(crate) static WORKSPACE: std::cell::RefCell<Workspace> = std::cell::RefCell::new(Workspace::default());
}

/// Run `f` with this thread's workspace sized for the transforms of `e`.
pub(crate) fn with_workspace<R>(e: &FftEngine, f: impl FnOnce(&mut Workspace) -> R) -> R {
    WORKSPACE.with(|ws| {
        let mut ws = ws.borrow_mut();
        let nf = e.p / 2 + 1;
        ws.buf.resize(e.p, 0.0);
        ws.acc.resize(nf, Complex64::new(0.0, 0.0));
        // one scratch serves both plans: the longer of their two lengths
        let sl = e.r2c.get_scratch_len().max(e.c2r.get_scratch_len());
        ws.scratch.resize(sl, Complex64::new(0.0, 0.0));
        f(&mut ws)
    })
}

/// Coefficient magnitudes within which spectra are computed from the coefficients as they
/// are; outside, from the coefficients divided by the largest one.
pub(crate) const FFT_SAFE_MIN: f64 = 1e-150;
pub(crate) const FFT_SAFE_MAX: f64 = 1e150;

#[derive(Clone)]
pub(crate) struct FftEngine {
    pub(crate) p: usize,
    pub(crate) r2c: Arc<dyn RealToComplex<f64>>,
    pub(crate) c2r: Arc<dyn ComplexToReal<f64>>,
    /// One spectrum per kernel (same order), scaled by 1/p so that products need no rescaling.
    pub(crate) spectra: Vec<Arc<Vec<Complex64>>>,
    /// The largest coefficient's magnitude where the spectra were computed from the
    /// coefficients divided by it (far from 1), else 1: products are multiplied by it.
    pub(crate) unscale: f64,
}

impl fmt::Debug for FftEngine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("FftEngine")
            .field("p", &self.p)
            .field("blocks", &self.spectra.len())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_len_is_smooth_and_minimal() {
        assert_eq!(fast_len(1), 2);
        assert_eq!(fast_len(7), 8);
        assert_eq!(fast_len(11), 12);
        assert_eq!(fast_len(2_000_000), 2_000_000);
        assert_eq!(fast_len(8191), 8192);
        for p in 2..500 {
            let m = fast_len(p);
            assert!(m >= p && m % 2 == 0);
            let mut r = m;
            for f in [2, 3, 5, 7] {
                while r % f == 0 {
                    r /= f;
                }
            }
            assert_eq!(r, 1, "{m} is not 7-smooth");
        }
    }

    #[test]
    fn transform_len_prefers_powers_of_two_when_close() {
        assert_eq!(transform_len(3999), 4096);
        assert_eq!(transform_len(1_999_999), 2_097_152);
        assert_eq!(transform_len(4097), 4116); // 2²·3·7³; 8192 would be 2× longer
        for need in [2usize, 17, 1000, 5001, 65_537] {
            let m = transform_len(need);
            assert!(m >= need && m <= 2 * need.max(2));
        }
    }
}
