"""Learning-law benchmarks: milc vs the best dense NumPy formulations, side by side in one run.

Problem: 3×3 process sensitivity of damped second-order loops with 5 % coupling (fs = 10 kHz),
L = N Markov parameters, basis of nθ = 12 columns (acceleration, velocity, jerk, snap per
axis). Timings are the minimum over repeats (the machine is shared).

    python benches/bench_learning.py            # everything (~1–2 min)
    python benches/bench_learning.py --skip-big # without the N = 10⁶ and N = 10⁵ cases

Targets: basis update at N = 2000 >= 20× faster than dense NumPy with J prebuilt
and >= 200× counting the dense J build; N = 10⁶ update from a new Ψ <= 3 s and <= 2 GB;
standard norm-optimal ILC (Wf = 1e-6·σ̄(J)²) at N = 2000 >= 50× faster than the dense NumPy
solve; N = 10⁵ <= 10 s to relative residual 1e-8.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _learning_common import basis_columns, markov, spectral_norm  # noqa: E402

import milc  # noqa: E402


def best(fn, repeat: int) -> tuple[float, object]:
    out = None
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def dense_J(m: np.ndarray, n: int) -> np.ndarray:
    """Best NumPy/SciPy build of the dense lifted J (IV.2): one scipy.linalg.toeplitz per block."""
    ny, nu, _ = m.shape
    J = np.empty((ny * n, nu * n))
    for i in range(ny):
        for j in range(nu):
            col = m[i, j, :n]
            J[i * n : (i + 1) * n, j * n : (j + 1) * n] = scipy.linalg.toeplitz(
                col, np.r_[col[0], np.zeros(n - 1)]
            )
    return J


def lift(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x.T).reshape(-1)


def basis_small(n: int = 2000) -> dict:
    m = markov(n)
    J = milc.BlockToeplitz(m, n)
    cols, names = basis_columns(n)
    rng = np.random.default_rng(1)
    e = 1e-6 * rng.standard_normal((n, 3))
    theta = rng.standard_normal(12) * 1e-3
    ilc = milc.BasisILC(J, We=1.0, Wf=1e-12, Wdf=0.0)
    # a new Ψ every call (the basis is built outside the timing, as the dense side's lifted
    # Ψ is); 40 calls of milc's fast update against 5 of the slow dense one
    bases = [milc.Basis(cols * (1 + 1e-9 * k), names) for k in range(40)]
    it = iter(bases)
    t_new, th = best(lambda: ilc.update(theta, e, next(it)), 40)
    b = bases[-1]
    t_cached, _ = best(lambda: ilc.update(theta, e, b), 20)
    t_build, Jd = best(lambda: dense_J(m, n), 3)
    Psi = b.lifted()
    el = lift(e)

    def dense_update():
        JP = Jd @ Psi
        A = JP.T @ JP + 1e-12 * (Psi.T @ Psi)
        return np.linalg.solve(A, JP.T @ (JP @ theta + el))

    t_dense, th_d = best(dense_update, 5)
    th = ilc.update(theta, e, b)
    return dict(
        t_new=t_new,
        t_cached=t_cached,
        t_dense=t_dense,
        t_build=t_build,
        rel=float(np.linalg.norm(th - th_d) / np.linalg.norm(th_d)),
        method=ilc.analyze(b).method,
    )


def basis_big_child(n: int) -> None:
    """Run in a subprocess: one update from a new Ψ at N = n; prints JSON."""
    m = markov(n)
    t = time.perf_counter()
    J = milc.BlockToeplitz(m, n)
    t_J = time.perf_counter() - t
    del m
    cols, names = basis_columns(n)
    basis = milc.Basis(cols, names)
    del cols
    ilc = milc.BasisILC(J, We=1.0, Wf=1e-12)
    e = 1e-6 * np.random.default_rng(2).standard_normal((n, 3))
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    th = ilc.update(np.zeros(12), e, basis)
    t_up = time.perf_counter() - t
    t = time.perf_counter()
    ilc.update(th, e, basis)
    t_cached = time.perf_counter() - t
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            dict(
                n=n,
                t_J=t_J,
                t_update=t_up,
                t_cached=t_cached,
                peak_mb=rss / 1024,
                rss_before_mb=rss0 / 1024,
                fft_len=J._op.fft_len,
                finite=bool(np.all(np.isfinite(th))),
            )
        )
    )


def basis_big(n: int = 1_000_000) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child-big", str(n)],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def norm_optimal_small(n: int = 2000) -> dict:
    m = markov(n)
    J = milc.BlockToeplitz(m, n)
    smax = spectral_norm(J)
    wf = 1e-6 * smax**2
    rng = np.random.default_rng(3)
    f = 1e-3 * rng.standard_normal((n, 3))
    e = 1e-6 * rng.standard_normal((n, 3))

    def run():
        nilc = milc.NormOptimalILC(J, We=1.0, Wf=wf, method="cg", tol=1e-10)
        return nilc.update(f, e), nilc.info

    t_cg, (f_cg, info) = best(run, 5)
    Jd = dense_J(m, n)
    t_K, K = best(lambda: Jd.T @ Jd + wf * np.eye(3 * n), 2)
    rhs = (K - wf * np.eye(3 * n)) @ lift(f) + Jd.T @ lift(e)
    t_solve, f_d = best(lambda: np.linalg.solve(K, rhs), 3)
    return dict(
        smax=smax,
        t_cg=t_cg,
        iterations=info.iterations,
        residual=info.residual,
        t_K=t_K,
        t_solve=t_solve,
        rel=float(np.linalg.norm(lift(f_cg) - f_d) / np.linalg.norm(f_d)),
    )


def norm_optimal_big(n: int = 100_000) -> dict:
    m = markov(n)
    J = milc.BlockToeplitz(m, n)
    smax = spectral_norm(J, iters=30)
    rng = np.random.default_rng(4)
    f = 1e-3 * rng.standard_normal((n, 3))
    e = 1e-6 * rng.standard_normal((n, 3))
    nilc = milc.NormOptimalILC(J, We=1.0, Wf=1e-6 * smax**2, method="cg", tol=1e-8)
    t = time.perf_counter()
    nilc.update(f, e)
    t_first = time.perf_counter() - t
    info = nilc.info
    t = time.perf_counter()
    nilc.update(f, e)
    t_second = time.perf_counter() - t
    return dict(
        t_first=t_first, t_second=t_second, iterations=info.iterations, residual=info.residual
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-big", action="store_true")
    ap.add_argument("--child-big", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_big:
        basis_big_child(args.child_big)
        return
    print(f"# milc {milc.__version__}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print("# 3×3 damped 2nd-order loops, 5 % coupling, L = N, nθ = 12; min over repeats")
    r = basis_small()
    print("\n## basis ILC update (II.14), N = 2000")
    print(f"milc, update from a new Ψ (JΨ + A + solve) : {r['t_new'] * 1e3:9.2f} ms")
    print(f"milc, update with cached JΨ                 : {r['t_cached'] * 1e3:9.3f} ms")
    print(f"NumPy dense, J prebuilt (J@Ψ, A, solve)     : {r['t_dense'] * 1e3:9.2f} ms")
    print(f"NumPy dense J build                          : {r['t_build'] * 1e3:9.2f} ms")
    print(
        f"speed-up: {r['t_dense'] / r['t_new']:.0f}× (J prebuilt, target >= 20×), "
        f"{(r['t_dense'] + r['t_build']) / r['t_new']:.0f}× counting the J build (>= 200×); "
        f"θ rel. diff {r['rel']:.1e}; A factored by {r['method']}"
    )
    r = norm_optimal_small()
    print("\n## standard norm-optimal ILC (II.6), N = 2000, Wf = 1e-6·σ̄(J)²")
    print(f"σ̄(J) = {r['smax']:.4g}")
    print(
        f"milc PCG (spectral factor), tol 1e-10      : {r['t_cg'] * 1e3:9.2f} ms "
        f"({r['iterations']} iterations, residual {r['residual']:.1e})"
    )
    print(f"NumPy dense solve, K = JᵀJ + Wf prebuilt    : {r['t_solve'] * 1e3:9.2f} ms")
    print(f"NumPy forming K = JᵀJ + Wf                  : {r['t_K'] * 1e3:9.2f} ms")
    print(
        f"speed-up: {r['t_solve'] / r['t_cg']:.0f}× vs the solve alone (target >= 50×), "
        f"{(r['t_solve'] + r['t_K']) / r['t_cg']:.0f}× with forming K; "
        f"f rel. diff {r['rel']:.1e}"
    )
    if args.skip_big:
        return
    r = basis_big()
    print(f"\n## basis ILC, N = {r['n']:.0e}: one update from a new Ψ (subprocess)")
    print(
        f"J build {r['t_J']:.2f} s (FFT length {r['fft_len']}); update from new Ψ "
        f"{r['t_update']:.2f} s (target <= 3 s); cached update {r['t_cached'] * 1e3:.1f} ms; "
        f"peak RSS {r['peak_mb']:.0f} MB (target <= 2048 MB; {r['rss_before_mb']:.0f} MB "
        f"before the update: J, Ψ, e)"
    )
    r = norm_optimal_big()
    print("\n## standard norm-optimal ILC, N = 1e5, Wf = 1e-6·σ̄(J)², tol 1e-8")
    print(
        f"first update (incl. preconditioner) {r['t_first']:.2f} s, second {r['t_second']:.2f} s"
        f" (target <= 10 s); {r['iterations']} PCG iterations, residual {r['residual']:.1e}"
    )


if __name__ == "__main__":
    main()
