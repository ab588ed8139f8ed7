"""Impulse responses (Markov parameters) from an FRF by inverse FFT (App. C)."""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_float_array, as_int, as_positive, as_positive_int, check_size

__all__ = ["TimeLimitWarning", "impulse_response"]


class TimeLimitWarning(UserWarning):
    """The impulse response has not decayed within the window: J will be truncated.

    :func:`impulse_response` (and so :meth:`milc.BlockToeplitz.from_frf`) warns when more
    than 1e-3 of a block's response energy lies in the middle eighth of the window; a finer
    frequency grid helps.

    Examples
    --------
    A pole at 0.999 rings for thousands of samples, longer than the 128-sample window of a
    7.8125 Hz grid at 1 kHz:

    >>> import warnings, numpy as np
    >>> from milc.ident import TimeLimitWarning, impulse_response
    >>> f = np.linspace(0.0, 500.0, 65)
    >>> H = (1 / (1 - 0.999 * np.exp(-2j * np.pi * f / 1000.0)))[None, None]
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     _ = impulse_response(f, H, 1000.0)
    >>> caught[0].category is TimeLimitWarning
    True
    """


def _check_grid(
    freqs: ArrayLike, H: ArrayLike, fs: float
) -> tuple[NDArray[np.float64], NDArray[np.complex128], int]:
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
    fs = as_positive("fs", fs)
    fr, h, m = _check_grid(freqs, H, fs)
    f_max = fs / 4 if f_max is None else float(f_max)
    if not 0 < f_max <= fs / 2:
        raise ValueError(f"f_max: expected 0 < f_max <= fs/2 = {fs / 2} Hz, got {f_max}")
    if not 0 <= taper < 1:
        raise ValueError(f"taper: expected 0 <= taper < 1, got {taper}")
    check_size("impulse response window", h.shape[:2] + (2 * m + 2,))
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
    n_nc = m // 8 if n_noncausal is None else as_int("n_noncausal", n_noncausal, 0)
    length = m if length is None else as_positive_int("length", length)
    if not 0 <= n_nc < m or length > m or n_nc > length:
        raise ValueError(
            f"n_noncausal, length: expected 0 <= n_noncausal <= length <= {m}, got {n_nc}, {length}"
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
