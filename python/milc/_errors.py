"""The exceptions of milc: one hierarchy, defined here once.

Every exception class of milc is a :class:`MilcError`, which carries the parts of the message
as attributes: the argument, the channel, the sample (in the order messages name them).
Each class also keeps the built-in base it had, so ``except ValueError``, ``except
MemoryError``, ``except numpy.linalg.LinAlgError`` and ``except RuntimeError`` catch what they
caught before. The compiled core raises these classes from its errors' fields (one mapping, in
the bridge); the Python layer raises the same classes. Messages are the core's, unchanged.

Instances pickle (process pools and Dask pass them between processes) with their attributes.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, TypedDict, TypeVar

import numpy as np

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = [
    "ExcitationError",
    "ExcitationWarning",
    "InvalidArgumentError",
    "MemoryBudgetError",
    "MilcError",
    "NonFiniteError",
    "ShapeError",
    "SimulationError",
]


class _Fields(TypedDict, total=False):
    """The attributes every :class:`MilcError` takes as keywords."""

    argument: str | None
    channel: int | None
    sample: int | None


# The constructor's Parameters, the same for every milc error: MilcError's docstring and each
# subclass' that has no Parameters of its own get them from here, before their first section.
ERROR_PARAMETERS = """
    Parameters
    ----------
    message : str
        The message (``str(error)``).
    argument : str, optional
        The argument the message names first.
    channel, sample : int, optional
        Where in it, when the message names a place.
"""
_SECTION = re.compile(r"\n    (Attributes|Examples|Notes|See Also)\n    -+\n")
_E = TypeVar("_E", bound=type)


def _with_error_parameters(cls: _E) -> _E:
    """``cls``'s docstring gains :data:`ERROR_PARAMETERS` before its first section
    (Attributes, Examples, …), or at its end."""
    doc = cls.__doc__ or ""
    m = _SECTION.search(doc)
    at = m.start() if m else len(doc)
    cls.__doc__ = doc[:at].rstrip() + "\n" + ERROR_PARAMETERS + doc[at:]
    return cls


@_with_error_parameters
class MilcError(Exception):
    """Base of milc's exceptions (wrong types stay a plain ``TypeError``).

    Attributes
    ----------
    argument : str or None
        The argument, option or parameter to blame, as the message names it (``"e"``,
        ``"theta"``, ``"We"``, ``'term "acc_x"'``, ``"J·u"`` for a product that overflows);
        None where no single argument is to blame.
    channel : int or None
        The channel (axis 1 of a signal; the axis X, Y, Z = 0, 1, 2 of the wire bonder) the
        message names, else None.
    sample : int or None
        The sample (axis 0 of a signal) the message names, else None.

    Examples
    --------
    >>> import numpy as np
    >>> import milc
    >>> J = milc.BlockToeplitz(np.ones((1, 1, 3)), 8)
    >>> u = np.zeros((8, 1))
    >>> u[5, 0] = np.nan
    >>> try:
    ...     J.apply(u)
    ... except milc.MilcError as exc:
    ...     print(exc.argument, exc.channel, exc.sample)
    u 0 5
    """

    argument: str | None
    channel: int | None
    sample: int | None

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        doc = cls.__dict__.get("__doc__")
        if doc and "\n    Parameters\n" not in doc:
            _with_error_parameters(cls)

    def __init__(
        self,
        message: str,
        *,
        argument: str | None = None,
        channel: int | None = None,
        sample: int | None = None,
    ) -> None:
        super().__init__(message)
        self.argument = argument
        self.channel = channel
        self.sample = sample


class ShapeError(MilcError, ValueError):
    """An array of the wrong shape (a ``ValueError``); :attr:`argument` names it.

    Raised for a signal that is not (N, c) with the expected N and c, a transposed or 1-D
    signal (the message says so), a basis, weight or impulse response whose dimensions do not
    fit the operator.

    Examples
    --------
    >>> import numpy as np, milc
    >>> try:
    ...     milc.BlockToeplitz([1.0], 4).apply(np.ones((5, 1)))
    ... except milc.ShapeError as exc:
    ...     print(exc.argument, isinstance(exc, ValueError))
    u True
    """


class NonFiniteError(MilcError, ValueError):
    """NaN or ±Inf (a ``ValueError``): in an argument, or in a result computed from finite
    arguments that overflows float64.

    :attr:`argument` names the array (or the product, e.g. ``"J·u"``), :attr:`channel` and
    :attr:`sample` the first bad entry of a signal (``e is not finite at channel 2, sample 7``),
    :attr:`value` the value found there.

    Parameters
    ----------
    message : str
        The message (``str(error)``).
    value : float, optional
        The non-finite value found.
    **fields
        ``argument``, ``channel``, ``sample``, as :class:`MilcError` takes them.

    Attributes
    ----------
    value : float or None
        The non-finite value (``nan``, ``inf`` or ``-inf``).

    Examples
    --------
    >>> import numpy as np, milc
    >>> try:
    ...     milc.BlockToeplitz([1.0], 3).apply([[0.0], [np.inf], [0.0]])
    ... except milc.NonFiniteError as exc:
    ...     print(exc.argument, exc.sample, exc.value)
    u 1 inf
    """

    value: float | None

    def __init__(
        self, message: str, *, value: float | None = None, **fields: Unpack[_Fields]
    ) -> None:
        super().__init__(message, **fields)
        self.value = value


class InvalidArgumentError(MilcError, ValueError):
    """An argument or option with an impossible value (a ``ValueError``): an integer out of
    range, an unknown option name, a negative weight, a term that does not parse, a
    parameter out of its range. :attr:`argument` names it; :attr:`channel` and
    :attr:`sample` say where when the value is one of many (``We: weights must be finite and
    >= 0, got negative value -1 at channel 1, sample 4``).

    Examples
    --------
    >>> import milc
    >>> try:
    ...     milc.BasisILC(milc.BlockToeplitz([1.0], 4), We=-1.0)
    ... except milc.InvalidArgumentError as exc:
    ...     print(exc.argument)
    We
    """


class MemoryBudgetError(MemoryError, MilcError):
    """Arrays the arguments imply would not fit in the memory budget (a ``MemoryError``),
    raised before anything is allocated; the message states the bytes.

    Parameters
    ----------
    message : str
        The message (``str(error)``).
    bytes : int, optional
        The bytes the allocation would need.
    **fields
        ``argument``, ``channel``, ``sample``, as :class:`MilcError` takes them.

    Attributes
    ----------
    bytes : int or None
        The bytes the allocation would need.

    Examples
    --------
    >>> import milc
    >>> try:
    ...     milc.BlockToeplitz([1.0], 2**20).to_dense()  # 2**40 entries
    ... except MemoryError as exc:
    ...     print(type(exc).__name__, exc.bytes == 8 * 2**40)
    MemoryBudgetError True
    """

    bytes: int | None

    def __init__(
        self,
        message: str,
        *,
        bytes: int | None = None,  # noqa: A002 - the attribute's name
        **fields: Unpack[_Fields],
    ) -> None:
        # MemoryError first among the bases: its __new__ (a free list) then is the class's, so
        # ``cls.__new__(cls)`` works (tblib, which Dask uses, unpickles exceptions so)
        MilcError.__init__(self, message, **fields)
        self.bytes = bytes


class ExcitationError(MilcError, np.linalg.LinAlgError):
    """The learning problem is singular: the task does not excite every basis column.

    Raised when A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ (V.1) is (numerically) singular: a basis column that
    is identically zero on the task, or nearly dependent columns (with Wf = 0), or when
    JᵀWeJ + Wf + WΔf (II.6) is not positive definite. A ``numpy.linalg.LinAlgError`` (and so a
    ``ValueError``).

    Parameters
    ----------
    message : str
        The message (``str(error)``).
    groups : sequence of sequences of str or int
        The groups of columns concerned.
    **fields
        ``argument``, ``channel``, ``sample``, as :class:`MilcError` takes them.

    Attributes
    ----------
    groups : list of list, or ()
        The groups of columns concerned, by name where the names are known, else by index;
        the message says which remedy applies to which group.

    Examples
    --------
    A column that is zero on the task, with the paper's law (``unexcited="raise"``):

    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz([1.0], 4)
    >>> basis = milc.Basis(np.stack([np.ones(4), np.zeros(4)], axis=1)[:, None, :], ["a", "b"])
    >>> try:
    ...     milc.BasisILC(J, unexcited="raise").update([0.0, 0.0], np.ones((4, 1)), basis)
    ... except milc.ExcitationError as exc:
    ...     print(exc.groups)
    [['b']]
    """

    groups: Sequence[Sequence[str]] | Sequence[Sequence[int]]

    def __init__(
        self,
        message: str,
        *,
        groups: Sequence[Sequence[str]] | Sequence[Sequence[int]] = (),
        **fields: Unpack[_Fields],
    ) -> None:
        super().__init__(message, **fields)
        self.groups = groups


class SimulationError(MilcError, RuntimeError):
    """A simulation cannot run or did not finish (a ``RuntimeError``): the closed loop is
    unstable, or a trial diverged. :attr:`channel` is the axis (X, Y, Z = 0, 1, 2) the
    message names and :attr:`sample` the sample a trial diverged at.

    Examples
    --------
    >>> import milc
    >>> err = milc.SimulationError("trial diverged", channel=2, sample=41)
    >>> isinstance(err, RuntimeError), err.channel, err.sample
    (True, 2, 41)
    """


class ExcitationWarning(UserWarning):
    """A basis ILC update keeps directions of θ the trial does not excite
    (``unexcited="freeze"``): columns identically zero on the task, or combinations of nearly
    dependent columns. The message names them and says which is which.

    Examples
    --------
    >>> import warnings, numpy as np, milc
    >>> J = milc.BlockToeplitz([1.0], 4)
    >>> basis = milc.Basis(np.stack([np.ones(4), np.zeros(4)], axis=1)[:, None, :], ["a", "b"])
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     theta = milc.BasisILC(J).update([0.0, 0.0], np.ones((4, 1)), basis)
    >>> caught[0].category.__name__, theta
    ('ExcitationWarning', array([1., 0.]))
    """


for _cls in (
    MilcError,
    ShapeError,
    NonFiniteError,
    InvalidArgumentError,
    MemoryBudgetError,
    ExcitationError,
    SimulationError,
    ExcitationWarning,
):
    _cls.__module__ = "milc"
del _cls

# doctest collects only classes whose __module__ is this module: name the examples here
__test__ = {"MilcError": MilcError}
