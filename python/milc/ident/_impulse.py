"""Impulse responses (Markov parameters) from an FRF by inverse FFT (App. C)."""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_float_array, as_int, as_positive, as_positive_int, check_size

__all__ = ["TimeLimitWarning", "impulse_response"]


class TimeLimitWarning(UserWarning):
    """The impulse response has not decayed within the window: J will be truncated.

    Examples
    --------
    A delay of half the window (fs/df = 32 samples) has not decayed within it:

    >>> import warnings
    >>> import numpy as np
    >>> from milc import ident
    >>> freqs = np.arange(17) * 1000.0 / 32
    >>> H = np.exp(-2j * np.pi * freqs * 16 / 1000.0)
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     _ = ident.impulse_response(freqs, H, 1000.0, f_max=500.0, taper=0.0)
    >>> caught[0].category.__name__
    'TimeLimitWarning'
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

    Parameters
    ----------
    freqs : array_like, shape (nf,)
        The uniform grid 0, df, … in Hz (at most fs/2), e.g. :attr:`FRF.freqs_full`.
    H : array_like of complex, shape (ny, nu, nf) or (nf,)
        The FRF on ``freqs`` (e.g. :meth:`FRF.on_grid`).
    fs : float
        Sample rate in Hz; fs/df must be an integer M.
    f_max : float, optional
        Data used up to here, in (0, fs/2] Hz (default fs/4).
    taper : float
        Width of the raised-cosine taper as a fraction of ``f_max``, in [0, 1).
    n_noncausal : int, optional
        Non-causal lags returned (default M/8).
    length : int, optional
        Lags returned (default M), at most M.
    warn : bool
        Emit :class:`TimeLimitWarning` for a response that has not decayed.

    Returns
    -------
    markov : ndarray, shape (ny, nu, length)
        ``markov[..., k] = h(start + k)`` (output units per input unit).
    start : int
        The lag of ``markov[..., 0]`` (``-n_noncausal``).

    Raises
    ------
    ValueError
        ``H`` of the wrong shape or not finite, a grid that is not uniform from 0 Hz, ends
        above fs/2 or does not divide fs, ``f_max``, ``taper``, ``n_noncausal`` or
        ``length`` out of range.

    Warns
    -----
    TimeLimitWarning
        The response has not decayed within the window.

    Examples
    --------
    The FRF of a two-sample delay gives back the delay:

    >>> import numpy as np
    >>> from milc import ident
    >>> freqs = np.arange(65) * 1000.0 / 128
    >>> H = np.exp(-2j * np.pi * freqs * 2 / 1000.0)
    >>> h, start = ident.impulse_response(freqs, H, 1000.0, f_max=500.0, taper=0.0)
    >>> start, int(np.argmax(h[0, 0])) + start
    (-16, 2)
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
