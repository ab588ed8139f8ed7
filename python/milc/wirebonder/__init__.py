"""The virtual wire bonder: rigid-body model (A.1) or a realistic stage under feedback, and
the paper's basis sets for it.

A three-axis bond head (X carriage, Y carriage, Z rocker about a pivot) under discrete
per-axis feedback, simulated in Rust: ZOH inputs, fixed-step RK4, saturation.

* Inputs ``u`` (and the feedforward ``f``) are ``[Fx, Fy, a·Fz]`` in N, N, N·m in force mode,
  the left-hand sides of (A.1), or ``[Ix, Iy, Iz]`` in A in current mode, with ``F = K·I``
  through the motor constants (V.2).
* Outputs are ``[x, y, z]`` in m with ``z = −l·γ``; references ``r = [rx, ry, rz]``.
* ``f`` is added to the controller output at the plant input, so the error is
  ``e = S·r − J0·f`` (II.1) with the process sensitivity ``J0 = S·G``
  (:meth:`WireBonder.process_sensitivity`).

``fidelity="rigid"`` is exactly (A.1) under feedback. ``fidelity="realistic"`` adds what real
stages have and the basis functions miss: viscous and (smoothed) Coulomb friction, a cubic
pivot-stiffness polynomial, one flexible mode per axis between actuator and sensor, weak
cross-axis modal coupling, a fractional input delay, position-dependent force ripple, motor
constants of the plant that differ from the nominal ones, encoder quantisation and seeded
measurement noise; each is switched by a ``*_on`` parameter of :class:`Params`. Cogging of
the Z motor (``cogging_on``), a force periodic in z that Ψ3 cannot express, is off by default.

The bases (:func:`basis`, :data:`PRESETS`): ``siso``, ``psi1`` … ``psi4``, ``psi_m``,
``psi_l``, each one table of columns (θ name, term per input row, physical parameter);
:func:`basis_builder` composes custom ones with the wire bonder's rows and coupling terms.

The paper's task and weights (:func:`paper_task`, :func:`paper_weights`, :func:`paper_scales`)
are defined here once; the experiments, examples and benchmarks use them.

Example::

    import numpy as np
    from milc.wirebonder import WireBonder
    wb = WireBonder(fidelity="realistic")
    r = np.zeros((2000, 3)); r[:, 2] = wb.equilibrium_z()
    trial = wb.run(r, np.zeros((2000, 3)))     # trial.y, trial.e, trial.u, trial.f
"""

from __future__ import annotations

from ._bases import (
    BASIS_NAMES,
    PRESETS,
    Column,
    Preset,
    basis,
    basis_builder,
    basis_names,
    basis_spec,
    constants,
)
from ._paper import (
    PAPER_DISTANCE,
    PAPER_DURATION,
    PAPER_SAMPLES,
    PAPER_START,
    PAPER_WDF,
    PAPER_WE,
    PAPER_WF,
    PaperScales,
    PaperWeights,
    paper_scales,
    paper_task,
    paper_weights,
    proportional_yz,
)
from ._params import AB383_LIKE, Params
from ._plant import Trial, WireBonder
from ._population import SPREAD, population

__all__ = [
    "AB383_LIKE",
    "BASIS_NAMES",
    "Column",
    "PAPER_DISTANCE",
    "PAPER_DURATION",
    "PAPER_SAMPLES",
    "PAPER_START",
    "PAPER_WDF",
    "PAPER_WE",
    "PAPER_WF",
    "PRESETS",
    "PaperScales",
    "PaperWeights",
    "Params",
    "SPREAD",
    "Preset",
    "Trial",
    "WireBonder",
    "basis",
    "basis_builder",
    "basis_names",
    "basis_spec",
    "constants",
    "paper_scales",
    "paper_task",
    "paper_weights",
    "population",
    "proportional_yz",
]
