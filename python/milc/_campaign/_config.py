"""A campaign's settings, one type for the API (:meth:`Campaign.create`) and the command line
(``milc campaign init --config learn.toml``), and the basis it learns."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Literal

from .._builder import BasisSpec
from .._milc import UNEXCITED
from .._validate import as_choice
from ._guards import Guards

__all__ = ["CampaignConfig", "basis_spec_from"]


@dataclass(frozen=True)
class CampaignConfig:
    """The learning settings of a campaign: the keyword arguments of
    :meth:`Campaign.create` and the keys of ``milc campaign init --config learn.toml``.

    Parameters
    ----------
    We, Wf, Wdf : float, (c,) or (n, c)
        The weights of (II.4), as in :class:`milc.BasisILC`.
    guards : Guards or mapping
        The guard settings (a ``[guards]`` table; default :class:`Guards`).
    theta0 : array, Theta or mapping, optional
        θ of the first trial (default zeros: feedback only); a ``[theta0]`` table of
        name = value.
    unexcited : {"freeze", "raise"}
        As in :class:`milc.BasisILC`.
    rtol : float, optional
        As in :class:`milc.BasisILC` (None: its default).
    units : mapping, optional
        The unit of each channel by name, outputs and inputs (``{"x": "m", "rz": "rad",
        "fx": "N"}``; ``"y"`` or ``"e"`` for every output, ``"f"`` for every input): the
        status figure labels its axes with them and draws one panel per output unit.

    Examples
    --------
    >>> import milc
    >>> cfg = milc.CampaignConfig.from_dict({"Wf": 1e-9, "rtol": 1e-10, "guards": {"growth": 3}})
    >>> cfg.rtol, cfg.guards.growth
    (1e-10, 3.0)
    """

    We: Any = 1.0
    Wf: Any = 0.0
    Wdf: Any = 0.0
    guards: Guards = field(default_factory=Guards)
    theta0: Any = None
    unexcited: Literal["freeze", "raise"] = "freeze"
    rtol: float | None = None
    units: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        g = self.guards
        if g is None:
            g = Guards()
        elif not isinstance(g, Guards):
            g = Guards.from_dict(g)
        object.__setattr__(self, "guards", g)
        as_choice("unexcited", self.unexcited, UNEXCITED)
        units = {} if self.units is None else self.units
        if not isinstance(units, Mapping) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in units.items()
        ):
            raise TypeError(f"units: expected a table of channel = unit, got {self.units!r}")
        object.__setattr__(self, "units", dict(units))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "config") -> CampaignConfig:
        """The settings of a learning TOML file.

        Parameters
        ----------
        d : mapping
            Keys of the parameters (e.g. a parsed ``learn.toml``).
        source : str
            What ``d`` came from, for the error message.

        Returns
        -------
        CampaignConfig

        Raises
        ------
        ValueError
            Unknown keys (named, with the known ones), or a bad value.
        TypeError
            A value of the wrong kind.

        Examples
        --------
        >>> import milc
        >>> milc.CampaignConfig.from_dict({"Wf": 1e-9, "units": {"x": "m"}}).units
        {'x': 'm'}
        """
        known = [f.name for f in fields(cls)]
        extra = sorted(set(d) - set(known))
        if extra:
            raise ValueError(f"{source}: unknown keys {extra}; known are {known}")
        return cls(**dict(d))

    def kwargs(self) -> dict[str, Any]:
        """The settings as the keyword arguments of :meth:`Campaign.create`.

        Returns
        -------
        dict
            ``We``, ``Wf``, ``Wdf``, ``guards``, ``theta0``, ``unexcited``, ``rtol`` and
            ``units``.

        Examples
        --------
        >>> import milc
        >>> kw = milc.CampaignConfig(Wf=1e-9).kwargs()
        >>> sorted(kw), kw["Wf"]
        (['Wdf', 'We', 'Wf', 'guards', 'rtol', 'theta0', 'unexcited', 'units'], 1e-09)
        """
        return {f.name: getattr(self, f.name) for f in fields(self)}


def basis_spec_from(basis: Any) -> tuple[BasisSpec, str | None]:
    """A :class:`milc.BasisSpec` and the preset's name (or None) from a basis definition: a
    preset name (``"psi3"``), a ``BasisSpec``, or the plain data
    :meth:`BasisSpec.from_dict` reads (the form of a basis TOML file)."""
    if isinstance(basis, BasisSpec):
        return basis, None
    if isinstance(basis, str):
        basis = {"preset": basis}
    if not isinstance(basis, Mapping):
        raise TypeError(
            "basis: expected a preset name, a milc.BasisSpec or a mapping, got "
            f"{type(basis).__name__}"
        )
    preset = basis.get("preset")
    return BasisSpec.from_dict(basis), None if preset is None else str(preset)
