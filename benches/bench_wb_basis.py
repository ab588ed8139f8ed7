"""Timing of reference evaluation and wire-bonder basis evaluation (the core's term
evaluation of the preset tables vs the same arithmetic in NumPy).

Run: python benches/bench_wb_basis.py [N]   (default N = 10**6)
"""

from __future__ import annotations

import sys
import time

import numpy as np

from milc import reference as R
from milc.wirebonder import BASIS_NAMES, basis, basis_spec, constants


def best(f, k=5):
    t = np.inf
    for _ in range(k):
        t0 = time.perf_counter()
        f()
        t = min(t, time.perf_counter() - t0)
    return t


def numpy_psi1(d, geo):
    arm, g = geo[0], geo[5]
    gm, gd, gdd = -d[0, :, 2] / arm, -d[1, :, 2] / arm, -d[2, :, 2] / arm
    s, c = np.sin(gm), np.cos(gm)
    out = np.zeros((d.shape[1], 3, 6))
    out[:, 0, 0] = d[2, :, 0]
    out[:, 1, 1] = d[2, :, 1]
    out[:, 1, 2] = gdd * s + gd**2 * c
    out[:, 2, 2] = d[2, :, 1] * s - g * c
    out[:, 1, 3] = gdd * c - gd**2 * s
    out[:, 2, 3] = d[2, :, 1] * c + g * s
    out[:, 2, 4] = gdd
    out[:, 2, 5] = gm
    return out


def main(n: int) -> None:
    fs = float(n)  # a one-second trial
    r = R.point_to_point([0.01, 0.02, -0.004], [0.3, 0.5, 0.4], [0.1, 0.2, 0.3], n, fs)
    geo = tuple(v for _, v in constants(None))
    print(f"N = {n}")
    t = best(lambda: r.shifted(0.5).stacked())
    print(f"  reference pos..snap, 3 channels, shifted: {t * 1e3:8.2f} ms")
    d = np.ascontiguousarray(r.shifted(0.5).stacked())
    t = best(lambda: numpy_psi1(d, geo))
    print(f"  NumPy psi1 (same arithmetic):             {t * 1e3:8.2f} ms")
    xyz = ("x", "y", "z")
    for name in BASIS_NAMES:
        spec = basis_spec(name, shift=0.5)
        t_rust = best(lambda spec=spec: spec._evaluate(d, xyz, {}))
        t_all = best(lambda name=name: basis(name, r, shift=0.5))
        print(f"  {name:6s} core {t_rust * 1e3:8.2f} ms | basis() {t_all * 1e3:8.2f} ms")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10**6)
