"""From measurement to model: multisine experiments, MIMO FRFs, impulse responses, J (App. C).

The paper measures the FRF of the process sensitivity J0 = S0·G with random-phase multisines
and Welch averaging, and takes J from the inverse Fourier transform of FRF data up to half
the Nyquist frequency (Appendix C). This module chains the whole way:

>>> ms = multisine(fs=10e3, n_period=2000, f_min=5, f_max=2500, nu=3, periods=6)
>>> data = run_experiment(plant, ms, reference)            # any plant with .run(r, f)
>>> frf = estimate_frf(data)                                # periodic averaging
>>> J = milc.BlockToeplitz.from_frf(frf.freqs_full, frf.on_grid(), n, fs)

Conventions: ``freqs`` in Hz; ``H`` complex of shape (ny, nu, nf) as python-control's
frequency responses; an FRF is the DTFT of the Markov parameters,
``H(f) = Σ_k h(k) exp(-2πi f k / fs)``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_float_array, as_positive_int, check_finite

__all__ = [
    "FRF",
    "ExperimentData",
    "Multisine",
    "TimeLimitWarning",
    "estimate_frf",
    "frf_welch",
    "impulse_response",
    "multisine",
    "plot_frf",
    "plot_impulse",
    "run_experiment",
    "scan",
]

Design = Literal["orthogonal", "one_at_a_time", "zippered"]


class TimeLimitWarning(UserWarning):
    """The impulse response has not decayed within the window: J will be truncated."""


# ----------------------------------------------------------------------------------------
# Excitation design
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Multisine:
    """A random-phase multisine design for ``nu`` inputs (one period shown per experiment).

    ``lines`` are the excited DFT bins of one period (frequency ``lines * fs / n_period``);
    ``amplitude`` (nu, len(lines)) and ``phase`` (R, nu, len(lines)) give each input's spectrum
    in each of R random-phase realisations; ``mix`` (nmix, nu) multiplies input j in pattern e
    (orthogonal designs use a DFT matrix; one-at-a-time an identity). Experiment ``e`` is
    realisation ``e // nmix`` with pattern ``e % nmix``. ``periods`` steady-state periods follow
    ``transient_periods`` that are discarded by the estimator.
    """

    fs: float
    n_period: int
    lines: NDArray[np.int64]
    amplitude: NDArray[np.float64]
    phase: NDArray[np.float64]
    mix: NDArray[np.complex128]
    periods: int
    transient_periods: int
    design: str
    seed: int
    excited: NDArray[np.bool_] = field(repr=False)

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return int(self.amplitude.shape[0])

    @property
    def realisations(self) -> int:
        """Number of independent random-phase realisations."""
        return int(self.phase.shape[0])

    @property
    def n_experiments(self) -> int:
        """Number of experiments the design needs (realisations × patterns)."""
        return int(self.mix.shape[0] * self.phase.shape[0])

    @property
    def freqs(self) -> NDArray[np.float64]:
        """Excited frequencies in Hz."""
        return self.lines * self.fs / self.n_period

    @property
    def n(self) -> int:
        """Samples per experiment, transients included."""
        return self.n_period * (self.periods + self.transient_periods)

    def period(self, experiment: int = 0) -> NDArray[np.float64]:
        """One period of experiment ``experiment``, shape (n_period, nu)."""
        if not 0 <= experiment < self.n_experiments:
            raise ValueError(
                f"experiment: expected 0 <= experiment < {self.n_experiments}, got {experiment}"
            )
        nf = self.n_period // 2 + 1
        out = np.empty((self.n_period, self.nu))
        real, pattern = divmod(experiment, self.mix.shape[0])
        for j in range(self.nu):
            spec = np.zeros(nf, dtype=complex)
            on = self.excited[j]
            spec[self.lines[on]] = (
                self.mix[pattern, j]
                * self.amplitude[j, on]
                * np.exp(1j * self.phase[real, j, on])
                * (self.n_period / 2)
            )
            out[:, j] = np.fft.irfft(spec, self.n_period)
        return out

    def signal(self, experiment: int = 0) -> NDArray[np.float64]:
        """The whole excitation of one experiment, shape (n, nu): transients + periods."""
        return np.tile(self.period(experiment), (self.periods + self.transient_periods, 1))


def multisine(
    fs: float,
    n_period: int,
    f_min: float,
    f_max: float,
    *,
    nu: int = 1,
    amplitude: float | ArrayLike | Callable[[NDArray[np.float64]], ArrayLike] = 1.0,
    periods: int = 4,
    transient_periods: int = 1,
    design: Design = "orthogonal",
    step: int = 1,
    realisations: int = 1,
    seed: int = 0,
) -> Multisine:
    """Design a random-phase multisine (Schroeder-free, uniformly random phases; seeded).

    Parameters
    ----------
    fs, n_period : sample frequency (Hz) and samples per period; the grid is fs / n_period.
    f_min, f_max : band of excited lines (Hz), 0 < f_min <= f_max < fs/2.
    nu : number of inputs.
    amplitude : the amplitude of each sine (per input channel a scalar, or a function of the
        frequency in Hz returning amplitudes, e.g. to shape the spectrum).
    periods : steady-state periods to record (>= 2 for a noise estimate).
    transient_periods : leading periods discarded by the estimator (>= 0).
    design : how the inputs are separated: ``"orthogonal"`` (nu experiments, all inputs
        excited with a DFT-matrix sign pattern: best SNR), ``"one_at_a_time"`` (nu experiments,
        one input each), ``"zippered"`` (one experiment, input j on every nu-th line; the FRF
        is interpolated between each input's lines).
    step : excite every ``step``-th line of the band.
    realisations : independent random-phase realisations R. With R >= 2 the estimator takes
        the scatter of H between realisations as its noise: it then includes the nonlinear
        distortions (which are coherent from period to period but not between phase
        realisations), the robust method of Pintelon & Schoukens.
    seed : random phases are drawn from ``numpy.random.default_rng(seed)``.
    """
    fs = float(fs)
    n_period = as_positive_int("n_period", n_period)
    nu = as_positive_int("nu", nu)
    step = as_positive_int("step", step)
    periods = as_positive_int("periods", periods)
    if isinstance(transient_periods, bool) or int(transient_periods) != transient_periods or (
        transient_periods < 0
    ):
        raise ValueError(f"transient_periods: expected an integer >= 0, got {transient_periods!r}")
    if not np.isfinite(fs) or fs <= 0:
        raise ValueError(f"fs: expected a positive sample frequency, got {fs}")
    df = fs / n_period
    if not (0 < f_min <= f_max):
        raise ValueError(f"f_min, f_max: expected 0 < f_min <= f_max, got {f_min}, {f_max}")
    if f_max >= fs / 2:
        raise ValueError(f"f_max: {f_max} Hz is not below the Nyquist frequency {fs / 2} Hz")
    lines = np.arange(int(np.ceil(f_min / df)), int(np.floor(f_max / df)) + 1, step)
    lines = lines[(lines > 0) & (lines < n_period / 2)]
    if lines.size == 0:
        raise ValueError(
            f"f_min, f_max: no line of the grid {df:g} Hz lies in [{f_min}, {f_max}] Hz"
        )
    freqs = lines * df
    if callable(amplitude):
        amp1 = np.broadcast_to(np.asarray(amplitude(freqs), dtype=float), freqs.shape)
        amp = np.tile(amp1, (nu, 1))
    else:
        a = np.asarray(amplitude, dtype=float)
        if a.ndim == 0:
            amp = np.full((nu, lines.size), float(a))
        elif a.shape == (nu,):
            amp = np.repeat(a[:, None], lines.size, axis=1)
        else:
            raise ValueError(
                f"amplitude: expected a scalar, one value per input ({nu},) or a function, "
                f"got shape {a.shape}"
            )
    if not np.all(np.isfinite(amp)) or np.any(amp < 0):
        raise ValueError("amplitude: expected finite, non-negative amplitudes")
    rng = np.random.default_rng(seed)
    realisations = as_positive_int("realisations", realisations)
    phase = rng.uniform(0.0, 2 * np.pi, size=(realisations, nu, lines.size))
    excited = np.ones((nu, lines.size), dtype=bool)
    if design == "orthogonal":
        k = np.arange(nu)
        mix = np.exp(-2j * np.pi * np.outer(k, k) / nu)  # DFT matrix: well conditioned
        if nu <= 2:
            mix = mix.real.astype(complex)  # ±1 patterns (Hadamard)
    elif design == "one_at_a_time":
        mix = np.eye(nu, dtype=complex)
    elif design == "zippered":
        mix = np.ones((1, nu), dtype=complex)
        excited = (np.arange(lines.size)[None, :] % nu) == np.arange(nu)[:, None]
    else:
        raise ValueError(
            f"design: expected 'orthogonal', 'one_at_a_time' or 'zippered', got {design!r}"
        )
    return Multisine(
        fs=fs, n_period=n_period, lines=lines, amplitude=amp, phase=phase, mix=mix,
        periods=periods, transient_periods=int(transient_periods), design=design, seed=seed,
        excited=excited,
    )


# ----------------------------------------------------------------------------------------
# Experiments
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExperimentData:
    """Recorded experiments: ``f`` (nexp, n, nu) injected at the feedforward input, ``y``
    (nexp, n, ny) the outputs' response to it, with the design that produced them (or None).

    ``y`` is the measured output, less the output of a baseline run without excitation
    when ``baseline`` (nexp, n, ny) holds those runs (see :func:`run_experiment`).
    """

    f: NDArray[np.float64]
    y: NDArray[np.float64]
    fs: float
    design: Multisine | None = None
    baseline: NDArray[np.float64] | None = None


def scan(n: int, fs: float, velocity: ArrayLike, center: ArrayLike) -> NDArray[np.float64]:
    """A constant-velocity reference (n, channels) for identification on a moving stage:
    ``center + velocity·(t − t_mid)``, at ``center`` halfway through the record.

    Scanning faster than the excitation's own velocity keeps every sample sliding, so
    Coulomb friction is a constant force and the FRF is that of
    ``WireBonder.process_sensitivity(coulomb="sliding")``; give 0 for an axis that holds.
    """
    n = as_positive_int("n", n)
    fs = float(fs)
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs: must be a positive sampling frequency, got {fs}")
    v = np.atleast_1d(as_float_array("velocity", velocity))
    c = np.atleast_1d(as_float_array("center", center))
    if v.ndim != 1 or c.shape != v.shape:
        raise ValueError(
            f"velocity and center: expected two vectors of one length, got {v.shape} and "
            f"{c.shape}"
        )
    check_finite("velocity", v)
    check_finite("center", c)
    t = (np.arange(n) - (n - 1) / 2) / fs
    return c + np.outer(t, v)


def run_experiment(
    plant: Any,
    excitation: Multisine,
    reference: ArrayLike | None = None,
    *,
    baseline: bool | None = None,
    progress: bool = False,
) -> ExperimentData:
    """Inject each experiment of ``excitation`` at the feedforward input of ``plant``.

    ``plant.run(reference, f)`` must return an object with ``.y`` (n, ny). ``reference``
    (n, ny) positions (default: all zeros) is followed during the experiment; it must be the
    same length as the excitation. With a constant reference the recorded output is
    ``y = S0 r + J0 f``, and the estimator discards the transient periods.

    A moving reference keeps friction out of the small-signal dynamics (a stage scanning at
    constant velocity sees Coulomb friction as a constant force, see
    ``WireBonder.process_sensitivity(coulomb="sliding")``), but its own response is not
    periodic. ``baseline=True`` then runs the reference once more per experiment without
    excitation and records ``y − y_baseline``, the response to ``f`` (exact for a linear
    loop; the baseline's noise adds to the noise estimate, and each baseline is a run of
    the plant: a ``WireBonder`` advances its trial counter, hence its noise stream, twice
    per experiment). ``baseline=None`` (default) does this exactly when the reference is not
    constant in time.
    """
    n = excitation.n
    if reference is None:
        r = None
    else:
        r = as_float_array("reference", getattr(reference, "pos", reference))
        if r.ndim != 2 or r.shape[0] != n:
            raise ValueError(f"reference: expected shape ({n}, channels), got {r.shape}")
        check_finite("reference", r)
    if baseline is None:
        baseline = r is not None and bool(np.any(np.ptp(r, axis=0) > 0))
    fs_plant = getattr(plant, "fs", excitation.fs)
    if abs(float(fs_plant) - excitation.fs) > 1e-9 * excitation.fs:
        raise ValueError(
            f"excitation: designed for fs = {excitation.fs} Hz but the plant runs at "
            f"{fs_plant} Hz"
        )
    fs_list, ys, y0s = [], [], []
    it = range(excitation.n_experiments)
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="experiments")
    for e in it:
        f = excitation.signal(e)
        rr = np.zeros((n, f.shape[1])) if r is None else r
        y = np.asarray(plant.run(rr, f).y, dtype=float)
        if baseline:
            y0 = np.asarray(plant.run(rr, np.zeros_like(f)).y, dtype=float)
            y0s.append(y0)
            y = y - y0
        fs_list.append(f)
        ys.append(y)
    return ExperimentData(
        np.stack(fs_list),
        np.stack(ys),
        excitation.fs,
        excitation,
        np.stack(y0s) if baseline else None,
    )


# ----------------------------------------------------------------------------------------
# FRF estimation
# ----------------------------------------------------------------------------------------
def _interp(x: NDArray, xp: NDArray, fp: NDArray) -> NDArray:
    """Linear interpolation; complex values by their real and imaginary parts."""
    if np.iscomplexobj(fp):
        return np.interp(x, xp, fp.real) + 1j * np.interp(x, xp, fp.imag)
    return np.interp(x, xp, fp)


@dataclass(frozen=True)
class FRF:
    """A MIMO frequency response estimate.

    ``freqs`` (nf,) in Hz; ``H`` (ny, nu, nf) complex; ``coherence`` (ny, nu, nf) in [0, 1];
    ``sigma`` (ny, nu, nf) the standard deviation of the estimate of H (noise); ``fs``;
    ``df`` the spacing of the uniform grid the lines live on (``freqs = k * df``).
    """

    freqs: NDArray[np.float64]
    H: NDArray[np.complex128]
    coherence: NDArray[np.float64]
    sigma: NDArray[np.float64]
    fs: float
    df: float

    @property
    def freqs_full(self) -> NDArray[np.float64]:
        """The uniform grid 0, df, …, fs/2 on which :meth:`on_grid` gives H."""
        m = int(round(self.fs / self.df))
        return np.arange(m // 2 + 1) * self.df

    def on_grid(self) -> NDArray[np.complex128]:
        """H on :attr:`freqs_full`: lines between measured ones are interpolated (real and
        imaginary parts), below the first line H is held at the first line's value, above the
        last it is zero (an impulse response then needs a cutoff below the last line)."""
        grid = self.freqs_full
        ny, nu, _ = self.H.shape
        out = np.zeros((ny, nu, grid.size), dtype=complex)
        top = grid <= self.freqs[-1] + 1e-9 * self.df
        for i in range(ny):
            for j in range(nu):
                h = self.H[i, j]
                out[i, j, top] = _interp(grid[top], self.freqs, h)
        out[:, :, 0] = out[:, :, 0].real
        return out


def estimate_frf(data: ExperimentData) -> FRF:
    """FRF of J0 from periodic multisine experiments (averaging over steady-state periods).

    Per excited line k and period p the DFTs U_p(k) (nu × nexp) and Y_p(k) (ny × nexp) are
    averaged over periods; then H(k) = Ȳ(k) Ū(k)⁺ (exact for one-at-a-time and orthogonal
    designs). The period-to-period scatter gives the noise: σ_H² = Σ_e σ²_Ȳ |(Ū⁺)_e|², the
    variance of the averaged estimate; with R >= 2 phase realisations, H is averaged over them
    and σ_H² is their scatter / R, which also holds the nonlinear distortions (periodic
    averaging alone cannot see those: they repeat from period to period). The coherence of
    each element is the signal-to-noise ratio of one of the M averaged estimates (M = P
    periods, or R realisations), γ²_ij = |H_ij|² / (|H_ij|² + M σ²_ij): 1 for noise-free
    linear data, → 0 for an element buried in noise or distortion.
    """
    ms = data.design
    if ms is None:
        raise ValueError("data: estimate_frf needs experiments from a Multisine design")
    nexp, n, nu = data.f.shape
    if data.y.shape[:2] != (nexp, n):
        raise ValueError(
            f"data.y: expected shape ({nexp}, {n}, ny) to match data.f, got {data.y.shape}"
        )
    for name, a in (("data.f", data.f), ("data.y", data.y)):
        if not np.all(np.isfinite(a)):
            e, t, c = (int(v) for v in np.argwhere(~np.isfinite(a))[0])
            raise ValueError(f"{name} is not finite in experiment {e} at sample {t}, channel {c}")
    P, T, N = ms.periods, ms.transient_periods, ms.n_period
    if n != N * (P + T):
        raise ValueError(
            f"data: expected {N * (P + T)} samples per experiment for this design, got {n}"
        )
    if P < 2:
        raise ValueError(f"periods: at least 2 steady-state periods are needed, got {P}")
    ny = data.y.shape[2]
    lines = ms.lines

    def spectra(x: NDArray[np.float64]) -> NDArray[np.complex128]:
        # (nexp, P, N, ch) -> (P, ch, nexp, lines)
        per = x[:, T * N :, :].reshape(nexp, P, N, x.shape[2])
        X = np.fft.rfft(per, axis=2)[:, :, lines, :]
        return np.transpose(X, (1, 3, 0, 2))

    U = spectra(data.f)
    Y = spectra(data.y)
    Um, Ym = U.mean(axis=0), Y.mean(axis=0)  # (ch, nexp, nl)
    varY = Y.var(axis=0, ddof=1).real / P  # variance of the period average
    nl = lines.size
    R = ms.realisations
    nmix = ms.mix.shape[0]
    Hr = np.zeros((R, ny, nu, nl), dtype=complex)
    sig = np.zeros((ny, nu, nl))
    excited = ms.excited
    for r in range(R):
        ex = slice(r * nmix, (r + 1) * nmix)
        for k in range(nl):
            on = excited[:, k]
            pinv = np.linalg.pinv(Um[on, ex, k])  # (nmix, nu_on)
            Hr[r][:, on, k] = Ym[:, ex, k] @ pinv
            sig[:, on, k] += varY[:, ex, k] @ (np.abs(pinv) ** 2)
    H = Hr.mean(axis=0)
    if R >= 2:
        # scatter between phase realisations: noise and nonlinear distortion
        sig = np.sqrt(np.sum(np.abs(Hr - H) ** 2, axis=0) / (R - 1) / R)
        m_avg = R
    else:
        sig = np.sqrt(sig)
        m_avg = P
    h2 = np.abs(H) ** 2
    coh = h2 / np.maximum(h2 + m_avg * sig**2, 1e-300)
    freqs = lines * ms.fs / N
    if ms.design == "zippered":
        # each input is known on its own lines only: interpolate across the others
        for j in range(nu):
            on = excited[j]
            for i in range(ny):
                for arr in (H, sig, coh):
                    arr[i, j] = _interp(freqs, freqs[on], arr[i, j, on])
    return FRF(freqs, H, np.clip(coh, 0.0, 1.0), sig, ms.fs, ms.fs / N)


def frf_welch(
    f: ArrayLike,
    y: ArrayLike,
    fs: float,
    *,
    nperseg: int = 1024,
    window: str = "hann",
    noverlap: int | None = None,
) -> FRF:
    """H1 estimate of a MIMO FRF from arbitrary excitation with Welch averaging.

    Cross spectra with :func:`scipy.signal.csd`: H(f) = S_yf(f) S_ff(f)⁻¹ (H1). The coherence
    is the multiple coherence of each output (repeated over inputs); the noise is the random
    error of H1, σ ≈ |H| √((1 − γ²) / (2 γ² n_avg)) (Bendat & Piersol).
    ``f`` (n, nu) excitation, ``y`` (n, ny) response.
    """
    from scipy.signal import csd

    fa = as_float_array("f", f)
    ya = as_float_array("y", y)
    if fa.ndim != 2 or ya.ndim != 2 or fa.shape[0] != ya.shape[0]:
        raise ValueError(
            f"f, y: expected shapes (n, nu) and (n, ny) with the same n, got {fa.shape}, "
            f"{ya.shape}"
        )
    check_finite("f", fa)
    check_finite("y", ya)
    nperseg = as_positive_int("nperseg", nperseg)
    if nperseg > fa.shape[0]:
        raise ValueError(f"nperseg: {nperseg} exceeds the record length {fa.shape[0]}")
    nu, ny = fa.shape[1], ya.shape[1]
    kw = dict(fs=fs, window=window, nperseg=nperseg, noverlap=noverlap, detrend=False)
    freqs, _ = csd(fa[:, 0], fa[:, 0], **kw)
    Sff = np.zeros((freqs.size, nu, nu), dtype=complex)
    Syf = np.zeros((freqs.size, ny, nu), dtype=complex)
    Syy = np.zeros((freqs.size, ny))
    for a in range(nu):
        for b in range(nu):
            Sff[:, a, b] = csd(fa[:, a], fa[:, b], **kw)[1]
    for i in range(ny):
        Syy[:, i] = csd(ya[:, i], ya[:, i], **kw)[1].real
        for b in range(nu):
            # csd(x, y) = E[conj(X) Y]: S_{f_b, y_i}; H1 uses S_yf with the same convention
            Syf[:, i, b] = csd(fa[:, b], ya[:, i], **kw)[1]
    H = np.zeros((ny, nu, freqs.size), dtype=complex)
    coh = np.zeros((ny, nu, freqs.size))
    ok = np.linalg.cond(Sff) < 1e12
    for k in np.flatnonzero(ok):
        # S_fy = E[conj(F) Y] (nu × ny) = S_ff H^T with S_ff[a, b] = E[conj(F_a) F_b]
        Hk = np.linalg.solve(Sff[k], Syf[k].T).T
        H[:, :, k] = Hk
        coh_out = np.einsum("ib,ba,ia->i", Hk, Sff[k].T, Hk.conj()).real / np.maximum(
            Syy[k], 1e-300
        )
        coh[:, :, k] = np.clip(coh_out, 0, 1)[:, None]
    nstep = nperseg - (nperseg // 2 if noverlap is None else noverlap)
    n_avg = max(1, 1 + (fa.shape[0] - nperseg) // nstep)
    sig = np.abs(H) * np.sqrt((1 - coh) / np.maximum(2 * coh * n_avg, 1e-300))
    sig[:, :, ~ok] = np.inf
    return FRF(freqs, H, coh, sig, float(fs), float(freqs[1] - freqs[0]))


# ----------------------------------------------------------------------------------------
# Impulse response
# ----------------------------------------------------------------------------------------
def _check_grid(freqs: ArrayLike, H: ArrayLike, fs: float) -> tuple[NDArray, NDArray, int]:
    fr = as_float_array("freqs", freqs)
    h = np.asarray(H)
    if h.ndim == 1:
        h = h[None, None, :]
    if h.ndim != 3:
        raise ValueError(f"H: expected shape (ny, nu, nf), got {h.shape}")
    if fr.ndim != 1 or fr.shape[0] != h.shape[2]:
        raise ValueError(
            f"freqs: expected shape ({h.shape[2]},) to match H's last axis, got {fr.shape}"
        )
    if not np.all(np.isfinite(h)):
        i, j, k = (int(v) for v in np.argwhere(~np.isfinite(h))[0])
        raise ValueError(f"H is not finite at [{i}, {j}, {k}] ({fr[k]} Hz)")
    if fr.size < 2 or fr[0] != 0.0:
        raise ValueError("freqs: expected a uniform grid starting at 0 Hz with >= 2 points")
    df = fr[1] - fr[0]
    if df <= 0 or not np.allclose(np.diff(fr), df, rtol=1e-9, atol=1e-12 * fs):
        raise ValueError("freqs: the grid is not uniform (use FRF.on_grid() to resample)")
    if fr[-1] > fs / 2 * (1 + 1e-12):
        raise ValueError(f"freqs: the grid ends at {fr[-1]} Hz, above fs/2 = {fs / 2} Hz")
    m = fs / df
    if abs(m - round(m)) > 1e-6 * m:
        raise ValueError(f"freqs: fs / df = {m} is not an integer number of samples")
    return fr, h.astype(complex), int(round(m))


def impulse_response(
    freqs: ArrayLike,
    H: ArrayLike,
    fs: float,
    *,
    f_max: float | None = None,
    taper: float = 0.25,
    n_noncausal: int | None = None,
    length: int | None = None,
    warn: bool = True,
) -> tuple[NDArray[np.float64], int]:
    """Markov parameters from an FRF by inverse FFT, using data up to ``f_max`` (App. C).

    ``H`` (ny, nu, nf) on the uniform grid ``freqs = 0, df, …`` (Hz, at most fs/2). The FRF is
    multiplied by a raised-cosine taper that is 1 up to ``(1 - taper)·f_max`` and 0 from
    ``f_max`` on (default fs/4, the paper's "half the Nyquist frequency"), not a brick wall;
    then ``h = irfft(H, M)`` with M = fs/df. Negative lags wrap to the end of the window and
    are returned first: the result is ``(markov, start)`` with ``markov`` (ny, nu, L),
    ``markov[..., k] = h(start + k)``, lags ``-n_noncausal … length - n_noncausal - 1``
    (defaults: M/8 non-causal lags, length M).

    Emits :class:`TimeLimitWarning` when more than 1e-3 of a block's response energy lies in
    the middle eighth of the window (the response has not decayed: use a finer frequency
    grid); blocks with less than 1 % of the strongest block's energy are not checked.
    """
    fs = float(fs)
    if not np.isfinite(fs) or fs <= 0:
        raise ValueError(f"fs: expected a positive sample frequency, got {fs}")
    fr, h, m = _check_grid(freqs, H, fs)
    f_max = fs / 4 if f_max is None else float(f_max)
    if not 0 < f_max <= fs / 2:
        raise ValueError(f"f_max: expected 0 < f_max <= fs/2 = {fs / 2} Hz, got {f_max}")
    if not 0 <= taper < 1:
        raise ValueError(f"taper: expected 0 <= taper < 1, got {taper}")
    full = np.zeros(h.shape[:2] + (m // 2 + 1,), dtype=complex)
    full[:, :, : fr.size] = h
    grid = np.arange(m // 2 + 1) * fs / m
    f_lo = (1 - taper) * f_max
    w = np.where(grid <= f_lo, 1.0, 0.0)
    if taper > 0:
        band = (grid > f_lo) & (grid < f_max)
        w[band] = 0.5 * (1 + np.cos(np.pi * (grid[band] - f_lo) / (f_max - f_lo)))
    full *= w
    full[:, :, 0] = full[:, :, 0].real
    if m % 2 == 0:
        full[:, :, -1] = full[:, :, -1].real
    hh = np.fft.irfft(full, m, axis=2)
    n_nc = m // 8 if n_noncausal is None else int(n_noncausal)
    length = m if length is None else as_positive_int("length", length)
    if not 0 <= n_nc < m or length > m or n_nc > length:
        raise ValueError(
            f"n_noncausal, length: expected 0 <= n_noncausal <= length <= {m}, got {n_nc}, "
            f"{length}"
        )
    if warn:
        energy = np.sum(hh**2, axis=2)
        mid = np.sum(hh[:, :, m // 2 - m // 16 : m // 2 + m // 16] ** 2, axis=2)
        # blocks with < 1 % of the strongest block's energy are weak couplings whose estimate
        # is mostly noise (spread over all lags): they do not decide time-limitedness
        strong = energy >= 1e-2 * energy.max()
        frac = np.max(np.where(strong, mid / np.maximum(energy, 1e-300), 0.0))
        if frac > 1e-3:
            warnings.warn(
                f"impulse response has not decayed: {frac:.1e} of its energy lies in the middle "
                "of the window (the FRF grid is too coarse for a time-limited response)",
                TimeLimitWarning,
                stacklevel=2,
            )
    idx = (np.arange(length) - n_nc) % m
    return np.ascontiguousarray(hh[:, :, idx]), -n_nc


# ----------------------------------------------------------------------------------------
# Plots (Figures C.1–C.3 style)
# ----------------------------------------------------------------------------------------
_AXES = ("x", "y", "z")


def _finish(fig, axs, legend: bool, title: str, path: str | None):
    """Shared tail of the plots: legend in the first panel, title, layout, optional PNG."""
    if legend:
        axs[0, 0].legend(fontsize=6)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=120)
    return fig


def plot_frf(frf: FRF, *, true: FRF | None = None, labels=_AXES, path: str | None = None):
    """The ny×nu Bode magnitude matrix with coherence underneath each panel (Fig. C.1–C.2)."""
    import matplotlib.pyplot as plt

    ny, nu, _ = frf.H.shape
    fig, axs = plt.subplots(ny, nu, figsize=(3.2 * nu, 2.6 * ny), sharex=True, squeeze=False)
    ref = np.max(np.abs(frf.H))
    pos = frf.freqs > 0  # a log axis
    for i in range(ny):
        for j in range(nu):
            ax = axs[i, j]
            ax.semilogx(frf.freqs[pos], 20 * np.log10(np.abs(frf.H[i, j, pos]) / ref + 1e-300),
                        lw=1, label="estimate")
            if true is not None:
                ax.semilogx(true.freqs[true.freqs > 0],
                            20 * np.log10(np.abs(true.H[i, j, true.freqs > 0]) / ref + 1e-300),
                            "k--", lw=0.8, label="true")
            ax2 = ax.twinx()
            ax2.semilogx(frf.freqs[pos], frf.coherence[i, j, pos],
                         color="tab:orange", lw=0.6, alpha=0.7)
            ax2.set_ylim(0, 1.05)
            if j == nu - 1:
                ax2.set_ylabel("coherence", color="tab:orange", fontsize=7)
            ax2.tick_params(labelsize=6)
            ax.set_title(f"{labels[i % len(labels)]} ← f{labels[j % len(labels)]}", fontsize=8)
            ax.grid(True, which="both", lw=0.3)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel("|J0| [dB, normalised]", fontsize=7)
            if i == ny - 1:
                ax.set_xlabel("frequency [Hz]", fontsize=7)
    title = f"FRF of the process sensitivity (0 dB = {ref:.3g} m/N)"
    return _finish(fig, axs, true is not None, title, path)


def plot_impulse(markov: ArrayLike, start: int, fs: float, *, true: ArrayLike | None = None,
                 true_start: int = 0, labels=_AXES, path: str | None = None):
    """The ny×nu impulse responses, normalised, time in ms (Fig. C.3 style)."""
    import matplotlib.pyplot as plt

    m = np.asarray(markov)
    ny, nu, L = m.shape
    t = (start + np.arange(L)) / fs * 1e3
    ref = np.max(np.abs(m))
    fig, axs = plt.subplots(ny, nu, figsize=(3.2 * nu, 2.4 * ny), sharex=True, squeeze=False)
    for i in range(ny):
        for j in range(nu):
            ax = axs[i, j]
            ax.plot(t, m[i, j] / ref, lw=0.9, label="from FRF")
            if true is not None:
                tt = np.asarray(true)
                ax.plot((true_start + np.arange(tt.shape[2])) / fs * 1e3, tt[i, j] / ref,
                        "k--", lw=0.7, label="true")
            ax.set_title(f"{labels[i % len(labels)]} ← f{labels[j % len(labels)]}", fontsize=8)
            ax.grid(True, lw=0.3)
            ax.tick_params(labelsize=7)
            if i == ny - 1:
                ax.set_xlabel("time [ms]", fontsize=7)
    title = f"impulse responses (normalised by {ref:.3g} m/N)"
    return _finish(fig, axs, true is not None, title, path)
