"""Shared problem set-up of benches/bench_learning.py (realistic 3×3 wire-bonder-like loops)."""

from __future__ import annotations

import numpy as np
import scipy.signal as sig

FS = 10_000.0  # Hz
# (natural frequency Hz, damping, gain) of the diagonal process-sensitivity loops x, y, z
LOOPS = [(40.0, 0.35, 1.0), (55.0, 0.3, 0.8), (70.0, 0.25, 1.2)]
COUPLING = 0.05  # weak coupling: off-diagonal loops at 5 % gain


def _second_order(fn: float, zeta: float, gain: float, n: int) -> np.ndarray:
    """Markov parameters h(0..n-1) of a ZOH-discretised damped second-order loop."""
    w = 2 * np.pi * fn
    num, den, _ = sig.cont2discrete(([gain * w**2], [1.0, 2 * zeta * w, w**2]), 1 / FS)
    impulse = np.zeros(n)
    impulse[0] = 1.0
    return sig.lfilter(np.ravel(num), np.ravel(den), impulse)


def markov(n: int, noise: float = 1e-9, seed: int = 0) -> np.ndarray:
    """(3, 3, n): damped second-order loops on the diagonal, weak coupling off it (L = n).

    A noise floor of ``noise``·max|h| on every coefficient stands for the identification
    noise of an impulse response obtained from a measured FRF (Appendix C); it also replaces
    the subnormal limit cycle that an IIR filter leaves in a long tail.
    """
    m = np.zeros((3, 3, n))
    for i in range(3):
        for j in range(3):
            if i == j:
                m[i, j] = _second_order(*LOOPS[i], n)
            else:
                fn, zeta, _ = LOOPS[(i + j) % 3]
                m[i, j] = _second_order(1.3 * fn, zeta, COUPLING * (1 if i < j else -1), n)
    if noise:
        m += noise * np.abs(m).max() * np.random.default_rng(seed).standard_normal(m.shape)
    return m


def basis_columns(n: int) -> tuple[np.ndarray, list[str]]:
    """nθ = 12: acceleration, velocity, jerk and snap of a smooth point-to-point move per axis."""
    t = np.arange(n) / FS
    T = t[-1] if n > 1 else 1.0
    cols = np.zeros((n, 3, 12))
    names = []
    for a, (amp, frac) in enumerate([(1e-2, 0.6), (8e-3, 0.5), (2e-3, 0.7)]):
        tm = frac * T
        s = np.clip(t / tm, 0, 1)
        # 7th-order smooth step r = amp·(35 s⁴ − 84 s⁵ + 70 s⁶ − 20 s⁷)
        d = [
            amp * (140 * s**3 - 420 * s**4 + 420 * s**5 - 140 * s**6) / tm,
            amp * (420 * s**2 - 1680 * s**3 + 2100 * s**4 - 840 * s**5) / tm**2,
            amp * (840 * s - 5040 * s**2 + 8400 * s**3 - 4200 * s**4) / tm**3,
            amp * (840 - 10080 * s + 25200 * s**2 - 16800 * s**3) / tm**4,
        ]
        d = [np.where(t <= tm, x, 0.0) for x in d]
        kinds = ["acc", "vel", "jerk", "snap"]
        for q, (x, nm) in enumerate(zip([d[1], d[0], d[2], d[3]], kinds, strict=True)):
            cols[:, a, 4 * a + q] = x
            names.append(f"{'xyz'[a]}_{nm}")
    return cols, names


def spectral_norm(J, iters: int = 60, seed: int = 0) -> float:
    """σ̄(J) by power iteration on JᵀJ with the matrix-free operator."""
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((J.n, J.nu))
    s = 0.0
    for _ in range(iters):
        w = J.apply_transpose(J.apply(v))
        s = float(np.sqrt(np.linalg.norm(w) / np.linalg.norm(v)))
        v = w / np.linalg.norm(w)
    return s
