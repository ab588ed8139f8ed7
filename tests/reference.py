"""Dense NumPy reference implementations, written from the paper's equations.

Independent of milc's code: every function here is a direct transcription of an equation,
with dense lifted matrices, for use as the ground truth in tests.
"""

from __future__ import annotations

import numpy as np


def lift(x: np.ndarray) -> np.ndarray:
    """Channel-major lifting (II.2): [x_0(0..N-1), x_1(0..N-1), ...]."""
    return np.concatenate([x[:, c] for c in range(x.shape[1])])


def unlift(v: np.ndarray, c: int) -> np.ndarray:
    n = v.shape[0] // c
    return np.stack([v[k * n : (k + 1) * n] for k in range(c)], axis=1)


def toeplitz_dense(markov: np.ndarray, n: int, start: int = 0) -> np.ndarray:
    """J from (IV.1)–(IV.2): J[i n + t, j n + s] = h_ij(t - s), h_ij(start + k) = markov[i,j,k]."""
    markov = np.asarray(markov, dtype=float)
    if markov.ndim == 1:
        markov = markov[None, None, :]
    ny, nu, L = markov.shape
    J = np.zeros((ny * n, nu * n))
    for i in range(ny):
        for j in range(nu):
            for t in range(n):
                for s in range(n):
                    k = t - s - start
                    if 0 <= k < L:
                        J[i * n + t, j * n + s] = markov[i, j, k]
    return J


def toeplitz_apply(markov: np.ndarray, n: int, start: int, u: np.ndarray) -> np.ndarray:
    """y_i[t] = sum_j sum_l h_ij(l) u_j[t - l] (IV.1), by explicit convolution sums."""
    markov = np.asarray(markov, dtype=float)
    ny, nu, L = markov.shape
    y = np.zeros((n, ny))
    for i in range(ny):
        for j in range(nu):
            full = np.convolve(markov[i, j], u[:, j])  # full[m] = sum_k h[k] u[m - k]
            # y[t] = sum_k h(start + k) u[t - start - k] = full[t - start]
            for t in range(n):
                m = t - start
                if 0 <= m < full.shape[0]:
                    y[t, i] += full[m]
    return y
