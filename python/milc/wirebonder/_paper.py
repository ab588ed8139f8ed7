"""The paper's tasks and weights on the wire bonder (Fig. III.1, III.2–III.8, V.5), defined
once."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import reference as R
from .._errors import InvalidArgumentError
from .._validate import as_positive, as_real
from ._bases import basis
from ._plant import WireBonder

#: The paper's task (Fig. III.1): all axes move at once, x/y/z by these distances (m; z is
#: the bond tip, γ = −z/l) ...
PAPER_DISTANCE: tuple[float, float, float] = (3e-3, 4e-3, -2e-3)
#: ... in these motion times (s) ...
PAPER_DURATION: tuple[float, float, float] = (0.03, 0.035, 0.012)
#: ... starting at these times (s), on 7th-order (``"poly7"``) profiles.
PAPER_START: tuple[float, float, float] = (0.02, 0.03, 0.05)
#: Samples per trial of the paper's runs (0.3 s at 10 kHz).
PAPER_SAMPLES = 3000
#: The paper's weights on normalised signals: We = 1, Wf = 4e-4, WΔf = 0 (III.2).
PAPER_WE = 1.0
PAPER_WF = 4e-4
PAPER_WDF = 0.0


def paper_task(
    plant: WireBonder,
    n: int = PAPER_SAMPLES,
    scale: ArrayLike = (1.0, 1.0, 1.0),
    *,
    distance: ArrayLike = PAPER_DISTANCE,
    duration: ArrayLike = PAPER_DURATION,
    start: ArrayLike = PAPER_START,
    profile: str = "poly7",
) -> R.Reference:
    """The paper's point-to-point task on ``plant`` (Fig. III.1), z starting at rest.

    ``scale`` changes each axis' distance by that factor and its motion time by √factor, so
    the peak acceleration stays the same: the setpoint change of III.7–III.8.

    Parameters
    ----------
    plant : WireBonder
        Gives the sample rate and the z equilibrium the move starts from.
    n : int
        Samples per trial.
    scale : array_like, shape (3,)
        Per-axis distance factor (motion time by its square root).
    distance, duration, start : array_like, shape (3,)
        The moves (m, s, s); the paper's by default.
    profile : str
        ``"poly7"`` (the paper's) or ``"snap"``, see :func:`milc.reference.point_to_point`.

    Returns
    -------
    milc.reference.Reference
        Channels ``x, y, z``.

    Raises
    ------
    ValueError
        A move that does not end within the trial, or a non-finite value (named).

    Examples
    --------
    >>> from milc.wirebonder import WireBonder, paper_task
    >>> wb = WireBonder(fidelity="rigid")
    >>> r = paper_task(wb, 1000)
    >>> [round(float(v), 4) for v in r.pos[-1, :2]]
    [0.003, 0.004]
    """
    s = np.asarray(scale, dtype=np.float64)
    return R.point_to_point(
        np.asarray(distance, dtype=np.float64) * s,
        np.asarray(duration, dtype=np.float64) * np.sqrt(s),
        start,
        n,
        plant.fs,
        initial=[0.0, 0.0, plant.equilibrium_z()],
        profile=profile,
    )


class PaperScales(NamedTuple):
    """The paper's normalisation (:func:`paper_scales`).

    Parameters
    ----------
    error : numpy.ndarray, shape (3,)
        The feedback-only ``max |e|`` per axis (m).
    feedforward : numpy.ndarray, shape (3,)
        The peak of the nominal rigid-model feedforward per input (input units).

    Examples
    --------
    >>> from milc import wirebonder as W
    >>> wb = W.WireBonder()
    >>> scales = W.paper_scales(wb, W.paper_task(wb, 1000))
    >>> scales.error.shape, scales.feedforward.shape
    ((3,), (3,))
    """

    #: the feedback-only ``max |e|`` per axis (m)
    error: NDArray[np.float64]
    #: the peak of the nominal rigid-model feedforward per input
    feedforward: NDArray[np.float64]


class PaperWeights(NamedTuple):
    """SI weights of the learning laws (:func:`paper_weights`), one value per channel.

    Parameters
    ----------
    We : numpy.ndarray, shape (3,)
        Error weight (1/m²).
    Wf, Wdf : numpy.ndarray, shape (3,)
        Feedforward and feedforward-change weights (1/input unit²).

    Examples
    --------
    >>> from milc import wirebonder as W
    >>> wb = W.WireBonder()
    >>> w = W.paper_weights(wb, W.paper_task(wb, 1000))
    >>> w.We.shape, bool((w.We > 0).all())
    ((3,), True)
    """

    We: NDArray[np.float64]
    Wf: NDArray[np.float64]
    Wdf: NDArray[np.float64]


def paper_scales(plant: WireBonder, reference: R.Reference) -> PaperScales:
    """The paper's normalisation of ``plant`` on ``reference``: (e_scale, f_scale).

    ``e_scale`` is the feedback-only ``max |e|`` per axis (trial 0 of a plant like ``plant``:
    same parameters, fidelity, input and seed), ``f_scale`` the peak per input of the nominal
    rigid-model feedforward (Ψ1 with the rigid plant's θ in force mode, Ψm in current mode).

    Parameters
    ----------
    plant : WireBonder
        The plant; not run itself (its trial counter is left alone).
    reference : milc.reference.Reference
        The task.

    Returns
    -------
    PaperScales
        ``error`` (3,) in m and ``feedforward`` (3,) in the plant's input units.

    Examples
    --------
    >>> from milc.wirebonder import WireBonder, paper_scales, paper_task
    >>> wb = WireBonder(fidelity="rigid")
    >>> s = paper_scales(wb, paper_task(wb, 1000))
    >>> s.error.shape, s.feedforward.shape
    ((3,), (3,))
    """
    fresh = WireBonder(plant.params, fidelity=plant.fidelity, input=plant.input, seed=plant.seed)
    e0 = np.max(np.abs(fresh.run(reference, None, trial=0).e), axis=0)
    rigid = WireBonder(plant.params, fidelity="rigid", input=plant.input)
    name = "psi_m" if plant.input == "current" else "psi1"
    f0 = basis(name, reference, plant.params).feedforward(rigid.true_theta(name))
    return PaperScales(np.asarray(e0, dtype=np.float64), np.max(np.abs(f0), axis=0))


def paper_weights(
    plant: WireBonder,
    reference: R.Reference,
    we: float | Sequence[float] = PAPER_WE,
    wf: float | Sequence[float] = PAPER_WF,
    wdf: float | Sequence[float] = PAPER_WDF,
    *,
    scales: PaperScales | None = None,
) -> PaperWeights:
    """SI weights equivalent to ``we``, ``wf``, ``wdf`` on the paper's normalised signals.

    We = we / e_scale², Wf = wf / f_scale², WΔf = wdf / f_scale² per channel, with the scales
    of :func:`paper_scales` (errors by the feedback-only max error, feedforward by the nominal
    rigid-model peak). The defaults are the paper's weights (III.2).

    Parameters
    ----------
    plant : WireBonder
        The plant the weights are for.
    reference : milc.reference.Reference
        The task.
    we, wf, wdf : float or sequence of 3 floats
        Weights on the normalised signals.
    scales : PaperScales, optional
        ``paper_scales(plant, reference)`` when already known (saves a feedback-only run).

    Returns
    -------
    PaperWeights
        ``We``, ``Wf``, ``Wdf``, one value per channel (unpacks as a tuple).

    Examples
    --------
    >>> import milc
    >>> from milc.wirebonder import WireBonder, paper_task, paper_weights
    >>> wb = WireBonder(fidelity="rigid")
    >>> r = paper_task(wb, 1000)
    >>> We, Wf, Wdf = paper_weights(wb, r)
    >>> learner = milc.BasisILC(wb.process_sensitivity(1000).block_diagonal(), We, Wf, Wdf)
    """
    e_s, f_s = paper_scales(plant, reference) if scales is None else scales
    return PaperWeights(
        np.asarray(we, dtype=np.float64) / e_s**2,
        np.asarray(wf, dtype=np.float64) / f_s**2,
        np.asarray(wdf, dtype=np.float64) / f_s**2,
    )


def proportional_yz(
    rx: R.Reference,
    ry: R.Reference,
    c: float,
    l: float = 0.1,  # noqa: E741
    z_initial: float = 0.0,
) -> R.Reference:
    """A wire-bonder task [rx, ry, rz] with proportional accelerations r̈y = c·r̈γ (V.5).

    γ = −z/l, so rz = z_initial − (l/c)(ry − ry(0)): the Z moves are the Y moves scaled by
    −l/c.

    Parameters
    ----------
    rx, ry : milc.reference.Reference
        Single-channel references on the same grid.
    c : float
        The proportionality constant (finite, non-zero).
    l : float
        The arm length of the plant in m (> 0; default 0.1 m, as :data:`AB383_LIKE`).
    z_initial : float
        Where z starts (m).

    Returns
    -------
    milc.reference.Reference
        Three channels.

    Raises
    ------
    ValueError
        ``c`` zero or not finite, ``l <= 0``, a reference with more than one channel or
        grids that differ.

    Examples
    --------
    >>> from milc import reference as R
    >>> from milc.wirebonder import proportional_yz
    >>> rx = R.point_to_point(3e-3, 0.03, 0.02, 1000, 1e4)
    >>> ry = R.point_to_point(4e-3, 0.035, 0.03, 1000, 1e4)
    >>> r = proportional_yz(rx, ry, c=2.0)
    >>> round(float(r.pos[-1, 2]), 4)  # −(l/c)·4 mm
    -0.0002
    """
    cc = as_real("c", c)
    if cc == 0:
        raise InvalidArgumentError("c: expected a non-zero proportionality constant", argument="c")
    ll = as_positive("l", l)
    z0 = as_real("z_initial", z_initial)
    for name, r in (("rx", rx), ("ry", ry)):
        if not isinstance(r, R.Reference) or r.channels != 1:
            raise ValueError(f"{name}: expected a single-channel Reference")
    rx._check_compatible(ry, "ry")
    rz = R.Reference([z0], [[p.scaled(-ll / cc) for p in ry._pieces[0]]], ry.n, ry.fs, ry.t0)
    return R.stack(rx, ry, rz)
