"""milc — multivariable iterative learning control with basis functions.

The lifted process-sensitivity operator J (paper IV.1–IV.2) is :class:`BlockToeplitz`,
applied matrix-free. Signals are float64 arrays of shape (N, channels); lifted vectors are
channel-major (:func:`lift`, :func:`unlift`).
"""

from __future__ import annotations

from . import reference, wirebonder
from ._basis import Basis
from ._errors import ExcitationError
from ._ilc import BasisILC, ConvergenceAnalysis, NormOptimalILC, SolveInfo
from ._milc import __version__
from ._operators import BlockToeplitz, lift, markov_parameters, unlift
from ._trials import TrialHistory, run_trials
from ._wb_basis import BasisBuilder

__all__ = [
    "Basis",
    "BasisBuilder",
    "BasisILC",
    "BlockToeplitz",
    "ConvergenceAnalysis",
    "ExcitationError",
    "lift",
    "markov_parameters",
    "NormOptimalILC",
    "reference",
    "run_trials",
    "SolveInfo",
    "TrialHistory",
    "unlift",
    "wirebonder",
    "wirebonder",
    "__version__",
]
