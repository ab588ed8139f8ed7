"""The learning laws motion-control engineers already use, beside norm-optimal and basis ILC:
filter-based ILC ``f_{j+1} = Q(f_j + L e_j)`` with its ``design_*`` helpers, gradient ILC
``f_{j+1} = f_j + βJᵀWe e_j``, and the model-free gradient Jᵀe measured on the plant.

All of them act on signals (n, c) and follow the lifted conventions of (IV.1)–(IV.2): a filter
with a lead (non-causal part) is a truncated convolution with zero initial and final
conditions, exactly like a :class:`milc.BlockToeplitz` with ``start < 0``.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._errors import InvalidArgumentError
from ._operators import BlockToeplitz
from ._validate import as_float_array, as_int, as_positive, as_real, as_signal, check_finite

__all__ = [
    "Filter",
    "FilterILC",
    "GradientILC",
    "design_inverse",
    "design_lowpass",
    "design_pd",
    "model_free_gradient",
]


def _error_weight(We: Any, n: int, ny: int) -> NDArray[np.float64]:
    """A diagonal error weight (scalar, (ny,) or (n, ny)), checked by the core as every
    learning law checks it, as an (n, ny) array."""
    return _milc.weight_samples("We", as_float_array("We", We), n, ny)


#: The largest lead a Filter accepts: the core's index range (lags and sample counts fit i64).
_MAX_LEAD = 2**62


def _coefficients(name: str, c: Any) -> NDArray[np.float64]:
    """Filter coefficients (k,) shared by every channel or (channels, k), read-only."""
    a = np.array(as_float_array(name, c), dtype=np.float64, ndmin=1, copy=True)
    if a.ndim > 2 or a.shape[-1] == 0:
        raise ValueError(
            f"{name}: expected coefficients of shape (k,) or (channels, k), got shape {a.shape}"
        )
    check_finite(name, a)
    a.setflags(write=False)
    return a


def _readonly(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """A read-only view (arrays restored by pickle are writeable again)."""
    v: NDArray[np.float64] = a.view()
    v.setflags(write=False)
    return v


def _channels_of(a: NDArray[np.float64]) -> int | None:
    return None if a.ndim == 1 else int(a.shape[0])


def _row(c: NDArray[np.float64], ch: int) -> NDArray[np.float64]:
    return c if c.ndim == 1 else c[ch]


def _check_section(name: str, b: NDArray[np.float64], a: NDArray[np.float64]) -> None:
    """One cascade section b/a: matching rows, a realisable and stable denominator (poles
    named)."""
    cb, ca = _channels_of(b), _channels_of(a)
    if cb is not None and ca is not None and cb != ca:
        raise ValueError(f"{name}: expected {cb} rows of a to match b, got {ca}")
    for ch in range(cb or ca or 1):
        _milc.filter_check(name, None if a.ndim == 1 else ch, _row(b, ch).tolist(),
                           _row(a, ch).tolist())  # fmt: skip


def _non_finite(what: str, out: NDArray[np.float64], cause: str) -> None:
    """ValueError when the result ``out`` (n, c) of an update has an overflow, naming where it
    is and its cause (never a non-finite result without an error)."""
    bad = ~np.isfinite(out)
    if np.any(bad):
        t, c = (int(i[0]) for i in np.nonzero(bad))
        raise ValueError(
            f"{what} is not finite at channel {c}, sample {t} (value {out[t, c]}): {cause} "
            "overflows the float range"
        )


class Filter:
    """A stable discrete LTI filter ``b(z⁻¹)/a(z⁻¹)`` applied to each channel of a signal
    (n, c), over the trial with zero initial and final conditions (IV.1).

    Parameters
    ----------
    b, a : array (k,) or (channels, k)
        Numerator and denominator coefficients in powers of z⁻¹ (SciPy's ``lfilter``
        convention): one filter for every channel, or one row per channel. ``a[..., 0]``
        must not be 0 and every pole (root of a) must lie inside the unit circle.
    lead : int
        A lead of ``lead`` >= 0 samples: the filter is ``z^lead · b/a``, a non-causal filter
        (``y[t] = (b/a · x)[t + lead]`` with x = 0 after the trial's end, as in (IV.1)).
        It must be shorter than the trial it is applied to.
    zero_phase : bool
        Apply the filter forward over the trial, from rest (zero initial conditions), then
        backward from the trial's end, again from rest (zero final conditions): zero phase,
        magnitude ``|b/a|²``. No lead.

    Raises
    ------
    ValueError
        Bad shapes, non-finite coefficients, ``a[..., 0] == 0``, a pole on or outside the
        unit circle (named), a negative lead or one beyond 2**62, or a lead with
        ``zero_phase``.
    TypeError
        Non-numeric coefficients or a non-integer lead.

    Notes
    -----
    Over a trial of n samples the causal filter is T, the n×n lower-triangular Toeplitz
    matrix of its impulse response, and ``‖T‖₂ <= max_ω |b/a(e^{jω})|`` (a finite section of
    the convolution). The zero-phase filter is ``Q = TᵀT``: symmetric, positive
    semidefinite, ``‖Q‖₂ = ‖T‖₂² <= max_ω |b/a|²``, so a filter with ``|b/a| <= 1`` never
    amplifies a signal, however often it is applied. In the trial's interior Q is
    :func:`scipy.signal.filtfilt`; near the ends it is not: filtfilt's odd padding and
    steady-state initial conditions keep end values (and amplify: a lifted 2-norm of 1.43 for
    a 60 Hz second-order low-pass at 1 kHz over 200 samples), this one lets them decay to
    zero over the filter's settling time.

    The frequency response (:meth:`frequency_response`) is ``e^{jω·lead} b(e^{-jω})/a(e^{-jω})``
    with ω = 2πf/fs, and ``|b(e^{-jω})/a(e^{-jω})|²`` (real, >= 0) for ``zero_phase``: that of
    the trial's interior.

    Examples
    --------
    >>> import numpy as np, milc
    >>> F = milc.Filter([1.0, 1.0], [2.0], lead=1)  # (x[t+1] + x[t]) / 2, x = 0 after the end
    >>> F.apply(np.arange(4.0)[:, None]).ravel()
    array([0.5, 1.5, 2.5, 1.5])
    """

    __slots__ = ("_sections", "_lead", "_zero_phase")

    def __init__(
        self, b: ArrayLike, a: ArrayLike = 1.0, *, lead: int = 0, zero_phase: bool = False
    ) -> None:
        self._setup(((_coefficients("b", b), _coefficients("a", a)),), "a", lead, zero_phase)

    @classmethod
    def from_sos(cls, sos: ArrayLike, *, lead: int = 0, zero_phase: bool = False) -> Filter:
        """A filter from second-order sections (SciPy's ``output="sos"``): the accurate form
        of high orders and low cut-offs.

        Parameters
        ----------
        sos : array (sections, 6) or (channels, sections, 6)
            Rows ``[b0, b1, b2, a0, a1, a2]`` of a cascade, one cascade for every channel or
            one per channel.
        lead, zero_phase
            As for :class:`Filter`.

        Returns
        -------
        Filter

        Raises
        ------
        ValueError, TypeError
            As for :class:`Filter`; a wrong shape of ``sos``.

        Examples
        --------
        >>> import scipy.signal as sig, milc
        >>> F = milc.Filter.from_sos(sig.butter(8, 2.0, fs=1000.0, output="sos"))
        >>> round(float(abs(F.frequency_response([0.0], 1000.0)[0, 0])), 12)
        1.0
        """
        s = np.array(as_float_array("sos", sos), dtype=np.float64, ndmin=2)
        if s.ndim not in (2, 3) or s.shape[-1] != 6 or s.shape[-2] == 0:
            raise ValueError(
                "sos: expected second-order sections of shape (sections, 6) or "
                f"(channels, sections, 6), got shape {s.shape}"
            )
        check_finite("sos", s.reshape(-1))
        sections = []
        for k in range(s.shape[-2]):
            sec = s[..., k, :]
            sections.append(
                (_coefficients("sos", sec[..., :3]), _coefficients("sos", sec[..., 3:]))
            )
        out = cls.__new__(cls)
        out._setup(tuple(sections), "sos", lead, zero_phase)
        return out

    def _setup(
        self,
        sections: tuple[tuple[NDArray[np.float64], NDArray[np.float64]], ...],
        name: str,
        lead: Any,
        zero_phase: Any,
    ) -> None:
        rows = {int(c.shape[0]) for sec in sections for c in sec if c.ndim == 2}
        if len(rows) > 1:
            raise ValueError(
                f"{name}: expected one row count for every section, got {sorted(rows)}"
            )
        for b, a in sections:
            _check_section(name, b, a)
        if not isinstance(zero_phase, bool):
            raise TypeError(f"zero_phase: expected a bool, got {type(zero_phase).__name__}")
        ld = as_int("lead", lead, 0, _MAX_LEAD)
        if ld and zero_phase:
            raise ValueError("lead: a zero-phase filter has no lead (expected lead = 0)")
        self._sections, self._lead, self._zero_phase = sections, ld, zero_phase

    def _polynomial(self, k: int) -> NDArray[np.float64]:
        """The product over the cascade of coefficient ``k`` (0: b, 1: a), per row."""
        if len(self._sections) == 1:
            return _readonly(self._sections[0][k])
        rows = self.channels
        out = []
        for ch in range(rows or 1):
            p = np.ones(1)
            for sec in self._sections:
                p = np.convolve(p, _row(sec[k], ch))
            out.append(p)
        return _readonly(np.stack(out) if rows is not None else out[0])

    @property
    def b(self) -> NDArray[np.float64]:
        """Numerator coefficients (the product over sections), read-only.

        Examples
        --------
        >>> import milc
        >>> milc.Filter([1.0, 1.0], [2.0]).b
        array([1., 1.])
        """
        return self._polynomial(0)

    @property
    def a(self) -> NDArray[np.float64]:
        """Denominator coefficients (the product over sections), read-only.

        Examples
        --------
        >>> import milc
        >>> milc.Filter([0.5], [1.0, -0.5]).a
        array([ 1. , -0.5])
        """
        return self._polynomial(1)

    @property
    def lead(self) -> int:
        """The lead in samples (>= 0).

        Examples
        --------
        >>> import milc
        >>> milc.Filter([1.0], lead=2).lead
        2
        """
        return self._lead

    @property
    def zero_phase(self) -> bool:
        """Whether the filter runs forward and backward (lifted ``TᵀT``).

        Examples
        --------
        >>> import milc
        >>> milc.Filter([0.5], [1.0, -0.5], zero_phase=True).zero_phase
        True
        """
        return self._zero_phase

    @property
    def channels(self) -> int | None:
        """The number of channels the coefficients are given for (None: any).

        Examples
        --------
        >>> import milc
        >>> milc.Filter([1.0]).channels, milc.Filter([[1.0], [2.0]]).channels
        (None, 2)
        """
        for sec in self._sections:
            for c in sec:
                if c.ndim == 2:
                    return int(c.shape[0])
        return None

    def _cascade(self, ch: int) -> list[tuple[list[float], list[float]]]:
        """Channel ``ch``'s sections as the core takes them."""
        return [(_row(b, ch).tolist(), _row(a, ch).tolist()) for b, a in self._sections]

    def _causal(self, x: NDArray[np.float64], ch: int) -> NDArray[np.float64]:
        """The causal cascade along axis 0, from rest, for channel ``ch``'s coefficients
        (``milc_core::filter::cascade``)."""
        return _milc.filter_cascade(self._cascade(ch), np.ascontiguousarray(x, dtype=np.float64))

    def apply(self, x: ArrayLike, name: str = "x") -> NDArray[np.float64]:
        """The filtered signal over the trial, from rest (IV.1).

        Parameters
        ----------
        x : array_like, shape (n, c)
            The signal; c must match :attr:`channels` when the coefficients are per channel.
        name : str
            Names ``x`` in error messages.

        Returns
        -------
        numpy.ndarray, shape (n, c)
            The filtered signal.

        Raises
        ------
        ValueError
            A bad signal, a lead not shorter than the trial, or a result that overflows.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.Filter([0.5], [1.0, -0.5]).apply(np.array([[1.0], [0.0], [0.0]])).ravel()
        array([0.5  , 0.25 , 0.125])
        """
        out = self._filter(x, name)
        _non_finite(f"the filtered {name}", out, f"the filter's gain times |{name}|")
        return out

    def _filter(self, x: ArrayLike, name: str) -> NDArray[np.float64]:
        """:meth:`apply` without the check of the result (overflow gives ±inf)."""
        c = self.channels
        xx = as_float_array(name, x)
        xx = as_signal(name, xx, None, c if c is not None else (xx.shape[1] if xx.ndim == 2 else 1))
        n, nc = xx.shape
        ld = self._check_lead(n, name)
        out = np.empty((n, nc))
        with np.errstate(over="ignore", invalid="ignore"):
            cols = [slice(None)] if c is None else [slice(ch, ch + 1) for ch in range(nc)]
            for k, cs in enumerate(cols):
                if self._zero_phase:  # forward from rest, backward from rest: TᵀT
                    y = self._causal(xx[:, cs], k)
                    out[:, cs] = self._causal(y[::-1], k)[::-1]
                else:  # the lead: the input is zero after the trial's end (IV.1)
                    pad = np.concatenate([xx[:, cs], np.zeros((ld, xx[:, cs].shape[1]))])
                    out[:, cs] = self._causal(pad, k)[ld:]
        return out

    def _check_lead(self, n: int, name: str) -> int:
        """The lead, checked shorter than a trial of ``n`` samples of ``name``."""
        if self._lead >= n:
            raise ValueError(
                f"lead: expected a lead shorter than the trial ({n} samples of {name}), "
                f"got {self._lead}"
            )
        return self._lead

    def _lifted(self, n: int, channels: int, name: str) -> tuple[_milc.BlockToeplitz, bool]:
        """The filter over a trial of ``n`` samples on ``channels`` channels as the core's
        stage: T, the finite-time convolution of its impulse response at the lags
        −lead … n−1 (per channel, so block-diagonal), and whether it runs zero-phase (the
        lifted filter is then TᵀT: forward from rest, backward from rest)."""
        ld = self._check_lead(n, name)
        impulse = np.zeros((n + ld, 1))
        impulse[0] = 1.0
        markov = np.zeros((channels, channels, n + ld))
        if self.channels is None:  # one filter for every channel: one impulse response
            markov[range(channels), range(channels)] = self._causal(impulse, 0)[:, 0]
        else:
            for ch in range(channels):
                markov[ch, ch] = self._causal(impulse, ch)[:, 0]
        return _milc.BlockToeplitz(markov, n, -ld), self._zero_phase

    def frequency_response(self, freqs: ArrayLike, fs: float) -> NDArray[np.complex128]:
        """The frequency response at ``freqs``: see Notes of :class:`Filter`.

        Parameters
        ----------
        freqs : array_like, shape (nf,)
            Frequencies in Hz.
        fs : float
            Sample rate in Hz (> 0).

        Returns
        -------
        numpy.ndarray, complex, shape (channels or 1, nf)
            ``e^{jω·lead} b/a`` per channel row, ω = 2πf/fs; ``|b/a|²`` for ``zero_phase``.

        Raises
        ------
        ValueError
            ``fs <= 0`` or frequencies that are not numbers.

        Examples
        --------
        >>> import milc
        >>> F = milc.Filter([0.5, 0.5])  # a two-tap average: 1 at DC, 0 at Nyquist
        >>> abs(F.frequency_response([0.0, 500.0], 1000.0)).round(12)
        array([[1., 0.]])
        """
        fr = as_float_array("freqs", freqs).reshape(-1)
        fs = as_positive("fs", fs)
        rows = self.channels or 1
        out = np.empty((rows, fr.size), dtype=complex)
        w = (2 * np.pi * fr / fs).tolist()
        for ch in range(rows):
            h = _milc.filter_response(self._cascade(ch), w)
            h = np.abs(h) ** 2 if self._zero_phase else h
            out[ch] = h * np.exp(2j * np.pi * fr * self._lead / fs)
        return out

    def __repr__(self) -> str:
        nb, na = self.b.shape[-1], self.a.shape[-1]
        return (
            f"Filter(nb={nb}, na={na}, sections={len(self._sections)}, lead={self._lead}, "
            f"zero_phase={self._zero_phase}, channels={self.channels})"
        )


Operator = Filter | BlockToeplitz


def _check_operator(name: str, op: Any) -> Operator:
    if not isinstance(op, Filter | BlockToeplitz):
        raise TypeError(
            f"{name}: expected a milc.Filter or a milc.BlockToeplitz, got {type(op).__name__}"
        )
    return op


def _apply(op: Operator, x: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    """``op·x`` (unchecked: an overflow gives ±inf)."""
    if isinstance(op, BlockToeplitz):
        return op.apply(x)
    return op._filter(x, name)


def _stage(op: Operator, n: int, channels: int, name: str) -> tuple[_milc.BlockToeplitz, bool]:
    """``op`` over a trial of ``n`` samples as a stage of the core's lifted map."""
    if isinstance(op, BlockToeplitz):
        return op._op, False
    return op._lifted(n, channels, name)


class FilterILC:
    """Filter-based ("heuristic") ILC: ``f_{j+1} = Q(f_j + L e_j)``.

    Parameters
    ----------
    Q : Filter, BlockToeplitz or None
        The robustness filter on the inputs (nu → nu), usually a zero-phase low-pass
        (:func:`design_lowpass`); None is Q = I.
    L : Filter, BlockToeplitz or float
        The learning filter from the error (ny channels) to the inputs (nu): a
        :class:`Filter` acts per channel (needs ny == nu; PD-type gains from
        :func:`design_pd`, a causal filter with a lead), a :class:`BlockToeplitz` of nu
        outputs and ny inputs is any MIMO, non-causal filter (the regularised model inverse of
        :func:`design_inverse`); a float is a static gain.

    Raises
    ------
    TypeError
        Q or L of another type.
    ValueError
        (update) bad signals, or an update that overflows (named: L·e, f + L·e or Q(…)).

    Notes
    -----
    On a repeating task with the true J0, ``f_{j+1} − f∞ = Q(I − L·J0)(f_j − f∞)`` over the
    trial, with Q, L and J0 the finite-time operators that run (truncated convolutions with
    zero initial and final conditions, (IV.1)). The law converges monotonically, trial after
    trial however many, when the lifted map is a contraction: ``σ̄(Q(I − L·J0)) < 1``
    (:meth:`lifted_norm`). In the frequency domain the condition is
    ``σ̄(Q(e^{jω})(I − L(e^{jω}) Ĵ0(e^{jω}))) < 1`` for every ω (Bristow, Tharayil & Alleyne
    2006): the long-trial equivalent, blind to the trial's ends (a lead learning from errors
    beyond the trial, the last samples of f no error sees); :func:`milc.robust_convergence`
    checks both on a measured FRF. A Q from :func:`design_lowpass` never amplifies
    (``‖Q‖₂ <= 1`` over any trial), so ``σ̄(Q(I − L·J0)) <= σ̄(I − L·J0)``. The converged error
    is not zero where Q < 1: Q trades tracking above its cutoff for robustness.

    Examples
    --------
    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 30), 200)
    >>> ilc = milc.FilterILC(milc.design_lowpass(100.0, 1000.0), milc.design_pd(0.4, 0.0, 1000.0))
    >>> e = np.sin(np.linspace(0, 6, 200))[:, None]
    >>> ilc.update(np.zeros((200, 1)), e).shape
    (200, 1)
    """

    __slots__ = ("_Q", "_L")
    is_basis_learner = False

    def __init__(self, Q: Filter | BlockToeplitz | None, L: Filter | BlockToeplitz | float) -> None:
        self._Q = None if Q is None else _check_operator("Q", Q)
        if isinstance(L, numbers.Real) and not isinstance(L, bool):
            L = Filter([as_real("L", L)])
        self._L = _check_operator("L", L)
        if isinstance(self._Q, BlockToeplitz) and self._Q.ny != self._Q.nu:
            raise ValueError(
                f"Q: expected a square operator (nu → nu), got {self._Q.ny} outputs and "
                f"{self._Q.nu} inputs"
            )
        if isinstance(self._Q, BlockToeplitz) and isinstance(self._L, BlockToeplitz):
            if self._L.ny != self._Q.nu:
                raise ValueError(f"L: expected {self._Q.nu} outputs to match Q, got {self._L.ny}")

    @property
    def Q(self) -> Filter | BlockToeplitz | None:
        """The robustness filter (None: identity).

        Examples
        --------
        >>> import milc
        >>> milc.FilterILC(None, 0.5).Q is None
        True
        """
        return self._Q

    @property
    def L(self) -> Filter | BlockToeplitz:
        """The learning filter (a static gain is a one-tap :class:`Filter`).

        Examples
        --------
        >>> import milc
        >>> milc.FilterILC(None, 0.5).L.b
        array([0.5])
        """
        return self._L

    def update(self, f: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
        """f_{j+1} = Q(f_j + L e_j). Nothing changes on bad input.

        Parameters
        ----------
        f : array_like, shape (n, nu)
            The feedforward f_j of the trial (input units).
        e : array_like, shape (n, ny)
            The trial's error e_j (output units).

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            f_{j+1}.

        Raises
        ------
        ValueError
            Signals of other shapes or not finite, channels that do not match L, or an
            update that overflows (named: L·e, f + L·e or Q(…)).

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.FilterILC(None, 0.5).update(np.ones((3, 1)), np.full((3, 1), 2.0)).ravel()
        array([2., 2., 2.])
        """
        ff = as_float_array("f", f)
        ee = as_float_array("e", e)
        ff = as_signal("f", ff, None, ff.shape[1] if ff.ndim == 2 else 1)
        n, nu = ff.shape
        L = self._L
        if isinstance(L, BlockToeplitz):
            ee = as_signal("e", ee, n, L.nu)
            if L.ny != nu:
                raise ValueError(f"f: expected {L.ny} channels to match L, got {nu}")
        else:
            ee = as_signal("e", ee, n, nu)
        with np.errstate(over="ignore", invalid="ignore"):
            le = _apply(L, ee, "e")
            _non_finite("L·e", le, "the learning filter L's gain times |e|")
            g = ff + le
            _non_finite("f + L·e", g, "the sum of f and L·e")
            if self._Q is None:
                return g
            out = _apply(self._Q, g, "f")
        _non_finite("Q(f + L·e)", out, "the robustness filter Q's gain times |f + L·e|")
        return out

    def _shapes(self, J0: BlockToeplitz) -> tuple[int, int, int]:
        """(n, ny, nu) of the lifted law on the trial of J0, checked against Q and L."""
        if not isinstance(J0, BlockToeplitz):
            raise TypeError(f"J0: expected a milc.BlockToeplitz, got {type(J0).__name__}")
        n, ny, nu = J0.n, J0.ny, J0.nu
        L, Q = self._L, self._Q
        if isinstance(L, BlockToeplitz):
            if (L.ny, L.nu) != (nu, ny):
                raise ValueError(
                    f"J0: expected {L.nu} outputs and {L.ny} inputs to match L, got {ny} × {nu}"
                )
        elif ny != nu:
            raise ValueError(f"J0: a per-channel L needs ny == nu, got {ny} × {nu}")
        for nm, op in (("L", L), ("Q", Q)):
            if isinstance(op, BlockToeplitz) and op.n != n:
                raise ValueError(f"J0: expected n = {op.n} samples to match {nm}, got {n}")
        if isinstance(Q, BlockToeplitz) and Q.nu != nu:
            raise ValueError(f"J0: expected {Q.nu} inputs to match Q, got {nu}")
        for nm, op in (("L", L), ("Q", Q)):
            if isinstance(op, Filter) and op.channels not in (None, nu):
                raise ValueError(f"J0: expected {op.channels} inputs to match {nm}, got {nu}")
        return n, ny, nu

    def _stages(
        self, n: int, nu: int
    ) -> tuple[tuple[_milc.BlockToeplitz, bool] | None, tuple[_milc.BlockToeplitz, bool]]:
        """Q and L over a trial of ``n`` samples as the core's stages (a per-channel filter on
        the nu channels)."""
        Q = None if self._Q is None else _stage(self._Q, n, nu, "f")
        return Q, _stage(self._L, n, nu, "e")

    def lifted_norm(self, J0: BlockToeplitz) -> float:
        """σ̄ of the lifted trial-to-trial map ``Q(I − L·J0)`` over the trial of J0.

        With ``e_j = S r − J0 f_j`` the law is ``f_{j+1} − f∞ = Q(I − L·J0)(f_j − f∞)`` on the
        lifted trial (Q, L and J0 as the finite-time operators that run, (IV.1)–(IV.2)):
        below 1, f approaches its fixed point monotonically in the 2-norm, trial after trial,
        however many trials (the finite-trial test of filter ILC, like (IV.9) for basis ILC).

        Parameters
        ----------
        J0 : BlockToeplitz
            The (true, or measured) process sensitivity, ny × nu over the trial of n samples.

        Returns
        -------
        float
            The largest singular value, found by the core without forming the matrix
            (Lanczos bidiagonalisation on the products of Q, L and J0).

        Raises
        ------
        TypeError
            J0 of another type.
        ValueError
            Channel counts or trial lengths that do not match Q and L.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J0 = milc.BlockToeplitz(0.5 ** np.arange(1, 30), 200)
        >>> ilc = milc.FilterILC(milc.design_lowpass(100.0, 1000.0), 0.5)
        >>> bool(ilc.lifted_norm(J0) < 1)
        True
        """
        n, _, nu = self._shapes(J0)
        return _milc.filter_ilc_norm(*self._stages(n, nu), J0._op)

    def _norms(self, J0: BlockToeplitz) -> tuple[float, float]:
        """:meth:`lifted_norm` and σ̄ of the lifted ``Q·L`` (the gain from a model error) over
        J0's trial, Q and L built once for both."""
        n, _, nu = self._shapes(J0)
        q, lf = self._stages(n, nu)
        return _milc.filter_ilc_norm(q, lf, J0._op), _milc.filter_ilc_norm(q, lf)

    def __repr__(self) -> str:
        return f"FilterILC(Q={self._Q!r}, L={self._L!r})"


def design_lowpass(cutoff: float, fs: float, order: int = 2, *, zero_phase: bool = True) -> Filter:
    """A Butterworth low-pass Q filter (:func:`scipy.signal.butter`, second-order sections)
    that never amplifies over a trial.

    Parameters
    ----------
    cutoff : float
        The Butterworth cutoff in Hz, 0 < cutoff < fs/2.
    fs : float
        Sample rate in Hz.
    order : int
        Butterworth order, 1..8.
    zero_phase : bool
        Forward-backward from rest (default, see :class:`Filter`): ``Q(e^{jω}) = |B(e^{jω})|²
        = 1/(1 + (ω/ω_c)^{2·order})`` in the analogue prototype's warped frequency, real and
        >= 0, −6 dB (1/2) at the cutoff, falling twice as fast (in dB) as the one-way filter;
        otherwise the causal filter B.

    Returns
    -------
    Filter
        Second-order sections (accurate at every order and cutoff, where the polynomial form
        of a high order at a low cutoff is unstable) with the DC gain set to 1, so
        ``max_ω |B| = 1`` to rounding: over a trial of any length the lifted filter has
        ``‖Q‖₂ <= 1`` (``TᵀT`` or T, T the causal filter's Toeplitz section), ``‖Q x‖ <= ‖x‖``
        for every signal.

    Raises
    ------
    ValueError
        A cutoff outside (0, fs/2) or an order outside 1..8.

    Examples
    --------
    >>> import milc
    >>> Q = milc.design_lowpass(100.0, 1000.0)
    >>> round(float(Q.frequency_response([100.0], 1000.0).real[0, 0]), 6)
    0.5
    """
    from scipy import signal

    fs = as_positive("fs", fs)
    fc = as_positive("cutoff", cutoff)
    if not fc < fs / 2:
        raise ValueError(f"cutoff: expected a value below fs/2 = {fs / 2:g} Hz, got {fc:g}")
    od = as_int("order", order, 1, 8)
    sos = signal.butter(od, fc, fs=fs, output="sos")
    # |B| peaks at DC (Butterworth): scale it to 1 there, so that max |B| <= 1 to rounding
    dc = np.prod(np.sum(sos[:, :3], axis=1) / np.sum(sos[:, 3:], axis=1))
    sos[0, :3] /= dc
    return Filter.from_sos(sos, zero_phase=zero_phase)


def design_pd(kp: ArrayLike, kd: ArrayLike, fs: float, *, lead: int = 0) -> Filter:
    """A PD-type learning filter ``L(z) = z^lead (kp + kd·fs·(1 − z⁻¹))``.

    Parameters
    ----------
    kp, kd : float or (channels,)
        Proportional gain and derivative gain (on the backward difference of the error, per
        second), one for every channel or one per channel.
    fs : float
        Sample rate in Hz.
    lead : int
        Lead in samples (>= 0): the error ``lead`` samples ahead, so that learning acts
        before the plant's delay (the classic choice: the plant's relative degree).

    Returns
    -------
    Filter

    Raises
    ------
    ValueError
        Non-finite gains, gains of different lengths, a negative lead.

    Examples
    --------
    >>> import milc
    >>> milc.design_pd(0.5, 0.001, 1000.0, lead=1).b
    array([ 1.5, -1. ])
    """
    fs = as_positive("fs", fs)
    p = np.array(as_float_array("kp", kp), dtype=np.float64, ndmin=1)
    d = np.array(as_float_array("kd", kd), dtype=np.float64, ndmin=1)
    if p.ndim != 1 or d.ndim != 1:
        raise ValueError("kp, kd: expected scalars or one value per channel")
    check_finite("kp", p)
    check_finite("kd", d)
    if p.size != d.size and 1 not in (p.size, d.size):
        raise ValueError(f"kd: expected {p.size} gains to match kp, got {d.size}")
    p, d = np.broadcast_arrays(p, d)
    b = np.stack([p + d * fs, -d * fs], axis=-1)
    return Filter(b[0] if b.shape[0] == 1 else b, lead=lead)


def _block_gains(J: BlockToeplitz) -> NDArray[np.float64]:
    """J's per-channel gains ``g_ij = max_ω |Ĵ_ij(e^{jω})|`` (ny, nu), on an FFT grid of at
    least 8 points per Markov parameter (1024 at least)."""
    from scipy import fft

    m = np.asarray(J.markov)
    size = fft.next_fast_len(max(8 * m.shape[2], 1024), real=True)
    return np.asarray(np.max(np.abs(np.fft.rfft(m, size, axis=2)), axis=2))


def _balance(
    g: NDArray[np.float64], dy: NDArray[np.float64] | None, du: NDArray[np.float64] | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Output and input scalings (dy (ny,), du (nu,), positive) that equilibrate the gains g
    (see :class:`GradientILC`): every row and column of ``dy_i·g_ij·du_j`` peaks at 1, each
    free side then scaled to geometric mean 1. A side given (not None) is kept and the other
    takes one exact step. Equivariant: gains in other units, ``D_y g D_u``, give ``dy/D_y``
    and ``du/D_u`` up to a factor per side, so the scaled law is the same."""
    ny, nu = g.shape
    if dy is not None or du is not None:
        y = np.ones(ny) if dy is None else np.asarray(dy, dtype=np.float64)
        u = np.ones(nu) if du is None else np.asarray(du, dtype=np.float64)
        if dy is None:
            r = (g * u[None, :]).max(axis=1)
            y = 1.0 / np.where(r > 0, r, 1.0)
        if du is None:
            c = (y[:, None] * g).max(axis=0)
            u = 1.0 / np.where(c > 0, c, 1.0)
        return (y / np.exp(np.mean(np.log(y))) if dy is None else y), (
            u / np.exp(np.mean(np.log(u))) if du is None else u
        )
    # start: log y_i + log u_j ≈ −log g_ij in least squares over the non-zero blocks
    i, j = np.nonzero(g > 0)
    A = np.zeros((i.size, ny + nu))
    A[np.arange(i.size), i] = 1.0
    A[np.arange(i.size), ny + j] = 1.0
    x = np.linalg.lstsq(A, -np.log(g[i, j]), rcond=None)[0]
    y, u = np.exp(x[:ny]), np.exp(x[ny:])
    for _ in range(500):  # Ruiz's iteration on the maxima
        S = y[:, None] * g * u[None, :]
        r, c = S.max(axis=1), S.max(axis=0)
        lr, lc = np.log(r[r > 0]), np.log(c[c > 0])
        if max(np.max(np.abs(lr)), np.max(np.abs(lc))) < 1e-3:
            break
        y = y / np.sqrt(np.where(r > 0, r, 1.0))
        c = (y[:, None] * g * u[None, :]).max(axis=0)
        u = u / np.sqrt(np.where(c > 0, c, 1.0))
    return y / np.exp(np.mean(np.log(y))), u / np.exp(np.mean(np.log(u)))


def _channel_weight(name: str, w: Any, c: int, *, positive: bool) -> NDArray[np.float64] | None:
    """A per-channel weight (scalar or (c,)) as (c,), finite and >= 0 (> 0 if ``positive``);
    None stays None (derive it)."""
    if w is None:
        return None
    a = as_float_array(name, w)
    if a.ndim > 1 or (a.ndim == 1 and a.shape != (c,)):
        raise ValueError(
            f"{name}: expected a scalar or one value per channel ({c},), got {a.shape}"
        )
    a = np.array(np.broadcast_to(a, (c,)), dtype=np.float64)
    check_finite(name, a)
    bad = a <= 0 if positive else a < 0
    if np.any(bad):
        ch = int(np.argmax(bad))
        rule = "> 0" if positive else ">= 0"
        raise ValueError(f"{name}: expected weights {rule}, got {a[ch]} at channel {ch}")
    return a


def design_inverse(
    model: Any,
    *,
    alpha: float = 1e-4,
    gain: float = 1.0,
    n: int | None = None,
    f_max: float | None = None,
    We: Any = None,
    Wu: Any = None,
) -> BlockToeplitz:
    """A regularised, non-causal inverse of the model as a learning filter L (nu × ny).

    Per frequency of a fine grid, ``L(e^{jω}) = gain·(ĴᴴWeĴ + α·s²·Wu)⁻¹ĴᴴWe`` with
    ``s = max_ω σ̄(We^½Ĵ(e^{jω})Wu^{-½})``: the Tikhonov-regularised (MIMO) inverse, close to
    Ĵ⁻¹ where the channel-scaled σ(We^½ĴWu^{-½}) ≫ √α·s and rolled off where the model has no
    gain (the non-minimum-phase zeros and high-frequency roll-off that make the exact inverse
    unbounded). The weights make the regularisation per channel: by default each channel is
    regularised relative to its own gain, so that mixed units (N and N·m, m and rad) all learn.

    Parameters
    ----------
    model : BlockToeplitz or milc.ident.FRF
        The model J (ny × nu); an FRF is turned into one with
        :meth:`BlockToeplitz.from_frf` (``n`` and ``f_max`` are passed on).
    alpha : float
        Relative regularisation, > 0.
    gain : float
        Learning gain (0, 2): 1 learns the modelled error in one trial.
    n : int
        Trial length (required for an FRF; default the model's).
    f_max : float
        For an FRF: the cutoff of :meth:`BlockToeplitz.from_frf` (default fs/4).
    We, Wu : float or (ny,), float or (nu,), optional
        Output and input weights (>= 0 and > 0). Default: from J's per-channel gains, as
        :class:`GradientILC` derives them (``We = d_y²``, ``Wu = d_u⁻²``, d_y and d_u the
        equilibration of ``g_ij = max_ω |Ĵ_ij|``); 1 and 1 for SISO. A weight given is kept
        and the other is derived for it.

    Returns
    -------
    BlockToeplitz
        nu outputs, ny inputs, coefficients at the lags −(n−1) … n−1 (all a trial of n
        samples can use; the rest of the inverse's response is cut off).

    Raises
    ------
    TypeError
        A model of another type.
    ValueError
        ``alpha`` <= 0, ``gain`` outside (0, 2), an FRF without ``n``, bad weights, or a
        zero model.

    Examples
    --------
    The inverse of a first-order lag h(k) = 0.5^k is the FIR 1 − 0.5z⁻¹:

    >>> import numpy as np, milc
    >>> L = milc.design_inverse(milc.BlockToeplitz(0.5 ** np.arange(40), 64), alpha=1e-12)
    >>> np.round(L.markov[0, 0, 63:66], 6)
    array([ 1. , -0.5,  0. ])
    """
    from scipy import fft

    from .ident import FRF

    al = as_positive("alpha", alpha)
    gn = as_positive("gain", gain)
    if not gn < 2:
        raise ValueError(f"gain: expected a value in (0, 2), got {gn}")
    if isinstance(model, FRF):
        if n is None:
            raise ValueError("n: required when the model is an FRF")
        model = BlockToeplitz.from_frf(model.freqs_full, model.on_grid(), n, model.fs, f_max)
    if not isinstance(model, BlockToeplitz):
        raise TypeError(
            f"model: expected a milc.BlockToeplitz or a milc.ident.FRF, got {type(model).__name__}"
        )
    nn = model.n if n is None else as_int("n", n, 1)
    we = _channel_weight("We", We, model.ny, positive=False)
    wu = _channel_weight("Wu", Wu, model.nu, positive=True)
    g = _block_gains(model)
    if not np.max(g) > 0:
        raise ValueError("model: the model is zero, it has no inverse")
    if we is None or wu is None:
        dy, du = _balance(g, None if we is None else np.sqrt(we), None if wu is None else wu**-0.5)
        we, wu = dy**2, du**-2.0
    m = np.asarray(model.markov)
    size = fft.next_fast_len(max(4 * nn, 4 * m.shape[2]), real=True)
    w = 2 * np.pi * np.fft.rfftfreq(size)
    H = np.fft.rfft(m, size, axis=2) * np.exp(-1j * w * model.start)  # (ny, nu, nf)
    Hf = np.moveaxis(H, 2, 0)  # (nf, ny, nu)
    Hs = np.sqrt(we)[None, :, None] * Hf / np.sqrt(wu)[None, None, :]
    s = float(np.max(np.linalg.norm(Hs, ord=2, axis=(1, 2))))
    if not s > 0:
        raise ValueError("We: the weighted model We^½·J is zero, it has no inverse")
    Hh = np.conj(np.swapaxes(Hf, 1, 2))  # (nf, nu, ny)
    K = Hh @ (we[None, :, None] * Hf) + al * s**2 * np.diag(wu)
    Lf = gn * np.linalg.solve(K, Hh * we[None, None, :])  # (nf, nu, ny)
    h = np.fft.irfft(np.moveaxis(Lf, 0, 2), size, axis=2)  # lag k at index k mod size
    lags = np.arange(-(nn - 1), nn)
    return BlockToeplitz(h[:, :, lags % size], nn, -(nn - 1))


class GradientILC:
    """Gradient ILC with per-channel scaling: ``f_{j+1} = f_j + β·Wu⁻¹JᵀWe e_j``, steepest
    descent on ``||e_{j+1}||²_We`` in the metric ``||f||²_Wu``.

    Parameters
    ----------
    J : BlockToeplitz
        The model of the process sensitivity (IV.1–IV.2).
    beta : float or None
        The step. None: ``β = 1/σ̄(We^½ J Wu^{-½})²`` (σ̄ the largest singular value,
        computed matrix-free by the core, Lanczos bidiagonalisation), for which the error
        contracts monotonically when J0 = J.
    We : float, (ny,) or (n, ny), optional
        Diagonal output (error) weight, >= 0, as in :class:`milc.NormOptimalILC`. Default:
        derived from J (below).
    Wu : float, (nu,) or (n, nu), optional
        Diagonal input weight, > 0: the step on input channel i is divided by Wu_i. Default:
        derived from J (below).

    Raises
    ------
    TypeError
        J of another type, a non-real β.
    ValueError
        β <= 0, weights of the wrong shape or sign, or a zero J.

    Notes
    -----
    **The scaling rule** (defaults). J's per-channel gains are ``g_ij = max_ω |Ĵ_ij(e^{jω})|``
    (block i, j of J; on an FFT grid of at least 8 points per Markov parameter). Positive
    ``d_y`` (ny,) and ``d_u`` (nu,) equilibrate them (Ruiz's iteration):
    ``d_y,i ← d_y,i / √(max_j d_y,i g_ij d_u,j)`` and ``d_u,j ← d_u,j / √(max_i d_y,i g_ij
    d_u,j)`` until every row and every column of ``d_y,i g_ij d_u,j`` peaks at 1 (within 1 %;
    a zero row or column keeps 1), then each is scaled to geometric mean 1. ``We = d_y²`` and
    ``Wu = d_u⁻²``: in the units ``We^½ e`` and ``Wu^½ f`` every channel's strongest path has
    gain 1, so channels in N and N·m, m and rad learn at comparable rates. A weight given is
    kept and only the other side is balanced (``d_u,j = 1/max_i √We_i g_ij`` for a given We,
    with a per-sample We through its largest sample). SISO: We = Wu = 1, the unscaled law.

    **Monotonic convergence.** With J0 = J and ``G = We^½ J (βWu⁻¹)^½``,
    ``We^½ e_{j+1} = We^½ e_j − We^½ J βWu⁻¹ JᵀWe e_j = (I − GGᵀ) We^½ e_j``: a symmetric map
    with eigenvalues ``1 − βσ_i²``, σ_i the singular values of ``We^½ J Wu^{-½}``. So
    ``||e_{j+1}||_We <= ||e_j||_We`` for every trial exactly when ``0 < β <= 2/σ̄²``, for any
    positive diagonal Wu (a per-channel step is a descent step: its inner product with the
    gradient, ``β(JᵀWe e)ᵀWu⁻¹(JᵀWe e)``, is >= 0), and the default ``β = 1/σ̄²`` puts every
    factor in [0, 1): no sign flips, the largest directions learnt in one trial. Directions
    with small σ_i converge slowly: this is the law's price for needing only products with
    Jᵀ (no solve) — and, without a model at all, Jᵀe can be measured
    (:func:`model_free_gradient`).

    Examples
    --------
    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 30), 200)
    >>> ilc = milc.GradientILC(J)
    >>> round(ilc.beta * ilc.sigma_max**2, 12)
    1.0
    """

    __slots__ = ("_J", "_w", "_u", "_beta", "_sigma")
    is_basis_learner = False

    def __init__(
        self, J: BlockToeplitz, beta: float | None = None, We: Any = None, Wu: Any = None
    ) -> None:
        if not isinstance(J, BlockToeplitz):
            raise TypeError(f"J: expected a milc.BlockToeplitz, got {type(J).__name__}")
        w = None if We is None else _error_weight(We, J.n, J.ny)
        u = None if Wu is None else _input_weight(Wu, J.n, J.nu)
        g = _block_gains(J)
        if not np.max(g) > 0:
            raise ValueError(
                "J: the model is zero (every block's response is 0): there is no gradient to follow"
            )
        if w is None or u is None:
            dy, du = _balance(
                g,
                None if w is None else np.sqrt(np.max(w, axis=0)),
                None if u is None else np.max(u, axis=0) ** -0.5,
            )
            w = np.broadcast_to(dy**2, (J.n, J.ny)) if w is None else w
            u = np.broadcast_to(du**-2.0, (J.n, J.nu)) if u is None else u
        self._J = J
        self._w = np.array(w, dtype=np.float64)
        self._u = np.array(u, dtype=np.float64)
        self._sigma: float | None = None
        if beta is None:
            if not self.sigma_max > 0:
                raise ValueError("We: the weighted model We^½·J is zero: there is no gradient")
            sigma = self.sigma_max
            self._beta = 1.0 / sigma / sigma
            if not 0.0 < self._beta < np.inf:
                raise InvalidArgumentError(
                    f"J: the step 1/σ̄² (σ̄ = {sigma:.3g} of We^½·J·Wu^-½) leaves the float "
                    "range: give beta, or J, We and Wu in other units",
                    argument="J",
                )
        else:
            self._beta = as_positive("beta", beta)

    @property
    def J(self) -> BlockToeplitz:
        """The model J.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([2.0], 10)  # a pure gain of 2
        >>> milc.GradientILC(J).J is J
        True
        """
        return self._J

    @property
    def beta(self) -> float:
        """The step β (given, or 1/σ̄² by default).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([2.0], 10)  # a pure gain of 2
        >>> milc.GradientILC(J).beta, milc.GradientILC(J, beta=0.1).beta
        (0.25, 0.1)
        """
        return self._beta

    @property
    def We(self) -> NDArray[np.float64]:
        """The output weight per sample (n, ny), read-only (given or derived).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([2.0], 10)  # a pure gain of 2
        >>> milc.GradientILC(J, We=3.0).We.shape
        (10, 1)
        """
        return _readonly(self._w)

    @property
    def Wu(self) -> NDArray[np.float64]:
        """The input weight per sample (n, nu), read-only (given or derived).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([2.0], 10)  # a pure gain of 2
        >>> float(milc.GradientILC(J).Wu[0, 0])  # SISO: the unscaled law
        1.0
        """
        return _readonly(self._u)

    @property
    def sigma_max(self) -> float:
        """σ̄(We^½ J Wu^{-½}), the largest singular value of the scaled model (computed once).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([2.0], 10)  # a pure gain of 2
        >>> round(milc.GradientILC(J).sigma_max, 12)
        2.0
        """
        if self._sigma is None:
            self._sigma = _sigma_max(self._J, np.sqrt(self._w), self._u**-0.5)
        return self._sigma

    def gradient(self, e: ArrayLike) -> NDArray[np.float64]:
        """The gradient ``JᵀWe e`` of ½‖e‖²_We with respect to f, up to sign.

        Parameters
        ----------
        e : array_like, shape (n, ny)
            An error over the trial.

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            ``JᵀWe e``.

        Raises
        ------
        ValueError
            ``e`` of another shape, or not finite.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([2.0], 10)  # a pure gain of 2
        >>> milc.GradientILC(J).gradient(np.ones((10, 1)))[:2].ravel()
        array([2., 2.])
        """
        ee = as_signal("e", as_float_array("e", e), self._J.n, self._J.ny)
        return self._J.apply_transpose(self._w * ee)

    def update(self, f: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
        """f_{j+1} = f_j + β·Wu⁻¹JᵀWe e_j. Nothing changes on bad input.

        Parameters
        ----------
        f : array_like, shape (n, nu)
            The feedforward f_j of the trial (input units).
        e : array_like, shape (n, ny)
            The trial's error e_j (output units).

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            f_{j+1}.

        Raises
        ------
        ValueError
            Signals of other shapes or not finite, or a step that overflows (named).

        Examples
        --------
        With the default β = 1/σ̄² a pure gain is learnt in one trial:

        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([2.0], 10)  # a pure gain of 2
        >>> milc.GradientILC(J).update(np.zeros((10, 1)), np.full((10, 1), 4.0))[:2].ravel()
        array([2., 2.])
        """
        ff = as_signal("f", as_float_array("f", f), self._J.n, self._J.nu)
        with np.errstate(over="ignore", invalid="ignore"):
            step = (self._beta / self._u) * self.gradient(e)
            _non_finite("β·Wu⁻¹JᵀWe e", step, "the step β times the gradient")
            out = ff + step
        _non_finite("f + β·Wu⁻¹JᵀWe e", out, "the sum of f and the step")
        return out

    def __repr__(self) -> str:
        return f"GradientILC(J={self._J!r}, beta={self._beta:.6g})"


def _input_weight(Wu: Any, n: int, nu: int) -> NDArray[np.float64]:
    """A diagonal input weight (scalar, (nu,) or (n, nu)) as (n, nu), every entry > 0 (the
    step divides by it)."""
    u = _milc.weight_samples("Wu", as_float_array("Wu", Wu), n, nu)
    if np.any(u <= 0):
        t, c = (int(i[0]) for i in np.nonzero(u <= 0))
        raise ValueError(
            f"Wu: expected weights > 0 (the step divides by them), got {u[t, c]} at channel "
            f"{c}, sample {t}"
        )
    return u


def _sigma_max(J: BlockToeplitz, sw: NDArray[np.float64], su: NDArray[np.float64]) -> float:
    """σ̄(diag(sw)·J·diag(su)) with sw (n, ny), su (n, nu), by the core (matrix-free)."""
    return _milc.weighted_norm(J._op, sw.T.reshape(-1), su.T.reshape(-1))


def _experiments(pattern: NDArray[np.bool_]) -> list[list[tuple[int, int]]]:
    """Group the (output k, input i) blocks of J into experiments: blocks share one when
    they use distinct inputs and outputs and no block of the pattern couples them."""
    groups: list[list[tuple[int, int]]] = []
    for k, i in zip(*np.nonzero(pattern), strict=True):
        for g in groups:
            if all(
                k != k2 and i != i2 and not pattern[k, i2] and not pattern[k2, i] for k2, i2 in g
            ):
                g.append((int(k), int(i)))
                break
        else:
            groups.append([(int(k), int(i))])
    return groups


def model_free_gradient(
    plant: Any,
    reference: Any,
    f: ArrayLike,
    e: ArrayLike,
    We: Any = 1.0,
    *,
    pattern: ArrayLike | None = None,
    amplitude: float | None = None,
) -> NDArray[np.float64]:
    """``J0ᵀWe e`` measured on the plant, without a model, by time-reversed experiments.

    For a Toeplitz block, ``J_kiᵀ = P J_ki P`` with P the time reversal, so
    ``J_kiᵀ x = P(J_ki P x)``: run the plant with the feedforward f plus the reversed
    weighted error ``P(We e)_k`` on input i, and the change of output k is ``−J_ki P(We e)_k``.

    Parameters
    ----------
    plant : Plant
        The machine: ``run(reference, f)`` (:class:`milc.Plant`).
    reference : milc.reference.Reference
        The trial's reference (n samples).
    f, e : (n, nu), (n, ny)
        The feedforward of the trial just run and its measured error.
    We : float, (ny,) or (n, ny)
        Diagonal error weight.
    pattern : bool array (ny, nu), optional
        Which blocks J_ki (output k, input i) can be non-zero (default: all). Blocks with
        distinct inputs and outputs that the pattern does not couple share an experiment.
    amplitude : float, optional
        Peak of each injected signal in input units (default: the weighted error's own
        values); the result is scaled back, so it matters only for noise and saturation.

    Returns
    -------
    ndarray (n, nu)
        ``J0ᵀWe e``.

    Raises
    ------
    TypeError, ValueError
        Bad signals, pattern or amplitude (nothing is run on the plant then).

    Notes
    -----
    Cost in trials, per gradient: one per group of blocks — ny·nu for a full MIMO J, 1 for a
    SISO or a decoupled (diagonal-pattern) square J. Each experiment runs the reference
    extended by one sample held at r(0) before the trial (the injected signal is 0 there, so
    the trial's initial state is not changed by it) and the error of the unchanged trial on
    that extension is taken as ``[e(0), e]``: this assumes the plant starts every trial at
    rest at r(0), f(0) (true of :class:`milc.plants.ClosedLoop` and the virtual wire bonder)
    and repeats (deterministic apart from noise). Exact, to rounding, for a noise-free LTI
    plant; measurement noise enters the gradient once per experiment (average repeated
    experiments or lower the gain on a noisy machine). The plant's nonlinearities (friction)
    make it the gradient of the linearisation along the trial.

    Examples
    --------
    >>> import numpy as np, scipy.signal as sig, milc
    >>> from milc.plants import ClosedLoop
    >>> from milc.reference import Reference
    >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
    >>> r = Reference.from_samples(np.sin(np.linspace(0, 3, 50))[:, None], 1000.0)
    >>> trial = plant.run(r, np.zeros((50, 1)))
    >>> g = milc.model_free_gradient(plant, r, np.zeros((50, 1)), trial.e)
    >>> J0 = plant.process_sensitivity(50)
    >>> bool(np.allclose(g, J0.apply_transpose(trial.e), atol=1e-12))
    True
    """
    ny, nu, n, ff = _probe_setup(plant, reference, f)
    ee = as_signal("e", as_float_array("e", e), n, ny)
    w = _error_weight(We, n, ny)
    pat = _pattern(pattern, ny, nu)
    amp = None if amplitude is None else as_positive("amplitude", amplitude)
    return _transposed(plant, reference, ff, ee, w * ee, pat, amp)


def _plant_error(plant: Any, reference: Any, f: NDArray[np.float64], ny: int) -> Any:
    """The error of one probing trial, checked: finite, ny channels, one sample per sample of
    ``f`` (a plant that returns NaN or the wrong channels is named, never averaged in)."""
    e = as_float_array("plant.run(...).e", plant.run(reference, f).e)
    return as_signal("plant.run(...).e", e, f.shape[0], ny)


def _probe_setup(plant: Any, reference: Any, f: ArrayLike) -> tuple[int, int, int, Any]:
    """(ny, nu, n, f checked as (n, nu)) for experiments on ``plant`` along ``reference``."""
    from .reference import Reference

    if not isinstance(reference, Reference):
        raise TypeError(
            f"reference: expected a milc.reference.Reference, got {type(reference).__name__}"
        )
    ny, nu = int(plant.ny), int(plant.nu)
    n = np.asarray(reference.pos).shape[0]
    return ny, nu, n, as_signal("f", as_float_array("f", f), n, nu)


def _pattern(pattern: ArrayLike | None, ny: int, nu: int) -> NDArray[np.bool_]:
    """The checked block pattern (ny, nu) of J; None: every block."""
    if pattern is None:
        return np.ones((ny, nu), dtype=bool)
    pat = np.asarray(pattern)
    if pat.dtype != bool:
        raise TypeError(f"pattern: expected a bool array, got dtype {pat.dtype}")
    if pat.shape != (ny, nu):
        raise ValueError(f"pattern: expected shape ({ny}, {nu}), got {pat.shape}")
    return pat


def _extended(reference: Any) -> Any:
    """The reference with one sample held at r(0) before the trial: a signal injected from
    the next sample on leaves the trial's initial state (at rest at r(0), f(0)) unchanged."""
    from .reference import Reference

    pos = np.asarray(reference.pos)
    return Reference.from_samples(
        np.vstack([pos[:1], pos]), reference.fs, t0=float(reference.t0) - 1.0 / reference.fs
    )


def _transposed(
    plant: Any,
    reference: Any,
    ff: NDArray[np.float64],
    ee: NDArray[np.float64],
    x: NDArray[np.float64],
    pat: NDArray[np.bool_],
    amp: float | None,
) -> NDArray[np.float64]:
    """``J0ᵀx`` (n, nu) by the time-reversed experiments of :func:`model_free_gradient`
    around the trial (f, its error e), one plant run per group of blocks."""
    n, nu, ny = ff.shape[0], ff.shape[1], ee.shape[1]
    rev = x[::-1]  # P x
    scale = np.ones(ny)
    if amp is not None:
        peak = np.max(np.abs(rev), axis=0)
        scale = np.where(peak > 0, amp / np.where(peak > 0, peak, 1.0), 1.0)
    ext = _extended(reference)
    f_ext = np.vstack([ff[:1], ff])
    e_ext = np.vstack([ee[:1], ee])
    out = np.zeros((n, nu))
    for group in _experiments(pat):
        inject = f_ext.copy()
        for k, i in group:
            inject[1:, i] += scale[k] * rev[:, k]
        ep = _plant_error(plant, ext, inject, ny)
        for k, i in group:
            out[:, i] += ((e_ext[1:, k] - ep[1:, k]) / scale[k])[::-1]
    return out
