"""FRF estimation: periodic averaging of multisine experiments, and Welch H1 for arbitrary
excitation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _milc
from .._validate import as_float_array, as_int, as_positive, check_finite
from ._experiment import ExperimentData

__all__ = ["FRF", "estimate_frf", "frf_welch"]


def _interp(x: NDArray[Any], xp: NDArray[Any], fp: NDArray[Any]) -> NDArray[Any]:
    """Linear interpolation; complex values by their real and imaginary parts."""
    if np.iscomplexobj(fp):
        return np.asarray(np.interp(x, xp, fp.real) + 1j * np.interp(x, xp, fp.imag))
    return np.asarray(np.interp(x, xp, fp))


@dataclass(frozen=True)
class FRF:
    """A MIMO frequency response estimate.

    ``freqs`` (nf,) in Hz; ``H`` (ny, nu, nf) complex; ``coherence`` (ny, nu, nf) in [0, 1];
    ``sigma`` (ny, nu, nf) the standard deviation of the estimate of H (noise); ``fs``;
    ``df`` the spacing of the uniform grid the lines live on (``freqs = k * df``).

    Parameters
    ----------
    freqs : ndarray, shape (nf,)
        Frequencies in Hz.
    H : ndarray of complex, shape (ny, nu, nf)
        The response (output units per input unit).
    coherence : ndarray, shape (ny, nu, nf)
        Coherence in [0, 1].
    sigma : ndarray, shape (ny, nu, nf)
        Standard deviation of the estimate of H.
    fs : float
        Sample rate in Hz.
    df : float
        Spacing of the uniform grid of the lines in Hz.

    Examples
    --------
    >>> import scipy.signal as sig
    >>> from milc import ident
    >>> from milc.plants import ClosedLoop
    >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
    >>> ms = ident.multisine(1000.0, 100, 10.0, 200.0, periods=3)
    >>> frf = ident.estimate_frf(ident.run_experiment(plant, ms))
    >>> frf.H.shape, float(frf.freqs[0]), frf.df
    ((1, 1, 20), 10.0, 10.0)
    """

    freqs: NDArray[np.float64]
    H: NDArray[np.complex128]
    coherence: NDArray[np.float64]
    sigma: NDArray[np.float64]
    fs: float
    df: float

    @property
    def freqs_full(self) -> NDArray[np.float64]:
        """The uniform grid 0, df, …, fs/2 on which :meth:`on_grid` gives H.

        Examples
        --------
        >>> import numpy as np
        >>> from milc import ident
        >>> one = np.ones((1, 1, 2))
        >>> frf = ident.FRF(np.array([10.0, 20.0]), one + 0j, one, 0 * one, 100.0, 10.0)
        >>> frf.freqs_full
        array([ 0., 10., 20., 30., 40., 50.])
        """
        m = int(round(self.fs / self.df))
        return np.arange(m // 2 + 1, dtype=np.float64) * self.df

    def on_grid(self) -> NDArray[np.complex128]:
        """H on :attr:`freqs_full`: lines between measured ones are interpolated (real and
        imaginary parts), below the first line H is held at the first line's value, above the
        last it is zero (an impulse response then needs a cutoff below the last line).

        Returns
        -------
        ndarray of complex, shape (ny, nu, len(freqs_full))
            H on the uniform grid (real at 0 Hz).

        Examples
        --------
        >>> import numpy as np
        >>> from milc import ident
        >>> one = np.ones((1, 1, 2))
        >>> frf = ident.FRF(np.array([10.0, 20.0]), one + 0j, one, 0 * one, 100.0, 10.0)
        >>> frf.on_grid()[0, 0].real
        array([1., 1., 1., 0., 0., 0.])
        """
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
    designs). The period-to-period scatter gives the noise: ``σ_H² = Σ_e σ²_Ȳ |(Ū⁺)_e|²``, the
    variance of the averaged estimate; with R >= 2 phase realisations, H is averaged over them
    and σ_H² is their scatter / R, which also holds the nonlinear distortions (periodic
    averaging alone cannot see those: they repeat from period to period). The coherence of
    each element is the signal-to-noise ratio of one of the M averaged estimates (M = P
    periods, or R realisations), ``γ²_ij = |H_ij|² / (|H_ij|² + M σ²_ij)``: 1 for noise-free
    linear data, → 0 for an element buried in noise or distortion.

    Parameters
    ----------
    data : ExperimentData
        Experiments of a :class:`Multisine` design (:func:`run_experiment`).

    Returns
    -------
    FRF
        H, coherence and σ at the excited lines.

    Raises
    ------
    ValueError
        Data without a design, of shapes that do not match it, not finite, fewer than 2
        steady-state periods, or an excitation that is zero or dependent at a line.

    Examples
    --------
    The FRF of the loop's process sensitivity at 10 Hz against its exact value:

    >>> import scipy.signal as sig
    >>> from milc import ident
    >>> from milc.plants import ClosedLoop
    >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
    >>> ms = ident.multisine(1000.0, 100, 10.0, 200.0, periods=3)
    >>> frf = ident.estimate_frf(ident.run_experiment(plant, ms))
    >>> J0 = np.fft.rfft(plant.process_sensitivity(100).markov[0, 0])[1]
    >>> bool(abs(frf.H[0, 0, 0] - J0) < 1e-9), float(frf.coherence[0, 0, 0])
    (True, 1.0)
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
        for e in range(a.shape[0]):
            check_finite(f"{name}[{e}]", a[e])
    if (nexp, nu) != (ms.n_experiments, ms.nu):
        raise ValueError(
            f"data.f: expected {ms.n_experiments} experiments of {ms.nu} inputs for this "
            f"design, got {nexp} of {nu}"
        )
    P, T, N = ms.periods, ms.transient_periods, ms.n_period
    if n != N * (P + T):
        raise ValueError(
            f"data: expected {N * (P + T)} samples per experiment for this design, got {n}"
        )
    ny, lines = data.y.shape[2], ms.lines
    # the period averages, their scatter and Ȳ·Ū⁺ per line and realisation: the core's
    H, sig, coh = _milc.frf_multisine(
        np.ascontiguousarray(data.f, dtype=np.float64),
        np.ascontiguousarray(data.y, dtype=np.float64),
        N, P, T, [int(k) for k in lines], np.ascontiguousarray(ms.excited, dtype=bool),
        ms.mix.shape[0], float(ms.fs),
    )  # fmt: skip
    excited = ms.excited
    freqs = lines * ms.fs / N
    if ms.design == "zippered":
        # each input is known on its own lines only: interpolate across the others
        for j in range(nu):
            on = excited[j]
            for i in range(ny):
                for arr in (H, sig, coh):
                    arr[i, j] = _interp(freqs, freqs[on], arr[i, j, on])
    return FRF(freqs, H, coh, sig, ms.fs, ms.fs / N)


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

    Cross spectra as :func:`scipy.signal.csd` forms them (``E[conj(X)·Y]``, segments from
    :func:`scipy.signal.get_window`, no detrending): H(f) = S_yf(f) S_ff(f)⁻¹ (H1), where
    S_ff is well conditioned (``milc_core::welch::COND_LIMIT``). The coherence is the
    multiple coherence of each output (repeated over inputs); the noise is the random error
    of H1,
    ``σ ≈ |H| √((1 − γ²) / (2 γ² n_avg))`` (Bendat & Piersol).

    Parameters
    ----------
    f : array_like, shape (n, nu)
        The excitation (input units).
    y : array_like, shape (n, ny)
        The response (output units).
    fs : float
        Sample rate in Hz.
    nperseg : int
        Samples per Welch segment (>= 2, at most n); the grid is fs / nperseg.
    window : str
        The window of :func:`scipy.signal.get_window`.
    noverlap : int, optional
        Overlap of the segments in samples (default nperseg // 2).

    Returns
    -------
    FRF
        H on the grid 0, fs/nperseg, …, fs/2; σ is infinite where the excitation leaves H
        undetermined.

    Raises
    ------
    ValueError
        Shapes that differ, values that are not finite, a segment longer than the record,
        an overlap out of range, an excitation without power or with dependent inputs
        everywhere.

    Examples
    --------
    White noise through a one-sample delay with gain 2:

    >>> import numpy as np
    >>> from milc import ident
    >>> f = np.random.default_rng(0).standard_normal((4096, 1))
    >>> y = 2 * np.roll(f, 1, axis=0)
    >>> frf = ident.frf_welch(f, y, 1000.0, nperseg=256)
    >>> k = 8  # 31.25 Hz
    >>> bool(abs(frf.H[0, 0, k] - 2 * np.exp(-2j * np.pi * frf.freqs[k] / 1000.0)) < 0.05)
    True
    """
    from scipy.signal import get_window

    fa = as_float_array("f", f)
    ya = as_float_array("y", y)
    if fa.ndim != 2 or ya.ndim != 2 or fa.shape[0] != ya.shape[0] or 0 in fa.shape + ya.shape:
        raise ValueError(
            f"f, y: expected shapes (n, nu) and (n, ny) with the same n >= 1 and nu, ny >= 1, "
            f"got {fa.shape}, {ya.shape}"
        )
    check_finite("f", fa)
    check_finite("y", ya)
    nperseg = as_int("nperseg", nperseg, 2)
    if nperseg > fa.shape[0]:
        raise ValueError(f"nperseg: {nperseg} exceeds the record length {fa.shape[0]}")
    if noverlap is not None:
        noverlap = as_int("noverlap", noverlap, 0, nperseg - 1)
    fs = as_positive("fs", fs)
    # the window as scipy.signal.csd takes it (periodic); the estimate is the core's
    w = np.asarray(get_window(window, nperseg), dtype=np.float64)
    H, coh, sig, _, _ = _milc.frf_welch(
        np.ascontiguousarray(fa, dtype=np.float64), np.ascontiguousarray(ya, dtype=np.float64),
        w.tolist(), nperseg // 2 if noverlap is None else noverlap,
    )  # fmt: skip
    freqs = np.arange(H.shape[2]) * fs / nperseg
    return FRF(freqs, H, coh, sig, float(fs), float(freqs[1] - freqs[0]))
