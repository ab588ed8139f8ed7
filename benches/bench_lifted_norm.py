"""σ̄ of filter ILC's lifted map Q(I − L·J0) and of gradient ILC's scaled model, on the 3×3
loops of bench_learning.py.

Prints, per trial length, the time of ``FilterILC.lifted_norm`` (zero-phase low-pass Q, PD L)
and of ``GradientILC``'s step bound σ̄(We^½·J·Wu^-½) (its constructor), minimum over repeats,
with the value found; the load average beside them.

    python benches/bench_lifted_norm.py [--n 200 1000 4000]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

from _learning_common import FS, markov

import milc


def best(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[200, 1000, 4000])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'n':>6} {'lifted_norm':>12} {'σ̄':>12} {'GradientILC':>12} {'σ̄ step':>12}")
    for n in args.n:
        J = milc.BlockToeplitz(markov(n), n)
        fil = milc.FilterILC(
            milc.design_lowpass(FS / 20, FS), milc.design_pd(0.5, 1e-4, FS, lead=2)
        )
        t_f, s_f = best(lambda J=J, fil=fil: fil.lifted_norm(J), args.repeats)
        t_g, g = best(lambda J=J: milc.GradientILC(J), args.repeats)
        print(f"{n:6d} {1e3 * t_f:9.1f} ms {s_f:12.9f} {1e3 * t_g:9.1f} ms {g.beta:12.6g}")


if __name__ == "__main__":
    main()
