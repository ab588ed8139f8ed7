"""
Your own machine: a 2-axis gantry
=================================

Basis ILC on a machine that is not a wire bonder: a 2-axis H-gantry at 4 kHz. ::

    python examples/gantry.py            # 12 trials, 1.5 s each
    python examples/gantry.py --quick    # CI size

The machine, rehearsed on a model of it (:class:`milc.plants.ClosedLoop`):

- X: a two-mass axis (motor 2 kg, load 3 kg through a spring: a 120 Hz resonance, an
  anti-resonance at 76 Hz), encoder on the motor; viscous friction 15 N·s/m;
- Y: a 4 kg carriage with viscous (10 N·s/m) and Coulomb friction (3 N, smoothed over
  1 mm/s), added by a force law;
- X → Y coupling: 5 % of the X force pushes the Y carriage (racking);
- per-axis PID + lead feedback at 25 Hz.

The workflow: J from an FRF measured on the machine with `milc.ident` (multisines while Y
scans, so that its Coulomb friction is a constant force), setpoints from one's own
trajectory generator as samples (`Reference.from_samples`), a basis with a snap term for the
resonance, `sign(vel_y)` for the friction and a coupling column, basis ILC; trials on the
task, one with Y idle in the middle (its θ are kept, not broken), and a new setpoint at the
end (the learnt physics extrapolates).
"""

from __future__ import annotations

import argparse
import warnings
from typing import Any

import control
import numpy as np

import milc
from milc import ident
from milc.plants import ClosedLoop
from milc.reference import Reference

FS = 4000.0


def models() -> tuple[Any, Any]:
    """The machine's model G (Fx, Fy → x, y) and its feedback C, discretised at FS."""
    m1, m2, k, c, kvx = 2.0, 3.0, 682_000.0, 36.0, 15.0
    my, kvy, cross = 4.0, 10.0, 0.05
    # states: motor x1, v1; load x2, v2; carriage y, vy
    A = np.array([
        [0, 1, 0, 0, 0, 0],
        [-k / m1, -(c + kvx) / m1, k / m1, c / m1, 0, 0],
        [0, 0, 0, 1, 0, 0],
        [k / m2, c / m2, -k / m2, -c / m2, 0, 0],
        [0, 0, 0, 0, 0, 1],
        [0, 0, 0, 0, 0, -kvy / my],
    ])  # fmt: skip
    B = np.array([[0, 0], [1 / m1, 0], [0, 0], [0, 0], [0, 0], [cross / my, 1 / my]])
    C = np.array([[1.0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 1.0, 0]])
    G = control.c2d(control.ss(A, B, C, np.zeros((2, 2))), 1 / FS, "zoh")

    def pid_lead(mass: float, fc: float) -> Any:
        wc = 2 * np.pi * fc
        s = control.tf("s")
        lead = (s / (wc / 3) + 1) / (s / (3 * wc) + 1)
        return mass * wc**2 / 3 * lead * (1 + wc / 10 / s) / (s / (10 * wc) + 1)

    Cx, Cy = pid_lead(m1 + m2, 25.0), pid_lead(my, 25.0)
    Cd = control.c2d(control.append(control.ss(Cx), control.ss(Cy)), 1 / FS, "tustin")
    return G, Cd


def coulomb(t: float, y: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Y's Coulomb friction (3 N, smoothed over 1 mm/s): the loop's force law."""
    return np.array([0.0, -3.0 * np.tanh(v[1] / 1e-3)])


def gantry(friction: bool = True) -> ClosedLoop:
    """The machine under its feedback, with Y's Coulomb friction as a force law unless
    ``friction`` is False, and 20 nm of encoder noise."""
    G, C = models()
    return ClosedLoop(G, C, force=coulomb if friction else None, noise_std=[2e-8, 2e-8], seed=1)


def setpoint(n: int, distance: Any, duration: Any, start: Any) -> Reference:
    """One's own trajectory generator: a raised-cosine acceleration profile per axis
    (sampled, as a motion controller would log it)."""
    t = np.arange(n) / FS
    pos = np.zeros((n, 2))
    for ax in range(2):
        D, T, t0 = distance[ax], duration[ax], start[ax]
        u = np.clip((t - t0) / T, 0, 1)
        # s(u) = u − sin(2πu)/(2π): zero velocity and acceleration at both ends
        pos[:, ax] = D * (u - np.sin(2 * np.pi * u) / (2 * np.pi))
    return Reference.from_samples(pos, FS, names=["x", "y"])


def basis_builder(ref: Reference) -> milc.BasisBuilder:
    """Physical columns: masses, friction, the resonance (snap: the load's compliance),
    Coulomb friction of Y, and the X → Y coupling; shifted by half a sample (ZOH)."""
    b = milc.BasisBuilder(ref, shift=0.5)  # rows x, y (the channels)
    b.add("m_x", x="acc_x").add("kv_x", x="vel_x").add("compliance_x", x="snap_x")
    b.add("m_y", y="acc_y").add("kv_y", y="vel_y").add("fc_y", y="sign(vel_y)")
    b.add("coupling", y="acc_x")
    return b


def basis_for(ref: Reference) -> milc.Basis:
    """The basis on ``ref`` (``basis_builder(ref).spec()`` is its serialisable form, the one
    ``milc.export`` turns into controller code)."""
    return basis_builder(ref).build()


def main(quick: bool = False, echo: Any = print) -> dict[str, Any]:
    plant = gantry()
    n = 3000 if quick else 6000
    # J from an FRF measured on the machine: Y scans at 20 mm/s so its friction is constant
    ms = ident.multisine(FS, 4000, 2.0, 1000.0, nu=2, periods=2, realisations=2 if quick else 4,
                         amplitude=[20.0, 5.0], seed=3)  # fmt: skip
    scan = ident.scan(ms.n, FS, [0.0, 0.02], [0.0, 0.0])
    frf = ident.estimate_frf(ident.run_experiment(plant, ms, scan))
    J = milc.BlockToeplitz.from_frf(frf.freqs_full, frf.on_grid(), n, FS)
    task = setpoint(n, [0.05, 0.03], [0.15, 0.12], [0.05, 0.08])
    x_only = setpoint(n, [0.05, 0.0], [0.15, 0.12], [0.05, 0.08])
    new = setpoint(n, [0.04, 0.036], [0.13, 0.13], [0.05, 0.08])
    before, after = (3, 2) if quick else (6, 4)
    refs = [task] * before + [x_only] + [task] * after + [new]
    kinds = ["task"] * before + ["X only (Y idle)"] + ["task"] * after + ["new setpoint"]
    e0 = np.max(np.abs(plant.run(task).e), axis=0)
    learner = milc.BasisILC(J, We=1.0 / e0**2, Wf=1e-8)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", milc.ExcitationWarning)
        h = milc.run_trials(plant, learner, basis_for, refs, progress=False)
    echo("gantry: basis ILC (7 physical θ), J from a measured FRF, 4 kHz")
    for w in caught:
        echo(f"  ({w.message})")
    echo("  trial   max|e_x| µm   max|e_y| µm   task")
    for k, (row, kind) in enumerate(zip(h.max_abs_error * 1e6, kinds, strict=True)):
        echo(f"  {k + 1:5d}  {row[0]:12.3f}  {row[1]:12.3f}   {kind}")
    echo("  learnt θ: " + ", ".join(f"{k} = {v:.4g}" for k, v in h.named_theta().as_dict().items()))
    y_cols = [h.names.index(k) for k in ("m_y", "kv_y", "fc_y")]
    result = {
        "first": h.max_abs_error[0],
        "converged": h.max_abs_error[-2],
        "new": h.max_abs_error[-1],
        # θ before and after the trial with Y idle: Y's own parameters untouched
        "idle_theta_kept": bool(
            np.array_equal(h.theta[before, y_cols], h.theta[before + 1, y_cols])
        ),
        "history": h,
    }
    fall = result["first"] / result["converged"]
    jump = result["new"] / result["converged"]
    echo(f"  errors fall {fall[0]:.0f}× (x) and {fall[1]:.0f}× (y); at the new setpoint "
         f"{jump[0]:.2f}× / {jump[1]:.2f}× the converged error")  # fmt: skip
    return result


def plot(result: dict[str, Any]) -> Any:
    """Max error per trial and axis, log scale, with the trial kinds marked."""
    import matplotlib.pyplot as plt

    h = result["history"]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    trials = np.arange(1, h.max_abs_error.shape[0] + 1)
    for k, name in enumerate(["x", "y"]):
        ax.semilogy(trials, h.max_abs_error[:, k] * 1e6, "o-", label=name)
    ax.set(xlabel="trial", ylabel="max |e| (µm)", title="gantry: basis ILC from a measured FRF")
    ax.annotate("new setpoint", (trials[-1], h.max_abs_error[-1, 1] * 1e6), ha="right")
    ax.legend()
    fig.tight_layout()
    return fig


if __name__ == "__main__":
    p = argparse.ArgumentParser(description="Basis ILC on a 2-axis H-gantry at 4 kHz.")
    p.add_argument("--quick", action="store_true", help="CI size")
    plot(main(p.parse_args().quick))
    import matplotlib.pyplot as plt

    plt.show()
