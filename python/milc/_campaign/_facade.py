"""``milc.Campaign``: a learning campaign in one file — opens, learns, rolls back and issues
feedforward files, each change saved atomically under the campaign's lock."""

from __future__ import annotations

import datetime
import hashlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _fleet
from .._basis import Basis
from .._builder import BasisSpec
from .._fleet import FleetPrior
from .._ilc import BasisILC
from .._operators import BlockToeplitz
from .._store import (
    commit_atomic,
    discard,
    file_lock,
    prepare_atomic,
    remove_stale_temporaries,
    target,
    write_store,
)
from .._theta import Theta, basis_digest
from .._validate import as_float_array, as_int, as_positive, as_real
from ..reference import Reference
from ._config import CampaignConfig, basis_spec_from
from ._format import dump, load
from ._guards import GuardError, Guards
from ._policy import Observation, configure, decide, restore, task_digest
from ._state import Decision, Issued, State

__all__ = ["Campaign", "check_out"]


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def check_out(
    out: str | os.PathLike[str], protect: Sequence[str | os.PathLike[str] | None]
) -> Path:
    """The file a feedforward written to ``out`` replaces (links resolved), after the checks:
    a regular file or none yet, in a folder that exists, and none of the files in
    ``protect`` (the campaign file, the trial log being learnt): ValueError naming it
    otherwise."""
    p = target(out)
    for q in protect:
        if q is not None and os.path.realpath(q) in (str(p), str(p) + ".lock"):
            raise ValueError(
                f"out {out}: that is {q}, which the campaign reads; choose another file"
            )
    if not p.parent.is_dir():
        raise ValueError(f"out {out}: the folder {p.parent} does not exist")
    return p


class Campaign:
    """A learning campaign: model J, weights, basis, θ and its history, guards — one file.

    Use :meth:`create` to start one and :meth:`open` to continue it (also from another
    process, after a restart). Each :meth:`learn` takes a measured trial, decides (learn,
    freeze, roll back or refuse, see :class:`Guards` and :func:`milc.campaign_decide`),
    records the decision and its reasons, and saves the file atomically under an exclusive
    lock; with ``out`` it also writes the next trial's feedforward, committed together with
    the decision. :meth:`feedforward` gives the guarded ``f = Ψ(r)θ`` (II.9). The
    constructor is internal: :meth:`create` and :meth:`open` give campaigns.

    Parameters
    ----------
    path : pathlib.Path
        The campaign file.
    state : State
        The campaign's state as read or created.
    digest : str
        The SHA-256 of the file the state came from.
    lock_timeout : float
        Seconds to wait for another process's lock.

    Notes
    -----
    File format: a zip archive holding ``manifest.json`` and ``.npy`` arrays
    (``markov``: the Markov parameters (ny, nu, L) of J, IV.1–IV.2; ``We``, ``Wf``,
    ``Wdf``: the weights of II.4; ``theta``: θ_0 then the θ after each decision, one row
    each; ``frf_freqs``, ``frf_H``: the FRF the model came from, when given;
    ``previous_e``: the last trial's error, for the model guard; ``issued``: the feedforward
    last written; ``next_reference``: the setpoint samples it is for). The manifest holds
    ``format`` (``"milc-campaign"``), ``schema`` (the format's version: a file of an earlier
    one is migrated when opened), the model's ``n``, ``start``, ``fs``, the
    basis (its :class:`BasisSpec` as plain data and the preset's name), θ's names, the
    units, the guards, the policy state (:class:`milc.campaign_decide`), the issued
    feedforward's record, every decision (:class:`Decision`) and the SHA-256 of each array
    and of itself. Why this format: it needs nothing beyond the standard library and NumPy to
    write and read (``unzip`` and any JSON and ``.npy`` reader open it without milc), it is
    one file that renames atomically, and the checksums catch truncation and bit flips; on
    opening every field is checked too. Older schemas are migrated on reading; schema 1 had
    no guards, schema 2 numbered decisions only.

    Examples
    --------
    A campaign on a first-order lag, learning a mass and a damping term:

    >>> import numpy as np, milc, tempfile, os
    >>> r = milc.reference.point_to_point(0.01, 0.05, 0.01, 100, 1000.0)
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), 100)
    >>> basis = {"columns": {"m": {"x": "acc_x"}, "kv": {"x": "vel_x"}}}
    >>> path = os.path.join(tempfile.mkdtemp(), "stage.milc")
    >>> c = milc.Campaign.create(path, J, basis, fs=1000.0, We=1.0, Wf=1e-12)
    >>> e = J.apply(milc.BasisSpec.from_dict(basis).evaluate(r).feedforward([2.0, 0.1]))
    >>> d = c.learn(e, reference=r)  # the error with f = 0
    >>> d.action, np.round(milc.Campaign.open(path).theta.values, 6)
    ('learn', array([2. , 0.1]))
    """

    def __init__(self, path: Path, state: State, digest: str, lock_timeout: float):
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
        rtol: float | None = None,
        units: Mapping[str, Any] | None = None,
        frf: tuple[ArrayLike, ArrayLike] | None = None,
        prior: FleetPrior | None = None,
        prior_weight: float = 1.0,
        factors: Theta | Mapping[str, float] | None = None,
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
            The basis Ψ (II.8): a preset name, a :class:`BasisSpec` or the plain data
            :meth:`BasisSpec.from_dict` reads; every term is parsed here.
        fs : float
            The sample rate in Hz every trial must have.
        We, Wf, Wdf, guards, theta0, unexcited, rtol, units
            The settings of :class:`CampaignConfig`.
        frf : (freqs, H), optional
            The measured FRF the model came from (freqs in Hz, complex H (ny, nu, F)), kept
            in the file beside the Markov parameters.
        prior : FleetPrior, optional
            What sibling machines learnt (:class:`milc.FleetPrior`, of the same basis: its
            spec hash is checked): every update is prior-weighted (see :class:`BasisILC`)
            and the first trial runs the prior's mean unless ``theta0`` is given. Kept in
            the file.
        prior_weight : float
            The weight of the prior's term (finite, >= 0).
        factors : Theta or mapping, optional
            The machine's commissioning factors (e.g. each axis' motor constant measured at
            end of line, K̂/K_nominal), when the fleet's θ are in common units: ``factors ⊙
            θ`` is this machine's θ in the fleet's units (:attr:`fleet_theta`), and it
            learns with ``prior.scaled(1 / factors)`` (:meth:`FleetPrior.scaled`), from
            that prior's mean. Keys are θ names or the basis' input rows: a column whose
            terms all drive one row takes that row's factor unless named itself; a column
            on several rows must be named. Every factor finite and > 0. Kept in the file.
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

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c
        Campaign('...a.milc', decisions=0, ntheta=1)
        """
        p = Path(path)
        if not isinstance(model, BlockToeplitz):
            raise TypeError(f"model: expected a milc.BlockToeplitz, got {type(model).__name__}")
        cfg = CampaignConfig(We=We, Wf=Wf, Wdf=Wdf, guards=guards, theta0=theta0,  # type: ignore[arg-type]
                             unexcited=unexcited, rtol=rtol, units=units or {})  # fmt: skip
        spec, preset = basis_spec_from(basis)
        spec.check()
        rate = as_positive("fs", fs)
        if prior is not None:
            if not isinstance(prior, FleetPrior):
                raise TypeError(f"prior: expected a milc.FleetPrior, got {type(prior).__name__}")
            prior.check_spec_hash(basis_digest(spec))
        scale = _factors(factors, spec)
        mine = (prior if prior is None or scale is None
                else prior.scaled(Theta(1.0 / scale, spec.names)))  # fmt: skip
        learner = _learner(model, cfg.We, cfg.Wf, cfg.Wdf, cfg.unexcited, cfg.rtol,
                           mine, prior_weight)  # fmt: skip
        if len(spec.rows) != model.nu:
            raise ValueError(
                f"basis: {len(spec.rows)} rows {list(spec.rows)} for a model of {model.nu} inputs"
            )
        names = spec.names
        start = cfg.theta0 if cfg.theta0 is not None or mine is None else mine.mean
        th0 = (np.zeros(len(names)) if start is None
               else _align(start, names, "theta0"))  # fmt: skip
        g = cfg.guards
        for what, lim in (("amplitude", g.amplitude), ("slew", g.slew)):
            if lim is not None and len(lim) not in (1, model.nu):
                raise ValueError(f"guards.{what}: expected 1 or {model.nu} limits, got {len(lim)}")
        if g.tolerance is not None and len(g.tolerance) not in (1, model.ny):
            raise ValueError(
                f"guards.tolerance: expected 1 or {model.ny} values, got {len(g.tolerance)}"
            )
        state = State(
            markov=np.array(model.markov), start=model.start, n=model.n, fs=rate,
            weights={"We": np.array(learner.We), "Wf": np.array(learner.Wf),
                     "Wdf": np.array(learner.Wdf)},
            unexcited=cfg.unexcited, rtol=cfg.rtol, spec=spec, preset=preset, guards=g,
            theta0=np.array(th0, dtype=np.float64), created=_now(), units=dict(cfg.units),
            channels=spec.channels, frf=_frf(frf), prior=prior,
            prior_weight=learner.prior_weight, factors=scale,
        )  # fmt: skip
        with file_lock(p, 10.0):
            if p.exists() and not overwrite:
                raise FileExistsError(f"{p}: exists (pass overwrite=True to replace it)")
            digest = write_store(p, *dump(state))
        c = cls(p, state, digest, 30.0)
        c._learner = learner
        return c

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, lock_timeout: float = 30.0) -> Campaign:
        """Open the campaign in ``path`` (any schema this version reads).

        Parameters
        ----------
        path : str or path
            The campaign file.
        lock_timeout : float
            How long (s, finite, >= 0) :meth:`learn`, :meth:`rollback` and :meth:`set` wait
            for another process's lock before raising ``TimeoutError``.

        Returns
        -------
        Campaign

        Raises
        ------
        CampaignFileError
            The file is missing, truncated, altered (checksum), inconsistent, or not a
            campaign.
        ValueError
            ``lock_timeout`` not a finite number >= 0.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> milc.Campaign.open(c.path).names
        ('m',)
        """
        wait = as_real("lock_timeout", lock_timeout)
        if wait < 0:
            raise ValueError(f"lock_timeout: expected seconds >= 0, got {lock_timeout!r}")
        p = Path(path)
        state, digest = load(p)
        return cls(p, state, digest, wait)

    # -- properties ----------------------------------------------------------------------
    @property
    def path(self) -> Path:
        """The campaign file.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.path.name
        'a.milc'
        """
        return self._path

    @property
    def theta_path(self) -> Path:
        """The θ file beside the campaign file (``machine.milc`` → ``machine.theta.json``):
        the θ to apply, with the basis' :func:`milc.spec_hash`, rewritten after every decision
        that changes it (an accepted trial, a rollback) for a controller that runs the code
        :func:`milc.export` generated (:meth:`milc.Theta.to_json`).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.theta_path.name
        'a.theta.json'
        """
        return self._path.with_name(self._path.stem + ".theta.json")

    def write_theta(self, path: str | os.PathLike[str] | None = None) -> Path:
        """Write the current θ as a θ file (:meth:`milc.Theta.to_json`, atomically).

        Parameters
        ----------
        path : str or path, optional
            The file (default :attr:`theta_path`).

        Returns
        -------
        pathlib.Path
            The file written.

        Raises
        ------
        OSError
            The file cannot be written.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> milc.Theta.from_json(c.write_theta(), c.spec)
        Theta({'m': 0})
        """
        p = self.theta_path if path is None else Path(path)
        self.theta.to_json(p, self.spec)
        return p

    def _theta_after(self, state: State) -> None:
        """Rewrite :attr:`theta_path` after ``state`` is saved (its θ is then the one to
        apply); a failure says the decision stands and how to write the file again."""
        try:
            Theta(state.theta, state.spec.names).to_json(self.theta_path, state.spec)
        except (OSError, ValueError) as exc:  # ValueError: the path is not a regular file
            raise OSError(
                f"the decision is saved, but the θ file {self.theta_path} was not written "
                f"({exc}); `milc campaign export {self._path} --out DIR` writes θ again"
            ) from exc

    @property
    def names(self) -> tuple[str, ...]:
        """θ's names (the basis columns).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.names
        ('m',)
        """
        return self._s.spec.names

    @property
    def theta(self) -> Theta:
        """θ for the next trial.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> r = milc.reference.point_to_point(0.01, 0.01, 0.002, 20, 1e3, names=["x"])
        >>> d = c.learn(J.apply(c.basis(r).feedforward([2.0])), reference=r)
        >>> c.theta.names, round(c.theta["m"], 6)
        (('m',), 2.0)
        """
        return Theta(self._s.theta, self.names)

    @property
    def history(self) -> tuple[Decision, ...]:
        """Every decision, in order.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> r = milc.reference.point_to_point(0.01, 0.01, 0.002, 20, 1e3, names=["x"])
        >>> d = c.learn(J.apply(c.basis(r).feedforward([2.0])), reference=r)
        >>> [d.action for d in c.history]
        ['learn']
        """
        return self._s.history

    @property
    def guards(self) -> Guards:
        """The guard settings.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.guards.growth
        2.0
        """
        return self._s.guards

    @property
    def spec(self) -> BasisSpec:
        """The basis definition.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.spec.names, c.spec.rows
        (('m',), ('x',))
        """
        return self._s.spec

    @property
    def preset(self) -> str | None:
        """The basis preset's name, when the basis is one (None for a custom basis).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.preset is None
        True
        """
        return self._s.preset

    @property
    def fs(self) -> float:
        """The sample rate of every trial (Hz).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.fs
        1000.0
        """
        return self._s.fs

    @property
    def n(self) -> int:
        """Samples per trial.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.n
        20
        """
        return self._s.n

    @property
    def step(self) -> float:
        """The current step factor, in (0, 1] (:class:`Guards`' ``shrink`` lowers it).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.step
        1.0
        """
        return self._s.policy.step

    @property
    def prior(self) -> FleetPrior | None:
        """The fleet's prior, if any, in the fleet's units: with :attr:`factors` the
        campaign learns with ``prior.scaled(1 / factors)``, without with the prior itself."""
        return self._s.prior

    @property
    def factors(self) -> Theta | None:
        """The machine's commissioning factors (:meth:`create`), or None.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> path = os.path.join(tempfile.mkdtemp(), "a.milc")
        >>> c = milc.Campaign.create(path, J, basis, fs=1e3, factors={"x": 1.02})
        >>> c.factors.as_dict()
        {'m': 1.02}
        """
        f = self._s.factors
        return None if f is None else Theta(f, self.names)

    @property
    def fleet_theta(self) -> Theta:
        """θ for the next trial in the fleet's units: ``factors ⊙ θ`` (:attr:`theta`
        without factors); what :meth:`FleetPrior.from_campaigns` and ``milc fleet check``
        read.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> path = os.path.join(tempfile.mkdtemp(), "a.milc")
        >>> c = milc.Campaign.create(path, J, basis, fs=1e3, theta0=[2.0], factors={"m": 1.5})
        >>> c.fleet_theta.as_dict()
        {'m': 3.0}
        """
        f = self._s.factors
        th = self._s.theta
        return Theta(th if f is None else th * f, self.names)

    @property
    def frozen(self) -> bool:
        """True while learning is frozen (until a trial on a new task).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.frozen
        False
        """
        return self._s.policy.frozen

    @property
    def best(self) -> int | None:
        """The decision (index in :attr:`history`) of the best trial on the current task
        (None: none yet, or none since θ was restored).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.best is None
        True
        """
        return self._s.policy.best

    @property
    def units(self) -> dict[str, Any]:
        """The unit of each channel by name (see :class:`CampaignConfig`).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> path = os.path.join(tempfile.mkdtemp(), "a.milc")
        >>> milc.Campaign.create(path, J, basis, fs=1e3, units={"x": "m", "f": "N"}).units
        {'x': 'm', 'f': 'N'}
        """
        return dict(self._s.units)

    @property
    def channels(self) -> tuple[str, ...]:
        """The output channels' names (the basis', else the first trial's reference's; else
        ``y0, y1, …``).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.channels
        ('y0',)
        """
        ny = self._s.markov.shape[0]
        return self._s.channels or tuple(f"y{k}" for k in range(ny))

    @property
    def issued(self) -> Issued | None:
        """The feedforward last written with a decision (None: none since θ last changed).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.issued is None
        True
        """
        return self._s.issued

    @property
    def model(self) -> BlockToeplitz:
        """The model J.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.model.markov
        array([[[1. , 0.5]]])
        """
        return self.learner.J

    @property
    def frf(self) -> tuple[NDArray[np.float64], NDArray[np.complex128]] | None:
        """The measured FRF ``(freqs, H)`` the model came from, when the campaign keeps one.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.frf is None
        True
        """
        return self._s.frf

    @property
    def learner(self) -> BasisILC:
        """The :class:`BasisILC` of the campaign's model and weights.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.learner.unexcited
        'freeze'
        """
        if self._learner is None:
            s = self._s
            w = s.weights
            J = BlockToeplitz(s.markov, s.n, s.start)
            self._learner = _learner(J, w["We"], w["Wf"], w["Wdf"], s.unexcited, s.rtol,
                                     s.machine_prior, s.prior_weight)  # fmt: skip
        return self._learner

    @property
    def next_reference(self) -> Reference | None:
        """The setpoint of the next trial as the last :meth:`learn` was told (None before).

        It is recorded when :meth:`learn` writes a feedforward (``out``), for
        :meth:`rollback`'s ``out``.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.next_reference is None
        True
        """
        pos = self._s.next_pos
        if pos is None:
            return None
        return Reference.from_samples(pos, self._s.fs, names=list(self.channels))

    # -- bases and feedforward -----------------------------------------------------------
    def basis(self, reference: Reference) -> Basis:
        """Ψ evaluated on ``reference`` (II.8), checked against the campaign's n and fs.

        Parameters
        ----------
        reference : milc.reference.Reference
            A setpoint of :attr:`n` samples at :attr:`fs`.

        Returns
        -------
        milc.Basis
            Of shape (n, nu, nθ) (cached per task).

        Raises
        ------
        TypeError
            ``reference`` is not a :class:`milc.reference.Reference`.
        ValueError
            Another number of samples or sample rate.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> r = milc.reference.point_to_point(0.01, 0.01, 0.002, 20, 1e3, names=["x"])
        >>> c.basis(r)
        Basis(n=20, nu=1, ntheta=1, names=['m'])
        """
        if not isinstance(reference, Reference):
            raise TypeError(
                f"reference: expected a milc.reference.Reference, got {type(reference).__name__}"
            )
        if reference.n != self._s.n:
            raise ValueError(f"reference: expected {self._s.n} samples, got {reference.n}")
        if reference.fs != self._s.fs:
            raise ValueError(
                f"reference: sample rate {reference.fs!r} Hz differs from the campaign's "
                f"{self._s.fs!r} Hz (by {reference.fs / self._s.fs - 1:.3g} relative)"
            )
        key = task_digest(reference)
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

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> r = milc.reference.point_to_point(0.01, 0.01, 0.002, 20, 1e3, names=["x"])
        >>> c.feedforward(r, {"m": 2.0}).shape
        (20, 1)
        """
        psi = self.basis(reference)
        th = self.theta if theta is None else theta
        f = psi.feedforward(th)
        why = self._s.guards.check(f, self._s.fs, self._s.spec.rows)
        if why is not None:
            raise GuardError(f"feedforward refused: {why}")
        return f

    # -- the file ------------------------------------------------------------------------
    def _sync(self) -> None:
        """Reload the file when another process changed it, and finish a feedforward write
        a killed process left pending (call with the lock held)."""
        state, digest = load(self._path)
        if digest != self._digest:
            old = self._s
            same_model = (
                np.array_equal(state.markov, old.markov) and state.start == old.start
                and state.n == old.n and state.unexcited == old.unexcited
                and state.rtol == old.rtol and state.weights.keys() == old.weights.keys()
                and all(np.array_equal(state.weights[k], old.weights[k]) for k in state.weights)
            )  # fmt: skip
            if not same_model:
                self._learner = None
            if state.spec != old.spec or state.fs != old.fs or state.n != old.n:
                self._basis_cache = None
            self._s, self._digest = state, digest
        issued = self._s.issued
        if issued is not None and issued.pending:
            self._finish(self._s, issued)

    def _save(self, state: State) -> None:
        remove_stale_temporaries(self._path)
        self._digest = write_store(self._path, *dump(state))
        self._s = state

    def _finish(self, state: State, issued: Issued) -> None:
        """Complete a pending feedforward write: the file holds the issued f (rewritten when
        it does not), then the record is no longer pending."""
        from ..io import encode_feedforward

        try:
            have = hashlib.sha256(Path(issued.out).read_bytes()).hexdigest()
        except OSError:
            have = ""
        sha = issued.sha256
        if have != sha:
            data = encode_feedforward(issued.out, issued.f, state.fs, state.spec.rows)
            commit_atomic(prepare_atomic(issued.out, data))
            sha = hashlib.sha256(data).hexdigest()
        self._save(replace(state, issued=replace(issued, sha256=sha, pending=False)))

    def _commit(
        self,
        state: State,
        out: str | os.PathLike[str] | None,
        reference: Reference | None,
        protect: Sequence[str | os.PathLike[str] | None] = (),
        keep_reference: bool = False,
    ) -> State:
        """Save ``state`` (its last decision new); with ``out`` and a decision that is not a
        refusal, the feedforward ``Ψ(reference)θ`` is written to ``out`` and committed with
        it: the file is prepared first (a full disk or a read-only folder changes nothing),
        then the state is saved with the write pending, the file renamed into place, and the
        record completed. A process killed in between leaves a pending record that the next
        :meth:`learn`, :meth:`rollback` or :meth:`set` completes. The reference's samples are
        kept as :attr:`next_reference` unless ``keep_reference`` (it is that one already).
        A decision that is not a refusal rewrites the θ file (:attr:`theta_path`) last."""
        d = state.history[-1]
        if out is None or d.refused:
            self._save(state)
            if not d.refused:
                self._theta_after(state)
            return state
        from ..io import encode_feedforward

        assert reference is not None
        path = check_out(out, [self._path, *protect])
        f = self.basis(reference).feedforward(np.array(d.theta_after))
        why = state.guards.check(f, state.fs, state.spec.rows)
        if why is not None:  # decide checked this feedforward; a rollback is checked here
            raise GuardError(f"feedforward refused: {why} (nothing written to {out})")
        data = encode_feedforward(path, f, state.fs, state.spec.rows)
        prepared = prepare_atomic(path, data)
        try:
            issued = Issued(f=f, decision=d.decision, task=task_digest(reference), out=str(path),
                            sha256=hashlib.sha256(data).hexdigest(), pending=True)  # fmt: skip
            history = (*state.history[:-1], replace(d, out=str(path)))
            pos = state.next_pos if keep_reference else np.array(reference.pos, dtype=np.float64)
            state = replace(state, history=history, issued=issued, next_pos=pos)
            self._save(state)
        except BaseException:
            discard(prepared)
            raise
        commit_atomic(prepared)
        state = replace(state, issued=replace(issued, pending=False))
        self._save(state)
        self._theta_after(state)
        return state

    # -- learning ------------------------------------------------------------------------
    def learn(
        self,
        trial: Any,
        reference: Reference | None = None,
        *,
        next_reference: Reference | None = None,
        out: str | os.PathLike[str] | None = None,
        number: int | None = None,
    ) -> Decision:
        """Learn from one measured trial, run with the current θ; record and save.

        Parameters
        ----------
        trial : array (n, ny) or an object with ``.e``
            The trial's error ``e = r − y`` (or an object with ``.e`` and, when
            ``reference`` is None, ``.reference`` or the sampled setpoint ``.r`` and
            ``.fs``: a :class:`milc.io.TrialLog` or a wire-bonder ``Trial``; its ``.f``, the
            feedforward it applied, is checked by ``guards.applied``).
        reference : milc.reference.Reference, optional
            The trial's setpoint (default: from ``trial``).
        next_reference : milc.reference.Reference, optional
            The next trial's setpoint, on which the new feedforward is checked against the
            limits and written (default: the trial's).
        out : str or path, optional
            Write the next feedforward ``Ψ(next_reference)θ`` there (``.csv``, ``.mat``,
            ``.npz``, :func:`milc.io.write_feedforward`), committed with the decision; nothing
            is written after a refusal. It may not be the campaign file or the trial's log; a
            symbolic link is written through.
        number : int, optional
            The machine's number of this trial (default: the last one's + 1, from 0).

        Returns
        -------
        Decision
            Also appended to :attr:`history`; the file is saved (under the lock).

        Raises
        ------
        ValueError, TypeError
            Bad input (wrong shapes, sample rate or type, an ``out`` that may not be
            written): nothing is recorded.
        OSError
            ``out`` cannot be written (a full disk, a read-only folder): nothing is recorded.
        TimeoutError
            Another process held the campaign's lock for longer than ``lock_timeout``.

        Notes
        -----
        The policy is :func:`milc.campaign_decide`'s.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> r = milc.reference.point_to_point(0.01, 0.01, 0.002, 20, 1e3, names=["x"])
        >>> d = c.learn(J.apply(c.basis(r).feedforward([2.0])), reference=r)
        >>> d.action, round(c.theta["m"], 6)
        ('learn', 2.0)
        """
        e, ref = self._trial(trial, reference)
        nxt = ref if next_reference is None else next_reference
        f_applied = getattr(trial, "f", None)
        f_res = getattr(trial, "f_resolution", None)
        if number is not None:
            number = as_int("number", number, 0)
        if out is not None:
            check_out(out, [self._path, getattr(trial, "source", None)])
        with file_lock(self._path, self._lock_timeout):
            self._sync()  # the state, basis and model this decision uses: the file's now
            e, _ = self._trial(trial, ref)
            psi = self.basis(ref)
            obs = Observation(
                e=e, reference=ref, psi=psi, psi_next=self.basis(nxt) if nxt is not ref else psi,
                f=None if f_applied is None else as_float_array("trial.f", f_applied),
                f_resolution=None if f_res is None else np.asarray(f_res, dtype=np.float64),
                trial=number, time=_now(),
            )  # fmt: skip
            d, state = decide(self._s, obs, self.learner)
            if self._s.channels is None and ref.names:
                state = replace(state, channels=tuple(ref.names))
            state = self._commit(state, out, nxt, [getattr(trial, "source", None)])
        return state.history[-1]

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

    def _target(self, s: State, k: int | None, trial: int | None) -> tuple[int, str]:
        """The decision whose θ a rollback restores (``-1``: θ_0) and its description."""
        if k is not None and trial is not None:
            raise TypeError("rollback: give k (a decision) or trial (a machine trial), not both")
        if trial is not None:
            t = as_int("trial", trial, 0)
            match = [d.decision for d in s.history if d.trial == t]
            if not match:
                have = [d.trial for d in s.history if d.trial is not None]
                raise ValueError(f"trial: no machine trial {t} in this campaign (trials: {have})")
            return match[0], f"the θ machine trial {t} ran with"
        if k is None:
            best = s.policy.best
            if best is None:
                return -1, "θ_0 (no best trial on the current task)"
            return best, f"the best trial's θ (trial {s.history[best].trial})"
        k = as_int("k", k, -1)
        if not -1 <= k < len(s.history):
            raise ValueError(f"k: expected a decision in [-1, {len(s.history) - 1}], got {k}")
        return k, "θ_0" if k == -1 else f"decision {k}'s θ"

    def rollback(
        self,
        k: int | None = None,
        *,
        trial: int | None = None,
        out: str | os.PathLike[str] | None = None,
        reference: Reference | None = None,
    ) -> Decision:
        """Restore an earlier θ, recorded as a ``"restore"`` decision; with ``out``, write its
        feedforward (committed with it, as in :meth:`learn`) — the machine must run it, or
        the next trial is refused by ``guards.applied``.

        What a rollback pins: θ is the restored one for the next trial; the best trial is
        forgotten, so the next trial (run with the restored θ) becomes the best that growth
        is measured against; frozen learning resumes; the step factor is kept (see
        :meth:`set`).

        Parameters
        ----------
        k : int, optional
            The decision (index in :attr:`history`) whose θ — the θ in force when it was
            taken, the θ its trial ran with — to restore; ``-1`` for θ_0.
        trial : int, optional
            Instead of ``k``: the machine trial whose θ to restore. With neither, the best
            trial's on the current task (θ_0 when there is none).
        out : str or path, optional
            Write the restored θ's feedforward there.
        reference : milc.reference.Reference, optional
            The setpoint for ``out`` (default: :attr:`next_reference`, the one the last
            :meth:`learn` wrote its feedforward for).

        Returns
        -------
        Decision

        Raises
        ------
        ValueError, TypeError
            ``k`` or ``trial`` out of range, both given, no reference for ``out``.
        GuardError
            The restored θ's feedforward breaks a limit (nothing recorded or written).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> r = milc.reference.point_to_point(0.01, 0.01, 0.002, 20, 1e3, names=["x"])
        >>> d = c.learn(J.apply(c.basis(r).feedforward([2.0])), reference=r)
        >>> c.rollback(-1).action, c.theta["m"]  # back to θ_0
        ('restore', 0.0)
        """
        with file_lock(self._path, self._lock_timeout):
            self._sync()
            j, where = self._target(self._s, k, trial)
            ref = reference if reference is not None else self.next_reference
            if out is not None and ref is None:
                raise ValueError("reference: required with out (no trial has given one yet)")
            d, state = restore(self._s, j, where, _now())
            state = self._commit(state, out, ref, keep_reference=reference is None)
        return state.history[-1]

    def set(self, *, step: float | None = None, **guards: Any) -> Decision:
        """Change the step factor or guard settings, recorded as a ``"set"`` decision and
        saved under the lock.

        Parameters
        ----------
        step : float, optional
            The new step factor in (0, 1] (e.g. back to 1 after rollbacks caused by
            disturbances); None keeps it.
        **guards
            Keywords of :class:`Guards`; ``None`` switches a guard off.

        Returns
        -------
        Decision
            The ``"set"`` decision, also appended to :attr:`history`.

        Raises
        ------
        ValueError, TypeError
            An unknown setting or a bad value (nothing recorded).

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.set(step=0.5, growth=None).action, c.step, c.guards.growth
        ('set', 0.5, None)
        """
        with file_lock(self._path, self._lock_timeout):
            self._sync()
            g = None
            if guards:
                g = Guards.from_dict({**self._s.guards.to_dict(), **guards})
            _, state = configure(self._s, step, g, _now())
            self._save(state)
        return state.history[-1]

    def with_guards(self, guards: Guards) -> None:
        """Change the guard settings (recorded as a ``"set"`` decision, saved under the lock).

        Parameters
        ----------
        guards : Guards
            The new settings, all of them.

        Raises
        ------
        TypeError
            ``guards`` is not a :class:`Guards`.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> c.with_guards(milc.Guards(amplitude=5.0))
        >>> c.guards.amplitude, c.history[-1].action
        ((5.0,), 'set')
        """
        if not isinstance(guards, Guards):
            raise TypeError(f"guards: expected a milc.Guards, got {type(guards).__name__}")
        self.set(**guards.to_dict())

    # -- reports -------------------------------------------------------------------------
    def summary(self) -> str:
        """A text table of the decisions.

        Returns
        -------
        str
            A header with the policy state (step factor, frozen, best trial, the issued
            feedforward) and, where the campaign has them, its prior and commissioning
            factors, then one line per decision — decision, machine trial, action, max
            ``|e|`` per axis, ‖e‖_We, reasons — and θ.

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> print(c.summary().splitlines()[-1])
        theta: m=0
        """
        s = self._s
        pol = s.policy
        best = "-" if pol.best is None else str(s.history[pol.best].trial)
        issued = ("none" if s.issued is None else
                  f"{s.issued.out} (decision {s.issued.decision})"
                  + (", pending" if s.issued.pending else ""))  # fmt: skip
        lines = [
            f"campaign {self._path} ({len(s.history)} decisions, "
            f"{sum(d.trial is not None for d in s.history)} trials, basis "
            f"{s.preset or 'custom'})",
            f"step {pol.step:g}" + (", frozen" if pol.frozen else "") + f", best trial {best}, "
            f"last feedforward {issued}",
        ]
        if s.prior is not None:
            src = f"of {s.prior.machines} machines" if s.prior.machines else "given directly"
            lines.append(f"prior {src}, weight {s.prior_weight:g}")
        if s.factors is not None:
            lines.append("commissioning factors: " + ", ".join(
                f"{k}={v:.6g}" for k, v in zip(self.names, s.factors, strict=True)))  # fmt: skip
        names = " ".join(self.channels)
        lines.append(f"{'dec':>4} {'trial':>5} {'action':8} {'max |e| ' + names:>30} "
                     f"{'‖e‖_We':>10}  why")  # fmt: skip
        for d in s.history:
            mx = " ".join(f"{v:.3g}" for v in d.max_error) or "-"
            nm = "-" if d.error_norm is None else f"{d.error_norm:.4g}"
            tr = "-" if d.trial is None else str(d.trial)
            lines.append(f"{d.decision:>4} {tr:>5} {d.action:8} {mx:>30} {nm:>10}  "
                         + "; ".join(d.reasons))  # fmt: skip
        lines.append("theta: " + ", ".join(f"{k}={v:.6g}" for k, v in self.theta.as_dict().items()))
        return "\n".join(lines)

    def plot(self, path: str | os.PathLike[str] | None = None) -> Any:
        """The status figure: max ``|e|`` per output channel against the machine trial, one
        panel per output unit, with refusals, rollbacks, restores, settings and task changes
        marked (:mod:`matplotlib`); saved as PNG to ``path`` when given.

        Parameters
        ----------
        path : str or path, optional
            Save the figure there as PNG.

        Returns
        -------
        matplotlib.figure.Figure

        Examples
        --------
        >>> import os, tempfile, milc
        >>> J, basis = milc.BlockToeplitz([1.0, 0.5], 20), {"columns": {"m": {"x": "acc_x"}}}
        >>> c = milc.Campaign.create(os.path.join(tempfile.mkdtemp(), "a.milc"), J, basis, fs=1e3)
        >>> import matplotlib.pyplot as plt
        >>> fig = c.plot()
        >>> len(fig.axes)
        1
        >>> plt.close(fig)
        """
        from ._plot import status_figure

        return status_figure(self, path)

    def __repr__(self) -> str:
        return (f"Campaign({str(self._path)!r}, decisions={len(self._s.history)}, "
                f"ntheta={len(self.names)})")  # fmt: skip


def _current_theta(path: Path) -> tuple[Theta, str, bool]:
    """A campaign file's current θ in the fleet's units, its basis' spec hash and whether
    it has commissioning factors (for FleetPrior.from_campaigns)."""
    c = Campaign.open(path)
    return c.fleet_theta, basis_digest(c.spec), c.factors is not None


def _factors(factors: Any, spec: BasisSpec) -> NDArray[np.float64] | None:
    """The commissioning factors per θ of ``spec`` from a Theta or a mapping keyed by θ
    names or input rows (see :meth:`Campaign.create`); None for None."""
    if factors is None:
        return None
    if isinstance(factors, Theta):
        factors = factors.as_dict()
    if not isinstance(factors, Mapping):
        raise TypeError(
            f"factors: expected a milc.Theta or a mapping of names to numbers, got "
            f"{type(factors).__name__}"
        )
    names, rows = spec.names, spec.rows
    for key in factors:
        if key not in names and key not in rows:
            raise ValueError(
                f"factors: {key!r} is neither a θ name {list(names)} nor an input row {list(rows)}"
            )
    out = np.empty(len(names))
    for k, (name, terms) in enumerate(spec.columns):
        on = {r for r, _ in terms}
        key = name if name in factors else (on.pop() if len(on) == 1 else None)
        if key is None or key not in factors:
            drives = f"row {key!r}" if key is not None else f"rows {sorted(on)}"
            raise ValueError(f"factors: none for column {name!r} (it drives {drives}; name it)")
        out[k] = as_positive(f"factors[{key!r}]", factors[key])
    return out


_fleet._campaign_reader = _current_theta


def _learner(J: BlockToeplitz, We: Any, Wf: Any, Wdf: Any, unexcited: Any,
             rtol: float | None, prior: FleetPrior | None = None,
             prior_weight: float = 1.0) -> BasisILC:  # fmt: skip
    kw: dict[str, Any] = {} if rtol is None else {"rtol": rtol}
    return BasisILC(J, We, Wf, Wdf, unexcited=unexcited, prior=prior,
                    prior_weight=prior_weight, **kw)  # fmt: skip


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
    from .._theta import align

    return np.array(align(theta, names, what)[0], dtype=np.float64)
