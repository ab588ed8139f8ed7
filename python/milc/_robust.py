"""Robust monotonic convergence from a measured FRF: per frequency line, the largest singular
value of the trial-to-trial map with an uncertainty band from the FRF's σ."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._ilc import NormOptimalILC
from ._laws import Filter, FilterILC
from ._operators import BlockToeplitz
from ._validate import as_positive_int, check_size

__all__ = ["RobustConvergence", "robust_convergence"]


@dataclass(frozen=True)
class RobustConvergence:
    """Verdicts of :func:`robust_convergence`, per measured line and over the trial.

    ``converges`` is True when every line is guaranteed: the law then does not grow over any
    number of trials. The parameters are also the attributes.

    Parameters
    ----------
    freqs : numpy.ndarray, shape (nf,)
        The measured lines, Hz.
    nominal : numpy.ndarray, shape (nf,)
        σ̄(T(e^{jω})) of the trial-to-trial map with the measured Ĵ0.
    upper : numpy.ndarray, shape (nf,)
        Its bound over the FRF's uncertainty band.
    verdict : numpy.ndarray of str, shape (nf,)
        ``"guaranteed"`` (upper < 1 and, where checked, lifted_upper < 1), ``"uncertain"``
        (nominal < 1, not guaranteed) or ``"violated"`` (nominal >= 1).
    n : int or None
        The trial length judged.
    lifted : float or None
        σ̄ of the lifted trial-to-trial map over those n samples with Ĵ0 (the law that runs;
        None for a law without a finite-trial check).
    lifted_upper : float or None
        Its bound over the band.

    Examples
    --------
    Usually returned by :func:`robust_convergence`; built by hand here:

    >>> import numpy as np, milc
    >>> verdict = np.array(["guaranteed", "uncertain"])
    >>> rob = milc.RobustConvergence(np.array([10.0, 20.0]), np.array([0.5, 0.9]),
    ...                              np.array([0.7, 1.2]), verdict)
    >>> rob.converges, rob.max_upper
    (False, 1.2)
    """

    freqs: NDArray[np.float64]
    nominal: NDArray[np.float64]
    upper: NDArray[np.float64]
    verdict: NDArray[np.str_]
    n: int | None = None
    lifted: float | None = None
    lifted_upper: float | None = None

    @property
    def max_nominal(self) -> float:
        """max over ω of the nominal σ̄(T).

        Examples
        --------
        >>> import numpy as np, milc
        >>> verdict = np.array(["guaranteed", "uncertain"])
        >>> rob = milc.RobustConvergence(np.array([10.0, 20.0]), np.array([0.5, 0.9]),
        ...                              np.array([0.7, 1.2]), verdict)
        >>> rob.max_nominal
        0.9
        """
        return float(np.max(self.nominal))

    @property
    def max_upper(self) -> float:
        """max over ω of the bound.

        Examples
        --------
        >>> import numpy as np, milc
        >>> verdict = np.array(["guaranteed", "uncertain"])
        >>> rob = milc.RobustConvergence(np.array([10.0, 20.0]), np.array([0.5, 0.9]),
        ...                              np.array([0.7, 1.2]), verdict)
        >>> rob.max_upper
        1.2
        """
        return float(np.max(self.upper))

    @property
    def converges(self) -> bool:
        """Monotonic convergence guaranteed on every measured line (and over the trial).

        Examples
        --------
        >>> import numpy as np, milc
        >>> verdict = np.array(["guaranteed", "uncertain"])
        >>> rob = milc.RobustConvergence(np.array([10.0, 20.0]), np.array([0.5, 0.9]),
        ...                              np.array([0.7, 1.2]), verdict)
        >>> rob.converges
        False
        """
        return bool(np.all(self.verdict == "guaranteed"))


def _filter_response(F: Filter | BlockToeplitz, freqs: Any, fs: float, c: int) -> Any:
    """(nf, c, c) diagonal for a Filter, the operator's DTFT for a BlockToeplitz."""
    if isinstance(F, BlockToeplitz):
        return F.frequency_response(freqs, fs)
    h = F.frequency_response(freqs, fs)  # (rows, nf)
    h = np.broadcast_to(h, (c, freqs.size)) if h.shape[0] == 1 else h
    out = np.zeros((freqs.size, c, c), dtype=complex)
    idx = np.arange(c)
    out[:, idx, idx] = h.T
    return out


def _diag_weight(name: str, w: NDArray[np.float64], c: int) -> NDArray[np.float64]:
    if w.ndim == 2:
        raise ValueError(
            f"{name}: a per-sample weight has no frequency-domain equivalent; use a scalar "
            "or one value per channel"
        )
    return np.asarray(np.broadcast_to(w, (c,)), dtype=np.float64)


def _checked_frf(frf: Any) -> tuple[Any, Any]:
    """(H (nf, ny, nu), sigma (ny, nu, nf)) of a measured FRF: finite, σ >= 0."""
    H = np.asarray(frf.H)
    sigma = np.asarray(frf.sigma, dtype=np.float64)
    if sigma.shape != H.shape or H.ndim != 3:
        raise ValueError(
            f"frf.sigma: expected shape {H.shape} as H (ny, nu, nf), got {sigma.shape}"
        )
    for name, a in (("frf.H", H), ("frf.sigma", sigma)):
        bad = ~np.isfinite(a)
        if np.any(bad):
            i, j, k = (int(v[0]) for v in np.nonzero(bad))
            raise ValueError(
                f"{name}: expected finite values, got {a[i, j, k]} at output {i}, input {j}, "
                f"line {k} ({float(frf.freqs[k]):g} Hz)"
            )
    if np.any(sigma < 0):
        i, j, k = (int(v[0]) for v in np.nonzero(sigma < 0))
        raise ValueError(
            f"frf.sigma: expected standard deviations >= 0, got {sigma[i, j, k]} at output "
            f"{i}, input {j}, line {k} ({float(frf.freqs[k]):g} Hz)"
        )
    return np.moveaxis(H, 2, 0), sigma


def _trial_model(frf: Any, H0: Any, n: int) -> BlockToeplitz:
    """Ĵ0 over a trial of n samples from the FRF's lines H0 (nf, ny, nu): interpolated (real
    and imaginary parts) onto a uniform grid of m >= 2n points (and at least the FRF's own
    resolution), held below the first line, zero above the last (as :meth:`FRF.on_grid`), no
    cutoff (the convergence test needs the whole band); its inverse FFT at the lags
    −(n−1) … n−1 of the trial."""
    from .ident._estimate import _interp

    fs, freqs = float(frf.fs), np.asarray(frf.freqs, dtype=np.float64)
    m = 2 * max(n, int(np.ceil(fs / float(frf.df) / 2)))
    check_size("the FRF on the trial's grid", (m // 2 + 1,) + H0.shape[1:], 16)
    grid = np.arange(m // 2 + 1) * fs / m
    top = grid <= freqs[-1] * (1 + 1e-12)
    Hg = np.zeros((grid.size,) + H0.shape[1:], dtype=complex)
    for i, j in np.ndindex(*H0.shape[1:]):
        Hg[top, i, j] = _interp(grid[top], freqs, H0[:, i, j])
    Hg[0] = Hg[0].real
    Hg[-1] = Hg[-1].real  # m is even: the last bin is fs/2
    hh = np.fft.irfft(np.moveaxis(Hg, 0, 2), m, axis=2)
    lags = np.arange(-(n - 1), n)
    return BlockToeplitz(hh[:, :, lags % m], n, -(n - 1))


def _trial_length(learner: FilterILC, frf: Any, n: Any) -> int:
    """The trial length to judge: ``n``, else that of a BlockToeplitz Q or L, else the
    FRF's window fs/df."""
    if n is not None:
        return as_positive_int("n", n)
    for op in (learner.L, learner.Q):
        if isinstance(op, BlockToeplitz):
            return op.n
    return int(round(float(frf.fs) / float(frf.df)))


def robust_convergence(
    frf: Any, learner: Any, *, k: float = 3.0, n: int | None = None
) -> RobustConvergence:
    """Monotonic convergence of a learning law on a measured FRF, line by line and over the
    trial, with an uncertainty band of ``k``·σ per FRF entry.

    Parameters
    ----------
    frf : milc.ident.FRF
        The measured process sensitivity Ĵ0 (ny × nu) with σ per line.
    learner : FilterILC or NormOptimalILC
        ``FilterILC(Q, L)``: ``T(ω) = Q(ω)(I − L(ω)Ĵ0(ω))`` per line, and the lifted law
        ``Q(I − L·Ĵ0)`` over the trial (:meth:`FilterILC.lifted_norm`). ``NormOptimalILC``:
        its frequency-domain equivalent (long trials, scalar or per-channel weights, the
        model Ĵ of its J): ``M = ĴᴴWeĴ + Wf + WΔf``, ``T(ω) = M⁻¹(ĴᴴWeĴ + WΔf) − M⁻¹ĴᴴWe
        Ĵ0(ω)``.
    k : float
        Width of the band in standard deviations (default 3).
    n : int, optional
        The trial length (samples) the filter law runs on. Default: that of a
        :class:`BlockToeplitz` Q or L, else the FRF's window fs/df. Pass the machine's.

    Returns
    -------
    RobustConvergence

    Raises
    ------
    TypeError
        Another learner or FRF type.
    ValueError
        Channel counts that do not match, per-sample weights (norm-optimal), ``k`` < 0, a
        non-finite H or σ, or a negative σ in the FRF.

    Notes
    -----
    Per line, ``T = T_nom − BΔ`` with ``B = QL`` (filter) or ``M⁻¹ĴᴴWe`` (norm-optimal) and
    ``|Δ_ij| <= k σ_ij``, so ``σ̄(T) <= σ̄(T_nom) + σ̄(B)·k·||σ||_F`` (exact for SISO disks):
    the bound ``upper``. ``max_ω σ̄(T) < 1`` is the frequency-domain condition for monotonic
    convergence in the ℓ2 norm of long trials (Bristow, Tharayil & Alleyne 2006); it does
    not cover a finite trial, where Q, L and J0 are truncated convolutions whose product is
    not the convolution of the product (the ends of the trial, a lead learning from errors
    beyond it). For filter ILC the verdict therefore also judges the lifted law that runs
    over the n samples: Ĵ0 over the trial is the inverse FFT of the FRF's lines, ``lifted``
    = σ̄(Q(I − L·Ĵ0)) and ``lifted_upper = lifted + σ̄(Q·L)·k·max_ω||σ||_F`` (a model error
    Δ with σ̄(Δ(e^{jω})) <= k||σ(ω)||_F has a lifted norm no larger than its largest value
    over ω). ``lifted_upper < 1``: f_j − f∞ shrinks every trial, so nothing grows however
    many trials run. For norm-optimal ILC the verdict is the long-trial one.

    Examples
    --------
    >>> import numpy as np, milc
    >>> from milc.ident import FRF
    >>> f = np.linspace(1, 400, 50)
    >>> H = (0.1 / (1 - 0.9 * np.exp(-2j * np.pi * f / 1000)))[None, None]
    >>> frf = FRF(f, H, np.ones(H.shape), 0.01 * np.abs(H), 1000.0, f[1] - f[0])
    >>> ilc = milc.FilterILC(milc.design_lowpass(100.0, 1000.0), milc.design_pd(0.5, 0.0, 1000.0))
    >>> rob = milc.robust_convergence(frf, ilc, n=200)
    >>> rob.converges, rob.n, bool(rob.lifted < 1)
    (True, 200, True)
    """
    from .ident import FRF

    if not isinstance(frf, FRF):
        raise TypeError(f"frf: expected a milc.ident.FRF, got {type(frf).__name__}")
    if isinstance(k, bool) or not isinstance(k, int | float) or not k >= 0:
        raise ValueError(f"k: expected a number >= 0, got {k!r}")
    freqs = np.asarray(frf.freqs, dtype=np.float64)
    H0, sigma = _checked_frf(frf)  # (nf, ny, nu)
    ny, nu = H0.shape[1:]
    band = float(k) * np.sqrt(np.sum(sigma**2, axis=(0, 1)))  # (nf,)
    fs = float(frf.fs)
    trial: tuple[int, float, float] | None = None
    if isinstance(learner, FilterILC):
        if ny != nu and not isinstance(learner.L, BlockToeplitz):
            raise ValueError(f"frf: a per-channel L needs ny == nu, got {ny} × {nu}")
        L = _filter_response(learner.L, freqs, fs, nu)
        Q = np.broadcast_to(np.eye(nu), (freqs.size, nu, nu))
        if learner.Q is not None:
            Q = _filter_response(learner.Q, freqs, fs, nu)
        if L.shape[1:] != (nu, ny):
            raise ValueError(
                f"frf: expected {L.shape[2]} outputs and {L.shape[1]} inputs, got {ny} × {nu}"
            )
        B = Q @ L
        T = Q - B @ H0
        nn = _trial_length(learner, frf, n)
        J0 = _trial_model(frf, H0, nn)
        lifted, gain = learner._norms(J0)
        trial = (nn, lifted, lifted + gain * float(np.max(band)))
    elif isinstance(learner, NormOptimalILC):
        J = learner.J
        if (J.ny, J.nu) != (ny, nu):
            raise ValueError(f"frf: expected {J.ny} × {J.nu} to match J, got {ny} × {nu}")
        we, wf, wdf = (
            _diag_weight(nm, w, c)
            for nm, w, c in zip(("We", "Wf", "Wdf"), learner._weights, (ny, nu, nu), strict=True)
        )
        Hm = J.frequency_response(freqs, fs)
        Hh = np.conj(np.swapaxes(Hm, 1, 2))
        G = Hh @ (we[:, None] * Hm)
        M = G + np.diag(wf + wdf)
        B = np.linalg.solve(M, Hh * we[None, None, :])
        T = np.linalg.solve(M, G + np.diag(wdf)) - B @ H0
    else:
        raise TypeError(
            "learner: expected a milc.FilterILC or a milc.NormOptimalILC, got "
            f"{type(learner).__name__}"
        )
    nominal = np.linalg.norm(T, ord=2, axis=(1, 2))
    upper = nominal + np.linalg.norm(B, ord=2, axis=(1, 2)) * band
    sure = upper < 1 if trial is None else (upper < 1) & (trial[2] < 1)
    verdict = np.where(sure, "guaranteed", np.where(nominal < 1, "uncertain", "violated"))
    if trial is None:
        return RobustConvergence(freqs, nominal, upper, verdict)
    return RobustConvergence(freqs, nominal, upper, verdict, *trial)
