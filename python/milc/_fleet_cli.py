"""``milc fleet``: a fleet's campaigns as a prior (summarize) and one machine's health (check).

Exit codes: 0 done (``check``: healthy), 2 bad input (a file, an option), 3 ``check``: an
outlier (the parameters that make it are named).
"""

from __future__ import annotations

import sys
from typing import NoReturn

import click

from ._campaign_cli import EXIT_BAD_INPUT, EXIT_REFUSED
from ._fleet import FALSE_ALARM
from ._milc import DEFAULT_SHRINKAGE

__all__ = ["EXIT_OUTLIER", "fleet"]

#: ``milc fleet check``: the machine is an outlier of its fleet.
EXIT_OUTLIER = EXIT_REFUSED


def _fail(msg: str) -> NoReturn:
    click.echo(f"milc fleet: error: {msg}", err=True)
    sys.exit(EXIT_BAD_INPUT)


@click.group()
def fleet() -> None:
    """A fleet of machines of one type: what they learnt, as the prior and the health check
    of the next one (see ``milc fleet CMD --help``).

    Exit codes: 0 done (check: healthy), 2 bad input, 3 check: an outlier.
    """


@fleet.command()
@click.argument("states", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option(
    "--out", required=True, type=click.Path(dir_okay=False), help="The prior file (JSON)."
)
@click.option(
    "--shrinkage",
    default=None,
    type=click.FloatRange(0.0, 1.0),
    help=f"Shrinkage λ of the correlation toward the identity (default {DEFAULT_SHRINKAGE:g}).",
)
def summarize(states: tuple[str, ...], out: str, shrinkage: float | None) -> None:
    """The robust prior (median, MAD-scaled spread, shrunk correlation) of the θ the campaign
    files STATES learnt, all of one basis, written to OUT; in the fleet's units (θ times each
    machine's commissioning factors) when every campaign has them."""
    from ._fleet import FleetPrior

    kw = {} if shrinkage is None else {"shrinkage": shrinkage}
    try:
        prior = FleetPrior.from_campaigns(states, **kw)
        prior.save(out)
    except (ValueError, TypeError, OSError) as exc:
        _fail(str(exc))
    click.echo(f"wrote {out}: {len(prior.names)} θ from {prior.machines} machines")
    for name, m, s in zip(prior.names, prior.mean, prior.std, strict=True):
        click.echo(f"  {name}: {m:.6g} ± {s:.3g}")


@fleet.command()
@click.argument("state", type=click.Path(dir_okay=False))
@click.option(
    "--prior",
    "prior",
    required=True,
    type=click.Path(dir_okay=False),
    help="The fleet's prior (milc fleet summarize).",
)
@click.option(
    "--false-alarm",
    "false_alarm",
    default=FALSE_ALARM,
    show_default=True,
    type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True),
    help="Rate at which a healthy machine is flagged.",
)
def check(state: str, prior: str, false_alarm: float) -> None:
    """Compare the θ the campaign STATE learnt with its fleet's prior: exit 0 healthy,
    3 an outlier (naming the parameters). θ is compared in the fleet's units: times the
    machine's commissioning factors where the campaign has them (campaign init --factors)."""
    from ._campaign import Campaign
    from ._fleet import FleetPrior
    from ._theta import basis_digest

    try:
        p = FleetPrior.load(prior)
        c = Campaign.open(state)
        p.check_spec_hash(basis_digest(c.spec), f"prior {prior}")
        res = p.check(c.fleet_theta, false_alarm=false_alarm)
    except (ValueError, TypeError, OSError) as exc:
        _fail(str(exc))
    click.echo(f"{state}: {res.summary()}")
    if not res.healthy:
        sys.exit(EXIT_OUTLIER)
