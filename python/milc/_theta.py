"""Named basis parameters θ: the values travel with the names of the columns they weight."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._validate import as_float_array, as_names, frozen

__all__ = ["Theta", "align"]


class Theta:
    """Basis parameters θ with their column names: f = Ψθ (II.9).

    A ``Theta`` is immutable and pickles; ``np.asarray(theta)`` gives its values (read-only).
    :meth:`milc.BasisILC.update` and :meth:`milc.Basis.feedforward` take a ``Theta`` (or a
    mapping name → value) and match it to the basis by name: a different order is reordered, a
    different set of names is an error naming what is missing and what is unexpected.

    Examples
    --------
    >>> import milc
    >>> theta = milc.Theta([2.0, 0.1], ["m", "kv"])
    >>> theta
    Theta({'m': 2, 'kv': 0.1})
    >>> theta["kv"], theta.names
    (0.1, ('m', 'kv'))
    """

    __slots__ = ("_names", "_values")

    def __init__(self, values: ArrayLike, names: Sequence[str]):
        nm = as_names("names", names)
        v = np.array(as_float_array("values", values), dtype=np.float64, copy=True)
        if v.shape != (len(nm),):
            raise ValueError(f"values: expected shape ({len(nm)},) (one per name), got {v.shape}")
        _milc.check_finite("values", v, list(nm))
        self._names = nm
        self._values = frozen(v)

    @classmethod
    def from_mapping(cls, m: Mapping[str, float]) -> Theta:
        """A ``Theta`` from a mapping name → value (in the mapping's order)."""
        return cls([m[k] for k in m], list(m))

    @property
    def names(self) -> tuple[str, ...]:
        """The column names, in order."""
        return self._names

    @property
    def values(self) -> NDArray[np.float64]:
        """The values, read-only."""
        return np.asarray(self._values.view())

    def as_dict(self) -> dict[str, float]:
        """``{name: value}`` in order."""
        return {k: float(v) for k, v in zip(self._names, self._values, strict=True)}

    def reordered(self, names: Sequence[str], what: str = "theta") -> Theta:
        """The same parameters in the order of ``names``; ValueError naming the missing and
        the unexpected names when the sets differ."""
        want = tuple(names)
        if want == self._names:
            return self
        missing = [k for k in want if k not in self._names]
        extra = [k for k in self._names if k not in want]
        if missing or extra:
            raise ValueError(
                f"{what}: the names differ from the basis': missing {missing}, unexpected {extra}"
            )
        idx = [self._names.index(k) for k in want]
        return Theta(self._values[idx], want)

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> NDArray[Any]:
        if copy or (dtype is not None and np.dtype(dtype) != self._values.dtype):
            return np.array(self._values, dtype=dtype, copy=True)
        return np.asarray(self._values.view())

    def __len__(self) -> int:
        return len(self._names)

    def __iter__(self) -> Iterator[float]:
        return iter(float(v) for v in self._values)

    def __getitem__(self, key: str | int) -> float:
        if isinstance(key, str):
            if key not in self._names:
                raise KeyError(f"{key!r}: no such parameter; names are {list(self._names)}")
            return float(self._values[self._names.index(key)])
        return float(self._values[key])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Theta):
            return NotImplemented
        return self._names == other._names and bool(np.array_equal(self._values, other._values))

    __hash__ = None  # type: ignore[assignment]

    def __reduce__(self) -> tuple[Any, ...]:
        return (Theta, (np.array(self._values), list(self._names)))

    def __repr__(self) -> str:
        items = ", ".join(f"{k!r}: {v:.6g}" for k, v in self.as_dict().items())
        return f"Theta({{{items}}})"


def align(
    theta: Any, names: Sequence[str], what: str = "theta"
) -> tuple[NDArray[np.float64], bool]:
    """θ as values in the order of ``names``, and whether it came named (a :class:`Theta` or a
    mapping, matched by name) rather than as a bare array (taken in that order)."""
    if isinstance(theta, Theta):
        return np.asarray(theta.reordered(names, what).values), True
    if isinstance(theta, Mapping):
        return np.asarray(Theta.from_mapping(theta).reordered(names, what).values), True
    th = as_float_array(what, theta)
    if th.shape != (len(names),):
        raise ValueError(f"{what}: expected shape ({len(names)},), got {th.shape}")
    _milc.check_finite(what, np.ascontiguousarray(th), list(names))
    return th, False
