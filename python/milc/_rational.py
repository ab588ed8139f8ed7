"""Rational basis functions: f = A(θ_a)⁻¹ B(θ_b) r, numerator and denominator both linear in
their parameters, learnt by an inner iteration per trial (the paper's future-work direction,
after Bolder & Oomen, IEEE TCST 2015, and van Zundert, Bolder & Oomen, Automatica 2016).

The numerator B(θ_b) r = Ψθ_b is a :class:`milc.Basis` (built with :class:`milc.BasisBuilder`
on the trial's reference); the denominator A(θ_a) = 1 + Σ_k θ_a,k ξ_k acts on the feedforward
itself, ξ_k a derivative filter (central differences) of one or more input rows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._basis import Basis
from ._ilc import BasisILC, ConvergenceAnalysis, _check_J, _weight
from ._operators import BlockToeplitz
from ._theta import Theta, align
from ._validate import (
    as_choice,
    as_float_array,
    as_iterations,
    as_names,
    as_nonnegative,
    as_positive,
    as_real,
    as_signal,
)

__all__ = ["Denominator", "RationalBasisILC", "RationalReport"]

_F = NDArray[np.float64]

Method = Literal["sk", "iv"]
Unstable = Literal["reflect", "noncausal"]
METHODS = ("sk", "iv")
UNSTABLE = ("reflect", "noncausal")

#: Central-difference stencils of the derivative filters ξ, coefficients of x[t + l] for the
#: lags l = -2 … 2, before the factor fs^order.
STENCILS: dict[str, tuple[int, tuple[float, ...]]] = {
    "vel": (1, (0.0, -0.5, 0.0, 0.5, 0.0)),
    "acc": (2, (0.0, 1.0, -2.0, 1.0, 0.0)),
    "jerk": (3, (-0.5, 1.0, 0.0, -1.0, 0.5)),
    "snap": (4, (1.0, -4.0, 6.0, -4.0, 1.0)),
}
LAG: int = _milc.DENOMINATOR_LAG  # the stencils span the lags -LAG … LAG


class Denominator:
    """The denominator A(θ_a) = 1 + Σ_k θ_a,k ξ_k of a rational basis, acting on the
    feedforward f (n, nu).

    Parameters
    ----------
    columns : mapping name → {row: order}
        One θ_a per entry, in θ order; on each named row it multiplies the derivative
        ``order`` of that row's feedforward, an order of the basis builder's vocabulary:
        ``"vel"``, ``"acc"``, ``"jerk"`` or ``"snap"`` (d/dt … d⁴/dt⁴).
    rows : sequence of str
        Names of the nu input rows (those of the numerator's :class:`milc.BasisBuilder`).
    fs : float
        Sample rate in Hz: the derivatives are central differences with step 1/fs.
    fixed : mapping row → {order: coefficient}, optional
        Terms of A that are not learnt: A(θ_a) = 1 + Σ_row,order c·ξ_order + Σ_k θ_a,k ξ_k,
        e.g. ``{"x": {"acc": 1/ω²}}`` holds a mode's frequency at a model's while θ_a learns
        its damping.

    Raises
    ------
    ValueError
        An unknown row or order, an empty column, fs <= 0, a fixed coefficient that is not
        finite, or a fixed term that is also learnt (naming the row and order).
    TypeError
        ``columns`` or ``fixed`` not a mapping.

    Notes
    -----
    The derivative filters are central differences (lags −2 … 2, no delay), so per row
    A is a Laurent polynomial a(q) = Σ_l α_l q^l with a(1) = 1 (the derivatives vanish at
    DC). Its inverse is applied as the stable filter: the roots of q^LAG a(q) inside the unit
    circle causally, those outside anti-causally (backwards in time; see
    :class:`RationalBasisILC`'s ``unstable``), with zero initial and final conditions.

    Examples
    --------
    A(θ_a) = 1 + a1·d/dt + a2·d²/dt² on the row ``x``:

    >>> import milc
    >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
    >>> den
    Denominator(rows=['x'], columns={'a1': {'x': 'vel'}, 'a2': {'x': 'acc'}}, fs=1000)
    >>> den.coefficients([0.0, 1e-6])[0]  # α_l of x[t + l], l = -2 … 2
    array([ 0.,  1., -1.,  1.,  0.])
    """

    __slots__ = ("_columns", "_rows", "_fs", "_stencil", "_fixed", "_base")
    _columns: dict[str, dict[str, str]]
    _fixed: dict[str, dict[str, float]]
    _base: NDArray[np.float64]
    _rows: tuple[str, ...]
    _fs: float
    _stencil: NDArray[np.float64]

    def __init__(
        self,
        columns: Mapping[str, Mapping[str, str]],
        rows: Sequence[str],
        fs: float,
        fixed: Mapping[str, Mapping[str, float]] | None = None,
    ) -> None:
        self._rows = as_names("rows", rows)
        self._fs = as_positive("fs", fs)
        if not isinstance(columns, Mapping):
            raise TypeError(
                f"columns: expected a mapping name -> {{row: order}}, got {type(columns).__name__}"
            )
        names = as_names("columns", list(columns))
        cols: dict[str, dict[str, str]] = {}
        # stencil[k, r, :] the coefficients of column k on row r (lags -LAG … LAG)
        stencil = np.zeros((len(names), len(self._rows), 2 * LAG + 1))
        for k, name in enumerate(names):
            terms = columns[name]
            if not isinstance(terms, Mapping) or not terms:
                raise ValueError(f"column {name!r}: expected a mapping row -> order, got {terms!r}")
            cols[name] = {}
            for row, order in terms.items():
                if row not in self._rows:
                    raise ValueError(
                        f"column {name!r}: unknown row {row!r}; rows are {list(self._rows)}"
                    )
                if not isinstance(order, str) or order not in STENCILS:
                    raise ValueError(
                        f"column {name!r}, row {row!r}: expected an order of {list(STENCILS)}, "
                        f"got {order!r}"
                    )
                power, coef = STENCILS[order]
                stencil[k, self._rows.index(row)] = np.asarray(coef) * self._fs**power
                cols[name][str(row)] = order
        self._columns = cols
        self._stencil = stencil
        self._fixed, self._base = self._fixed_terms(fixed)

    def _fixed_terms(
        self, fixed: Mapping[str, Mapping[str, float]] | None
    ) -> tuple[dict[str, dict[str, float]], NDArray[np.float64]]:
        """The fixed terms as given and the constant part of α: δ0 plus their stencils."""
        base = np.zeros((len(self._rows), 2 * LAG + 1))
        base[:, LAG] = 1.0
        if fixed is None:
            return {}, base
        if not isinstance(fixed, Mapping):
            raise TypeError(
                f"fixed: expected a mapping row -> {{order: coefficient}}, got "
                f"{type(fixed).__name__}"
            )
        learnt = {(row, order) for terms in self._columns.values() for row, order in terms.items()}
        out: dict[str, dict[str, float]] = {}
        for row, terms in fixed.items():
            if row not in self._rows:
                raise ValueError(f"fixed: unknown row {row!r}; rows are {list(self._rows)}")
            if not isinstance(terms, Mapping):
                raise TypeError(
                    f"fixed, row {row!r}: expected a mapping order -> coefficient, got "
                    f"{type(terms).__name__}"
                )
            out[str(row)] = {}
            for order, c in terms.items():
                if not isinstance(order, str) or order not in STENCILS:
                    raise ValueError(
                        f"fixed, row {row!r}: expected an order of {list(STENCILS)}, got {order!r}"
                    )
                if (row, order) in learnt:
                    raise ValueError(
                        f"fixed, row {row!r}, order {order!r}: the term is also learnt (a column)"
                    )
                v = as_real(f"fixed, row {row!r}, order {order!r}", c)
                power, coef = STENCILS[order]
                base[self._rows.index(row)] += v * np.asarray(coef) * self._fs**power
                out[str(row)][order] = v
        return out, base

    @property
    def names(self) -> tuple[str, ...]:
        """The θ_a names, in order.

        Examples
        --------
        >>> import milc
        >>> den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=1e3)
        >>> den.names
        ('a1',)
        """
        return tuple(self._columns)

    @property
    def rows(self) -> tuple[str, ...]:
        """The input rows.

        Examples
        --------
        >>> import milc
        >>> den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=1e3)
        >>> den.rows
        ('x',)
        """
        return self._rows

    @property
    def fs(self) -> float:
        """Sample rate in Hz.

        Examples
        --------
        >>> import milc
        >>> den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=1e3)
        >>> den.fs
        1000.0
        """
        return self._fs

    @property
    def columns(self) -> dict[str, dict[str, str]]:
        """The columns as given: name → {row: order} (a copy).

        Examples
        --------
        >>> import milc
        >>> den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=1e3)
        >>> den.columns
        {'a1': {'x': 'vel'}}
        """
        return {k: dict(v) for k, v in self._columns.items()}

    @property
    def fixed(self) -> dict[str, dict[str, float]]:
        """The fixed terms: row → {order: coefficient} (a copy; empty if none).

        Examples
        --------
        >>> import milc
        >>> den = milc.Denominator({"a1": {"x": "vel"}}, ["x"], 1e3, fixed={"x": {"acc": 1e-4}})
        >>> den.fixed
        {'x': {'acc': 0.0001}}
        """
        return {k: dict(v) for k, v in self._fixed.items()}

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON or TOML, read back by :meth:`from_dict`.

        Returns
        -------
        dict
            ``rows`` (list of str), ``fs`` (Hz), ``columns`` (name → {row: order}) and
            ``fixed`` (row → {order: coefficient}).

        Examples
        --------
        >>> import milc
        >>> den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=1e3)
        >>> den.to_dict()
        {'rows': ['x'], 'fs': 1000.0, 'columns': {'a1': {'x': 'vel'}}, 'fixed': {}}
        """
        return {"rows": list(self._rows), "fs": self._fs, "columns": self.columns,
                "fixed": self.fixed}  # fmt: skip

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Denominator:
        """The denominator :meth:`to_dict` wrote.

        Parameters
        ----------
        d : mapping
            Keys ``rows``, ``fs``, ``columns`` and, optionally, ``fixed``.

        Returns
        -------
        Denominator

        Raises
        ------
        TypeError
            ``d`` is not a mapping.
        ValueError
            A missing or unknown key (named), or values the constructor rejects.

        Examples
        --------
        >>> import milc
        >>> den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=1e3)
        >>> milc.Denominator.from_dict(den.to_dict()) == den
        True
        """
        if not isinstance(d, Mapping):
            raise TypeError(f"denominator: expected a mapping, got {type(d).__name__}")
        keys = {"rows", "fs", "columns", "fixed"}
        missing = sorted(keys - {"fixed"} - set(d))
        extra = sorted(set(d) - keys)
        if missing or extra:
            raise ValueError(
                f"denominator: expected the keys rows, fs, columns (and fixed); missing "
                f"{missing}, unknown {extra}"
            )
        return cls(d["columns"], d["rows"], d["fs"], d.get("fixed") or None)

    def coefficients(self, theta_a: ArrayLike) -> NDArray[np.float64]:
        """The coefficients α of each row's Laurent polynomial a(q) = 1 + Σ fixed + Σ θ_a,k ξ_k(q).

        Parameters
        ----------
        theta_a : array_like, shape (nθ_a,)
            The denominator's parameters, in :attr:`names` order.

        Returns
        -------
        numpy.ndarray, shape (nu, 5)
            Per row the coefficients of x[t + l], l = −2 … 2.

        Raises
        ------
        ValueError
            ``theta_a`` of another length.

        Examples
        --------
        >>> import milc
        >>> den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=1e3)
        >>> den.coefficients([1e-3])  # 1 + 1e-3·d/dt by central differences
        array([[ 0. , -0.5,  1. ,  0.5,  0. ]])
        """
        th = as_float_array("theta_a", theta_a)
        if th.shape != (len(self._columns),):
            raise ValueError(f"theta_a: expected shape ({len(self._columns)},), got {th.shape}")
        return np.asarray(np.einsum("k,krl->rl", th, self._stencil) + self._base)

    def apply(self, theta_a: ArrayLike, x: ArrayLike) -> NDArray[np.float64]:
        """A(θ_a) x: each row's filter a(q) of :meth:`coefficients` on the signal x (II.4's
        denominator, central differences, zero outside the trial).

        Parameters
        ----------
        theta_a : array_like
            The denominator's parameters, one per column (θ order).
        x : array_like
            The signal, shape (n, nu): one column per input row (or a stack (n, nu, k),
            e.g. basis columns, filtered each).

        Returns
        -------
        numpy.ndarray
            A(θ_a) x, the shape of x.

        Examples
        --------
        >>> import numpy as np, milc
        >>> den = milc.Denominator({"a_x": {"x": "acc"}}, ["x"], 1000.0)
        >>> x = np.zeros((5, 1)); x[2] = 1.0
        >>> den.apply([1e-6], x)[:, 0]  # 1 + 1e-6·d²/dt²: −2·1e-6·fs² at the pulse
        array([ 0.,  1., -1.,  1.,  0.])
        """
        return _fir(self.coefficients(theta_a), self._signal(x))

    def apply_inverse(self, theta_a: ArrayLike, x: ArrayLike) -> NDArray[np.float64]:
        """A(θ_a)⁻¹ x: the stable inverse of each row's a(q) on the signal x, causal for the
        roots inside the unit circle and anti-causal for those outside (the rational basis'
        feedforward f = A(θ_a)⁻¹Ψθ_b, II.4, with ``unstable="noncausal"``).

        Parameters
        ----------
        theta_a : array_like
            The denominator's parameters, one per column (θ order).
        x : array_like
            The signal, shape (n, nu): one column per input row (or a stack (n, nu, k)).

        Returns
        -------
        numpy.ndarray
            A(θ_a)⁻¹ x, the shape of x; ``apply(theta_a, apply_inverse(theta_a, x))`` is x
            up to the trial's edges.

        Examples
        --------
        >>> import numpy as np, milc
        >>> den = milc.Denominator({"a_x": {"x": "vel"}}, ["x"], 1000.0)
        >>> x = np.zeros((400, 1)); x[200] = 1.0
        >>> y = den.apply_inverse([1e-3], x)
        >>> bool(np.allclose(den.apply([1e-3], y)[50:350], x[50:350]))
        True
        """
        inv = [_row_inverse(a) for a in self.coefficients(theta_a)]
        return _apply_inverse(inv, self._signal(x))

    def _signal(self, x: ArrayLike) -> NDArray[np.float64]:
        """x as a finite (n, nu) signal, or a stack (n, nu, k) of them (basis columns)."""
        a = as_float_array("x", x)
        if a.ndim == 3:
            for k in range(a.shape[2]):
                as_signal(f"x[:, :, {k}]", a[:, :, k], None, len(self._rows))
            return a
        return as_signal("x", a, None, len(self._rows))

    def derivative(self, k: int, f: NDArray[np.float64]) -> NDArray[np.float64]:
        """ξ_k f: column k's derivative filter on the feedforward f (zero outside the trial).

        Parameters
        ----------
        k : int
            The column's index, in :attr:`names` order.
        f : numpy.ndarray, shape (n, nu)
            The feedforward.

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            ξ_k f, in the units of f per second to the derivative's order.

        Examples
        --------
        >>> import numpy as np, milc
        >>> den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=1e3)
        >>> den.derivative(0, np.arange(4.0)[:, None]).ravel()  # 1 per sample at 1 kHz
        array([ 500., 1000., 1000., -1000.])
        """
        return _fir(self._stencil[k], f)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Denominator):
            return NotImplemented
        return (self._columns, self._rows, self._fs, self._fixed) == (
            other._columns,
            other._rows,
            other._fs,
            other._fixed,
        )

    __hash__ = None  # type: ignore[assignment]

    def __reduce__(self) -> tuple[Any, ...]:
        return (Denominator, (self.columns, list(self._rows), self._fs, self.fixed or None))

    def __repr__(self) -> str:
        fixed = f", fixed={self._fixed}" if self._fixed else ""
        return (
            f"Denominator(rows={list(self._rows)}, columns={self._columns}, fs={self._fs:g}{fixed})"
        )


def _fir(alpha: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """out[t, r] = Σ_l alpha[r, l + LAG] x[t + l, r] (zero outside 0 … n−1); x (n, nu, …)."""
    n, nu = x.shape[:2]
    x3 = np.ascontiguousarray(x, dtype=np.float64).reshape(n, nu, -1)
    out = _milc.denominator_fir(np.ascontiguousarray(alpha, dtype=np.float64), x3)
    return out.reshape(x.shape)


@dataclass(frozen=True)
class _RowInverse:
    """The stable inverse of one row's a(q): causal poly (q⁻¹), anti-causal poly (q), gain,
    and the shift q^s."""

    causal: NDArray[np.float64]
    anticausal: NDArray[np.float64]
    gain: float
    shift: int
    roots: NDArray[np.complex128]


def _row_inverse(alpha: NDArray[np.float64]) -> _RowInverse:
    """Factor q^LAG a(q) = p·Π(q − z_i) and split the roots at the unit circle (roots with
    |z| < 1 causal, the others anti-causal), in the core (``milc._milc.row_inverse``)."""
    gain, causal, anticausal, shift, roots = _milc.row_inverse(
        np.ascontiguousarray(alpha, dtype=np.float64)
    )
    return _RowInverse(
        causal=np.asarray(causal), anticausal=np.asarray(anticausal), gain=gain, shift=shift,
        roots=roots,
    )  # fmt: skip


def _apply_inverse(inv: Sequence[_RowInverse], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """A(θ_a)⁻¹ x per row, x (n, nu, …): the stable inverse of each row's filter, all
    columns in one pass of the core (``milc._milc.stable_inverse``)."""
    n, nu = x.shape[:2]
    x3 = np.ascontiguousarray(x, dtype=np.float64).reshape(n, nu, -1)
    out = _milc.stable_inverse(
        x3,
        [ri.gain for ri in inv],
        [ri.causal.tolist() for ri in inv],
        [ri.anticausal.tolist() for ri in inv],
        [ri.shift for ri in inv],
    )
    return out.reshape(x.shape)


@dataclass(frozen=True)
class RationalReport:
    """What the inner iteration of one :meth:`RationalBasisILC.update` did.

    The parameters are also the attributes; :attr:`RationalBasisILC.report` holds the last.

    Parameters
    ----------
    method : str
        ``"sk"`` or ``"iv"``; ``steps_used`` names the method of each inner iteration (an
        ``"iv"`` update takes an ``"sk"`` step while the instruments vanish, e.g. from θ = 0).
    iterations : int
        Inner iterations run (<= ``inner_iterations``).
    converged : bool
        Whether the last scaled step was <= ``tol``.
    steps : tuple of float
        Scaled step ‖D⁻¹Δθ‖ / ‖D⁻¹θ‖ of each inner iteration (D the column scaling).
    costs : tuple of float
        The cost (II.4) of the rational feedforward, at θ_j and after each inner iteration,
        with the linear error model e(θ) = e_j − J(f(θ) − f_j).
    steps_used : tuple of str
        The method of each inner iteration.
    reflected : int
        Denominator roots outside the unit circle that were reflected inside (``unstable=
        "reflect"``), over all inner iterations; 0 with ``"noncausal"``.
    stabilised : tuple of str
        One message per inner iteration whose denominator had to be stabilised.
    poles : tuple of tuple of complex
        Per row, the roots (z-plane) of q^2·a(q) at the returned θ_a: the poles of the
        learnt feedforward filter.
    frozen : tuple of str
        θ names no inner iteration could move (their regressors vanish on this trial).
    best : int
        Index into ``costs`` of the θ returned: the iterate of lowest cost (0: θ_j itself,
        when no inner iteration lowered the cost; an inner iteration is not a descent
        method, so the last one is not always the best), the last one unless an earlier
        cost is lower by more than 1e-9 relative.

    Examples
    --------
    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
    >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
    >>> basis = milc.Basis((np.sin(np.linspace(0.0, np.pi, 60)) ** 4).reshape(60, 1, 1), ["b"])
    >>> learner = milc.RationalBasisILC(J, den, Wf=1e-14)
    >>> e = J.apply(learner.feedforward([1.0, 2e-3, 1e-5], basis))
    >>> _ = learner.update([0.0, 0.0, 0.0], e, basis)
    >>> report = learner.report
    >>> report.method, report.iterations <= 5, report.costs[report.best] < report.costs[0]
    ('iv', True, True)
    """

    method: str
    iterations: int
    converged: bool
    steps: tuple[float, ...]
    costs: tuple[float, ...]
    steps_used: tuple[str, ...]
    reflected: int
    stabilised: tuple[str, ...]
    poles: tuple[tuple[complex, ...], ...]
    frozen: tuple[str, ...]
    best: int = -1


class RationalBasisILC:
    """ILC with rational basis functions, f_j = A(θ_a,j)⁻¹ Ψ θ_b,j.

    The numerator is a basis Ψ on the trial's reference (as in :class:`milc.BasisILC`,
    (II.7)–(II.9)); the :class:`Denominator` A(θ_a) = 1 + Σ θ_a,k ξ_k filters the
    feedforward, so f can hold the poles of an inverse plant (a flexible axis'
    anti-resonance). θ = [θ_b, θ_a]: the numerator's names, then the denominator's.

    Each update minimises the cost (II.4) of the next trial, with the error model of
    (II.4)–(II.6) ``e(θ) = y − J f(θ)``, ``y = e_j + J f_j``::

        V(θ) = ‖y − J f(θ)‖²_We + ‖f(θ)‖²_Wf + ‖f(θ) − f_j‖²_WΔf

    which is not quadratic in θ_a: an inner iteration linearises it around θ⁽ⁱ⁾ (R = A(θ_a⁽ⁱ⁾)⁻¹,
    f⁽ⁱ⁾ = RΨθ_b⁽ⁱ⁾, F = [RΨ, −Rξ_k f⁽ⁱ⁾] the Jacobian of f):

    - ``method="sk"`` (Steiglitz–McBride / Sanathanan–Koerner): the denominator fixed at its
      last value, the error model A(θ_a)-multiplied and prefiltered by R,
      ε(θ) = R[A(θ_a) y − JΨθ_b], written ε(θ) = y + R(A(θ_a) − A(θ_a⁽ⁱ⁾))y − RJΨθ_b =
      ε0 − Φθ with Φ = [R JΨ, −Rξ_k y] (equal in infinite time; this form is the error
      exactly wherever θ_a = θ_a⁽ⁱ⁾), linear in θ; solve ``(ΦᵀWeΦ + Fᵀ(Wf+WΔf)F)θ = ΦᵀWe ε0
      + …`` (the f-terms with f ≈ f⁽ⁱ⁾ + F(θ − θ⁽ⁱ⁾)). Its regressors hold the measured y,
      not the model's: the fixed point is biased unless the error can vanish.
    - ``method="iv"`` (instrumental variables): the same Φ, but the normal equations
      multiplied by the instruments Z = JF (the true gradient of the error) instead of Φ:
      ``(ZᵀWeΦ + Fᵀ(Wf+WΔf)F)θ = ZᵀWe ε0 + …``; at its fixed point ZᵀWe e + … = 0, the
      gradient of V: the optimal fixed point (exactly for a causal J, whose product with the
      causal A⁻¹ commutes on a finite trial).

    Parameters
    ----------
    J : BlockToeplitz
        Model of the process sensitivity J0 (IV.1–IV.2), square (ny == nu: the error model
        commutes A with J, row i of the feedforward driving output i).
    denominator : Denominator
        The denominator's filters; its rows are the nu input rows.
    We, Wf, Wdf : float, (c,) or (n, c)
        Diagonal weights of (II.4), as in :class:`milc.BasisILC`.
    method : {"iv", "sk"}
        The inner iteration (above).
    inner_iterations : int
        Maximum inner iterations per update, >= 1 (default ``milc._milc.RATIONAL_INNER``,
        the core's).
    tol : float
        Stop when the scaled step ‖D⁻¹Δθ‖/‖D⁻¹θ‖ <= tol (default
        ``milc._milc.RATIONAL_TOL``, the core's).
    unstable : {"reflect", "noncausal"}
        A denominator with roots outside the unit circle: ``"reflect"`` (default) moves them
        to 1/z̄ (same magnitude response up to a gain, the filter stays causal) and refits
        θ_a to the reflected polynomial (when that is outside the span of the denominator's
        filters, the step towards the new θ_a is shortened until the roots are inside), and
        says so in the report; ``"noncausal"`` keeps them and applies that factor of A⁻¹
        backwards in time (stable non-causal inversion: pre-actuation).

    Notes
    -----
    Matrix-free: JΨ (nθ_b products) is cached per basis; an ``"sk"`` inner iteration needs no
    further products with J but the cost's one, an ``"iv"`` one nθ + 1. The inner iterations
    start at θ_j; a zero θ_b gives zero instruments for θ_a, so ``"iv"`` takes SK steps until
    they are non-zero. Regressors that vanish on a trial (a row that does not move) keep their
    θ. Boundary effects: A⁻¹ is applied with zero initial and final conditions, so the
    linearisations are exact for tasks at rest near both ends of the trial. A MIMO J with
    coupling blocks does not commute with a denominator that differs between rows: there the
    error model ε is an approximation, and IV's fixed point is near the optimum, not at it
    (exact for SISO, and for a causal block-diagonal J). :meth:`analyze` linearises the (IV)
    update around θ.

    Examples
    --------
    A first-order lag J whose error is that of a known rational feedforward (a 50 Hz pole
    pair): one update recovers it.

    >>> import numpy as np, milc
    >>> r = milc.reference.point_to_point(0.01, 0.1, 0.02, 400, 1000.0)
    >>> basis = milc.BasisBuilder(r).add("b1", x="acc_x").add("b2", x="jerk_x").build()
    >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), 400)
    >>> learner = milc.RationalBasisILC(J, den, We=1.0, Wf=1e-14)
    >>> true = np.array([2.0, 0.01, 2e-3, 1e-5])  # [b1, b2, a1, a2]
    >>> e0 = J.apply(learner.feedforward(true, basis))  # the error of trial 0 (f = 0)
    >>> theta = learner.update(np.zeros(4), e0, basis)
    >>> bool(np.allclose(theta, true, rtol=1e-9))
    True
    >>> learner.report.steps_used, learner.report.converged  # SK first: θ_b = 0 at θ_j
    (('sk', 'iv'), True)
    """

    __slots__ = (
        "_J",
        "_den",
        "_weights",
        "_method",
        "_inner",
        "_tol",
        "_unstable",
        "_cache",
        "_report",
    )
    _J: BlockToeplitz
    _den: Denominator
    _weights: tuple[tuple[NDArray[np.float64], ...], tuple[_F, _F, _F]]
    _method: str
    _inner: int
    _tol: float
    _unstable: str
    _cache: tuple[Basis, NDArray[np.float64]] | None
    _report: RationalReport | None
    is_basis_learner = True

    def __init__(
        self,
        J: BlockToeplitz,
        denominator: Denominator,
        We: Any = 1.0,
        Wf: Any = 0.0,
        Wdf: Any = 0.0,
        *,
        method: Method = "iv",
        inner_iterations: int = _milc.RATIONAL_INNER,
        tol: float = _milc.RATIONAL_TOL,
        unstable: Unstable = "reflect",
    ) -> None:
        J = _check_J(J)
        if not isinstance(denominator, Denominator):
            raise TypeError(
                f"denominator: expected a milc.Denominator, got {type(denominator).__name__}"
            )
        if len(denominator.rows) != J.nu:
            raise ValueError(
                f"denominator: expected {J.nu} rows to match J's inputs, got "
                f"{len(denominator.rows)} ({list(denominator.rows)})"
            )
        self._method = as_choice("method", method, METHODS)
        if J.ny != J.nu:
            raise ValueError(
                f"J: expected as many outputs as inputs (the inner iteration filters output i "
                f"by row i's denominator), got ny = {J.ny}, nu = {J.nu}"
            )
        self._unstable = as_choice("unstable", unstable, UNSTABLE)
        self._inner = as_iterations("inner_iterations", inner_iterations)
        self._tol = as_nonnegative("tol", tol)
        w = (_weight("We", We), _weight("Wf", Wf), _weight("Wdf", Wdf))
        full = (  # checked by the core, spelled out per sample
            _milc.weight_samples("We", w[0], J.n, J.ny),
            _milc.weight_samples("Wf", w[1], J.n, J.nu),
            _milc.weight_samples("Wdf", w[2], J.n, J.nu),
        )
        self._J = J
        self._den = denominator
        self._weights = (w, full)
        self._cache = None
        self._report = None

    # -- properties ----------------------------------------------------------------------
    @property
    def J(self) -> BlockToeplitz:
        """The model J.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> milc.RationalBasisILC(J, den).J is J
        True
        """
        return self._J

    @property
    def denominator(self) -> Denominator:
        """The denominator A(θ_a).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> milc.RationalBasisILC(J, den).denominator.names
        ('a1', 'a2')
        """
        return self._den

    @property
    def method(self) -> str:
        """``"iv"`` or ``"sk"``: the inner iteration.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> milc.RationalBasisILC(J, den, method="sk").method
        'sk'
        """
        return self._method

    @property
    def inner_iterations(self) -> int:
        """Maximum inner iterations per update.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> milc.RationalBasisILC(J, den).inner_iterations
        5
        """
        return self._inner

    @property
    def tol(self) -> float:
        """Step tolerance of the inner iteration.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> milc.RationalBasisILC(J, den).tol
        1e-10
        """
        return self._tol

    @property
    def unstable(self) -> str:
        """``"reflect"`` or ``"noncausal"``: how a denominator root outside the unit circle is
        handled.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> milc.RationalBasisILC(J, den).unstable
        'reflect'
        """
        return self._unstable

    @property
    def report(self) -> RationalReport | None:
        """The last update's :class:`RationalReport` (None before the first update).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> milc.RationalBasisILC(J, den).report is None
        True
        """
        return self._report

    # -- the rational feedforward -------------------------------------------------------
    def names(self, basis: Basis) -> tuple[str, ...]:
        """θ's names on ``basis``: the numerator's, then the denominator's.

        Parameters
        ----------
        basis : milc.Basis
            The numerator Ψ, of J's (n, nu).

        Returns
        -------
        tuple of str
            ``basis.names + denominator.names``.

        Raises
        ------
        TypeError
            ``basis`` is not a :class:`milc.Basis`.
        ValueError
            A basis of another (n, nu), or column names that are also the denominator's.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> basis = milc.Basis((np.sin(np.linspace(0.0, np.pi, 60)) ** 4).reshape(60, 1, 1), ["b"])
        >>> milc.RationalBasisILC(J, den).names(basis)
        ('b', 'a1', 'a2')
        """
        self._check_basis(basis)
        return basis.names + self._den.names

    def _check_basis(self, basis: Any) -> Basis:
        if not isinstance(basis, Basis):
            raise TypeError(f"basis: expected a milc.Basis, got {type(basis).__name__}")
        if (basis.n, basis.nu) != (self._J.n, self._J.nu):
            raise ValueError(
                f"basis: expected (n, nu) = ({self._J.n}, {self._J.nu}) to match J, "
                f"got ({basis.n}, {basis.nu})"
            )
        clash = sorted(set(basis.names) & set(self._den.names))
        if clash:
            raise ValueError(f"basis: column names {clash} are also denominator names")
        return basis

    def _theta(self, theta: Any, basis: Basis) -> tuple[NDArray[np.float64], bool]:
        th, named = align(theta, self.names(basis))
        return np.array(th, dtype=np.float64), named

    def _inverse(self, theta_a: NDArray[np.float64]) -> list[_RowInverse]:
        alpha = self._den.coefficients(theta_a)
        return [_row_inverse(a) for a in alpha]

    def feedforward(self, theta: Any, basis: Basis) -> NDArray[np.float64]:
        """The rational feedforward f = A(θ_a)⁻¹ Ψ θ_b.

        A denominator with roots outside the unit circle is applied as the stable non-causal
        inverse.

        Parameters
        ----------
        theta : array_like (nθ,), milc.Theta or mapping of str to float
            θ = [θ_b, θ_a]: an array in :meth:`names` order, or named values matched by name.
        basis : milc.Basis
            The numerator Ψ on the trial's reference, of J's (n, nu).

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            f, in the input units.

        Raises
        ------
        TypeError
            ``basis`` is not a :class:`milc.Basis`.
        ValueError
            θ of another length or names, values that are not finite, or a basis of another
            (n, nu).

        Examples
        --------
        With θ_a = 0 the denominator is 1 and f = Ψθ_b:

        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> basis = milc.Basis((np.sin(np.linspace(0.0, np.pi, 60)) ** 4).reshape(60, 1, 1), ["b"])
        >>> f = milc.RationalBasisILC(J, den).feedforward({"b": 2.0, "a1": 0.0, "a2": 0.0}, basis)
        >>> bool(np.allclose(f, basis.feedforward([2.0])))
        True
        """
        self._check_basis(basis)
        th, _ = self._theta(theta, basis)
        nb = basis.ntheta
        return _apply_inverse(self._inverse(th[nb:]), basis.feedforward(th[:nb]))

    def _jpsi(self, basis: Basis) -> NDArray[np.float64]:
        cache = self._cache
        if cache is not None and (cache[0] is basis or cache[0] == basis):
            return cache[1]
        jpsi = self._J._op.apply_stack(np.asarray(basis.columns))
        self._cache = (basis, jpsi)
        return jpsi

    def update(self, theta: Any, e: ArrayLike, basis: Basis) -> Any:
        """θ_{j+1} from θ_j and the trial's error: the inner iteration's result (see the class).

        Sets :attr:`report`. Nothing changes on bad input.

        Parameters
        ----------
        theta : array_like (nθ,), milc.Theta or mapping of str to float
            θ_j = [θ_b, θ_a], as in :meth:`feedforward`.
        e : array_like, shape (n, ny)
            The trial's error e_j (output units).
        basis : milc.Basis
            The numerator Ψ on the trial's reference.

        Returns
        -------
        numpy.ndarray (nθ,) or milc.Theta
            θ_{j+1}, in the form ``theta`` came in.

        Raises
        ------
        TypeError
            ``basis`` is not a :class:`milc.Basis`.
        ValueError
            θ, ``e`` or the basis of other shapes or names, or values that are not finite.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> basis = milc.Basis((np.sin(np.linspace(0.0, np.pi, 60)) ** 4).reshape(60, 1, 1), ["b"])
        >>> learner = milc.RationalBasisILC(J, den, Wf=1e-14)
        >>> e = J.apply(learner.feedforward([1.0, 2e-3, 1e-5], basis))  # a known rational f
        >>> learner.update([0.0, 0.0, 0.0], e, basis)
        array([1.e+00, 2.e-03, 1.e-05])
        """
        self._check_basis(basis)
        th, named = self._theta(theta, basis)
        e_arr = as_float_array("e", e)
        _milc.check_signal("e", e_arr, self._J.n, self._J.ny)
        names = self.names(basis)
        den = self._den
        up = _milc.rational_update(
            self._J._op, den._stencil, den._base, np.asarray(basis.columns), self._jpsi(basis),
            list(names), self._weights[1], th.tolist(), e_arr, self._method, self._inner,
            self._tol, self._unstable,
        )  # fmt: skip
        out = np.array(up.theta, dtype=np.float64)
        self._report = RationalReport(
            method=self._method,
            iterations=len(up.steps),
            converged=up.converged,
            steps=tuple(up.steps),
            costs=tuple(up.costs),
            steps_used=tuple(up.steps_used),
            reflected=up.reflected,
            stabilised=tuple(up.stabilised),
            poles=tuple(tuple(complex(re, im) for re, im in row) for row in up.poles),
            frozen=tuple(nm for nm, m in zip(names, up.moved, strict=True) if not m),
            best=up.best,
        )
        return Theta(out, names) if named else out

    # -- analysis ------------------------------------------------------------------------
    def jacobian(self, theta: Any, basis: Basis) -> Basis:
        """The rational feedforward's tangent basis at θ: columns ∂f/∂θ = [A⁻¹Ψ, −A⁻¹ξ_k f].

        Parameters
        ----------
        theta : array_like (nθ,), milc.Theta or mapping of str to float
            The point of linearisation, as in :meth:`feedforward`.
        basis : milc.Basis
            The numerator Ψ on the trial's reference.

        Returns
        -------
        milc.Basis
            Of shape (n, nu, nθ), named as θ (:meth:`names`).

        Raises
        ------
        TypeError
            ``basis`` is not a :class:`milc.Basis`.
        ValueError
            θ or the basis of other shapes or names, or values that are not finite.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> basis = milc.Basis((np.sin(np.linspace(0.0, np.pi, 60)) ** 4).reshape(60, 1, 1), ["b"])
        >>> milc.RationalBasisILC(J, den).jacobian([1.0, 2e-3, 1e-5], basis)
        Basis(n=60, nu=1, ntheta=3, names=['b', 'a1', 'a2'])
        """
        self._check_basis(basis)
        th, _ = self._theta(theta, basis)
        names = self.names(basis)
        den = self._den
        F = _milc.rational_jacobian(
            self._J._op, den._stencil, den._base, np.asarray(basis.columns), list(names),
            th.tolist(),
        )  # fmt: skip
        return Basis(F, names)

    def analyze(
        self,
        theta: Any,
        basis: Basis,
        true_J: BlockToeplitz | None = None,
        sr: ArrayLike | None = None,
    ) -> ConvergenceAnalysis:
        """Convergence and excitation of the update linearised around θ (IV.6–IV.12, V.1).

        The converged (IV) update is, to first order around θ, the basis-function law (II.14)
        with the tangent basis :meth:`jacobian`; this is :meth:`milc.BasisILC.analyze` of it
        (``true_J``: J0, default J; ``sr`` = S r for e∞ of that linearised law). Zero
        tangent columns (θ_b = 0 makes the denominator's vanish) are reported frozen.

        Parameters
        ----------
        theta : array_like (nθ,), milc.Theta or mapping of str to float
            The point of linearisation, as in :meth:`feedforward`.
        basis : milc.Basis
            The numerator Ψ on the task's reference.
        true_J : BlockToeplitz, optional
            The true J0 (default: the model J).
        sr : array_like, shape (n, ny), optional
            ``S r``, the error without feedforward, for e∞ (IV.12).

        Returns
        -------
        ConvergenceAnalysis
            As :meth:`milc.BasisILC.analyze` returns it, for the tangent basis.

        Raises
        ------
        TypeError
            ``basis`` or ``true_J`` of another type.
        ValueError
            Shapes or names that do not match, or values that are not finite.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 60)
        >>> den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
        >>> basis = milc.Basis((np.sin(np.linspace(0.0, np.pi, 60)) ** 4).reshape(60, 1, 1), ["b"])
        >>> milc.RationalBasisILC(J, den, Wf=1e-14).analyze([1.0, 2e-3, 1e-5], basis).converges
        True
        """
        (w, _) = self._weights
        lin = BasisILC(self._J, *w, unexcited="freeze")
        return lin.analyze(self.jacobian(theta, basis), true_J, sr)

    def __reduce__(self) -> tuple[Any, ...]:
        w = self._weights[0]
        return (
            _rebuild,
            (
                self._J,
                self._den,
                *(np.array(x) for x in w),
                self._method,
                self._inner,
                self._tol,
                self._unstable,
            ),
        )

    def __repr__(self) -> str:
        return (
            f"RationalBasisILC(J={self._J!r}, denominator={list(self._den.names)}, "
            f"method={self._method!r})"
        )


def _rebuild(
    J: BlockToeplitz,
    den: Denominator,
    We: Any,
    Wf: Any,
    Wdf: Any,
    method: Method,
    inner: int,
    tol: float,
    unstable: Unstable,
) -> RationalBasisILC:
    return RationalBasisILC(
        J, den, We, Wf, Wdf, method=method, inner_iterations=inner, tol=tol, unstable=unstable
    )
