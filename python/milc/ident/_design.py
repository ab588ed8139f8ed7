"""Excitation design: random-phase multisines for MIMO FRF measurements (App. C)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import (
    as_float_array,
    as_int,
    as_positive,
    as_positive_int,
    check_nonnegative,
    check_size,
    frozen,
)

__all__ = ["Design", "Multisine", "multisine"]

Design = Literal["orthogonal", "one_at_a_time", "zippered"]


@dataclass(frozen=True)
class Multisine:
    """A random-phase multisine design for ``nu`` inputs (one period shown per experiment).

    ``lines`` are the excited DFT bins of one period (frequency ``lines * fs / n_period``);
    ``amplitude`` (nu, len(lines)) and ``phase`` (R, nu, len(lines)) give each input's spectrum
    in each of R random-phase realisations; ``mix`` (nmix, nu) multiplies input j in pattern e
    (orthogonal designs use a DFT matrix; one-at-a-time an identity). Experiment ``e`` is
    realisation ``e // nmix`` with pattern ``e % nmix``. ``periods`` steady-state periods follow
    ``transient_periods`` that are discarded by the estimator. Made by :func:`multisine` (or
    :meth:`describe` for the record of logged experiments).

    Parameters
    ----------
    fs : float
        Sample rate in Hz.
    n_period : int
        Samples per period.
    lines : ndarray of int, shape (nl,)
        Excited DFT lines of a period.
    amplitude : ndarray, shape (nu, nl)
        Amplitude of each input's sine per line (input units).
    phase : ndarray, shape (R, nu, nl)
        Phases in rad per realisation.
    mix : ndarray of complex, shape (nmix, nu)
        Input patterns of the experiments of a realisation.
    periods : int
        Steady-state periods per experiment.
    transient_periods : int
        Leading periods the estimator discards.
    design : {"orthogonal", "one_at_a_time", "zippered"}
        How the inputs are separated (see :func:`multisine`).
    seed : int
        Seed the phases were drawn from.
    excited : ndarray of bool, shape (nu, nl)
        Which lines each input excites.

    Examples
    --------
    >>> from milc import ident
    >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
    >>> ms.lines[:3], ms.freqs[:3]
    (array([2, 3, 4]), array([10., 15., 20.]))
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

    def __post_init__(self) -> None:
        # the design's arrays are read-only copies: the experiments and their estimate must
        # agree with the design they were run from
        for name in ("lines", "amplitude", "phase", "mix", "excited"):
            object.__setattr__(self, name, frozen(getattr(self, name)))

    @property
    def nu(self) -> int:
        """Number of inputs.

        Examples
        --------
        >>> from milc import ident
        >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
        >>> ms.nu
        2
        """
        return int(self.amplitude.shape[0])

    @property
    def realisations(self) -> int:
        """Number of independent random-phase realisations.

        Examples
        --------
        >>> from milc import ident
        >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
        >>> ms.realisations
        1
        """
        return int(self.phase.shape[0])

    @property
    def n_experiments(self) -> int:
        """Number of experiments the design needs (realisations × patterns).

        Examples
        --------
        >>> from milc import ident
        >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
        >>> ms.n_experiments  # orthogonal: one per input
        2
        """
        return int(self.mix.shape[0] * self.phase.shape[0])

    @property
    def freqs(self) -> NDArray[np.float64]:
        """Excited frequencies in Hz.

        Examples
        --------
        >>> from milc import ident
        >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
        >>> ms.freqs[[0, -1]]
        array([ 10., 200.])
        """
        return self.lines * self.fs / self.n_period

    @property
    def n(self) -> int:
        """Samples per experiment, transients included.

        Examples
        --------
        >>> from milc import ident
        >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
        >>> ms.n  # 200 samples × (3 periods + 1 transient)
        800
        """
        return self.n_period * (self.periods + self.transient_periods)

    @classmethod
    def describe(
        cls,
        fs: float,
        n_period: int,
        lines: ArrayLike,
        *,
        nu: int,
        periods: int,
        transient_periods: int = 1,
        realisations: int = 1,
        design: Design = "orthogonal",
    ) -> Multisine:
        """The description of a multisine that :func:`estimate_frf` needs, from what a log
        of its experiments records: the sample rate, the period length, the excited DFT lines
        of a period, the number of inputs, of periods (and transient periods), of phase
        realisations, and the design; experiments in the order of :meth:`signal` (realisation
        by realisation, each with its input patterns). The estimator takes the excitation
        itself from the logged ``f``, so amplitudes and phases are not needed (here 1 and 0).

        Parameters
        ----------
        fs : float
            Sample rate in Hz.
        n_period : int
            Samples per period.
        lines : array_like of int
            The excited DFT lines of a period, in (0, n_period/2).
        nu : int
            Number of inputs.
        periods : int
            Steady-state periods per experiment.
        transient_periods : int
            Leading periods per experiment the estimator discards.
        realisations : int
            Number of phase realisations.
        design : {"orthogonal", "one_at_a_time", "zippered"}
            How the inputs were separated.

        Returns
        -------
        Multisine
            The design, amplitudes 1 and phases 0.

        Raises
        ------
        ValueError
            Lines that are not integers in (0, n_period/2), non-positive counts, an unknown
            design, a design too large for memory.

        Examples
        --------
        >>> from milc import ident
        >>> ms = ident.Multisine.describe(1000.0, 200, [2, 3, 4], nu=2, periods=3)
        >>> ms.n_experiments, ms.n
        (2, 800)
        """
        ln = np.asarray(lines)
        if ln.ndim != 1 or ln.size == 0 or ln.dtype.kind not in "iu":
            raise ValueError(f"lines: expected a non-empty vector of integer DFT lines, got {ln!r}")
        n_period = as_positive_int("n_period", n_period)
        if np.any(ln <= 0) or np.any(ln >= n_period / 2):
            raise ValueError(f"lines: expected lines in (0, n_period/2) = (0, {n_period / 2})")
        nu = as_positive_int("nu", nu)
        r = as_positive_int("realisations", realisations)
        periods = as_positive_int("periods", periods)
        transient_periods = as_int("transient_periods", transient_periods, 0)
        check_size("multisine", _design_shape(n_period, periods, transient_periods, nu, r))
        check_size("multisine lines", (r + 3, nu, ln.size))
        mix, excited = _patterns(design, nu, ln.size)
        return cls(
            fs=_sample_rate(fs), n_period=n_period, lines=ln.astype(np.int64),
            amplitude=np.ones((nu, ln.size)), phase=np.zeros((r, nu, ln.size)), mix=mix,
            periods=periods, transient_periods=transient_periods, design=design, seed=0,
            excited=excited,
        )  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        """The design as plain data (lists and numbers) for JSON or TOML; :meth:`from_dict`
        reads it back.

        Returns
        -------
        dict
            Every field; complex ``mix`` as ``mix_re`` and ``mix_im``.

        Examples
        --------
        >>> from milc import ident
        >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
        >>> d = ms.to_dict()
        >>> d["fs"], d["lines"][:2], d["design"]
        (1000.0, [2, 3], 'orthogonal')
        """
        return {
            "fs": self.fs, "n_period": self.n_period, "lines": self.lines.tolist(),
            "amplitude": self.amplitude.tolist(), "phase": self.phase.tolist(),
            "mix_re": self.mix.real.tolist(), "mix_im": self.mix.imag.tolist(),
            "periods": self.periods, "transient_periods": self.transient_periods,
            "design": self.design, "seed": self.seed, "excited": self.excited.tolist(),
        }  # fmt: skip

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Multisine:
        """The design :meth:`to_dict` wrote.

        Parameters
        ----------
        d : mapping
            The plain data of :meth:`to_dict`.

        Returns
        -------
        Multisine
            The same design.

        Raises
        ------
        KeyError
            A field missing from ``d``.

        Examples
        --------
        >>> import numpy as np
        >>> from milc import ident
        >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
        >>> back = ident.Multisine.from_dict(ms.to_dict())
        >>> bool(np.array_equal(back.signal(1), ms.signal(1)))
        True
        """
        return cls(
            fs=float(d["fs"]), n_period=int(d["n_period"]),
            lines=np.asarray(d["lines"], dtype=np.int64),
            amplitude=np.asarray(d["amplitude"], dtype=np.float64),
            phase=np.asarray(d["phase"], dtype=np.float64),
            mix=np.asarray(d["mix_re"], dtype=np.float64) + 1j * np.asarray(d["mix_im"]),
            periods=int(d["periods"]), transient_periods=int(d["transient_periods"]),
            design=str(d["design"]), seed=int(d["seed"]),
            excited=np.asarray(d["excited"], dtype=bool),
        )  # fmt: skip

    def period(self, experiment: int = 0) -> NDArray[np.float64]:
        """One period of an experiment's excitation.

        Parameters
        ----------
        experiment : int
            The experiment's index in [0, :attr:`n_experiments`).

        Returns
        -------
        ndarray, shape (n_period, nu)
            The excitation over one period (input units).

        Raises
        ------
        ValueError
            An index out of range.

        Examples
        --------
        >>> from milc import ident
        >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
        >>> ms.period(1).shape
        (200, 2)
        """
        experiment = as_int("experiment", experiment, 0, self.n_experiments - 1)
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
        """The whole excitation of one experiment: transient periods, then periods.

        Parameters
        ----------
        experiment : int
            The experiment's index in [0, :attr:`n_experiments`).

        Returns
        -------
        ndarray, shape (n, nu)
            The excitation to add at the feedforward input (input units).

        Raises
        ------
        ValueError
            An index out of range.

        Examples
        --------
        >>> import numpy as np
        >>> from milc import ident
        >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
        >>> f = ms.signal(0)
        >>> f.shape, bool(np.allclose(f[:200], f[200:400]))  # periodic
        ((800, 2), True)
        """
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
    fs, n_period : float, int
        Sample frequency (Hz) and samples per period; the grid is fs / n_period.
    f_min, f_max : float
        Band of excited lines (Hz), 0 < f_min <= f_max < fs/2.
    nu : int
        Number of inputs.
    amplitude : float, array_like (nu,) or callable
        The amplitude of each sine (input units): a scalar, one per input channel, or a
        function of the frequency in Hz returning amplitudes, e.g. to shape the spectrum.
    periods : int
        Steady-state periods to record (>= 2 for a noise estimate).
    transient_periods : int
        Leading periods discarded by the estimator (>= 0).
    design : {"orthogonal", "one_at_a_time", "zippered"}
        How the inputs are separated: ``"orthogonal"`` (nu experiments, all inputs excited
        with a DFT-matrix sign pattern: best SNR), ``"one_at_a_time"`` (nu experiments, one
        input each), ``"zippered"`` (one experiment, input j on every nu-th line; the FRF is
        interpolated between each input's lines).
    step : int
        Excite every ``step``-th line of the band.
    realisations : int
        Independent random-phase realisations R. With R >= 2 the estimator takes the scatter
        of H between realisations as its noise: it then includes the nonlinear distortions
        (which are coherent from period to period but not between phase realisations), the
        robust method of Pintelon & Schoukens.
    seed : int
        Random phases are drawn from ``numpy.random.default_rng(seed)``.

    Returns
    -------
    Multisine
        The design: :meth:`Multisine.signal` gives each experiment's excitation.

    Raises
    ------
    ValueError
        A band outside (0, fs/2) or without a line of the grid, non-positive counts, bad
        amplitudes (negative, not finite, zero on a line an input must excite, the wrong
        shape), an unknown design, a zippered design with fewer lines than inputs.

    Examples
    --------
    Two inputs, lines every 5 Hz from 10 to 200 Hz, three periods after one transient period,
    orthogonal across the two experiments:

    >>> from milc import ident
    >>> ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
    >>> ms.n, ms.n_experiments, ms.signal(0).shape
    (800, 2, (800, 2))
    """
    fs = _sample_rate(fs)
    n_period = as_positive_int("n_period", n_period)
    nu = as_positive_int("nu", nu)
    step = as_positive_int("step", step)
    periods = as_positive_int("periods", periods)
    transient_periods = as_int("transient_periods", transient_periods, 0)
    realisations = as_positive_int("realisations", realisations)
    seed = as_int("seed", seed, 0)
    check_size("multisine", _design_shape(n_period, periods, transient_periods, nu, realisations))
    df = fs / n_period
    f_min = float(as_float_array("f_min", f_min))
    f_max = float(as_float_array("f_max", f_max))
    if not (0 < f_min <= f_max):
        raise ValueError(f"f_min, f_max: expected 0 < f_min <= f_max, got {f_min}, {f_max}")
    if f_max >= fs / 2:
        raise ValueError(f"f_max: {f_max} Hz is not below the Nyquist frequency {fs / 2} Hz")
    first, last = int(np.ceil(f_min / df)), int(np.floor(f_max / df))
    check_size("multisine lines", (realisations + 3, nu, max(0, last - first) // step + 1))
    lines = np.arange(first, last + 1, step)
    lines = lines[(lines > 0) & (lines < n_period / 2)]
    if lines.size == 0:
        raise ValueError(
            f"f_min, f_max: no line of the grid {df:g} Hz lies in [{f_min}, {f_max}] Hz"
        )
    freqs = lines * df
    if callable(amplitude):
        freqs64 = np.asarray(freqs, dtype=np.float64)
        amp1 = np.broadcast_to(np.asarray(amplitude(freqs64), dtype=np.float64), freqs.shape)
        amp = np.tile(amp1, (nu, 1))
    else:
        a = as_float_array("amplitude", amplitude)
        if a.ndim == 0:
            amp = np.full((nu, lines.size), float(a))
        elif a.shape == (nu,):
            amp = np.repeat(a[:, None], lines.size, axis=1)
        else:
            raise ValueError(
                f"amplitude: expected a scalar, one value per input ({nu},) or a function, "
                f"got shape {a.shape}"
            )
    check_nonnegative("amplitude", amp)
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0.0, 2 * np.pi, size=(realisations, nu, lines.size))
    mix, excited = _patterns(design, nu, lines.size)
    zero = np.argwhere(excited & (amp == 0))
    if zero.size:
        j, k = (int(v) for v in zero[0])
        raise ValueError(
            f"amplitude: input {j} has amplitude 0 at {freqs[k]:g} Hz, a line it must excite "
            "(zero excitation leaves the FRF undetermined there)"
        )
    return Multisine(
        fs=fs,
        n_period=n_period,
        lines=lines,
        amplitude=amp,
        phase=phase,
        mix=mix,
        periods=periods,
        transient_periods=int(transient_periods),
        design=design,
        seed=seed,
        excited=excited,
    )


def _patterns(
    design: str, nu: int, nlines: int
) -> tuple[NDArray[np.complex128], NDArray[np.bool_]]:
    """The input patterns ``mix`` (nmix, nu) of a design and which lines each input excites."""
    excited = np.ones((nu, nlines), dtype=bool)
    if design == "orthogonal":
        k = np.arange(nu)
        mix = np.exp(-2j * np.pi * np.outer(k, k) / nu)  # DFT matrix: well conditioned
        if nu <= 2:
            mix = mix.real.astype(complex)  # ±1 patterns (Hadamard)
    elif design == "one_at_a_time":
        mix = np.eye(nu, dtype=complex)
    elif design == "zippered":
        if nlines < nu:
            raise ValueError(
                f"design: a zippered design gives input j every {nu}-th line, so it needs "
                f"at least nu = {nu} lines, got {nlines} (widen the band or use 'orthogonal')"
            )
        mix = np.ones((1, nu), dtype=complex)
        excited = (np.arange(nlines)[None, :] % nu) == np.arange(nu)[:, None]
    else:
        raise ValueError(
            f"design: expected 'orthogonal', 'one_at_a_time' or 'zippered', got {design!r}"
        )
    return mix, excited


def _sample_rate(fs: Any) -> float:
    return as_positive("fs", fs)


def _design_shape(
    n_period: int, periods: int, transient_periods: int, nu: int, realisations: int
) -> tuple[int, ...]:
    """The shape whose size bounds what a design allocates: every experiment's signal."""
    return (n_period, periods + transient_periods, nu, max(nu, 1) * realisations)
