"""What a campaign file holds: the model, weights and basis, θ's history of decisions, and the
learning policy's state."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from .._builder import BasisSpec
from .._theta import Theta
from ._guards import Guards

if TYPE_CHECKING:
    from .._fleet import FleetPrior

__all__ = ["ACTIONS", "Action", "Decision", "Issued", "Policy", "State"]

Action = Literal["learn", "freeze", "rollback", "refuse", "restore", "set"]
ACTIONS: tuple[str, ...] = get_args(Action)


@dataclass(frozen=True)
class Decision:
    """What :meth:`Campaign.learn` (or :meth:`Campaign.rollback`, :meth:`Campaign.set`)
    decided, and why.

    ``action``: ``"learn"`` (θ updated by II.13–II.14, times the step factor),
    ``"freeze"`` (θ kept: converged or not improving; a patience freeze returns to the best
    trial's θ), ``"rollback"`` (the measured error grew: θ back to the best trial's, step
    shrunk), ``"refuse"`` (a guard refused the step or the trial: θ kept, no feedforward may
    be written), ``"restore"`` (a manual :meth:`Campaign.rollback`), ``"set"`` (the operator
    changed the step factor or a guard, :meth:`Campaign.set`). ``reasons`` explains it in
    words. ``decision`` is the index in :attr:`Campaign.history`; ``trial`` the machine trial
    the decision judged (counted over the logs learnt, from 0; None for a restore or a
    setting); ``theta_before`` / ``theta_after`` the θ the trial ran with and the θ for the
    next one; ``max_error`` and ``rms_error`` per output axis; ``error_norm`` ``‖e‖_We`` and
    ``predicted_norm`` the model's forecast for the next trial (None where not computed);
    ``model_gain`` the model guard's figure, the measured error change along the change the
    model predicted, relative to it (1: as predicted; None where not judged); ``step`` the
    step factor after the decision; ``task`` the reference's digest; ``data`` the digest of
    the trial's data; ``out`` the feedforward file written with the decision ("" when none).

    Parameters
    ----------
    decision : int
        Index in :attr:`Campaign.history`.
    trial : int or None
        The machine trial judged.
    action : {"learn", "freeze", "rollback", "refuse", "restore", "set"}
        What was decided (above).
    reasons : tuple of str
        Why, in words.
    theta_before, theta_after : tuple of float
        θ the trial ran with, θ for the next one.
    max_error, rms_error : tuple of float
        Per output axis (output units).
    error_norm, predicted_norm : float or None
        ``‖e‖_We`` measured, and forecast for the next trial.
    model_gain : float or None
        The model guard's figure.
    step : float
        The step factor after the decision.
    task, data : str
        Digests of the reference and of the trial's data.
    out : str
        The feedforward file written ("" when none).
    time : str
        When, ISO 8601 in UTC.

    Examples
    --------
    >>> import milc
    >>> d = milc.Decision(0, 0, "learn", ("the error fell",), (0.0,), (2.0,))
    >>> d.action, d.theta_after, d.refused
    ('learn', (2.0,), False)
    """

    decision: int
    trial: int | None
    action: Action
    reasons: tuple[str, ...]
    theta_before: tuple[float, ...]
    theta_after: tuple[float, ...]
    max_error: tuple[float, ...] = ()
    rms_error: tuple[float, ...] = ()
    error_norm: float | None = None
    predicted_norm: float | None = None
    model_gain: float | None = None
    step: float = 1.0
    task: str = ""
    data: str = ""
    out: str = ""
    time: str = ""

    @property
    def refused(self) -> bool:
        """True when no feedforward may leave milc after this decision (a ``"refuse"``).

        Examples
        --------
        >>> import milc
        >>> milc.Decision(0, 0, "refuse", ("guard",), (0.0,), (0.0,)).refused
        True
        """
        return self.action == "refuse"

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON, read back by :meth:`from_dict`.

        Returns
        -------
        dict
            One key per field; tuples as lists.

        Examples
        --------
        >>> import milc
        >>> d = milc.Decision(0, 0, "learn", ("the error fell",), (0.0,), (2.0,))
        >>> d.to_dict()["theta_after"]
        [2.0]
        """
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Decision:
        """The decision :meth:`to_dict` wrote, every field checked.

        Parameters
        ----------
        d : mapping
            The fields; ``decision``, ``action``, ``reasons``, ``theta_before`` and
            ``theta_after`` are required.

        Returns
        -------
        Decision

        Raises
        ------
        ValueError, TypeError
            Naming the first field that is unknown, missing or wrong.

        Examples
        --------
        >>> import milc
        >>> d = milc.Decision(0, 0, "learn", ("the error fell",), (0.0,), (2.0,))
        >>> milc.Decision.from_dict(d.to_dict()) == d
        True
        """
        known = {f.name: f for f in fields(cls)}
        extra = sorted(set(d) - set(known))
        if extra:
            raise ValueError(f"decision: unknown fields {extra}")
        missing = [k for k in ("decision", "action", "reasons", "theta_before", "theta_after")
                   if k not in d]  # fmt: skip
        if missing:
            raise ValueError(f"decision: missing fields {missing}")
        kw: dict[str, Any] = {}
        for k, v in d.items():
            if k in ("reasons",):
                kw[k] = tuple(_str(f"decision.{k}", x) for x in _list(f"decision.{k}", v))
            elif k in ("theta_before", "theta_after", "max_error", "rms_error"):
                kw[k] = tuple(_real(f"decision.{k}", x) for x in _list(f"decision.{k}", v))
            elif k in ("error_norm", "predicted_norm", "model_gain"):
                kw[k] = None if v is None else _real(f"decision.{k}", v)
            elif k == "step":
                kw[k] = _real("decision.step", v)
            elif k == "decision":
                kw[k] = _int("decision.decision", v)
            elif k == "trial":
                kw[k] = None if v is None else _int("decision.trial", v)
            elif k == "action":
                if v not in ACTIONS:
                    raise ValueError(f"decision.action: expected one of {ACTIONS}, got {v!r}")
                kw[k] = v
            else:
                kw[k] = _str(f"decision.{k}", v)
        return cls(**kw)


def _list(what: str, v: Any) -> list[Any]:
    if not isinstance(v, list):
        raise TypeError(f"{what}: expected a list, got {type(v).__name__}")
    return v


def _str(what: str, v: Any) -> str:
    if not isinstance(v, str):
        raise TypeError(f"{what}: expected a string, got {type(v).__name__}")
    return v


def _int(what: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"{what}: expected an integer, got {v!r}")
    return v


def _real(what: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise TypeError(f"{what}: expected a finite number, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Policy:
    """The learning policy's state between trials.

    ``step`` the step factor s of θ + s·(θ_ILC − θ); ``frozen`` learning frozen until a new
    task; ``task`` the digest of the current task's reference; ``best`` the decision of the
    best trial on it (None: none since the task began or θ was restored); ``stall`` trials
    in a row without progress; ``good`` learning steps in a row without measured growth
    (the step recovers after ``Guards.recover`` of them); ``last_trial`` the last machine
    trial's number; ``previous`` the decision of the last trial the model guard compares
    the next one with (its error is kept in the file).
    """

    step: float = 1.0
    frozen: bool = False
    task: str | None = None
    best: int | None = None
    stall: int = 0
    good: int = 0
    last_trial: int | None = None
    previous: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return asdict(self)


@dataclass(frozen=True)
class Issued:
    """The feedforward the campaign last issued: ``f`` (n, nu) for θ after ``decision`` on
    the reference of digest ``task``, written to ``out`` (its bytes' SHA-256 ``sha256``);
    ``pending`` while the file is being written (a campaign opened with a pending record
    finishes the write)."""

    f: NDArray[np.float64]
    decision: int
    task: str
    out: str
    sha256: str
    pending: bool = False

    def meta(self) -> dict[str, Any]:
        """The record without the array, for the manifest."""
        return {"decision": self.decision, "task": self.task, "out": self.out,
                "sha256": self.sha256, "pending": self.pending}  # fmt: skip


@dataclass(frozen=True)
class State:
    """Everything a campaign file holds (schema 5)."""

    markov: NDArray[np.float64]
    start: int
    n: int
    fs: float
    weights: Mapping[str, NDArray[np.float64]]
    unexcited: str
    rtol: float | None
    spec: BasisSpec
    preset: str | None
    guards: Guards
    theta0: NDArray[np.float64]
    history: tuple[Decision, ...] = ()
    policy: Policy = field(default_factory=Policy)
    created: str = ""
    units: Mapping[str, Any] = field(default_factory=dict)
    channels: tuple[str, ...] | None = None
    frf: tuple[NDArray[np.float64], NDArray[np.complex128]] | None = None
    previous_e: NDArray[np.float64] | None = None
    issued: Issued | None = None
    next_pos: NDArray[np.float64] | None = None
    #: A fleet's prior of θ (:class:`milc.FleetPrior`) and its weight, or None.
    prior: FleetPrior | None = None
    prior_weight: float = 1.0
    #: The machine's commissioning factors, one per θ (> 0), or None: ``factors ⊙ θ`` is θ
    #: in the fleet's units (e.g. per unit of force, the motor constants measured).
    factors: NDArray[np.float64] | None = None

    @property
    def machine_prior(self) -> FleetPrior | None:
        """The prior in this machine's units, which it learns with: the fleet's prior
        rescaled by ``1 / factors`` (the fleet's prior itself without factors)."""
        if self.prior is None or self.factors is None:
            return self.prior
        # by name: the prior may list θ in another order than the basis
        return self.prior.scaled(Theta(1.0 / self.factors, self.spec.names))

    @property
    def theta(self) -> NDArray[np.float64]:
        """θ for the next trial."""
        return np.array(self.history[-1].theta_after) if self.history else self.theta0

    def theta_of(self, k: int) -> NDArray[np.float64]:
        """The θ decision ``k``'s trial ran with (``-1``: θ_0)."""
        return self.theta0 if k < 0 else np.array(self.history[k].theta_before)
