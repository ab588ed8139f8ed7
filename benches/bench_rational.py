"""Timing of one rational-basis update (RationalBasisILC.update) on the two-mass axis:
N = 3000 samples, nθ = 8 (6 numerator columns, 2 denominator parameters), 5 inner
iterations, SK and IV, against a plain BasisILC update on the same numerator and against the
NumPy inner iteration the core's replaced (``tests/rational_reference.py``), in the same run.

Run: python benches/bench_rational.py [N]   (default N = 3000)
"""

from __future__ import annotations

import pathlib
import sys
import time

import numpy as np

import milc
from milc import reference as R

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
import rational_reference as ref  # noqa: E402


def best(f, k=15):
    """Best wall time and best CPU time of this process (the latter less sensitive to a
    crowded machine), seconds."""
    wall = cpu = np.inf
    for _ in range(k):
        t0, c0 = time.perf_counter(), time.process_time()
        f()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def main(n: int) -> None:
    axis = milc.plants.two_mass_axis()
    r = R.point_to_point(0.01, 0.06, 0.05, n, axis.fs)
    b = milc.BasisBuilder(r, shift=0.5)
    for name, term in (
        ("b0", "pos_x"),
        ("b1", "vel_x"),
        ("b2", "acc_x"),
        ("b3", "jerk_x"),
        ("b4", "snap_x"),
        ("fc", "tanh(vel_x/0.001)"),
    ):
        b.add(name, x=term)
    basis = b.build()
    J = axis.process_sensitivity(n)
    e = axis.run(r).e
    theta = (
        np.concatenate(
            [[0.0], np.asarray(axis.rational_theta)[:4], [0.0], np.asarray(axis.rational_theta)[4:]]
        )
        * 0.9
    )
    print(f"N = {n}, nθ = {basis.ntheta} + 2, J: {J!r}")
    print("                                          wall ms    CPU ms")
    t_j = best(lambda: J.apply(e), 50)
    print(f"  one product J·u:                       {t_j[0] * 1e3:8.3f}  {t_j[1] * 1e3:8.3f}")
    for method in ("sk", "iv"):
        ln = milc.RationalBasisILC(
            J, axis.denominator(), We=1e6, Wf=1e-12, method=method, inner_iterations=5, tol=0.0
        )
        ln.update(theta, e, basis)  # JΨ cached, as in a trial loop on one task
        t = best(lambda ln=ln: ln.update(theta, e, basis))
        print(f"  rational {method}, 5 inner iterations:  {t[0] * 1e3:8.3f}  {t[1] * 1e3:8.3f}")
        t_np = best(lambda ln=ln: ref.update(ln, theta, e, basis))
        print(
            f"    NumPy reference iteration:           {t_np[0] * 1e3:8.3f}  {t_np[1] * 1e3:8.3f}"
            f"   (core {t_np[0] / t[0]:.1f}x faster, wall)"
        )
    lin = milc.BasisILC(J, We=1e6, Wf=1e-12)
    lin.update(theta[:6], e, basis)
    t = best(lambda: lin.update(theta[:6], e, basis))
    print(f"  BasisILC (numerator only, cached):     {t[0] * 1e3:8.3f}  {t[1] * 1e3:8.3f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3000)
