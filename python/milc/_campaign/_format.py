"""The campaign file: a checksummed store (:mod:`milc._store`) of a manifest and arrays,
its schema, the migrations from older schemas, and the checks every field passes on reading
(a hand-edited file with recomputed checksums is still validated)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._builder import BasisSpec
from .._milc import UNEXCITED, __version__
from .._store import StoreError, read_store
from .._validate import as_choice, as_positive
from ._guards import Guards
from ._state import Decision, Issued, Policy, State

__all__ = ["FORMAT", "MIGRATIONS", "SCHEMA", "CampaignFileError", "dump", "load"]

#: The file format's name and current schema version.
FORMAT = "milc-campaign"
SCHEMA = 5


class CampaignFileError(StoreError):
    """A campaign file that cannot be read: missing, truncated, altered, inconsistent, or of
    an unknown format or schema (a ``ValueError``).

    Examples
    --------
    >>> import os, tempfile, milc
    >>> path = os.path.join(tempfile.mkdtemp(), "none.milc")
    >>> try:
    ...     milc.Campaign.open(path)
    ... except milc.CampaignFileError as exc:
    ...     print(isinstance(exc, ValueError))
    True
    """


def _migrate_1(m: dict[str, Any]) -> dict[str, Any]:
    """Schema 1 had no guards and no learning-policy state: the defaults apply, learning
    not frozen, the step factor 1, no best trial (the next trial starts the task afresh)."""
    m = dict(m)
    m["guards"] = {k: v for k, v in Guards().to_dict().items() if k in _GUARDS_2}
    m["policy"] = {"step": 1.0, "frozen": False, "task": None, "best": None, "stall": 0}
    m["history"] = [
        {**h, "step": 1.0, "task": "", "predicted_norm": None} for h in m.get("history", [])
    ]
    m["schema"] = 2
    return m


#: The guard settings schema 2 had (the later ones take their defaults on migration).
_GUARDS_2 = ("amplitude", "slew", "predicted_growth", "growth", "shrink", "min_step",
             "tolerance", "patience", "min_improvement", "applied")  # fmt: skip


def _migrate_2(m: dict[str, Any]) -> dict[str, Any]:
    """Schema 2 numbered decisions only (``trial`` was the index in the history): every
    decision on a trial keeps its place as ``decision`` and gets the machine trial number
    (the count of trials before it; restores have none). The policy gains the step
    recovery's count and the last trial's number; the guards added since (``recover``,
    ``model``) take their defaults; no feedforward is recorded as issued."""
    m = dict(m)
    history, count = [], 0
    for k, h in enumerate(m.get("history", [])):
        h = dict(h)
        h.pop("trial", None)
        on_trial = h.get("action") != "restore"
        history.append({**h, "decision": k, "trial": count if on_trial else None,
                        "model_gain": None, "data": "", "out": ""})  # fmt: skip
        count += int(on_trial)
    m["history"] = history
    m["policy"] = {**m.get("policy", {}), "good": 0,
                   "last_trial": count - 1 if count else None, "previous": None}  # fmt: skip
    m["issued"] = None
    m["channels"] = None
    m["schema"] = 3
    return m


def _migrate_3(m: dict[str, Any]) -> dict[str, Any]:
    """Schema 3 had no prior: learning without one."""
    m = dict(m)
    m["prior"] = None
    m["schema"] = 4
    return m


def _migrate_4(m: dict[str, Any]) -> dict[str, Any]:
    """Schema 4 had no commissioning factors: θ is in the fleet's units as learnt."""
    m = dict(m)
    m["factors"] = None
    m["schema"] = 5
    return m


#: Reader migrations: schema k → k + 1, applied in turn up to :data:`SCHEMA`.
MIGRATIONS = {1: _migrate_1, 2: _migrate_2, 3: _migrate_3, 4: _migrate_4}


def dump(s: State) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """The manifest and arrays of a state."""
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
        "units": dict(s.units),
        "channels": None if s.channels is None else list(s.channels),
        "guards": s.guards.to_dict(),
        "policy": s.policy.to_dict(),
        "issued": None if s.issued is None else s.issued.meta(),
        "history": [d.to_dict() for d in s.history],
        "prior": None if s.prior is None else {
            "names": list(s.prior.names), "spec_hash": s.prior.spec_hash,
            "machines": s.prior.machines, "shrinkage": s.prior.shrinkage,
            "calibration": s.prior.calibration, "weight": s.prior_weight},
        "factors": None if s.factors is None else [float(v) for v in s.factors],
    }  # fmt: skip
    arrays: dict[str, NDArray[Any]] = {"markov": s.markov, "theta": thetas, **s.weights}
    if s.frf is not None:
        arrays["frf_freqs"], arrays["frf_H"] = s.frf
    if s.previous_e is not None:
        arrays["previous_e"] = s.previous_e
    if s.issued is not None:
        arrays["issued"] = s.issued.f
    if s.next_pos is not None:
        arrays["next_reference"] = s.next_pos
    if s.prior is not None:
        arrays["prior_mean"] = np.array(s.prior.mean.values)
        arrays["prior_cov"] = np.array(s.prior.cov)
    return manifest, arrays


def load(p: Path) -> tuple[State, str]:
    """The state in ``p`` (any schema this version reads, every field checked) and the
    manifest's digest; CampaignFileError naming the file and what is wrong otherwise."""
    try:
        m, arrays = read_store(p)
    except StoreError as exc:
        raise CampaignFileError(str(exc)) from None
    if m.get("format") != FORMAT:
        raise CampaignFileError(f"{p}: not a milc campaign (format {m.get('format')!r})")
    digest = str(m["sha256"]) if "sha256" in m else ""
    schema = m.get("schema")
    if isinstance(schema, bool) or not isinstance(schema, int) or not 1 <= schema <= SCHEMA:
        raise CampaignFileError(
            f"{p}: schema {schema!r} is not one this milc ({__version__}) reads (1 to {SCHEMA}); "
            "a newer milc wrote it"
        )
    try:
        while m["schema"] < SCHEMA:
            m = MIGRATIONS[m["schema"]](m)
        state = _state(m, arrays)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        what = f"missing {exc}" if isinstance(exc, KeyError) else str(exc)
        raise CampaignFileError(f"{p}: inconsistent campaign ({what})") from None
    return state, digest


def _table(m: Any, what: str) -> dict[str, Any]:
    if not isinstance(m, dict):
        raise TypeError(f"{what}: expected a table, got {type(m).__name__}")
    return m


def _int(v: Any, what: str, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"{what}: expected an integer, got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ValueError(f"{what}: expected an integer in [{lo}, {hi}], got {v}")
    return v


def _opt_int(v: Any, what: str, lo: int, hi: int) -> int | None:
    return None if v is None else _int(v, what, lo, hi)


def _real(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise TypeError(f"{what}: expected a finite number, got {v!r}")
    return float(v)


def _bool(v: Any, what: str) -> bool:
    if not isinstance(v, bool):
        raise TypeError(f"{what}: expected true or false, got {v!r}")
    return v


def _array(arrays: dict[str, NDArray[Any]], key: str, ndim: int | None = None) -> NDArray[Any]:
    a = arrays[key]
    if a.dtype.kind not in "fc" or (ndim is not None and a.ndim != ndim):
        raise ValueError(f"array {key}: expected {ndim}-D floats, got {a.dtype} {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"array {key}: not finite")
    return a


def _state(m: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> State:
    mod, pol = _table(m["model"], "model"), _table(m["policy"], "policy")
    learner = _table(m["learner"], "learner")
    markov = np.asarray(_array(arrays, "markov", 3), dtype=np.float64)
    n = _int(mod["n"], "model.n", 1)
    fs = as_positive("model.fs", _real(mod["fs"], "model.fs"))
    kind = mod.get("kind")
    if kind not in ("markov", "frf"):
        raise ValueError(f"model.kind: expected 'markov' or 'frf', got {kind!r}")
    weights = {k: np.asarray(_array(arrays, k), dtype=np.float64) for k in ("We", "Wf", "Wdf")}
    spec = BasisSpec.from_dict(_table(m["basis"], "basis")["spec"])
    preset = m["basis"].get("preset")
    if preset is not None and not isinstance(preset, str):
        raise TypeError(f"basis.preset: expected a name, got {preset!r}")
    if m.get("names") != list(spec.names):
        raise ValueError(f"names {m.get('names')!r} differ from the basis' {list(spec.names)}")
    unexcited = learner["unexcited"]
    as_choice("learner.unexcited", unexcited, UNEXCITED)
    rtol = learner.get("rtol")
    history = tuple(Decision.from_dict(_table(h, "history entry")) for h in m["history"])
    count = len(history)
    for j, d in enumerate(history):
        if d.decision != j:
            raise ValueError(f"history[{j}]: numbered decision {d.decision}")
        for what in ("theta_before", "theta_after"):
            if len(getattr(d, what)) != spec.ntheta:
                raise ValueError(f"history[{j}].{what}: expected {spec.ntheta} values")
    trials = [d.trial for d in history if d.trial is not None]
    if any(b <= a for a, b in zip(trials, trials[1:], strict=False)):
        raise ValueError("history: machine trial numbers do not increase")
    policy = Policy(
        step=_real(pol["step"], "policy.step"), frozen=_bool(pol["frozen"], "policy.frozen"),
        task=pol["task"], best=_opt_int(pol["best"], "policy.best", 0, count - 1),
        stall=_int(pol["stall"], "policy.stall", 0), good=_int(pol["good"], "policy.good", 0),
        last_trial=_opt_int(pol["last_trial"], "policy.last_trial", 0, 2**63),
        previous=_opt_int(pol["previous"], "policy.previous", 0, count - 1),
    )  # fmt: skip
    if not 0 < policy.step <= 1:
        raise ValueError(f"policy.step: expected a step factor in (0, 1], got {policy.step}")
    if policy.task is not None and not isinstance(policy.task, str):
        raise TypeError(f"policy.task: expected a digest, got {policy.task!r}")
    if policy.best is not None and history[policy.best].error_norm is None:
        raise ValueError(f"policy.best: decision {policy.best} has no error norm")
    if (trials[-1] if trials else None) != policy.last_trial:
        raise ValueError(f"policy.last_trial {policy.last_trial} is not the last trial's number")
    ny, nu = markov.shape[0], markov.shape[1]
    previous_e = None
    if policy.previous is not None:
        previous_e = np.asarray(_array(arrays, "previous_e", 2), dtype=np.float64)
        if previous_e.shape != (n, ny):
            raise ValueError(f"array previous_e: expected shape ({n}, {ny})")
    issued = None
    if m.get("issued") is not None:
        meta = _table(m["issued"], "issued")
        f = np.asarray(_array(arrays, "issued", 2), dtype=np.float64)
        if f.shape != (n, nu):
            raise ValueError(f"array issued: expected shape ({n}, {nu})")
        issued = Issued(
            f=f, decision=_int(meta["decision"], "issued.decision", 0, count - 1),
            task=str(meta["task"]), out=str(meta["out"]), sha256=str(meta["sha256"]),
            pending=_bool(meta["pending"], "issued.pending"),
        )  # fmt: skip
    channels = m.get("channels")
    if channels is not None and (
        not isinstance(channels, list) or len(channels) != ny
        or not all(isinstance(c, str) for c in channels)
    ):  # fmt: skip
        raise ValueError(f"channels: expected {ny} names, got {channels!r}")
    thetas = _array(arrays, "theta", 2)
    if thetas.shape != (count + 1, spec.ntheta):
        raise ValueError(f"theta has shape {thetas.shape}")
    for j, d in enumerate(history):
        if not np.array_equal(np.asarray(d.theta_after), thetas[j + 1]):
            raise ValueError(f"theta row {j + 1} differs from decision {j}")
    frf = None
    if kind == "frf":
        frf = (np.asarray(arrays["frf_freqs"], dtype=np.float64),
               np.asarray(arrays["frf_H"], dtype=np.complex128))  # fmt: skip
    units = m.get("units", {})
    next_pos = None
    if "next_reference" in arrays:
        next_pos = np.asarray(_array(arrays, "next_reference", 2), dtype=np.float64)
        if next_pos.shape[0] != n:
            raise ValueError(f"array next_reference: expected {n} samples")
    prior, prior_weight = _prior(m.get("prior"), arrays, spec)
    factors = m.get("factors")
    if factors is not None:
        if not isinstance(factors, list) or len(factors) != spec.ntheta:
            raise ValueError(f"factors: expected {spec.ntheta} numbers, got {factors!r}")
        factors = np.array([as_positive(f"factors[{k}]", _real(v, f"factors[{k}]"))
                            for k, v in enumerate(factors)])  # fmt: skip
    return State(
        markov=markov, start=_int(mod["start"], "model.start"), n=n, fs=fs, weights=weights,
        unexcited=unexcited, rtol=None if rtol is None else _real(rtol, "learner.rtol"),
        spec=spec, preset=preset, guards=Guards.from_dict(_table(m["guards"], "guards")),
        theta0=np.array(thetas[0], dtype=np.float64), history=history, policy=policy,
        created=str(m.get("created", "")), units=dict(_table(units, "units")),
        channels=None if channels is None else tuple(channels), frf=frf,
        previous_e=previous_e, issued=issued, next_pos=next_pos, prior=prior,
        prior_weight=prior_weight, factors=factors,
    )  # fmt: skip


def _prior(meta: Any, arrays: dict[str, NDArray[Any]], spec: BasisSpec) -> tuple[Any, float]:
    """The campaign's prior and its weight ((None, 1.0) without one)."""
    from .._fleet import FleetPrior
    from .._theta import Theta

    if meta is None:
        return None, 1.0
    t = _table(meta, "prior")
    names = t["names"]
    if not isinstance(names, list) or sorted(names) != sorted(spec.names):
        raise ValueError(f"prior.names {names!r} are not the basis' {list(spec.names)}")
    mean = np.asarray(_array(arrays, "prior_mean", 1), dtype=np.float64)
    cov = np.asarray(_array(arrays, "prior_cov", 2), dtype=np.float64)
    weight = _real(t["weight"], "prior.weight")
    machines = _int(t["machines"], "prior.machines", 0)
    prior = FleetPrior(Theta(mean, names), cov, spec_hash=t["spec_hash"], machines=machines,
                       shrinkage=t["shrinkage"], calibration=t.get("calibration"))  # fmt: skip
    return prior, weight
