"""Configuration of ``milc reproduce``: a TOML file on top of the paper's settings.

Every key has a default (the paper's settings where the paper gives one, else the values
documented beside the key in :data:`DEFAULTS`). A file may override any subset; an unknown
key, a value of the wrong type or an impossible value raises :class:`ConfigError` naming the
key *and* the file, before anything is computed or written.
"""

from __future__ import annotations

import copy
import difflib
import math
import os
from collections.abc import Callable, Mapping
from typing import Any

from .. import MilcError
from .. import wirebonder as W
from ..wirebonder import AB383_LIKE

__all__ = ["DEFAULTS", "QUICK", "Config", "ConfigError", "load_config"]


class ConfigError(MilcError, ValueError):
    """A bad configuration: the message names the file and the key.

    A :class:`ValueError` (and a :class:`milc.MilcError`).

    Examples
    --------
    >>> from milc.experiments import ConfigError, load_config
    >>> try:
    ...     load_config("no-such-config.toml")
    ... except ConfigError as exc:
    ...     print(exc)
    config no-such-config.toml: no such file
    """


# Defaults. Lengths in m, times in s, weights on normalised signals (see [weights]).
DEFAULTS: dict[str, Any] = {
    "seed": 0,
    "run": {
        "n": W.PAPER_SAMPLES,  # samples per trial (0.3 s at 10 kHz)
        "trials": 8,  # trials with the repeated task (paper III.2-III.5: 8 before the change)
        "progress": True,  # tqdm bars on trials and sweeps
        # learning model J: "linearised" (the plant's exact J0) or "identified" (from an FRF
        # measured on the plant with multisines, App. C)
        "model": "linearised",
    },
    "reference": {
        # all axes move at once, with different motion and start times (Fig. III.1);
        # 7th-order profiles; z distance of the bond tip (γ = −z/l)
        "distance": list(W.PAPER_DISTANCE),
        "duration": list(W.PAPER_DURATION),
        "start": list(W.PAPER_START),
        "profile": "poly7",
        "change": 0.05,  # setpoint change of III.7 (±5 %), same peak acceleration
        "shift": "auto",  # basis time shift in samples: "auto" = 0.5 (ZOH) + plant input delay
    },
    "weights": {
        # the paper's weights act on normalised signals: errors divided by the feedback-only
        # max error per axis, feedforward by the rigid-model feedforward peak per axis
        "we": W.PAPER_WE,
        "wf": W.PAPER_WF,
        "wdf": W.PAPER_WDF,
    },
    "plant": {},  # overrides of milc.wirebonder.Params (AB383_LIKE), e.g. bw_z = 300.0
    "b1": {"we": 1e10, "wf": 1e-10, "trials": 6},
    "iii2_5": {"bases": ["psi1", "psi2", "psi3", "psi4"]},
    "iii7": {"trials_after": 4},
    "v2": {"c": 0.5, "trials": 8},
    "d1": {"range": 0.2, "points": 17, "trials": 6},
    # V.2's task learnt with the unexcited directions kept, then a change to a task that
    # excites every direction: trials after the change
    "extra_d": {"trials_after": 3},
    # App. D's grid at 1 % resolution over d1.range (41 points: ±20 %), rigid and realistic
    "d_grid": {"points": 41},
    # the fleet: machines drawn by milc.wirebonder.population, trials per policy, and the
    # tolerance as a multiple of the nominal machine's converged max error per axis
    "fleet": {"machines": 1000, "trials": 6, "tolerance": 2.0},
    # a fleet's θ as the prior: machines that learn it, new machines that learn with it (and
    # with one fault each), trials, tolerance (× the first fleet's median converged error),
    # the check's false-alarm rate, the prior's weight and shrinkage. The weights are
    # normalised (errors by the feedback-only error), not noise variances: the prior's
    # Bayesian weight is then about (converged error / feedback-only error)², (0.6/65)²
    "fleet_prior": {
        "machines": 40,
        "new": 40,
        "trials": 6,
        "tolerance": 2.0,
        "false_alarm": 0.05,
        "prior_weight": 1e-4,
        "shrinkage": 0.2,
        # the health check's identification move: the task with Z's stroke this many times
        # longer, over this duration (s), so that Z's friction and the pivot's stiffness
        # polynomial shape the force the move needs
        "check_z_stroke": 4.0,
        "check_z_duration": 0.06,
        # the relative error (σ) of each axis' motor constant as measured at commissioning
        # (a known-force test at end of line): θ per unit of force is θ times these factors
        "commissioning_error": 0.003,
        # a cautious weighting of the same law: a WΔf (normalised, as weights.wdf) that slows
        # learning, and the trials it runs
        "cautious_wdf": 0.05,
        "cautious_trials": 12,
        # more healthy new machines, beyond `new`, on which the check's false-alarm rate is
        # estimated (40 cannot tell a rate of 5 % from one of 7.5 %)
        "false_alarm_machines": 200,
        # the builds whose own θ (no learning) bound what any check on θ can find: each
        # fault's shift against their spread
        "ceiling_builds": 2000,
    },
    "extra_b": {
        # a strongly coupled stage: a light Y carriage under a heavy bond head whose centre of
        # mass sits far from the pivot (Y-γ inertial coupling near 1), strong modal
        # cross-coupling, and a Z error weighted we_z times more than X and Y
        "m2": 0.05,
        "m3": 1.0,
        "b32y": 0.05,
        "i3xx": 1e-5,
        "mode_cross": 1.0,
        "we_z": 1e4,
        # Wf > 0 per axis that restores convergence (normalised): heavy on Y, whose force
        # drives the coupling, the paper's 4e-4 on X and Z
        "wf": [4e-4, 40.0, 4e-4],
        "trials": 8,
    },
}

#: What ``--quick`` changes (shorter trials, coarser sweeps) for CI.
QUICK: dict[str, Any] = {
    "run": {"n": 1000, "trials": 6, "progress": False},
    "iii7": {"trials_after": 4},
    "v2": {"trials": 6},
    "d1": {"points": 3, "trials": 4},
    "extra_b": {"trials": 8},
    "b1": {"trials": 4},
    "d_grid": {"points": 5},
    "fleet": {"machines": 50, "trials": 4},
    "fleet_prior": {
        "machines": 16,
        "new": 10,
        "trials": 4,
        "check_z_duration": 0.04,
        "cautious_trials": 8,
        "false_alarm_machines": 6,
        "ceiling_builds": 300,
    },
}


def _pos_int(v: Any) -> str | None:
    return None if v >= 1 else "expected an integer >= 1"


def _nonneg(v: Any) -> str | None:
    return None if math.isfinite(v) and v >= 0 else "expected a finite number >= 0"


def _pos(v: Any) -> str | None:
    return None if math.isfinite(v) and v > 0 else "expected a finite number > 0"


def _frac(v: Any) -> str | None:
    return None if 0 < v < 0.5 else "expected a fraction 0 < x < 0.5"


def _three(check: Callable[[Any], str | None]) -> Callable[[Any], str | None]:
    def f(v: Any) -> str | None:
        if len(v) != 3:
            return f"expected 3 values [x, y, z], got {len(v)}"
        for k, x in enumerate(v):
            msg = check(x)
            if msg:
                return f"element {k}: {msg}"
        return None

    return f


def _finite(v: Any) -> str | None:
    return None if math.isfinite(v) else "expected a finite number"


def _bases(v: Any) -> str | None:
    ok = ("siso", "psi1", "psi2", "psi3", "psi4")
    bad = [b for b in v if b not in ok]
    if bad or not v:
        return f"expected a non-empty list of {list(ok)}, got {v!r}"
    return None


def _shift(v: Any) -> str | None:
    if isinstance(v, str):
        return None if v == "auto" else 'expected "auto" or a number of samples'
    return None if math.isfinite(v) else "expected a finite number of samples"


def _profile(v: Any) -> str | None:
    return None if v in ("poly7", "snap") else 'expected "poly7" or "snap"'


def _c(v: Any) -> str | None:
    return None if math.isfinite(v) and v != 0 else "expected a finite non-zero number"


def _odd(v: Any) -> str | None:
    return None if v >= 3 and v % 2 == 1 else "expected an odd integer >= 3 (0 % in the grid)"


Num = (int, float)
# key -> (types, check)
SCHEMA: dict[str, tuple[Any, Callable[[Any], str | None] | None]] = {
    "seed": (int, lambda v: None if 0 <= v < 2**63 else "expected 0 <= seed < 2**63"),
    "run.n": (int, lambda v: None if v >= 200 else "expected an integer >= 200"),
    "run.trials": (int, lambda v: None if v >= 2 else "expected an integer >= 2"),
    "run.progress": (bool, None),
    "run.model": (
        str,
        lambda v: (
            None if v in ("linearised", "identified") else 'expected "linearised" or "identified"'
        ),
    ),
    "reference.distance": (list, _three(_finite)),
    "reference.duration": (list, _three(_pos)),
    "reference.start": (list, _three(_nonneg)),
    "reference.profile": (str, _profile),
    "reference.change": (Num, _frac),
    "reference.shift": ((str, int, float), _shift),
    "weights.we": (Num, _pos),
    "weights.wf": (Num, _nonneg),
    "weights.wdf": (Num, _nonneg),
    "b1.we": (Num, _pos),
    "b1.wf": (Num, _nonneg),
    "b1.trials": (int, _pos_int),
    "iii2_5.bases": (list, _bases),
    "iii7.trials_after": (int, lambda v: None if v >= 3 else "expected an integer >= 3"),
    "v2.c": (Num, _c),
    "v2.trials": (int, _pos_int),
    "d1.range": (Num, lambda v: None if 0 < v < 0.9 else "expected 0 < range < 0.9"),
    "d1.points": (int, _odd),
    "d1.trials": (int, _pos_int),
    "extra_b.m2": (Num, _pos),
    "extra_b.m3": (Num, _pos),
    "extra_b.i3xx": (Num, _pos),
    "extra_b.we_z": (Num, _pos),
    "extra_b.b32y": (Num, _finite),
    "extra_b.mode_cross": (Num, _nonneg),
    "extra_b.wf": (list, _three(_nonneg)),
    "extra_b.trials": (int, _pos_int),
    "extra_d.trials_after": (int, lambda v: None if v >= 2 else "expected an integer >= 2"),
    "d_grid.points": (int, _odd),
    "fleet.machines": (int, _pos_int),
    "fleet.trials": (int, lambda v: None if v >= 2 else "expected an integer >= 2"),
    "fleet.tolerance": (Num, _pos),
    "fleet_prior.machines": (int, lambda v: None if v >= 3 else "expected an integer >= 3"),
    "fleet_prior.new": (int, _pos_int),
    "fleet_prior.trials": (int, lambda v: None if v >= 2 else "expected an integer >= 2"),
    "fleet_prior.tolerance": (Num, _pos),
    "fleet_prior.false_alarm": (Num, lambda v: None if 0 < v < 1 else "expected 0 < x < 1"),
    "fleet_prior.prior_weight": (Num, _nonneg),
    "fleet_prior.shrinkage": (Num, lambda v: None if 0 <= v <= 1 else "expected 0 <= x <= 1"),
    "fleet_prior.check_z_stroke": (Num, _pos),
    "fleet_prior.check_z_duration": (Num, _pos),
    "fleet_prior.commissioning_error": (
        Num,
        lambda v: None if 0 <= v < 0.1 else "expected 0 <= x < 0.1",
    ),
    "fleet_prior.cautious_wdf": (Num, _nonneg),
    "fleet_prior.false_alarm_machines": (
        int,
        lambda v: None if v >= 0 else "expected an integer >= 0",
    ),
    "fleet_prior.cautious_trials": (int, lambda v: None if v >= 2 else "expected an integer >= 2"),
    "fleet_prior.ceiling_builds": (int, lambda v: None if v >= 50 else "expected an integer >= 50"),
}


class Config(Mapping[str, Any]):
    """A validated configuration (nested dicts), read-only by convention.

    Made by :func:`load_config`; a read-only mapping of the sections (``run``, ``plant``,
    ``reference``, ``weights``, …) and top-level values.

    Parameters
    ----------
    data : dict
        The validated values.
    source : str
        The file it came from (``"<defaults>"`` for none).
    quick : bool
        Whether the ``--quick`` sizes apply.

    Examples
    --------
    >>> from milc.experiments import load_config
    >>> cfg = load_config()
    >>> cfg.source, cfg["run"]["n"], cfg["run"]["model"]
    ('<defaults>', 3000, 'linearised')
    """

    def __init__(self, data: dict[str, Any], source: str, quick: bool):
        self._d = data
        self.source = source
        self.quick = quick

    def __getitem__(self, k: str) -> Any:
        return self._d[k]

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def as_dict(self) -> dict[str, Any]:
        """A deep copy of the values as plain nested dicts.

        Returns
        -------
        dict
            The sections and values.

        Examples
        --------
        >>> from milc.experiments import load_config
        >>> d = load_config(quick=True).as_dict()
        >>> d["run"]["n"] < load_config()["run"]["n"]
        True
        """
        return copy.deepcopy(self._d)

    def params(self) -> Any:
        """The wire bonder's parameters: :data:`milc.wirebonder.AB383_LIKE` with the
        ``[plant]`` overrides.

        Returns
        -------
        milc.wirebonder.Params
            The parameters of the experiments' plants.

        Examples
        --------
        >>> from milc.experiments import load_config
        >>> from milc.wirebonder import AB383_LIKE
        >>> load_config().params() == AB383_LIKE  # no overrides
        True
        """
        return AB383_LIKE.replace(**self._d["plant"]) if self._d["plant"] else AB383_LIKE

    def to_toml(self) -> str:
        """The effective configuration as TOML text (written beside the report).

        Returns
        -------
        str
            TOML that :func:`load_config` reads back to the same values.

        Examples
        --------
        >>> import os, tempfile
        >>> from milc.experiments import load_config
        >>> cfg = load_config(quick=True)
        >>> path = os.path.join(tempfile.mkdtemp(), "config.toml")
        >>> with open(path, "w") as fh:
        ...     _ = fh.write(cfg.to_toml())
        >>> load_config(path).as_dict() == cfg.as_dict()
        True
        """
        val = toml_value

        lines = [f"# effective configuration (quick = {str(self.quick).lower()})"]
        lines += [f"{k} = {val(v)}" for k, v in self._d.items() if not isinstance(v, dict)]
        for k, v in self._d.items():
            if isinstance(v, dict):
                lines.append(f"\n[{k}]")
                lines += [f"{kk} = {val(vv)}" for kk, vv in v.items()]
        return "\n".join(lines) + "\n"


def toml_value(v: Any) -> str:
    """A value (bool, string, number, list of them) as TOML text."""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)


def _type_name(t: Any) -> str:
    ts = t if isinstance(t, tuple) else (t,)
    if float in ts and int in ts and str not in ts:
        return "a number"
    names = {int: "an integer", float: "a number", bool: "a boolean", str: "a string",
             list: "an array"}  # fmt: skip
    return " or ".join(dict.fromkeys(names.get(x, x.__name__) for x in ts))


def _merge(base: dict[str, Any], over: Mapping[str, Any], src: str, prefix: str = "") -> None:
    for k, v in over.items():
        key = f"{prefix}{k}"
        if k not in base:
            known = list(base)
            close = difflib.get_close_matches(k, known, n=2)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            where = f"[{prefix[:-1]}]" if prefix else "the top level"
            raise ConfigError(f"{src}: unknown key {key!r} in {where}{hint}")
        if isinstance(base[k], dict) and k != "plant":
            if not isinstance(v, dict):
                raise ConfigError(f"{src}: {key!r} must be a table [{key}], got {v!r}")
            _merge(base[k], v, src, key + ".")
        elif k == "plant":
            if not isinstance(v, dict):
                raise ConfigError(f"{src}: 'plant' must be a table [plant], got {v!r}")
            base[k].update(v)
        else:
            base[k] = v


def _check(data: dict[str, Any], src: str) -> None:
    for key, (types, check) in SCHEMA.items():
        sect, _, name = key.rpartition(".")
        v = data[sect][name] if sect else data[name]
        ts = types if isinstance(types, tuple) else (types,)
        ok = isinstance(v, ts) and not (isinstance(v, bool) and bool not in ts)
        if ok and isinstance(v, list) and key != "iii2_5.bases":
            ok = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        if ok and key == "iii2_5.bases":
            ok = all(isinstance(x, str) for x in v)
        if not ok:
            raise ConfigError(
                f"{src}: {key}: expected {_type_name(types)}, got {type(v).__name__} {v!r}"
            )
        msg = check(v) if check is not None else None
        if msg:
            raise ConfigError(f"{src}: {key}: {msg}, got {v!r}")
    try:
        AB383_LIKE.replace(**data["plant"])
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{src}: [plant]: {exc}") from None
    r = data["reference"]
    fs = float(AB383_LIKE.replace(**data["plant"]).fs)
    end = max(s + d for s, d in zip(r["start"], r["duration"], strict=True))
    if end * fs >= data["run"]["n"]:
        raise ConfigError(
            f"{src}: reference.start + reference.duration: the moves end at {end:g} s, after the "
            f"trial of run.n = {data['run']['n']} samples ({data['run']['n'] / fs:g} s)"
        )
    end_z = r["start"][2] + data["fleet_prior"]["check_z_duration"]
    if end_z * fs >= data["run"]["n"]:
        raise ConfigError(
            f"{src}: fleet_prior.check_z_duration: the identification move ends at {end_z:g} s, "
            f"after the trial of run.n = {data['run']['n']} samples"
        )


def load_config(path: str | os.PathLike[str] | None = None, quick: bool = False) -> Config:
    """The defaults, then ``--quick`` changes, then the file ``path`` (if any), validated.

    Parameters
    ----------
    path : str or path, optional
        A TOML file of values that override the defaults (see ``milc reproduce --help``).
    quick : bool
        Apply the ``--quick`` sizes (short trials, few repetitions) before the file.

    Returns
    -------
    Config
        The effective configuration.

    Raises
    ------
    ConfigError
        A missing or invalid file, an unknown key, a value of the wrong type or out of range,
        moves that end after the trial (the message names the file and the key).

    Examples
    --------
    >>> import os, tempfile
    >>> from milc.experiments import load_config
    >>> path = os.path.join(tempfile.mkdtemp(), "cfg.toml")
    >>> with open(path, "w") as fh:
    ...     _ = fh.write("seed = 3\\n")
    >>> cfg = load_config(path)
    >>> cfg["seed"], cfg.source == path
    (3, True)
    """
    data = copy.deepcopy(DEFAULTS)
    if quick:
        _merge(data, copy.deepcopy(QUICK), "<--quick>")
    src = "<defaults>"
    if path is not None:
        src = os.fspath(path)
        from ..io import TrialLogError, read_toml

        try:
            over = read_toml(src, "config")
        except TrialLogError as exc:
            raise ConfigError(str(exc)) from None
        _merge(data, over, src)
    _check(data, src)
    return Config(data, src, quick)
