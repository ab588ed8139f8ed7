"""Cost of one basis selection (milc.select_basis) on the virtual wire bonder: N = 3000
samples, 3 axes, 60 candidates of milc.candidate_library, two feedback-only training trials
and one held-out setpoint; the time of the lifting (JΨ_k: one product per candidate and
trial) against the whole selection, and the terms chosen.

Run: python benches/bench_select.py [N] [fidelity]   (default N = 3000, fidelity rigid)
"""

from __future__ import annotations

import sys

import numpy as np
from bench_rational import best  # best wall and CPU time of k runs

import milc
from milc import reference as R
from milc import wirebonder as W


def main(n: int, fidelity: str) -> None:
    wb = W.WireBonder(fidelity=fidelity)
    z0 = wb.equilibrium_z()

    def ref(dx: float, dy: float, dz: float) -> R.Reference:
        return R.point_to_point(
            [dx, dy, dz], [0.03, 0.035, 0.012], [0.02, 0.03, 0.05], n, wb.fs, initial=[0, 0, z0]
        )

    J = wb.process_sensitivity(n)
    lib = milc.candidate_library(["x", "y", "z"], snap=False, cross=False, acc_pos=False, shift=0.5)
    zero = np.zeros((n, 3))
    train = [
        (r, zero, wb.run(r, zero).e) for r in (ref(3e-3, 4e-3, -2e-3), ref(-2e-3, 5e-3, -1e-3))
    ]
    valid = [(r, zero, wb.run(r, zero).e) for r in (ref(4e-3, -3e-3, -1.5e-3),)]
    We = 1 / np.array([7e-5, 6e-5, 1e-4]) ** 2
    Wf = 4e-4 / np.array([57.0, 27.0, 0.3]) ** 2
    print(f"N = {n}, {lib.ntheta} candidates, {len(train)} + {len(valid)} trials, J: {J!r}")
    psis = [lib.evaluate(r).columns for r, _, _ in train + valid]
    t_j = best(lambda: [J.apply(p[:, :, k]) for p in psis for k in range(lib.ntheta)], 3)
    t_sel = best(lambda: milc.select_basis(J, lib, train, valid, We=We, Wf=Wf), 3)
    sel = milc.select_basis(J, lib, train, valid, We=We, Wf=Wf)
    prods = lib.ntheta * len(psis)
    print("                                          wall ms    CPU ms")
    what = f"{prods} products JΨ_k (the lifting):"
    print(f"  {what:<37} {t_j[0] * 1e3:8.1f}  {t_j[1] * 1e3:8.1f}")
    what = f"select_basis, {len(sel.steps)} steps:"
    print(f"  {what:<37} {t_sel[0] * 1e3:8.1f}  {t_sel[1] * 1e3:8.1f}")
    print(sel.table())


if __name__ == "__main__":
    main(
        int(sys.argv[1]) if len(sys.argv) > 1 else 3000,
        sys.argv[2] if len(sys.argv) > 2 else "rigid",
    )
