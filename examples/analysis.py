"""
Analysis before the first trial
===============================

Before a basis ILC touches the machine, :meth:`milc.BasisILC.analyze` answers three
questions from the model alone: does the iteration converge monotonically against the true
J0 (σ̄(Q − L J0 Ψ) < 1, IV.9), how large is the error it converges to (e∞, IV.12), and does
the task excite every basis column (cond(A) with its columns scaled, and the nearly dependent
groups, V.1). Here on the rigid virtual wire bonder (A.1), learning with a block-diagonal
model J of the true, coupled J0: the paper's Ψ1 and Ψ3 on a task of its experiments, and Ψ3
on a task whose Y and pivot accelerations are proportional (V.5), where θ is not identifiable.
"""

from __future__ import annotations

import warnings

import matplotlib.pyplot as plt
import numpy as np

import milc
from milc import reference as R
from milc import wirebonder as W

n = 3000
wb = W.WireBonder(fidelity="rigid")
z0 = wb.equilibrium_z()
task = W.paper_task(wb, n)
rx = R.point_to_point(3e-3, 0.03, 0.02, n, wb.fs)
ry = R.point_to_point(4e-3, 0.035, 0.03, n, wb.fs)
proportional = W.proportional_yz(rx, ry, c=2.0, z_initial=z0)

J0 = wb.process_sensitivity(n)  # the true J0 (A.1 linearised)
J = J0.block_diagonal()  # the learner's model: the couplings left out (IV.1)
learner = milc.BasisILC(J, *W.paper_weights(wb, task))

print(f"{'case':22s} {'σ̄(Q−LJ0Ψ)':>11s} {'cond(A)':>9s}  predicted max|e∞| (µm)  dependent")
cases = {"Ψ1, task": ("psi1", task), "Ψ3, task": ("psi3", task),
         "Ψ3, r̈y = c·r̈γ": ("psi3", proportional)}  # fmt: skip
predicted = {}
for label, (name, r) in cases.items():
    psi = W.basis(name, r, shift=0.5)
    sr = wb.run(r).e  # feedback only: S r (II.1 with f = 0)
    a = learner.analyze(psi, true_J=J0, sr=sr)
    predicted[label] = np.abs(a.e_inf).max(axis=0)
    e_um = np.array2string(predicted[label] * 1e6, precision=3)
    print(
        f"{label:22s} {a.convergence_norm:11.3g} {a.scaled_cond:9.2g}  {e_um:>22s}  {a.dependent}"
    )

# %%
# Eight trials on the machine against the forecast e∞ (dashed). Every case converges as
# forecast. The forecast is that of the plant linearised at its start position: X meets it;
# Y and Z end below it, because the rigid model's coupling between Y and the pivot changes
# with γ along the move, which one J0 does not see (at the end position of the move the
# forecast for Ψ1 is already 0.052/0.28 µm instead of 0.076/0.33 µm, measured 0.030/0.23 µm).
# On the proportional task the errors converge too, but θ is not identifiable: the
# dependent groups are the parameters a trial cannot tell apart.
fig, axes = plt.subplots(1, 3, figsize=(10, 3.2), sharey=True)
for ax, (label, (name, r)) in zip(axes, cases.items(), strict=True):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", milc.ExcitationWarning)
        h = milc.run_trials(wb, learner, lambda ref, name=name: W.basis(name, ref, shift=0.5),
                            [r] * 8, progress=False)  # fmt: skip
    for k, axis in enumerate("xyz"):
        (line,) = ax.semilogy(h.max_abs_error[:, k] * 1e6, "o-", ms=3, label=axis)
        ax.axhline(predicted[label][k] * 1e6, ls="--", color=line.get_color())
    ax.set(title=label, xlabel="trial")
axes[0].set_ylabel("max |e| (µm)")
axes[0].legend()
fig.tight_layout()
plt.show()
