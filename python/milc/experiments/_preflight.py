"""Before ``milc reproduce`` runs anything: a dry construction of every plant, reference and
weight the configuration implies, and an output folder that is written atomically.

:func:`preflight` builds each plant the selected experiments use (its feedback loop must be
stable), the task and its changed setpoints, and the normalisation of the weights (one
feedback-only trial per plant, cached in the :class:`Context` the run then uses, so nothing
is computed twice). A failure is a :class:`ConfigError` naming the keys and the file.

:func:`staging` gives the run a temporary folder beside ``--out`` (checked for writability
first) and renames it into place only when every experiment has finished: a failed run leaves
no half-written report.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import MilcError, SimulationError
from .. import wirebonder as W
from ._common import Context
from ._config import ConfigError

__all__ = ["RunError", "preflight", "staging"]


class RunError(MilcError, RuntimeError):
    """An experiment failed mid-run: the message names the experiment and the cause.

    A :class:`RuntimeError` (and a :class:`milc.MilcError`); :func:`reproduce` raises it,
    chained to the experiment's own exception, and leaves the output directory as it was.

    Examples
    --------
    >>> from milc.experiments import RunError
    >>> isinstance(RunError("[b1] failed: ValueError: …"), RuntimeError)
    True
    """


#: Which plants (fidelity, input, extra parameters key) each experiment builds.
_PLANTS: dict[str, tuple[tuple[str, str, str | None], ...]] = {
    "b1": (("rigid", "force", None),),
    "v2": (("realistic", "current", None),),
    "d1_2": (("rigid", "current", None),),
    "extra_b": (("realistic", "force", "extra_b"),),
    # the two-mass axis of the rational-basis experiments is built from their own settings
    "extra_rational": (),
    "extra_sk_iv": (),
    "extra_d_grid": (("rigid", "current", None), ("realistic", "current", None)),
}
_DEFAULT_PLANT = (("realistic", "force", None),)
#: Experiments on V.2's task (r̈y = c·r̈γ).
_PROPORTIONAL = ("v2", "extra_d")
_EXTRA_B_PARAMS = ("m2", "m3", "b32y", "i3xx", "mode_cross")

_REFERENCE_KEYS = "reference.distance, reference.duration, reference.start"


def _params(ctx: Context, extra: str | None) -> Any:
    if extra is None:
        return ctx.base_params
    return ctx.params(**{k: ctx.cfg[extra][k] for k in _EXTRA_B_PARAMS})


def preflight(ctx: Context, names: Sequence[str]) -> None:
    """Construct, without writing anything, what the experiments ``names`` will use; raise
    :class:`ConfigError` naming the keys and the file for the first thing that cannot work."""
    src = ctx.cfg.source
    seen: set[tuple[str, str, str | None]] = set()
    for name in names:
        for spec in _PLANTS.get(name, _DEFAULT_PLANT):
            if spec in seen:
                continue
            seen.add(spec)
            _check_plant(ctx, src, *spec)
    if any(name in _PROPORTIONAL for name in names):
        wb = ctx.plant(input="current")
        free = ctx.reference(wb)
        try:
            W.proportional_yz(free.select(0), free.select(1), ctx.cfg["v2"]["c"],
                              l=wb.params.l, z_initial=wb.equilibrium_z()).stacked()  # fmt: skip
        except (ValueError, MemoryError) as exc:
            raise ConfigError(f"{src}: v2.c with {_REFERENCE_KEYS}: {exc}") from None


def _check_plant(ctx: Context, src: str, fidelity: str, inp: str, extra: str | None) -> None:
    keys = "[plant]" if extra is None else f"[plant] and [{extra}]"
    try:
        params = _params(ctx, extra)
        wb = ctx.plant(fidelity, inp, params)
        radius = wb.spectral_radius()
    except (ValueError, TypeError, SimulationError) as exc:
        raise ConfigError(f"{src}: {keys}: {exc}") from None
    if not radius < 1.0:
        raise ConfigError(
            f"{src}: {keys}: the {fidelity} plant's feedback loop is unstable with these "
            f"parameters (spectral radius {radius:.6g} >= 1)"
        )
    try:
        ref = ctx.reference(wb)
        change = ctx.cfg["reference"]["change"]
        for s in (1 + change, 1 - change):
            ctx.reference(wb, (s, s, s)).stacked()
        e_s, f_s = ctx.scales(wb, ref)
    except SimulationError as exc:
        raise ConfigError(
            f"{src}: {_REFERENCE_KEYS} with {keys}: the feedback-only trial on the "
            f"{fidelity} plant fails: {exc}"
        ) from None
    except (ValueError, MemoryError) as exc:
        raise ConfigError(f"{src}: run.n, {_REFERENCE_KEYS}: {exc}") from None
    for what, scale in (("feedback-only max error", e_s), ("rigid-model feedforward peak", f_s)):
        bad = np.flatnonzero(~(np.isfinite(scale) & (scale > 0)))
        if bad.size:
            k = int(bad[0])
            raise ConfigError(
                f"{src}: reference.distance[{k}] = {ctx.cfg['reference']['distance'][k]!r}: the "
                f"{what} of axis {'xyz'[k]} on the {fidelity} plant is {scale[k]:g}, and the "
                "weights are normalised by it (give every axis a move)"
            )
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        w = ctx.cfg["weights"]
        weights = ctx.weights(wb, ref, w["we"], w["wf"], w["wdf"])
    for key, value in zip(("weights.we", "weights.wf", "weights.wdf"), weights, strict=True):
        if not np.all(np.isfinite(value)):
            raise ConfigError(
                f"{src}: {key}: the weight in SI units is not finite ({np.asarray(value)!r})"
            )


def _check_writable(out: Path) -> Path:
    """The existing parent of ``out``, created if needed; OSError when it is not writable or
    ``out`` is a file."""
    out = out.absolute()
    if out.exists() and not out.is_dir():
        raise OSError(f"--out: {out} exists and is not a directory")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(f"--out: cannot create {out.parent}: {exc.strerror or exc}") from None
    if not os.access(out.parent, os.W_OK | os.X_OK):
        raise OSError(f"--out: cannot write into {out.parent}")
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise OSError(f"--out: cannot write into {out}")
    return out.parent


@contextlib.contextmanager
def staging(out: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary folder beside ``out`` to write into; renamed to ``out`` (replacing a
    previous report there) when the block finishes, removed when it raises. OSError before
    anything is written when ``out`` cannot be written."""
    target = Path(out).absolute()
    parent = _check_writable(target)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent))
    except OSError as exc:
        raise OSError(f"--out: cannot write into {parent}: {exc.strerror or exc}") from None
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old: Path | None = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=parent))
        old.rmdir()
        target.rename(old)
    tmp.chmod(0o755)
    tmp.rename(target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
