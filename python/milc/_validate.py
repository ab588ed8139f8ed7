"""Argument checking shared by the public API: clear errors that name the culprit."""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["as_signal", "as_positive_int", "as_int", "check_finite"]


def check_finite(name: str, a: NDArray[np.float64]) -> None:
    """Raise ValueError naming the first non-finite entry of ``a``."""
    if not np.all(np.isfinite(a)):
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        if a.ndim == 2:
            where = f"sample {idx[0]}, channel {idx[1]}"
        else:
            where = f"index {idx}"
        raise ValueError(f"{name} is not finite at {where} (value {a[idx]!r})")


def as_float_array(name: str, x: Any) -> NDArray[np.float64]:
    """Convert ``x`` to a float64 array; TypeError for complex or non-numeric input."""
    try:
        a = np.asarray(x)
    except Exception as exc:  # pragma: no cover - numpy's own conversion failure
        raise TypeError(f"{name}: expected a real array, got {type(x).__name__}") from exc
    if np.iscomplexobj(a):
        raise TypeError(f"{name}: expected a real array, got complex dtype {a.dtype}")
    if a.dtype.kind not in "biuf":
        raise TypeError(f"{name}: expected a real numeric array, got dtype {a.dtype}")
    return np.asarray(a, dtype=np.float64)


def as_signal(name: str, x: Any, n: int, channels: int) -> NDArray[np.float64]:
    """Check that ``x`` is a finite real signal of shape exactly (n, channels)."""
    a = as_float_array(name, x)
    if a.shape != (n, channels):
        hint = ""
        if a.ndim == 1 and channels == 1 and a.shape[0] == n:
            hint = " (a SISO signal is 2-D: use x.reshape(-1, 1))"
        elif a.ndim == 2 and a.shape == (channels, n):
            hint = " (time runs along axis 0: did you mean x.T?)"
        raise ValueError(f"{name}: expected shape ({n}, {channels}), got {a.shape}{hint}")
    check_finite(name, a)
    return a


def as_int(name: str, x: Any) -> int:
    """An integer argument (bool rejected)."""
    if isinstance(x, bool) or not isinstance(x, numbers.Integral):
        raise TypeError(f"{name}: expected an integer, got {type(x).__name__} {x!r}")
    return int(x)


def as_positive_int(name: str, x: Any) -> int:
    """An integer argument >= 1."""
    v = as_int(name, x)
    if v < 1:
        raise ValueError(f"{name}: expected an integer >= 1, got {v}")
    return v
