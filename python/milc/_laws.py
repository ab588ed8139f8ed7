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
from ._operators import BlockToeplitz
from ._validate import as_float_array, as_int, as_signal, check_finite
from .reference import _finite as _real
from .reference import _positive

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


def _channels_of(a: NDArray[np.float64]) -> int | None:
    return None if a.ndim == 1 else int(a.shape[0])


class Filter:
    """A discrete LTI filter ``b(z⁻¹)/a(z⁻¹)`` applied to each channel of a signal (n, c).

    Parameters
    ----------
    b, a : array (k,) or (channels, k)
        Numerator and denominator coefficients in powers of z⁻¹ (SciPy's ``lfilter``
        convention): one filter for every channel, or one row per channel. ``a[..., 0]``
        must not be 0.
    lead : int
        A lead of ``lead`` >= 0 samples: the filter is ``z^lead · b/a``, a non-causal filter
        (``y[t] = (b/a · x)[t + lead]`` with x = 0 after the trial's end, as in (IV.1)).
    zero_phase : bool
        Apply the filter forward and backward (:func:`scipy.signal.filtfilt`, its default
        odd padding): zero phase, magnitude ``|b/a|²``. Needs more samples than the padding
        (3·max(len(a), len(b))) and no lead.

    Raises
    ------
    ValueError
        Bad shapes, non-finite coefficients, ``a[..., 0] == 0``, a negative lead, or a lead
        with ``zero_phase``.
    TypeError
        Non-numeric coefficients or a non-integer lead.

    Notes
    -----
    The frequency response (:meth:`frequency_response`) is ``e^{jω·lead} b(e^{-jω})/a(e^{-jω})``
    with ω = 2πf/fs, and ``|b(e^{-jω})/a(e^{-jω})|²`` (real, >= 0) for ``zero_phase``.

    Examples
    --------
    >>> import numpy as np, milc
    >>> F = milc.Filter([1.0, 1.0], [2.0], lead=1)  # (x[t+1] + x[t]) / 2, x = 0 after the end
    >>> F.apply(np.arange(4.0)[:, None]).ravel()
    array([0.5, 1.5, 2.5, 1.5])
    """

    __slots__ = ("_b", "_a", "_lead", "_zero_phase")

    def __init__(
        self, b: ArrayLike, a: ArrayLike = 1.0, *, lead: int = 0, zero_phase: bool = False
    ) -> None:
        bb, aa = _coefficients("b", b), _coefficients("a", a)
        cb, ca = _channels_of(bb), _channels_of(aa)
        if cb is not None and ca is not None and cb != ca:
            raise ValueError(f"a: expected {cb} rows to match b, got {ca}")
        if np.any(aa[..., 0] == 0):
            raise ValueError("a: expected a[..., 0] != 0 (the filter must be realisable)")
        if not isinstance(zero_phase, bool):
            raise TypeError(f"zero_phase: expected a bool, got {type(zero_phase).__name__}")
        ld = as_int("lead", lead, 0)
        if ld and zero_phase:
            raise ValueError("lead: a zero-phase filter has no lead (expected lead = 0)")
        self._b, self._a, self._lead, self._zero_phase = bb, aa, ld, zero_phase

    @property
    def b(self) -> NDArray[np.float64]:
        """Numerator coefficients, read-only."""
        return self._b

    @property
    def a(self) -> NDArray[np.float64]:
        """Denominator coefficients, read-only."""
        return self._a

    @property
    def lead(self) -> int:
        """The lead in samples (>= 0)."""
        return self._lead

    @property
    def zero_phase(self) -> bool:
        """Whether the filter runs forward and backward."""
        return self._zero_phase

    @property
    def channels(self) -> int | None:
        """The number of channels the coefficients are given for (None: any)."""
        cb, ca = _channels_of(self._b), _channels_of(self._a)
        return cb if cb is not None else ca

    def _row(self, c: NDArray[np.float64], ch: int) -> NDArray[np.float64]:
        return c if c.ndim == 1 else c[ch]

    def apply(self, x: ArrayLike, name: str = "x") -> NDArray[np.float64]:
        """The filtered signal (n, c) of ``x`` (n, c); ``name`` names ``x`` in errors."""
        from scipy import signal

        c = self.channels
        xx = as_float_array(name, x)
        xx = as_signal(name, xx, None, c if c is not None else (xx.shape[1] if xx.ndim == 2 else 1))
        n, nc = xx.shape
        out = np.empty((n, nc))
        pad = 3 * max(self._b.shape[-1], self._a.shape[-1])
        if self._zero_phase and n <= pad:
            raise ValueError(f"{name}: a zero-phase filter needs more than {pad} samples, got {n}")
        ld = self._lead
        for ch in range(nc):
            b, a = self._row(self._b, ch), self._row(self._a, ch)
            if self._zero_phase:
                out[:, ch] = signal.filtfilt(b, a, xx[:, ch])
            else:  # the lead: the input is zero after the trial's end (IV.1)
                out[:, ch] = signal.lfilter(b, a, np.concatenate([xx[:, ch], np.zeros(ld)]))[ld:]
        return out

    def frequency_response(self, freqs: ArrayLike, fs: float) -> NDArray[np.complex128]:
        """The response at ``freqs`` (Hz), shape (channels or 1, nf): see Notes."""
        from scipy import signal

        fr = as_float_array("freqs", freqs).reshape(-1)
        fs = _positive("fs", fs)
        rows = self.channels or 1
        out = np.empty((rows, fr.size), dtype=complex)
        for ch in range(rows):
            _, h = signal.freqz(self._row(self._b, ch), self._row(self._a, ch), fr, fs=fs)
            h = np.abs(h) ** 2 if self._zero_phase else h
            out[ch] = h * np.exp(2j * np.pi * fr * self._lead / fs)
        return out

    def __repr__(self) -> str:
        return (
            f"Filter(nb={self._b.shape[-1]}, na={self._a.shape[-1]}, lead={self._lead}, "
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
    if isinstance(op, BlockToeplitz):
        return op.apply(x)
    return op.apply(x, name)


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

    Notes
    -----
    On a repeating task with the true J0, ``e_{j+1} = S r − J0 Q (f_j + L e_j)``; in the
    frequency domain the iteration converges monotonically where
    ``σ̄(Q(e^{jω})(I − L(e^{jω}) Ĵ0(e^{jω}))) < 1`` for every ω (a sufficient condition for
    long trials, Bristow, Tharayil & Alleyne 2006): check it on a measured FRF with
    :func:`milc.robust_convergence`. The converged error is not zero where Q < 1: Q trades
    tracking above its cutoff for robustness.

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
            L = Filter([_real("L", L)])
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
        """The robustness filter (None: identity)."""
        return self._Q

    @property
    def L(self) -> Filter | BlockToeplitz:
        """The learning filter."""
        return self._L

    def update(self, f: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
        """f_{j+1} (n, nu) from f_j (n, nu) and e_j (n, ny). Nothing changes on bad input."""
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
        g = ff + _apply(L, ee, "e")
        return g if self._Q is None else _apply(self._Q, g, "f")

    def __repr__(self) -> str:
        return f"FilterILC(Q={self._Q!r}, L={self._L!r})"


def design_lowpass(cutoff: float, fs: float, order: int = 2, *, zero_phase: bool = True) -> Filter:
    """A Butterworth low-pass Q filter (:func:`scipy.signal.butter`).

    Parameters
    ----------
    cutoff : float
        The Butterworth cutoff in Hz, 0 < cutoff < fs/2.
    fs : float
        Sample rate in Hz.
    order : int
        Butterworth order, 1..8.
    zero_phase : bool
        Forward-backward (default): ``Q(e^{jω}) = |B(e^{jω})|² = 1/(1 + (ω/ω_c)^{2·order})``
        in the analogue prototype's warped frequency, real and >= 0, −6 dB (1/2) at the cutoff,
        falling twice as fast (in dB) as the one-way filter; otherwise the causal filter B.

    Returns
    -------
    Filter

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

    fs = _positive("fs", fs)
    fc = _positive("cutoff", cutoff)
    if not fc < fs / 2:
        raise ValueError(f"cutoff: expected a value below fs/2 = {fs / 2:g} Hz, got {fc:g}")
    od = as_int("order", order, 1, 8)
    b, a = signal.butter(od, fc, fs=fs)
    return Filter(b, a, zero_phase=zero_phase)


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
    fs = _positive("fs", fs)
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


def design_inverse(
    model: Any,
    *,
    alpha: float = 1e-4,
    gain: float = 1.0,
    n: int | None = None,
    f_max: float | None = None,
) -> BlockToeplitz:
    """A regularised, non-causal inverse of the model as a learning filter L (nu × ny).

    Per frequency of a fine grid, ``L(e^{jω}) = gain·(ĴᴴĴ + α·s²·I)⁻¹Ĵᴴ`` with
    ``s = max_ω σ̄(Ĵ(e^{jω}))``: the Tikhonov-regularised (MIMO) inverse, close to Ĵ⁻¹ where
    σ(Ĵ) ≫ √α·s and rolled off where the model has no gain (the non-minimum-phase zeros and
    high-frequency roll-off that make the exact inverse unbounded).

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
        ``alpha`` <= 0, ``gain`` outside (0, 2), or an FRF without ``n``.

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

    al = _positive("alpha", alpha)
    gn = _positive("gain", gain)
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
    m = np.asarray(model.markov)
    size = fft.next_fast_len(max(4 * nn, 4 * m.shape[2]), real=True)
    w = 2 * np.pi * np.fft.rfftfreq(size)
    H = np.fft.rfft(m, size, axis=2) * np.exp(-1j * w * model.start)  # (ny, nu, nf)
    Hf = np.moveaxis(H, 2, 0)  # (nf, ny, nu)
    s = float(np.max(np.linalg.norm(Hf, ord=2, axis=(1, 2))))
    if not s > 0:
        raise ValueError("model: the model is zero, it has no inverse")
    Hh = np.conj(np.swapaxes(Hf, 1, 2))  # (nf, nu, ny)
    K = Hh @ Hf + al * s**2 * np.eye(model.nu)
    Lf = gn * np.linalg.solve(K, Hh)  # (nf, nu, ny)
    h = np.fft.irfft(np.moveaxis(Lf, 0, 2), size, axis=2)  # lag k at index k mod size
    lags = np.arange(-(nn - 1), nn)
    return BlockToeplitz(h[:, :, lags % size], nn, -(nn - 1))


class GradientILC:
    """Gradient ILC: ``f_{j+1} = f_j + β·JᵀWe e_j``, steepest descent on ``||e_{j+1}||²_We``.

    Parameters
    ----------
    J : BlockToeplitz
        The model of the process sensitivity (IV.1–IV.2).
    beta : float or None
        The step. None: ``β = 1/σ̄(We^½ J)²`` (σ̄ the largest singular value, computed
        matrix-free by ARPACK, densely for small problems), for which the error contracts
        monotonically when J0 = J.
    We : float, (ny,) or (n, ny)
        Diagonal error weight, >= 0, as in :class:`milc.NormOptimalILC`.

    Raises
    ------
    TypeError
        J of another type, a non-real β.
    ValueError
        β <= 0, or weights of the wrong shape or sign.

    Notes
    -----
    With J0 = J, ``We^½ e_{j+1} = (I − β We^½JJᵀWe^½) We^½ e_j``: each singular direction of
    ``We^½J`` (singular value σ_i) is scaled by ``1 − βσ_i²``, so ``||e_{j+1}||_We <=
    ||e_j||_We`` for every trial exactly when ``0 < β <= 2/σ̄²`` (monotonic convergence), and
    ``β = 1/σ̄²`` makes every factor lie in [0, 1): no sign flips, the largest directions
    learnt in one trial. Directions with small σ_i converge slowly: this is the law's price
    for needing only products with Jᵀ (no solve) — and, without a model at all, Jᵀe can be
    measured (:func:`model_free_gradient`).

    Examples
    --------
    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 30), 200)
    >>> ilc = milc.GradientILC(J)
    >>> round(ilc.beta * ilc.sigma_max**2, 12)
    1.0
    """

    __slots__ = ("_J", "_w", "_beta", "_sigma")
    is_basis_learner = False

    def __init__(self, J: BlockToeplitz, beta: float | None = None, We: Any = 1.0) -> None:
        if not isinstance(J, BlockToeplitz):
            raise TypeError(f"J: expected a milc.BlockToeplitz, got {type(J).__name__}")
        self._J = J
        self._w = _error_weight(We, J.n, J.ny)
        self._sigma: float | None = None
        self._beta = self.sigma_max**-2 if beta is None else _positive("beta", beta)

    @property
    def J(self) -> BlockToeplitz:
        """The model J."""
        return self._J

    @property
    def beta(self) -> float:
        """The step β."""
        return self._beta

    @property
    def sigma_max(self) -> float:
        """σ̄(We^½ J), the largest singular value of the weighted model (computed once)."""
        if self._sigma is None:
            self._sigma = _sigma_max(self._J, np.sqrt(self._w))
        return self._sigma

    def gradient(self, e: ArrayLike) -> NDArray[np.float64]:
        """``JᵀWe e`` (n, nu) for an error e (n, ny)."""
        ee = as_signal("e", as_float_array("e", e), self._J.n, self._J.ny)
        return self._J.apply_transpose(self._w * ee)

    def update(self, f: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
        """f_{j+1} = f_j + β·JᵀWe e_j, (n, nu). Nothing changes on bad input."""
        ff = as_signal("f", as_float_array("f", f), self._J.n, self._J.nu)
        return ff + self._beta * self.gradient(e)

    def __repr__(self) -> str:
        return f"GradientILC(J={self._J!r}, beta={self._beta:.6g})"


def _sigma_max(J: BlockToeplitz, sw: NDArray[np.float64]) -> float:
    """σ̄(diag(sw)·J) with sw (n, ny): dense SVD for small problems, else ARPACK."""
    n, ny, nu = J.n, J.ny, J.nu
    if n * max(ny, nu) <= 400:
        D = J.to_dense() * sw.T.reshape(-1)[:, None]
        return float(np.linalg.norm(D, 2))
    from scipy.sparse.linalg import LinearOperator, svds

    def mv(v: NDArray[np.float64]) -> NDArray[np.float64]:
        u = np.asarray(v, dtype=np.float64).reshape(nu, n).T
        return np.asarray((sw * J.apply(u)).T.reshape(-1))

    def rmv(v: NDArray[np.float64]) -> NDArray[np.float64]:
        e = np.asarray(v, dtype=np.float64).reshape(ny, n).T
        return np.asarray(J.apply_transpose(sw * e).T.reshape(-1))

    op = LinearOperator((n * ny, n * nu), matvec=mv, rmatvec=rmv, dtype=np.float64)
    v0 = np.ones(min(op.shape))
    s = svds(op, k=1, return_singular_vectors=False, v0=v0, tol=1e-8)
    return float(s[0])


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
    amp = None if amplitude is None else _positive("amplitude", amplitude)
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
