"""A 12-trial Ψ3 study on the realistic virtual wire bonder at N = 3000.

Run: python benches/bench_trials.py [--plot docs/trials_psi3.png]

Times, best of 5: building J0 (``process_sensitivity``), and the 12 trials of ``run_trials``
(plant simulation, basis evaluation with half-sample delay compensation, basis ILC update).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import milc
from milc import wirebonder as W

N, FS, TRIALS = 3000, 10_000.0, 12


def study() -> tuple[float, float, milc.TrialHistory, W.WireBonder]:
    t0 = time.perf_counter()
    wb = W.WireBonder(fidelity="realistic", seed=0)
    J = wb.process_sensitivity(N)
    t1 = time.perf_counter()
    r = W.paper_task(wb, N)
    e_scale = np.array([7e-5, 6e-5, 1.1e-4])  # feedback-only max errors of this task, m
    learner = milc.BasisILC(J, We=1.0 / e_scale**2, Wf=1e-8)
    h = milc.run_trials(
        wb, learner, lambda ref: W.basis("psi3", ref, shift=0.5), [r] * TRIALS, progress=False
    )
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, h, wb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plot", help="write the convergence figure to this PNG")
    args = ap.parse_args()
    runs = [study() for _ in range(5)]
    t_j = min(r[0] for r in runs)
    t_trials = min(r[1] for r in runs)
    h, wb = runs[0][2], runs[0][3]
    print(
        f"12-trial Ψ3 study, realistic plant, N = {N}: J0 build {1e3 * t_j:.1f} ms, "
        f"12 trials {1e3 * t_trials:.1f} ms, total {1e3 * (t_j + t_trials):.1f} ms (best of 5)"
    )
    print("max |e| per trial [µm] (x, y, z):")
    for k, row in enumerate(h.max_abs_error * 1e6):
        print(f"  trial {k:2d}: " + "  ".join(f"{v:8.3f}" for v in row))
    true = wb.true_theta("psi3")
    print("θ learnt vs plant:")
    for nm, a, b in zip(h.names, h.theta[-1], true, strict=True):
        print(f"  {nm:10s} {a: .5g}  {b: .5g}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 3.4))
        for c, lab in enumerate("xyz"):
            ax.semilogy(
                h.max_abs_error[:, c] / h.max_abs_error[0, c],
                "o-",
                ms=3,
                label=f"{lab} (trial 0: {1e6 * h.max_abs_error[0, c]:.0f} µm)",
            )
        ax.set_xlabel("trial")
        ax.set_ylabel("max |e| / feedback-only")
        ax.set_title("Ψ3 basis ILC on the realistic virtual wire bonder, N = 3000", fontsize=9)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"figure: {args.plot}")


if __name__ == "__main__":
    main()
