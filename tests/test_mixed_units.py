"""Per-channel scaling of GradientILC and design_inverse: on a stage whose inputs are N, N, N·m
and outputs m, m, rad every channel learns with the defaults, and the scaled gradient step
keeps monotonic convergence (dense transcriptions of the lifted maps)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import dense as ref
import milc
from milc import families


def stage():
    """The planar stage with a 0.025 kg·m² rotary table beside the 25 kg carriage: the input
    channels' gains differ by 1e3 (N, N, N·m → m, m, rad)."""
    st = families.planar_stage()
    axes = list(st.axes)
    axes[2] = replace(axes[2], mass=0.025)
    return replace(st, axes=tuple(axes))


def test_the_stage_mixes_units_and_gains():
    st = stage()
    assert st.input_units == ("N", "N", "N·m") and st.output_units == ("m", "m", "rad")
    J = st.process_sensitivity(400)
    g = np.max(np.abs(np.fft.rfft(J.markov, 4096, axis=2)), axis=2)
    assert 5e2 < g[2, 2] / g[0, 0] < 2e3 and 2e2 < g[2, 2] / g[1, 1] < 2e3


@pytest.mark.parametrize("law", ["gradient", "inverse"])
def test_with_the_defaults_every_channel_learns(law):
    st = stage()
    n = 1000
    J = st.process_sensitivity(n)
    plant = st.plant(friction=False)
    sr = plant.run(st.reference(n), np.zeros((n, 3))).e  # e = S r − J0 f on the linear loop
    if law == "gradient":
        learner = milc.GradientILC(J)
        ratio_before = 0.99  # one σ̄ for all channels: x and y stayed put (0.99999)
    else:
        learner = milc.FilterILC(None, milc.design_inverse(J))
        ratio_before = 0.5  # one α·s²: x and y barely moved (0.91, 0.68)
    f = np.zeros((n, 3))
    e = sr.copy()
    for _ in range(10):
        f = learner.update(f, e)
        e = sr - J.apply(f)
    ratio = np.linalg.norm(e, axis=0) / np.linalg.norm(sr, axis=0)
    assert np.all(ratio <= 0.2), (law, ratio)  # every channel's error falls >= 5×
    assert np.all(ratio < ratio_before)
    # unit-free: the same stage in mm, mm, mrad and kN, kN, kN·mm learns the same way
    Dy, Du = np.array([1e3, 1e3, 1e3]), np.array([1e-3, 1e-3, 1e-6])
    Jm = milc.BlockToeplitz(J.markov * Dy[:, None, None] / Du[None, :, None], n)
    lm = (
        milc.GradientILC(Jm) if law == "gradient" else milc.FilterILC(None, milc.design_inverse(Jm))
    )
    fm, em = np.zeros((n, 3)), sr * Dy
    for _ in range(10):
        fm = lm.update(fm, em)
        em = sr * Dy - Jm.apply(fm)
    np.testing.assert_allclose(
        np.linalg.norm(em, axis=0) / np.linalg.norm(sr * Dy, axis=0), ratio, rtol=1e-6
    )


def test_the_scaling_rule_equilibrates_the_per_channel_gains():
    J = stage().process_sensitivity(300)
    ilc = milc.GradientILC(J)
    we, wu = ilc.We[0], ilc.Wu[0]
    assert np.all(ilc.We == we) and np.all(ilc.Wu == wu)  # per channel, constant in time
    g = np.max(np.abs(np.fft.rfft(J.markov, 8 * 300, axis=2)), axis=2)
    S = np.sqrt(we)[:, None] * g / np.sqrt(wu)[None, :]
    S /= S.max()  # the geometric means of We and Wu are 1: S peaks at a common value
    np.testing.assert_allclose(S.max(axis=1), 1.0, rtol=3e-3)  # every row peaks at it
    np.testing.assert_allclose(S.max(axis=0), 1.0, rtol=3e-3)  # every column peaks at it
    assert abs(np.mean(np.log(we))) < 1e-12 and abs(np.mean(np.log(wu))) < 1e-12
    # a weight given is kept; the other side takes one exact step for it
    given = milc.GradientILC(J, We=[1.0, 1.0, 1e-4])
    np.testing.assert_array_equal(given.We[0], [1.0, 1.0, 1e-4])
    col = (np.array([1.0, 1.0, 1e-2])[:, None] * g).max(axis=0) * np.sqrt(given.Wu[0]) ** -1
    np.testing.assert_allclose(col / np.exp(np.mean(np.log(col))), 1.0, rtol=1e-12)
    # SISO: the unscaled law, as before
    siso = milc.GradientILC(milc.BlockToeplitz(0.5 ** np.arange(1, 30), 200))
    assert np.all(siso.We == 1.0) and np.all(siso.Wu == 1.0)


def test_a_per_channel_step_keeps_monotonic_convergence():
    """We^½e_{j+1} = (I − G Gᵀ) We^½e_j with G = We^½J(βWu⁻¹)^½: symmetric, eigenvalues
    1 − βσ_i² in [0, 1] for β = 1/σ̄², for the derived and for arbitrary positive weights."""
    r = np.random.default_rng(5)
    n = 40
    m = r.standard_normal((3, 3, 8)) * np.exp(-np.arange(8) / 2.0)
    m *= np.array([1e-3, 1.0, 1e2])[:, None, None] * np.array([1.0, 1e3, 1e-2])[None, :, None]
    J = milc.BlockToeplitz(m, n)
    Jd = ref.toeplitz_dense(m, n)
    cases = [
        milc.GradientILC(J),
        milc.GradientILC(J, We=r.uniform(0.1, 10, 3), Wu=r.uniform(0.1, 10, 3)),
        milc.GradientILC(J, We=r.uniform(0.1, 10, (n, 3)), Wu=r.uniform(0.1, 10, (n, 3))),
    ]
    for ilc in cases:
        We = ref.weight_matrix(ilc.We, n, 3)
        Wu = ref.weight_matrix(ilc.Wu, n, 3)
        sw = np.sqrt(We)
        scaled = sw @ Jd @ np.diag(np.diag(Wu) ** -0.5)
        sigma = np.linalg.norm(scaled, 2)
        assert abs(ilc.sigma_max - sigma) <= 1e-9 * sigma
        M = np.eye(3 * n) - sw @ Jd @ (ilc.beta * np.linalg.inv(Wu)) @ Jd.T @ sw
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        lam = np.linalg.eigvalsh(M)
        assert lam.min() >= -1e-12 and lam.max() <= 1 + 1e-12
        # the update is the dense formula, and the We-norm of the error never grows
        f, e = r.standard_normal((2, n, 3))
        want = ref.lift(f) + ilc.beta * np.linalg.inv(Wu) @ Jd.T @ We @ ref.lift(e)
        np.testing.assert_allclose(ref.lift(ilc.update(f, e)), want, rtol=1e-10, atol=1e-12)
        sr = r.standard_normal((n, 3))
        fj, norms = np.zeros((n, 3)), []
        for _ in range(30):
            ej = sr - J.apply(fj)
            norms.append(float(ref.lift(ej) @ We @ ref.lift(ej)))
            fj = ilc.update(fj, ej)
        assert all(np.diff(norms) <= 1e-12 * norms[0])
    # up to β = 2/σ̄² the factors stay in [−1, 1]: still no growth
    wide = milc.GradientILC(J, beta=2 / cases[0].sigma_max ** 2)
    We = ref.weight_matrix(wide.We, n, 3)
    Wu = ref.weight_matrix(wide.Wu, n, 3)
    M = np.eye(3 * n) - np.sqrt(We) @ Jd @ (wide.beta * np.linalg.inv(Wu)) @ Jd.T @ np.sqrt(We)
    assert np.linalg.norm(M, 2) <= 1 + 1e-9


def test_design_inverse_is_the_weighted_regularised_inverse_per_line():
    n = 128
    r = np.random.default_rng(6)
    m = r.standard_normal((2, 2, 5)) * np.exp(-np.arange(5))[None, None]
    m *= np.array([1.0, 1e3])[None, :, None]  # input 1 in other units
    J = milc.BlockToeplitz(m, n)
    for We, Wu in ((None, None), ([2.0, 0.5], [1.0, 1e-6])):
        L = milc.design_inverse(J, alpha=1e-3, We=We, Wu=Wu)
        if We is None:
            g = np.max(np.abs(np.fft.rfft(m, 4096, axis=2)), axis=2)
            ilc = milc.GradientILC(J)  # the same rule
            we, wu = ilc.We[0], ilc.Wu[0]
            S = np.sqrt(we)[:, None] * g / np.sqrt(wu)[None, :]
            np.testing.assert_allclose(S.max(axis=0) / S.max(), 1.0, rtol=3e-3)
        else:
            we, wu = np.array(We), np.array(Wu)
        # the DTFT of L's lags −(n−1) … n−1 and of J's Markov parameters
        w = 2 * np.pi * np.linspace(0, 0.5, 2001)
        lags = np.arange(-(n - 1), n)
        h = np.einsum("ijk,fk->ijf", L.markov, np.exp(-1j * np.outer(w, lags)))
        Hj = np.einsum("ijk,fk->ijf", m, np.exp(-1j * np.outer(w, np.arange(m.shape[2]))))
        Hs = np.sqrt(we)[:, None, None] * Hj / np.sqrt(wu)[None, :, None]
        s = np.max(np.linalg.norm(np.moveaxis(Hs, 2, 0), 2, axis=(1, 2)))
        for k in (0, 3, 400, 1500, 2000):
            Hk = Hj[:, :, k]
            want = np.linalg.solve(
                Hk.conj().T @ np.diag(we) @ Hk + 1e-3 * s**2 * np.diag(wu),
                Hk.conj().T @ np.diag(we),
            )
            np.testing.assert_allclose(h[:, :, k], want, atol=1e-6 * np.abs(want).max())
    with pytest.raises(ValueError, match="^Wu"):
        milc.design_inverse(J, Wu=[1.0, 0.0])
    with pytest.raises(ValueError, match="^We"):
        milc.design_inverse(J, We=[1.0, -1.0])
    with pytest.raises(ValueError, match="^We"):
        milc.design_inverse(J, We=np.ones((n, 2)))
    with pytest.raises(ValueError, match="^Wu"):
        milc.GradientILC(J, Wu=[1.0, 0.0])
