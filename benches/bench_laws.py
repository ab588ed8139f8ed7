"""Filter, gradient and constrained ILC updates on the 3×3 loops of bench_learning.py.

Prints, for each law, the time of one update (minimum over repeats) beside the unconstrained
norm-optimal and basis updates; the constrained rows say whether a limit was active.

    python benches/bench_laws.py
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from _learning_common import FS, markov

import milc
from milc._constrained import _lifted_products


def best(fn: Callable[[], Any], repeats: int = 5) -> float:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return min(out)


def _lfilter_tt(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """TᵀT of the cascade ``sos`` by SciPy: each section forward from rest, then backward."""
    from scipy import signal

    y = x
    for s in sos:
        y = signal.lfilter(s[:3], s[3:], y, axis=0)
    y = y[::-1]
    for s in sos:
        y = signal.lfilter(s[:3], s[3:], y, axis=0)
    return np.asarray(y[::-1])


def main() -> None:
    rng = np.random.default_rng(0)
    rows = []
    for n in (2000, 10_000):
        J = milc.BlockToeplitz(markov(n), n)
        e = rng.standard_normal((n, 3)) * 1e-6
        f = rng.standard_normal((n, 3)) * 0.1
        Q = milc.design_lowpass(FS / 20, FS)
        fil = milc.FilterILC(Q, milc.design_pd(0.5, 1e-4, FS, lead=2))
        rows.append(
            (
                f"FilterILC (zero-phase Q, PD L), N = {n}",
                best(lambda fil=fil, f=f, e=e: fil.update(f, e)),
            )
        )
        # the zero-phase Q alone: the core's cascade beside SciPy's lfilter over the same
        # sections (forward from rest, then backward from rest)
        sos = np.array([[*b, *a] for b, a in Q._sections])
        rows.append((f"Filter.apply (zero-phase Q, core), N = {n}",
                     best(lambda Q=Q, f=f: Q.apply(f))))  # fmt: skip
        rows.append((f"the same by scipy.signal.lfilter per section, N = {n}",
                     best(lambda sos=sos, f=f: _lfilter_tt(sos, f))))  # fmt: skip
        inv = milc.FilterILC(Q, milc.design_inverse(J))
        rows.append(
            (
                f"FilterILC (inverse-model L), N = {n}",
                best(lambda inv=inv, f=f, e=e: inv.update(f, e)),
            )
        )
        t = time.perf_counter()
        grad = milc.GradientILC(J)
        rows.append(
            (
                f"GradientILC: β from σ̄(We^½JWu^-½) (Lanczos in the core), N = {n}",
                time.perf_counter() - t,
            )
        )
        rows.append(
            (f"GradientILC update, N = {n}", best(lambda grad=grad, f=f, e=e: grad.update(f, e)))
        )
    # constrained basis update: nθ = 12 random smooth columns, N = 2000
    n = 2000
    J = milc.BlockToeplitz(markov(n), n)
    t = np.linspace(0, 1, n)
    cols = np.stack(
        [np.stack([np.sin((k + 1) * np.pi * t + c) for c in range(3)], axis=1) for k in range(12)],
        axis=2,
    )
    basis = milc.Basis(cols, [f"c{k}" for k in range(12)])
    theta_true = rng.standard_normal(12)
    e = J.apply(basis.feedforward(theta_true))
    free = milc.BasisILC(J, Wf=1e-8, unexcited="raise")
    free.update(np.zeros(12), e, basis)
    rows.append(("BasisILC update (cached JΨ), N = 2000, nθ = 12",
                 best(lambda: free.update(np.zeros(12), e, basis))))  # fmt: skip
    peak = np.max(np.abs(basis.feedforward(theta_true)), axis=0)
    lim = milc.Limits(amplitude=0.8 * peak)
    cons = milc.ConstrainedBasisILC(J, Wf=1e-8, limits=lim, unexcited="raise")
    cons.update(np.zeros(12), e, basis)
    info = cons.info
    rows.append((f"ConstrainedBasisILC, N = 2000, nθ = 12, 6000 limits ({info.method}, "
                 f"{info.active} active, {info.iterations} IPM iterations, "
                 f"{info.steps} active-set steps)",
                 best(lambda: cons.update(np.zeros(12), e, basis), 3)))  # fmt: skip
    # limits on the predicted error need JΨ of the next trial's basis: every column in one
    # call of the core, beside the per-column loop of products it replaced
    psi = basis.lifted()
    loop = best(lambda: np.column_stack(
        [milc.lift(J.apply(milc.unlift(c, 3))) for c in psi.T]), 5)  # fmt: skip
    core = best(lambda: _lifted_products(J, psi), 5)
    rows.append(("JΨ for the error limits, N = 2000, nθ = 12: per-column loop", loop))
    rows.append((f"JΨ for the error limits: one core call ({loop / core:.1f}x)", core))
    bound = 0.5 * np.max(np.abs(e), axis=0)
    cons_e = milc.ConstrainedBasisILC(J, Wf=1e-8, limits=milc.Limits(error=bound),
                                      unexcited="raise")  # fmt: skip
    cons_e.update(np.zeros(12), e, basis)
    info = cons_e.info
    label = f"ConstrainedBasisILC, N = 2000, nθ = 12, 6000 error limits ({info.method})"
    rows.append((label, best(lambda: cons_e.update(np.zeros(12), e, basis), 3)))
    # constrained norm-optimal: N·nu = 600
    n = 200
    J = milc.BlockToeplitz(markov(n), n)
    e = rng.standard_normal((n, 3)) * 1e-6
    nopt = milc.NormOptimalILC(J, Wf=1e-8, method="dense")
    f0 = np.zeros((n, 3))
    fstar = nopt.update(f0, e)
    rows.append(("NormOptimalILC update (dense), N·nu = 600", best(lambda: nopt.update(f0, e))))
    lim = milc.Limits(amplitude=0.5 * np.max(np.abs(fstar), axis=0))
    cn = milc.ConstrainedNormOptimalILC(J, Wf=1e-8, limits=lim)
    cn.update(f0, e)
    info = cn.info
    label = (
        f"ConstrainedNormOptimalILC, N·nu = 600 ({info.method}, {info.active} active, "
        f"{info.iterations} IPM iterations, {info.steps} active-set steps)"
    )
    rows.append((label, best(lambda: cn.update(f0, e), 3)))
    # hundreds of active limits of both kinds: amplitude and rate at a fraction of f*'s
    peak_rate = np.max(np.abs(np.diff(fstar, axis=0)), axis=0) * FS
    for fa, fr in ((0.2, 0.1), (0.1, 0.1), (0.1, 0.05)):
        lim = milc.Limits(amplitude=fa * np.max(np.abs(fstar), axis=0), rate=fr * peak_rate, fs=FS)
        cm = milc.ConstrainedNormOptimalILC(J, Wf=1e-8, limits=lim)
        cm.update(f0, e)
        info = cm.info
        label = (
            f"ConstrainedNormOptimalILC, N·nu = 600, 1197 limits (amplitude {fa:.0%}, rate "
            f"{fr:.0%} of f*'s; {info.method}, {info.active} active, {info.iterations} IPM "
            f"iterations, {info.steps} active-set steps)"
        )
        rows.append((label, best(lambda cm=cm: cm.update(f0, e), 3)))
    for name, sec in rows:
        print(f"| {name} | {sec * 1e3:.2f} ms |")


if __name__ == "__main__":
    main()
