"""Wire-bonder basis functions Ψ(r) (paper III.1–III.13, V.2–V.8) and a basis builder.

:func:`basis` evaluates the paper's named basis sets in Rust (``milc._milc.wb_basis``) from
the analytic derivatives of a 3-channel reference ``[rx, ry, rz]``; γ = −z/l, so
rγ = −rz/l. Rows are the plant inputs: ``[Fx, Fy, a·Fz]`` in force mode (the third row is the
torque about the pivot in N·m, the left-hand side of A.1) or ``[Ix, Iy, Iz]`` in current mode
(``"psi_m"``, ``"psi_l"``; Iz = a·Fz / (a·Kz), V.2). :class:`BasisBuilder` composes custom
bases from reference derivatives, constants, polynomials and the coupling terms p, q, v, w.
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._basis import Basis
from .reference import Reference

__all__ = ["BASIS_NAMES", "DEFAULT_GEOMETRY", "BasisBuilder", "basis", "basis_names", "geometry"]

BASIS_NAMES = ("siso", "psi1", "psi2", "psi3", "psi4", "psi_m", "psi_l")

#: A neutral geometry (l = 0.1 m, a = 0.08 m, unit motor constants, standard g); ``g`` is the
#: fallback when ``params`` has none. ``params=None`` means ``milc.wirebonder.AB383_LIKE``.
DEFAULT_GEOMETRY: dict[str, float] = {
    "l": 0.1,
    "a": 0.08,
    "Kx": 1.0,
    "Ky": 1.0,
    "Kz": 1.0,
    "g": 9.80665,
}
_GEOMETRY_KEYS = ("l", "a", "Kx", "Ky", "Kz", "g")


def geometry(params: Any = None) -> tuple[float, float, float, float, float, float]:
    """``(l, a, Kx, Ky, Kz, g)`` read duck-typed from ``params`` (defaults when ``None``).

    ``params`` is any object with attributes ``l``, ``a``, ``Kx``, ``Ky``, ``Kz`` (e.g. a
    ``milc.wirebonder.Params``, whose motor constants are spelled ``kx``, ``ky``, ``kz``) and
    optionally ``g`` (else 9.80665), or a mapping with those keys. ``params=None`` means the
    nominal machine ``milc.wirebonder.AB383_LIKE``.
    """
    if params is None:
        from .wirebonder import AB383_LIKE

        params = AB383_LIKE
    get = params.get if isinstance(params, Mapping) else lambda k, d: getattr(params, k, d)
    vals = []
    for k in _GEOMETRY_KEYS:
        # milc.wirebonder.Params spells the motor constants kx, ky, kz
        v = get(k, get(k.lower(), DEFAULT_GEOMETRY["g"] if k == "g" else None))
        if v is None:
            raise TypeError(f"params: {type(params).__name__} has no attribute {k!r}")
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise ValueError(f"params.{k}: expected a finite real number, got {v!r}")
        if k != "g" and v == 0:
            raise ValueError(f"params.{k}: expected a non-zero value")
        vals.append(float(v))
    return tuple(vals)  # type: ignore[return-value]


def basis_names(name: str) -> tuple[str, ...]:
    """Column names of basis ``name`` in θ order (without evaluating anything)."""
    _check_name(name)
    return tuple(_milc.wb_basis_names(name))


def _check_name(name: Any) -> None:
    if not isinstance(name, str) or name not in BASIS_NAMES:
        raise ValueError(f"name: unknown basis {name!r}; expected one of {list(BASIS_NAMES)}")


def _derivs(reference: Any, shift: Any, channels: int | None = 3) -> NDArray[np.float64]:
    if not isinstance(reference, Reference):
        raise TypeError(
            f"reference: expected a milc.reference.Reference, got {type(reference).__name__}"
        )
    if channels is not None and reference.channels != channels:
        raise ValueError(
            f"reference: expected {channels} channels [rx, ry, rz], got {reference.channels}"
        )
    if isinstance(shift, bool) or not isinstance(shift, numbers.Real):
        raise TypeError(f"shift: expected a number of samples, got {type(shift).__name__}")
    if not math.isfinite(shift):
        raise ValueError(f"shift: expected a finite number of samples, got {shift!r}")
    ref = reference if shift == 0 else reference.shifted(float(shift))
    return np.ascontiguousarray(ref.stacked())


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
    l, a, Kx, Ky, Kz, g (see :func:`geometry`; only l, g and, for psi_m, a, Kx, Ky, Kz are
    used). ``shift`` is the time-delay compensation in samples (fractional allowed): the
    basis is evaluated analytically at t + shift/fs (half a sample compensates a ZOH).
    """
    _check_name(name)
    geo = geometry(params)
    d = _derivs(reference, shift)
    cols = _milc.wb_basis(name, d, geo)
    return Basis(cols, _milc.wb_basis_names(name))


_ORDERS = {"pos": 0, "vel": 1, "acc": 2, "jerk": 3, "snap": 4}
_FACTOR = re.compile(r"^(pos|vel|acc|jerk|snap)_(\w+?)(?:\^(\d+))?$")


class BasisBuilder:
    """Compose a custom basis column by column from the reference.

    >>> b = BasisBuilder(ref, shift=0.5)                       # ref: Reference [rx, ry, rz]
    >>> b.add("m1+m2+m3", fx="acc_x").add("m3*b32y", fy="p", fz="v")
    >>> b.add("kgamma3", fz="pos_gamma^3").add("offset", fz="1")
    >>> psi = b.build()                                        # milc.Basis

    A *term* is a string, a number, or an array of n samples. Strings are products of
    factors joined by ``*``: a number; ``"1"``; ``"p"``, ``"q"``, ``"v"``, ``"w"`` (coupling
    terms III.5, 3-channel references only); or ``"<order>_<channel>[^k]"`` with order one of
    pos, vel, acc, jerk, snap, channel a name from ``channels`` (default x, y, z), an index,
    or ``gamma`` (γ = −z/l), and an optional integer power k (polynomials in a channel).
    E.g. ``"acc_y"``, ``"pos_gamma^2"``, ``"-9.81*pos_gamma"``, ``"pos_gamma*acc_y"``.
    :meth:`signal` evaluates a term to an array (n,) for arbitrary NumPy composition.

    ``rows`` names the nu output rows (default fx, fy, fz); ``params`` and ``shift`` as in
    :func:`basis`.
    """

    def __init__(
        self,
        reference: Reference,
        rows: Sequence[str] = ("fx", "fy", "fz"),
        params: Any = None,
        shift: float = 0,
        channels: Sequence[str] | None = None,
    ):
        self._d = _derivs(reference, shift, channels=None)
        self._n = self._d.shape[1]
        c = self._d.shape[2]
        if isinstance(rows, str) or not rows or len(set(rows)) != len(rows):
            raise ValueError(f"rows: expected distinct row names, got {rows!r}")
        self._rows = tuple(str(r) for r in rows)
        if channels is None:
            channels = ("x", "y", "z") if c == 3 else tuple(str(k) for k in range(c))
        if isinstance(channels, str) or len(channels) != c:
            raise ValueError(f"channels: expected {c} channel names, got {channels!r}")
        self._channels = tuple(channels)
        self._geo = geometry(params)
        self._coupling: NDArray[np.float64] | None = None
        self._names: list[str] = []
        self._cols: list[NDArray[np.float64]] = []

    @property
    def n(self) -> int:
        return self._n

    @property
    def rows(self) -> tuple[str, ...]:
        return self._rows

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._names)

    def _channel(self, ch: str) -> tuple[int, float]:
        """Channel index and factor: gamma is −z/l."""
        if ch in self._channels:
            return self._channels.index(ch), 1.0
        if ch == "gamma" and len(self._channels) == 3:
            return 2, -1.0 / self._geo[0]
        if ch.isdigit() and int(ch) < len(self._channels):
            return int(ch), 1.0
        raise ValueError(
            f"term: unknown channel {ch!r}; expected one of {list(self._channels)}"
            + (" or 'gamma'" if len(self._channels) == 3 else "")
        )

    def _factor(self, f: str) -> NDArray[np.float64] | float:
        f = f.strip()
        try:
            return float(f)
        except ValueError:
            pass
        if f in ("p", "q", "v", "w"):
            if self._d.shape[2] != 3:
                raise ValueError(f"term: {f!r} needs a 3-channel reference [rx, ry, rz]")
            if self._coupling is None:
                self._coupling = _milc.wb_coupling(self._d, self._geo)
            return self._coupling["pqvw".index(f)]
        m = _FACTOR.match(f)
        if m is None:
            raise ValueError(
                f"term: cannot parse {f!r}; expected e.g. 'acc_x', 'pos_gamma^2', 'p', '1'"
            )
        idx, scale = self._channel(m.group(2))
        x = self._d[_ORDERS[m.group(1)], :, idx] * scale
        power = int(m.group(3)) if m.group(3) else 1
        return x**power if power != 1 else x

    def signal(self, term: str | float | ArrayLike) -> NDArray[np.float64]:
        """A term evaluated on the (shifted) sample times: array (n,)."""
        if isinstance(term, str):
            if not term.strip():
                raise ValueError("term: empty string")
            out: NDArray[np.float64] | float = 1.0
            for f in term.split("*"):
                out = out * self._factor(f)
            return np.broadcast_to(np.asarray(out, dtype=np.float64), (self._n,)).copy()
        a = np.asarray(term, dtype=np.float64)
        if a.ndim == 0:
            return np.full(self._n, float(a))
        if a.shape != (self._n,):
            raise ValueError(
                f"term: expected a scalar or an array of shape ({self._n},), got {a.shape}"
            )
        return a.copy()

    def add(self, name: str, terms: Mapping[str, Any] | None = None, **rows: Any) -> BasisBuilder:
        """Append column ``name`` with the given term in each named row (others zero).

        ``b.add("m3*b32y", fy="p", fz="v")`` or ``b.add("k", {"fz": "pos_gamma"})``.
        Returns the builder (calls chain).
        """
        if not isinstance(name, str) or not name:
            raise TypeError(f"name: expected a non-empty string, got {name!r}")
        if name in self._names:
            raise ValueError(f"name: column {name!r} already added")
        spec = dict(terms or {})
        spec.update(rows)
        if not spec:
            raise ValueError(f"{name}: expected a term for at least one row of {list(self._rows)}")
        col = np.zeros((self._n, len(self._rows)))
        for row, term in spec.items():
            if row not in self._rows:
                raise ValueError(f"{name}: unknown row {row!r}; rows are {list(self._rows)}")
            col[:, self._rows.index(row)] = self.signal(term)
        self._names.append(name)
        self._cols.append(col)
        return self

    def build(self) -> Basis:
        """The :class:`milc.Basis` (n, nu, nθ) of the columns added so far."""
        if not self._cols:
            raise ValueError("no columns added: call add(...) first")
        return Basis(np.stack(self._cols, axis=2), self._names)
