"""
The lifted operator J from python-control
=========================================

Build the lifted operator J of a coupled 3-axis closed loop from a python-control model and
apply it, matrix-free, to a force pulse: J is 60 000 × 60 000 here and never stored.

Run: ``python examples/quickstart.py``
"""

import time

import control
import matplotlib.pyplot as plt
import numpy as np

import milc

fs = 10_000.0
dt = 1 / fs
# A coupled 3×3 discrete-time process sensitivity: three damped second-order loops (X, Y, Z)
# on the diagonal, each input leaking 5 % into the other axes.
loops = [control.c2d(control.tf([w**2], [1, 2 * 0.7 * w, w**2]), dt) for w in (940, 940, 1570)]
num = [[(1.0 if i == j else 0.05) * loops[j].num_list[0][0] for j in range(3)] for i in range(3)]
den = [[loops[j].den_list[0][0] for j in range(3)] for i in range(3)]
sys = control.tf(num, den, dt)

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
print("peak response per axis to a pulse on X:", np.round(np.abs(y).max(axis=0), 4))
e = np.random.default_rng(0).standard_normal((n, 3))
lhs, rhs = np.vdot(y, e), np.vdot(f, J.apply_transpose(e))
print(f"adjoint check <J f, e> = {lhs:.12f}, <f, Jᵀ e> = {rhs:.12f}")

# %%
# The response of each axis to the pulse on X: the diagonal loop, and 5 % leaking into Y, Z.
fig, ax = plt.subplots(figsize=(7, 3))
t_ms = np.arange(400) / fs * 1e3
for k, name in enumerate("xyz"):
    ax.plot(t_ms, y[:400, k], label=name)
ax.set(xlabel="time (ms)", ylabel="output", title="J·f for a force pulse on X")
ax.legend()
fig.tight_layout()
plt.show()
