"""From measurement to model on the realistic virtual wire bonder with noise.

Multisine experiments (orthogonal MIMO design, several random-phase realisations) on a stage
scanning in X and Y → FRF of J0 → impulse response → lifted J → basis ILC, compared with the
plant's own linearised J0. Every realistic effect is on (Coulomb friction, modes, delay,
ripple, mismatch, quantisation, noise).
"""

from __future__ import annotations

import numpy as np
import pytest

import milc
from milc import ident
from milc import wirebonder as W

FS, N = 10_000.0, 3000


def design() -> ident.Multisine:
    # 5 Hz grid up to fs/4; forces of ~0.3 N per line on X/Y and 0.03 N·m on the Z torque keep
    # the stage far from saturation; 120 phase realisations of 4 periods each: at a coherence
    # of 0.9 the averaged estimate's scatter is 1/(3·sqrt(R)) of |H| (3 % here, 10 % with
    # R = 12), so even the weak couplings are held to 5 % / 5° where they are coherent
    return ident.multisine(
        FS,
        2000,
        5.0,
        2500.0,
        nu=3,
        periods=4,
        transient_periods=1,
        amplitude=[0.3, 0.3, 0.03],
        realisations=120,
        seed=0,
    )


def identify(wb: W.WireBonder) -> ident.FRF:
    ms = design()
    # X and Y scan at 50 and 40 mm/s (25 and 20 coulomb_v; the excitation's own velocity
    # peaks near 15 mm/s), so Coulomb friction is a constant force as along a task; Z holds.
    # A moving reference: run_experiment subtracts a baseline run without excitation.
    ref = ident.scan(ms.n, FS, [0.05, 0.04, 0.0], [0.0, 0.0, wb.equilibrium_z()])
    data = ident.run_experiment(wb, ms, ref)
    assert data.baseline is not None
    return ident.estimate_frf(data)


def true_frf(J0: milc.BlockToeplitz, freqs: np.ndarray) -> np.ndarray:
    k = J0.start + np.arange(J0.markov.shape[2])
    return np.einsum("ijk,fk->ijf", J0.markov, np.exp(-2j * np.pi * np.outer(freqs, k) / FS))


@pytest.fixture(scope="module")
def scanned():
    wb = W.WireBonder(fidelity="realistic", seed=3)
    return wb, identify(wb)


def compare(frf: ident.FRF, J0: milc.BlockToeplitz):
    H0 = true_frf(J0, frf.freqs)
    mag = np.abs(np.abs(frf.H) / np.abs(H0) - 1)
    phase = np.degrees(np.abs(np.angle(frf.H / H0)))
    within = (mag <= 0.05) & (phase <= 5.0)
    noise_ok = np.abs(frf.H - H0) <= 4 * frf.sigma
    return H0, mag, within, noise_ok


def test_identified_frf_matches_the_linearised_plant(scanned):
    wb, frf = scanned
    H0, mag, within, noise_ok = compare(frf, wb.process_sensitivity(4000))
    good = frf.coherence > 0.9
    # every element within 5 % / 5° on >= 99 % of its coherent lines (measured over four
    # seeds: 99.5–100 % on the weak X–Y couplings, which are coherent on 12–42 % of the band;
    # 100 % elsewhere), the diagonal blocks on every line, and every coherent line of every
    # element within 5 % / 5° or within 4σ of the noise estimate
    assert np.all(np.diag(good.mean(axis=2)) > 0.99)
    for i, j in np.argwhere(good.any(axis=2)):
        g = good[i, j]
        assert within[i, j][g].mean() >= 0.99, (i, j, mag[i, j][g].max())
        if i == j:
            assert within[i, i][g].all(), (i, mag[i, i][g].max())
    assert (within | noise_ok)[good].all()
    # the linearisation at rest (Coulomb slope fc/v_c as damping) is not what a scanning
    # stage shows: the same data reject it
    _, _, within_rest, _ = compare(frf, wb.process_sensitivity(4000, coulomb="rest"))
    assert all(within_rest[i, i][good[i, i]].mean() < 0.95 for i in range(3))


def test_identified_impulse_response_is_close_to_the_plants(scanned):
    wb, frf = scanned
    # the impulse response is close to process_sensitivity's in band
    markov, start = ident.impulse_response(frf.freqs_full, frf.on_grid(), FS)
    J = milc.BlockToeplitz(markov, N, start)
    J0 = wb.process_sensitivity(N)
    t = np.arange(N) / FS
    u = (
        np.stack(
            [np.sin(2 * np.pi * f0 * t + ph) for f0, ph in ((40, 0), (120, 1), (300, 2))], axis=1
        )
        * np.hanning(N)[:, None]
    )
    y, y0 = J.apply(u), J0.apply(u)
    assert np.max(np.abs(y - y0)) <= 0.05 * np.max(np.abs(y0))


@pytest.fixture(scope="module")
def study(scanned):
    wb, frf = scanned
    J_id = milc.BlockToeplitz.from_frf(frf.freqs_full, frf.on_grid(), N, FS)
    J0 = wb.process_sensitivity(N)
    r = W.paper_task(wb, N)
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
        h = milc.run_trials(
            W.WireBonder(fidelity="realistic", seed=3),
            learner,
            lambda ref: W.basis("psi3", ref, shift=0.5),
            [r] * 10,
            progress=False,
        )
        assert np.all(h.max_abs_error[-1] < 0.05 * h.max_abs_error[0])
        final[name] = h.max_abs_error[-3:].max(axis=0)
    assert np.all(final["identified"] <= 1.5 * final["true"]), final
