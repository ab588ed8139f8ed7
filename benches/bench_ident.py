"""FRF identification in the core beside its NumPy/SciPy references (`tests/dense.py`): the
Welch H1 estimate of `milc.ident.frf_welch` (against SciPy's `csd` per pair of channels) and
the multisine estimate of `milc.ident.estimate_frf` (against NumPy's rfft and pinv per line).

Prints, per record, the best of 3 wall times of each and their ratio; the Welch inputs are
white noise, the outputs the inputs plus noise; the multisine records are designs of
`milc.ident.multisine` through a static 3×3 gain plus noise (the cost does not depend on
the plant).

    python benches/bench_ident.py
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np
from bench_laws import best

from milc import ident

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
import dense as ref  # noqa: E402

FS = 10_000.0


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
    print()
    print("| multisine | lines | core | NumPy per line | ratio |")
    print("|---|---:|---:|---:|---:|")
    g = rng.standard_normal((3, 3))
    for n_period, periods, reals in ((2000, 4, 1), (10_000, 8, 2)):
        ms = ident.multisine(FS, n_period, 1.0, 2000.0, nu=3, periods=periods,
                             realisations=reals, seed=1)  # fmt: skip
        f = np.stack([ms.signal(e) for e in range(ms.n_experiments)])
        y = f @ g.T + 1e-3 * rng.standard_normal(f.shape)
        data = ident.ExperimentData(f, y, FS, ms)
        core = best(lambda data=data: ident.estimate_frf(data))
        numpy = best(lambda f=f, y=y, ms=ms: ref.multisine_frf(f, y, ms))
        print(f"| {f.shape[0]} experiments × {f.shape[1]} samples, 3×3 | {ms.lines.size} | "
              f"{core * 1e3:.1f} ms | {numpy * 1e3:.1f} ms | {numpy / core:.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
