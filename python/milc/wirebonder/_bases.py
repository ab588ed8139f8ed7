"""The paper's wire-bonder basis sets (III.1–III.13, V.2–V.8), each one table.

Every preset is a table of columns: the θ name, the term the column puts on each input row,
and the physical parameter it estimates. The evaluation (:func:`basis`, through the generic
:class:`milc.BasisSpec`), the names (:func:`basis_names`) and the plant's true θ
(:meth:`milc.wirebonder.WireBonder.true_theta`) all read these tables.

Rows are the plant inputs ``fx, fy, fz`` = ``[Fx, Fy, a·Fz]`` in force mode (the third is the
torque about the pivot in N·m, the left-hand side of A.1) or ``[Ix, Iy, Iz]`` in current
mode (``psi_m``, ``psi_l``; V.2). The reference is ``[rx, ry, rz]`` (channels x, y, z); the
pivot angle is γ = −z/l and the coupling terms are (III.5)::

    p = r̈γ sin rγ + ṙγ² cos rγ        q = r̈γ cos rγ − ṙγ² sin rγ
    v = r̈y sin rγ − g cos rγ            w = r̈y cos rγ + g sin rγ
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .. import _milc
from .._basis import Basis
from .._builder import BasisBuilder, BasisSpec, register_presets
from .._errors import InvalidArgumentError
from .._validate import as_real
from ..reference import Reference
from ._params import AB383_LIKE

__all__ = ["BASIS_NAMES", "PRESETS", "Column", "Preset", "basis", "basis_builder", "basis_names",
           "basis_spec", "constants"]  # fmt: skip

#: The input rows of every wire-bonder basis.
ROWS = ("fx", "fy", "fz")
#: The reference channels the terms use.
CHANNELS = ("x", "y", "z")
#: Derived signals: the pivot angle γ = −z/l and its derivatives, the coupling terms (III.5).
DEFINITIONS: tuple[tuple[str, str], ...] = (
    *((f"{o}_gamma", f"-{o}_z/l") for o in ("pos", "vel", "acc", "jerk", "snap")),
    ("sin_gamma", "sin(pos_gamma)"),
    ("cos_gamma", "cos(pos_gamma)"),
    ("p", "acc_gamma*sin_gamma + vel_gamma^2*cos_gamma"),
    ("q", "acc_gamma*cos_gamma - vel_gamma^2*sin_gamma"),
    ("v", "acc_y*sin_gamma - g*cos_gamma"),
    ("w", "acc_y*cos_gamma + g*sin_gamma"),
)


@dataclass(frozen=True)
class Column:
    """One basis column: θ name, term per row, and the physical parameter it estimates (an
    expression over the plant's physical parameters, see
    :meth:`~milc.wirebonder.WireBonder.physical_parameters`; None: no physical counterpart
    in a model with flexible modes, 0 in the rigid-body model).

    Parameters
    ----------
    name : str
        The θ name of the column.
    terms : tuple of (str, str)
        ``(row, term)`` pairs: the term (an expression over the reference's derivatives and
        the derived signals) the column puts on each input row it acts on.
    parameter : str or None
        The physical parameter the column estimates.

    Examples
    --------
    >>> from milc.wirebonder import PRESETS
    >>> PRESETS["psi1"].columns[0]
    Column(name='m1+m2+m3', terms=(('fx', 'acc_x'),), parameter='mx')
    """

    name: str
    terms: tuple[tuple[str, str], ...]
    parameter: str | None


@dataclass(frozen=True)
class Preset:
    """A named basis set of the paper: its columns, the equations it implements, and how θ
    relates to a column's physical parameter on a row (``theta``, a template in ``{param}``
    and the row's axis ``{ax}``).

    Parameters
    ----------
    name : str
        The preset's name (a key of :data:`PRESETS`).
    equations : str
        The paper's equations it implements, e.g. ``"III.12"``.
    input : {"force", "current"}
        What its rows are: forces (A.1) or motor currents (V.2).
    columns : tuple of Column
        The columns in θ order.
    theta : str
        θ of a column from its physical parameter ``{param}`` on a row of axis ``{ax}``.

    Examples
    --------
    >>> from milc.wirebonder import PRESETS
    >>> p = PRESETS["psi2"]
    >>> p.equations, p.input, len(p.columns)
    ('III.10–III.11', 'force', 9)
    """

    name: str
    equations: str
    input: str
    columns: tuple[Column, ...]
    theta: str = "{param}"

    @property
    def names(self) -> tuple[str, ...]:
        """The column names in θ order.

        Examples
        --------
        >>> from milc.wirebonder import PRESETS
        >>> PRESETS["psi1"].names
        ('m1+m2+m3', 'm2+m3', 'm3*b32y', 'm3*b32z', 'I', 'kgamma')
        """
        return tuple(c.name for c in self.columns)


def _col(name: str, parameter: str | None, **terms: str) -> Column:
    return Column(name, tuple(terms.items()), parameter)


def _scaled(cols: tuple[Column, ...], scale: Mapping[str, str]) -> tuple[Column, ...]:
    """The columns with each row's term divided by that row's scale (currents, V.2)."""
    return tuple(
        Column(c.name, tuple((r, f"({t})/({scale[r]})") for r, t in c.terms), c.parameter)
        for c in cols
    )


_X = (_col("m1+m2+m3", "mx", fx="acc_x"),)
_XV = (*_X, _col("kvx", "kvx", fx="vel_x"))
_Y = (_col("m2+m3", "my", fy="acc_y"),)
_YV = (*_Y, _col("kvy", "kvy", fy="vel_y"))
_COUPLED = (_col("m3*b32y", "m3*b32y", fy="p", fz="v"), _col("m3*b32z", "m3*b32z", fy="q", fz="w"))
_Z1 = (_col("I", "inertia", fz="acc_gamma"), _col("kgamma", "k_gamma", fz="pos_gamma"))
_Z2 = (_col("I", "inertia", fz="acc_gamma"), _col("kvz", "kvz", fz="vel_gamma"),
       _col("kgamma", "k_gamma", fz="pos_gamma"))  # fmt: skip
_Z3 = (_col("I", "inertia", fz="acc_gamma"), _col("kvz", "kvz", fz="vel_gamma"),
       _col("kgamma0", "k_gamma0", fz="1"), _col("kgamma", "k_gamma", fz="pos_gamma"),
       _col("kgamma2", "k_gamma2", fz="pos_gamma^2"),
       _col("kgamma3", "k_gamma3", fz="pos_gamma^3"))  # fmt: skip
_PSI2 = (*_XV, *_YV, *_COUPLED, *_Z2)

#: Every preset, by name, in the paper's order.
PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("siso", "III.1–III.4", "force", (
            *_X, *_Y, _col("m3*b32y[y]", "m3*b32y", fy="p"), _col("m3*b32z[y]", "m3*b32z", fy="q"),
            *_Z1, _col("m3*b32y[z]", "m3*b32y", fz="v"), _col("m3*b32z[z]", "m3*b32z", fz="w"),
        )),
        Preset("psi1", "III.6–III.9", "force", (*_X, *_Y, *_COUPLED, *_Z1)),
        Preset("psi2", "III.10–III.11", "force", _PSI2),
        Preset("psi3", "III.12", "force", (*_XV, *_YV, *_COUPLED, *_Z3)),
        Preset("psi4", "III.13", "force", (
            _col("snap_x", None, fx="snap_x"), *_XV, _col("snap_y", None, fy="snap_y"), *_YV,
            *_COUPLED, _col("snap_z", None, fz="snap_z"), *_Z3,
        )),
        Preset("psi_m", "V.2–V.4", "current",
               _scaled(_PSI2, {"fx": "Kx", "fy": "Ky", "fz": "a*Kz"}),
               theta="({param})*nominal_{ax}/gain_{ax}"),
        Preset("psi_l", "V.6–V.8", "current", (
            _col("(m1+m2+m3)/Kx", "mx", fx="acc_x"), _col("kvx/Kx", "kvx", fx="vel_x"),
            _col("(m2+m3)/Ky", "my", fy="acc_y"), _col("kvy/Ky", "kvy", fy="vel_y"),
            _col("m3*b32y/Ky", "m3*b32y", fy="p"), _col("m3*b32z/Ky", "m3*b32z", fy="q"),
            _col("m3*b32y/(a*Kz)", "m3*b32y", fz="v"), _col("m3*b32z/(a*Kz)", "m3*b32z", fz="w"),
            _col("I/(a*Kz)", "inertia", fz="acc_gamma"), _col("kvz/(a*Kz)", "kvz", fz="vel_gamma"),
            _col("kgamma/(a*Kz)", "k_gamma", fz="pos_gamma"),
        ), theta="({param})/gain_{ax}"),
    )
}  # fmt: skip

#: The names of the presets.
BASIS_NAMES = tuple(PRESETS)


def preset(name: Any) -> Preset:
    """The preset called ``name``; ValueError listing the names otherwise."""
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"name: unknown basis {name!r}; expected one of {list(BASIS_NAMES)}")
    return PRESETS[name]


def basis_names(name: str) -> tuple[str, ...]:
    """Column names of basis ``name`` in θ order (without evaluating anything).

    Parameters
    ----------
    name : str
        A preset of :data:`BASIS_NAMES`.

    Returns
    -------
    tuple of str
        The θ names, as :attr:`milc.Basis.names` of :func:`basis` would give.

    Raises
    ------
    ValueError
        An unknown preset (the message lists the names).

    Examples
    --------
    >>> from milc.wirebonder import basis_names
    >>> basis_names("psi2")
    ('m1+m2+m3', 'kvx', 'm2+m3', 'kvy', 'm3*b32y', 'm3*b32z', 'I', 'kvz', 'kgamma')
    """
    return preset(name).names


def constants(params: Any = None) -> tuple[tuple[str, float], ...]:
    """The geometry the bases use, ``(l, a, Kx, Ky, Kz, g)`` as named constants, read from
    ``params``: a :class:`milc.wirebonder.Params` (default :data:`AB383_LIKE`), or any
    object or mapping with ``l``, ``a``, ``kx|Kx``, ``ky|Ky``, ``kz|Kz`` and optionally ``g``
    (else 9.80665).

    Parameters
    ----------
    params : Params, mapping or object, optional
        Where to read the lever ``a`` and tip distance ``l`` (m), the motor constants
        (N/A, N·m/A for Z) and gravity ``g`` (m/s²).

    Returns
    -------
    tuple of (str, float)
        ``(("l", l), ("a", a), ("Kx", Kx), ("Ky", Ky), ("Kz", Kz), ("g", g))``.

    Raises
    ------
    TypeError
        A constant that ``params`` lacks.
    ValueError
        A constant that is not a finite real number, or zero (except ``g``).

    Examples
    --------
    >>> from milc.wirebonder import constants
    >>> dict(constants())["l"]  # the tip distance of AB383_LIKE in m
    0.1
    >>> constants({"l": 0.1, "a": 0.08, "Kx": 1, "Ky": 1, "Kz": 1})[-1]
    ('g', 9.80665)
    """
    if params is None:
        params = AB383_LIKE

    def get(k: str, default: Any) -> Any:
        if isinstance(params, Mapping):
            return params.get(k, default)
        return getattr(params, k, default)

    out = []
    for k in ("l", "a", "Kx", "Ky", "Kz", "g"):
        v = get(k, get(k.lower(), 9.80665 if k == "g" else None))
        if v is None:
            raise TypeError(f"params: {type(params).__name__} has no attribute {k!r}")
        x = as_real(f"params.{k}", v)
        if k != "g" and x == 0:
            raise InvalidArgumentError(
                f"params.{k}: expected a non-zero value", argument=f"params.{k}"
            )
        out.append((k, x))
    return tuple(out)


def basis_spec(name: str, params: Any = None, shift: float = 0.0) -> BasisSpec:
    """The :class:`milc.BasisSpec` of preset ``name`` with the geometry of ``params`` (see
    :func:`constants`) and a time shift in samples.

    Parameters
    ----------
    name : str
        A preset of :data:`BASIS_NAMES`.
    params : Params, mapping or object, optional
        The geometry (see :func:`constants`; default :data:`AB383_LIKE`).
    shift : float
        Time-delay compensation in samples (fractional allowed).

    Returns
    -------
    BasisSpec
        The preset's rows, columns, derived signals (III.5) and constants, as data (it
        serialises with :meth:`milc.BasisSpec.to_dict`).

    Raises
    ------
    ValueError
        An unknown preset, or a constant that is not usable (see :func:`constants`).

    Examples
    --------
    >>> from milc.wirebonder import basis_spec
    >>> spec = basis_spec("psi1")
    >>> spec.ntheta, spec.names[:2]
    (6, ('m1+m2+m3', 'm2+m3'))
    """
    p = preset(name)
    return BasisSpec(
        rows=ROWS,
        columns=tuple((c.name, c.terms) for c in p.columns),
        definitions=DEFINITIONS,
        constants=constants(params),
        shift=shift,
        channels=CHANNELS,
    )


register_presets(BASIS_NAMES, basis_spec)  # BasisSpec.from_dict({"preset": "psi3", ...})


def basis(name: str, reference: Reference, params: Any = None, shift: float = 0) -> Basis:
    """The paper's basis ``name`` evaluated on ``reference`` [rx, ry, rz] → :class:`milc.Basis`.

    ``name`` and columns (θ order; rows fx, fy, fz = [Fx, Fy, a·Fz], or currents):

    - ``"siso"`` (III.1–III.4, block-diagonal): m1+m2+m3 (r̈x) | m2+m3 (r̈y),
      m3*b32y[y] (p), m3*b32z[y] (q) | I (r̈γ), kgamma (rγ), m3*b32y[z] (v), m3*b32z[z] (w).
      The shared parameters appear once per row, suffixed ``[y]`` / ``[z]``.
    - ``"psi1"`` (III.6–III.9): m1+m2+m3, m2+m3, m3*b32y (p in fy, v in fz),
      m3*b32z (q in fy, w in fz), I, kgamma.
    - ``"psi2"`` (III.10–III.11): m1+m2+m3, kvx (ṙx), m2+m3, kvy (ṙy), m3*b32y, m3*b32z,
      I, kvz (ṙγ), kgamma.
    - ``"psi3"`` (III.12): psi2 with the z block I, kvz, kgamma0 (1), kgamma (rγ),
      kgamma2 (rγ²), kgamma3 (rγ³).
    - ``"psi4"`` (III.13): snap_x (d⁴rx), m1+m2+m3, kvx, snap_y (d⁴ry), m2+m3, kvy,
      m3*b32y, m3*b32z, snap_z (d⁴rz, of z itself as in III.13), I, kvz, kgamma0, kgamma,
      kgamma2, kgamma3.
    - ``"psi_m"`` (V.2–V.4): psi2's columns with rows divided by Kx, Ky, a·Kz (currents;
      motor constants known); names as psi2.
    - ``"psi_l"`` (V.6–V.8, block-diagonal, currents): (m1+m2+m3)/Kx, kvx/Kx, (m2+m3)/Ky,
      kvy/Ky, m3*b32y/Ky (p), m3*b32z/Ky (q), m3*b32y/(a*Kz) (v), m3*b32z/(a*Kz) (w),
      I/(a*Kz), kvz/(a*Kz), kgamma/(a*Kz).

    Here I = I3xx + m3(b32y² + b32z²), γ = −z/l and p, q, v, w are (III.5). ``params`` gives
    l, a, Kx, Ky, Kz, g (see :func:`constants`; only l, g and, for psi_m, a, Kx, Ky, Kz are
    used). ``shift`` is the time-delay compensation in samples (fractional allowed): the
    basis is evaluated analytically at t + shift/fs (half a sample compensates a ZOH).

    Parameters
    ----------
    name : str
        A preset of :data:`BASIS_NAMES`.
    reference : milc.reference.Reference
        The task, three channels [rx, ry, rz] in m (renamed x, y, z).
    params : Params, mapping or object, optional
        The geometry (see :func:`constants`; default :data:`AB383_LIKE`).
    shift : float
        Time-delay compensation in samples.

    Returns
    -------
    milc.Basis
        Ψ(r), (3n, nθ) lifted, with the column names above.

    Raises
    ------
    ValueError
        An unknown preset, a reference without three channels, or unusable constants.

    Examples
    --------
    >>> from milc.wirebonder import WireBonder, basis, paper_task
    >>> r = paper_task(WireBonder())
    >>> psi = basis("psi1", r)
    >>> psi.n == r.n, psi.ntheta, psi.names[-1]
    (True, 6, 'kgamma')
    """
    return basis_spec(name, params, shift).evaluate(reference)


def basis_builder(reference: Reference, params: Any = None, shift: float = 0.0) -> BasisBuilder:
    """A :class:`milc.BasisBuilder` for the wire bonder: rows ``fx, fy, fz``, the constants
    of ``params`` (see :func:`constants`) and the derived signals ``pos_gamma`` …
    ``snap_gamma`` (γ = −z/l) and ``p, q, v, w`` (III.5), e.g.
    ``basis_builder(r, shift=0.5).add("m3*b32y", fy="p", fz="v")``.

    Parameters
    ----------
    reference : milc.reference.Reference
        The task, three channels [rx, ry, rz] in m.
    params : Params, mapping or object, optional
        The geometry (see :func:`constants`; default :data:`AB383_LIKE`).
    shift : float
        Time-delay compensation in samples.

    Returns
    -------
    milc.BasisBuilder
        An empty builder; add columns, then :meth:`~milc.BasisBuilder.build`.

    Raises
    ------
    ValueError
        Unusable constants (see :func:`constants`).

    Examples
    --------
    >>> from milc.wirebonder import WireBonder, basis_builder, paper_task
    >>> b = basis_builder(paper_task(WireBonder()), shift=0.5)
    >>> psi = b.add("m3*b32y", fy="p", fz="v").add("kvx", fx="vel_x").build()
    >>> psi.names
    ('m3*b32y', 'kvx')
    """
    return BasisBuilder(
        reference.renamed(CHANNELS) if reference.names != CHANNELS else reference,
        rows=ROWS,
        shift=shift,
        constants=dict(constants(params)),
        definitions=DEFINITIONS,
    )


def true_theta(name: str, physical: Mapping[str, float], input: str) -> list[float]:  # noqa: A002
    """θ of preset ``name`` from a plant's physical parameters (see
    :meth:`milc.wirebonder.WireBonder.true_theta`)."""
    p = preset(name)
    if p.input != input:
        raise ValueError(
            f"name: basis {name!r} parametrises {p.input}s but this plant's input is "
            f"{input!r}; use WireBonder(input={p.input!r})"
        )
    values = list(physical.items())
    out = []
    for c in p.columns:
        if c.parameter is None:
            if physical["flexible"]:
                raise ValueError(
                    f"name: column {c.name!r} of {name!r} has no physical counterpart in the "
                    "realistic model (its flexible modes are not a snap coefficient); the "
                    "rigid model's snap coefficient is 0"
                )
            out.append(0.0)
            continue
        per_row = {
            r: _milc.evaluate_constant(p.theta.format(param=c.parameter, ax=r[1:]), values)
            for r, _ in c.terms
        }
        vals = list(per_row.values())
        if max(vals) - min(vals) > 1e-12 * max(abs(v) for v in vals):
            raise ValueError(
                f"name: column {c.name!r} of {name!r} puts terms on rows {list(per_row)} "
                "whose plant gains differ from the nominal ones by different factors "
                "(motor-constant mismatches): no single θ is exact"
            )
        out.append(vals[0])
    return out
