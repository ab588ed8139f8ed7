"""The guards of a campaign: what it checks before it uses a trial (finite, the feedforward
the machine applied, the model's prediction) or lets a feedforward leave milc (the limits)."""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import _milc
from .._constrained import Limits, _violation
from .._errors import MilcError
from .._validate import as_float_array, as_positive, as_positive_int

__all__ = ["MODEL_GATE", "GuardError", "Guards", "applied_mismatch", "error_norm"]

#: The model guard judges a trial only when the change the model predicts from the
#: feedforward change is at least this fraction of the previous trial's ‖e‖_We: a smaller
#: predicted change drowns in the noise of the two trials.
MODEL_GATE = 0.25


class GuardError(MilcError, ValueError):
    """A feedforward a guard refuses (non-finite, beyond an amplitude or slew limit).

    A ``ValueError``; the message names the guard, the channel and the first sample.

    Examples
    --------
    >>> import os, tempfile, milc
    >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
    >>> path = os.path.join(tempfile.mkdtemp(), "a.milc")
    >>> c = milc.Campaign.create(path, J, basis, fs=1e3, guards={"amplitude": 1.0})
    >>> r = milc.reference.point_to_point(0.01, 0.01, 0.002, 20, 1e3, names=["x"])
    >>> try:
    ...     c.feedforward(r, {"m": 100.0})
    ... except milc.GuardError as exc:
    ...     print(str(exc).split(":")[:2])
    ['feedforward refused', ' amplitude']
    """


def _opt_positive(name: str, v: Any) -> float | None:
    return None if v is None else as_positive(name, v)


def _opt_count(name: str, v: Any) -> int | None:
    return None if v is None else as_positive_int(name, v)


def _limits(name: str, v: Any, of: str) -> tuple[float, ...] | None:
    """Per-channel limits (one value for every channel, or one per channel), each > 0 or
    ``inf`` for none (the core's check)."""
    if v is None:
        return None
    vals = (v,) if isinstance(v, numbers.Real) or isinstance(v, bool) else tuple(v)
    for k, x in enumerate(vals):
        if isinstance(x, bool) or not isinstance(x, numbers.Real):
            raise TypeError(f"{name}[{k}]: expected a number, got {x!r}")
    out = tuple(float(x) for x in vals)
    _milc.check_limits(name, list(out), of)
    return out


@dataclass(frozen=True)
class Guards:
    """What :class:`Campaign` checks before it learns a step or issues a feedforward.

    Parameters
    ----------
    amplitude : float, sequence of float (one per input channel) or None
        Limit on ``|f|`` per input channel, in input units (N, A, …); ``inf`` for a channel
        without one. None: no limit.
    slew : float, sequence of float or None
        Limit on the feedforward's rate ``|f(t) − f(t−1)|·fs`` per input channel, in input
        units per second. None: no limit. With ``amplitude`` these are a :class:`milc.Limits`
        (:meth:`limits`), checked in the core.
    predicted_growth : float or None
        Refuse a learning step when the model predicts the next trial's error norm
        ``‖e − JΨΔθ‖_We`` above this factor times the measured ``‖e‖_We`` (default 1.05: the
        step must not be predicted to make the error grow by more than the few per cent the
        weight Wf may trade near convergence). None: no check.
    growth : float or None
        Measured-growth guard: when a trial's ``‖e‖_We`` exceeds this factor times the best
        trial's on the same task, θ rolls back to the θ of that best trial and the step
        factor is multiplied by ``shrink`` (default 2). None: no check.
    shrink : float
        Step-factor multiplier after a measured-growth rollback, in (0, 1) (default 0.5).
    min_step : float
        The step factor never shrinks below this (default 1/64).
    recover : int or None
        After this many learning steps in a row without measured growth the step factor
        recovers by ``1/shrink``, up to 1 (default 3). None: it recovers only when set
        (:meth:`Campaign.set`).
    tolerance : float, sequence of float (per output channel) or None
        Freeze learning when every axis's max ``|e|`` is within it (output units). None: no
        tolerance.
    patience : int or None
        Freeze learning, on the best trial's θ, after this many consecutive trials whose
        ``‖e‖_We`` improved on the best by less than ``min_improvement`` (relative);
        default 3. None: never.
    min_improvement : float
        Relative improvement of ``‖e‖_We`` that counts as progress (default 0.02).
    applied : float or None
        When the trial reports the feedforward it applied (``trial.f``), refuse the trial if
        that differs from the feedforward the campaign issued for it by more than this
        fraction of the channel's peak plus the resolution the log carries (default 1e-6):
        the trial did not run with the campaign's θ (a stale or wrong feedforward file).
        None: no check.
    model : float or None
        Model guard: between two trials of one task run with different θ, the measured error
        change ``m = e_k − e_{k−1}`` should be the change the model predicts from the
        feedforward change, ``p = −J·Ψ(θ_k − θ_{k−1})`` (II.1). The machine's gain along the
        prediction, ``g = ⟨m, p⟩_We / ⟨p, p⟩_We``, is 1 for a right model (noise enters only
        through its component along p); the trial is refused when ``|g − 1|`` exceeds this
        (default 0.5: a learning step then removes at least half the predicted error). Judged
        only when ``‖p‖_We`` is at least :data:`MODEL_GATE` (0.25) of the previous trial's
        ``‖e‖_We``. None: no check.

    Notes
    -----
    ``‖e‖_We = sqrt(mean over samples of Σ_i We_i e_i²)``, the error term of the cost (II.4)
    per sample: with ``We = 1/σ²`` it is in units of the noise level. Frozen learning resumes
    when a trial runs a new task (a reference whose samples differ); best, growth and
    patience are tracked per task, since errors of different tasks do not compare.

    Examples
    --------
    >>> import milc
    >>> milc.Guards(amplitude=[60.0, 30.0, 2.0], tolerance=1e-6).growth
    2.0
    """

    amplitude: tuple[float, ...] | None = None
    slew: tuple[float, ...] | None = None
    predicted_growth: float | None = 1.05
    growth: float | None = 2.0
    shrink: float = 0.5
    min_step: float = 1.0 / 64
    recover: int | None = 3
    tolerance: tuple[float, ...] | None = None
    patience: int | None = 3
    min_improvement: float = 0.02
    applied: float | None = 1e-6
    model: float | None = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _limits("amplitude", self.amplitude, "input"))
        object.__setattr__(self, "slew", _limits("slew", self.slew, "input"))
        object.__setattr__(self, "tolerance", _limits("tolerance", self.tolerance, "output"))
        pg = _opt_positive("predicted_growth", self.predicted_growth)
        object.__setattr__(self, "predicted_growth", pg)
        g = _opt_positive("growth", self.growth)
        if g is not None and g < 1:
            raise ValueError(f"growth: expected a factor >= 1, got {g!r}")
        object.__setattr__(self, "growth", g)
        s = _opt_positive("shrink", self.shrink)
        if s is None or s >= 1:
            raise ValueError(f"shrink: expected a factor in (0, 1), got {self.shrink!r}")
        object.__setattr__(self, "shrink", s)
        m = _opt_positive("min_step", self.min_step)
        if m is None or m > 1:
            raise ValueError(f"min_step: expected a number in (0, 1], got {self.min_step!r}")
        object.__setattr__(self, "min_step", m)
        object.__setattr__(self, "recover", _opt_count("recover", self.recover))
        object.__setattr__(self, "patience", _opt_count("patience", self.patience))
        mi = self.min_improvement
        if isinstance(mi, bool) or not isinstance(mi, numbers.Real) or not 0 <= mi < 1:
            raise ValueError(f"min_improvement: expected a number in [0, 1), got {mi!r}")
        object.__setattr__(self, "min_improvement", float(mi))
        object.__setattr__(self, "applied", _opt_positive("applied", self.applied))
        object.__setattr__(self, "model", _opt_positive("model", self.model))

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON, read back by :meth:`from_dict`.

        Returns
        -------
        dict
            One key per parameter; tuples as lists, None for a guard that is off.

        Examples
        --------
        >>> import milc
        >>> g = milc.Guards(amplitude=[60.0, 30.0], model=None).to_dict()
        >>> g["amplitude"], g["model"], g["growth"]
        ([60.0, 30.0], None, 2.0)
        """
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Guards:
        """The guards :meth:`to_dict` wrote, or a ``[guards]`` TOML table.

        Parameters
        ----------
        d : mapping
            Settings by name; ``false`` switches an optional guard off (TOML has no None).

        Returns
        -------
        Guards

        Raises
        ------
        TypeError
            ``d`` not a mapping, or a value of the wrong kind.
        ValueError
            Unknown keys (named, with the known ones), or a value out of range.

        Examples
        --------
        >>> import milc
        >>> milc.Guards.from_dict({"growth": False, "tolerance": 1e-6}).growth is None
        True
        """
        if not isinstance(d, Mapping):
            raise TypeError(f"guards: expected a table, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        extra = sorted(set(d) - known)
        if extra:
            raise ValueError(f"guards: unknown settings {extra}; known are {sorted(known)}")
        off = {f.name for f in fields(cls) if f.default is None or f.name in _OPTIONAL}
        kw: dict[str, Any] = {k: (None if v is False and k in off else v) for k, v in d.items()}
        return cls(**kw)

    def limits(self, fs: float) -> Limits:
        """The amplitude and slew limits as a :class:`milc.Limits`.

        Parameters
        ----------
        fs : float
            The sample rate in Hz (the slew limit is per second).

        Returns
        -------
        milc.Limits
            ``amplitude`` and ``rate`` (the slew), no limit on the error.

        Examples
        --------
        >>> import milc
        >>> milc.Guards(amplitude=2.0, slew=100.0).limits(1e3).steps(1)
        ([2.0], [0.1])
        """
        return Limits(amplitude=self.amplitude, rate=self.slew, fs=fs)

    def check(self, f: NDArray[np.float64], fs: float, rows: Sequence[str]) -> str | None:
        """The first reason a feedforward may not leave milc.

        Parameters
        ----------
        f : numpy.ndarray, shape (n, nu)
            The feedforward.
        fs : float
            The sample rate in Hz.
        rows : sequence of str
            The input channels' names, for the message.

        Returns
        -------
        str or None
            Why not (naming the guard, the channel and the first sample), or None when it may.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.Guards(amplitude=1.0).check(np.array([[0.5], [1.5]]), 1e3, ["fx"])
        'amplitude: f channel 0 (fx) exceeds 1 at sample 1 (peak 1.5)'
        """
        for what, lim in (("amplitude", self.amplitude), ("slew", self.slew)):
            if lim is not None and len(lim) not in (1, f.shape[1]):
                return f"{what}: {len(lim)} limits given for {f.shape[1]} input channels"
        return _violation(self.limits(fs), f, rows, {"rate": "slew"})


#: The settings ``false`` switches off in TOML besides those whose default is None.
_OPTIONAL = {"predicted_growth", "growth", "recover", "patience", "applied", "model"}


def error_norm(e: NDArray[np.float64], We: NDArray[np.float64]) -> float:
    """``‖e‖_We = sqrt(mean over samples of Σ_i We_i e_i²)``, without overflow for errors
    whose squares would overflow (inf only when the norm itself does)."""
    peak = float(np.max(np.abs(e))) if e.size else 0.0
    if peak == 0.0 or not math.isfinite(peak):
        return peak
    w = np.broadcast_to(We, e.shape)
    with np.errstate(over="ignore"):
        return peak * float(np.sqrt(np.mean(np.sum(w * (e / peak) ** 2, axis=1))))


def applied_mismatch(
    issued: NDArray[np.float64],
    applied: Any,
    rtol: float,
    rows: Sequence[str],
    resolution: Any = None,
) -> str | None:
    """Why the feedforward a trial applied is not the one the campaign issued, or None.

    A sample agrees when ``|f − issued| <= rtol·peak + resolution`` per channel: ``peak`` the
    larger of the two channels' max ``|f|``, ``resolution`` the log's rounding of f (absolute,
    per channel; 0 when the log does not say).
    """
    f = as_float_array("trial.f", applied)
    if f.shape != issued.shape:
        return f"applied: the trial's f has shape {f.shape}, the campaign's Ψθ {issued.shape}"
    res = np.zeros(f.shape[1]) if resolution is None else np.asarray(resolution, dtype=float)
    diff = np.abs(f - issued)
    scale = np.maximum(np.max(np.abs(f), axis=0), np.max(np.abs(issued), axis=0))
    over = diff > rtol * scale + res
    over |= ~np.isfinite(diff)
    if not over.any():
        return None
    t, ch = (int(v) for v in np.argwhere(over)[0])
    return (
        f"applied: the trial's f channel {ch} ({rows[ch]}) differs from the campaign's "
        f"feedforward at sample {t} ({f[t, ch]:.10g} against {issued[t, ch]:.10g}, tolerance "
        f"{rtol * scale[ch] + res[ch]:.3g}): the trial did not run with the campaign's θ, so it "
        "is not used"
    )
