"""``milc campaign``: a learning campaign driven by files (init, learn, status, rollback).

Exit codes: 0 done (``learn``: the next feedforward is written), 2 bad input (a file, a
column, an option), 3 a guard refused (nothing written), 4 the campaign is busy (another
process holds its lock).
"""

from __future__ import annotations

import io
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import click
import numpy as np

__all__ = ["EXIT_BAD_INPUT", "EXIT_BUSY", "EXIT_REFUSED", "campaign"]

EXIT_BAD_INPUT, EXIT_REFUSED, EXIT_BUSY = 2, 3, 4


def _fail(code: int, msg: str) -> NoReturn:
    click.echo(f"milc campaign: {'refused' if code == EXIT_REFUSED else 'error'}: {msg}", err=True)
    sys.exit(code)


def _toml(path: str | None, what: str) -> dict[str, Any]:
    from .io import TrialLogError, read_toml

    if path is None:
        return {}
    try:
        return read_toml(path, what)
    except TrialLogError as exc:
        _fail(EXIT_BAD_INPUT, str(exc))


def read_model(path: str, n: int | None = None) -> tuple[Any, float, Any]:
    """The model J and fs from an ``.npz`` of Markov parameters (``markov`` (ny, nu, L),
    ``fs``, optional ``start`` and ``n``) or of an FRF (``freqs`` in Hz, complex ``H``
    (ny, nu, F), ``fs``, ``n``, optional ``f_max``); the third item is the FRF or None."""
    from ._operators import BlockToeplitz
    from ._validate import as_int

    p = Path(path)
    try:
        with np.load(io.BytesIO(p.read_bytes()), allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ValueError(f"model {p}: no such file") from None
    except Exception as exc:
        raise ValueError(f"model {p}: not a readable .npz ({type(exc).__name__}: {exc})") from None
    if "fs" not in d:
        raise ValueError(f"model {p}: expected a scalar 'fs' (Hz)")
    fs = float(d["fs"])
    if n is None:
        if "n" not in d:
            raise ValueError(f"model {p}: give the trial length as 'n' in the file or --n")
        n = as_int(f"model {p}: n", d["n"][()], 1)
    if "markov" in d:
        start = as_int(f"model {p}: start", d["start"][()]) if "start" in d else 0
        return BlockToeplitz(d["markov"], n, start), fs, None
    if "freqs" in d and "H" in d:
        f_max = float(d["f_max"]) if "f_max" in d else None
        J = BlockToeplitz.from_frf(d["freqs"], d["H"], n, fs, f_max)
        return J, fs, (d["freqs"], d["H"])
    raise ValueError(f"model {p}: expected 'markov' or 'freqs' and 'H' (found {sorted(d)})")


def _guarded(fn: Callable[[], Any]) -> Any:
    """Run ``fn``; bad input → exit 2, a busy campaign → exit 4."""
    try:
        return fn()
    except TimeoutError as exc:
        _fail(EXIT_BUSY, str(exc))
    except (ValueError, TypeError, KeyError, FileExistsError, OSError) as exc:
        _fail(EXIT_BAD_INPUT, str(exc))


@click.group()
def campaign() -> None:
    """A learning campaign on a machine that exchanges files (see ``milc campaign CMD --help``).

    Exit codes: 0 done, 2 bad input, 3 a guard refused (nothing written), 4 busy.
    """


@campaign.command()
@click.argument("state", type=click.Path(dir_okay=False))
@click.option(
    "--model",
    required=True,
    type=click.Path(dir_okay=False),
    help="Markov parameters or an FRF (.npz: markov | freqs, H; fs; n).",
)
@click.option(
    "--basis",
    "basis",
    required=True,
    type=click.Path(dir_okay=False),
    help='Basis TOML: preset = "psi3" (and shift), or rows and [columns].',
)
@click.option(
    "--config",
    default=None,
    type=click.Path(dir_okay=False),
    help="Learning TOML: We, Wf, Wdf, theta0, [guards], [units].",
)
@click.option("--n", "n", default=None, type=click.IntRange(1), help="Samples per trial.")
@click.option("--force", is_flag=True, help="Replace an existing STATE.")
def init(state: str, model: str, basis: str, config: str | None, n: int | None,
         force: bool) -> None:  # fmt: skip
    """Create the campaign file STATE."""
    from ._campaign import Campaign

    basis_d = _toml(basis, "basis")
    cfg = _toml(config, "config")
    extra = sorted(set(cfg) - {"We", "Wf", "Wdf", "theta0", "guards", "units", "unexcited"})
    if extra:
        _fail(EXIT_BAD_INPUT, f"config {config}: unknown keys {extra}")

    def run() -> Any:
        J, fs, frf = read_model(model, n)
        return Campaign.create(
            state, J, basis_d, fs=fs, We=cfg.get("We", 1.0), Wf=cfg.get("Wf", 0.0),
            Wdf=cfg.get("Wdf", 0.0), guards=cfg.get("guards"), theta0=cfg.get("theta0"),
            unexcited=cfg.get("unexcited", "freeze"), units=cfg.get("units"), frf=frf,
            overwrite=force,
        )  # fmt: skip

    c = _guarded(run)
    click.echo(f"created {state}: basis {c.preset or 'custom'} ({len(c.names)} θ), "
               f"n = {c.n}, fs = {c.fs:g} Hz")  # fmt: skip


@campaign.command()
@click.argument("state", type=click.Path(dir_okay=False))
@click.argument("trial_log", type=click.Path(dir_okay=False))
@click.option(
    "--mapping",
    default=None,
    type=click.Path(dir_okay=False),
    help="Mapping TOML of the log's columns (default: r_<axis>, y_<axis>, f_<axis>, t).",
)
@click.option(
    "--next-reference",
    "next_reference",
    default=None,
    type=click.Path(dir_okay=False),
    help="The next trial's setpoint (a log with r columns; default: the trial's).",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False),
    help="The next feedforward (.csv, .mat or .npz); written only if no guard refuses.",
)
@click.option(
    "--lock-timeout",
    default=30.0,
    show_default=True,
    type=click.FloatRange(0),
    help="Seconds to wait for another process's lock.",
)
def learn(state: str, trial_log: str, mapping: str | None, next_reference: str | None,
          out: str, lock_timeout: float) -> None:  # fmt: skip
    """Learn from TRIAL_LOG and write the next feedforward to --out.

    After a freeze the feedforward is the frozen θ's, after a rollback the best trial's; a
    refused step writes nothing (exit 3): the machine keeps the feedforward it has.
    """
    from . import io
    from ._campaign import Campaign, GuardError

    def run() -> Any:
        c = Campaign.open(state, lock_timeout=lock_timeout)
        log = io.read_trial(trial_log, mapping, fs=c.fs)
        ref = log.reference
        nxt = ref
        if next_reference is not None:
            nxt = io.read_trial(next_reference, mapping, fs=c.fs, output=False).reference
        return c, c.learn(log, ref, next_reference=nxt), nxt

    c, d, nxt = _guarded(run)
    click.echo(f"trial {d.trial}: {d.action}: " + "; ".join(d.reasons))
    if d.refused:
        _fail(EXIT_REFUSED, "; ".join(d.reasons) + f" (nothing written to {out})")
    try:
        f = c.feedforward(nxt)
    except GuardError as exc:
        _fail(EXIT_REFUSED, f"{exc} (nothing written to {out})")
    _guarded(lambda: io.write_feedforward(out, f, c.fs, c.spec.rows))
    click.echo(f"wrote {out}")


@campaign.command()
@click.argument("state", type=click.Path(dir_okay=False))
@click.option(
    "--plot",
    default=None,
    type=click.Path(dir_okay=False),
    help="Write a PNG of the max error per axis and trial.",
)
def status(state: str, plot: str | None) -> None:
    """Print the trials, decisions and θ of STATE."""
    from ._campaign import Campaign

    c = _guarded(lambda: Campaign.open(state))
    click.echo(c.summary())
    if plot is not None:
        _guarded(lambda: _plot(c, plot))
        click.echo(f"wrote {plot}")


def _plot(c: Any, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    h = [d for d in c.history if d.max_error]
    if h:
        k = [d.trial for d in h]
        mx = np.array([d.max_error for d in h])
        for ch in range(mx.shape[1]):
            ax.semilogy(k, mx[:, ch], marker="o", label=f"axis {ch}")
        for d in h:
            if d.action != "learn":
                ax.annotate(d.action, (d.trial, max(d.max_error)), fontsize=7, rotation=60)
        ax.legend()
    ax.set_xlabel("trial")
    ax.set_ylabel("max |e|")
    ax.set_title(str(c.path.name))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


@campaign.command()
@click.argument("state", type=click.Path(dir_okay=False))
@click.option(
    "--to",
    "to",
    default=None,
    type=click.IntRange(0),
    help="Trial whose θ to restore (default: the best trial on the current task).",
)
def rollback(state: str, to: int | None) -> None:
    """Restore an earlier θ of STATE."""
    from ._campaign import Campaign

    d = _guarded(lambda: Campaign.open(state).rollback(to))
    click.echo(f"trial {d.trial}: {d.reasons[0]}")
