"""
From an FRF measurement to the learning model J
===============================================

Identify the process sensitivity J0 of the realistic virtual wire bonder (noise,
quantisation, friction, flexible modes) with multisine experiments while X and Y slide (App.
C), turn the FRF into an impulse response and a lifted J, and check before the first trial
that basis ILC learnt with it converges against the true J0 (IV.9). ::

    python examples/identification.py            # 8 realisations
    python examples/identification.py --quick    # 2 realisations
"""

from __future__ import annotations

import argparse

import matplotlib.pyplot as plt
import numpy as np

import milc
from milc import ident
from milc import wirebonder as W

p = argparse.ArgumentParser(description="FRF identification of the virtual wire bonder.")
p.add_argument("--quick", action="store_true", help="CI size")
quick = p.parse_args().quick

wb = W.WireBonder(fidelity="realistic", seed=3)
ms = ident.multisine(wb.fs, 2000, 5.0, 2500.0, nu=3, periods=4,   # a 5 Hz grid, 3 inputs
                     amplitude=[0.3, 0.3, 0.03], realisations=2 if quick else 8)  # fmt: skip
scan = ident.scan(ms.n, wb.fs, [0.05, 0.04, 0], [0, 0, wb.equilibrium_z()])  # X, Y slide
frf = ident.estimate_frf(ident.run_experiment(wb, ms, scan))
print(f"{frf.freqs.size} lines from {frf.freqs[0]:.0f} to {frf.freqs[-1]:.0f} Hz")

# %%
# The measured FRF against the plant's exact linearisation (sliding), with coherence.
n = 3000
J0 = wb.process_sensitivity(n)
lags = J0.start + np.arange(J0.markov.shape[2])
H0 = J0.markov @ np.exp(-2j * np.pi * np.outer(lags, frf.freqs) / wb.fs)  # (3, 3, nf)
exact = ident.FRF(frf.freqs, H0, np.ones(H0.shape), np.zeros(H0.shape), wb.fs, frf.df)
ident.plot_frf(frf, true=exact)
plt.show()
diag = [abs(frf.H[k, k] / H0[k, k] - 1) for k in range(3)]
print("median relative error of the diagonal:", [f"{np.median(d):.3%}" for d in diag])

# %%
# J from the FRF (inverse FFT up to fs/4, the paper's half-Nyquist), then the convergence
# check of Ψ3 basis ILC against the true J0 — before any trial is run.
J = milc.BlockToeplitz.from_frf(frf.freqs_full, frf.on_grid(), n, wb.fs)
r = W.paper_task(wb, n)
psi = W.basis("psi3", r, shift=0.5 + wb.delay)
learner = milc.BasisILC(J, *W.paper_weights(wb, r))
a = learner.analyze(psi, true_J=J0)
print(f"σ̄(Q − L J0 Ψ) = {a.convergence_norm:.3f}: converges monotonically: {a.converges}")
