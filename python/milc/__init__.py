"""milc — multivariable iterative learning control with basis functions.

The lifted process-sensitivity operator J (paper IV.1–IV.2) is :class:`BlockToeplitz`,
applied matrix-free. Signals are float64 arrays of shape (N, channels); lifted vectors are
channel-major (:func:`lift`, :func:`unlift`). Bases Ψ(r) are :class:`Basis` objects, built
from terms over a reference with :class:`BasisBuilder` or from a :class:`BasisSpec`; the
learning laws are :class:`BasisILC` (II.7–II.14) and :class:`NormOptimalILC` (II.4–II.6).

Submodules: :mod:`milc.reference` (setpoints), :mod:`milc.ident` (FRF identification),
:mod:`milc.plants` (the plant protocol, a closed loop from one's own models),
:mod:`milc.families` (generated stages with modes, notches, delays, friction, mixed units),
:mod:`milc.wirebonder` (the virtual machine and the paper's bases), :mod:`milc.experiments`
(the paper reproduced; imported on first use).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from . import families, ident, io, plants, reference, wirebonder
from ._basis import Basis
from ._builder import BasisBuilder, BasisSpec
from ._campaign import (
    Campaign,
    CampaignConfig,
    CampaignFileError,
    Decision,
    GuardError,
    Guards,
)
from ._constrained import ConstrainedBasisILC, ConstrainedInfo, ConstrainedNormOptimalILC, Limits
from ._errors import (
    ExcitationError,
    ExcitationWarning,
    InvalidArgumentError,
    MemoryBudgetError,
    MilcError,
    NonFiniteError,
    ShapeError,
    SimulationError,
)
from ._export import export, spec_hash
from ._fleet import FleetPrior, HealthCheck
from ._ilc import BasisILC, ConvergenceAnalysis, Gains, NormOptimalILC, SolveInfo
from ._laws import (
    Filter,
    FilterILC,
    GradientILC,
    design_inverse,
    design_lowpass,
    design_pd,
    model_free_gradient,
)
from ._milc import __version__
from ._model_free import model_free_step
from ._operators import BlockToeplitz, lift, markov_parameters, unlift
from ._rational import Denominator, RationalBasisILC, RationalReport
from ._robust import RobustConvergence, robust_convergence
from ._select import Selection, SelectionStep, candidate_library, select_basis
from ._sweep import SweepFailure, SweepResult, dask_worker_config, sweep
from ._theta import Theta
from ._trials import BasisLearner, SignalLearner, TrialHistory, run_trials
from .plants import Plant

if TYPE_CHECKING:
    from . import experiments

__all__ = [
    "Basis",
    "BasisBuilder",
    "BasisILC",
    "BasisLearner",
    "BasisSpec",
    "BlockToeplitz",
    "Campaign",
    "CampaignConfig",
    "CampaignFileError",
    "Decision",
    "Gains",
    "GuardError",
    "Guards",
    "HealthCheck",
    "ConvergenceAnalysis",
    "Denominator",
    "ExcitationError",
    "ExcitationWarning",
    "FleetPrior",
    "InvalidArgumentError",
    "MemoryBudgetError",
    "MilcError",
    "NonFiniteError",
    "NormOptimalILC",
    "Plant",
    "RationalBasisILC",
    "RationalReport",
    "Selection",
    "SelectionStep",
    "candidate_library",
    "select_basis",
    "ShapeError",
    "SignalLearner",
    "SimulationError",
    "SolveInfo",
    "SweepFailure",
    "SweepResult",
    "Theta",
    "TrialHistory",
    "__version__",
    "Filter",
    "FilterILC",
    "GradientILC",
    "design_inverse",
    "design_lowpass",
    "design_pd",
    "model_free_gradient",
    "model_free_step",
    "ConstrainedBasisILC",
    "ConstrainedInfo",
    "ConstrainedNormOptimalILC",
    "Limits",
    "RobustConvergence",
    "robust_convergence",
    "experiments",
    "families",
    "export",
    "ident",
    "io",
    "lift",
    "markov_parameters",
    "plants",
    "reference",
    "run_trials",
    "spec_hash",
    "sweep",
    "dask_worker_config",
    "unlift",
    "wirebonder",
]


def __getattr__(name: str) -> Any:
    if name == "experiments":
        return importlib.import_module(".experiments", __name__)
    raise AttributeError(f"module 'milc' has no attribute {name!r}")
