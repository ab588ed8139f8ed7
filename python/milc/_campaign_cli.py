"""``milc campaign``: a learning campaign driven by files (init, learn, status, rollback, set).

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

from ._export import LANGS

__all__ = ["CAUSAL_SHARE", "EXIT_BAD_INPUT", "EXIT_BUSY", "EXIT_REFUSED", "campaign", "read_model"]

EXIT_BAD_INPUT, EXIT_REFUSED, EXIT_BUSY = 2, 3, 4

#: A model file without ``start`` holds a causal response (``markov[..., 0]`` is lag 0): it
#: is refused when less than this share of its energy lies in the first half of its lags —
#: an acausal response saved without its start, whose lag 0 is elsewhere.
CAUSAL_SHARE = 0.9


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
    """The model J and fs from a model file; the third item is the FRF or None.

    The file is an ``.npz`` of either Markov parameters — ``markov`` (ny, nu, L), the
    impulse response of the process sensitivity J in output units per input unit
    (``markov[i, j, k] = h_ij(start + k)``, IV.1–IV.2), ``fs`` (Hz), ``n`` (samples per
    trial, or ``--n``) and ``start``, the lag of ``markov[..., 0]`` (0 for a causal
    response, < 0 for an acausal one as :meth:`milc.BlockToeplitz.from_frf` gives; without it
    the response must be causal: one whose energy is not concentrated in the first half of
    its lags (:data:`CAUSAL_SHARE`) is refused) — or of an FRF: ``freqs`` (Hz), complex
    ``H`` (ny, nu, F), ``fs``, ``n``, optional ``f_max``.
    """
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
        markov = np.asarray(d["markov"])
        if "start" not in d and markov.ndim in (1, 3) and markov.size:
            energy = np.sum(np.abs(markov.reshape(-1, markov.shape[-1])) ** 2, axis=0)
            total = float(np.sum(energy))
            share = float(np.sum(energy[: (energy.size + 1) // 2])) / total if total else 1.0
            if share < CAUSAL_SHARE:
                raise ValueError(
                    f"model {p}: no 'start' given, so markov[..., 0] is lag 0 of a causal "
                    f"response, but only {share:.0%} of its energy lies in the first half of "
                    f"its lags (peak at index {int(np.argmax(energy))}): an acausal response "
                    "saved without its start? Save 'start', the lag of markov[..., 0] "
                    "(BlockToeplitz.start; 0 for a causal response)"
                )
        start = as_int(f"model {p}: start", d["start"][()]) if "start" in d else 0
        return BlockToeplitz(markov, n, start), fs, None
    if "freqs" in d and "H" in d:
        f_max = float(d["f_max"]) if "f_max" in d else None
        J = BlockToeplitz.from_frf(d["freqs"], d["H"], n, fs, f_max)
        return J, fs, (d["freqs"], d["H"])
    raise ValueError(f"model {p}: expected 'markov' or 'freqs' and 'H' (found {sorted(d)})")


def _guarded(fn: Callable[[], Any]) -> Any:
    """Run ``fn``; a refused feedforward → exit 3, bad input → exit 2, busy → exit 4."""
    from ._campaign import GuardError

    try:
        return fn()
    except TimeoutError as exc:
        _fail(EXIT_BUSY, str(exc))
    except GuardError as exc:
        _fail(EXIT_REFUSED, str(exc))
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
    help="Markov parameters or an FRF (.npz: markov, start | freqs, H; fs; n).",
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
    help="Learning TOML: We, Wf, Wdf, theta0, unexcited, rtol, [guards], [units].",
)
@click.option("--n", "n", default=None, type=click.IntRange(1), help="Samples per trial.")
@click.option(
    "--prior",
    "prior",
    default=None,
    type=click.Path(dir_okay=False),
    help="A fleet prior (milc fleet summarize): learn with it, start from its mean.",
)
@click.option(
    "--prior-weight",
    "prior_weight",
    default=1.0,
    show_default=True,
    type=float,
    help="The weight of the prior's term in every update.",
)
@click.option(
    "--factors",
    "factors",
    default=None,
    type=click.Path(dir_okay=False),
    help="Commissioning factors TOML (input row or θ name = factor, e.g. x = 1.012): θ times "
    "them is in the fleet's units; learn with the prior rescaled to the machine.",
)
@click.option("--force", is_flag=True, help="Replace an existing STATE.")
def init(state: str, model: str, basis: str, config: str | None, n: int | None,
         prior: str | None, prior_weight: float, factors: str | None,
         force: bool) -> None:  # fmt: skip
    """Create the campaign file STATE (every basis term is parsed here)."""
    from ._campaign import Campaign, CampaignConfig
    from ._fleet import FleetPrior

    basis_d = _toml(basis, "basis")
    cfg_d = _toml(config, "config")
    factors_d = None if factors is None else _toml(factors, "factors")

    def run() -> Any:
        cfg = CampaignConfig.from_dict(cfg_d, f"config {config}")
        J, fs, frf = read_model(model, n)
        p = None if prior is None else FleetPrior.load(prior)
        return Campaign.create(state, J, basis_d, fs=fs, frf=frf, overwrite=force, prior=p,
                               prior_weight=prior_weight, factors=factors_d,
                               **cfg.kwargs())  # fmt: skip

    c = _guarded(run)
    click.echo(f"created {state}: basis {c.preset or 'custom'} ({len(c.names)} θ), "
               f"n = {c.n}, fs = {c.fs:g} Hz")  # fmt: skip


def _reference(path: str, mapping: str | None, fs: float) -> Any:
    from . import io as mio

    return mio.read_trial(path, mapping, fs=fs, output=False).reference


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
    "--number",
    default=None,
    type=click.IntRange(0),
    help="The machine's number of this trial (default: the last one's + 1).",
)
@click.option(
    "--lock-timeout",
    default=30.0,
    show_default=True,
    type=float,
    help="Seconds to wait for another process's lock.",
)
def learn(state: str, trial_log: str, mapping: str | None, next_reference: str | None,
          out: str, number: int | None, lock_timeout: float) -> None:  # fmt: skip
    """Learn from TRIAL_LOG and write the next feedforward to --out.

    The decision and the feedforward file commit together. After a freeze the feedforward
    is the frozen θ's, after a rollback the best trial's; a refused trial writes nothing
    (exit 3): the machine keeps the feedforward it has.
    """
    from . import io as mio
    from ._campaign import Campaign
    from ._campaign._facade import check_out

    def run() -> Any:
        c = Campaign.open(state, lock_timeout=lock_timeout)
        check_out(out, [state, trial_log, next_reference])
        log = mio.read_trial(trial_log, mapping, fs=c.fs)
        ref = log.reference
        nxt = ref if next_reference is None else _reference(next_reference, mapping, c.fs)
        return c.learn(log, ref, next_reference=nxt, out=out, number=number)

    d = _guarded(run)
    click.echo(f"trial {d.trial} (decision {d.decision}): {d.action}: " + "; ".join(d.reasons))
    if d.refused:
        _fail(EXIT_REFUSED, "; ".join(d.reasons) + f" (nothing written to {out})")
    click.echo(f"wrote {out}")


@campaign.command()
@click.argument("state", type=click.Path(dir_okay=False))
@click.option(
    "--plot",
    default=None,
    type=click.Path(dir_okay=False),
    help="Write a PNG of the max error per axis and machine trial, decisions marked.",
)
def status(state: str, plot: str | None) -> None:
    """Print the policy state, the decisions and θ of STATE."""
    from ._campaign import Campaign

    c = _guarded(lambda: Campaign.open(state))
    click.echo(c.summary())
    if plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig = _guarded(lambda: c.plot(plot))
        plt.close(fig)
        click.echo(f"wrote {plot}")


def _target(to: str) -> dict[str, Any]:
    """``--to``: ``trial:K``, ``decision:K``, ``best`` or ``start`` → rollback's keywords."""
    if to == "best":
        return {}
    if to == "start":
        return {"k": -1}
    kind, _, num = to.partition(":")
    if kind in ("trial", "decision") and num.isdigit():
        return {"trial" if kind == "trial" else "k": int(num)}
    raise ValueError(f"--to: expected trial:K, decision:K, best or start, got {to!r}")


@campaign.command()
@click.argument("state", type=click.Path(dir_okay=False))
@click.option(
    "--to",
    "to",
    default="best",
    show_default=True,
    help="Whose θ to restore: trial:K (the θ machine trial K ran with), decision:K, best "
    "(the best trial's on the current task) or start (θ_0).",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False),
    help="Write the restored θ's feedforward here: the machine must run it next.",
)
@click.option(
    "--reference",
    default=None,
    type=click.Path(dir_okay=False),
    help="The next trial's setpoint (a log with r columns; default: the one the last learn "
    "wrote its feedforward for).",
)
@click.option("--mapping", default=None, type=click.Path(dir_okay=False),
              help="Mapping TOML of the --reference log's columns.")  # fmt: skip
def rollback(state: str, to: str, out: str, reference: str | None, mapping: str | None) -> None:
    """Restore an earlier θ of STATE and write its feedforward to --out (committed together).

    The restored θ is pinned: the next trial, run with it, becomes the best that growth is
    measured against; frozen learning resumes; the step factor is kept (see ``set``).
    """
    from ._campaign import Campaign

    def run() -> Any:
        c = Campaign.open(state)
        ref = None if reference is None else _reference(reference, mapping, c.fs)
        return c.rollback(**_target(to), out=out, reference=ref)

    d = _guarded(run)
    click.echo(f"decision {d.decision}: {d.reasons[0]}")
    click.echo(f"wrote {out}")


@campaign.command(name="export")
@click.argument("state", type=click.Path(dir_okay=False))
@click.option(
    "--out", required=True, type=click.Path(file_okay=False), help="Folder for the files."
)
@click.option(
    "--lang",
    type=click.Choice(LANGS),
    default="c",
    show_default=True,
    help="C99 (PREFIX.h, PREFIX.c) or a no_std Rust module (PREFIX.rs).",
)
@click.option(
    "--prefix",
    default="milc",
    show_default=True,
    help="Names the files, the C functions and macros, or the Rust module.",
)
def export_(state: str, out: str, lang: str, prefix: str) -> None:
    """Write STATE's basis as real-time code (milc export) with its current θ as the
    default, and the θ file PREFIX.theta.json beside it (the spec hash the code checks)."""
    from ._campaign import Campaign
    from ._export import export

    def run() -> list[Any]:
        c = Campaign.open(state)
        files = export(c.spec, c.theta, lang, out, prefix)
        return [*files, c.write_theta(Path(out) / f"{prefix}.theta.json")]

    for f in _guarded(run):
        click.echo(str(f))


@campaign.command(name="set")
@click.argument("state", type=click.Path(dir_okay=False))
@click.argument("settings", nargs=-1, required=True)
def set_(state: str, settings: tuple[str, ...]) -> None:
    """Change the step factor or guard settings of STATE: SETTINGS are KEY=VALUE in TOML
    syntax, e.g. ``step=1``, ``growth=3``, ``amplitude=[60, 30, 1]``, ``model=false`` (a
    guard off). Recorded as a decision."""
    from ._campaign import Campaign

    def run() -> Any:
        kw = _settings(settings)
        return Campaign.open(state).set(**kw)

    d = _guarded(run)
    click.echo(f"decision {d.decision}: {d.reasons[0]}")


def _settings(items: tuple[str, ...]) -> dict[str, Any]:
    """``KEY=VALUE`` items (TOML values; ``false`` switches a guard off) as keywords."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    out: dict[str, Any] = {}
    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or not key.isidentifier():
            raise ValueError(f"setting {item!r}: expected KEY=VALUE, e.g. step=1")
        try:
            v = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise ValueError(f"setting {item!r}: {value!r} is not a TOML value") from None
        out[key] = None if v is False else v
    return out
