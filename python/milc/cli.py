"""The ``milc`` command: ``milc demo``, ``milc reproduce`` and ``milc campaign``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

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
def reproduce(out: str, only: str | None, quick: bool, config: str | None, list_: bool) -> None:
    """Run the paper's experiments; write figures, data, verdicts and report.md to OUT."""
    from .experiments import EXPERIMENTS, ConfigError, RunError, load_config, select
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
    try:
        results = run(cfg, Path(out), only=only, echo=click.echo)
    except (ConfigError, OSError) as exc:
        click.echo(f"milc reproduce: error: {exc}", err=True)
        sys.exit(2)
    except RunError as exc:
        click.echo(f"milc reproduce: error: {exc} (nothing was written to {out})", err=True)
        sys.exit(1)
    n_ok = sum(v.reproduced for r in results for v in r.verdicts)
    n_all = sum(len(r.verdicts) for r in results)
    click.echo(f"{n_ok} of {n_all} claims reproduced; report: {Path(out) / 'report.md'}")
    click.echo(f"elapsed: {time.perf_counter() - t0:.1f} s")


from ._campaign_cli import campaign  # noqa: E402  (milc campaign init|learn|status|rollback)

main.add_command(campaign)


if __name__ == "__main__":  # pragma: no cover
    main()
