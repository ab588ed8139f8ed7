"""Learning campaigns on a real machine: the learner's whole state in one file, every
feedforward guarded, every decision recorded (basis ILC, II.13–II.14).

The parts: :mod:`._guards` (what is checked before a trial is used or a feedforward leaves
milc), :mod:`._policy` (the pure decision on one trial), :mod:`._state` and :mod:`._format`
(what the file holds, its schema and migrations), :mod:`._config` (the settings shared by the
API and the command line), :mod:`._facade` (:class:`Campaign`), :mod:`._plot` (the status
figure).
"""

from ._config import CampaignConfig, basis_spec_from
from ._facade import Campaign
from ._format import FORMAT, MIGRATIONS, SCHEMA, CampaignFileError
from ._guards import GuardError, Guards
from ._policy import Observation, decide
from ._state import Decision, Issued, Policy, State

__all__ = [
    "FORMAT",
    "MIGRATIONS",
    "SCHEMA",
    "Campaign",
    "CampaignConfig",
    "CampaignFileError",
    "Decision",
    "GuardError",
    "Guards",
    "Issued",
    "Observation",
    "Policy",
    "State",
    "basis_spec_from",
    "decide",
]
