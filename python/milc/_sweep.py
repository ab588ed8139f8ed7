"""Sweeps: one function evaluated over a grid of points, serially, on local processes or on
any :class:`concurrent.futures.Executor` (a Dask cluster through ``Client.get_executor()``).

Every point gets its own random generator, seeded from
``numpy.random.SeedSequence(seed).spawn(n_points)`` in the order of the points, so a result
never depends on which worker ran a point, in what order, or how many workers there were.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import itertools
import multiprocessing
import os
import pickle
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._validate import as_int, as_seed

__all__ = ["SweepFailure", "SweepResult", "dask_worker_config", "resolve_executor", "sweep"]

#: Name of the single variable when ``fn`` returns something other than a mapping.
VALUE = "value"
#: Name of the one axis of a grid given as a sequence of points.
POINT_AXIS = "point"
#: Checkpoint file: magic line, then the SHA-256 of the payload, then the payload (a pickle).
_MAGIC = b"milc-sweep-checkpoint 1\n"
#: Seconds between checkpoint writes while points complete (and always at the end).
CHECKPOINT_INTERVAL = 2.0
#: Times a local process pool that lost a worker is rebuilt with every pending point
#: resubmitted; after that the points a break involved run one at a time, so that only a
#: point that kills its worker by itself is recorded as failed.
POOL_RESTARTS = 1
#: The most local processes ``executor=`` may ask for.
MAX_LOCAL_WORKERS = 1024


@dataclass(frozen=True)
class SweepFailure:
    """A point whose evaluation raised, as :attr:`SweepResult.failures` lists it.

    Parameters
    ----------
    index : tuple of int
        The point's index in the grid.
    point : object
        The point (a mapping axis → value, or the element of a sequence grid).
    error : str
        The exception, as ``"TypeName: message"``.
    traceback : str
        The formatted traceback ("" when none was recorded).

    Examples
    --------
    >>> import milc
    >>> def fn(p, rng):
    ...     return 1.0 / p["x"]
    >>> res = milc.sweep(fn, {"x": [1.0, 0.0]}, progress=False)
    >>> res.failures[0].index, res.failures[0].error
    ((1,), 'ZeroDivisionError: float division by zero')
    """

    index: tuple[int, ...]
    point: Any
    error: str
    traceback: str = ""


@dataclass(frozen=True)
class SweepResult:
    """The outcome of :func:`sweep`, labelled by the grid's axes.

    ``axes`` maps each axis name to its coordinates (in grid order; a grid given as a
    sequence of points has the one axis ``"point"``), ``shape`` is the grid's shape,
    ``points`` the points in C order and ``outputs`` what ``fn`` returned for each (``None``
    where it failed). ``result[name]`` stacks one variable over the grid: an array of shape
    ``shape + variable shape``, NaN where a point failed (None, in an object array, for a
    variable that is not numeric). ``failures`` lists the points that
    raised; ``seed`` is the root entropy of the per-point seeds (pass it back to
    :func:`sweep` to repeat the sweep bit for bit).

    Parameters
    ----------
    axes : dict of str to numpy.ndarray
        The coordinates of each axis.
    shape : tuple of int
        The grid's shape.
    points : list
        The points, in C order.
    outputs : list
        What ``fn`` returned for each point (None where it failed).
    failures : list of SweepFailure
        The points that raised.
    seed : int
        The root entropy of the per-point seeds.

    Examples
    --------
    >>> import milc
    >>> res = milc.sweep(lambda p, rng: {"sq": p["x"] ** 2}, {"x": [1.0, 2.0, 3.0]}, progress=False)
    >>> res["sq"], res.shape
    (array([1., 4., 9.]), (3,))
    """

    axes: dict[str, NDArray[Any]]
    shape: tuple[int, ...]
    points: list[Any]
    outputs: list[Any]
    failures: list[SweepFailure] = field(default_factory=list)
    seed: int = 0

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Boolean array of the grid's shape: True where the point was evaluated.

        Examples
        --------
        >>> import milc
        >>> milc.sweep(lambda p, rng: 1.0 / p["x"], {"x": [1.0, 0.0]}, progress=False).ok
        array([ True, False])
        """
        mask = np.ones(len(self.points), dtype=bool)
        for f in self.failures:
            mask[int(np.ravel_multi_index(f.index, self.shape))] = False
        return mask.reshape(self.shape)

    @property
    def variables(self) -> tuple[str, ...]:
        """Names of the variables ``fn`` returned (``("value",)`` for a non-mapping).

        Every point that did not fail must return the same kind of output: all mappings
        with the same keys, or all non-mappings; else ValueError naming two points that
        differ.

        Examples
        --------
        >>> import milc
        >>> grid = {"x": [1, 2]}
        >>> res = milc.sweep(lambda p, rng: {"a": p["x"], "b": 2 * p["x"]}, grid, progress=False)
        >>> res.variables
        ('a', 'b')
        >>> milc.sweep(lambda p, rng: p["x"], grid, progress=False).variables
        ('value',)
        """
        first: tuple[int, Any] | None = None
        for k, out in enumerate(self.outputs):
            if out is None:
                continue
            names = tuple(out) if isinstance(out, Mapping) else (VALUE,)
            kind = isinstance(out, Mapping)
            if first is None:
                first = (k, (kind, names))
                continue
            j, (kind0, names0) = first
            if (kind, set(names)) != (kind0, set(names0)):
                said = [f"keys {sorted(v)}" if m else "a bare value"
                        for m, v in ((kind0, names0), (kind, names))]  # fmt: skip
                raise ValueError(
                    f"outputs: point {self._index(j)} returned {said[0]}, point "
                    f"{self._index(k)} {said[1]}: every point must return the same variables"
                )
        return () if first is None else first[1][1]

    def _index(self, k: int) -> tuple[int, ...]:
        return tuple(int(i) for i in np.unravel_index(k, self.shape))

    def __getitem__(self, name: str) -> NDArray[Any]:
        if name not in self.variables:
            raise KeyError(f"{name!r}: not a variable of this sweep; it has {self.variables}")
        vals = [
            None if o is None else (o[name] if isinstance(o, Mapping) else o) for o in self.outputs
        ]
        arrays = [None if v is None else np.asarray(v) for v in vals]
        first = next(a for a in arrays if a is not None)
        for k, a in enumerate(arrays):
            if a is not None and a.shape != first.shape:
                raise ValueError(
                    f"{name!r}: point {self._index(k)} has shape {a.shape}, "
                    f"other points {first.shape}: only equal shapes stack"
                )
        complete = all(a is not None for a in arrays)
        numeric = all(a is None or a.dtype.kind in "biufc" for a in arrays)
        if not numeric:
            # strings or objects: None where a point failed (never a made-up value)
            dtype = (
                np.result_type(*(a.dtype for a in arrays if a is not None))
                if (complete and len({a.dtype.kind for a in arrays if a is not None}) == 1)
                else np.dtype(object)
            )
            fill: Any = None
        else:
            dtype = np.result_type(*(a.dtype for a in arrays if a is not None))
            if not complete:
                dtype = np.result_type(dtype, np.float64)
            fill = np.nan if dtype.kind in "fc" else 0
        out = np.full((len(arrays), *first.shape), fill, dtype)
        for k, a in enumerate(arrays):
            if a is not None:
                out[k] = a if a.ndim else a[()]
        return out.reshape(self.shape + first.shape)

    def to_xarray(self) -> Any:
        """The stacked variables as an ``xarray.Dataset`` (needs xarray).

        Returns
        -------
        xarray.Dataset
            The grid's axes as coordinates, one data variable per :attr:`variables` (extra
            dimensions named ``{name}_dim{k}``), the boolean variable ``ok``, and the
            attributes ``seed`` and ``failures``.

        Raises
        ------
        ImportError
            xarray is not installed.

        Examples
        --------
        >>> import milc
        >>> res = milc.sweep(lambda p, rng: {"sq": p["x"] ** 2}, {"x": [1.0, 2.0]}, progress=False)
        >>> ds = res.to_xarray()
        >>> ds["sq"].values, list(ds.coords)
        (array([1., 4.]), ['x'])
        """
        try:
            import xarray as xr
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("SweepResult.to_xarray needs xarray: pip install xarray") from exc
        dims = list(self.axes)
        data: dict[str, Any] = {"ok": (dims, self.ok)}
        for name in self.variables:
            a = self[name]
            data[name] = (dims + [f"{name}_dim{k}" for k in range(a.ndim - len(dims))], a)
        return xr.Dataset(
            data,
            coords={k: np.asarray(v) for k, v in self.axes.items()},
            attrs={"seed": str(self.seed), "failures": len(self.failures)},
        )


def _grid(grid: Any) -> tuple[dict[str, NDArray[Any]], tuple[int, ...], list[Any]]:
    """Axes, shape and points (C order) of a mapping of named axes or a sequence of points."""
    if isinstance(grid, Mapping):
        if not grid:
            raise ValueError("grid: expected at least one axis")
        axes: dict[str, NDArray[Any]] = {}
        values: list[list[Any]] = []
        for name, vals in grid.items():
            if not isinstance(name, str) or not name:
                raise TypeError(f"grid: axis names must be non-empty strings, got {name!r}")
            if isinstance(vals, (str, bytes)) or not isinstance(vals, (Sequence, np.ndarray)):
                raise TypeError(
                    f"grid[{name!r}]: expected a sequence of values, got {type(vals).__name__}"
                )
            vs = list(vals)
            if not vs:
                raise ValueError(f"grid[{name!r}]: expected at least one value")
            values.append(vs)
            try:
                axes[name] = np.asarray(vs)
            except ValueError:  # ragged values: keep them as objects
                axes[name] = np.array(vs, dtype=object)
        names = list(grid)
        points = [dict(zip(names, combo, strict=True)) for combo in itertools.product(*values)]
        return axes, tuple(len(v) for v in values), points
    if isinstance(grid, (str, bytes)) or not isinstance(grid, (Sequence, np.ndarray)):
        raise TypeError(
            f"grid: expected a mapping of named axes or a sequence of points, got "
            f"{type(grid).__name__}"
        )
    points = list(grid)
    if not points:
        raise ValueError("grid: expected at least one point")
    return {POINT_AXIS: np.arange(len(points))}, (len(points),), points


def _evaluate(
    fn: Callable[[Any, np.random.Generator], Any], point: Any, seq: np.random.SeedSequence
) -> tuple[bool, Any, str]:
    """Run one point in a worker: ``(True, output, "")`` or ``(False, error, traceback)``."""
    try:
        return True, fn(point, np.random.default_rng(seq)), ""
    except Exception as exc:
        return False, f"{type(exc).__name__}: {exc}", traceback.format_exc()


def _evaluate_chunk(
    fn: Callable[[Any, np.random.Generator], Any],
    points: list[Any],
    seqs: list[np.random.SeedSequence],
) -> list[tuple[bool, Any, str]]:
    """Run several points in one task, one after the other: their outcomes, in order."""
    return [_evaluate(fn, p, s) for p, s in zip(points, seqs, strict=True)]


def resolve_executor(executor: Any) -> tuple[cf.Executor | None, bool]:
    """``(executor, owned)`` from :func:`sweep`'s ``executor`` argument: ``None`` (serial),
    an int (that many local processes, a pool the caller must shut down: ``owned``), or an
    :class:`concurrent.futures.Executor` (used as it is)."""
    if executor is None:
        return None, False
    if isinstance(executor, cf.Executor):
        return executor, False
    if isinstance(executor, (int, np.integer)) and not isinstance(executor, bool):
        k = as_int("executor", executor, 1, MAX_LOCAL_WORKERS)
        return _local_pool(k), True
    raise TypeError(
        "executor: expected None, an int (local processes) or a "
        f"concurrent.futures.Executor, got {type(executor).__name__}"
    )


def _local_pool(workers: int) -> cf.ProcessPoolExecutor:
    # forkserver: children do not inherit the parent's threads (the Rust core's, a GUI's)
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)


class _Checkpoint:
    """Completed points on disk, rewritten atomically (temp file, fsync, rename)."""

    def __init__(self, path: str | os.PathLike[str], key: str, entropy: int | None):
        self.path = Path(path)
        self.key = key
        self.done: dict[int, tuple[bool, Any, str]] = {}
        self.entropy = entropy
        self._last = 0.0
        if self.path.is_dir():
            raise ValueError(
                f"checkpoint: {self.path} is a directory; give a file in it, e.g. "
                f"{self.path / 'sweep.ckpt'}"
            )
        if self.path.exists():
            self._load()

    def _load(self) -> None:
        raw = self.path.read_bytes()
        head, _, rest = raw.partition(b"\n")
        digest, _, payload = rest.partition(b"\n")
        if head + b"\n" != _MAGIC:
            raise ValueError(f"checkpoint: {self.path} is not a sweep checkpoint")
        if hashlib.sha256(payload).hexdigest().encode() != digest:
            raise ValueError(f"checkpoint: {self.path} is corrupt (checksum mismatch)")
        state = pickle.loads(payload)
        if state["key"] != self.key:
            raise ValueError(f"checkpoint: {self.path} belongs to a sweep over other points")
        if self.entropy is not None and state["entropy"] != self.entropy:
            raise ValueError(
                f"checkpoint: {self.path} was written with seed "
                f"{state['entropy']}, this sweep has seed {self.entropy}"
            )
        self.entropy = state["entropy"]
        # points that failed are tried again
        self.done = {i: o for i, o in state["done"].items() if o[0]}

    def save(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < CHECKPOINT_INTERVAL:
            return
        self._last = now
        payload = pickle.dumps({"key": self.key, "entropy": self.entropy, "done": self.done})
        data = _MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=self.path.name + ".")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def _points_key(points: list[Any]) -> str:
    try:
        return hashlib.sha256(pickle.dumps(points)).hexdigest()
    except Exception as exc:
        raise TypeError(f"grid: points must be picklable for a checkpoint ({exc})") from None


_TASKS_PER_WORKER = 16
"""Tasks per worker that :func:`sweep` aims at when it chooses ``chunksize``: enough that
the last tasks, handed to whichever worker is free, leave little idle time at the end."""


def _auto_chunksize(points: int, workers: int) -> int:
    """Points per task for ``points`` points on ``workers`` workers: ``points // (16 ·
    workers)``, at least 1 (that many tasks per worker).

    Examples
    --------
    >>> _auto_chunksize(150, 2), _auto_chunksize(1681, 2), _auto_chunksize(10, 4)
    (4, 52, 1)
    """
    points = as_int("points", points, 0)
    workers = as_int("workers", workers, 1)
    return max(1, points // (_TASKS_PER_WORKER * workers))


def _slots(executor: object) -> int | None:
    """The workers ``executor`` runs on, when it says: an int (local processes), a
    ``distributed`` client's executor (its workers' threads); None for other executors."""
    if isinstance(executor, (int, np.integer)) and not isinstance(executor, bool):
        return int(executor) if executor > 0 else None
    client = getattr(executor, "_client", None)
    if type(executor).__module__.startswith("distributed") and client is not None:
        try:
            return max(1, int(sum(client.nthreads().values())))
        except Exception:  # a client that cannot say: keep one point per task
            return None
    return None


def sweep(
    fn: Callable[[Any, np.random.Generator], Any],
    grid: Mapping[str, Sequence[Any] | NDArray[Any]] | Sequence[Any],
    executor: int | cf.Executor | None = None,
    seed: int | None = None,
    progress: bool = True,
    checkpoint: str | os.PathLike[str] | None = None,
    chunksize: int | None = None,
) -> SweepResult:
    """Evaluate ``fn(point, rng)`` at every point of ``grid``, anywhere, reproducibly.

    Parameters
    ----------
    fn : callable
        ``fn(point, rng) -> output``: a mapping of variable names to numbers or arrays (each
        stacked over the grid by ``result[name]``), or any other object (the variable
        ``"value"``). Must be picklable (a module-level function or a
        :func:`functools.partial` of one) unless ``executor`` is None.
    grid : mapping or sequence
        A mapping of named axes ``{"ky": [...], "kz": [...]}``, evaluated over their outer
        product (points are dicts ``{"ky": v, "kz": w}``), or a sequence of points (one axis
        ``"point"``).
    executor : None, int or concurrent.futures.Executor, optional
        None: serial, in this process. An int: that many local processes (a pool created and
        shut down here). Any :class:`concurrent.futures.Executor`, e.g. a Dask cluster's
        ``distributed.Client(address).get_executor()``.
    seed : int, optional
        Root of the per-point seeds; None draws fresh entropy (stored in ``result.seed``).
    progress : bool, default True
        A tqdm bar over the points.
    checkpoint : path, optional
        A file that keeps the points done; a sweep over the same points resumes from it
        (evaluating only what is missing, retrying failed points), written atomically.
    chunksize : int, optional
        Points per task given to ``executor`` (run one after the other in one worker; unused
        serially). More than one spreads what each task costs the executor over its points:
        on a Dask worker the task's messages and its event loop's work, several ms of CPU
        per task, which short points (tens of ms) notice. Keep the number of tasks, points
        / ``chunksize``, several times the number of workers, so that they stay busy to the
        end. None: ``points // (16 · workers)``, at least 1, when the executor says how many
        workers it has (an int; a ``distributed`` client's executor), else 1.

    Returns
    -------
    SweepResult
        Outputs labelled by the grid's axes, failures with their point and error.

    Raises
    ------
    TypeError
        ``grid`` or ``executor`` of the wrong type, or ``fn`` not picklable for local
        processes.
    ValueError
        An empty grid or axis, ``executor`` outside 1 to 1024 or ``chunksize`` < 1, or a
        ``checkpoint`` that is a directory, belongs to another sweep (other points or seed)
        or is corrupt.

    Notes
    -----
    Point ``k`` (C order over the grid) gets ``numpy.random.default_rng(children[k])`` with
    ``children = numpy.random.SeedSequence(seed).spawn(n_points)``: its random stream does
    not depend on the executor, on the number of workers or on the order in which points
    complete, so the outputs are bitwise identical however the sweep is run (and whatever
    ``chunksize``). A point whose
    ``fn`` raises is recorded in ``result.failures`` (index, point, error, traceback) and
    its outputs are NaN; the other points go on. Under Dask a task whose worker dies is
    rerun on another worker; a local pool that loses a process is rebuilt for the points
    still pending (:data:`POOL_RESTARTS` times), then runs the points a break involved one
    at a time, so that a point that kills its worker is recorded as failed and the others
    complete.

    Examples
    --------
    >>> import milc
    >>> def noisy_square(point, rng):
    ...     return {"y": point["x"] ** 2, "noise": rng.normal()}
    >>> res = milc.sweep(noisy_square, {"x": [1.0, 2.0, 3.0]}, seed=1, progress=False)
    >>> res["y"]
    array([1., 4., 9.])
    >>> bool((res["noise"] == milc.sweep(noisy_square, {"x": [1.0, 2.0, 3.0]}, seed=1,
    ...                                  progress=False)["noise"]).all())
    True
    """
    if not callable(fn):
        raise TypeError(f"fn: expected a callable fn(point, rng), got {type(fn).__name__}")
    axes, shape, points = _grid(grid)
    seed = as_seed("seed", seed)
    n = len(points)
    if chunksize is None:
        slots = _slots(executor)
        chunksize = 1 if slots is None else _auto_chunksize(n, slots)
    chunksize = as_int("chunksize", chunksize, 1)
    ck = _Checkpoint(checkpoint, _points_key(points), seed) if checkpoint is not None else None
    root = np.random.SeedSequence(ck.entropy if ck is not None and ck.entropy is not None else seed)
    entropy = int(root.entropy)  # type: ignore[arg-type]
    if ck is not None:
        ck.entropy = entropy
    seqs = root.spawn(n)
    done: dict[int, tuple[bool, Any, str]] = dict(ck.done) if ck is not None else {}
    todo = [k for k in range(n) if k not in done]
    if isinstance(executor, (int, np.integer, cf.ProcessPoolExecutor)):
        try:
            pickle.dumps(fn)
        except Exception as exc:
            raise TypeError(
                "fn: must be picklable to run on local processes (a module-level function "
                f"or a functools.partial of one): {exc}"
            ) from None
    ex, owned = resolve_executor(executor)
    pool = [ex]  # the executor in use (a broken local pool is replaced)
    from tqdm import tqdm

    bar = tqdm(total=n, initial=n - len(todo), disable=not progress, desc="sweep", unit="point")

    def record(k: int, outcome: tuple[bool, Any, str]) -> None:
        done[k] = outcome
        bar.update(1)
        if ck is not None:
            ck.done[k] = outcome
            ck.save()

    try:
        if ex is None:
            for k in todo:
                record(k, _evaluate(fn, points[k], seqs[k]))
        else:
            run = _run_parallel(pool, owned, fn, points, seqs, todo, executor, chunksize)
            for k, outcome in run:
                record(k, outcome)
    finally:
        bar.close()
        if ck is not None:
            ck.save(force=True)
        if owned and pool[0] is not None:
            pool[0].shutdown(wait=True, cancel_futures=True)
    outputs: list[Any] = [None] * n
    failures = []
    for k in range(n):
        ok, out, tb = done[k]
        if ok:
            outputs[k] = out
        else:
            idx = tuple(int(i) for i in np.unravel_index(k, shape))
            failures.append(SweepFailure(idx, points[k], str(out), tb))
    return SweepResult(axes, shape, points, outputs, failures, entropy)


def _run_parallel(
    pool: list[cf.Executor | None],
    owned: bool,
    fn: Any,
    points: list[Any],
    seqs: list[np.random.SeedSequence],
    todo: list[int],
    spec: Any,
    chunksize: int,
) -> Iterator[tuple[int, tuple[bool, Any, str]]]:
    """Submit the pending points, ``chunksize`` per task, yield ``(index, outcome)`` as they
    complete; a broken local pool is rebuilt for what is still pending."""
    pending = list(todo)
    restarts = 0
    while pending:
        isolate = restarts > POOL_RESTARTS
        ex = pool[0]
        assert ex is not None
        broken: list[int] = []
        if isolate:
            # one point at a time: a break names the point that caused it
            for k in pending:
                fut = ex.submit(_evaluate_chunk, fn, [points[k]], [seqs[k]])
                try:
                    outcome = fut.result()[0]
                except cf.process.BrokenProcessPool:
                    yield k, (False, "BrokenProcessPool: the worker process died running it", "")
                    ex.shutdown(wait=True, cancel_futures=True)
                    pool[0] = ex = resolve_executor(spec)[0]
                    assert ex is not None
                    continue
                except Exception as exc:
                    outcome = (False, f"{type(exc).__name__}: {exc}", traceback.format_exc())
                yield k, outcome
            return
        chunks = [pending[i : i + chunksize] for i in range(0, len(pending), chunksize)]
        futures = {
            ex.submit(_evaluate_chunk, fn, [points[k] for k in ks], [seqs[k] for k in ks]): ks
            for ks in chunks
        }
        for fut in cf.as_completed(futures):
            ks = futures[fut]
            try:
                outcomes = fut.result()
            except cf.process.BrokenProcessPool:
                broken.extend(ks)
                continue
            except Exception as exc:  # the task itself could not run (pickling, lost worker)
                failed = (False, f"{type(exc).__name__}: {exc}", traceback.format_exc())
                outcomes = [failed] * len(ks)
            yield from zip(ks, outcomes, strict=True)
        pending = sorted(broken)
        if pending:
            if not owned:
                for k in pending:
                    yield k, (False, "BrokenProcessPool: a worker process died", "")
                return
            restarts += 1
            ex.shutdown(wait=True, cancel_futures=True)
            pool[0] = resolve_executor(spec)[0]


#: What a Dask executor needs when distributed is missing.
NEEDS_DASK = 'a Dask executor needs distributed: pip install "milc-ilc[fleet]"'


def dask_worker_config() -> dict[str, Any]:
    """Dask configuration for the workers of a cluster that runs sweeps of short points.

    Returns
    -------
    dict
        ``{"distributed.worker.profile.enabled": False,
        "distributed.nanny.pre-spawn-environ": {...}}``: Dask's statistical profiler off,
        and the environment Dask's nanny gives its worker processes (Dask's current default,
        ``OMP_NUM_THREADS=1`` etc.) without ``MALLOC_TRIM_THRESHOLD_``. Pass it to
        ``dask.config.set`` before starting the workers (``distributed.LocalCluster``, or
        the process that starts ``dask worker``); a deployed cluster takes the same keys
        from its YAML configuration.

    Raises
    ------
    ImportError
        Dask is not installed (``pip install "milc-ilc[fleet]"``).

    Notes
    -----
    Both settings act in the worker processes and are read when they start, so
    :func:`sweep` cannot change them from the tasks it submits. With Dask's defaults the
    worker's event loop samples the task thread's stack every 10 ms (the profiler), and
    glibc's malloc, its trim threshold fixed at 64 KiB by the nanny, no longer adapts its
    mmap threshold: every allocation of 128 KiB or more (a trial's signals at N = 3000) is
    mapped afresh, page-faulted in and unmapped when freed. What each costs the fleet
    study's points is measured by ``benches/bench_fleet_factors.py`` (see the benchmarks
    page). What is given up: the profile page of Dask's dashboard, and memory that a worker
    would have returned to the system sooner after freeing it.

    Examples
    --------
    >>> import milc
    >>> conf = milc.dask_worker_config()
    >>> conf["distributed.worker.profile.enabled"]
    False
    >>> "MALLOC_TRIM_THRESHOLD_" in conf["distributed.nanny.pre-spawn-environ"]
    False
    """
    try:
        import dask
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(NEEDS_DASK) from exc
    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    return {"distributed.worker.profile.enabled": False, "distributed.nanny.pre-spawn-environ": env}


def connect_dask(address: str) -> tuple[cf.Executor, Any]:
    """``(executor, client)`` for the Dask scheduler at ``address`` (``dask://HOST:PORT``,
    or a Dask address such as ``tcp://HOST:PORT``); close the client when done. Needs
    ``distributed`` (``pip install "milc-ilc[fleet]"``)."""
    if not isinstance(address, str):
        raise TypeError(f"address: expected a string, got {type(address).__name__}")
    scheme, sep, rest = address.partition("://")
    if not sep or not rest or scheme not in ("dask", "tcp", "tls", "inproc", "ws", "wss"):
        raise ValueError(f"address: expected dask://HOST:PORT, got {address!r}")
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(NEEDS_DASK) from exc
    make: Any = distributed.Client
    client = make(f"tcp://{rest}" if scheme == "dask" else address, timeout=30)
    return client.get_executor(), client
