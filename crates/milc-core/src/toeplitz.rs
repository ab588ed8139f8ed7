//! Matrix-free lifted block-Toeplitz operators (paper IV.1–IV.2).
//!
//! A [`BlockToeplitz`] is built from Markov parameters `markov[i, j, k] = h_ij(start + k)` of
//! shape `(ny, nu, L)` (row-major) for trial length `n`; `start <= 0` gives non-causal
//! coefficients. The lifted matrix it represents is
//!
//! ```text
//! J[i·n + t, j·n + s] = h_ij(t − s),   0 <= t, s < n,
//! ```
//!
//! a truncated finite-time convolution with zero initial and final conditions (IV.1). Lags
//! with `|t − s| >= n` never appear, so coefficients outside `[1 − n, n − 1]` are dropped, and
//! leading/trailing zeros of each block are trimmed.
//!
//! Two engines apply it:
//! * **FFT**: the spectrum of every nonzero block is computed once and cached; a product
//!   transforms each used input channel once, multiply-accumulates per output channel and
//!   inverse-transforms each used output (`nu + ny` transforms per product). `Jᵀ·e` uses the
//!   conjugate spectra. The transform length is the smallest 2^a·3^b·5^c·7^d ≥
//!   `n + max(lag_max, −lag_min)`, which is exactly what rules out circular wrap-around.
//! * **Direct**: one contiguous multiply-add sweep per coefficient; best for short responses.
//!
//! [`Method::Auto`] chooses between them with a measured rule (see
//! [`direct_is_faster`]). Blocks that are identically zero are not stored and cost nothing.

use std::sync::Arc;

use num_complex::Complex64;

use crate::budget;
use crate::error::{check_finite, check_overflow, At, CoreError, Result};
use crate::fft::{
    real_plans, transform_len, with_workspace, FftEngine, FFT_SAFE_MAX, FFT_SAFE_MIN,
    PARALLEL_MIN_FFT_LEN, WORKSPACE,
};
use crate::parallel::{available_threads, par_map, run_spread, threads_for_work};

/// How products with a [`BlockToeplitz`] are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Choose FFT or direct convolution from the measured crossover.
    Auto,
    /// FFT with cached block spectra.
    Fft,
    /// Direct (time-domain) convolution.
    Direct,
}

impl Method {
    /// The names [`Method::parse`] accepts, in the order of the variants.
    pub const NAMES: [&'static str; 3] = ["auto", "fft", "direct"];

    /// Parse `"auto"`, `"fft"` or `"direct"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "auto" => Ok(Method::Auto),
            "fft" => Ok(Method::Fft),
            "direct" => Ok(Method::Direct),
            other => Err(CoreError::invalid(
                "method",
                format!("expected one of {:?}, got {other:?}", Method::NAMES),
            )),
        }
    }

    /// The name accepted by [`Method::parse`].
    pub fn name(self) -> &'static str {
        Method::NAMES[self as usize]
    }
}

/// Crossover between direct and FFT products, measured with `cargo bench --bench operators`
/// (group `crossover`, 3×3 blocks, N = 10⁴; figures in `docs/benchmarks.md`): direct
/// convolution is used while the longest trimmed block response has at most this many
/// coefficients.
pub const DIRECT_MAX_LEN: usize = 12;

/// Largest dense lifted matrix [`BlockToeplitz::try_to_dense`] builds, in bytes.
pub const DENSE_LIMIT_BYTES: u128 = 16 << 30;

/// The rule [`Method::Auto`] uses: direct convolution when every block's trimmed response is
/// short (see [`DIRECT_MAX_LEN`]), or when the trial is so short that transforms cannot pay.
pub fn direct_is_faster(n: usize, max_len: usize) -> bool {
    max_len <= DIRECT_MAX_LEN || n <= 32
}

/// One nonzero block: output `out`, input `inp`, coefficients for lags `lo, lo+1, …` stored at
/// `markov[offset .. offset + len]`.
#[derive(Debug, Clone, Copy)]
struct Kernel {
    out: usize,
    inp: usize,
    lo: i64,
    offset: usize,
    len: usize,
}

#[derive(Debug, Clone)]
enum Engine {
    Direct,
    Fft(FftEngine),
}

/// A lifted block-Toeplitz operator `J` of shape `(ny·n) × (nu·n)`, applied matrix-free.
///
/// Lifted vectors are channel-major: `u[j·n + s]` is input channel `j` at sample `s`.
#[derive(Debug, Clone)]
pub struct BlockToeplitz {
    ny: usize,
    nu: usize,
    n: usize,
    start: i64,
    len: usize,
    markov: Arc<Vec<f64>>,
    kernels: Vec<Kernel>,
    engine: Engine,
}

impl BlockToeplitz {
    /// Build `J` from Markov parameters `markov` (row-major `(ny, nu, len)`,
    /// `markov[(i·nu + j)·len + k] = h_ij(start + k)`) for trial length `n`.
    ///
    /// Errors: a shape mismatch, an empty dimension, `n == 0`, or a non-finite coefficient.
    pub fn new(
        markov: Vec<f64>,
        ny: usize,
        nu: usize,
        len: usize,
        n: usize,
        start: i64,
        method: Method,
    ) -> Result<Self> {
        crate::parallel::faer_sequential_by_default();
        if ny == 0 || nu == 0 || len == 0 {
            return Err(CoreError::shape(
                "markov",
                "(ny >= 1, nu >= 1, L >= 1)",
                format!("({ny}, {nu}, {len})"),
            ));
        }
        let count = budget::bytes_of(&[ny, nu, len], 1);
        if markov.len() as u128 != count {
            return Err(CoreError::shape(
                "markov",
                format!("{count} values for ({ny}, {nu}, {len})"),
                format!("{} values", markov.len()),
            ));
        }
        if n == 0 {
            return Err(CoreError::invalid(
                "n",
                "the trial length must be >= 1, got 0",
            ));
        }
        if let Some(pos) = markov.iter().position(|v| !v.is_finite()) {
            let (blk, k) = (pos / len, pos % len);
            return Err(CoreError::NonFinite {
                what: "markov".into(),
                at: At::Element(vec![blk / nu, blk % nu, k]),
                value: markov[pos],
            });
        }
        let ni = budget::check_count("n", n as u128)? as i128;
        // the lifted input and output of a product must fit, whatever the engine
        budget::check_bytes("the operator J", budget::bytes_of(&[n, ny + nu], 8), || {
            format!("input and output signals of {n} samples, {nu} + {ny} channels")
        })?;
        let (start_w, len_w) = (i128::from(start), len as i128);
        let mut kernels = Vec::new();
        for i in 0..ny {
            for j in 0..nu {
                let base = (i * nu + j) * len;
                // k such that the lag start + k lies in [1 - n, n - 1] (in i128: no overflow)
                let k_lo = (1 - ni - start_w).max(0);
                let k_hi = (ni - 1 - start_w).min(len_w - 1);
                if k_lo > k_hi {
                    continue;
                }
                let row = &markov[base..base + len];
                let (k_lo, k_hi) = (k_lo as usize, k_hi as usize);
                let first = (k_lo..=k_hi).find(|&k| row[k] != 0.0);
                let Some(first) = first else { continue };
                let last = (first..=k_hi)
                    .rev()
                    .find(|&k| row[k] != 0.0)
                    .unwrap_or(first);
                kernels.push(Kernel {
                    out: i,
                    inp: j,
                    // within [1 - n, n - 1], so it fits i64
                    lo: (start_w + first as i128) as i64,
                    offset: base + first,
                    len: last - first + 1,
                });
            }
        }
        let mut op = BlockToeplitz {
            ny,
            nu,
            n,
            start,
            len,
            markov: Arc::new(markov),
            kernels,
            engine: Engine::Direct,
        };
        op.engine = op.make_engine(method)?;
        Ok(op)
    }

    fn make_engine(&self, method: Method) -> Result<Engine> {
        let max_len = self.kernels.iter().map(|k| k.len).max().unwrap_or(0);
        let use_direct = match method {
            Method::Direct => true,
            Method::Fft => false,
            Method::Auto => direct_is_faster(self.n, max_len),
        };
        if use_direct || self.kernels.is_empty() {
            return Ok(Engine::Direct);
        }
        let lag_max = self
            .kernels
            .iter()
            .map(|k| k.lo + k.len as i64 - 1)
            .max()
            .unwrap_or(0);
        let lag_min = self.kernels.iter().map(|k| k.lo).min().unwrap_or(0);
        let need = self.n + lag_max.max(-lag_min).max(0) as usize;
        // the cached spectra and a product's workspace, checked before the length is
        // planned (p >= need) and again with the planned length
        let fft_bytes = |p: usize| budget::bytes_of(&[self.kernels.len() + 3, p / 2 + 1], 16);
        let detail = |p: usize| {
            format!(
                "{} block spectra of an FFT of length {p} and a workspace",
                self.kernels.len()
            )
        };
        budget::check_bytes("the operator J", fft_bytes(need), || detail(need))?;
        let p = transform_len(need);
        budget::check_bytes("the operator J", fft_bytes(p), || detail(p))?;
        let (r2c, c2r) = real_plans(p);
        // Coefficients far from 1 (subnormal, or near overflow) are transformed divided by
        // their largest magnitude and the products multiplied back, so that neither the
        // spectra (h/p) nor the products underflow or overflow where the result does not;
        // the largest of the lags a product uses (a tap beyond the trial scales nothing)
        let peak = self
            .kernels
            .iter()
            .flat_map(|k| &self.markov[k.offset..k.offset + k.len])
            .fold(0.0_f64, |m, h| m.max(h.abs()));
        let unscale = if peak > 0.0 && !(FFT_SAFE_MIN..=FFT_SAFE_MAX).contains(&peak) {
            peak
        } else {
            1.0
        };
        let scale = 1.0 / p as f64;
        let threads = if p >= PARALLEL_MIN_FFT_LEN {
            available_threads()
        } else {
            1
        };
        let spectrum = |q: usize| {
            let k = &self.kernels[q];
            let mut buf = vec![0.0; p];
            for (idx, &h) in self.markov[k.offset..k.offset + k.len].iter().enumerate() {
                let lag = k.lo + idx as i64;
                let pos = if lag >= 0 {
                    lag as usize
                } else {
                    (p as i64 + lag) as usize
                };
                buf[pos] = h / unscale * scale;
            }
            let mut scratch = r2c.make_scratch_vec();
            let mut spec = r2c.make_output_vec();
            r2c.process_with_scratch(&mut buf, &mut spec, &mut scratch)
                .expect("buffer lengths come from the plan");
            Arc::new(spec)
        };
        let spectra = par_map(self.kernels.len(), threads, spectrum);
        Ok(Engine::Fft(FftEngine {
            p,
            r2c,
            c2r,
            spectra,
            unscale,
        }))
    }

    /// Number of output channels.
    pub fn ny(&self) -> usize {
        self.ny
    }
    /// Number of input channels.
    pub fn nu(&self) -> usize {
        self.nu
    }
    /// Trial length in samples.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Lag of `markov[.., .., 0]`.
    pub fn start(&self) -> i64 {
        self.start
    }
    /// Number of Markov parameters per block, `L`.
    pub fn len(&self) -> usize {
        self.len
    }
    /// Always false: an operator has at least one coefficient per block.
    pub fn is_empty(&self) -> bool {
        false
    }
    /// The Markov parameters as given, row-major `(ny, nu, L)`.
    pub fn markov(&self) -> &[f64] {
        &self.markov
    }
    /// The engine in use: [`Method::Fft`] or [`Method::Direct`].
    pub fn method(&self) -> Method {
        match self.engine {
            Engine::Direct => Method::Direct,
            Engine::Fft(_) => Method::Fft,
        }
    }
    /// The FFT length, when the FFT engine is in use.
    pub fn fft_len(&self) -> Option<usize> {
        match &self.engine {
            Engine::Fft(e) => Some(e.p),
            Engine::Direct => None,
        }
    }
    /// Number of blocks that are not identically zero (within the trial's lag range).
    pub fn nonzero_blocks(&self) -> usize {
        self.kernels.len()
    }

    /// The trimmed response of block `(i, j)`: the lag of its first coefficient and the
    /// coefficients, or `None` for a zero block.
    pub fn block(&self, i: usize, j: usize) -> Option<(i64, &[f64])> {
        self.kernels
            .iter()
            .find(|k| k.out == i && k.inp == j)
            .map(|k| (k.lo, &self.markov[k.offset..k.offset + k.len]))
    }

    /// The same operator with a different engine (spectra are computed if needed).
    ///
    /// Errors: the FFT engine's spectra would not fit in the memory budget.
    pub fn with_method(&self, method: Method) -> Result<Self> {
        let mut op = self.clone();
        op.engine = op.make_engine(method)?;
        Ok(op)
    }

    /// The block-diagonal part: blocks `(i, j)` with `i != j` set to zero (IV-A).
    pub fn block_diagonal(&self) -> Self {
        let mut markov = (*self.markov).clone();
        for i in 0..self.ny {
            for j in 0..self.nu {
                if i != j {
                    let base = (i * self.nu + j) * self.len;
                    markov[base..base + self.len].fill(0.0);
                }
            }
        }
        let keep: Vec<usize> = (0..self.kernels.len())
            .filter(|&q| self.kernels[q].out == self.kernels[q].inp)
            .collect();
        let kernels = keep.iter().map(|&q| self.kernels[q]).collect();
        let engine = match &self.engine {
            Engine::Direct => Engine::Direct,
            Engine::Fft(e) => Engine::Fft(FftEngine {
                p: e.p,
                r2c: Arc::clone(&e.r2c),
                c2r: Arc::clone(&e.c2r),
                spectra: keep.iter().map(|&q| Arc::clone(&e.spectra[q])).collect(),
                unscale: e.unscale,
            }),
        };
        BlockToeplitz {
            ny: self.ny,
            nu: self.nu,
            n: self.n,
            start: self.start,
            len: self.len,
            markov: Arc::new(markov),
            kernels,
            engine,
        }
    }

    fn check_len(&self, what: &str, data: &[f64], channels: usize, name: &str) -> Result<()> {
        if data.len() != channels * self.n {
            return Err(CoreError::shape(
                what,
                format!(
                    "{} values ({name} = {channels} channels × n = {})",
                    channels * self.n,
                    self.n
                ),
                format!("{} values", data.len()),
            ));
        }
        check_finite(what, data, self.n)
    }

    /// `y = J·u` for a lifted input `u` (length `nu·n`); returns a lifted output (`ny·n`).
    pub fn apply(&self, u: &[f64]) -> Result<Vec<f64>> {
        self.check_len("u", u, self.nu, "nu")?;
        let mut y = vec![0.0; self.ny * self.n];
        self.apply_into(u, &mut y, false);
        check_overflow("J·u", &y, self.n)?;
        Ok(y)
    }

    /// `x = Jᵀ·e` for a lifted output-space vector `e` (length `ny·n`); returns `nu·n` values.
    pub fn apply_transpose(&self, e: &[f64]) -> Result<Vec<f64>> {
        self.check_len("e", e, self.ny, "ny")?;
        let mut x = vec![0.0; self.nu * self.n];
        self.apply_into(e, &mut x, true);
        check_overflow("Jᵀ·e", &x, self.n)?;
        Ok(x)
    }

    /// Unchecked product into `out` (overwritten). `transpose` selects `Jᵀ`.
    /// Lengths must be `nu·n`/`ny·n` (swapped for the transpose); finiteness is not checked.
    /// Long FFT products spread their channel transforms over the available cores.
    pub fn apply_into(&self, x: &[f64], out: &mut [f64], transpose: bool) {
        self.product(x, out, transpose, true, None);
    }

    /// [`apply_into`](Self::apply_into) on the calling thread only (no channel parallelism).
    pub fn apply_into_seq(&self, x: &[f64], out: &mut [f64], transpose: bool) {
        self.product(x, out, transpose, false, None);
    }

    /// `nonzero[c]`, when given, says whether input channel `c` holds a nonzero (the FFT path
    /// skips its own scan for all-zero channels then).
    fn product(
        &self,
        x: &[f64],
        out: &mut [f64],
        transpose: bool,
        parallel: bool,
        nonzero: Option<&[bool]>,
    ) {
        let (n_in, n_out) = if transpose {
            (self.ny, self.nu)
        } else {
            (self.nu, self.ny)
        };
        assert_eq!(x.len(), n_in * self.n, "input length");
        assert_eq!(out.len(), n_out * self.n, "output length");
        match &self.engine {
            Engine::Direct => {
                out.fill(0.0);
                self.direct(x, out, transpose)
            }
            Engine::Fft(e) => {
                let threads = if parallel && e.p >= PARALLEL_MIN_FFT_LEN {
                    available_threads()
                } else {
                    1
                };
                self.fft(e, x, out, n_in, transpose, threads, nonzero)
            }
        }
    }

    fn direct(&self, x: &[f64], out: &mut [f64], transpose: bool) {
        let n = self.n;
        let ni = n as i64;
        for k in &self.kernels {
            let (src, dst) = if transpose {
                (k.out, k.inp)
            } else {
                (k.inp, k.out)
            };
            let xs = &x[src * n..(src + 1) * n];
            let ys = &mut out[dst * n..(dst + 1) * n];
            for (idx, &h) in self.markov[k.offset..k.offset + k.len].iter().enumerate() {
                if h == 0.0 {
                    continue;
                }
                // forward: y[t] += h(lag) x[t - lag];  transpose: y[s] += h(lag) x[s + lag]
                let lag = k.lo + idx as i64;
                let d = if transpose { -lag } else { lag };
                let t0 = d.max(0) as usize;
                let t1 = (ni + d).min(ni) as usize;
                if t1 <= t0 {
                    continue;
                }
                let s0 = (t0 as i64 - d) as usize;
                for (yt, xs) in ys[t0..t1].iter_mut().zip(&xs[s0..s0 + (t1 - t0)]) {
                    *yt += h * xs;
                }
            }
        }
    }

    /// The FFT product: each used, non-zero input channel is transformed once (all-zero
    /// channels, common for basis columns, are skipped), then per output channel the block
    /// spectra are multiply-accumulated and inverse-transformed once. Channels are spread over
    /// `threads` threads; buffers come from a per-thread workspace (short products are
    /// dominated by allocation otherwise).
    fn fft(
        &self,
        e: &FftEngine,
        x: &[f64],
        out: &mut [f64],
        n_in: usize,
        transpose: bool,
        threads: usize,
        nonzero: Option<&[bool]>,
    ) {
        let n = self.n;
        let nf = e.p / 2 + 1;
        let mut used = vec![false; n_in];
        for k in &self.kernels {
            used[if transpose { k.out } else { k.inp }] = true;
        }
        // the spectra of the inputs live in the calling thread's workspace between the phases
        let mut spectra = WORKSPACE.with(|ws| std::mem::take(&mut ws.borrow_mut().spectra));
        spectra.resize(n_in * nf, Complex64::new(0.0, 0.0));
        let have: Vec<bool> = (0..n_in)
            .map(|c| {
                used[c]
                    && nonzero
                        .map_or_else(|| x[c * n..(c + 1) * n].iter().any(|&v| v != 0.0), |z| z[c])
            })
            .collect();
        let forward: Vec<(usize, &mut [Complex64])> = spectra
            .chunks_mut(nf)
            .enumerate()
            .filter(|(c, _)| have[*c])
            .collect();
        run_spread(forward, threads, |(c, spec)| {
            with_workspace(e, |ws| {
                ws.buf[..n].copy_from_slice(&x[c * n..(c + 1) * n]);
                ws.buf[n..].fill(0.0);
                e.r2c
                    .process_with_scratch(&mut ws.buf, spec, &mut ws.scratch)
                    .expect("buffer lengths come from the plan");
            })
        });
        let spectra_ref = &spectra;
        let have = &have;
        let backward: Vec<(usize, &mut [f64])> = out.chunks_mut(n).enumerate().collect();
        run_spread(backward, threads, |(c_out, dst)| {
            with_workspace(e, |ws| {
                // the first contributing block writes the accumulator, the others add to it
                let mut any = false;
                for (q, k) in self.kernels.iter().enumerate() {
                    let (src, dst_ch) = if transpose {
                        (k.out, k.inp)
                    } else {
                        (k.inp, k.out)
                    };
                    if dst_ch != c_out || !have[src] {
                        continue;
                    }
                    let h = &e.spectra[q];
                    let xs = &spectra_ref[src * nf..(src + 1) * nf];
                    let acc = ws.acc.iter_mut().zip(h.iter()).zip(xs);
                    match (transpose, any) {
                        (true, true) => acc.for_each(|((a, hv), xv)| *a += hv.conj() * xv),
                        (true, false) => acc.for_each(|((a, hv), xv)| *a = hv.conj() * xv),
                        (false, true) => acc.for_each(|((a, hv), xv)| *a += hv * xv),
                        (false, false) => acc.for_each(|((a, hv), xv)| *a = hv * xv),
                    }
                    any = true;
                }
                if !any {
                    dst.fill(0.0);
                    return;
                }
                // A real signal's DC and Nyquist bins are real; drop round-off imaginary parts.
                ws.acc[0].im = 0.0;
                if e.p % 2 == 0 {
                    ws.acc[nf - 1].im = 0.0;
                }
                e.c2r
                    .process_with_scratch(&mut ws.acc, &mut ws.buf, &mut ws.scratch)
                    .expect("buffer lengths come from the plan");
                if e.unscale == 1.0 {
                    dst.copy_from_slice(&ws.buf[..n]);
                } else {
                    for (d, b) in dst.iter_mut().zip(&ws.buf[..n]) {
                        *d = b * e.unscale;
                    }
                }
            })
        });
        WORKSPACE.with(|ws| ws.borrow_mut().spectra = spectra);
    }

    /// Apply `J` to `m` lifted input columns stored one after another (`m·nu·n` values);
    /// returns `m·ny·n` values, column by column. Columns are spread over `threads` threads.
    pub fn apply_columns(&self, cols: &[f64], m: usize, threads: usize) -> Result<Vec<f64>> {
        let ni = self.nu * self.n;
        if cols.len() != m * ni {
            return Err(CoreError::shape(
                "columns",
                format!("{} values ({m} columns of nu·n = {ni})", m * ni),
                format!("{} values", cols.len()),
            ));
        }
        check_finite("columns", cols, self.n)?;
        let out = self.apply_columns_unchecked(cols, m, threads);
        check_overflow("J·columns", &out, self.n)?;
        Ok(out)
    }

    /// `J` on every column of an `(n, nu, m)` stack: an `(n, ny, m)` stack (row-major,
    /// `x[(t·nu + r)·m + c]`, the layout of a basis' columns), through [`apply_columns`](Self::apply_columns).
    pub fn apply_stack(&self, x: &[f64], m: usize) -> Result<Vec<f64>> {
        let (n, nu, ny) = (self.n, self.nu, self.ny);
        if x.len() != n * nu * m {
            return Err(CoreError::shape(
                "columns",
                format!("({n}, {nu}, {m})"),
                format!("{} values", x.len()),
            ));
        }
        let mut lifted = vec![0.0; x.len()];
        for t in 0..n {
            for r in 0..nu {
                for c in 0..m {
                    lifted[(c * nu + r) * n + t] = x[(t * nu + r) * m + c];
                }
            }
        }
        let y = self.apply_columns(&lifted, m, threads_for_work(m * ny * n))?;
        let mut out = vec![0.0; n * ny * m];
        for c in 0..m {
            for r in 0..ny {
                for t in 0..n {
                    out[(t * ny + r) * m + c] = y[(c * ny + r) * n + t];
                }
            }
        }
        Ok(out)
    }

    /// [`apply_columns`](Self::apply_columns) for input already validated by the caller:
    /// lengths are asserted, finiteness is not checked.
    pub fn apply_columns_unchecked(&self, cols: &[f64], m: usize, threads: usize) -> Vec<f64> {
        self.columns(cols, m, threads, None)
    }

    /// [`apply_columns_unchecked`](Self::apply_columns_unchecked) with the columns' nonzero
    /// runs known: `runs[col·nu + ch]` is false only if channel `ch` of column `col` is all
    /// zeros (those channels are not transformed, and not scanned again).
    pub fn apply_columns_with_runs(
        &self,
        cols: &[f64],
        m: usize,
        threads: usize,
        runs: &[bool],
    ) -> Vec<f64> {
        assert_eq!(runs.len(), m * self.nu, "runs length");
        self.columns(cols, m, threads, Some(runs))
    }

    fn columns(&self, cols: &[f64], m: usize, threads: usize, runs: Option<&[bool]>) -> Vec<f64> {
        let (ni, no) = (self.nu * self.n, self.ny * self.n);
        assert_eq!(cols.len(), m * ni, "columns length");
        let mut out = vec![0.0; m * no];
        let nu = self.nu;
        let items: Vec<(usize, &mut [f64], &[f64])> = out
            .chunks_mut(no)
            .zip(cols.chunks(ni))
            .enumerate()
            .map(|(c, (o, i))| (c, o, i))
            .collect();
        let nz = |c: usize| runs.map(|r| &r[c * nu..(c + 1) * nu]);
        // one product per column; several columns at once never nest channel threads
        if threads.clamp(1, m.max(1)) == 1 {
            items
                .into_iter()
                .for_each(|(c, o, i)| self.product(i, o, false, true, nz(c)));
        } else {
            run_spread(items, threads, |(c, o, i)| {
                self.product(i, o, false, false, nz(c))
            });
        }
        out
    }

    /// [`to_dense`](Self::to_dense) when the matrix fits in [`DENSE_LIMIT_BYTES`], else a
    /// [`CoreError::TooLarge`] stating the bytes it would need.
    pub fn try_to_dense(&self) -> Result<Vec<f64>> {
        crate::error::checked_len(
            "the dense J",
            &[self.ny, self.n, self.nu, self.n],
            8,
            DENSE_LIMIT_BYTES,
        )?;
        Ok(self.to_dense())
    }

    /// The dense lifted matrix, row-major `(ny·n) × (nu·n)` (IV.2). For tests and small `n`.
    pub fn to_dense(&self) -> Vec<f64> {
        let n = self.n;
        let cols = self.nu * n;
        let mut d = vec![0.0; self.ny * n * cols];
        for k in &self.kernels {
            for (idx, &h) in self.markov[k.offset..k.offset + k.len].iter().enumerate() {
                let lag = k.lo + idx as i64;
                for t in 0..n {
                    let s = t as i64 - lag;
                    if s >= 0 && (s as usize) < n {
                        d[(k.out * n + t) * cols + k.inp * n + s as usize] = h;
                    }
                }
            }
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn siso_small_example() {
        // h(-1) = 1, h(0) = 2, h(1) = 3, n = 3
        let op = BlockToeplitz::new(vec![1.0, 2.0, 3.0], 1, 1, 3, 3, -1, Method::Fft).unwrap();
        let dense = op.to_dense();
        assert_eq!(dense, vec![2.0, 1.0, 0.0, 3.0, 2.0, 1.0, 0.0, 3.0, 2.0]);
        let y = op.apply(&[1.0, 0.0, 0.0]).unwrap();
        let expect = [2.0, 3.0, 0.0];
        for (a, b) in y.iter().zip(expect) {
            assert!((a - b).abs() < 1e-14);
        }
    }

    #[test]
    fn zero_blocks_are_not_stored_and_block_diagonal_drops_coupling() {
        let (ny, nu, len, n) = (3, 3, 4, 5);
        let mut markov = vec![0.0; ny * nu * len];
        markov[0] = 1.0; // (0,0)
        markov[(nu + 2) * len + 1] = 2.0; // (1,2)
        markov[(2 * nu + 2) * len + 3] = -1.0; // (2,2)
        let op = BlockToeplitz::new(markov, ny, nu, len, n, 0, Method::Fft).unwrap();
        assert_eq!(op.nonzero_blocks(), 3);
        let bd = op.block_diagonal();
        assert_eq!(bd.nonzero_blocks(), 2);
        assert!(bd.block(1, 2).is_none());
        assert_eq!(bd.block(2, 2), Some((3, &[-1.0][..])));
        let u: Vec<f64> = (0..nu * n).map(|q| q as f64).collect();
        let y = bd.apply(&u).unwrap();
        let yd = bd.with_method(Method::Direct).unwrap().apply(&u).unwrap();
        for (a, b) in y.iter().zip(&yd) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_input_is_rejected_with_the_culprit_named() {
        let err = BlockToeplitz::new(vec![1.0; 5], 1, 2, 3, 4, 0, Method::Auto).unwrap_err();
        assert!(err.to_string().contains("markov"), "{err}");
        let err = BlockToeplitz::new(vec![1.0; 3], 1, 1, 3, 0, 0, Method::Auto).unwrap_err();
        assert!(err.to_string().contains("n:"), "{err}");
        let err =
            BlockToeplitz::new(vec![1.0, f64::NAN, 0.0], 1, 1, 3, 4, 0, Method::Auto).unwrap_err();
        assert!(err.to_string().contains("[0, 0, 1]"), "{err}");
        let op = BlockToeplitz::new(vec![1.0, 0.5], 1, 1, 2, 4, 0, Method::Auto).unwrap();
        assert!(matches!(op.apply(&[1.0; 3]), Err(CoreError::Shape { .. })));
        let err = op.apply(&[1.0, 2.0, f64::INFINITY, 0.0]).unwrap_err();
        assert_eq!(
            err,
            CoreError::NonFinite {
                what: "u".into(),
                at: At::Signal {
                    channel: 0,
                    sample: 2
                },
                value: f64::INFINITY
            }
        );
        assert!(Method::parse("dense").is_err());
    }

    #[test]
    fn channel_parallel_products_match_direct() {
        let (n, len) = (70_000, 40);
        let markov: Vec<f64> = (0..9 * len).map(|q| ((q * 7 % 19) as f64) - 9.0).collect();
        let fft = BlockToeplitz::new(markov, 3, 3, len, n, -15, Method::Fft).unwrap();
        assert!(fft.fft_len().unwrap() >= PARALLEL_MIN_FFT_LEN);
        let direct = fft.with_method(Method::Direct).unwrap();
        let u: Vec<f64> = (0..3 * n).map(|q| (q as f64 * 0.01).sin()).collect();
        for transpose in [false, true] {
            let mut a = vec![0.0; 3 * n];
            let mut b = vec![0.0; 3 * n];
            let mut c = vec![0.0; 3 * n];
            fft.apply_into(&u, &mut a, transpose);
            fft.apply_into_seq(&u, &mut b, transpose);
            direct.apply_into(&u, &mut c, transpose);
            assert_eq!(a, b);
            for (x, y) in a.iter().zip(&c) {
                assert!((x - y).abs() < 1e-9, "{x} vs {y}");
            }
        }
    }

    #[test]
    fn apply_columns_matches_single_products() {
        let markov: Vec<f64> = (0..2 * 2 * 30).map(|q| ((q % 7) as f64) - 3.0).collect();
        let op = BlockToeplitz::new(markov, 2, 2, 30, 40, -10, Method::Fft).unwrap();
        let m = 5;
        let cols: Vec<f64> = (0..m * 2 * 40).map(|q| (q as f64 * 0.1).sin()).collect();
        for threads in [1, 2, 8] {
            let out = op.apply_columns(&cols, m, threads).unwrap();
            for c in 0..m {
                let y = op.apply(&cols[c * 80..(c + 1) * 80]).unwrap();
                assert_eq!(&out[c * 80..(c + 1) * 80], &y[..]);
            }
        }
    }
}
