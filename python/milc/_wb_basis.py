"""Deprecated: the wire-bonder bases moved to :mod:`milc.wirebonder` and the generic builder
to :class:`milc.BasisBuilder`. Importing a name from here warns and gives the new object."""

from __future__ import annotations

import warnings
from typing import Any

from . import wirebonder as _wb

_MOVED = {
    "basis": ("milc.wirebonder.basis", _wb.basis),
    "basis_names": ("milc.wirebonder.basis_names", _wb.basis_names),
    "BASIS_NAMES": ("milc.wirebonder.BASIS_NAMES", _wb.BASIS_NAMES),
    "BasisBuilder": ("milc.wirebonder.basis_builder (or the generic milc.BasisBuilder)",
                     lambda reference, rows=None, params=None, shift=0.0, channels=None:
                     _wb.basis_builder(reference, params, shift)),
    "geometry": ("milc.wirebonder.constants",
                 lambda params=None: tuple(v for _, v in _wb.constants(params))),
}  # fmt: skip


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        where, obj = _MOVED[name]
        warnings.warn(f"milc._wb_basis.{name} moved to {where}", DeprecationWarning, stacklevel=2)
        return obj
    raise AttributeError(f"module 'milc._wb_basis' has no attribute {name!r}")
