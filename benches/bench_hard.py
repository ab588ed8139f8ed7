"""Standard norm-optimal ILC (II.6) on hard operators: milc against NumPy's dense solve.

Two families beside the easy one of ``bench_learning.py`` (damped loops):

* **lightly damped**: 3×3 J, every block a sum of ten lightly damped modes (damping 0.5–2 %,
  natural frequencies log-spread over 20 Hz–3 kHz at fs = 10 kHz), 10 % coupling, an
  identification noise floor of 1e-6·max|h|; L = N.
* **structureless**: 3×3 J of random coefficients with slowly decaying tails
  (h(k) ~ N(0, 1)·(1 + k/20)^-½, 30 % coupling); L = N.

Wf = 1e-6·σ̄(J)², We = 1, tol = 1e-10 (N = 2000) and 1e-8 (N = 10⁵). Every trial solves the
same K with a new right-hand side: the first update of a fresh object (preconditioner, and
the Krylov space it recycles, built there; the process's first use of these sizes too), the
first updates of further fresh objects in the now warm process (their median) and the mean
of the later updates are timed apart.
NumPy: ``np.linalg.solve`` with K = JᵀJ + Wf prebuilt (LU, both cores), and forming K.

    python benches/bench_hard.py             # N = 2000 both families, N = 10⁵ lightly damped
    python benches/bench_hard.py --skip-big  # N = 2000 only

Targets: lightly damped, N = 2000: ≥ 50× faster than the dense solve at ≤ 1e-8 relative
error; N = 10⁵ ≤ 10 s. Structureless: no slower than the dense solve, an accurate answer.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import scipy.signal as sig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _learning_common import spectral_norm  # noqa: E402
from bench_learning import best, dense_J, lift  # noqa: E402

import milc  # noqa: E402

FS = 10_000.0
TRIALS = 6


def _mode(fn: float, zeta: float, n: int) -> np.ndarray:
    w = 2 * np.pi * fn
    num, den, _ = sig.cont2discrete(([w**2], [1.0, 2 * zeta * w, w**2]), 1 / FS)
    impulse = np.zeros(n)
    impulse[0] = 1.0
    return sig.lfilter(np.ravel(num), np.ravel(den), impulse)


def lightly_damped(n: int, seed: int = 0) -> np.ndarray:
    """(3, 3, n): ten lightly damped modes per block, 10 % coupling, a noise floor."""
    rng = np.random.default_rng(seed)
    m = np.zeros((3, 3, n))
    for i in range(3):
        for j in range(3):
            fn = np.exp(rng.uniform(np.log(20.0), np.log(3000.0), 10))
            zeta = rng.uniform(0.005, 0.02, 10)
            amp = rng.uniform(0.2, 1.0, 10)
            if i != j:
                amp = 0.1 * amp * rng.choice([-1.0, 1.0], 10)
            m[i, j] = sum(a * _mode(f, z, n) for f, z, a in zip(fn, zeta, amp, strict=True))
    m += 1e-6 * np.abs(m).max() * rng.standard_normal(m.shape)
    return m


def structureless(n: int, seed: int = 0) -> np.ndarray:
    """(3, 3, n): random coefficients with slowly decaying tails, 30 % coupling."""
    rng = np.random.default_rng(seed)
    m = rng.standard_normal((3, 3, n)) * (1 + np.arange(n) / 20.0) ** -0.5
    m *= np.where(np.eye(3, dtype=bool), 1.0, 0.3)[:, :, None]
    return m


def rhs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return 1e-3 * rng.standard_normal((n, 3)), 1e-6 * rng.standard_normal((n, 3))


def small(family, n: int = 2000, tol: float = 1e-10) -> dict:
    m = family(n)
    J = milc.BlockToeplitz(m, n)
    wf = 1e-6 * spectral_norm(J) ** 2
    rng = np.random.default_rng(3)
    problems = [rhs(rng, n) for _ in range(TRIALS)]
    nilc = milc.NormOptimalILC(J, We=1.0, Wf=wf, method="cg", tol=tol)
    times, outs, infos = [], [], []
    for f, e in problems:
        t = time.perf_counter()
        outs.append(nilc.update(f, e))
        times.append(time.perf_counter() - t)
        infos.append(nilc.info)
    # a new task in a running process: fresh learners on the same J (the preconditioner and
    # the recycled space built again; FFT plans and memory already warm)
    fresh = []
    for f, e in problems[1:]:
        learner = milc.NormOptimalILC(J, We=1.0, Wf=wf, method="cg", tol=tol)
        t = time.perf_counter()
        learner.update(f, e)
        fresh.append(time.perf_counter() - t)
    Jd = dense_J(m, n)
    t_K, K = best(lambda: Jd.T @ Jd + wf * np.eye(3 * n), 1)
    errs = []
    t_solve = np.inf
    for (f, e), out in zip(problems[:3], outs[:3], strict=True):
        b = (K - wf * np.eye(3 * n)) @ lift(f) + Jd.T @ lift(e)
        t_s, want = best(lambda b=b: np.linalg.solve(K, b), 1)
        t_solve = min(t_solve, t_s)
        errs.append(np.linalg.norm(lift(out) - want) / np.linalg.norm(want))
    return dict(
        t_first=times[0],
        t_later=float(np.mean(times[1:])),
        t_later_max=max(times[1:]),
        t_fresh=float(np.median(fresh)),
        first=infos[0],
        later=infos[-1],
        t_solve=t_solve,
        t_K=t_K,
        err=max(errs),
    )


def big(family, n: int = 100_000, tol: float = 1e-8) -> dict:
    m = family(n)
    J = milc.BlockToeplitz(m, n)
    del m
    wf = 1e-6 * spectral_norm(J, iters=30) ** 2
    rng = np.random.default_rng(4)
    nilc = milc.NormOptimalILC(J, We=1.0, Wf=wf, method="cg", tol=tol)
    times, infos = [], []
    for _ in range(3):
        f, e = rhs(rng, n)
        t = time.perf_counter()
        nilc.update(f, e)
        times.append(time.perf_counter() - t)
        infos.append(nilc.info)
    return dict(times=times, infos=infos)


def show_small(name: str, r: dict) -> None:
    a, b = r["first"], r["later"]
    print(f"\n## {name}, N = 2000, Wf = 1e-6·σ̄(J)², tol 1e-10, {TRIALS} trials")
    print(
        f"milc first update      : {r['t_first'] * 1e3:9.1f} ms  ({a.method}, {a.iterations} "
        f"iterations, residual {a.residual:.1e}{', ' + a.fallback if a.fallback else ''})"
    )
    print(
        f"milc fresh learner     : {r['t_fresh'] * 1e3:9.1f} ms median of {TRIALS - 1} "
        "(first update of a new object in a warm process)"
    )
    print(
        f"milc later updates     : {r['t_later'] * 1e3:9.1f} ms mean, "
        f"{r['t_later_max'] * 1e3:.1f} ms max  ({b.method}, {b.iterations} iterations, "
        f"deflation {b.deflation}, residual {b.residual:.1e})"
    )
    print(f"NumPy dense solve, K prebuilt : {r['t_solve'] * 1e3:9.1f} ms")
    print(f"NumPy forming K = JᵀJ + Wf    : {r['t_K'] * 1e3:9.1f} ms")
    print(
        f"speed-up vs the solve: {r['t_solve'] / r['t_later']:.0f}× per later trial, "
        f"{r['t_solve'] / r['t_first']:.1f}× first, {r['t_solve'] / r['t_fresh']:.1f}× fresh "
        f"learner; vs forming K + solve, first: "
        f"{(r['t_solve'] + r['t_K']) / r['t_first']:.1f}×; f rel. error {r['err']:.1e}"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-big", action="store_true")
    args = ap.parse_args()
    print(f"# milc {milc.__version__}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    show_small("lightly damped", small(lightly_damped))
    show_small("structureless", small(structureless))
    if args.skip_big:
        return
    r = big(lightly_damped)
    print("\n## lightly damped, N = 1e5, tol 1e-8: three trials")
    for t, info in zip(r["times"], r["infos"], strict=True):
        print(
            f"update {t:6.2f} s (target <= 10 s): {info.method}, {info.iterations} iterations, "
            f"deflation {info.deflation}, residual {info.residual:.1e}"
        )


if __name__ == "__main__":
    main()
