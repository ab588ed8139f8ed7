"""milc — multivariable iterative learning control with basis functions.

The lifted process-sensitivity operator J (paper IV.1–IV.2) is :class:`BlockToeplitz`,
applied matrix-free. Signals are float64 arrays of shape (N, channels); lifted vectors are
channel-major (:func:`lift`, :func:`unlift`).
"""

from __future__ import annotations

from . import wirebonder  # the virtual wire bonder: milc.wirebonder
from ._errors import ExcitationError
from ._milc import __version__
from ._operators import BlockToeplitz, lift, markov_parameters, unlift

__all__ = [
    "BlockToeplitz",
    "ExcitationError",
    "__version__",
    "lift",
    "markov_parameters",
    "unlift",
    "wirebonder",
]
