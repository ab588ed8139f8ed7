"""
A flexible axis: rational basis functions
=========================================

A collocated two-mass axis (motor 1 kg, load 2 kg through a spring: an anti-resonance at
30 Hz inside a 60 ms move's band, a resonance at 52 Hz; encoder on the motor) under PID +
lead feedback at 2 kHz, :func:`milc.plants.two_mass_axis`. ::

    python examples/two_mass_rational.py            # 8 trials, 0.8 s each
    python examples/two_mass_rational.py --quick    # CI size

Its ideal feedforward is the plant inverse G⁻¹ = B(s)/A(s): poles at the anti-resonance.
The polynomial basis (velocity … snap, the paper's kind) can only approximate it; the
rational basis f = A(θ_a)⁻¹Ψθ_b (:class:`milc.RationalBasisILC`, instrumental variables)
learns it: the learnt θ is compared with the exact inverse, and both learnt feedforward
filters are plotted against G⁻¹. The last two trials are a 20 % faster and a 20 % slower
move: the rational feedforward extrapolates.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

import milc
from milc import reference as R


def main(quick: bool = False, echo: Any = print) -> dict[str, Any]:
    axis = milc.plants.two_mass_axis()
    n, m = (800, 3) if quick else (1600, 6)
    task = R.point_to_point(0.01, 0.06, 0.05, n, axis.fs)
    refs = [task] * m + [R.point_to_point(0.01, 0.06 * s, 0.05, n, axis.fs) for s in (0.8, 1.2)]
    J = axis.process_sensitivity(n)
    We = 1.0 / np.max(np.abs(axis.run(task).e)) ** 2
    rational = milc.RationalBasisILC(J, axis.denominator(), We, Wf=1e-14)
    hr = milc.run_trials(axis, rational, axis.numerator_basis, refs, progress=False)
    poly = milc.BasisILC(J, We, Wf=1e-14)
    hp = milc.run_trials(axis, poly, axis.polynomial_basis, refs, progress=False)
    echo(f"{axis!r}")
    echo("  trial   polynomial µm   rational µm")
    for k in range(len(refs)):
        kind = "" if k < m else ("  (20 % faster)" if k == m else "  (20 % slower)")
        echo(f"  {k + 1:5d}  {hp.max_abs_error[k, 0] * 1e6:14.4g}  "
             f"{hr.max_abs_error[k, 0] * 1e6:12.4g}{kind}")  # fmt: skip
    true = axis.rational_theta
    learnt = hr.named_theta(m)
    echo("  θ learnt vs exact inverse: " + ", ".join(
        f"{k} {learnt[k] / true[k] - 1:+.2%}" for k in true.names))  # fmt: skip
    return {"rational": hr, "polynomial": hp, "axis": axis, "trials": m}


def plot(result: dict[str, Any]) -> Any:
    """Max error per trial, and the learnt feedforward filters against G⁻¹."""
    import matplotlib.pyplot as plt

    hr, hp, axis, m = result["rational"], result["polynomial"], result["axis"], result["trials"]
    freqs = np.linspace(1.0, 90.0, 300)
    s = 2j * np.pi * freqs
    th, tp = hr.theta[m], hp.theta[m]
    num = sum(th[k] * s ** (k + 1) for k in range(4))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.5))
    k = np.arange(1, hr.trials + 1)
    a1.semilogy(k, hp.max_abs_error[:, 0] * 1e6, "s--", label="polynomial")
    a1.semilogy(k, hr.max_abs_error[:, 0] * 1e6, "o-", label="rational")
    a1.set(xlabel="trial", ylabel="max |e| (µm)")
    a1.legend()
    a2.loglog(freqs, np.abs(axis.inverse_response(freqs)), "k-", lw=3, alpha=0.3, label="G⁻¹")
    a2.loglog(freqs, np.abs(num / (1 + th[4] * s + th[5] * s**2)), "--", label="rational")
    a2.loglog(freqs, np.abs(sum(tp[k] * s ** (k + 1) for k in range(4))), ":",
              label="polynomial")  # fmt: skip
    a2.set(xlabel="Hz", ylabel="|F| (N/m)")
    a2.legend()
    fig.tight_layout()
    return fig


if __name__ == "__main__":
    p = argparse.ArgumentParser(description="Rational basis functions on a two-mass axis.")
    p.add_argument("--quick", action="store_true", help="CI size")
    plot(main(p.parse_args().quick))
    import matplotlib.pyplot as plt

    plt.show()
