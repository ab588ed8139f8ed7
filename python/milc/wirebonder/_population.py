"""A fleet of virtual wire bonders: the manufacturing spread of :class:`Params`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._validate import as_int, as_seed
from ._params import AB383_LIKE, Params

__all__ = ["SPREAD", "population"]

#: The default manufacturing spread, one standard deviation per parameter: ``"rel"`` scales
#: the nominal value by ``1 + σ·z``, ``"abs"`` adds ``σ·z`` (z standard normal, truncated at
#: ±3). Why each value is what it is: see :func:`population`.
SPREAD: dict[str, tuple[str, float]] = {
    "m1": ("rel", 0.02),
    "m2": ("rel", 0.02),
    "m3": ("rel", 0.03),
    "i3xx": ("rel", 0.05),
    "b32y": ("rel", 0.05),
    "b32z": ("rel", 0.05),
    "kx_mismatch": ("abs", 0.03),
    "ky_mismatch": ("abs", 0.03),
    "kz_mismatch": ("abs", 0.03),
    "mode_x": ("rel", 0.05),
    "mode_y": ("rel", 0.05),
    "mode_z": ("rel", 0.05),
    "mode_zeta": ("rel", 0.2),
    "kvx": ("rel", 0.15),
    "kvy": ("rel", 0.15),
    "kvz": ("rel", 0.15),
    "fcx": ("rel", 0.2),
    "fcy": ("rel", 0.2),
    "fcz": ("rel", 0.2),
    "k_gamma": ("rel", 0.05),
    "k_gamma2": ("rel", 0.1),
    "k_gamma3": ("rel", 0.1),
    "delay_samples": ("abs", 0.1),
}

_TRUNCATE = 3.0  # the normal draws are clipped to ±3σ
_REL_MAX = 1 / _TRUNCATE  # a relative σ below this keeps every value positive


def _spread(spread: Mapping[str, Any] | None) -> dict[str, tuple[str, float]]:
    table = dict(SPREAD)
    if spread is None:
        return table
    if not isinstance(spread, Mapping):
        raise TypeError(
            f"spread: expected a mapping of parameter names to σ, got {type(spread).__name__}"
        )
    for name, sigma in spread.items():
        if name not in table:
            raise ValueError(
                f"spread: {name!r} is not a spread parameter; expected some of {list(SPREAD)}"
            )
        if isinstance(sigma, bool) or not isinstance(sigma, (int, float, np.number)):
            raise TypeError(f"spread[{name!r}]: expected a number, got {type(sigma).__name__}")
        kind = table[name][0]
        hi = _REL_MAX if kind == "rel" else math.inf
        if not (math.isfinite(sigma) and 0 <= sigma < hi):
            bound = f"0 <= σ < {hi:.4g} (values stay positive)" if kind == "rel" else "σ >= 0"
            raise ValueError(f"spread[{name!r}]: expected {bound}, got {sigma!r}")
        table[name] = (kind, float(sigma))
    return table


def population(
    n: int,
    spread: Mapping[str, float] | None = None,
    seed: int | None = None,
    base: Params = AB383_LIKE,
) -> list[Params]:
    """``n`` wire bonders as built: ``base`` with a manufacturing spread of its parameters.

    Parameters
    ----------
    n : int
        Number of machines (>= 1).
    spread : mapping, optional
        Standard deviations that replace those of :data:`SPREAD` for the parameters named
        (``{"m3": 0.05, "delay_samples": 0.0}``); the kind (relative or absolute) stays.
    seed : int, optional
        Seed of the draws (None: fresh entropy).
    base : Params, default AB383_LIKE
        The nominal machine the fleet scatters around (its ``*_on`` switches are kept).

    Returns
    -------
    list of Params
        One per machine; machine ``i`` is the same for a given ``seed`` whatever ``n`` and
        ``spread`` of the other parameters.

    Raises
    ------
    TypeError
        ``n`` not an integer, ``spread`` not a mapping of numbers.
    ValueError
        ``n`` < 1, an unknown parameter in ``spread``, a negative σ, or a relative σ of 1/3
        or more (the truncated draws would reach zero).

    Notes
    -----
    Each parameter of :data:`SPREAD` is drawn independently: a relative one as
    ``nominal·(1 + σ·z)``, an absolute one as ``nominal + σ·z``, with ``z`` standard normal
    truncated at ±3σ (so ±3σ is the tolerance band a supplier would state). Draws come in
    the order of :data:`SPREAD`, one row of standard normals per machine, so changing a σ
    rescales that parameter's draws only. The defaults (illustrative, as the machine is):

    - masses ``m1``, ``m2`` 2 %, ``m3`` 3 %: machined carriages vary little, the bond head
      carries a transducer and capillary that differ by variant; ``i3xx``, ``b32y``,
      ``b32z`` 5 %: the rocker's centre of mass moves with those parts;
    - motor constants 3 % absolute on ``kx/ky/kz_mismatch`` (the plant's K against the
      datasheet's): linear-motor datasheets state ±10 % on the force constant (magnet
      remanence, air gap), i.e. about 3σ;
    - flexible-mode frequencies 5 % (joint preload, assembly), modal damping 20 % (the least
      repeatable property of a structure);
    - viscous friction 15 %, Coulomb friction 20 % (bearing preload, lubrication, cable
      drag: friction is the parameter that varies most between machines);
    - pivot stiffness: linear 5 % (a flexure's geometry), the nonlinear terms 10 %;
    - input delay 0.1 sample absolute (amplifier and processing latency), clipped at 0.

    Examples
    --------
    >>> from milc import wirebonder as W
    >>> fleet = W.population(3, seed=0)
    >>> [round(p.m1, 4) for p in fleet]
    [1.203, 1.2084, 1.235]
    >>> W.population(5, seed=0)[:3] == fleet
    True
    """
    n = as_int("n", n, 1)
    if not isinstance(base, Params):
        raise TypeError(f"base: expected milc.wirebonder.Params, got {type(base).__name__}")
    table = _spread(spread)
    seed = as_seed("seed", seed)
    rng = np.random.default_rng(seed)
    nominal = base.as_dict()
    out = []
    for _ in range(n):
        z = np.clip(rng.standard_normal(len(table)), -_TRUNCATE, _TRUNCATE)
        over: dict[str, float] = {}
        for zk, (name, (kind, sigma)) in zip(z, table.items(), strict=True):
            v0 = float(nominal[name])
            v = v0 * (1 + sigma * zk) if kind == "rel" else v0 + sigma * zk
            over[name] = max(v, 0.0) if name == "delay_samples" else v
        out.append(base.replace(**over))
    return out
