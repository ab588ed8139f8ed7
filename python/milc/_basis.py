"""Basis functions: the feedforward parametrisation f = Ψ(r)θ (paper II.7–II.9)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._theta import align
from ._validate import as_float_array, as_names, frozen

__all__ = ["Basis"]


class Basis:
    """A basis Ψ of nθ named columns, each an nu-channel signal of n samples (II.8).

    Parameters
    ----------
    columns : array (n, nu, nθ)
        ``columns[:, :, k]`` is basis function k evaluated on the reference.
    names : sequence of nθ distinct non-empty strings
        The physical meaning of each θ_k, e.g. ``"m1+m2+m3"`` or ``"m3*b32y"``.

    Notes
    -----
    ``feedforward(θ)`` is f = Ψθ of shape (n, nu); ``lifted()`` is the (n·nu, nθ) matrix in
    channel-major lifted ordering (III.8). A Basis is immutable and pickles.

    Examples
    --------
    >>> import numpy as np, milc
    >>> psi = milc.Basis(np.ones((4, 1, 2)), ["a", "b"])  # (n, nu, nθ)
    >>> psi
    Basis(n=4, nu=1, ntheta=2, names=['a', 'b'])
    >>> psi.feedforward({"b": 2.0, "a": 1.0}).ravel()  # f = Ψθ, θ matched by name
    array([3., 3., 3., 3.])
    """

    __slots__ = ("_columns", "_lifted", "_names", "_sample")

    def __init__(self, columns: ArrayLike, names: Sequence[str]):
        c = as_float_array("columns", columns)
        if c.ndim != 3:
            raise ValueError(f"columns: expected shape (n, nu, ntheta), got shape {c.shape}")
        # stored once in lifted order (nθ, nu, n), each column-channel run contiguous, the
        # layout the learning laws read; `columns` is a (n, nu, nθ) view of it
        lifted = np.ascontiguousarray(c.transpose(2, 1, 0), dtype=np.float64)
        if lifted is c or np.shares_memory(lifted, c):
            lifted = lifted.copy()
        self._init(lifted, names)

    @classmethod
    def _from_lifted(cls, lifted: NDArray[np.float64], names: Sequence[str]) -> Basis:
        """A basis from columns already in lifted order (nθ, nu, n); copied once, into
        immutable memory, like any basis."""
        obj = cls.__new__(cls)
        obj._init(np.ascontiguousarray(lifted, dtype=np.float64), names)
        return obj

    def _init(self, lifted: NDArray[np.float64], names: Sequence[str]) -> None:
        if 0 in lifted.shape:
            shape = lifted.shape[::-1]
            raise ValueError(f"columns: every dimension must be >= 1, got shape {shape}")
        names = as_names("names", names, lifted.shape[0])
        _milc.check_columns("columns", lifted, list(names))
        lifted = frozen(lifted)
        self._lifted = lifted
        self._columns = lifted.transpose(2, 1, 0)
        self._names = names
        # a strided sample of the values: equality rejects different bases without a scan
        flat = lifted.reshape(-1)
        self._sample = (flat[:: max(1, flat.size // 512)] + 0.0).tobytes()  # -0.0 → 0.0

    @property
    def n(self) -> int:
        """Number of samples.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.Basis(np.ones((4, 2, 3)), ["a", "b", "c"]).n
        4
        """
        return int(self._columns.shape[0])

    @property
    def nu(self) -> int:
        """Number of input channels.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.Basis(np.ones((4, 2, 3)), ["a", "b", "c"]).nu
        2
        """
        return int(self._columns.shape[1])

    @property
    def ntheta(self) -> int:
        """Number of parameters θ.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.Basis(np.ones((4, 2, 3)), ["a", "b", "c"]).ntheta
        3
        """
        return int(self._columns.shape[2])

    @property
    def names(self) -> tuple[str, ...]:
        """Column names, in θ order.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.Basis(np.ones((4, 1, 2)), ["m", "b"]).names
        ('m', 'b')
        """
        return self._names

    @property
    def columns(self) -> NDArray[np.float64]:
        """The columns (n, nu, nθ), read-only (a view of the lifted-order storage, not
        C-contiguous).

        Examples
        --------
        >>> import numpy as np, milc
        >>> psi = milc.Basis(np.arange(4.0).reshape(2, 1, 2), ["a", "b"])
        >>> psi.columns[:, 0, :]
        array([[0., 1.],
               [2., 3.]])
        """
        return np.asarray(self._columns)

    def check_theta(self, theta: Any, name: str = "theta") -> NDArray[np.float64]:
        """θ as float64 values in this basis' column order.

        Parameters
        ----------
        theta : array_like (nθ,), milc.Theta or mapping of str to float
            A bare array is taken in column order; a :class:`milc.Theta` or a mapping
            name → value is matched by name (reordered).
        name : str
            The argument's name in error messages.

        Returns
        -------
        numpy.ndarray, shape (nθ,)
            The values in the order of :attr:`names`.

        Raises
        ------
        ValueError
            A wrong length, names that differ from the columns' (naming them), or values
            that are not finite.

        Examples
        --------
        >>> import numpy as np, milc
        >>> psi = milc.Basis(np.ones((3, 1, 2)), ["a", "b"])
        >>> psi.check_theta({"b": 2.0, "a": 1.0})
        array([1., 2.])
        """
        return align(theta, self._names, name)[0]

    def feedforward(self, theta: Any) -> NDArray[np.float64]:
        """The feedforward f = Ψθ (II.9).

        Parameters
        ----------
        theta : array_like (nθ,), milc.Theta or mapping of str to float
            The parameters, as in :meth:`check_theta`.

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            f in the input units of the columns.

        Raises
        ------
        ValueError
            θ as :meth:`check_theta` rejects it, or an f that does not fit in float64
            (naming the channel, the sample and the largest term).

        Examples
        --------
        >>> import numpy as np, milc
        >>> psi = milc.Basis(np.arange(6.0).reshape(3, 1, 2), ["a", "b"])
        >>> psi.feedforward([1.0, 10.0]).ravel()
        array([10., 32., 54.])
        """
        th = self.check_theta(theta)
        with np.errstate(over="ignore", invalid="ignore"):
            f = np.asarray(self._columns @ th)
        if not np.all(np.isfinite(f)):
            t, ch = (int(i) for i in np.argwhere(~np.isfinite(f))[0])
            with np.errstate(over="ignore"):
                terms = np.abs(self._columns[t, ch] * th)
            k = int(np.argmax(np.where(np.isfinite(terms), terms, np.inf)))
            raise ValueError(
                f"feedforward: Ψθ overflows float64 at channel {ch}, sample {t}: column "
                f"{self._names[k]!r} ({self._columns[t, ch, k]:.3g}) times θ = {th[k]:.3g}"
            )
        return f

    def lifted(self) -> NDArray[np.float64]:
        """Ψ in lifted form, channel-major (III.8).

        Returns
        -------
        numpy.ndarray, shape (n·nu, nθ)
            Row ``ch*n + t`` holds sample t of channel ch of every column; a copy.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.Basis(np.arange(4.0).reshape(2, 2, 1), ["a"]).lifted()
        array([[0.],
               [2.],
               [1.],
               [3.]])
        """
        return np.array(self._lifted.reshape(self.ntheta, -1).T, order="C")

    def select(self, names: Sequence[str]) -> Basis:
        """The sub-basis of the named columns, in the given order.

        Parameters
        ----------
        names : sequence of str
            Column names of this basis.

        Returns
        -------
        Basis
            The named columns only, in the order of ``names``.

        Raises
        ------
        KeyError
            A name that is not a column (the message lists the columns).

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.Basis(np.ones((3, 1, 3)), ["a", "b", "c"]).select(["c", "a"]).names
        ('c', 'a')
        """
        idx = []
        for nm in names:
            if nm not in self._names:
                raise KeyError(f"names: no column {nm!r}; columns are {list(self._names)}")
            idx.append(self._names.index(nm))
        return Basis(self._columns[:, :, idx], [self._names[k] for k in idx])

    @staticmethod
    def concat(*bases: Basis) -> Basis:
        """Stack the columns of several bases on the same (n, nu) grid.

        Parameters
        ----------
        *bases : Basis
            One or more bases of equal n and nu, with distinct column names.

        Returns
        -------
        Basis
            The columns of all, in the given order.

        Raises
        ------
        ValueError
            No basis, bases of different (n, nu) (naming the first), or a repeated name.

        Examples
        --------
        >>> import numpy as np, milc
        >>> a = milc.Basis(np.ones((3, 1, 1)), ["a"])
        >>> b = milc.Basis(np.zeros((3, 1, 2)), ["b", "c"])
        >>> milc.Basis.concat(a, b)
        Basis(n=3, nu=1, ntheta=3, names=['a', 'b', 'c'])
        """
        if not bases:
            raise ValueError("bases: expected at least one Basis")
        n, nu = bases[0].n, bases[0].nu
        for k, b in enumerate(bases):
            if (b.n, b.nu) != (n, nu):
                raise ValueError(f"bases[{k}]: expected (n, nu) = ({n}, {nu}), got ({b.n}, {b.nu})")
        cols = np.concatenate([b.columns for b in bases], axis=2)
        return Basis(cols, [nm for b in bases for nm in b.names])

    def __reduce__(self) -> tuple[Any, ...]:
        return (Basis, (np.array(self._columns), list(self._names)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Basis):
            return NotImplemented
        if self is other:
            return True
        a, b = self._lifted, other._lifted
        if self._names != other._names or a.shape != b.shape or self._sample != other._sample:
            return False
        return bool(np.array_equal(a, b))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Basis(n={self.n}, nu={self.nu}, ntheta={self.ntheta}, names={list(self._names)})"
