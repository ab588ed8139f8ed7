"""Running identification experiments on a plant: excitation at the feedforward input,
baselines on a moving stage, constant-velocity scans."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_float_array, as_positive_int, check_finite
from ..reference import Reference
from ._design import Multisine

__all__ = ["ExperimentData", "run_experiment", "scan"]


@dataclass(frozen=True)
class ExperimentData:
    """Recorded experiments: ``f`` (nexp, n, nu) injected at the feedforward input, ``y``
    (nexp, n, ny) the outputs' response to it, with the design that produced them (or None).

    ``y`` is the measured output, less the output of a baseline run without excitation
    when ``baseline`` (nexp, n, ny) holds those runs (see :func:`run_experiment`). The
    parameters are also the attributes.

    Parameters
    ----------
    f : numpy.ndarray, shape (nexp, n, nu)
        The excitation of each experiment (input units).
    y : numpy.ndarray, shape (nexp, n, ny)
        The outputs' response to it (output units).
    fs : float
        Sample rate in Hz.
    design : Multisine or None
        The design the experiments ran.
    baseline : numpy.ndarray (nexp, n, ny) or None
        The outputs of runs without excitation, subtracted from ``y``.

    Examples
    --------
    >>> import numpy as np
    >>> from milc import ident
    >>> ms = ident.multisine(1000.0, 100, 10.0, 100.0, periods=2)
    >>> f = ms.signal(0)[None]  # one experiment on a pure gain of 2
    >>> data = ident.ExperimentData(f=f, y=2 * f, fs=1000.0, design=ms)
    >>> frf = ident.estimate_frf(data)
    >>> bool(np.allclose(frf.H, 2.0))
    True
    """

    f: NDArray[np.float64]
    y: NDArray[np.float64]
    fs: float
    design: Multisine | None = None
    baseline: NDArray[np.float64] | None = None


def scan(n: int, fs: float, velocity: ArrayLike, center: ArrayLike) -> Reference:
    """A constant-velocity reference of ``n`` samples for identification on a moving stage:
    ``center + velocity·(t − t_mid)``, at ``center`` halfway through the record (one value
    per channel).

    Scanning faster than the excitation's own velocity keeps every sample sliding, so
    Coulomb friction is a constant force and the FRF is that of
    ``WireBonder.process_sensitivity(coulomb="sliding")``; give 0 for an axis that holds.
    """
    n = as_positive_int("n", n)
    v = np.atleast_1d(as_float_array("velocity", velocity))
    c = np.atleast_1d(as_float_array("center", center))
    if v.ndim != 1 or c.shape != v.shape:
        raise ValueError(
            f"velocity and center: expected two vectors of one length, got {v.shape} and {c.shape}"
        )
    check_finite("velocity", v)
    check_finite("center", c)
    return Reference.ramp(c - v * (n - 1) / (2 * float(fs)), v, n, fs)


def run_experiment(
    plant: Any,
    excitation: Multisine,
    reference: Reference | ArrayLike | None = None,
    *,
    baseline: bool | None = None,
    progress: bool = False,
) -> ExperimentData:
    """Inject each experiment of ``excitation`` at the feedforward input of ``plant``.

    ``plant`` is a :class:`milc.plants.Plant`: ``plant.run(reference, f)`` gets a
    :class:`milc.reference.Reference` and returns an object with ``.y`` (n, ny). ``reference``
    (a Reference, or positions (n, ny) taken through ``Reference.from_samples``; default: all
    zeros, ``plant.ny`` channels) is followed during the experiment; it must be as long as
    the excitation. With a constant reference the recorded output is ``y = S0 r + J0 f``, and
    the estimator discards the transient periods.

    A moving reference keeps friction out of the small-signal dynamics (a stage scanning at
    constant velocity sees Coulomb friction as a constant force, see
    ``WireBonder.process_sensitivity(coulomb="sliding")``), but its own response is not
    periodic. ``baseline=True`` then runs the reference once more per experiment without
    excitation and records ``y − y_baseline``, the response to ``f`` (exact for a linear
    loop; the baseline's noise adds to the noise estimate, and each baseline is a run of
    the plant: a ``WireBonder`` advances its trial counter, hence its noise stream, twice
    per experiment). ``baseline=None`` (default) does this exactly when the reference is not
    constant in time.
    """
    n = excitation.n
    fs_plant = getattr(plant, "fs", excitation.fs)
    if abs(float(fs_plant) - excitation.fs) > 1e-9 * excitation.fs:
        raise ValueError(
            f"excitation: designed for fs = {excitation.fs} Hz but the plant runs at {fs_plant} Hz"
        )
    if reference is None:
        ny = getattr(plant, "ny", excitation.nu)
        ref = Reference.constant(np.zeros(int(ny)), n, excitation.fs)
    elif isinstance(reference, Reference):
        ref = reference
    else:
        pos = as_float_array("reference", reference)
        check_finite("reference", pos)
        ref = Reference.from_samples(pos, excitation.fs)
    if ref.n != n:
        raise ValueError(f"reference: expected {n} samples (the excitation's), got {ref.n}")
    if baseline is None:
        baseline = bool(np.any(ref.vel != 0))
    fs_list, ys, y0s = [], [], []
    it = range(excitation.n_experiments)
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="experiments")
    for e in it:
        f = excitation.signal(e)
        y = np.asarray(plant.run(ref, f).y, dtype=float)
        if baseline:
            y0 = np.asarray(plant.run(ref, np.zeros_like(f)).y, dtype=float)
            y0s.append(y0)
            y = y - y0
        fs_list.append(f)
        ys.append(y)
    return ExperimentData(
        np.stack(fs_list),
        np.stack(ys),
        excitation.fs,
        excitation,
        np.stack(y0s) if baseline else None,
    )
