"""Benchmark J·u and Jᵀ·e (3×3 blocks, L = N, non-causal) against dense NumPy and SciPy.

Run: python benches/bench_operators.py [--quick]

Prints, side by side in one run:
* N <= 4096: milc vs the dense NumPy matvec on a prebuilt dense J (3N × 3N) and vs nine
  ``scipy.linalg.matmul_toeplitz`` calls (one per block);
* N = 10⁴ … 10⁶: milc time per product and the peak memory of a fresh process that builds
  J and applies it (``ru_maxrss``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
import scipy.linalg

import milc


def markov(n: int, seed: int = 0) -> tuple[np.ndarray, int]:
    """A decaying 3×3 response with L = n coefficients starting at lag -n/4."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    m = rng.standard_normal((3, 3, n)) * np.exp(-k / (n / 8 + 1))
    return m, -(n // 4)


def best_of(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def small(n: int, repeat: int) -> dict:
    m, start = markov(n)
    J = milc.BlockToeplitz(m, n, start)
    rng = np.random.default_rng(1)
    u = rng.standard_normal((n, 3))
    D = J.to_dense()
    v = milc.lift(u)
    # first column h(0..n-1) and first row h(0), h(-1), ... of each block, from the markov array
    cols = []
    for i in range(3):
        cr = []
        for j in range(3):
            h = np.zeros(2 * n - 1)  # lags -(n-1)..n-1
            lags = start + np.arange(n)
            keep = np.abs(lags) <= n - 1
            h[lags[keep] + n - 1] = m[i, j, keep]
            cr.append((h[n - 1 :], h[n - 1 :: -1]))
        cols.append(cr)

    def scipy_apply():
        y = np.zeros((n, 3))
        for i in range(3):
            for j in range(3):
                y[:, i] += scipy.linalg.matmul_toeplitz(cols[i][j], u[:, j])
        return y

    y_milc = J.apply(u)
    assert np.allclose(y_milc, scipy_apply(), atol=1e-10)
    assert np.allclose(milc.lift(y_milc), D @ v, atol=1e-10)
    t_milc = best_of(lambda: J.apply(u), repeat)
    t_milc_t = best_of(lambda: J.apply_transpose(u), repeat)
    t_dense = best_of(lambda: D @ v, max(3, repeat // 4))
    t_scipy = best_of(scipy_apply, max(3, repeat // 4))
    return dict(n=n, milc=t_milc, milc_t=t_milc_t, dense=t_dense, scipy=t_scipy)


def peak_rss() -> int:
    """Peak resident set size of this process in bytes (VmHWM; ru_maxrss survives exec)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("VmHWM not found in /proc/self/status")


def large_child(n: int) -> None:
    """Run in a fresh process: build J, time J·u and Jᵀ·e, print JSON with peak RSS."""
    m, start = markov(n)
    t0 = time.perf_counter()
    J = milc.BlockToeplitz(m, n, start)
    t_build = time.perf_counter() - t0
    del m
    u = np.random.default_rng(1).standard_normal((n, 3))
    t_apply = best_of(lambda: J.apply(u), 3)
    t_apply_t = best_of(lambda: J.apply_transpose(u), 3)
    peak = peak_rss()
    print(json.dumps(dict(n=n, build=t_build, apply=t_apply, apply_t=t_apply_t, peak=peak)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes, fewer repeats")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        large_child(args.child)
        return
    sizes_small = [1024, 4096] if args.quick else [1024, 2048, 4096]
    sizes_large = [10_000, 100_000] if args.quick else [10_000, 100_000, 1_000_000]
    repeat = 5 if args.quick else 20
    print(
        f"milc {milc.__version__}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"{os.cpu_count()} cores; 3×3 blocks, L = N, start = -N/4; best of {repeat}"
    )
    print()
    print(
        "|     N | milc J·u | milc Jᵀ·e | dense NumPy J@u | 9× matmul_toeplitz "
        "| vs dense | vs SciPy |"
    )
    print(
        "|------:|---------:|----------:|----------------:|-------------------:|---------:|---------:|"
    )
    for n in sizes_small:
        r = small(n, repeat)
        print(
            f"| {n:5d} | {1e3 * r['milc']:6.3f} ms | {1e3 * r['milc_t']:7.3f} ms | "
            f"{1e3 * r['dense']:12.2f} ms | {1e3 * r['scipy']:15.2f} ms | "
            f"{r['dense'] / r['milc']:7.0f}× | {r['scipy'] / r['milc']:7.1f}× |"
        )
    print()
    print("|         N | build J | J·u | Jᵀ·e | peak memory (whole process) |")
    print("|----------:|--------:|----:|-----:|----------------------------:|")
    for n in sizes_large:
        out = subprocess.run(
            [sys.executable, __file__, "--child", str(n)],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        r = json.loads(out.strip().splitlines()[-1])
        print(
            f"| {n:9d} | {1e3 * r['build']:.1f} ms | {1e3 * r['apply']:.1f} ms | "
            f"{1e3 * r['apply_t']:.1f} ms | {r['peak'] / 2**20:.0f} MiB |"
        )


if __name__ == "__main__":
    main()
