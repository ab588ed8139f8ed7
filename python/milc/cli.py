"""The ``milc`` command: ``milc demo``, ``milc reproduce``, ``milc export``, ``milc campaign``,
``milc fleet``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from ._export import LANGS

__all__ = ["main"]


@click.group()
@click.version_option(package_name="milc")
def main() -> None:
    """milc: multivariable iterative learning control with basis functions."""


@main.command()
@click.option(
    "--out",
    default="milc-demo",
    show_default=True,
    type=click.Path(file_okay=False),
    help="Directory for the convergence figure.",
)
@click.option(
    "--seed",
    default=0,
    show_default=True,
    type=click.IntRange(0, 2**64 - 1),
    help="Seed of the plant's measurement noise.",
)
@click.option(
    "--trials",
    default=8,
    show_default=True,
    type=click.IntRange(2, 100),
    help="Trials on the repeated task before the ±5 % setpoint change.",
)
@click.option(
    "--progress/--no-progress",
    default=True,
    show_default=True,
    help="Show a progress bar over the trials.",
)
def demo(out: str, seed: int, trials: int, progress: bool) -> None:
    """MIMO basis ILC with Ψ3 on the realistic virtual wire bonder (under a minute)."""
    from ._demo import run_demo

    try:
        run_demo(out, seed=seed, trials=trials, progress=progress, echo=click.echo)
    except (OSError, ValueError, RuntimeError, MemoryError) as exc:
        click.echo(f"milc demo: error: {exc}", err=True)
        sys.exit(1)


@main.command()
@click.option(
    "--out",
    default="milc-report",
    show_default=True,
    type=click.Path(file_okay=False),
    help="Output directory of the report.",
)
@click.option(
    "--only",
    default=None,
    metavar="NAMES",
    help="Comma-separated experiments (default: all), e.g. b1,iii2_5,v2.",
)
@click.option("--quick", is_flag=True, help="Short trials and coarse sweeps (CI).")
@click.option(
    "--config",
    "config",
    default=None,
    type=click.Path(dir_okay=False),
    help="TOML file overriding the paper's settings.",
)
@click.option("--list", "list_", is_flag=True, help="List the experiments and exit.")
@click.option(
    "--workers",
    default=None,
    type=click.IntRange(1),
    help="Run the sweeps on K local processes (default: serially).",
)
@click.option(
    "--executor",
    "executor",
    default=None,
    metavar="dask://ADDRESS",
    help="Run the sweeps on the Dask cluster whose scheduler is at ADDRESS.",
)
def reproduce(out: str, only: str | None, quick: bool, config: str | None, list_: bool,
              workers: int | None, executor: str | None) -> None:  # fmt: skip
    """Run the paper's experiments; write figures, data, verdicts and report.md to OUT."""
    from .experiments import EXPERIMENTS, ConfigError, RunError, claims_summary, load_config, select
    from .experiments import reproduce as run

    if list_:
        for name, fn in EXPERIMENTS.items():
            click.echo(f"{name:8s} {(fn.__doc__ or '').strip().splitlines()[0]}")
        return
    t0 = time.perf_counter()
    try:
        cfg = load_config(config, quick=quick)
        select(only)
    except (ConfigError, ValueError) as exc:
        click.echo(f"milc reproduce: error: {exc}", err=True)
        sys.exit(2)
    if workers is not None and executor is not None:
        click.echo("milc reproduce: error: --workers and --executor exclude each other", err=True)
        sys.exit(2)
    ex: object = workers
    client = None
    if executor is not None:
        from ._sweep import connect_dask

        try:
            ex, client = connect_dask(executor)
        except (ValueError, OSError, ImportError) as exc:
            click.echo(f"milc reproduce: error: --executor: {exc}", err=True)
            sys.exit(2)
    try:
        results = run(cfg, Path(out), only=only, echo=click.echo, executor=ex)
    except (ConfigError, OSError) as exc:
        click.echo(f"milc reproduce: error: {exc}", err=True)
        sys.exit(2)
    except RunError as exc:
        click.echo(f"milc reproduce: error: {exc} (nothing was written to {out})", err=True)
        sys.exit(1)
    finally:
        if client is not None:
            client.close()
    summary = claims_summary(v for r in results for v in r.verdicts)
    click.echo(f"{summary}; report: {Path(out) / 'report.md'}")
    click.echo(f"elapsed: {time.perf_counter() - t0:.1f} s")


@main.command("export")
@click.option(
    "--basis",
    "basis",
    required=True,
    type=click.Path(dir_okay=False),
    help='Basis TOML: preset = "psi3" (and shift), or rows, channels and [columns]; a '
    "[denominator] table (fs, columns, fixed) makes it rational.",
)
@click.option(
    "--theta",
    "theta",
    default=None,
    type=click.Path(dir_okay=False),
    help="θ file (JSON: names, values, spec_hash; milc.Theta.to_json). Default: zeros.",
)
@click.option(
    "--lang",
    type=click.Choice(LANGS),
    default="c",
    show_default=True,
    help="C99 (PREFIX.h, PREFIX.c) or a no_std Rust module (PREFIX.rs).",
)
@click.option(
    "--out", required=True, type=click.Path(file_okay=False), help="Folder for the files."
)
@click.option(
    "--prefix",
    default="milc",
    show_default=True,
    help="Names the files, the C functions and macros, or the Rust module.",
)
def export_code(basis: str, theta: str | None, lang: str, out: str, prefix: str) -> None:
    """Write the feedforward f = Ψ(r)θ as real-time code for a controller (exit 2: bad input,
    nothing written)."""
    from ._export import export, read_basis_file
    from ._theta import basis_names

    try:
        spec, den = read_basis_file(basis)
        th: object = theta
        if theta is None:
            th = dict.fromkeys(basis_names(spec, den), 0.0)
        files = export(spec, th, lang, out, prefix, denominator=den)
    except (ValueError, TypeError, KeyError, OSError) as exc:
        click.echo(f"milc export: error: {exc}", err=True)
        sys.exit(2)
    for f in files:
        click.echo(str(f))


from ._campaign_cli import campaign  # noqa: E402  (milc campaign init|learn|status|rollback)

main.add_command(campaign)

from ._fleet_cli import fleet  # noqa: E402  (milc fleet summarize|check)

main.add_command(fleet)


if __name__ == "__main__":  # pragma: no cover
    main()
