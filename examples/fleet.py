"""
A fleet of wire bonders: does the nominal θ carry over?
=======================================================

Learn Ψ3 on the nominal virtual wire bonder, then ship that θ to 30 machines as built
(:func:`milc.wirebonder.population`: masses, motor constants, modes, friction, pivot
stiffness and delay spread) and let each learn for a few trials from it, all through
:func:`milc.sweep`. ``milc reproduce --only extra_fleet`` is the full study (1000 machines,
three policies).

Run: ``python examples/fleet.py`` (a second; pass ``executor=2`` to ``milc.sweep`` to use two
processes, or a Dask cluster's ``Client.get_executor()``: the numbers stay the same).
"""

import matplotlib.pyplot as plt
import numpy as np

import milc
from milc import reference as R
from milc import wirebonder as W

N, TRIALS = 1000, 3
nominal = W.WireBonder(fidelity="realistic", seed=0)
r = W.paper_task(nominal, N)
J = nominal.process_sensitivity(N).block_diagonal()
learner = milc.BasisILC(J, *W.paper_weights(nominal, r))


def psi(ref: R.Reference) -> milc.Basis:
    return W.basis("psi3", ref, shift=0.5 + nominal.delay)  # the nominal machine's delay


theta_nominal = milc.run_trials(nominal, learner, psi, [r] * 6, progress=False).theta[-1]


def machine(params: W.Params, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Trials 1..TRIALS on one machine, starting from the nominal θ."""
    wb = W.WireBonder(params, fidelity="realistic", seed=int(rng.integers(2**31)))
    h = milc.run_trials(wb, learner, psi, [r] * TRIALS, theta0=theta_nominal, progress=False)
    return {"max_e": h.max_abs_error}


res = milc.sweep(machine, W.population(30, seed=1), seed=0, progress=False)
E = res["max_e"] * 1e6  # (machines, trials, axes), µm
print("median max |e| over the fleet [µm] (x, y, z):")
for k in range(TRIALS):
    label = "nominal θ copied" if k == 0 else f"after {k} learning trial(s)"
    print(f"  trial {k + 1} ({label}): " + "  ".join(f"{v:6.3f}" for v in np.median(E[:, k], 0)))

fig, axs = plt.subplots(1, 3, figsize=(9, 3), sharey=True)
q = (np.arange(E.shape[0]) + 1) / E.shape[0]
for a, ax in enumerate(axs):
    for k in range(TRIALS):
        ax.semilogx(np.sort(E[:, k, a]), q, label=f"trial {k + 1}")
    ax.set_xlabel(f"max |e_{'xyz'[a]}| [µm]")
    ax.grid(True, which="both", lw=0.3)
axs[0].set_ylabel("fraction of the fleet")
axs[0].legend(fontsize=7)
fig.suptitle("30 machines as built, starting from the nominal machine's θ", fontsize=9)
fig.tight_layout()
plt.show()
