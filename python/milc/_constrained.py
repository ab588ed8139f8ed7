"""Constrained ILC: the norm-optimal (II.4–II.6) and basis-function (II.7–II.14) updates
subject to per-channel amplitude and rate limits on the next feedforward and on the predicted
error of the next trial, a convex QP solved in the core (Clarabel, then a primal-dual
active-set iteration that makes its active set exact)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._basis import Basis
from ._ilc import BasisILC, NormOptimalILC, Unexcited
from ._operators import BlockToeplitz
from ._theta import Theta, align
from ._validate import as_float_array, as_positive

__all__ = ["ConstrainedBasisILC", "ConstrainedInfo", "ConstrainedNormOptimalILC", "Limits"]


def _per_channel(name: str, v: Any, nu: int, of: str = "input") -> list[float]:
    if v is None:
        return [float("inf")] * nu
    a = np.array(as_float_array(name, v), dtype=np.float64, ndmin=1)
    if a.ndim != 1 or a.size not in (1, nu):
        raise ValueError(f"{name}: expected a scalar or {nu} limits (one per {of} channel)")
    return [float(x) for x in np.broadcast_to(a, (nu,))]


@dataclass(frozen=True)
class Limits:
    """Per-channel limits on the feedforward f (n, nu) a constrained update may propose.

    Parameters
    ----------
    amplitude : float, (nu,) or None
        ``|f_c(t)| <= amplitude_c`` (e.g. a current or force limit); None: no limit; ``inf``
        for a channel without one.
    rate : float, (nu,) or None
        ``|f_c(t) − f_c(t−1)|·fs <= rate_c`` (units per second), for 1 <= t < n.
    fs : float or None
        Sample rate in Hz (required with ``rate``).
    error : float, (ny,) or None
        ``|e_{j+1,c}(t)| <= error_c`` on the predicted error of the next trial,
        ``e_{j+1} = e_j − J·(f_{j+1} − f_j)`` (II.1), per output channel (e.g. a tracking
        tolerance, or a bound on the overshoot a new feedforward may cause).

    Raises
    ------
    ValueError
        ``rate`` without ``fs`` (at construction); limits <= 0, NaN or of the wrong length
        (at the first update, which knows nu and ny).

    Notes
    -----
    Limits on f alone are always feasible (f = 0 meets them). A limit on the predicted
    error may not be: an update that cannot meet it together with the limits on f raises
    ValueError naming ``error``, and nothing changes.

    Examples
    --------
    >>> import milc
    >>> milc.Limits(amplitude=[2.0, 2.0, 1.5], rate=1e3, fs=10e3).steps(3)
    ([2.0, 2.0, 1.5], [0.1, 0.1, 0.1])
    """

    amplitude: Any = None
    rate: Any = None
    fs: float | None = None
    error: Any = None

    def __post_init__(self) -> None:
        if self.rate is not None and self.fs is None:
            raise ValueError("fs: required with a rate limit (the rate is per second)")
        if self.fs is not None:
            as_positive("fs", self.fs)

    def steps(self, nu: int) -> tuple[list[float], list[float]]:
        """The limits on f per input channel, as the update's QP takes them.

        Parameters
        ----------
        nu : int
            The number of input channels.

        Returns
        -------
        tuple of (list of float, list of float)
            The amplitude limit per channel and the largest change per sample per channel
            (``rate/fs``); ``inf`` where there is none.

        Raises
        ------
        ValueError
            Limits of another length than 1 or ``nu``, or not numbers.

        Examples
        --------
        >>> import milc
        >>> milc.Limits(rate=100.0, fs=1e3).steps(2)
        ([inf, inf], [0.1, 0.1])
        """
        amp = _per_channel("amplitude", self.amplitude, nu)
        rate = _per_channel("rate", self.rate, nu)
        fs = 1.0 if self.fs is None else float(self.fs)
        return amp, [r / fs for r in rate]

    def error_bounds(self, ny: int) -> list[float] | None:
        """The limit per output channel on the predicted error of the next trial.

        Parameters
        ----------
        ny : int
            The number of output channels.

        Returns
        -------
        list of float or None
            One bound per output channel (``inf``: none); None without an ``error`` limit.

        Raises
        ------
        ValueError
            Limits of another length than 1 or ``ny``, or not numbers.

        Examples
        --------
        >>> import milc
        >>> milc.Limits(error=[1e-6, 2e-6]).error_bounds(2), milc.Limits().error_bounds(2)
        ([1e-06, 2e-06], None)
        """
        if self.error is None:
            return None
        return _per_channel("error", self.error, ny, "output")

    def violation(self, f: ArrayLike, names: Sequence[str] | None = None) -> str | None:
        """Why the feedforward ``f`` (n, nu) breaks these limits on f, or None when it meets
        them all: the first non-finite sample, else the first sample beyond an amplitude limit,
        else the first change beyond a rate limit (checked in the core). Limits on the
        predicted error need a model and are not checked here.

        Parameters
        ----------
        f : array_like, shape (n, nu)
            A feedforward.
        names : sequence of str, optional
            The input channels' names, for the message.

        Returns
        -------
        str or None
            E.g. ``"amplitude: f channel 1 (fy) exceeds 150 at sample 412 (peak 169.2)"``;
            None when f meets every limit on f.

        Raises
        ------
        ValueError
            ``f`` not 2-D, or limits of the wrong length or not > 0.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.Limits(amplitude=1.0).violation(np.array([[0.5], [1.5]]), ["fx"])
        'amplitude: f channel 0 (fx) exceeds 1 at sample 1 (peak 1.5)'
        """
        return _violation(self, f, names, {})


def _violation(
    limits: Limits, f: ArrayLike, names: Sequence[str] | None, labels: dict[str, str]
) -> str | None:
    """:meth:`Limits.violation`, the limits' names mapped by ``labels`` (the campaign calls
    the rate limit ``slew``)."""
    a = as_float_array("f", f)
    if a.ndim != 2:
        raise ValueError(f"f: expected shape (n, nu), got {a.shape}")
    amp, step = limits.steps(a.shape[1])
    fs = None if limits.fs is None else float(limits.fs)
    found = _milc.limit_violation(np.ascontiguousarray(a), amp, step, fs,
                                  None if names is None else [str(x) for x in names])  # fmt: skip
    if found is None:
        return None
    kind, text = found
    return f"{labels.get(kind, kind)}: {text}"


@dataclass(frozen=True)
class ConstrainedInfo:
    """What the last constrained update did.

    ``method``: ``"unconstrained"`` (no limit binds: the unconstrained update, exactly),
    ``"polished"`` (the QP's solution from the exact KKT equations of its active set, found
    by the active-set iteration: every limit met to rounding, the KKT conditions verified) or
    ``"interior-point"`` (Clarabel's answer, when the active-set iteration cycled or did not
    end at a verified solution: limits on f met exactly by scaling towards f = 0, limits on
    the predicted error to the solver's tolerance, 1e-11 of the limits); ``active`` the number of
    active limits; ``iterations`` Clarabel's; ``steps`` the KKT solves of the active-set
    iteration. ``amplitude_multipliers`` and ``rate_multipliers`` (n, nu) and
    ``error_multipliers`` (n, ny) are the Lagrange multipliers ν of ½·(II.4): > 0 where
    the row is at its upper limit, < 0 at its lower one, 0 where inactive; the rate
    multiplier at sample t belongs to ``f(t) − f(t−1)`` (t = 0: 0), the error multiplier to
    the row ``J·f_{j+1} − (e_j + J·f_j) = −e_{j+1}`` (> 0 where the predicted error is at
    ``−error``), so that ``H x − g + Ψᵀ(ν_amp + Dᵀν_rate + Jᵀν_err) = 0``.

    Parameters
    ----------
    method : str
        ``"unconstrained"``, ``"polished"`` or ``"interior-point"`` (above).
    active : int
        The number of active limits.
    iterations : int
        Clarabel's iterations (0 when no limit binds).
    amplitude_multipliers, rate_multipliers : numpy.ndarray, shape (n, nu)
        Multipliers of the limits on f.
    error_multipliers : numpy.ndarray, shape (n, ny)
        Multipliers of the limits on the predicted error.
    steps : int
        KKT solves of the active-set iteration.

    Examples
    --------
    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz([1.0], 10)
    >>> ilc = milc.ConstrainedNormOptimalILC(J, Wf=1e-6, limits=milc.Limits(amplitude=0.5))
    >>> _ = ilc.update(np.zeros((10, 1)), np.ones((10, 1)))
    >>> ilc.info.method, ilc.info.active, bool(np.all(ilc.info.amplitude_multipliers > 0))
    ('polished', 10, True)
    """

    method: str
    active: int
    iterations: int
    amplitude_multipliers: NDArray[np.float64]
    rate_multipliers: NDArray[np.float64]
    error_multipliers: NDArray[np.float64]
    steps: int


def _check_limits(limits: Any) -> Limits:
    if not isinstance(limits, Limits):
        raise TypeError(f"limits: expected a milc.Limits, got {type(limits).__name__}")
    return limits


class _Constrained:
    """What both constrained learners share: the limits, the unconstrained learner, info."""

    __slots__ = ("_ilc", "_limits", "_info")
    _ilc: Any

    def _setup(self, limits: Any, ilc: Any, nu: int, ny: int) -> None:
        self._limits = _check_limits(limits)
        self._limits.steps(nu)
        self._limits.error_bounds(ny)
        self._ilc = ilc
        self._info: ConstrainedInfo | None = None

    @property
    def limits(self) -> Limits:
        """The limits."""
        return self._limits

    @property
    def info(self) -> ConstrainedInfo | None:
        """The last update's :class:`ConstrainedInfo` (None before the first)."""
        return self._info


class ConstrainedBasisILC(_Constrained):
    """Basis-function ILC (II.13–II.14) with amplitude and rate limits on f = Ψθ.

    Minimises the cost (II.4) of the next trial over θ (nθ variables) subject to
    ``|Ψθ| <= amplitude`` and ``|ΔΨθ| <= rate/fs`` per channel and sample (2·N·nu linear
    constraints at most): the QP ``min ½θᵀAθ − (Aθ*)ᵀθ`` with A of (V.1) and θ* the
    unconstrained update of :class:`milc.BasisILC`.

    Parameters
    ----------
    J : BlockToeplitz
    We, Wf, Wdf : float, (c,) or (n, c)
        Weights, as in :class:`milc.BasisILC`.
    limits : Limits
    unexcited, rtol
        As in :class:`milc.BasisILC` (the unconstrained update θ*).

    Raises
    ------
    TypeError
        ``limits`` of another type.

    Notes
    -----
    When θ* satisfies every limit it is returned unchanged — the constrained law is then
    exactly :class:`milc.BasisILC`. The limits are imposed on ``basis_next`` (default: the
    trial's basis, right for a repeating task): pass the next trial's basis when the task
    changes. ``f = 0`` satisfies every limit, so the QP always has a solution; directions of
    θ the cost does not see (a column that is zero on the task) keep their values in θ* (the
    QP adds ½ε‖θ − θ*‖², ε = 1e-12·max diag(A)). After
    :meth:`update`, :attr:`info` says what was done.

    Examples
    --------
    >>> import numpy as np, milc
    >>> from milc import reference as R
    >>> r = R.point_to_point(0.01, 0.05, 0.01, 100, 1000.0)
    >>> basis = milc.BasisBuilder(r).add("m", x="acc_x").build()
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), 100)
    >>> e = J.apply(basis.feedforward([2.0]))
    >>> peak = float(np.max(np.abs(basis.feedforward([2.0]))))
    >>> ilc = milc.ConstrainedBasisILC(J, Wf=1e-12, limits=milc.Limits(amplitude=peak / 2))
    >>> ilc.update(np.zeros(1), e, basis).round(9), ilc.info.method
    (array([1.]), 'polished')
    """

    __slots__ = ()
    is_basis_learner = True

    def __init__(
        self,
        J: BlockToeplitz,
        We: Any = 1.0,
        Wf: Any = 0.0,
        Wdf: Any = 0.0,
        *,
        limits: Limits,
        unexcited: Unexcited = "freeze",
        rtol: float = _milc.DEPENDENT_RTOL,
    ) -> None:
        self._setup(limits, BasisILC(J, We, Wf, Wdf, unexcited=unexcited, rtol=rtol), J.nu, J.ny)

    @property
    def unconstrained(self) -> BasisILC:
        """The unconstrained learner (θ*).

        Examples
        --------
        >>> import milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 10)
        >>> ilc = milc.ConstrainedBasisILC(J, limits=milc.Limits(amplitude=1.0))
        >>> ilc.unconstrained.J is J, ilc.unconstrained.unexcited
        (True, 'freeze')
        """
        return self._ilc  # type: ignore[no-any-return]

    def update(
        self, theta: Any, e: ArrayLike, basis: Basis, basis_next: Basis | None = None
    ) -> Any:
        """θ_{j+1} under the limits on ``basis_next``·θ_{j+1}. Nothing changes on bad input.

        Sets :attr:`info`.

        Parameters
        ----------
        theta : array_like (nθ,), milc.Theta or mapping of str to float
            θ_j, as in :meth:`milc.BasisILC.update`.
        e : array_like, shape (n, ny)
            The trial's error e_j (output units).
        basis : milc.Basis
            Ψ on the trial's reference.
        basis_next : milc.Basis, optional
            Ψ on the next trial's reference, on which the limits hold (default: ``basis``).

        Returns
        -------
        numpy.ndarray (nθ,) or milc.Theta
            θ_{j+1}, in the form ``theta`` came in.

        Raises
        ------
        TypeError
            ``basis`` or ``basis_next`` is not a :class:`milc.Basis`.
        ValueError
            Shapes or names that do not match, values that are not finite, or a limit on
            the predicted error that cannot be met (naming ``error``).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0], 10)
        >>> basis = milc.Basis(np.ones((10, 1, 1)), ["c"])
        >>> ilc = milc.ConstrainedBasisILC(J, Wf=1e-12, limits=milc.Limits(amplitude=0.5))
        >>> ilc.update([0.0], np.ones((10, 1)), basis).round(12)  # θ* = 1, clipped to 0.5
        array([0.5])
        """
        nxt = basis if basis_next is None else basis_next
        if not isinstance(nxt, Basis):
            raise TypeError(f"basis_next: expected a milc.Basis, got {type(nxt).__name__}")
        th, named = align(theta, basis.names)
        star = np.asarray(self._ilc.update(th, e, basis), dtype=np.float64)
        prob = self._ilc._problem(basis)
        psi = np.ascontiguousarray(_next_columns(nxt, basis.names))
        amp, step = self._limits.steps(basis.nu)
        bounds = self._limits.error_bounds(self._ilc.J.ny)
        error = None
        if bounds is not None:
            J = self._ilc.J
            jpsi = _lifted_products(J, psi)
            centre = np.asarray(e, dtype=np.float64) + J.apply(basis.feedforward(th))
            error = (np.ascontiguousarray(jpsi), centre, bounds)
        out = _milc.basis_update_limited(prob, star, psi, amp, step, error)
        self._info = _info(out)
        x = out[0]
        return Theta(x, basis.names) if named else x

    def __repr__(self) -> str:
        return f"ConstrainedBasisILC(J={self._ilc.J!r}, limits={self._limits!r})"


def _next_columns(basis: Basis, names: tuple[str, ...]) -> NDArray[np.float64]:
    """The lifted basis (n·nu, nθ) with its columns in the order of ``names``."""
    if tuple(basis.names) == tuple(names):
        return basis.lifted()
    if sorted(basis.names) != sorted(names):
        raise ValueError(f"basis_next: expected the columns {list(names)}, got {list(basis.names)}")
    order = [list(basis.names).index(nm) for nm in names]
    return basis.lifted()[:, order]


def _lifted_products(J: BlockToeplitz, psi: NDArray[np.float64]) -> NDArray[np.float64]:
    """JΨ (n·ny, nθ) of a lifted basis Ψ (n·nu, nθ): every column in one call of the core."""
    k = psi.shape[1]
    stack = psi.reshape(J.nu, J.n, k).transpose(1, 0, 2)  # (n, nu, nθ)
    out = J._op.apply_stack(np.ascontiguousarray(stack))  # (n, ny, nθ)
    return np.asarray(out.transpose(1, 0, 2).reshape(J.ny * J.n, k))


def _info(out: tuple[Any, ...]) -> ConstrainedInfo:
    _, am, rm, em, active, method, iters, steps = out
    return ConstrainedInfo(method, int(active), int(iters), am, rm, em, int(steps))


class ConstrainedNormOptimalILC(_Constrained):
    """Standard norm-optimal ILC (II.4–II.6) with amplitude and rate limits on f.

    The QP ``min ½fᵀKf − (Kf*)ᵀf``, ``K = JᵀWeJ + Wf + WΔf`` formed densely (n·nu
    variables: for trials of up to a few thousand samples·inputs), with f* the unconstrained
    update of :class:`milc.NormOptimalILC`; when f* satisfies every limit it is returned
    unchanged.

    Parameters
    ----------
    J : BlockToeplitz
    We, Wf, Wdf : float, (c,) or (n, c)
        Weights, as in :class:`milc.NormOptimalILC`.
    limits : Limits

    Raises
    ------
    TypeError
        ``limits`` of another type.

    Examples
    --------
    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 30), 100)
    >>> ilc = milc.ConstrainedNormOptimalILC(J, Wf=1e-6, limits=milc.Limits(amplitude=0.5))
    >>> f = ilc.update(np.zeros((100, 1)), np.ones((100, 1)))
    >>> bool(np.max(np.abs(f)) <= 0.5 + 1e-9), ilc.info.method
    (True, 'polished')
    """

    __slots__ = ("_J",)
    is_basis_learner = False

    def __init__(
        self,
        J: BlockToeplitz,
        We: Any = 1.0,
        Wf: Any = 0.0,
        Wdf: Any = 0.0,
        *,
        limits: Limits,
    ) -> None:
        self._setup(limits, NormOptimalILC(J, We, Wf, Wdf, method="dense"), J.nu, J.ny)
        self._J: NDArray[np.float64] | None = None

    @property
    def unconstrained(self) -> NormOptimalILC:
        """The unconstrained learner (f*), a dense :class:`milc.NormOptimalILC`.

        Examples
        --------
        >>> import milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 10)
        >>> ilc = milc.ConstrainedNormOptimalILC(J, limits=milc.Limits(amplitude=1.0))
        >>> ilc.unconstrained.method
        'dense'
        """
        return self._ilc  # type: ignore[no-any-return]

    def update(self, f: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
        """f_{j+1} under the limits. Nothing changes on bad input.

        Sets :attr:`info`.

        Parameters
        ----------
        f : array_like, shape (n, nu)
            The feedforward f_j of the trial (input units).
        e : array_like, shape (n, ny)
            The trial's error e_j (output units).

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            f_{j+1}, within the limits.

        Raises
        ------
        ValueError
            Signals of other shapes or not finite, or a limit on the predicted error that
            cannot be met (naming ``error``).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0], 10)
        >>> ilc = milc.ConstrainedNormOptimalILC(J, Wf=1e-6, limits=milc.Limits(rate=100.0, fs=1e3))
        >>> f = ilc.update(np.zeros((10, 1)), np.ones((10, 1)))
        >>> bool(np.max(np.abs(np.diff(f[:, 0]))) <= 0.1 + 1e-12)
        True
        """
        star = self._ilc.update(f, e)
        J = self._ilc.J
        amp, step = self._limits.steps(J.nu)
        bounds = self._limits.error_bounds(J.ny)
        error = None
        if bounds is not None:
            centre = np.asarray(e, dtype=np.float64) + J.apply(f)
            error = (self._dense_J(), centre, bounds)
        out = _milc.norm_optimal_update_limited(self._ilc._core, star, amp, step, error)
        self._info = _info(out)
        return out[0]

    def _dense_J(self) -> NDArray[np.float64]:
        """J (ny·n, nu·n), formed once per learner (for limits on the predicted error)."""
        if self._J is None:
            self._J = np.ascontiguousarray(self._ilc.J.to_dense())
        return self._J

    def __repr__(self) -> str:
        return f"ConstrainedNormOptimalILC(J={self._ilc.J!r}, limits={self._limits!r})"
