"""Argument conversion shared by the public API.

Python converts types here (dtypes, integers, bools); shape and value checks of signals are
the core's (``milc._milc.check_signal``), so their messages are written once, in Rust, in one
order: argument, channel, sample. Value errors are the classes of :mod:`milc._errors`
(:class:`~milc.ShapeError`, :class:`~milc.NonFiniteError`, :class:`~milc.InvalidArgumentError`,
all ``ValueError``), with ``.argument``, ``.channel`` and ``.sample`` set.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _milc
from ._errors import InvalidArgumentError, NonFiniteError

__all__ = [
    "as_float",
    "as_float_array",
    "as_int",
    "as_iterations",
    "as_choice",
    "as_names",
    "as_nonnegative",
    "as_positive",
    "as_positive_int",
    "as_real",
    "as_seed",
    "as_signal",
    "check_finite",
    "check_nonnegative",
    "check_size",
    "frozen",
    "MAX_ITERATIONS",
]

#: The most iterations (trials, power steps, inner iterations, solver iterations) any milc
#: function runs on request: a count above it is an error, never a run that does not end.
MAX_ITERATIONS = 10_000


def as_float_array(name: str, x: Any) -> NDArray[np.float64]:
    """Convert ``x`` to a float64 array; TypeError for bool, complex or non-numeric input
    (True is not 1.0)."""
    try:
        a = np.asarray(x)
    except Exception as exc:  # pragma: no cover - numpy's own conversion failure
        raise TypeError(f"{name}: expected a real array, got {type(x).__name__}") from exc
    if np.iscomplexobj(a):
        raise TypeError(f"{name}: expected a real array, got complex dtype {a.dtype}")
    if a.dtype.kind == "b":
        raise TypeError(f"{name}: expected real numbers, got bool values {x!r}")
    if a.dtype.kind not in "iuf":
        raise TypeError(f"{name}: expected a real numeric array, got dtype {a.dtype}")
    return np.asarray(a, dtype=np.float64)


def as_real(name: str, x: Any) -> float:
    """A finite real scalar: TypeError for complex or non-numeric input (never a silent cast
    that drops an imaginary part), :class:`~milc.NonFiniteError` for NaN or ±Inf."""
    if isinstance(x, (bool, np.bool_)):
        raise TypeError(f"{name}: expected a real number, got bool {x!r}")
    a = as_float_array(name, x)
    if a.ndim != 0:
        raise TypeError(f"{name}: expected a real number, got an array of shape {a.shape}")
    v = float(a)
    if not np.isfinite(v):
        raise NonFiniteError(f"{name}: expected a finite number, got {v!r}", argument=name, value=v)
    return v


def as_float(name: str, x: Any) -> float:
    """A real scalar as a float (TypeError for a bool or a non-real); its value is checked
    where it is used (the core's range checks, with their messages)."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real):
        raise TypeError(f"{name}: expected a float, got {type(x).__name__}")
    return float(x)


def as_positive(name: str, x: Any) -> float:
    """A finite real scalar > 0 (:func:`as_real`, then :class:`~milc.InvalidArgumentError`)."""
    v = as_real(name, x)
    if v <= 0:
        raise InvalidArgumentError(f"{name}: expected a positive number, got {v!r}", argument=name)
    return v


def as_nonnegative(name: str, x: Any) -> float:
    """A finite real scalar >= 0 (:func:`as_real`, then :class:`~milc.InvalidArgumentError`)."""
    v = as_real(name, x)
    if v < 0:
        raise InvalidArgumentError(f"{name}: expected a number >= 0, got {v!r}", argument=name)
    return v


def as_choice(name: str, value: Any, options: Sequence[str]) -> str:
    """One of ``options`` (a string): TypeError for a non-string,
    :class:`~milc.InvalidArgumentError` for another string."""
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected one of {list(options)}, got {type(value).__name__}")
    if value not in options:
        raise InvalidArgumentError(
            f"{name}: expected one of {list(options)}, got {value!r}", argument=name
        )
    return value


def check_finite(name: str, a: NDArray[np.float64]) -> None:
    """Raise :class:`~milc.NonFiniteError` naming the first non-finite entry of ``a`` (the
    core's message and fields; a 2-D array is a signal: channel and sample)."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        _milc.check_signal(name, a, None, a.shape[1])
    else:
        _milc.check_finite(name, a)


def check_nonnegative(name: str, a: NDArray[np.float64]) -> None:
    """Raise :class:`~milc.NonFiniteError` (:func:`check_finite`) or
    :class:`~milc.InvalidArgumentError` naming the first entry of ``a`` that is not a finite
    number >= 0 (standard deviations, amplitudes)."""
    check_finite(name, a)
    bad = np.argwhere(np.asarray(a) < 0)
    if bad.size:
        at = tuple(int(i) for i in bad[0])
        v = float(np.asarray(a)[at])
        raise InvalidArgumentError(
            f"{name}: expected values >= 0, got {v!r} at index {list(at)}", argument=name
        )


def as_signal(name: str, x: Any, n: int | None, channels: int) -> NDArray[np.float64]:
    """A finite real signal of shape exactly (n, channels) (any n when ``n`` is None):
    :class:`~milc.ShapeError` or :class:`~milc.NonFiniteError` (the core's) otherwise."""
    a = as_float_array(name, x)
    _milc.check_signal(name, a, n, channels)
    return a


def as_int(name: str, x: Any, lo: int | None = None, hi: int | None = None) -> int:
    """An integer argument (bool rejected: TypeError), in ``[lo, hi]``
    (:class:`~milc.InvalidArgumentError`, the core's)."""
    return int(_milc.check_int(name, x, lo, hi))


def as_iterations(name: str, x: Any) -> int:
    """An iteration count: an integer in ``[1, MAX_ITERATIONS]`` (TypeError for a bool or a
    float, also one without a fraction; ValueError outside the range)."""
    return as_int(name, x, 1, MAX_ITERATIONS)


def as_positive_int(name: str, x: Any) -> int:
    """An integer argument >= 1."""
    return as_int(name, x, 1)


def check_size(what: str, shape: Sequence[int], itemsize: int = 8) -> None:
    """:class:`~milc.MemoryBudgetError` (a ``MemoryError``) stating the bytes when an array of
    ``shape`` would not fit in the core's memory budget (the machine's physical memory),
    checked before allocating it."""
    _milc.check_size(what, [int(d) for d in shape], itemsize)


def frozen(a: Any) -> NDArray[Any]:
    """A read-only copy of ``a`` that cannot be made writeable again: its memory belongs to
    an immutable ``bytes`` object, so neither the array nor any view of it, nor its ``base``,
    accepts ``setflags(write=True)``."""
    c = np.ascontiguousarray(a)
    return np.frombuffer(c.tobytes(), dtype=c.dtype).reshape(c.shape)


def as_names(what: str, names: Any, count: int | None = None) -> tuple[str, ...]:
    """Distinct non-empty strings (``count`` of them when given), as a tuple: TypeError for a
    single string or a non-string, :class:`~milc.InvalidArgumentError` for a wrong count or a
    repeated name."""
    if isinstance(names, str) or not isinstance(names, Sequence):
        raise TypeError(f"{what}: expected a sequence of names, got {names!r}")
    out = tuple(names)
    if count is not None and len(out) != count:
        raise InvalidArgumentError(f"{what}: expected {count} names, got {len(out)}", argument=what)
    if not out:
        raise InvalidArgumentError(f"{what}: expected at least one name", argument=what)
    for k, nm in enumerate(out):
        if not isinstance(nm, str) or not nm:
            raise TypeError(f"{what}[{k}]: expected a non-empty string, got {nm!r}")
    dup = sorted({nm for nm in out if out.count(nm) > 1})
    if dup:
        raise InvalidArgumentError(
            f"{what}: expected distinct names, repeated: {dup}", argument=what
        )
    return out


def as_seed(name: str, x: Any) -> int | None:
    """A seed for ``numpy.random.SeedSequence``: None, or an integer >= 0 of any size (bool
    rejected: TypeError; :class:`~milc.InvalidArgumentError` for a negative one)."""
    if x is None:
        return None
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
        raise TypeError(f"{name}: expected an integer >= 0 or None, got {type(x).__name__}")
    if x < 0:
        raise InvalidArgumentError(f"{name}: expected an integer >= 0, got {x}", argument=name)
    return int(x)
