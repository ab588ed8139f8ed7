"""From measurement to model on the realistic virtual wire bonder with noise (issue 6).

Multisine experiments (orthogonal MIMO design, several random-phase realisations) → FRF of
J0 → impulse response → lifted J → basis ILC, compared with the plant's own linearised J0.
"""

from __future__ import annotations

import numpy as np
import pytest

import milc
from milc import ident
from milc import reference as R
from milc import wirebonder as W

FS, N = 10_000.0, 3000


def design() -> ident.Multisine:
    # 5 Hz grid up to fs/4; forces of ~0.3 N per line on X/Y and 0.03 N·m on the Z torque keep
    # the stage far from saturation and in its linear range
    return ident.multisine(FS, 2000, 5.0, 2500.0, nu=3, periods=4, transient_periods=1,
                           amplitude=[0.3, 0.3, 0.03], realisations=6, seed=0)


def identify(wb: W.WireBonder) -> ident.FRF:
    ms = design()
    ref = np.zeros((ms.n, 3))
    ref[:, 2] = wb.equilibrium_z()
    return ident.estimate_frf(ident.run_experiment(wb, ms, ref))


def true_frf(J0: milc.BlockToeplitz, freqs: np.ndarray) -> np.ndarray:
    k = J0.start + np.arange(J0.markov.shape[2])
    return np.einsum("ijk,fk->ijf", J0.markov, np.exp(-2j * np.pi * np.outer(freqs, k) / FS))


def test_identified_frf_matches_the_linearised_plant():
    # Coulomb friction is smoothed at 2 mm/s and linearises at rest to ~200 N·s/m of damping,
    # which a multisine experiment does not see: compare with it switched off (the other
    # realistic effects, noise and quantisation stay on).
    wb = W.WireBonder(W.AB383_LIKE.replace(friction_coulomb_on=False), fidelity="realistic",
                      seed=3)
    frf = identify(wb)
    H0 = true_frf(wb.process_sensitivity(4000), frf.freqs)
    good = frf.coherence > 0.9
    mag = np.abs(np.abs(frf.H) / np.abs(H0) - 1)
    phase = np.degrees(np.abs(np.angle(frf.H / H0)))
    within = (mag <= 0.05) & (phase <= 5.0)
    noise_ok = np.abs(frf.H - H0) <= 4 * frf.sigma
    # the diagonal blocks (the dynamics ILC learns from): coherent almost everywhere, within
    # 5 % / 5° on >= 99 % of the coherent lines and within 4σ of the noise on the rest
    for i in range(3):
        g = good[i, i]
        assert g.mean() > 0.95
        assert within[i, i][g].mean() >= 0.99, (i, mag[i, i][g].max())
        assert (within | noise_ok)[i, i][g].all()
    # the weak couplings: where coherent, within 5 % / 5° or within 4σ of the noise estimate
    assert np.mean((within | noise_ok)[good]) > 0.99
    # and the impulse response is close to process_sensitivity's in band
    markov, start = ident.impulse_response(frf.freqs_full, frf.on_grid(), FS)
    J = milc.BlockToeplitz(markov, N, start)
    J0 = wb.process_sensitivity(N)
    t = np.arange(N) / FS
    u = np.stack([np.sin(2 * np.pi * f0 * t + ph) for f0, ph in ((40, 0), (120, 1), (300, 2))],
                 axis=1) * np.hanning(N)[:, None]
    y, y0 = J.apply(u), J0.apply(u)
    assert np.max(np.abs(y - y0)) <= 0.05 * np.max(np.abs(y0))


@pytest.fixture(scope="module")
def study():
    wb = W.WireBonder(fidelity="realistic", seed=3)
    frf = identify(wb)
    J_id = milc.BlockToeplitz.from_frf(frf.freqs_full, frf.on_grid(), N, FS)
    J0 = wb.process_sensitivity(N)
    z0 = wb.equilibrium_z()
    r = R.point_to_point([0.003, 0.004, -0.002], [0.03, 0.035, 0.012], [0.02, 0.03, 0.05], N,
                         FS, initial=[0.0, 0.0, z0])
    return wb, J_id, J0, r


def test_basis_ilc_with_the_identified_model_converges_like_the_true_one(study):
    wb, J_id, J0, r = study
    b = W.basis("psi3", r, shift=0.5)
    # We = I and Wf = 4e-4·I on normalised signals (III.2): errors by the feedback-only max
    # error per axis, forces by the rigid-body feedforward's max per axis
    e0 = np.abs(W.WireBonder(fidelity="realistic", seed=3).run(r).e).max(axis=0)
    f0 = np.abs(b.feedforward(wb.true_theta("psi3"))).max(axis=0)
    final = {}
    for name, J in (("identified", J_id), ("true", J0)):
        learner = milc.BasisILC(J, We=1.0 / e0**2, Wf=4e-4 / f0**2)
        an = learner.analyze(b, true_J=J0)
        assert an.converges, (name, an.convergence_norm)
        h = milc.run_trials(W.WireBonder(fidelity="realistic", seed=3), learner,
                            lambda ref: W.basis("psi3", ref, shift=0.5), [r] * 10,
                            progress=False)
        assert np.all(h.max_abs_error[-1] < 0.05 * h.max_abs_error[0])
        final[name] = h.max_abs_error[-3:].max(axis=0)
    assert np.all(final["identified"] <= 1.5 * final["true"]), final
