"""Learning campaigns on a real machine: the learner's whole state in one file, every
feedforward guarded, every decision recorded (basis ILC, II.13–II.14)."""

from __future__ import annotations

import datetime
import hashlib
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._basis import Basis
from ._builder import BasisSpec
from ._ilc import BasisILC
from ._milc import __version__
from ._operators import BlockToeplitz
from ._store import StoreError, file_lock, read_store, remove_stale_temporaries, write_store
from ._theta import Theta
from ._validate import as_float_array
from .reference import Reference

__all__ = ["Campaign", "CampaignFileError", "Decision", "GuardError", "Guards", "basis_spec_from"]

#: The file format's name and current schema version.
FORMAT = "milc-campaign"
SCHEMA = 2

Action = Literal["learn", "freeze", "rollback", "refuse", "restore"]


class CampaignFileError(StoreError):
    """A campaign file that cannot be read: missing, truncated, altered, or of an unknown
    format or schema (a ``ValueError``)."""


class GuardError(ValueError):
    """A feedforward a guard refuses (non-finite, beyond an amplitude or slew limit)."""


def _opt_positive(name: str, v: Any) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise TypeError(f"{name}: expected a number or None, got {type(v).__name__}")
    x = float(v)
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name}: expected a finite number > 0, got {v!r}")
    return x


def _limits(name: str, v: Any) -> tuple[float, ...] | None:
    if v is None:
        return None
    vals = (v,) if isinstance(v, numbers.Real) and not isinstance(v, bool) else tuple(v)
    return tuple(_opt_positive(f"{name}[{k}]", x) or 0.0 for k, x in enumerate(vals))


@dataclass(frozen=True)
class Guards:
    """What :class:`Campaign` checks before it learns a step or issues a feedforward.

    Parameters
    ----------
    amplitude : float, sequence of float (one per input channel) or None
        Limit on ``|f|`` per input channel, in input units (N, A, …). None: no limit.
    slew : float, sequence of float or None
        Limit on the feedforward's rate ``|f(t+1) − f(t)|·fs`` per input channel, in input
        units per second. None: no limit.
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
    tolerance : float, sequence of float (per output channel) or None
        Freeze learning when every axis's max ``|e|`` is within it (output units). None: no
        tolerance.
    patience : int or None
        Freeze learning after this many consecutive trials whose ``‖e‖_We`` improved on the
        best by less than ``min_improvement`` (relative); default 3. None: never.
    min_improvement : float
        Relative improvement of ``‖e‖_We`` that counts as progress (default 0.02).
    applied : float or None
        When the trial reports the feedforward it applied (``trial.f``), refuse the trial if
        that differs from the campaign's ``Ψ(r)θ`` by more than this fraction of the
        channel's peak (default 1e-6): the trial did not run with the campaign's θ (a stale
        or wrong feedforward file). None: no check.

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
    tolerance: tuple[float, ...] | None = None
    patience: int | None = 3
    min_improvement: float = 0.02
    applied: float | None = 1e-6

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _limits("amplitude", self.amplitude))
        object.__setattr__(self, "slew", _limits("slew", self.slew))
        object.__setattr__(self, "tolerance", _limits("tolerance", self.tolerance))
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
        if self.patience is not None:
            if isinstance(self.patience, bool) or not isinstance(self.patience, numbers.Integral):
                raise TypeError(f"patience: expected an integer or None, got {self.patience!r}")
            if self.patience < 1:
                raise ValueError(f"patience: expected an integer >= 1, got {self.patience}")
            object.__setattr__(self, "patience", int(self.patience))
        mi = self.min_improvement
        if isinstance(mi, bool) or not isinstance(mi, numbers.Real) or not 0 <= mi < 1:
            raise ValueError(f"min_improvement: expected a number in [0, 1), got {mi!r}")
        object.__setattr__(self, "min_improvement", float(mi))
        object.__setattr__(self, "applied", _opt_positive("applied", self.applied))

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON or TOML."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Guards:
        """The guards :meth:`to_dict` wrote, or a ``[guards]`` TOML table, where ``false``
        switches an optional guard off (TOML has no None). Unknown keys are an error naming
        them."""
        known = {f.name for f in fields(cls)}
        extra = sorted(set(d) - known)
        if extra:
            raise ValueError(f"guards: unknown settings {extra}; known are {sorted(known)}")
        off = {"amplitude", "slew", "predicted_growth", "growth", "tolerance", "patience",
               "applied"}  # fmt: skip
        kw: dict[str, Any] = {k: (None if v is False and k in off else v) for k, v in d.items()}
        return cls(**kw)

    def check(self, f: NDArray[np.float64], fs: float, rows: Sequence[str]) -> str | None:
        """The first reason ``f`` (n, nu) may not leave milc, or None when it may."""
        bad = np.argwhere(~np.isfinite(f))
        if bad.size:
            t, ch = (int(v) for v in bad[0])
            return f"finite: f channel {ch} ({rows[ch]}), sample {t} is {f[t, ch]}"
        for what, lim, sig, unit in (
            ("amplitude", self.amplitude, f, ""),
            ("slew", self.slew, np.diff(f, axis=0) * fs, "/s"),
        ):
            if lim is None:
                continue
            if len(lim) not in (1, f.shape[1]):
                return f"{what}: {len(lim)} limits given for {f.shape[1]} input channels"
            lim_a = np.broadcast_to(np.asarray(lim), (f.shape[1],))
            over = np.abs(sig) > lim_a
            if over.any():
                t, ch = (int(v) for v in np.argwhere(over)[0])
                worst = float(np.max(np.abs(sig[:, ch])))
                return (
                    f"{what}: f channel {ch} ({rows[ch]}) exceeds {lim_a[ch]:g}{unit} at "
                    f"sample {t} (peak {worst:.4g}{unit})"
                )
        return None


@dataclass(frozen=True)
class Decision:
    """What :meth:`Campaign.learn` (or :meth:`Campaign.rollback`) decided, and why.

    ``action``: ``"learn"`` (θ updated by II.13–II.14, times the step factor),
    ``"freeze"`` (θ kept: converged or not improving), ``"rollback"`` (the measured error
    grew: θ back to the best trial's, step shrunk), ``"refuse"`` (a guard refused the step
    or the trial: θ kept, no feedforward may be written), ``"restore"`` (a manual
    :meth:`Campaign.rollback`). ``reasons`` explains it in words. ``trial`` is the index in
    :attr:`Campaign.history`; ``theta_before`` / ``theta_after`` the θ the trial ran with and
    the θ for the next one; ``max_error`` and ``rms_error`` per output axis;
    ``error_norm`` ``‖e‖_We`` and ``predicted_norm`` the model's forecast for the next
    trial (None where not computed); ``step`` the step factor after the decision.
    """

    trial: int
    action: Action
    reasons: tuple[str, ...]
    theta_before: tuple[float, ...]
    theta_after: tuple[float, ...]
    max_error: tuple[float, ...] = ()
    rms_error: tuple[float, ...] = ()
    error_norm: float | None = None
    predicted_norm: float | None = None
    step: float = 1.0
    task: str = ""
    time: str = ""

    @property
    def refused(self) -> bool:
        """True when no feedforward may leave milc after this decision."""
        return self.action == "refuse"

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        d = asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Decision:
        """The decision :meth:`to_dict` wrote."""
        kw: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        return cls(**kw)


def basis_spec_from(basis: Any) -> tuple[BasisSpec, str | None]:
    """A :class:`milc.BasisSpec` and the preset's name (or None) from a basis definition:
    a wire-bonder preset name (``"psi3"``), a ``BasisSpec``, or plain data — a mapping
    ``{"preset": "psi3", "shift": 0.5}`` or the builder's terms ``{"rows": [...],
    "columns": {name: {row: term}}, "shift": ..., "constants": {...}, "definitions": {...},
    "channels": [...]}`` (the form of a basis TOML file), or :meth:`BasisSpec.to_dict`'s."""
    from .wirebonder import basis_spec

    if isinstance(basis, BasisSpec):
        return basis, None
    if isinstance(basis, str):
        return basis_spec(basis), basis
    if not isinstance(basis, Mapping):
        raise TypeError(
            "basis: expected a preset name, a milc.BasisSpec or a mapping, got "
            f"{type(basis).__name__}"
        )
    d = dict(basis)
    if "preset" in d:
        extra = sorted(set(d) - {"preset", "shift", "params"})
        if extra:
            raise ValueError(f"basis: unknown keys {extra} beside 'preset'")
        return basis_spec(d["preset"], d.get("params"), d.get("shift", 0.0)), str(d["preset"])
    if "columns" not in d:
        raise ValueError("basis: expected 'preset' or 'columns'")
    cols = d["columns"]
    if isinstance(cols, Mapping):
        cols = [{"name": k, "terms": v} for k, v in cols.items()]
    defs = d.get("definitions", ())
    if isinstance(defs, Mapping):
        defs = [{"name": k, "term": v} for k, v in defs.items()]
    rows = d.get("rows")
    if rows is None:
        rows = list(dict.fromkeys(r for c in cols for r in c["terms"]))
    spec = BasisSpec.from_dict(
        {"rows": rows, "columns": cols, "definitions": defs,
         "constants": d.get("constants", {}), "shift": d.get("shift", 0.0),
         "channels": d.get("channels")}
    )  # fmt: skip
    return spec, None


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _task_digest(reference: Reference) -> str:
    h = hashlib.sha256(np.ascontiguousarray(reference.pos).tobytes())
    h.update(repr((reference.fs, reference.t0)).encode())
    return h.hexdigest()[:16]


def _tuple(a: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(a).reshape(-1))


@dataclass
class _State:
    """Everything a campaign file holds (schema 2)."""

    markov: NDArray[np.float64]
    start: int
    n: int
    fs: float
    weights: dict[str, NDArray[np.float64]]
    unexcited: str
    rtol: float
    spec: BasisSpec
    preset: str | None
    guards: Guards
    theta0: NDArray[np.float64]
    history: list[Decision] = field(default_factory=list)
    step: float = 1.0
    frozen: bool = False
    task: str | None = None
    best: int | None = None
    stall: int = 0
    created: str = ""
    units: dict[str, Any] = field(default_factory=dict)
    frf: tuple[NDArray[np.float64], NDArray[np.complex128]] | None = None


def _migrate_1(m: dict[str, Any]) -> dict[str, Any]:
    """Schema 1 had no guards and no learning-policy state: the defaults apply, learning
    not frozen, the step factor 1, no best trial (the next trial starts the task afresh)."""
    m = dict(m)
    m["guards"] = Guards().to_dict()
    m["policy"] = {"step": 1.0, "frozen": False, "task": None, "best": None, "stall": 0}
    m["history"] = [
        {**h, "step": 1.0, "task": "", "predicted_norm": None} for h in m.get("history", [])
    ]
    m["schema"] = 2
    return m


#: Reader migrations: schema k → k + 1, applied in turn up to :data:`SCHEMA`.
MIGRATIONS = {1: _migrate_1}


class Campaign:
    """A learning campaign: model J, weights, basis, θ and its history, guards — one file.

    Use :meth:`create` to start one and :meth:`open` to continue it (also from another
    process, after a restart). Each :meth:`learn` takes a measured trial, decides (learn,
    freeze, roll back or refuse, see :class:`Guards`), records the decision and its reasons,
    and saves the file atomically under an exclusive lock; :meth:`feedforward` gives the
    guarded ``f = Ψ(r)θ`` (II.9) for the next trial.

    Notes
    -----
    File format (schema 2): a zip archive holding ``manifest.json`` and ``.npy`` arrays
    (``markov``: the Markov parameters (ny, nu, L) of J, IV.1–IV.2; ``We``, ``Wf``,
    ``Wdf``: the weights of II.4; ``theta``: θ_0 then the θ after each decision, one row
    each; ``frf_freqs``, ``frf_H``: the FRF the model came from, when given). The manifest
    holds ``format`` (``"milc-campaign"``), ``schema``, the model's ``n``, ``start``,
    ``fs``, the basis (its :class:`BasisSpec` as plain data and the preset's name), θ's
    names, the guards, the policy state (step factor, frozen, task, best trial), every
    decision (:class:`Decision`) and the SHA-256 of each array and of
    itself. Why this format: it needs nothing beyond the standard library and NumPy to write
    and read (``unzip`` and any JSON and ``.npy`` reader open it without milc), it is one
    file that renames atomically, and the checksums catch truncation and bit flips. Older
    schemas are migrated on reading (:data:`MIGRATIONS`); schema 1 had no guards.

    Learning (per trial, II.13–II.14): θ_cand = θ + s·(θ_ILC − θ) with the step factor s
    (1 until a measured-growth rollback halves it, see :class:`Guards`). A trial with
    non-finite errors, a step the model predicts to make the error grow, or a θ whose
    feedforward on the next reference breaks a limit is refused: θ stays, the decision is
    recorded, and no feedforward may be written. A trial whose logged feedforward is not the
    campaign's Ψθ is refused too: it did not run with the campaign's θ.

    Examples
    --------
    A campaign on a first-order lag, learning a mass and a damping term:

    >>> import numpy as np, milc, tempfile, os
    >>> r = milc.reference.point_to_point(0.01, 0.05, 0.01, 100, 1000.0)
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), 100)
    >>> basis = {"columns": {"m": {"x": "acc_x"}, "kv": {"x": "vel_x"}}}
    >>> path = os.path.join(tempfile.mkdtemp(), "stage.milc")
    >>> c = milc.Campaign.create(path, J, basis, fs=1000.0, We=1.0, Wf=1e-12)
    >>> e = J.apply(milc.BasisSpec.from_dict({"rows": ["x"], "columns": [
    ...     {"name": "m", "terms": {"x": "acc_x"}}, {"name": "kv", "terms": {"x": "vel_x"}}
    ... ]}).evaluate(r).feedforward([2.0, 0.1]))  # the error with f = 0
    >>> d = c.learn(e, reference=r)
    >>> d.action, np.round(milc.Campaign.open(path).theta.values, 6)
    ('learn', array([2. , 0.1]))
    """

    def __init__(self, path: Path, state: _State, digest: str, lock_timeout: float):
        self._path = path
        self._s = state
        self._digest = digest
        self._lock_timeout = lock_timeout
        self._learner: BasisILC | None = None
        self._basis_cache: tuple[str, Basis] | None = None

    # -- construction --------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        path: str | os.PathLike[str],
        model: BlockToeplitz,
        basis: Any,
        *,
        fs: float,
        We: Any = 1.0,
        Wf: Any = 0.0,
        Wdf: Any = 0.0,
        guards: Guards | Mapping[str, Any] | None = None,
        theta0: Any = None,
        unexcited: Literal["freeze", "raise"] = "freeze",
        rtol: float = 1e-8,
        units: Mapping[str, Any] | None = None,
        frf: tuple[ArrayLike, ArrayLike] | None = None,
        overwrite: bool = False,
    ) -> Campaign:
        """Start a campaign in the file ``path``.

        Parameters
        ----------
        path : str or path
            The campaign file (created; an existing file is an error unless ``overwrite``).
        model : BlockToeplitz
            The model J of the process sensitivity (IV.1–IV.2), e.g. from
            :meth:`BlockToeplitz.from_frf`; trials must have ``model.n`` samples.
        basis : str, BasisSpec or mapping
            The basis Ψ (II.8): see :func:`basis_spec_from`.
        fs : float
            The sample rate in Hz every trial must have.
        We, Wf, Wdf : float, (c,) or (n, c)
            The weights of (II.4), as in :class:`BasisILC`.
        guards : Guards or mapping, optional
            The guard settings (default :class:`Guards`).
        theta0 : array, Theta or mapping, optional
            θ of the first trial (default zeros: feedback only).
        unexcited, rtol
            As in :class:`BasisILC`.
        frf : (freqs, H), optional
            The measured FRF the model came from (freqs in Hz, complex H (ny, nu, F)), kept
            in the file beside the Markov parameters.
        units : mapping, optional
            Free-form unit notes stored with the campaign (e.g. ``{"y": "m", "f": "N"}``).
        overwrite : bool
            Replace an existing file.

        Returns
        -------
        Campaign

        Raises
        ------
        FileExistsError
            ``path`` exists and ``overwrite`` is False.
        ValueError, TypeError
            Bad arguments (named).
        """
        p = Path(path)
        if not isinstance(model, BlockToeplitz):
            raise TypeError(f"model: expected a milc.BlockToeplitz, got {type(model).__name__}")
        spec, preset = basis_spec_from(basis)
        rate = _opt_positive("fs", fs)
        assert rate is not None
        g = guards if isinstance(guards, Guards) else Guards.from_dict(guards or {})
        learner = BasisILC(model, We, Wf, Wdf, unexcited=unexcited, rtol=rtol)
        names = spec.names
        th0 = np.zeros(len(names)) if theta0 is None else _align(theta0, names, "theta0")
        for what, lim in (("amplitude", g.amplitude), ("slew", g.slew)):
            if lim is not None and len(lim) not in (1, model.nu):
                raise ValueError(f"guards.{what}: expected 1 or {model.nu} limits, got {len(lim)}")
        if g.tolerance is not None and len(g.tolerance) not in (1, model.ny):
            raise ValueError(
                f"guards.tolerance: expected 1 or {model.ny} values, got {len(g.tolerance)}"
            )
        state = _State(
            markov=np.array(model.markov), start=model.start, n=model.n, fs=rate,
            weights={"We": np.array(learner.We), "Wf": np.array(learner.Wf),
                     "Wdf": np.array(learner.Wdf)},
            unexcited=unexcited, rtol=float(rtol), spec=spec, preset=preset, guards=g,
            theta0=np.array(th0, dtype=np.float64), created=_now(),
            units=dict(units or {}), frf=_frf(frf),
        )  # fmt: skip
        with file_lock(p, 10.0):
            if p.exists() and not overwrite:
                raise FileExistsError(f"{p}: exists (pass overwrite=True to replace it)")
            digest = write_store(p, *_dump(state))
        c = cls(p, state, digest, 30.0)
        c._learner = learner
        return c

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, lock_timeout: float = 30.0) -> Campaign:
        """Open the campaign in ``path`` (any schema this version reads).

        ``lock_timeout`` (s) is how long :meth:`learn` and :meth:`rollback` wait for another
        process's lock before raising ``TimeoutError``.

        Raises
        ------
        CampaignFileError
            The file is missing, truncated, altered (checksum), or not a campaign.
        """
        p = Path(path)
        state, digest = _load(p)
        return cls(p, state, digest, float(lock_timeout))

    # -- properties ----------------------------------------------------------------------
    @property
    def path(self) -> Path:
        """The campaign file."""
        return self._path

    @property
    def names(self) -> tuple[str, ...]:
        """θ's names (the basis columns)."""
        return self._s.spec.names

    @property
    def theta(self) -> Theta:
        """θ for the next trial."""
        return Theta(self._thetas()[-1], self.names)

    @property
    def history(self) -> tuple[Decision, ...]:
        """Every decision, in order."""
        return tuple(self._s.history)

    @property
    def guards(self) -> Guards:
        """The guard settings."""
        return self._s.guards

    @property
    def spec(self) -> BasisSpec:
        """The basis definition."""
        return self._s.spec

    @property
    def preset(self) -> str | None:
        """The wire-bonder preset's name, when the basis is one."""
        return self._s.preset

    @property
    def fs(self) -> float:
        """The sample rate of every trial (Hz)."""
        return self._s.fs

    @property
    def n(self) -> int:
        """Samples per trial."""
        return self._s.n

    @property
    def step(self) -> float:
        """The current step factor."""
        return self._s.step

    @property
    def frozen(self) -> bool:
        """True while learning is frozen (until a trial on a new task)."""
        return self._s.frozen

    @property
    def best(self) -> int | None:
        """Index in :attr:`history` of the best trial on the current task (None: none yet)."""
        return self._s.best

    @property
    def model(self) -> BlockToeplitz:
        """The model J."""
        return self.learner.J

    @property
    def frf(self) -> tuple[NDArray[np.float64], NDArray[np.complex128]] | None:
        """The measured FRF ``(freqs, H)`` the model came from, when the campaign keeps one."""
        return self._s.frf

    @property
    def learner(self) -> BasisILC:
        """The :class:`BasisILC` of the campaign's model and weights."""
        if self._learner is None:
            s = self._s
            J = BlockToeplitz(s.markov, s.n, s.start)
            w = s.weights
            self._learner = BasisILC(
                J, w["We"], w["Wf"], w["Wdf"], unexcited=s.unexcited,  # type: ignore[arg-type]
                rtol=s.rtol,
            )  # fmt: skip
        return self._learner

    def _thetas(self) -> list[NDArray[np.float64]]:
        s = self._s
        return [s.theta0] + [np.array(d.theta_after) for d in s.history]

    # -- bases and feedforward -----------------------------------------------------------
    def basis(self, reference: Reference) -> Basis:
        """Ψ evaluated on ``reference`` (checked against the campaign's n and fs)."""
        if not isinstance(reference, Reference):
            raise TypeError(
                f"reference: expected a milc.reference.Reference, got {type(reference).__name__}"
            )
        if reference.n != self._s.n:
            raise ValueError(f"reference: expected {self._s.n} samples, got {reference.n}")
        if reference.fs != self._s.fs:
            raise ValueError(
                f"reference: sample rate {reference.fs:g} Hz differs from the campaign's "
                f"{self._s.fs:g} Hz"
            )
        key = _task_digest(reference)
        if self._basis_cache is not None and self._basis_cache[0] == key:
            return self._basis_cache[1]
        b = self._s.spec.evaluate(reference)
        self._basis_cache = (key, b)
        return b

    def feedforward(self, reference: Reference, theta: Any = None) -> NDArray[np.float64]:
        """The guarded feedforward ``f = Ψ(r)θ`` (II.9), shape (n, nu).

        Parameters
        ----------
        reference : milc.reference.Reference
            The next trial's setpoint.
        theta : array, Theta or mapping, optional
            Default: the campaign's current θ.

        Returns
        -------
        ndarray (n, nu)

        Raises
        ------
        GuardError
            ``f`` is non-finite or beyond an amplitude or slew limit (naming the channel and
            the first sample).

        Notes
        -----
        After a refused decision θ is unchanged, so this is the feedforward of the previous
        trial: the machine may keep running it (the refused step's feedforward never
        exists).
        """
        psi = self.basis(reference)
        th = self.theta if theta is None else theta
        f = psi.feedforward(th)
        why = self._s.guards.check(f, self._s.fs, self._s.spec.rows)
        if why is not None:
            raise GuardError(f"feedforward refused: {why}")
        return f

    # -- learning ------------------------------------------------------------------------
    def _sync(self) -> None:
        """Reload the file when another process changed it (call with the lock held)."""
        state, digest = _load(self._path)
        if digest != self._digest:
            keep = self._learner
            same_model = keep is not None and (
                np.array_equal(state.markov, self._s.markov)
                and state.weights.keys() == self._s.weights.keys()
                and all(np.array_equal(state.weights[k], self._s.weights[k]) for k in state.weights)
            )
            self._s, self._digest = state, digest
            self._learner = keep if same_model else None

    def _save(self, state: _State) -> None:
        remove_stale_temporaries(self._path)
        self._digest = write_store(self._path, *_dump(state))
        self._s = state

    def _norm(self, e: NDArray[np.float64]) -> float:
        w = self._s.weights["We"]
        return float(np.sqrt(np.mean(np.sum(np.broadcast_to(w, e.shape) * e**2, axis=1))))

    def learn(
        self,
        trial: Any,
        reference: Reference | None = None,
        *,
        next_reference: Reference | None = None,
    ) -> Decision:
        """Learn from one measured trial, run with the current θ; record and save.

        Parameters
        ----------
        trial : array (n, ny) or an object with ``.e``
            The trial's error ``e = r − y`` (or an object with ``.e`` and, when
            ``reference`` is None, ``.reference`` or the sampled setpoint ``.r`` and
            ``.fs``: a :class:`milc.io.TrialLog` or a wire-bonder ``Trial``).
        reference : milc.reference.Reference, optional
            The trial's setpoint (default: from ``trial``).
        next_reference : milc.reference.Reference, optional
            The next trial's setpoint, on which the new feedforward is checked against the
            limits (default: the trial's).

        Returns
        -------
        Decision
            Also appended to :attr:`history`; the file is saved (under the lock).

        Raises
        ------
        ValueError, TypeError
            Bad input (wrong shapes, sample rate or type): nothing is recorded.
        TimeoutError
            Another process held the campaign's lock for longer than ``lock_timeout``.

        Notes
        -----
        The policy, in order: a non-finite error, or an applied feedforward ``trial.f``
        that is not the campaign's Ψθ (``guards.applied``), refuses; on a new task frozen learning
        resumes and the best trial is forgotten; a measured ``‖e‖_We`` beyond
        ``guards.growth`` times the best rolls θ back to the best trial's and multiplies the
        step factor by ``guards.shrink``; within ``guards.tolerance``, or after
        ``guards.patience`` trials without progress, learning freezes; otherwise the step
        θ + s·(θ_ILC − θ) (II.13–II.14) is taken unless the model predicts growth
        (``guards.predicted_growth``) or its feedforward on ``next_reference`` breaks a
        limit, which refuse it.
        """
        e, ref = self._trial(trial, reference)
        nxt = ref if next_reference is None else next_reference
        psi = self.basis(ref)
        psi_next = self.basis(nxt) if nxt is not ref else psi
        f_applied = getattr(trial, "f", None)
        with file_lock(self._path, self._lock_timeout):
            self._sync()
            work = replace(self._s, history=list(self._s.history))
            d = self._decide(work, e, f_applied, ref, psi, psi_next)
            work.history.append(d)
            self._save(work)  # the object's state advances only once the file has
        return d

    def _trial(self, trial: Any, reference: Reference | None) -> tuple[Any, Reference]:
        e_raw = getattr(trial, "e", trial)
        e = as_float_array("e", e_raw)
        ny = self.learner.J.ny
        if e.ndim == 1 and ny == 1:
            e = e.reshape(-1, 1)
        if e.shape != (self._s.n, ny):
            raise ValueError(f"e: expected shape ({self._s.n}, {ny}), got {e.shape}")
        if reference is None:
            reference = getattr(trial, "reference", None)
        if reference is None and hasattr(trial, "r") and hasattr(trial, "fs"):
            reference = Reference.from_samples(trial.r, trial.fs)
        if reference is None:
            raise ValueError("reference: required (the trial carries none)")
        return e, reference

    def _decide(
        self,
        s: _State,
        e: NDArray[np.float64],
        f_applied: Any,
        ref: Reference,
        psi: Basis,
        psi_next: Basis,
    ) -> Decision:
        """The decision on one trial; updates the policy state of ``s`` (a working copy)."""
        g = s.guards
        k = len(s.history)
        theta = np.array(s.history[-1].theta_after) if s.history else s.theta0
        base: dict[str, Any] = {"trial": k, "theta_before": _tuple(theta), "time": _now()}
        bad = np.argwhere(~np.isfinite(e))
        if bad.size:
            t, ch = (int(v) for v in bad[0])
            why = f"finite: e channel {ch}, sample {t} is {e[t, ch]}: the trial is not used"
            return Decision(action="refuse", reasons=(why,), theta_after=_tuple(theta),
                            step=s.step, **base)  # fmt: skip
        if f_applied is not None and g.applied is not None:
            stale = _applied_mismatch(psi.feedforward(theta), f_applied, g.applied, s.spec.rows)
            if stale is not None:
                return Decision(action="refuse", reasons=(stale,), theta_after=_tuple(theta),
                                step=s.step, **base)  # fmt: skip
        task = _task_digest(ref)
        base["task"] = task
        max_error = _tuple(np.max(np.abs(e), axis=0))
        norm = self._norm(e)
        stats: dict[str, Any] = {
            "max_error": max_error,
            "rms_error": _tuple(np.sqrt(np.mean(e**2, axis=0))),
            "error_norm": norm,
        }
        reasons: list[str] = []
        if task != s.task:
            if s.task is not None:
                reasons.append("new task" + (": learning resumes" if s.frozen else ""))
            s.task, s.frozen, s.best, s.stall = task, False, None, 0
        best_norm = None if s.best is None else s.history[s.best].error_norm
        action: Action
        predicted = None
        if best_norm is not None and g.growth is not None and norm > g.growth * best_norm:
            assert s.best is not None
            new = np.array(s.history[s.best].theta_before)
            old_step, s.step = s.step, max(s.step * g.shrink, g.min_step)
            reasons.append(
                f"growth: ‖e‖_We = {norm:.4g} > {g.growth:g} × best {best_norm:.4g} (trial "
                f"{s.best}): θ rolled back to trial {s.best}'s, step {old_step:g} → {s.step:g}"
            )
            action = "rollback"
        else:
            improved = best_norm is None or norm < best_norm * (1 - g.min_improvement)
            if best_norm is None or norm < best_norm:
                s.best = k
            # only a trial run with a freshly learnt θ can show progress or the lack of it
            learnt = bool(s.history) and s.history[-1].action == "learn"
            s.stall = 0 if improved else s.stall + int(learnt)
            tol = g.tolerance
            within = tol is not None and all(
                m <= t for m, t in zip(max_error, np.broadcast_to(tol, (e.shape[1],)), strict=True)
            )
            if s.frozen or within or (g.patience is not None and s.stall >= g.patience):
                if within and not s.frozen:
                    reasons.append(f"tolerance: every axis's max |e| is within {list(tol or ())}")
                elif not s.frozen:
                    reasons.append(
                        f"patience: {s.stall} trials without a {g.min_improvement:.0%} "
                        "improvement of ‖e‖_We"
                    )
                else:
                    reasons.append("frozen: learning resumes on a new task")
                s.frozen = True
                new, action = theta, "freeze"
            else:
                full = np.asarray(self.learner.update(theta, e, psi), dtype=np.float64)
                new = full if s.step == 1.0 else theta + s.step * (full - theta)
                action = "learn"
                if not np.all(np.isfinite(new)):
                    reasons.append("finite: the learnt θ is not finite")
                    action = "refuse"
                elif g.predicted_growth is not None:
                    e_pred = e - self.learner.J.apply(psi.feedforward(new - theta))
                    predicted = self._norm(e_pred)
                    if predicted > g.predicted_growth * norm:
                        reasons.append(
                            f"predicted growth: the model forecasts ‖e‖_We = {predicted:.4g} > "
                            f"{g.predicted_growth:g} × measured {norm:.4g}"
                        )
                        action = "refuse"
                if action == "learn":
                    reasons.append(
                        f"step {s.step:g}"
                        + ("" if predicted is None else f", forecast ‖e‖_We = {predicted:.4g}")
                    )
        if action != "refuse":
            limit = g.check(psi_next.feedforward(new), s.fs, s.spec.rows)
            if limit is not None:
                reasons = [x for x in reasons if not x.startswith("step ")] + [limit]
                action = "refuse"
        if action == "refuse":
            new = theta
        return Decision(action=action, reasons=tuple(reasons), theta_after=_tuple(new),
                        predicted_norm=predicted, step=s.step, **stats, **base)  # fmt: skip

    def rollback(self, k: int | None = None) -> Decision:
        """Restore the θ that trial ``k`` of :attr:`history` ran with (default: the best
        trial's on the current task, else θ_0); recorded as a ``"restore"`` decision.

        Raises
        ------
        ValueError
            ``k`` out of range, or no best trial and ``k`` None.
        """
        with file_lock(self._path, self._lock_timeout):
            self._sync()
            s = replace(self._s, history=list(self._s.history))
            if k is None:
                k = s.best if s.best is not None else -1
            if isinstance(k, bool) or not isinstance(k, numbers.Integral):
                raise TypeError(f"k: expected an integer, got {type(k).__name__}")
            if not -1 <= k < len(s.history):
                raise ValueError(f"k: expected a trial in [0, {len(s.history) - 1}], got {k}")
            target = s.theta0 if k == -1 else np.array(s.history[int(k)].theta_before)
            theta = np.array(s.history[-1].theta_after) if s.history else s.theta0
            where = "θ_0" if k == -1 else f"trial {k}'s θ"
            d = Decision(
                trial=len(s.history), action="restore", reasons=(f"rollback: {where} restored",),
                theta_before=_tuple(theta), theta_after=_tuple(target), step=s.step,
                time=_now(), task=s.task or "",
            )  # fmt: skip
            s.history.append(d)
            s.frozen = False
            s.stall = 0
            self._save(s)
        return d

    def with_guards(self, guards: Guards) -> None:
        """Change the guard settings (saved under the lock)."""
        if not isinstance(guards, Guards):
            raise TypeError(f"guards: expected a milc.Guards, got {type(guards).__name__}")
        with file_lock(self._path, self._lock_timeout):
            self._sync()
            self._save(replace(self._s, guards=guards))

    def summary(self) -> str:
        """A text table of the decisions: trial, action, max ``|e|`` per axis, ‖e‖_We, reasons."""
        lines = [f"campaign {self._path} ({len(self._s.history)} decisions, "
                 f"basis {self._s.preset or 'custom'}, step {self._s.step:g}"
                 + (", frozen" if self._s.frozen else "") + ")"]  # fmt: skip
        lines.append(f"{'k':>3} {'action':8} {'max |e| per axis':>30} {'‖e‖_We':>10}  why")
        for d in self._s.history:
            mx = " ".join(f"{v:.3g}" for v in d.max_error) or "-"
            nm = "-" if d.error_norm is None else f"{d.error_norm:.4g}"
            lines.append(f"{d.trial:>3} {d.action:8} {mx:>30} {nm:>10}  {'; '.join(d.reasons)}")
        lines.append("theta: " + ", ".join(f"{k}={v:.6g}" for k, v in self.theta.as_dict().items()))
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"Campaign({str(self._path)!r}, trials={len(self._s.history)}, "
                f"ntheta={len(self.names)})")  # fmt: skip


def _applied_mismatch(
    issued: NDArray[np.float64], applied: Any, rtol: float, rows: Sequence[str]
) -> str | None:
    """Why the feedforward a trial applied is not the one the campaign issued, or None."""
    f = as_float_array("trial.f", applied)
    if f.shape != issued.shape:
        return f"applied: the trial's f has shape {f.shape}, the campaign's Ψθ {issued.shape}"
    diff = np.abs(f - issued)
    scale = np.maximum(np.max(np.abs(f), axis=0), np.max(np.abs(issued), axis=0))
    over = diff > rtol * scale
    over |= ~np.isfinite(diff)
    if not over.any():
        return None
    t, ch = (int(v) for v in np.argwhere(over)[0])
    return (
        f"applied: the trial's f channel {ch} ({rows[ch]}) differs from the campaign's Ψθ at "
        f"sample {t} ({f[t, ch]:.6g} against {issued[t, ch]:.6g}): the trial did not run with "
        "the campaign's θ, so it is not used"
    )


def _frf(frf: Any) -> tuple[NDArray[np.float64], NDArray[np.complex128]] | None:
    if frf is None:
        return None
    freqs, H = frf
    f = np.array(as_float_array("frf freqs", freqs), dtype=np.float64)
    h = np.array(H, dtype=np.complex128)
    if f.ndim != 1 or h.ndim != 3 or h.shape[2] != f.shape[0]:
        raise ValueError(f"frf: expected freqs (F,) and H (ny, nu, F), got {f.shape}, {h.shape}")
    return f, h


def _align(theta: Any, names: Sequence[str], what: str) -> NDArray[np.float64]:
    from ._theta import align

    return np.array(align(theta, names, what)[0], dtype=np.float64)


def _dump(s: _State) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    thetas = np.array([s.theta0] + [d.theta_after for d in s.history], dtype=np.float64)
    manifest = {
        "format": FORMAT,
        "schema": SCHEMA,
        "milc_version": __version__,
        "created": s.created,
        "model": {"kind": "markov" if s.frf is None else "frf", "n": s.n, "start": s.start,
                  "fs": s.fs},
        "learner": {"unexcited": s.unexcited, "rtol": s.rtol},
        "basis": {"preset": s.preset, "spec": s.spec.to_dict()},
        "names": list(s.spec.names),
        "units": s.units,
        "guards": s.guards.to_dict(),
        "policy": {"step": s.step, "frozen": s.frozen, "task": s.task, "best": s.best,
                   "stall": s.stall},
        "history": [d.to_dict() for d in s.history],
    }  # fmt: skip
    arrays: dict[str, NDArray[Any]] = {"markov": s.markov, "theta": thetas, **s.weights}
    if s.frf is not None:
        arrays["frf_freqs"], arrays["frf_H"] = s.frf
    return manifest, arrays


def _load(p: Path) -> tuple[_State, str]:
    try:
        m, arrays = read_store(p)
    except StoreError as exc:
        raise CampaignFileError(str(exc)) from None
    if m.get("format") != FORMAT:
        raise CampaignFileError(f"{p}: not a milc campaign (format {m.get('format')!r})")
    digest = str(m["sha256"]) if "sha256" in m else ""
    schema = m.get("schema")
    if not isinstance(schema, int) or not 1 <= schema <= SCHEMA:
        raise CampaignFileError(
            f"{p}: schema {schema!r} is not one this milc ({__version__}) reads (1 to {SCHEMA}); "
            "a newer milc wrote it"
        )
    while m["schema"] < SCHEMA:
        m = MIGRATIONS[m["schema"]](m)
    try:
        mod, pol = m["model"], m["policy"]
        state = _State(
            markov=np.asarray(arrays["markov"], dtype=np.float64), start=int(mod["start"]),
            n=int(mod["n"]), fs=float(mod["fs"]),
            weights={k: np.asarray(arrays[k], dtype=np.float64) for k in ("We", "Wf", "Wdf")},
            unexcited=str(m["learner"]["unexcited"]), rtol=float(m["learner"]["rtol"]),
            spec=BasisSpec.from_dict(m["basis"]["spec"]), preset=m["basis"].get("preset"),
            guards=Guards.from_dict(m["guards"]),
            theta0=np.asarray(arrays["theta"][0], dtype=np.float64),
            history=[Decision.from_dict(h) for h in m["history"]],
            step=float(pol["step"]), frozen=bool(pol["frozen"]), task=pol["task"],
            best=pol["best"], stall=int(pol["stall"]), created=str(m.get("created", "")),
            units=dict(m.get("units", {})),
            frf=(arrays["frf_freqs"], arrays["frf_H"]) if mod["kind"] == "frf" else None,
        )  # fmt: skip
        thetas = arrays["theta"]
        if thetas.shape != (len(state.history) + 1, state.spec.ntheta):
            raise ValueError(f"theta has shape {thetas.shape}")
        for j, d in enumerate(state.history):
            if not np.array_equal(np.asarray(d.theta_after), thetas[j + 1]):
                raise ValueError(f"theta row {j + 1} differs from decision {j}")
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise CampaignFileError(
            f"{p}: inconsistent campaign ({type(exc).__name__}: {exc})"
        ) from None
    return state, digest
