"""The wire bonder's parameters: :class:`Params` comes from the plant crate's table (names,
kinds, defaults, docs and range checks are defined once, in ``milc-plant``)."""

from __future__ import annotations

from .._milc import Params

__all__ = ["AB383_LIKE", "Params"]

AB383_LIKE = Params()
"""Illustrative default parameters of an AB383-like wire bonder (not the confidential real
values): m1 1.2 kg, m2 0.8 kg, m3 0.25 kg, b32y 15 mm, b32z 8 mm, I3xx 2e-4 kg·m², kγ
1.5 N·m/rad, a 80 mm, l 100 mm, fs 10 kHz, bandwidths 150/150/250 Hz (see
:meth:`Params.fields`)."""

# doctest collects a compiled class's methods, but not its static ones: name that one here
__test__ = {"Params.from_toml": Params.from_toml}
