"""The piecewise-polynomial engine behind :class:`Reference`: channels as an initial value
plus superposed rest-to-rest moves, each a piecewise polynomial in normalised local time,
evaluated analytically (position to snap) at any time."""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _milc
from .._validate import (
    as_float_array,
    as_names,
    as_positive,
    as_positive_int,
    as_real,
    check_size,
    frozen,
)

#: The derivatives a reference evaluates, in order.
ORDERS = ("pos", "vel", "acc", "jerk", "snap")


@dataclass(frozen=True, eq=False)
class _Piece:
    """A rest-to-rest move: polynomials on ``breaks[i] <= t < breaks[i+1]`` in the normalised
    local time ``u = (t - breaks[i]) / h[i]``; zero before ``breaks[0]``, ``final`` after."""

    breaks: NDArray[np.float64]  # (m+1,)
    coefs: NDArray[np.float64]  # (m, deg+1): p(u) = sum_k coefs[i, k] u^k
    final: float

    def __post_init__(self) -> None:
        if not (
            np.all(np.isfinite(self.breaks))
            and np.all(np.isfinite(self.coefs))
            and math.isfinite(self.final)
        ):
            raise ValueError(
                f"reference: a move of distance {self.final!r} from t = {float(self.breaks[0])!r}"
                " s has a polynomial that is not finite: a distance, a duration or a factor is "
                "too extreme for float64"
            )

    def scaled(self, g: float) -> _Piece:
        with np.errstate(over="ignore", invalid="ignore"):
            return _Piece(self.breaks, self.coefs * g, self.final * g)

    def delayed(self, dt: float) -> _Piece:
        return _Piece(self.breaks + dt, self.coefs, self.final)

    def evaluate(self, t: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        """Add derivatives 0..4 at times ``t`` to ``out`` (5, len(t))."""
        b = self.breaks
        if len(b) > 65:
            # many segments (a sampled setpoint): each time gathers its segment's polynomial
            seg = np.searchsorted(b, t, side="right") - 1
            out[0, seg >= len(b) - 1] += self.final
            inside = np.flatnonzero((seg >= 0) & (seg < len(b) - 1))
            si = seg[inside]
            h = b[si + 1] - b[si]
            part = np.zeros((5, inside.size))
            self._horner((t[inside] - b[si]) / h, self.coefs[si].T, 1.0 / h, part)
            out[:, inside] += part
            return
        if t.size > 1 and np.all(t[1:] >= t[:-1]):
            # sorted times (the sampling grid): each segment is a contiguous slice
            cut = np.searchsorted(t, b, side="left")
            out[0, cut[-1] :] += self.final
            for i in range(len(b) - 1):
                if cut[i + 1] > cut[i]:
                    sl = slice(int(cut[i]), int(cut[i + 1]))
                    h = b[i + 1] - b[i]
                    self._horner((t[sl] - b[i]) / h, self.coefs[i], 1.0 / h, out[:, sl])
            return
        out[0, t >= b[-1]] += self.final
        seg = np.searchsorted(b, t, side="right") - 1
        for i in range(len(b) - 1):
            idx = np.nonzero(seg == i)[0]
            if idx.size:
                h = b[i + 1] - b[i]
                part = np.zeros((5, idx.size))
                self._horner((t[idx] - b[i]) / h, self.coefs[i], 1.0 / h, part)
                out[:, idx] += part

    @staticmethod
    def _horner(
        u: NDArray[np.float64], c: NDArray[np.float64], inv_h: Any, out: NDArray[np.float64]
    ) -> None:
        """out[k] += d^k/dt^k of p(u) = sum_j c[j] u^j, u = (t - t_i) h^-1, k = 0..4 (``c[j]``
        and ``inv_h`` scalars, or one per time)."""
        deg = c.shape[0] - 1
        acc = np.empty_like(u)
        for order in range(min(5, deg + 1)):
            fac = [math.factorial(k) / math.factorial(k - order) for k in range(order, deg + 1)]
            acc[...] = c[deg] * fac[-1]
            for k in range(deg - 1, order - 1, -1):
                acc *= u
                acc += c[k] * fac[k - order]
            acc *= inv_h**order
            out[order] += acc


@dataclass(frozen=True)
class Evaluation:
    """Reference derivatives at times ``t``, as returned by :meth:`Reference.at`.

    Parameters
    ----------
    t : ndarray, shape (m,)
        The times in seconds.
    pos, vel, acc, jerk, snap : ndarray, shape (m, c)
        Position r and its derivatives of order 1 … 4 at ``t`` (units of r per s^k).

    Examples
    --------
    >>> from milc.reference import Reference
    >>> ev = Reference.ramp([0.0], [2.0], 10, 1000.0).at([0.001, 0.002])
    >>> ev.pos[:, 0], ev.vel[:, 0]
    (array([0.002, 0.004]), array([2., 2.]))
    """

    t: NDArray[np.float64]
    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    acc: NDArray[np.float64]
    jerk: NDArray[np.float64]
    snap: NDArray[np.float64]

    def stacked(self) -> NDArray[np.float64]:
        """All five as one array, derivative order first.

        Returns
        -------
        ndarray, shape (5, m, c)
            ``pos``, ``vel``, ``acc``, ``jerk``, ``snap`` stacked.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> Reference.ramp([0.0], [2.0], 10, 1000.0).at([0.0, 0.001]).stacked().shape
        (5, 2, 1)
        """
        return np.stack([self.pos, self.vel, self.acc, self.jerk, self.snap])


class Reference:
    """A multi-channel setpoint r(t) with analytic derivatives, sampled on ``t0 + k/fs``.

    Attributes ``pos``, ``vel``, ``acc``, ``jerk``, ``snap`` are read-only arrays (n, c) on the
    sampling grid (computed once, then cached); :meth:`at` evaluates at arbitrary times.
    Build it with :func:`point_to_point`, :func:`snap_limited`, :func:`stack`, ``+``,
    :meth:`constant`, :meth:`ramp` or :meth:`from_samples` rather than calling the
    constructor. References are immutable and pickle.

    Parameters
    ----------
    initial : sequence of float, length c
        Position of each channel before its first move.
    pieces : sequence of sequences of moves, length c
        The rest-to-rest moves of each channel (piecewise polynomials of the private engine;
        the constructors above make them).
    n : int
        Number of samples (>= 1).
    fs : float
        Sampling frequency in Hz (> 0).
    t0 : float
        Time of sample 0 in seconds.
    names : sequence of str, optional
        Channel names (default ``x, y, z`` up to three channels, else ``c0, c1, …``).

    Raises
    ------
    ValueError
        Not one list of moves per channel, ``n`` or ``fs`` not positive, a last sample time
        that is not finite, names that are not distinct identifiers.

    Examples
    --------
    >>> from milc.reference import point_to_point
    >>> r = point_to_point([1e-3, 0.0], 0.01, 0.0, 20, 1000.0)
    >>> r.pos.shape, r.names, float(r.final[0])
    ((20, 2), ('x', 'y'), 0.001)
    """

    __slots__ = ("_initial", "_pieces", "_n", "_fs", "_t0", "_names", "_cache")

    def __init__(
        self,
        initial: Sequence[float] | NDArray[np.float64],
        pieces: Sequence[Sequence[_Piece]],
        n: int,
        fs: float,
        t0: float = 0.0,
        names: Sequence[str] | None = None,
    ):
        self._initial = tuple(float(v) for v in initial)
        self._pieces = tuple(tuple(p) for p in pieces)
        if len(self._pieces) != len(self._initial) or not self._initial:
            raise ValueError("pieces: expected one list of moves per channel (>= 1 channel)")
        self._n = as_positive_int("n", n)
        self._fs = as_positive("fs", fs)
        self._t0 = as_real("t0", t0)
        if not math.isfinite(self._t0 + (self._n - 1) / self._fs):
            raise ValueError(
                f"n, fs: the last sample time t0 + (n - 1)/fs is not finite "
                f"(n = {self._n}, fs = {self._fs!r})"
            )
        self._names = channel_names(names, len(self._initial))
        self._cache: NDArray[np.float64] | None = None

    def _like(self, initial: Any = None, pieces: Any = None, t0: float | None = None,
              n: int | None = None, fs: float | None = None) -> Reference:  # fmt: skip
        """A reference with this one's grid and names, some parts replaced."""
        return Reference(
            self._initial if initial is None else initial,
            self._pieces if pieces is None else pieces,
            self._n if n is None else n,
            self._fs if fs is None else fs,
            self._t0 if t0 is None else t0,
            self._names,
        )

    # -- grid ------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of samples.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.n
        4
        """
        return self._n

    @property
    def fs(self) -> float:
        """Sampling frequency in Hz.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.fs
        1000.0
        """
        return self._fs

    @property
    def channels(self) -> int:
        """Number of channels c.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.channels
        2
        """
        return len(self._initial)

    @property
    def names(self) -> tuple[str, ...]:
        """Channel names (default ``x, y, z`` for up to three channels, else ``c0, c1, …``);
        basis terms refer to them, e.g. ``acc_x``.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.names
        ('x', 'y')
        """
        return self._names

    def renamed(self, names: Sequence[str]) -> Reference:
        """The same reference with other channel names.

        Parameters
        ----------
        names : sequence of str
            One distinct name per channel (letters, digits and ``_``).

        Returns
        -------
        Reference
            The same trajectory and grid, renamed.

        Raises
        ------
        ValueError
            Not one name per channel, repeated names, or a name with other characters.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.renamed(["a", "b"]).names
        ('a', 'b')
        """
        return Reference(self._initial, self._pieces, self._n, self._fs, self._t0, names)

    @property
    def t0(self) -> float:
        """Time of sample 0 in seconds (non-zero after :meth:`shifted`).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.t0, r.shifted(0.5).t0
        (0.0, 0.0005)
        """
        return self._t0

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times ``t0 + k/fs`` (n,).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.t
        array([0.   , 0.001, 0.002, 0.003])
        """
        check_size("reference grid", (2, self._n))
        return self._t0 + np.arange(self._n) / self._fs

    @property
    def initial(self) -> NDArray[np.float64]:
        """Position of each channel before its first move (c,).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.initial
        array([0., 1.])
        """
        return np.array(self._initial)

    @property
    def final(self) -> NDArray[np.float64]:
        """Position of each channel after its last move (c,).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.final  # a ramp ends one sample period after its last sample
        array([0.008, 1.   ])
        """
        return np.array(
            [
                x0 + sum(p.final for p in ps)
                for x0, ps in zip(self._initial, self._pieces, strict=True)
            ]
        )

    # -- evaluation ------------------------------------------------------------------------
    def derivatives(self, t: ArrayLike) -> NDArray[np.float64]:
        """Derivatives of order 0 … 4 (position … snap) at arbitrary times.

        Parameters
        ----------
        t : array_like of float
            Times in seconds (flattened), finite.

        Returns
        -------
        ndarray, shape (5, len(t), c)
            Position, velocity, acceleration, jerk and snap, derivative order first.

        Raises
        ------
        ValueError
            A time that is not finite, or a derivative that overflows float64 (the message
            names the order, the channel and the time).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.derivatives([0.0005])[:2, 0, 0].tolist()  # position and velocity of x
        [0.001, 2.0]
        """
        tt = as_float_array("t", t)
        if tt.ndim != 1:
            tt = tt.reshape(-1)
        if not np.all(np.isfinite(tt)):
            raise ValueError("t: times must be finite")
        check_size("reference derivatives", (6, tt.shape[0], self.channels))
        out = np.zeros((5, tt.shape[0], self.channels))
        buf = np.zeros((5, tt.shape[0]))
        with np.errstate(over="ignore", invalid="ignore"):
            for ch, (x0, ps) in enumerate(zip(self._initial, self._pieces, strict=True)):
                buf[:] = 0.0
                buf[0] = x0
                for p in ps:
                    p.evaluate(tt, buf)
                out[:, :, ch] = buf
        if not np.all(np.isfinite(out)):
            q, k, ch = (int(v) for v in np.argwhere(~np.isfinite(out))[0])
            raise ValueError(
                f"reference: the {ORDERS[q]} of channel {ch} ({self._names[ch]!r}) is not "
                f"finite at t = {float(tt[k])!r} s (index {k}): a distance, a duration or a "
                "bound is too extreme for float64"
            )
        return out

    def at(self, t: ArrayLike) -> Evaluation:
        """Analytic evaluation at arbitrary times (fractional samples welcome).

        Parameters
        ----------
        t : float or array_like of float
            Times in seconds, finite.

        Returns
        -------
        Evaluation
            ``pos`` … ``snap`` at ``t``, each (len(t), c).

        Raises
        ------
        ValueError
            As :meth:`derivatives`.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.at(0.0015).pos
        array([[0.003, 1.   ]])
        """
        tt = np.atleast_1d(as_float_array("t", t)).reshape(-1)
        d = self.derivatives(tt)
        return Evaluation(tt, d[0], d[1], d[2], d[3], d[4])

    def _grid(self) -> NDArray[np.float64]:
        if self._cache is None:
            self._cache = frozen(self.derivatives(self.t))
        return self._cache

    @property
    def pos(self) -> NDArray[np.float64]:
        """Position r (n, c).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.pos[:, 0]
        array([0.   , 0.002, 0.004, 0.006])
        """
        return np.asarray(self._grid()[0])

    @property
    def vel(self) -> NDArray[np.float64]:
        """Velocity ṙ (n, c).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.vel[:, 0]  # the ramp's velocity, at every sample
        array([2., 2., 2., 2.])
        """
        return np.asarray(self._grid()[1])

    @property
    def acc(self) -> NDArray[np.float64]:
        """Acceleration r̈ (n, c).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.acc[:, 0]
        array([0., 0., 0., 0.])
        """
        return np.asarray(self._grid()[2])

    @property
    def jerk(self) -> NDArray[np.float64]:
        """Jerk d³r/dt³ (n, c).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.jerk.shape
        (4, 2)
        """
        return np.asarray(self._grid()[3])

    @property
    def snap(self) -> NDArray[np.float64]:
        """Snap d⁴r/dt⁴ (n, c).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.snap.shape
        (4, 2)
        """
        return np.asarray(self._grid()[4])

    def stacked(self) -> NDArray[np.float64]:
        """Derivatives 0 … 4 on the sampling grid as one array.

        Returns
        -------
        ndarray, shape (5, n, c)
            ``pos``, ``vel``, ``acc``, ``jerk``, ``snap`` (read-only, cached).

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.stacked().shape
        (5, 4, 2)
        """
        return self._grid()

    @classmethod
    def constant(
        cls, values: ArrayLike, n: int, fs: float, *, names: Sequence[str] | None = None
    ) -> Reference:
        """A reference that stays at ``values`` for ``n`` samples.

        Parameters
        ----------
        values : float or array_like, shape (c,)
            The constant position of each channel.
        n : int
            Number of samples.
        fs : float
            Sampling frequency in Hz.
        names : sequence of str, optional
            Channel names.

        Returns
        -------
        Reference
            c channels without moves.

        Raises
        ------
        ValueError
            Non-finite values, ``n`` or ``fs`` not positive, bad names.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> Reference.constant([1.0, 2.0], 3, 100.0).pos
        array([[1., 2.],
               [1., 2.],
               [1., 2.]])
        """
        v = _per_channel("values", values)
        return cls(v, [[] for _ in v], n, fs, names=names)

    @classmethod
    def ramp(
        cls,
        start: ArrayLike,
        velocity: ArrayLike,
        n: int,
        fs: float,
        *,
        names: Sequence[str] | None = None,
    ) -> Reference:
        """Constant velocity over the trial: ``start + velocity·t`` for t = 0 … (n − 1)/fs,
        the velocity ``velocity`` at every sample, the last included (the move ends one
        sample period after it, at t = n/fs, and is held from there).

        Parameters
        ----------
        start : float or array_like, shape (c,)
            Position at t = 0 of each channel (or one for all).
        velocity : float or array_like, shape (c,)
            Velocity of each channel (units of r per s).
        n : int
            Number of samples.
        fs : float
            Sampling frequency in Hz.
        names : sequence of str, optional
            Channel names.

        Returns
        -------
        Reference
            One move per channel with a non-zero velocity.

        Raises
        ------
        ValueError
            Non-finite values, lengths that do not broadcast, ``n`` or ``fs`` not positive.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> Reference.ramp(1.0, 10.0, 3, 100.0).pos[:, 0]
        array([1. , 1.1, 1.2])
        """
        n = as_positive_int("n", n)
        fs = as_positive("fs", fs)
        c, a = _broadcast(start=start, velocity=velocity)
        T = n / fs  # beyond the last sample, so that every sample lies on the ramp
        pieces: list[_Piece | None] = []
        for ch in range(c):
            v = float(a["velocity"][ch])
            if v == 0.0:
                pieces.append(None)
            else:
                pieces.append(_Piece(np.array([0.0, T]), np.array([[0.0, v * T]]), v * T))
        return _build(a["start"], pieces, n, fs, names)

    # -- from samples ------------------------------------------------------------------------
    @classmethod
    def from_samples(
        cls,
        pos: ArrayLike,
        fs: float,
        *,
        derivatives: Mapping[str, ArrayLike] | None = None,
        names: Sequence[str] | None = None,
        t0: float = 0.0,
        degree: int = 7,
    ) -> Reference:
        """A reference from sampled positions (n, c): a logger's setpoint, or one's own
        trajectory generator's, on the grid ``t0 + k/fs``.

        Without ``derivatives`` each channel becomes the interpolating spline of ``degree``
        (odd, default 7) through its samples, with not-a-knot end conditions
        (:func:`scipy.interpolate.make_interp_spline`), as piecewise polynomials: velocity …
        snap are its analytic derivatives, and :meth:`shifted` (time-delay compensation,
        fractional samples) evaluates it between the samples; where the samples stay exactly
        equal (a setpoint at rest) it is held exactly constant. The spline reproduces every
        polynomial of degree <= ``degree`` exactly, so the paper's 7th-order moves are exact
        within a move; where the profile itself is less smooth than the spline (a poly7
        move's snap jumps at its start and end) the derivatives are smeared over a few
        samples. Measured at 10 kHz (``tests/test_reference.py``), relative to each
        derivative's peak: on a 20 Hz sine velocity 3e-13, acceleration 8e-11, jerk 7e-9,
        snap 3e-6; on poly7 moves of 12–35 ms, 30 samples away from a move's start or end
        2e-12, 8e-10, 1e-7, 4e-6, and at them up to 1e-6, 4e-5, 2e-2, 0.5 (the snap's jump).

        ``derivatives`` may give ``"vel"``, ``"acc"``, ``"jerk"`` and ``"snap"`` (each (n, c),
        the lower orders present for every higher one): each channel is then the piecewise
        Hermite polynomial of degree 2m − 1 that matches the m given orders (position
        included) at every sample, and orders above the given ones are its derivatives.

        Before ``t0`` the reference holds its first sample; beyond the last sample the last
        piece is extrapolated for one sample period (a look-ahead of up to one sample), then
        the reference holds there.

        Parameters
        ----------
        pos : array_like, shape (n, c) or (n,)
            Sampled positions, n >= 2, finite.
        fs : float
            Sampling frequency in Hz.
        derivatives : mapping of str to array_like, optional
            Sampled ``"vel"``, ``"acc"``, ``"jerk"``, ``"snap"`` (each (n, c)) that the
            reference matches at every sample (Hermite interpolation).
        names : sequence of str, optional
            Channel names.
        t0 : float
            Time of sample 0 in seconds.
        degree : int
            Odd degree in [3, 15] of the interpolating spline (without ``derivatives``).

        Returns
        -------
        Reference
            One piece per channel through the samples.

        Raises
        ------
        ValueError
            ``pos`` of the wrong shape or not finite, too few samples for the spline, an
            even or out-of-range ``degree``, derivatives of the wrong shape or with a lower
            order missing.

        Examples
        --------
        A setpoint logged by one's own trajectory generator, at rest before and after the move:

        >>> import numpy as np
        >>> from milc.reference import Reference
        >>> u = np.linspace(0, 1, 100)
        >>> pos = 1e-3 * np.r_[np.zeros(50), u**2 * (3 - 2 * u), np.ones(50)]
        >>> r = Reference.from_samples(pos[:, None], 1000.0, names=["x"])
        >>> r
        Reference(channels=1, names=['x'], n=200, fs=1000, t0=0, moves=[1])
        >>> bool(np.allclose(r.pos[:, 0], pos, atol=1e-15))  # the samples are kept
        True
        """
        from scipy.interpolate import make_interp_spline

        p = as_float_array("pos", pos)
        if p.ndim == 1:
            p = p.reshape(-1, 1)
        if p.ndim != 2 or p.shape[0] < 2 or p.shape[1] < 1:
            raise ValueError(f"pos: expected positions of shape (n >= 2, c >= 1), got {p.shape}")
        n, c = p.shape
        _milc.check_signal("pos", p, n, c)
        rate = as_positive("fs", fs)
        start = as_real("t0", t0)
        k = as_positive_int("degree", degree)
        if k % 2 == 0 or not 3 <= k <= 15:
            raise ValueError(f"degree: expected an odd degree in [3, 15], got {k}")
        given = _given_derivatives(derivatives, n, c)
        if not given and n <= k:
            raise ValueError(f"pos: a spline of degree {k} needs more than {k} samples, got {n}")
        t = start + np.arange(n) / rate
        pieces = []
        for ch in range(c):
            y = p[:, ch] - p[0, ch]
            if given:
                ders = np.stack([y, *(g[:, ch] for g in given)])
                pieces.append(_hermite_piece(t, ders, t[-1] + 1 / rate))
            else:
                spline = make_interp_spline(t, y, k=k)
                pieces.append(_flat_at_rest(_piece_from_spline(spline, t[-1] + 1 / rate), t, y, k))
        return cls(p[0], [[pc] for pc in pieces], n, rate, start, names)

    # -- transformations -------------------------------------------------------------------
    def shifted(self, samples: float) -> Reference:
        """The same trajectory sampled at ``t_k + samples/fs``: r_shifted[k] = r(t_k + s/fs).

        ``samples`` may be fractional; a positive shift looks ahead (time-delay compensation,
        half a sample compensates a zero-order hold).

        Parameters
        ----------
        samples : float
            The shift in samples (fractional allowed).

        Returns
        -------
        Reference
            The same moves with ``t0`` increased by ``samples/fs``.

        Raises
        ------
        ValueError
            A shift that is not a finite number.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.shifted(0.5).pos[:2, 0]
        array([0.001, 0.003])
        """
        s = as_real("samples", samples)
        return self._like(t0=self._t0 + s / self._fs)

    def delayed(self, seconds: ArrayLike) -> Reference:
        """Every move of each channel starts ``seconds`` later.

        Parameters
        ----------
        seconds : float or array_like, shape (c,)
            The delay in seconds, one for all channels or one per channel.

        Returns
        -------
        Reference
            The delayed moves on the same grid.

        Raises
        ------
        ValueError
            Not one value or one per channel, or a value that is not finite.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.delayed(0.001).pos[:, 0]
        array([0.   , 0.   , 0.002, 0.004])
        """
        d = _per_channel("seconds", seconds, self.channels)
        pieces = [[p.delayed(dc) for p in ps] for ps, dc in zip(self._pieces, d, strict=True)]
        return self._like(pieces=pieces)

    def scaled(self, factor: ArrayLike) -> Reference:
        """Moves scaled by ``factor`` (scalar or one per channel) about each initial position.

        ``r.scaled([1.05, 0.95, 1.0])`` is the paper's ±5 % setpoint change (III.7): the
        displacements and all derivatives scale, the initial positions and timing stay.

        Parameters
        ----------
        factor : float or array_like, shape (c,)
            The scale, one for all channels or one per channel.

        Returns
        -------
        Reference
            The scaled moves on the same grid.

        Raises
        ------
        ValueError
            Not one value or one per channel, or a value that is not finite.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.scaled(1.05).final
        array([0.0084, 1.    ])
        """
        f = _per_channel("factor", factor, self.channels)
        pieces = [[p.scaled(fc) for p in ps] for ps, fc in zip(self._pieces, f, strict=True)]
        return self._like(pieces=pieces)

    def select(self, channels: int | Sequence[int]) -> Reference:
        """The sub-reference of the given channel index or indices.

        Parameters
        ----------
        channels : int or sequence of int
            Channel indices in [0, c), in the order wanted.

        Returns
        -------
        Reference
            Those channels, with their names.

        Raises
        ------
        TypeError
            An index that is not an integer.
        ValueError
            An index out of range.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.select([1]).names, r.select(1).pos[:, 0]
        (('y',), array([1., 1., 1., 1.]))
        """
        many = isinstance(channels, (Sequence, np.ndarray))
        raw: list[Any] = list(channels) if many else [channels]  # type: ignore[arg-type]
        idx: list[int] = []
        for k in raw:
            if isinstance(k, bool) or not isinstance(k, numbers.Integral):
                raise TypeError(f"channels: expected integer indices, got {k!r}")
            idx.append(int(k))
            if not 0 <= int(k) < self.channels:
                raise ValueError(f"channels: index {k} out of range for {self.channels} channels")
        return Reference(
            [self._initial[k] for k in idx],
            [self._pieces[k] for k in idx],
            self._n,
            self._fs,
            self._t0,
            [self._names[k] for k in idx],
        )

    def with_grid(self, n: int | None = None, fs: float | None = None) -> Reference:
        """The same trajectory on another sampling grid.

        Parameters
        ----------
        n : int, optional
            Trial length in samples (default: this one's).
        fs : float, optional
            Sampling frequency in Hz (default: this one's).

        Returns
        -------
        Reference
            The same moves sampled on ``t0 + k/fs``, k = 0 … n − 1.

        Raises
        ------
        ValueError
            ``n`` or ``fs`` not positive.

        Examples
        --------
        >>> from milc.reference import Reference
        >>> r = Reference.ramp([0.0, 1.0], [2.0, 0.0], 4, 1000.0)
        >>> r.with_grid(n=2, fs=500.0).pos[:, 0]
        array([0.   , 0.004])
        """
        return self._like(n=n, fs=fs)

    def _check_compatible(self, other: Reference, what: str) -> None:
        if not isinstance(other, Reference):
            raise TypeError(f"{what}: expected a Reference, got {type(other).__name__}")
        if (self._n, self._fs, self._t0) != (other._n, other._fs, other._t0):
            raise ValueError(
                f"{what}: grids differ: (n, fs, t0) = {(self._n, self._fs, self._t0)} vs "
                f"{(other._n, other._fs, other._t0)}"
            )

    def __add__(self, other: object) -> Reference:
        """Superposition: initial values and moves add (sequences of moves)."""
        if not isinstance(other, Reference):
            return NotImplemented
        self._check_compatible(other, "other")
        if other.channels != self.channels:
            raise ValueError(f"other: expected {self.channels} channels, got {other.channels}")
        return self._like(
            initial=[a + b for a, b in zip(self._initial, other._initial, strict=True)],
            pieces=[a + b for a, b in zip(self._pieces, other._pieces, strict=True)],
        )

    def __reduce__(self) -> tuple[Any, ...]:
        return (Reference, (self._initial, self._pieces, self._n, self._fs, self._t0, self._names))

    def __repr__(self) -> str:
        moves = [len(p) for p in self._pieces]
        return (
            f"Reference(channels={self.channels}, names={list(self._names)}, n={self._n}, "
            f"fs={self._fs:g}, "
            f"t0={self._t0:g}, moves={moves})"
        )


# ---- helpers ---------------------------------------------------------------------------------
def channel_names(names: Sequence[str] | None, c: int) -> tuple[str, ...]:
    """Channel names: ``names`` checked (c distinct names of letters, digits and ``_``), or
    the defaults ``x, y, z`` for up to three channels, ``c0, c1, …`` for more."""
    if names is None:
        return ("x", "y", "z")[:c] if c <= 3 else tuple(f"c{k}" for k in range(c))
    out = as_names("names", names, c)
    for k, nm in enumerate(out):
        if not all(ch.isalnum() or ch == "_" for ch in nm):
            raise ValueError(f"names[{k}]: expected a name of letters, digits and '_', got {nm!r}")
    return out


def _given_derivatives(
    derivatives: Mapping[str, ArrayLike] | None, n: int, c: int
) -> list[NDArray[np.float64]]:
    """The given derivatives in order vel, acc, …, checked: (n, c), finite, no gaps."""
    if derivatives is None:
        return []
    if not isinstance(derivatives, Mapping):
        raise TypeError(
            f"derivatives: expected a mapping such as {{'vel': …, 'acc': …}}, got "
            f"{type(derivatives).__name__}"
        )
    unknown = [k for k in derivatives if k not in ORDERS[1:]]
    if unknown:
        raise ValueError(
            f"derivatives: unknown orders {unknown}; expected some of {list(ORDERS[1:])}"
        )
    out = []
    for order in ORDERS[1:]:
        if order not in derivatives:
            break
        a = as_float_array(f"derivatives[{order!r}]", derivatives[order])
        if a.ndim == 1 and c == 1:
            a = a.reshape(-1, 1)
        _milc.check_signal(f"derivatives[{order!r}]", a, n, c)
        out.append(a)
    missing = [k for k in derivatives if k not in ORDERS[1 : 1 + len(out)]]
    if missing:
        raise ValueError(
            f"derivatives: {missing} given without the lower orders; give "
            f"{list(ORDERS[1 : 1 + len(out) + 1])} …"
        )
    return out


def _hermite_piece(t: NDArray[np.float64], ders: NDArray[np.float64], end: float) -> _Piece:
    """The piecewise Hermite polynomial of degree 2m − 1 matching derivatives 0..m−1
    (``ders`` (m, n)) at every sample, in the normalised local time u = (t − t_i)/h; extended
    to ``end`` by the last piece. With c_q the coefficient of u^q, the m lower ones are
    y_i^(q) h^q / q!; the m upper ones solve Σ_q q!/(q−k)! c_q = y_{i+1}^(k) h^k, k < m."""
    m = ders.shape[0]
    deg = 2 * m - 1
    breaks = np.append(t, end)
    h = np.diff(breaks)[: t.size - 1]
    fact = np.array([math.factorial(q) for q in range(deg + 1)], dtype=np.float64)
    scale = h[:, None] ** np.arange(m)[None, :]  # (n-1, m): h^k
    lower = ders[:, :-1].T * scale / fact[:m]
    # conditions at u = 1: Σ_q falling(q, k) c_q = y^(k)(t_{i+1}) h^k
    fall = np.array([[fact[q] / fact[q - kk] if q >= kk else 0.0 for q in range(deg + 1)]
                     for kk in range(m)])  # fmt: skip
    rhs = ders[:, 1:].T * scale - lower @ fall[:, :m].T
    upper = np.linalg.solve(fall[:, m:], rhs.T).T
    coefs = np.concatenate([lower, upper], axis=1)
    # the last sample: its derivatives extrapolated over one more sample period (a Taylor
    # polynomial of degree m − 1 padded with zeros)
    h_last = end - t[-1]
    last = np.zeros(deg + 1)
    last[:m] = ders[:, -1] * h_last ** np.arange(m) / fact[:m]
    coefs = np.vstack([coefs, last])
    return _Piece(breaks, np.ascontiguousarray(coefs), float(np.sum(last)))


def _flat_at_rest(piece: _Piece, t: NDArray[np.float64], y: NDArray[np.float64], k: int) -> _Piece:
    """The spline held exactly constant on the intervals between samples that lie in a run of
    equal samples reaching ``k`` + 1 samples beyond both ends of the interval: a setpoint at
    rest stays at rest (the spline's ringing from a distant move, ~1e-12 of the move there,
    would otherwise give sign(vel) = ±1 where the velocity is 0)."""
    n = y.size
    # start[i]: the first sample of the run of equal samples that contains sample i
    new_run = np.concatenate([[True], y[1:] != y[:-1]])
    start = np.maximum.accumulate(np.where(new_run, np.arange(n), 0))
    coefs = np.array(piece.coefs)
    left = np.searchsorted(t, piece.breaks[:-1], side="left")
    lo = np.maximum(0, left - k)
    hi = np.minimum(n - 1, left + 1 + k)
    flat = (start[hi] <= lo) & (left < n - 1)
    if not np.any(flat):
        return piece
    coefs[flat] = 0.0
    coefs[flat, 0] = y[left[flat]]
    return _Piece(piece.breaks, coefs, piece.final)


def _piece_from_spline(spline: Any, end: float) -> _Piece:
    """A move from a SciPy ``BSpline``: one polynomial per knot interval, its Taylor
    coefficients the spline's derivatives at the interval's left end (evaluated by the
    B-spline itself, which takes any degree); extended to ``end`` by the last interval's
    polynomial, ``final`` its value there."""
    k = int(spline.k)
    knots = np.unique(spline.t[k : spline.t.size - k])
    breaks = np.append(knots[:-1], end)
    h = np.diff(breaks)
    fact = np.array([math.factorial(q) for q in range(k + 1)], dtype=np.float64)
    ders = np.stack([spline(knots[:-1], nu=q) for q in range(k + 1)], axis=1)  # (m, k+1)
    coefs = ders / fact[None, :] * h[:, None] ** np.arange(k + 1)[None, :]
    return _Piece(breaks, np.ascontiguousarray(coefs), float(np.sum(coefs[-1])))


def _per_channel(name: str, x: Any, c: int | None = None) -> NDArray[np.float64]:
    """A scalar or a 1-D sequence; broadcast to ``c`` channels when given."""
    a = as_float_array(name, x)
    if a.ndim > 1:
        raise ValueError(f"{name}: expected a scalar or one value per channel, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite values, got {a.tolist()!r}")
    if c is None:
        return np.atleast_1d(a)
    if a.ndim == 0:
        return np.full(c, float(a))
    if a.shape[0] != c:
        raise ValueError(
            f"{name}: expected a scalar or {c} values (one per channel), got {a.shape[0]}"
        )
    return a


def _broadcast(**kw: Any) -> tuple[int, dict[str, NDArray[np.float64]]]:
    arrs = {k: _per_channel(k, v) for k, v in kw.items()}
    sizes = {k: a.shape[0] for k, a in arrs.items() if np.ndim(kw[k]) > 0}
    c = max(sizes.values(), default=1)
    for k, s in sizes.items():
        if s != c:
            raise ValueError(f"{k}: expected {c} values (one per channel), got {s}")
    return c, {k: (np.full(c, a[0]) if a.shape[0] == 1 and c > 1 else a) for k, a in arrs.items()}


def _build(
    initial: NDArray[np.float64],
    pieces: list[_Piece | None],
    n: int,
    fs: float,
    names: Sequence[str] | None,
) -> Reference:
    moves = [[p] if p is not None else [] for p in pieces]
    return Reference(initial, moves, n, fs, names=names)


def stack(*references: Reference, names: Sequence[str] | None = None) -> Reference:
    """Channels of several references on the same grid, side by side (e.g. [rx, ry, rz]).

    Parameters
    ----------
    *references : Reference
        References on the same grid (n, fs, t0).
    names : sequence of str, optional
        Names of the stacked channels; default the channels' own names when they are
        distinct, else the defaults (``x, y, z`` for three channels).

    Returns
    -------
    Reference
        All channels, in the order given.

    Raises
    ------
    ValueError
        No reference, or grids that differ.
    TypeError
        An argument that is not a Reference.

    Examples
    --------
    >>> from milc.reference import Reference, stack
    >>> rx = Reference.constant([1.0], 3, 100.0, names=["x"])
    >>> rz = Reference.constant([2.0], 3, 100.0, names=["z"])
    >>> stack(rx, rz).names
    ('x', 'z')
    """
    if not references:
        raise ValueError("references: expected at least one Reference")
    first = references[0]
    for k, r in enumerate(references):
        first._check_compatible(r, f"references[{k}]")
    if names is None:
        own = [nm for r in references for nm in r.names]
        names = own if len(set(own)) == len(own) else None
    return Reference(
        [x for r in references for x in r._initial],
        [p for r in references for p in r._pieces],
        first.n,
        first.fs,
        first.t0,
        names,
    )
