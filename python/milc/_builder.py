"""Bases Ψ(r) written as terms over a reference's signals (II.8): :class:`BasisSpec`, the
serialisable description, and :class:`BasisBuilder`, which composes one column by column.

A *term* is an expression over the signals of the (time-shifted) reference: for a reference
with channel names ``x, y, …`` the derivatives ``pos_x, vel_x, acc_x, jerk_x, snap_x``, … ;
numbers; ``+ - * /``, powers ``^`` (or ``**``) with a numeric exponent; the functions
``sign``, ``abs``, ``sin``, ``cos``, ``tanh``, ``exp``, ``sqrt``; named constants and derived
signals (``definitions``) of the basis. Examples: ``"acc_x"``, ``"vel_y^2"``,
``"sign(vel_y)"``, ``"-9.81*pos_z"``, ``"acc_x*pos_y"``. Terms are parsed and evaluated by the
core (``milc._milc``), which also writes every error message.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._basis import Basis
from ._validate import as_names, as_real
from .reference import ORDERS, Reference

__all__ = ["BasisBuilder", "BasisSpec"]

#: A term: an expression string, a number, an array of n samples, or a callable of the
#: shifted reference returning one.
Term: TypeAlias = str | float | ArrayLike | Callable[[Reference], ArrayLike]


def _shift(shift: Any) -> float:
    return as_real("shift", shift)


def _derivatives(reference: Any, shift: float) -> NDArray[np.float64]:
    if not isinstance(reference, Reference):
        raise TypeError(
            f"reference: expected a milc.reference.Reference, got {type(reference).__name__} "
            "(for sampled setpoints use milc.reference.Reference.from_samples)"
        )
    ref = reference if shift == 0 else reference.shifted(shift)
    return np.ascontiguousarray(ref.stacked())


def _mapping(what: str, x: Any) -> Mapping[str, Any]:
    if not isinstance(x, Mapping):
        raise TypeError(f"{what}: expected a mapping (a TOML table), got {type(x).__name__}")
    return x


@dataclass(frozen=True)
class BasisSpec:
    """A basis described by terms (II.8): evaluated on any reference with :meth:`evaluate`.

    The parameters are also the attributes, normalised (tuples, floats).

    Parameters
    ----------
    rows : tuple of str
        The input channels Ψ's rows drive (``nu`` of them).
    columns : tuple of (name, ((row, term), ...))
        The columns in θ order; rows without a term are zero.
    definitions : tuple of (name, term)
        Derived signals, evaluated in order before the columns (each may use the previous).
    constants : tuple of (name, value)
        Named numbers the terms may use.
    shift : float
        Time shift in samples: the basis is evaluated on the reference at ``t + shift/fs``
        (time-delay compensation; half a sample compensates a zero-order hold).
    channels : tuple of str or None
        Names the terms use for the reference's channels, in order (None: the reference's
        own :attr:`~milc.reference.Reference.names`).

    Raises
    ------
    ValueError
        No column, a column without a term, a term on an unknown row, repeated names, or a
        term that does not parse (the core's message, naming the term).

    Notes
    -----
    A spec holds only strings and numbers: :meth:`to_dict` and :meth:`from_dict` round-trip
    it through JSON or TOML.

    Examples
    --------
    A mass and a viscous-friction column on one row ``x``, evaluated on a short move:

    >>> import milc
    >>> spec = milc.BasisSpec(rows=("x",), columns=(("m", (("x", "acc_x"),)),
    ...                                              ("b", (("x", "vel_x"),))))
    >>> r = milc.reference.point_to_point(0.01, 0.02, 0.0, 40, 1000.0, names=["x"])
    >>> spec.evaluate(r)
    Basis(n=40, nu=1, ntheta=2, names=['m', 'b'])
    """

    rows: tuple[str, ...]
    columns: tuple[tuple[str, tuple[tuple[str, str], ...]], ...]
    definitions: tuple[tuple[str, str], ...] = ()
    constants: tuple[tuple[str, float], ...] = ()
    shift: float = 0.0
    channels: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        rows = as_names("rows", self.rows)
        cols = tuple(
            (str(c), tuple((str(r), str(t)) for r, t in terms)) for c, terms in self.columns
        )
        if not cols:
            raise ValueError("columns: expected at least one column")
        as_names("columns", [c for c, _ in cols])
        for c, terms in cols:
            if not terms:
                raise ValueError(f"column {c!r}: expected a term for at least one row")
            for r, _ in terms:
                if r not in rows:
                    raise ValueError(f"column {c!r}: unknown row {r!r}; rows are {list(rows)}")
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "columns", cols)
        object.__setattr__(
            self, "definitions", tuple((str(k), str(t)) for k, t in self.definitions)
        )
        object.__setattr__(
            self,
            "constants",
            tuple((str(k), as_real(f"constants[{k!r}]", v)) for k, v in self.constants),
        )
        # the names of constants and definitions: usable, not built in, not twice; every
        # term parses (its names are checked on a reference, by evaluate)
        _milc.check_terms([], [k for k, _ in self.constants] + [k for k, _ in self.definitions])
        _milc.check_terms([t for _, t in self.definitions] + [t for _, ts in cols for _, t in ts])
        object.__setattr__(self, "shift", _shift(self.shift))
        if self.channels is not None:
            object.__setattr__(self, "channels", as_names("channels", self.channels))

    @property
    def names(self) -> tuple[str, ...]:
        """Column names, in θ order.

        Examples
        --------
        >>> import milc
        >>> milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}, "c": {"x": "1"}}}).names
        ('m', 'c')
        """
        return tuple(c for c, _ in self.columns)

    @property
    def ntheta(self) -> int:
        """Number of columns.

        Examples
        --------
        >>> import milc
        >>> milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}, "c": {"x": "1"}}}).ntheta
        2
        """
        return len(self.columns)

    def evaluate(
        self, reference: Reference, signals: Mapping[str, ArrayLike] | None = None
    ) -> Basis:
        """Ψ(r) on ``reference``, shifted by :attr:`shift` (II.8).

        Parameters
        ----------
        reference : milc.reference.Reference
            The setpoint; its channels are named by :attr:`channels` (or its own names).
        signals : mapping of str to array_like (n,), optional
            Extra named signals the terms may use.

        Returns
        -------
        milc.Basis
            Of shape (n, nu, nθ), columns named :attr:`names`.

        Raises
        ------
        TypeError
            ``reference`` is not a :class:`milc.reference.Reference`.
        ValueError
            A channel count other than :attr:`channels`', or a term that uses an unknown name
            (the core's message, naming the term).

        Examples
        --------
        >>> import milc
        >>> spec = milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}, "k": {"x": "g"}}})
        >>> r = milc.reference.point_to_point(0.01, 0.02, 0.0, 40, 1000.0, names=["x"])
        >>> spec.evaluate(r, signals={"g": r.pos[:, 0]}).columns[-1, 0]  # at rest at 1 cm
        array([0.  , 0.01])
        """
        d = _derivatives(reference, self.shift)
        channels = reference.names if self.channels is None else self.channels
        if len(channels) != d.shape[2]:
            raise ValueError(
                f"reference: expected {len(channels)} channels {list(channels)}, got {d.shape[2]}"
            )
        extra = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in (signals or {}).items()}
        return Basis._from_lifted(self._evaluate(d, channels, extra), self.names)

    def _evaluate(
        self,
        derivs: NDArray[np.float64],
        channels: Sequence[str],
        signals: Mapping[str, NDArray[np.float64]],
    ) -> NDArray[np.float64]:
        """The columns in lifted order (nθ, nu, n) from the reference's derivatives (5, n, c)
        at the shifted times."""
        return _milc.evaluate_basis(
            derivs, list(channels), list(self.rows), list(self.definitions), self._per_row(),
            list(signals.items()), list(self.constants),
        )  # fmt: skip

    def _per_row(self) -> list[tuple[str, list[str | None]]]:
        """The columns as the core takes them: name and one term (or None) per row."""
        row_idx = {r: i for i, r in enumerate(self.rows)}
        cols = []
        for c, terms in self.columns:
            per_row: list[str | None] = [None] * len(self.rows)
            for r, t in terms:
                per_row[row_idx[r]] = t
            cols.append((c, per_row))
        return cols

    def check(self) -> None:
        """Parse every term and check the names it uses, before any reference exists: the
        constants, the definitions, and the derivatives (``pos_x`` … ``snap_x``) of the
        :attr:`channels` — without channel names, of every channel the terms mention.

        Raises
        ------
        ValueError
            A term that does not parse or uses an unknown name or function (the core's
            message, naming the term).

        Examples
        --------
        >>> import milc
        >>> milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}}}).check()  # fine
        >>> spec = milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_y"}},
        ...                                  "channels": ["x"]})
        >>> spec.check()
        Traceback (most recent call last):
        milc.InvalidArgumentError: term "acc_y": unknown name "acc_y" (did you mean acc_x?); ...
        """
        terms = [t for _, t in self.definitions] + [t for _, ts in self.columns for _, t in ts]
        own = {k for k, _ in self.constants} | {k for k, _ in self.definitions}
        channels = self.channels
        if channels is None:
            used = {nm for names in _milc.term_names(terms) for nm in names} - own
            prefixes = tuple(f"{o}_" for o in ORDERS)
            found = {nm.split("_", 1)[1] for nm in used if nm.startswith(prefixes)}
            channels = tuple(sorted(found - {""}))
        ones = np.ones((len(ORDERS), 1, len(channels)))
        with np.errstate(all="ignore"):  # a value at the dummy sample may be inf: not checked
            self._evaluate(ones, channels, {})

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON or TOML, read back by :meth:`from_dict`.

        Returns
        -------
        dict
            Keys ``rows``, ``columns`` (a list of ``{"name", "terms"}``), ``definitions``,
            ``constants``, ``shift`` and ``channels``; values are lists, dicts, strings and
            numbers (``channels`` may be None).

        Examples
        --------
        >>> import milc
        >>> milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}}}).to_dict()
        {'rows': ['x'], 'columns': [{'name': 'm', 'terms': {'x': 'acc_x'}}], 'definitions': [],
         'constants': {}, 'shift': 0.0, 'channels': None}
        """
        return {
            "rows": list(self.rows),
            "columns": [{"name": c, "terms": dict(terms)} for c, terms in self.columns],
            "definitions": [{"name": k, "term": t} for k, t in self.definitions],
            "constants": dict(self.constants),
            "shift": self.shift,
            "channels": None if self.channels is None else list(self.channels),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> BasisSpec:
        """The spec of plain data: what :meth:`to_dict` writes, a basis TOML file, or a preset.

        One schema, with shorthands for hand-written files:

        - ``columns``: a list of ``{"name": ..., "terms": {row: term}}`` (θ order), or a table
          ``{name: {row: term}}`` (in its order);
        - ``rows``: the input rows (optional: by default the rows the columns use, in order of
          appearance);
        - ``definitions``: a list of ``{"name": ..., "term": ...}`` or a table ``{name: term}``;
        - ``constants`` (``{name: value}``), ``shift`` (samples), ``channels`` (optional);
        - or ``{"preset": name, "shift": ..., "params": ...}``: a registered preset (the wire
          bonder's ``"psi1"`` … ``"psi_l"``, see :func:`milc.wirebonder.basis`).

        Parameters
        ----------
        d : mapping
            The plain data, e.g. a parsed TOML table.

        Returns
        -------
        BasisSpec
            The validated spec.

        Raises
        ------
        ValueError, TypeError
            Unknown fields, a missing ``columns``, an unknown preset, a missing or misshapen
            field (named by its place, e.g. ``basis.columns[0]``; TypeError for a wrong kind).

        Examples
        --------
        >>> import milc
        >>> spec = milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}, "c": {"x": "1"}}})
        >>> spec.rows, spec.names, milc.BasisSpec.from_dict(spec.to_dict()) == spec
        (('x',), ('m', 'c'), True)
        """
        _mapping("basis", d)
        if "preset" in d:
            extra = sorted(set(d) - {"preset", "shift", "params"})
            if extra:
                raise ValueError(f"basis: unknown fields {extra} beside 'preset'")
            name = d["preset"]
            factory = _PRESETS.get(name) if isinstance(name, str) else None
            if factory is None:
                raise ValueError(
                    f"preset: unknown basis {name!r}; expected one of {list(_PRESETS)}"
                )
            return factory(name, d.get("params"), d.get("shift", 0.0))
        fields = ("rows", "columns", "definitions", "constants", "shift", "channels")
        extra = sorted(set(d) - set(fields))
        if extra:
            raise ValueError(
                f"basis: unknown fields {extra}; fields are 'preset' or {list(fields)}"
            )
        if "columns" not in d:
            raise ValueError("basis: missing field 'columns' (or 'preset')")
        cols = _entries("basis.columns", d["columns"], "terms")
        for k, (_, terms) in enumerate(cols):
            _mapping(f"basis.columns[{k}].terms", terms)
        rows = d.get("rows")
        if rows is None:
            rows = list(dict.fromkeys(r for _, terms in cols for r in terms))
        channels = d.get("channels")
        return cls(
            rows=as_names("basis.rows", rows),
            columns=tuple((name, tuple(dict(terms).items())) for name, terms in cols),
            definitions=tuple(_entries("basis.definitions", d.get("definitions", ()), "term")),
            constants=tuple(_mapping("basis.constants", d.get("constants", {})).items()),
            shift=d.get("shift", 0.0),
            channels=None if channels is None else as_names("basis.channels", channels),
        )


#: Basis presets by name: factory(name, params, shift) → BasisSpec, registered by the
#: packages that define them (:mod:`milc.wirebonder` registers the paper's).
_PRESETS: dict[str, Callable[[str, Any, Any], BasisSpec]] = {}


def register_presets(names: Sequence[str], factory: Callable[[str, Any, Any], BasisSpec]) -> None:
    """Make the presets ``names`` readable by :meth:`BasisSpec.from_dict` (``{"preset": name}``)."""
    for name in names:
        _PRESETS[name] = factory


def _entries(what: str, v: Any, value_key: str) -> list[tuple[str, Any]]:
    """``(name, value)`` pairs from a table ``{name: value}`` or a list of
    ``{"name": ..., value_key: ...}``."""
    if isinstance(v, Mapping):
        return [(str(k), x) for k, x in v.items()]
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence):
        raise TypeError(
            f"{what}: expected a list (or a table of name = value), got {type(v).__name__}"
        )
    out = []
    for k, x in enumerate(v):
        where = f"{what}[{k}]"
        _mapping(where, x)
        for key in ("name", value_key):
            if key not in x:
                raise ValueError(f"{where}: missing field {key!r} (fields: name, {value_key})")
        extra = sorted(set(x) - {"name", value_key})
        if extra:
            raise ValueError(f"{where}: unknown fields {extra} (fields: name, {value_key})")
        out.append((str(x["name"]), x[value_key]))
    return out


class BasisBuilder:
    """Compose a basis column by column from a reference (examples below).

    Parameters
    ----------
    reference : milc.reference.Reference
        The setpoint; terms use its channel names (:attr:`Reference.names`).
    rows : sequence of str, optional
        Names of the nu input rows of Ψ (default: one per reference channel, named alike).
    shift : float
        Time-delay compensation in samples (fractional allowed): terms are evaluated at
        ``t + shift/fs``; half a sample compensates a zero-order hold.
    signals : mapping name → array (n,), optional
        Extra named signals the terms may use (on the unshifted grid: shift them yourself).
    constants : mapping name → float, optional
        Named numbers the terms may use.
    definitions : sequence of (name, term), optional
        Derived signals, evaluated in order (e.g. ``("gamma", "-pos_z/0.1")``).

    Notes
    -----
    A term (see :mod:`milc._builder`) is an expression string, a number, an array of n samples
    or a callable of the shifted reference. :meth:`spec` gives the serialisable
    :class:`BasisSpec` when every term is a string or number.

    Examples
    --------
    A two-axis stage: masses, Coulomb friction on Y, and a coupling whose one θ acts on both
    rows; the terms are written over the reference's channel names ``x`` and ``y``.

    >>> import milc
    >>> r = milc.reference.point_to_point([0.01, 0.02], 0.05, 0.0, 2000, 1e4, names=["x", "y"])
    >>> b = milc.BasisBuilder(r, shift=0.5)  # rows x, y (the channels); ZOH compensated
    >>> b.add("mx", x="acc_x").add("my", y="acc_y").add("fc_y", y="sign(vel_y)")
    BasisBuilder(n=2000, rows=['x', 'y'], shift=0.5, columns=['mx', 'my', 'fc_y'])
    >>> b.add("coupling", x="acc_y", y="acc_x").build()
    Basis(n=2000, nu=2, ntheta=4, names=['mx', 'my', 'fc_y', 'coupling'])
    >>> b.spec().to_dict()["columns"][3]  # serialisable: JSON, TOML
    {'name': 'coupling', 'terms': {'x': 'acc_y', 'y': 'acc_x'}}
    """

    def __init__(
        self,
        reference: Reference,
        rows: Sequence[str] | None = None,
        shift: float = 0.0,
        *,
        signals: Mapping[str, ArrayLike] | None = None,
        constants: Mapping[str, float] | None = None,
        definitions: Sequence[tuple[str, str]] = (),
    ):
        self._shift = _shift(shift)
        self._d = _derivatives(reference, self._shift)
        self._reference = reference
        self._n = int(self._d.shape[1])
        self._rows = reference.names if rows is None else as_names("rows", rows)
        self._channels = reference.names
        self._signals: dict[str, NDArray[np.float64]] = {}
        for k, v in (signals or {}).items():
            self._signals[str(k)] = self._array(f"signals[{k!r}]", v)
        self._constants = {
            str(k): as_real(f"constants[{k!r}]", v) for k, v in (constants or {}).items()
        }
        self._definitions = tuple((str(k), str(t)) for k, t in definitions)
        self._known = [f"{o}_{c}" for c in self._channels for o in _milc.ORDERS]
        self._known += list(self._signals) + list(self._constants)
        _milc.check_terms([], self._known)  # usable names, none built in (pi), none twice
        for k, t in self._definitions:
            _milc.check_terms([t], self._known)
            self._known.append(k)
        self._columns: list[tuple[str, dict[str, str]]] = []
        self._opaque: list[str] = []

    @property
    def n(self) -> int:
        """Number of samples.

        Examples
        --------
        >>> import milc
        >>> r = milc.reference.point_to_point(0.01, 0.02, 0.0, 40, 1000.0, names=["x"])
        >>> milc.BasisBuilder(r).n
        40
        """
        return self._n

    @property
    def rows(self) -> tuple[str, ...]:
        """Row (input channel) names.

        Examples
        --------
        >>> import milc
        >>> r = milc.reference.point_to_point(0.01, 0.02, 0.0, 40, 1000.0, names=["x"])
        >>> milc.BasisBuilder(r).rows, milc.BasisBuilder(r, rows=["fx"]).rows
        (('x',), ('fx',))
        """
        return tuple(self._rows)

    @property
    def names(self) -> tuple[str, ...]:
        """Column names added so far, in θ order.

        Examples
        --------
        >>> import milc
        >>> r = milc.reference.point_to_point(0.01, 0.02, 0.0, 40, 1000.0, names=["x"])
        >>> milc.BasisBuilder(r).add("m", x="acc_x").add("c", x=1.0).names
        ('m', 'c')
        """
        return tuple(c for c, _ in self._columns)

    def _array(self, what: str, a: Any) -> NDArray[np.float64]:
        arr = np.asarray(a)
        if np.iscomplexobj(arr):
            raise TypeError(f"{what}: expected real values, got complex dtype {arr.dtype}")
        if arr.dtype.kind not in "biuf":
            raise TypeError(f"{what}: expected a real numeric array, got dtype {arr.dtype}")
        arr = np.asarray(arr, dtype=np.float64)
        if arr.ndim == 0:
            arr = np.full(self._n, float(arr))
        if arr.shape != (self._n,):
            raise ValueError(f"{what}: expected a scalar or shape ({self._n},), got {arr.shape}")
        return arr

    def _term(self, what: str, term: Any) -> str:
        """A term as text for the core; arrays and callables become hidden signals."""
        if isinstance(term, str):
            _milc.check_terms([term], self._known)
            return term
        if isinstance(term, numbers.Real) and not isinstance(term, bool):
            return repr(float(term))
        if callable(term):
            shifted = self._reference if self._shift == 0 else self._reference.shifted(self._shift)
            term = term(shifted)
        name = f"_array{len(self._signals)}"
        self._signals[name] = self._array(what, term)
        self._known.append(name)
        self._opaque.append(what)
        return name

    def add(self, name: str, terms: Mapping[str, Term] | None = None, **rows: Term) -> BasisBuilder:
        """Append column ``name`` with a term on each named row (others zero).

        Parameters
        ----------
        name : str
            The column's name (θ's), new and non-empty.
        terms : mapping of row name to term, optional
            Terms by row, for row names that are not Python identifiers.
        **rows : term
            Terms by row: an expression string, a number, an array of n samples or a callable
            of the shifted reference.

        Returns
        -------
        BasisBuilder
            This builder, so calls chain: ``b.add("m3*b32y", fy="p", fz="v")`` or
            ``b.add("k", {"fz": "pos_gamma"})``.

        Raises
        ------
        TypeError
            An empty or non-string name, or an array term that is not real.
        ValueError
            A repeated name, no term, an unknown row, an array of another length, or a term
            that does not parse or uses an unknown name (the core's message).

        Examples
        --------
        >>> import milc
        >>> r = milc.reference.point_to_point([0.01, 0.0], 0.02, 0.0, 40, 1000.0, names=["x", "y"])
        >>> milc.BasisBuilder(r).add("m", x="acc_x", y="acc_y").add("fc", {"y": "sign(vel_y)"})
        BasisBuilder(n=40, rows=['x', 'y'], shift=0, columns=['m', 'fc'])
        """
        if not isinstance(name, str) or not name:
            raise TypeError(f"name: expected a non-empty string, got {name!r}")
        if name in self.names:
            raise ValueError(f"name: column {name!r} already added")
        spec = dict(terms or {})
        spec.update(rows)
        if not spec:
            raise ValueError(f"{name}: expected a term for at least one row of {list(self._rows)}")
        col: dict[str, str] = {}
        for row, term in spec.items():
            if row not in self._rows:
                hint = ""
                if row in ("fx", "fy", "fz"):
                    hint = (" (the wire-bonder rows fx, fy, fz, with terms p, q, v, w and "
                            "pos_gamma, are in milc.wirebonder.basis_builder)")  # fmt: skip
                raise ValueError(f"{name}: unknown row {row!r}; rows are {list(self._rows)}{hint}")
            col[row] = self._term(f"column {name!r}, row {row!r}", term)
        self._columns.append((name, col))
        return self

    def _spec(self) -> BasisSpec:
        return BasisSpec(
            rows=tuple(self._rows),
            columns=tuple((c, tuple(t.items())) for c, t in self._columns),
            definitions=self._definitions,
            constants=tuple(self._constants.items()),
            shift=self._shift,
            channels=tuple(self._channels),
        )

    def spec(self) -> BasisSpec:
        """The serialisable :class:`BasisSpec` of the columns added so far.

        Returns
        -------
        BasisSpec
            Rows, columns, definitions, constants, shift and the reference's channel names.

        Raises
        ------
        ValueError
            A term given as an array or a callable (a spec holds strings and numbers only), or
            no column yet.

        Examples
        --------
        >>> import milc
        >>> r = milc.reference.point_to_point(0.01, 0.02, 0.0, 40, 1000.0, names=["x"])
        >>> milc.BasisBuilder(r, shift=0.5).add("m", x="acc_x").spec().shift
        0.5
        """
        if self._opaque:
            raise ValueError(
                f"spec: {self._opaque[0]} is an array or a callable, which a spec cannot hold; "
                "write it as a term string or pass it as a named signal"
            )
        if not self._columns:
            raise ValueError("no columns added: call add(...) first")
        return self._spec()

    def signal(self, term: Term) -> NDArray[np.float64]:
        """A term evaluated on the (shifted) sample times, e.g. to plot or check it.

        Parameters
        ----------
        term : str, float, array_like (n,) or callable
            A term as :meth:`add` takes it.

        Returns
        -------
        numpy.ndarray, shape (n,)
            The term's values.

        Raises
        ------
        ValueError
            A term that does not parse or uses an unknown name.

        Examples
        --------
        >>> import milc
        >>> r = milc.reference.point_to_point(0.01, 0.02, 0.0, 40, 1000.0, names=["x"])
        >>> milc.BasisBuilder(r).signal("1000*pos_x")[[0, -1]]
        array([ 0., 10.])
        """
        text = self._term("term", term)
        spec = BasisSpec(
            rows=(self._rows[0],), columns=(("term", ((self._rows[0], text),)),),
            definitions=self._definitions, constants=tuple(self._constants.items()),
        )  # fmt: skip
        return np.asarray(spec._evaluate(self._d, self._channels, self._signals)[0, 0])

    def __repr__(self) -> str:
        return (f"BasisBuilder(n={self._n}, rows={list(self._rows)}, shift={self._shift:g}, "
                f"columns={list(self.names)})")  # fmt: skip

    def build(self) -> Basis:
        """The basis Ψ(r) of the columns added so far (II.8).

        Returns
        -------
        milc.Basis
            Of shape (n, nu, nθ), columns in the order added.

        Raises
        ------
        ValueError
            No column yet, or a column the core rejects (not finite, naming it).

        Examples
        --------
        >>> import milc
        >>> r = milc.reference.point_to_point(0.01, 0.02, 0.0, 40, 1000.0, names=["x"])
        >>> milc.BasisBuilder(r).add("m", x="acc_x").add("c", x=1.0).build()
        Basis(n=40, nu=1, ntheta=2, names=['m', 'c'])
        """
        if not self._columns:
            raise ValueError("no columns added: call add(...) first")
        spec = self._spec()
        return Basis._from_lifted(
            spec._evaluate(self._d, self._channels, self._signals), spec.names
        )
