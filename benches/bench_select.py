"""Basis selection (milc.select_basis): its cost on the virtual wire bonder, and what it finds
on a family of selection problems with a known answer (milc.families.selection_problem).

1. The wire bonder: N = 3000 samples, 3 axes, 60 candidates of milc.candidate_library, two
   feedback-only training trials and one held-out setpoint; the time of the lifting (JΨ_k:
   one product per candidate and trial) against the whole selection, and the terms chosen.
2. The family: per problem (2–3 axes, 3–6 true terms, 20–60 candidates, noise 0–1e-2) and
   noise realisation, whether every true term was kept, the spurious terms, and the
   held-out error on noise-free test setpoints against the oracle's (the true terms fitted
   by weighted least squares on the same training trials), averaged over the realisations.

Run: python benches/bench_select.py [N] [fidelity] [problems] [realisations]
     (default N = 3000, fidelity rigid, 40 problems, 3 realisations)
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from bench_rational import best  # best wall and CPU time of k runs

import milc
from milc import families
from milc import reference as R
from milc import wirebonder as W


def wire_bonder(n: int, fidelity: str, select: Callable[..., Any] = milc.select_basis) -> None:
    wb = W.WireBonder(fidelity=fidelity)

    def ref(dx: float, dy: float, dz: float) -> R.Reference:
        return W.paper_task(wb, n, distance=[dx, dy, dz])

    J = wb.process_sensitivity(n)
    lib = milc.candidate_library(["x", "y", "z"], snap=False, cross=False, acc_pos=False, shift=0.5)
    zero = np.zeros((n, 3))
    train = [
        (r, zero, wb.run(r, zero).e) for r in (ref(3e-3, 4e-3, -2e-3), ref(-2e-3, 5e-3, -1e-3))
    ]
    valid = [(r, zero, wb.run(r, zero).e) for r in (ref(4e-3, -3e-3, -1.5e-3),)]
    We, Wf, _ = W.paper_weights(wb, W.paper_task(wb, n))
    print(f"N = {n}, {lib.ntheta} candidates, {len(train)} + {len(valid)} trials, J: {J!r}")
    psis = [lib.evaluate(r).columns for r, _, _ in train + valid]
    t_j = best(lambda: [J.apply(p[:, :, k]) for p in psis for k in range(lib.ntheta)], 3)
    t_sel = best(lambda: select(J, lib, train, valid, We=We, Wf=Wf), 3)
    sel = select(J, lib, train, valid, We=We, Wf=Wf)
    prods = lib.ntheta * len(psis)
    print("                                          wall ms    CPU ms")
    what = f"{prods} products JΨ_k (the lifting):"
    print(f"  {what:<37} {t_j[0] * 1e3:8.1f}  {t_j[1] * 1e3:8.1f}")
    what = f"select_basis, {len(sel.steps)} steps:"
    print(f"  {what:<37} {t_sel[0] * 1e3:8.1f}  {t_sel[1] * 1e3:8.1f}")
    print(sel.table())


def family(
    problems: int, realisations: int, select: Callable[..., Any] = milc.select_basis
) -> dict[str, float]:
    """The family statistics of ``select`` over ``problems`` seeds × ``realisations``."""
    rows = []
    for seed in range(problems):
        errs, oracle, missed, spurious, times = [], [], 0, 0, []
        for q in range(realisations):
            p = families.selection_problem(seed, realisation=q)
            truth = set(p.truth.names)
            t0 = time.perf_counter()
            try:
                sel = select(p.J, p.candidates, p.train, p.validate, We=p.We)
                theta, names = sel.theta, set(sel.names)
            except ValueError:  # nothing selected
                theta, names = None, set()
            times.append(time.perf_counter() - t0)
            errs.append(p.held_out_error(theta))
            oracle.append(p.held_out_error(p.oracle()))
            missed = max(missed, len(truth - names))
            spurious = max(spurious, len(names - truth))
        base = p.held_out_error(None)
        ratio = np.mean(errs) / np.mean(oracle) if p.noise > 0 else np.mean(errs) / base
        rows.append((p.noise, missed, spurious, ratio, np.median(times)))
    noisy = np.array([r[3] for r in rows if r[0] > 0])
    exact = np.array([r[3] for r in rows if r[0] == 0])
    stats = {
        "all true kept": sum(r[1] == 0 for r in rows) / len(rows),
        "<= 2 spurious": sum(r[2] <= 2 for r in rows) / len(rows),
        "max spurious": max(r[2] for r in rows),
        "ratio median": float(np.median(noisy)) if noisy.size else np.nan,
        "ratio max": float(np.max(noisy)) if noisy.size else np.nan,
        "ratio <= 2": float(np.mean(noisy <= 2)) if noisy.size else np.nan,
        "noise-free max rel": float(np.max(exact)) if exact.size else np.nan,
        "time ms": 1e3 * float(np.median([r[4] for r in rows])),
    }
    print(
        f"{problems} problems × {realisations} noise realisations "
        f"({noisy.size} noisy, {exact.size} noise-free)"
    )
    for k, v in stats.items():
        print(f"  {k:<20} {v:10.4g}")
    return stats


if __name__ == "__main__":
    a = sys.argv[1:]
    wire_bonder(int(a[0]) if a else 3000, a[1] if len(a) > 1 else "rigid")
    family(int(a[2]) if len(a) > 2 else 40, int(a[3]) if len(a) > 3 else 3)
