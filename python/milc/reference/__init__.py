"""Setpoints with analytic derivatives up to snap (the references r_j of the paper).

A :class:`Reference` is a set of channels, each an initial value plus a superposition of
rest-to-rest moves; every move is a piecewise polynomial in time, so position, velocity,
acceleration, jerk and snap are evaluated *analytically* at any (fractional) time — never
by finite differences. The sampling grid is ``t_k = t0 + k/fs``, ``k = 0..n-1``
(``t0 = 0`` unless :meth:`Reference.shifted`).

Constructors
------------
- :func:`point_to_point` — one rest-to-rest move per channel: a 7th-order polynomial
  (``profile="poly7"``, continuous jerk, as the paper's setpoints, Fig. III.1) or a
  fixed-shape 4th-order profile of 15 equal segments of piecewise-constant snap
  (``profile="snap"``).
- :func:`snap_limited` — the time-optimal symmetric 4th-order (snap-limited) profile under
  bounds on velocity, acceleration, jerk and snap (Lambrechts, Boerlage & Steinbuch 2005).
- :func:`stack` (channels side by side), ``a + b`` (superposition: sequences of moves),
  :meth:`Reference.scaled` (e.g. ±5 % setpoint changes); the wire bonder's tasks with
  proportional accelerations are :func:`milc.wirebonder.proportional_yz` (paper V.5).

The piecewise engine (:class:`Reference`, :func:`stack`) and the profile generators
(:func:`point_to_point`, :func:`snap_limited`) live in two private modules; this is the
public import path.
"""

from __future__ import annotations

from ._piecewise import ORDERS, Evaluation, Reference, stack
from ._profiles import PROFILES, SnapDurations, point_to_point, snap_limited, snap_limited_durations

__all__ = [
    "ORDERS",
    "PROFILES",
    "Evaluation",
    "Reference",
    "SnapDurations",
    "point_to_point",
    "snap_limited",
    "snap_limited_durations",
    "stack",
]
