"""Build the lifted operator J of a 3-axis closed loop from a python-control model and apply it.

Run: python examples/quickstart.py
"""

import time

import control
import milc
import numpy as np

fs = 10_000.0
dt = 1 / fs
# A coupled 3×3 discrete-time process sensitivity: three damped second-order loops (X, Y, Z)
# plus weak cross-coupling, as a python-control StateSpace.
loops = [control.c2d(control.tf([w**2], [1, 2 * 0.7 * w, w**2]), dt) for w in (940, 940, 1570)]
diag = control.append(*[control.ss(g) for g in loops])
coupling = control.ss(np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)), np.zeros((3, 3)), dt)
sys = control.parallel(diag, coupling)

n = 20_000  # 2 s at 10 kHz
t0 = time.perf_counter()
J = milc.BlockToeplitz.from_lti(sys, n)
t1 = time.perf_counter()
f = np.zeros((n, 3))
f[100:200, 0] = 1.0  # a force pulse on X
y = J.apply(f)
t2 = time.perf_counter()
dense_gb = J.shape[0] * J.shape[1] * 8 / 1e9
print(J)
print(f"built from python-control in {1e3 * (t1 - t0):.1f} ms; J·f in {1e3 * (t2 - t1):.2f} ms")
print(f"(a dense J would be {J.shape[0]}×{J.shape[1]} = {dense_gb:.1f} GB)")
print("peak response per axis:", np.abs(y).max(axis=0))
print("<J f, e> == <f, Jᵀ e>:", np.isclose(np.vdot(y, y), np.vdot(f, J.apply_transpose(y))))
