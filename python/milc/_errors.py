"""Exceptions raised by milc."""

from __future__ import annotations

import numpy as np

__all__ = ["ExcitationError"]


class ExcitationError(np.linalg.LinAlgError):
    """The learning problem is singular: the task does not excite every basis column.

    Raised when ``A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ`` (V.1) is (numerically) singular, e.g. a zero
    basis column or dependent columns with ``Wf = 0``. ``groups`` lists the groups of nearly
    dependent columns (by name where the caller knows the names, else by index).
    """

    def __init__(self, message: str, groups: list[list[int]] | list[list[str]] | None = None):
        super().__init__(message)
        self.groups: list = list(groups) if groups is not None else []
