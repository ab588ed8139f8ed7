"""``milc demo``: MIMO basis ILC with Ψ3 on the realistic virtual wire bonder.

All three axes move at once with different motion times; eight trials on the same task
(trial 1 feedback only, θ0 = 0), then the setpoints change by ±5 % at the same peak
acceleration (paper III.7) for two more trials. The paper's weights We = I, Wf = 4e-4·I act
on normalised signals (errors by the feedback-only max error, feedforward by the nominal
rigid-model peak per axis), J is the plant's block-diagonal process sensitivity and the
basis is shifted by 0.5 sample (ZOH) plus the plant's input delay.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from ._ilc import BasisILC
from ._trials import TrialHistory, run_trials
from ._validate import as_iterations
from .wirebonder import AB383_LIKE, PAPER_SAMPLES, WireBonder, basis, paper_task, paper_weights

__all__ = ["run_demo"]

N = PAPER_SAMPLES
TRIALS = 8
CHANGED = 2
CHANGE = 0.05


def run_demo(out: str | Path = "milc-demo", seed: int = 0, trials: int = TRIALS,
             progress: bool = True, echo: Any = print) -> tuple[TrialHistory, Path]:  # fmt: skip
    """Run the demo, print its tables with ``echo`` and write the convergence figure."""
    trials = as_iterations("trials", trials)
    t_start = time.perf_counter()
    p = AB383_LIKE
    wb = WireBonder(p, fidelity="realistic", seed=seed)
    r = paper_task(wb, N)
    up, dn = 1 + CHANGE, 1 - CHANGE
    refs = [r] * trials + [paper_task(wb, N, (up, dn, up)), paper_task(wb, N, (dn, up, dn))][
        :CHANGED
    ]
    shift = 0.5 + wb.delay
    J = wb.process_sensitivity(N).block_diagonal()
    We, Wf, _ = paper_weights(wb, r)
    learner = BasisILC(J, We=We, Wf=Wf)
    h = run_trials(wb, learner, lambda ref: basis("psi3", ref, p, shift=shift), refs,
                   progress=progress)  # fmt: skip
    echo("milc demo: MIMO basis ILC (Ψ3, nθ = 12) on the realistic virtual wire bonder")
    echo(f"  {N} samples at {wb.fs:g} Hz per trial; x/y/z move {r.pos[-1, 0] * 1e3:g}/"
         f"{r.pos[-1, 1] * 1e3:g}/{(r.pos[-1, 2] - r.pos[0, 2]) * 1e3:g} mm in 30/35/12 ms; "
         f"trials {trials + 1}–{trials + CHANGED}: setpoints ±{100 * CHANGE:g} %")  # fmt: skip
    echo("")
    echo("  trial   max|e_x| µm   max|e_y| µm   max|e_z| µm")
    for k, row in enumerate(h.max_abs_error * 1e6):
        tag = "  (feedback only)" if k == 0 else ("  (setpoint changed)" if k >= trials else "")
        echo(f"  {k + 1:5d}  " + "".join(f"{v:12.3f}  " for v in row) + tag)
    echo("")
    true = wb.true_theta("psi3")
    echo("  θ (Ψ3)          learnt        plant")
    for nm, a, b in zip(h.names or (), h.theta[-1] if h.theta is not None else (), true,
                        strict=True):  # fmt: skip
        echo(f"  {nm:10s} {a:12.5g} {b:12.5g}")
    phys = wb.physical_parameters()
    errs = " / ".join(f"{100 * (phys[f'gain_{ax}'] - 1):+.3g} %" for ax in "xy")
    echo(
        f"  (m1+m2+m3 and m2+m3 absorb the plant's motor-constant errors, {errs}; the "
        "friction and stiffness-polynomial terms trade off against unmodelled effects)"
    )
    path = _plot(h, trials, Path(out))
    echo("")
    echo(f"convergence figure: {path}")
    echo(f"elapsed: {time.perf_counter() - t_start:.1f} s")
    return h, path


def _plot(h: TrialHistory, trials: int, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    e0 = h.max_abs_error[0]
    k = np.arange(1, h.trials + 1)
    fig, ax = plt.subplots(figsize=(5.8, 3.5))
    for c, lab in enumerate("xyz"):
        ax.semilogy(k, h.max_abs_error[:, c] / e0[c], "o-", ms=3,
                    label=f"{lab} (feedback only: {1e6 * e0[c]:.0f} µm)")  # fmt: skip
    ax.axvline(trials + 0.5, color="k", lw=0.6, ls="--")
    ax.text(trials + 0.6, 0.5, "±5 % setpoints", fontsize=7, rotation=90, va="center")
    ax.set_xlabel("trial")
    ax.set_ylabel("max |e| / feedback-only max |e|")
    ax.set_title("milc demo: Ψ3 basis ILC, realistic virtual wire bonder", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "demo_convergence.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
