"""FRF identification: the Welch H1 estimate of `milc.ident.frf_welch` (the core's) beside the
same estimate by SciPy's `csd` per pair of channels (`tests/dense.py`'s reference).

Prints, per record, the best of 3 wall times of each and their ratio; the inputs are white
noise, the outputs the inputs plus noise (the estimate's cost does not depend on the plant).

    python benches/bench_ident.py
"""

from __future__ import annotations

import pathlib
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from milc import ident

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
import dense as ref  # noqa: E402

FS = 10_000.0


def best(fn: Callable[[], Any], repeats: int = 3) -> float:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return min(out)


def main() -> None:
    rng = np.random.default_rng(0)
    print("| record | nperseg | core | SciPy csd per pair | ratio |")
    print("|---|---:|---:|---:|---:|")
    for n, nu, m in ((50_000, 1, 1024), (50_000, 2, 1024), (200_000, 3, 2048)):
        f = rng.standard_normal((n, nu))
        y = f + 0.1 * rng.standard_normal((n, nu))
        core = best(lambda f=f, y=y, m=m: ident.frf_welch(f, y, FS, nperseg=m))
        scipy = best(lambda f=f, y=y, m=m: ref.welch_h1(f, y, FS, m, "hann", None))
        print(f"| {n} samples, {nu}×{nu} | {m} | {core * 1e3:.1f} ms | {scipy * 1e3:.1f} ms | "
              f"{scipy / core:.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
