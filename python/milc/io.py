"""Trial logs in, feedforward out: the files a motion controller exchanges with milc.

:func:`read_trial` reads a logged trial from CSV (a header row of column names), NumPy
``.npz``, MATLAB ``.mat`` v5 (SciPy) or v7.3 / HDF5 (``.mat``, ``.h5``, ``.hdf5``; needs
the optional ``h5py``: ``pip install milc-ilc[hdf5]``), ASAM MDF4 (``.mf4``, ``.mdf``; needs
``asammdf``: ``pip install milc-ilc[mdf]``) or NI TDMS (``.tdms``; needs ``npTDMS``: ``pip
install milc-ilc[tdms]``). A :class:`Mapping` (usually a TOML file) says which column (MDF
and TDMS: channel) holds the setpoint r, the measured output y or the error e, and the
applied feedforward f of each axis, their units, and the sample rate.
:func:`write_feedforward` writes a feedforward as CSV, ``.mat`` (v5) or ``.npz``, atomically.

A mapping TOML::

    fs = 10000.0                 # Hz; or: time = "t" (a column of sample times in s)
    [axes.x]
    r = "rx"                     # setpoint column
    y = "x"                      # measured output (or: e = "ex", the error r − y)
    f = "fx"                     # applied feedforward (optional)
    unit = "um"                  # unit of r, y, e (m, mm, um, µm, nm, rad, mrad, urad)
    f_unit = "N"                 # unit of f (N, mN, N*m, A, mA, V, or a number)

Without a mapping the columns are ``r_<axis>``, ``y_<axis>`` or ``e_<axis>`` and ``f_<axis>``
in SI units, with a time column ``t`` (or ``fs`` stored in the ``.npz`` / ``.mat``).
"""

from __future__ import annotations

import csv
import io as _io
import math
import numbers
import os
import re
import sys
from collections.abc import Mapping as AbcMapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._errors import MilcError
from ._store import write_atomic
from .reference import Reference

__all__ = [
    "Axis",
    "Mapping",
    "TrialLog",
    "TrialLogError",
    "read_mapping",
    "read_trial",
    "write_feedforward",
]

#: Unit → factor to SI.
UNITS: dict[str, float] = {
    "m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "nm": 1e-9,
    "rad": 1.0, "mrad": 1e-3, "urad": 1e-6, "µrad": 1e-6,
    "N": 1.0, "mN": 1e-3, "N*m": 1.0, "Nm": 1.0, "A": 1.0, "mA": 1e-3, "V": 1.0,
}  # fmt: skip

SIGNALS = ("r", "y", "e", "f")
SUFFIXES = {".csv": "csv", ".npz": "npz", ".mat": "mat", ".h5": "hdf5", ".hdf5": "hdf5",
            ".mf4": "mdf", ".mdf": "mdf", ".tdms": "tdms"}  # fmt: skip
#: The optional libraries of some formats: kind → (module, package, milc-ilc extra).
OPTIONAL = {"hdf5": ("h5py", "h5py", "hdf5"), "mdf": ("asammdf", "asammdf", "mdf"),
            "tdms": ("nptdms", "npTDMS", "tdms")}  # fmt: skip
#: How close a log's sample rate must be to the expected one (relative): a clock that drifts
#: by less is the expected rate.
RATE_RTOL = 1e-6


class TrialLogError(MilcError, ValueError):
    """A trial log or mapping that cannot be used (naming the file, column and sample).

    A :class:`ValueError` (and a :class:`milc.MilcError`).

    Examples
    --------
    >>> import milc
    >>> try:
    ...     milc.io.read_trial("no-such-log.csv")
    ... except milc.io.TrialLogError as exc:
    ...     print(exc)
    no-such-log.csv: no such file
    """


def _unit(where: str, u: Any) -> float:
    if isinstance(u, numbers.Real) and not isinstance(u, bool):
        if not (math.isfinite(float(u)) and u != 0):
            raise TrialLogError(f"{where}: expected a finite non-zero scale, got {u!r}")
        return float(u)
    if not isinstance(u, str) or u not in UNITS:
        raise TrialLogError(
            f"{where}: unknown unit {u!r}; expected one of {list(UNITS)} or a number"
        )
    return UNITS[u]


@dataclass(frozen=True)
class Axis:
    """One axis of a :class:`Mapping`: column names of r, y, e, f (None: absent) and the
    factors to SI units of r/y/e and of f.

    Parameters
    ----------
    name : str
        The axis (channel) name.
    r, y, e, f : str or None
        Column names of the setpoint, the measured output, the error and the feedforward.
    scale : float
        Factor from the log's unit of r, y, e to SI (e.g. 1e-6 for µm).
    f_scale : float
        Factor from the log's unit of f to SI.

    Examples
    --------
    >>> import milc
    >>> m = milc.io.Mapping.from_dict({"axes": {"x": {"r": "rx", "y": "x", "unit": "um"}}})
    >>> m.axes[0]
    Axis(name='x', r='rx', y='x', e=None, f=None, scale=1e-06, f_scale=1.0)
    """

    name: str
    r: str | None = None
    y: str | None = None
    e: str | None = None
    f: str | None = None
    scale: float = 1.0
    f_scale: float = 1.0


@dataclass(frozen=True)
class Mapping:
    """Which columns of a trial log hold r, y or e, and f of each axis (see :mod:`milc.io`).

    Parameters
    ----------
    axes : tuple of Axis
        In channel order.
    fs : float or None
        The sample rate in Hz (None: from ``time`` or the file's ``fs``).
    time : str or None
        A column of sample times in s, uniformly spaced.
    source : str
        Where the mapping came from (for messages).

    Examples
    --------
    >>> import milc
    >>> m = milc.io.Mapping.from_dict({"fs": 1000.0, "axes": {"x": {"r": "rx", "e": "ex"}}})
    >>> m.fs, [a.name for a in m.axes]
    (1000.0, ['x'])
    """

    axes: tuple[Axis, ...]
    fs: float | None = None
    time: str | None = None
    source: str = "mapping"

    @classmethod
    def from_dict(cls, d: AbcMapping[str, Any], source: str = "mapping") -> Mapping:
        """A mapping from plain data (the parsed TOML).

        Parameters
        ----------
        d : mapping
            ``fs`` or ``time``, and an ``axes`` table of one table per axis with ``r``,
            ``y`` or ``e``, optionally ``f``, ``unit`` and ``f_unit`` (see :mod:`milc.io`).
        source : str
            Where the data came from (for messages).

        Returns
        -------
        Mapping
            The checked mapping.

        Raises
        ------
        TrialLogError
            Unknown keys, an axis without ``r``, a column name that is not a string, an
            unknown unit, an ``fs`` that is not a positive number (the message names the
            source and the key).

        Examples
        --------
        >>> import milc
        >>> d = {"time": "t", "axes": {"x": {"r": "rx", "y": "x", "f": "fx", "f_unit": "mN"}}}
        >>> milc.io.Mapping.from_dict(d).axes[0].f_scale
        0.001
        """
        extra = sorted(set(d) - {"fs", "time", "axes"})
        if extra:
            raise TrialLogError(f"{source}: unknown keys {extra}; expected fs, time, axes")
        axes_d = d.get("axes")
        if not isinstance(axes_d, AbcMapping) or not axes_d:
            raise TrialLogError(f"{source}: expected an [axes.<name>] table per axis")
        axes = []
        for name, a in axes_d.items():
            where = f"{source}: axes.{name}"
            if not isinstance(a, AbcMapping):
                raise TrialLogError(f"{where}: expected a table")
            bad = sorted(set(a) - {*SIGNALS, "unit", "f_unit"})
            if bad:
                raise TrialLogError(f"{where}: unknown keys {bad}")
            for k in SIGNALS:
                if k in a and not (isinstance(a[k], str) and a[k]):
                    raise TrialLogError(f"{where}.{k}: expected a column name, got {a[k]!r}")
            if "r" not in a:
                raise TrialLogError(f"{where}: the setpoint column 'r' is required")
            axes.append(Axis(str(name), a.get("r"), a.get("y"), a.get("e"), a.get("f"),
                             _unit(f"{where}.unit", a.get("unit", "m")),
                             _unit(f"{where}.f_unit", a.get("f_unit", 1.0))))  # fmt: skip
        fs = d.get("fs")
        if fs is not None and (
            isinstance(fs, bool) or not isinstance(fs, numbers.Real)
            or not (math.isfinite(float(fs)) and float(fs) > 0)
        ):  # fmt: skip
            raise TrialLogError(f"{source}: fs: expected a sample rate > 0 in Hz, got {fs!r}")
        time = d.get("time")
        if time is not None and not isinstance(time, str):
            raise TrialLogError(f"{source}: time: expected a column name, got {time!r}")
        return cls(tuple(axes), None if fs is None else float(fs), time, source)

    @classmethod
    def default(cls, columns: list[str], source: str) -> Mapping:
        """The mapping of columns ``r_<axis>``, ``y_<axis>``/``e_<axis>``, ``f_<axis>``, ``t``.

        Parameters
        ----------
        columns : list of str
            The log's column names.
        source : str
            The log (for messages).

        Returns
        -------
        Mapping
            One axis per ``r_<axis>`` column, SI units, time column ``t`` if present.

        Raises
        ------
        TrialLogError
            No column ``r_<axis>``.

        Examples
        --------
        >>> import milc
        >>> m = milc.io.Mapping.default(["t", "r_x", "y_x", "r_y", "e_y"], "log.csv")
        >>> [(a.name, a.y, a.e) for a in m.axes], m.time
        ([('x', 'y_x', None), ('y', None, 'e_y')], 't')
        """
        names = [c[2:] for c in columns if c.startswith("r_") and len(c) > 2]
        # ``Mapping.default`` maps every r_<axis> column and the matching y_, e_, f_ ones
        if not names:
            raise TrialLogError(
                f"{source}: no mapping given and no columns r_<axis> found (columns: "
                f"{columns[:12]})"
            )
        axes = {a: {k: f"{k}_{a}" for k in SIGNALS if f"{k}_{a}" in columns} for a in names}
        return cls.from_dict(
            {"axes": axes, **({"time": "t"} if "t" in columns else {})}, f"{source} (default)"
        )


def read_toml(path: str | os.PathLike[str], what: str = "file") -> dict[str, Any]:
    """A TOML file as plain data: the one TOML reader of milc (bases, configurations,
    mappings). Files larger than ``milc._milc.MAX_TOML_BYTES`` are refused before they are
    read, and nesting deeper than ``MAX_TOML_DEPTH`` tables and arrays after; TrialLogError
    naming ``what`` and the file for these, a missing, unreadable or invalid file.

    Parameters
    ----------
    path : str or path
        The TOML file (UTF-8).
    what : str
        What the file is, for messages (e.g. ``"mapping"``).

    Returns
    -------
    dict
        The parsed tables.

    Raises
    ------
    TrialLogError
        A missing, unreadable, too large, too deeply nested, non-UTF-8 or invalid file.

    Examples
    --------
    >>> import os, tempfile
    >>> import milc
    >>> path = os.path.join(tempfile.mkdtemp(), "m.toml")
    >>> with open(path, "w") as fh:
    ...     _ = fh.write('fs = 1000.0\\n[axes.x]\\nr = "rx"\\n')
    >>> milc.io.read_toml(path, "mapping")
    {'fs': 1000.0, 'axes': {'x': {'r': 'rx'}}}
    """
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    p = Path(path)
    limit = int(_milc.MAX_TOML_BYTES)
    try:
        with open(p, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size > limit:
                raise TrialLogError(
                    f"{what} {p}: {size} bytes, larger than the {limit} bytes a TOML file may have"
                )
            raw = fh.read(limit + 1)  # the file may have grown since
        if len(raw) > limit:
            raise TrialLogError(f"{what} {p}: larger than the {limit} bytes a TOML file may have")
        d: dict[str, Any] = tomllib.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise TrialLogError(f"{what} {p}: no such file") from None
    except IsADirectoryError:
        raise TrialLogError(f"{what} {p}: a directory, not a TOML file") from None
    except UnicodeDecodeError as exc:
        raise TrialLogError(f"{what} {p}: not UTF-8 text (TOML files are UTF-8): {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise TrialLogError(f"{what} {p}: not valid TOML ({exc})") from None
    except RecursionError:
        raise TrialLogError(_too_deep(what, p)) from None
    except OSError as exc:
        raise TrialLogError(f"{what} {p}: cannot read: {exc.strerror or exc}") from None
    # the depth of the data, without recursion
    depth_limit = int(_milc.MAX_TOML_DEPTH)
    stack: list[tuple[Any, int]] = [(d, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > depth_limit:
            raise TrialLogError(_too_deep(what, p))
        children = node.values() if isinstance(node, dict) else node
        stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))
    return d


def _too_deep(what: str, p: Path) -> str:
    return (
        f"{what} {p}: tables and arrays nested deeper than the {int(_milc.MAX_TOML_DEPTH)} "
        "levels a TOML file may have"
    )


def read_mapping(path: str | os.PathLike[str]) -> Mapping:
    """A :class:`Mapping` from a TOML file.

    Parameters
    ----------
    path : str or path
        The mapping TOML (see :mod:`milc.io`).

    Returns
    -------
    Mapping
        The checked mapping, its source the path.

    Raises
    ------
    TrialLogError
        A file :func:`read_toml` refuses, or data :meth:`Mapping.from_dict` refuses.

    Examples
    --------
    >>> import os, tempfile
    >>> import milc
    >>> path = os.path.join(tempfile.mkdtemp(), "m.toml")
    >>> with open(path, "w") as fh:
    ...     _ = fh.write('fs = 1000.0\\n[axes.x]\\nr = "rx"\\ny = "x"\\nunit = "mm"\\n')
    >>> milc.io.read_mapping(path).axes[0].scale
    0.001
    """
    return Mapping.from_dict(read_toml(path, "mapping"), str(path))


@dataclass(frozen=True)
class TrialLog:
    """A logged trial in SI units: ``r`` (n, c) setpoint, ``e`` (n, c) error ``r − y``,
    ``y`` and ``f`` (n, c) or None, ``fs`` in Hz, ``axes`` the channel names, ``source``
    the file, ``f_resolution`` the rounding of each f column in the log (absolute, SI units:
    half a unit of the last digit written in a CSV, half a spacing of the stored float type).

    Parameters
    ----------
    r : ndarray, shape (n, c)
        The setpoint in m or rad.
    e : ndarray, shape (n, c)
        The error r − y (no channels when read with ``output=False``).
    y, f : ndarray, shape (n, c), or None
        Measured output and applied feedforward, when logged.
    fs : float
        Sample rate in Hz.
    axes : tuple of str
        The channel names.
    source : str
        The file.
    f_resolution : ndarray, shape (c,), optional
        The rounding of each f column (SI units).

    Examples
    --------
    >>> import numpy as np, milc, tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "trial.csv")
    >>> t = np.arange(20) / 1000.0
    >>> np.savetxt(path, np.c_[t, t, t - 1e-6], delimiter=",", header="t,r_x,y_x", comments="")
    >>> log = milc.io.read_trial(path)
    >>> log.r.shape, log.f is None, log.source == path
    ((20, 1), True, True)
    """

    r: NDArray[np.float64]
    e: NDArray[np.float64]
    y: NDArray[np.float64] | None
    f: NDArray[np.float64] | None
    fs: float
    axes: tuple[str, ...]
    source: str
    f_resolution: NDArray[np.float64] | None = None

    @property
    def n(self) -> int:
        """Samples.

        Examples
        --------
        >>> import numpy as np, milc
        >>> z = np.zeros((3, 1))
        >>> milc.io.TrialLog(z, z, None, None, 1000.0, ("x",), "log").n
        3
        """
        return int(self.r.shape[0])

    @property
    def reference(self) -> Reference:
        """The setpoint as a :class:`milc.reference.Reference` (spline through the samples,
        :meth:`Reference.from_samples`).

        Examples
        --------
        >>> import numpy as np, milc
        >>> r = np.linspace(0.0, 1e-3, 12)[:, None]
        >>> log = milc.io.TrialLog(r, 0 * r, None, None, 1000.0, ("x",), "log")
        >>> ref = log.reference
        >>> ref.names, bool(np.allclose(ref.pos, r, atol=1e-15))
        (('x',), True)
        """
        return Reference.from_samples(self.r, self.fs, names=list(self.axes))


def _kind(p: Path, fmt: str | None) -> str:
    if fmt is not None:
        if fmt not in set(SUFFIXES.values()):
            raise TrialLogError(
                f"format: expected one of {sorted(set(SUFFIXES.values()))}, got {fmt!r}"
            )
        return fmt
    k = SUFFIXES.get(p.suffix.lower())
    if k is None:
        raise TrialLogError(f"{p}: unknown file type {p.suffix!r}; expected {list(SUFFIXES)}")
    return k


Columns = dict[str, Any]


def _read_columns(p: Path, kind: str) -> tuple[Columns, dict[str, list[str]]]:
    """The file's columns (name → array), and ``fs`` when the file stores it; and the text
    of each column of a text file."""
    try:
        if kind == "csv":
            return _read_csv(p)
        if kind == "npz":
            with np.load(_io.BytesIO(p.read_bytes()), allow_pickle=False) as z:
                return {k: z[k] for k in z.files}, {}
        if kind == "mat":
            from scipy.io import loadmat
            from scipy.io.matlab import MatReadError

            try:
                d = loadmat(_io.BytesIO(p.read_bytes()), squeeze_me=True)
            except NotImplementedError:  # v7.3: HDF5 inside
                return _read_hdf5(p), {}
            except MatReadError as exc:
                raise TrialLogError(f"{p}: not a readable MATLAB file ({exc})") from None
            return {k: v for k, v in d.items() if not k.startswith("__")}, {}
        if kind == "mdf":
            return _read_mdf(p), {}
        if kind == "tdms":
            return _read_tdms(p), {}
        return _read_hdf5(p), {}
    except TrialLogError:
        raise
    except FileNotFoundError:
        raise TrialLogError(f"{p}: no such file") from None
    except Exception as exc:  # a damaged file: any decoder's failure
        raise TrialLogError(f"{p}: cannot read ({type(exc).__name__}: {exc})") from None


def _read_csv(p: Path) -> tuple[Columns, dict[str, list[str]]]:
    text = p.read_text(encoding="utf-8-sig")
    rows = list(csv.reader(_io.StringIO(text)))
    if not rows or not rows[0]:
        raise TrialLogError(f"{p}: empty file (expected a header row of column names)")
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        raise TrialLogError(f"{p}: repeated column names in the header")
    data = [r for r in rows[1:] if r]
    cols: dict[str, list[str]] = {h: [] for h in header}
    for i, row in enumerate(data):
        if len(row) != len(header):
            raise TrialLogError(f"{p}: row {i + 2} has {len(row)} fields, the header {len(header)}")
        for h, v in zip(header, row, strict=True):
            cols[h].append(v)
    out: Columns = {}
    for h, vals in cols.items():
        bad = next((k for k, v in enumerate(vals) if not _is_float(v)), None)
        if bad is not None:  # checked first: float() also reads Python's "1_000"
            raise TrialLogError(f"{p}: column {h!r}, sample {bad}: {vals[bad]!r} is not a number")
        out[h] = np.array([float(v) for v in vals], dtype=np.float64)
    return out, cols


def _significant(v: str) -> int:
    """The significant digits of a number written as text (``"0.00120"`` → 3)."""
    m = v.strip().lower().partition("e")[0].lstrip("+-").replace(".", "")
    return len(m.lstrip("0")) if m.isdigit() else 0


def _optional(p: Path, kind: str) -> Any:
    """The optional library a format needs, or TrialLogError naming the extra."""
    import importlib

    module, package, extra = OPTIONAL[kind]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError:
        raise TrialLogError(
            f"{p}: {kind.upper()} files need {package}, which is not installed "
            f"(pip install milc-ilc[{extra}])"
        ) from None


def _uniform_rate(t: NDArray[np.float64]) -> float | None:
    """The sample rate of uniformly spaced times, else None."""
    if t.size < 2:
        return None
    step = (t[-1] - t[0]) / (t.size - 1)
    if not step > 0 or np.max(np.abs(np.diff(t) - step)) > RATE_RTOL * step + 4 * np.spacing(
        np.max(np.abs(t))
    ):
        return None
    return float(1.0 / step)


def _read_mdf(p: Path) -> Columns:
    """ASAM MDF: every channel by name (the first of repeated names), ``fs`` from the
    sampling of the data group of the first channel when it is uniform."""
    asammdf = _optional(p, "mdf")
    out: Columns = {}
    mdf = asammdf.MDF(str(p))
    try:
        for name, where in mdf.channels_db.items():
            group, index = where[0]
            sig = mdf.get(name, group=group, index=index)
            out.setdefault(str(name), np.asarray(sig.samples))
            if "fs" not in out:
                rate = _uniform_rate(np.asarray(sig.timestamps, dtype=np.float64))
                if rate is not None:
                    out["fs"] = rate
    finally:
        mdf.close()
    return out


def _read_tdms(p: Path) -> Columns:
    """NI TDMS: every channel as ``group/channel`` and, when the name is unique, as
    ``channel``; ``fs`` from the first channel's ``wf_increment`` property."""
    nptdms = _optional(p, "tdms")
    out: Columns = {}
    seen: dict[str, int] = {}
    f = nptdms.TdmsFile.read(str(p))
    for g in f.groups():
        for c in g.channels():
            data = np.asarray(c[:])
            out[f"{g.name}/{c.name}"] = data
            seen[c.name] = seen.get(c.name, 0) + 1
            out.setdefault(c.name, data)
            inc = c.properties.get("wf_increment")
            if "fs" not in out and inc is not None and float(inc) > 0:
                out["fs"] = 1.0 / float(inc)
    for name, count in seen.items():
        if count > 1:
            del out[name]  # ambiguous: only group/channel names it
    return out


#: A number as a CSV field may write it: decimal, optional exponent, or inf / nan (which the
#: finiteness check then names); not Python's extensions such as ``1_000``.
_NUMBER = re.compile(
    r"\s*[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf|infinity|nan)\s*", re.I
)


def _is_float(v: str) -> bool:
    return _NUMBER.fullmatch(v) is not None


def _read_hdf5(p: Path) -> Columns:
    h5py = _optional(p, "hdf5")
    out: dict[str, Any] = {}
    with h5py.File(p, "r") as h:
        for k, v in h.items():
            if isinstance(v, h5py.Dataset):
                a = np.asarray(v[()])
                cls = v.attrs.get("MATLAB_class", b"")
                if (cls.decode() if isinstance(cls, bytes) else str(cls)) == "char":
                    # MATLAB v7.3 text: UTF-16 code units stored as uint16, not numbers
                    a = np.asarray("".join(chr(int(c)) for c in a.reshape(-1, order="F")))
                out[k] = a
        for k, v in h.attrs.items():
            out.setdefault(k, v)
    return out


def _column(
    p: Path, cols: Columns, name: str, n: int | None, scale: float = 1.0
) -> NDArray[np.float64]:
    """Column ``name`` in SI units (times ``scale``), checked: numbers, a vector of ``n``
    samples, finite after the scaling."""
    if name not in cols:
        raise TrialLogError(f"{p}: column {name!r} is missing (columns: {sorted(cols)[:12]})")
    a = np.asarray(cols[name])
    if a.dtype.kind not in "biuf":
        raise TrialLogError(f"{p}: column {name!r}: expected numbers, got dtype {a.dtype}")
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2 and 1 in a.shape:
        a = a.reshape(-1)
    if a.ndim != 1:
        raise TrialLogError(f"{p}: column {name!r}: expected a vector, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise TrialLogError(f"{p}: column {name!r} has {a.shape[0]} samples, expected {n}")
    with np.errstate(over="ignore"):
        a = a * scale if scale != 1.0 else a
    _finite(p, name, a, "" if scale == 1.0 else f" after scaling by {scale:g} to SI units")
    return a


def _finite(p: Path, name: str, a: NDArray[np.float64], how: str = "") -> None:
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise TrialLogError(
            f"{p}: column {name!r}, sample {int(bad[0])}: {a[bad[0]]} is not finite{how}"
        )


def _resolution(cols: Columns, text: dict[str, list[str]], name: str) -> float:
    """An upper bound of the rounding of column ``name`` (file units): half a unit of the
    last digit at its largest magnitude for text (the column's precision is the most
    significant digits any of its values shows: writers drop trailing zeros), half the
    spacing of the stored type at its largest magnitude for binary floats, ½ for integers."""
    a = np.asarray(cols[name])
    peak = float(np.max(np.abs(a))) if a.size else 0.0
    if name in text:
        digits = max((_significant(v) for v in text[name]), default=0)
        if peak == 0 or digits == 0:
            return 0.0
        return 0.5 * 10.0 ** (math.floor(math.log10(peak)) - digits + 1)
    if a.dtype.kind in "biu":
        return 0.5
    return float(np.spacing(a.dtype.type(peak))) / 2


def read_trial(
    path: str | os.PathLike[str],
    mapping: Mapping | str | os.PathLike[str] | AbcMapping[str, Any] | None = None,
    *,
    fs: float | None = None,
    format: str | None = None,  # noqa: A002
    output: bool = True,
) -> TrialLog:
    """Read a logged trial.

    Parameters
    ----------
    path : str or path
        A ``.csv`` (header row of names), ``.npz``, ``.mat`` (v5, or v7.3 with h5py),
        ``.h5`` / ``.hdf5`` file of equally long columns, an ASAM MDF4 file (``.mf4``,
        ``.mdf``; with asammdf) or an NI TDMS file (``.tdms``, channels as ``group/channel``
        or a unique ``channel``; with npTDMS).
    mapping : Mapping, path of a TOML file, mapping of plain data, or None
        Which columns are r, y or e, and f per axis (see :mod:`milc.io`); None: the
        default names ``r_<axis>``, ``y_<axis>``, ``e_<axis>``, ``f_<axis>``, ``t``.
    fs : float, optional
        The expected sample rate (e.g. the campaign's): a log whose rate differs by more than
        :data:`RATE_RTOL` (relative) is an error; one within it is taken at ``fs``.
    format : {"csv", "npz", "mat", "hdf5", "mdf", "tdms"}, optional
        Overrides the file suffix.
    output : bool
        Require y or e per axis (default); False reads a setpoint alone (``e`` has no
        channels then), e.g. the next trial's reference.

    Returns
    -------
    TrialLog

    Raises
    ------
    TrialLogError
        A missing file or column, a column of the wrong length, a non-finite or non-numeric
        sample, a non-uniform time column, an unknown or missing sample rate, one that
        differs from ``fs``: the message names the file, the column and the sample.

    Examples
    --------
    >>> import numpy as np, milc, tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "trial.csv")
    >>> t = np.arange(20) / 1000.0
    >>> np.savetxt(path, np.c_[t, t, t - 1e-6], delimiter=",", header="t,r_x,y_x", comments="")
    >>> log = milc.io.read_trial(path)
    >>> log.fs, log.axes, float(log.e[3, 0])
    (1000.0, ('x',), 1e-06)
    """
    p = Path(path)
    kind = _kind(p, format)
    cols, text = _read_columns(p, kind)
    if isinstance(mapping, Mapping):
        m = mapping
    elif isinstance(mapping, AbcMapping):
        m = Mapping.from_dict(mapping)
    elif mapping is None:
        m = Mapping.default(list(cols), str(p))
    else:
        m = read_mapping(mapping)
    first = m.axes[0].r
    assert first is not None
    n = _column(p, cols, first, None).shape[0]
    if n < 2:
        raise TrialLogError(f"{p}: column {first!r}: expected at least 2 samples, got {n}")
    rate = m.fs
    if m.time is not None:
        t = _column(p, cols, m.time, n)
        dt = np.diff(t)
        step = float(np.median(dt))
        if not step > 0:
            raise TrialLogError(f"{p}: column {m.time!r}: times do not increase")
        # what the log's rounding of the times allows, beside a clock's jitter
        slack = (
            RATE_RTOL * step
            + 2 * _resolution(cols, text, m.time)
            + 4 * np.spacing(float(np.max(np.abs(t))))
        )
        off = np.flatnonzero(np.abs(dt - step) > slack)
        if off.size:
            k = int(off[0])
            with np.errstate(over="ignore"):  # a step of 1e300 against one of 1e-10: inf
                rel = abs(dt[k] / step - 1)
            raise TrialLogError(
                f"{p}: column {m.time!r}, sample {k + 1}: not on a uniform grid (step "
                f"{dt[k]:.9g} s against {step:.9g} s, {rel:.2g} relative)"
            )
        from_t = (n - 1) / float(t[-1] - t[0])  # the whole span: the log's rounding averages out
        if rate is not None and abs(from_t - rate) > RATE_RTOL * rate:
            raise TrialLogError(
                f"{p}: column {m.time!r} gives {from_t:.10g} Hz, the mapping says fs = "
                f"{rate:.10g} Hz"
            )
        rate = rate if rate is not None else float(np.round(from_t, 6))
    if rate is None and "fs" in cols:
        v = np.asarray(cols["fs"], dtype=np.float64).reshape(-1)
        if v.size == 1 and np.isfinite(v[0]) and v[0] > 0:
            rate = float(v[0])
    if rate is None:
        raise TrialLogError(f"{p}: the sample rate is unknown (give fs or a time column)")
    if fs is not None:
        if abs(rate - fs) > RATE_RTOL * fs:
            raise TrialLogError(
                f"{p}: sample rate {rate:.10g} Hz differs from the expected {fs:.10g} Hz (by "
                f"{rate / fs - 1:.2g} relative, more than {RATE_RTOL:g})"
            )
        rate = float(fs)
    if output:
        for a in m.axes:
            if a.y is None and a.e is None:
                raise TrialLogError(
                    f"{m.source}: axes.{a.name}: give the output column 'y' or the error 'e'"
                )
    r, e, y, f, f_res = [], [], [], [], []
    has_y = output and all(a.y is not None for a in m.axes)
    has_f = output and all(a.f is not None for a in m.axes)
    for a in m.axes:
        assert a.r is not None
        ra = _column(p, cols, a.r, n, a.scale)
        r.append(ra)
        if not output:  # a setpoint alone: the other columns need not be there
            continue
        ya = None if a.y is None else _column(p, cols, a.y, n, a.scale)
        if ya is not None:
            y.append(ya)
        if a.e is not None:
            e.append(_column(p, cols, a.e, n, a.scale))
        elif ya is not None:
            with np.errstate(over="ignore"):
                ea = ra - ya
            _finite(p, f"{a.r} − {a.y}", ea)
            e.append(ea)
        if has_f and a.f is not None:
            f.append(_column(p, cols, a.f, n, a.f_scale))
            f_res.append(_resolution(cols, text, a.f) * abs(a.f_scale))
    return TrialLog(
        r=np.stack(r, axis=1), e=np.stack(e, axis=1) if e else np.zeros((n, 0)),
        y=np.stack(y, axis=1) if has_y else None, f=np.stack(f, axis=1) if has_f else None,
        fs=float(rate), axes=tuple(a.name for a in m.axes), source=str(p),
        f_resolution=np.array(f_res) if has_f else None,
    )  # fmt: skip


def write_feedforward(
    path: str | os.PathLike[str],
    f: ArrayLike,
    fs: float,
    names: Any = None,
    *,
    format: str | None = None,  # noqa: A002
) -> Path:
    """Write a feedforward (n, nu) atomically as CSV, ``.mat`` (v5) or ``.npz``.

    Parameters
    ----------
    path : str or path
        The suffix picks the format (``.csv``, ``.mat``, ``.npz``) unless ``format`` is given.
    f : array (n, nu)
        The feedforward, input units.
    fs : float
        Sample rate in Hz: CSV gets a time column ``t``, ``.mat`` / ``.npz`` a scalar ``fs``.
    names : sequence of str, optional
        Channel names (default ``f0, f1, …``); columns or variables of that name.
    format : {"csv", "mat", "npz"}, optional

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        Non-finite values, wrong shape, unknown format.

    Examples
    --------
    >>> import numpy as np, milc, tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "ff.csv")
    >>> _ = milc.io.write_feedforward(path, np.ones((3, 2)), 1000.0, ["fx", "fy"])
    >>> milc.io.read_trial(path, {"axes": {"x": {"r": "fx", "e": "fy"}}, "time": "t"}).fs
    1000.0
    """
    p = Path(path)
    write_atomic(p, encode_feedforward(p, f, fs, names, format=format))
    return p


def encode_feedforward(
    path: str | os.PathLike[str],
    f: ArrayLike,
    fs: float,
    names: Any = None,
    *,
    format: str | None = None,  # noqa: A002
) -> bytes:
    """The bytes :func:`write_feedforward` writes to ``path`` (checked the same way)."""
    from ._validate import as_float_array, check_finite

    p = Path(path)
    a = as_float_array("f", f)
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2:
        raise ValueError(f"f: expected shape (n, nu), got {a.shape}")
    check_finite("f", a)
    nm = [f"f{k}" for k in range(a.shape[1])] if names is None else [str(x) for x in names]
    if len(nm) != a.shape[1]:
        raise ValueError(f"names: expected {a.shape[1]} names, got {len(nm)}")
    kind = format or {".csv": "csv", ".mat": "mat", ".npz": "npz"}.get(p.suffix.lower())
    if kind not in ("csv", "mat", "npz"):
        raise ValueError(
            f"path: unknown feedforward format {p.suffix!r}; expected .csv, .mat, .npz"
        )
    buf = _io.BytesIO()
    t = np.arange(a.shape[0]) / float(fs)
    if kind == "csv":
        lines = [",".join(["t", *nm])]
        lines += [",".join(repr(float(v)) for v in (t[k], *a[k])) for k in range(a.shape[0])]
        data = ("\n".join(lines) + "\n").encode()
    elif kind == "npz":
        cols: dict[str, Any] = {k: a[:, j] for j, k in enumerate(nm)}
        np.savez(buf, fs=np.float64(fs), **cols)
        data = buf.getvalue()
    else:
        from scipy.io import savemat

        savemat(buf, {"fs": float(fs), "t": t, **{k: a[:, j] for j, k in enumerate(nm)}})
        data = buf.getvalue()
    return data
