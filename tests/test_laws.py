"""Filter-based, gradient and model-free gradient ILC against SciPy and dense transcriptions."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.signal as sig

import dense as ref
import milc
from milc.plants import ClosedLoop
from milc.reference import Reference

FS = 1000.0


def rng():
    return np.random.default_rng(16)


# -- Filter, FilterILC ------------------------------------------------------------------------


def forward_backward(b, a, x):
    """The causal filter from rest, then the time-reversed one from rest (lifted TᵀT)."""
    return sig.lfilter(b, a, sig.lfilter(b, a, x, axis=0)[::-1], axis=0)[::-1]


def test_zero_phase_lowpass_is_forward_backward_from_rest_and_its_squared_magnitude():
    Q = milc.design_lowpass(80.0, FS, order=3)
    b, a = sig.butter(3, 80.0, fs=FS)
    x = rng().standard_normal((300, 2))
    np.testing.assert_allclose(Q.apply(x), forward_backward(b, a, x), rtol=0, atol=1e-13)
    # filtfilt in the trial's interior (its padding only changes the ends)
    inner = slice(100, 200)
    np.testing.assert_allclose(Q.apply(x)[inner], sig.filtfilt(b, a, x, axis=0)[inner], atol=1e-12)
    freqs = np.linspace(0, FS / 2, 50)
    _, h = sig.freqz(b, a, freqs, fs=FS)
    np.testing.assert_allclose(Q.frequency_response(freqs, FS)[0], np.abs(h) ** 2, atol=1e-14)
    assert abs(Q.frequency_response([80.0], FS)[0, 0] - 0.5) < 1e-12  # -6 dB at the cutoff
    causal = milc.design_lowpass(80.0, FS, order=3, zero_phase=False)
    np.testing.assert_allclose(causal.apply(x), sig.lfilter(b, a, x, axis=0), atol=1e-14)
    # a high order at a low cutoff: second-order sections, where (b, a) would be unstable
    Q8 = milc.design_lowpass(1.0, FS, order=8, zero_phase=False)
    sos = sig.butter(8, 1.0, fs=FS, output="sos")
    np.testing.assert_allclose(Q8.apply(x), sig.sosfilt(sos, x, axis=0), atol=1e-12)


def test_per_channel_cascades_are_scipys_lfilter_and_freqz_per_row():
    """One cascade per channel, denominators not monic (a₀ ≠ 1): each channel is SciPy's
    lfilter of its own rows in turn, and its frequency response freqz's product."""
    g = rng()
    poles = g.uniform(-0.9, 0.9, (3, 2, 2))  # channel, section, pole
    a = [[(2.0 + ch) * np.poly(poles[ch, s]) for ch in range(3)] for s in range(2)]
    b = [[g.standard_normal(3 - s) for ch in range(3)] for s in range(2)]
    sos = np.zeros((3, 2, 6))
    for ch in range(3):
        for s in range(2):
            sos[ch, s, : len(b[s][ch])], sos[ch, s, 3:] = b[s][ch], a[s][ch]
    F = milc.Filter.from_sos(sos)
    x = g.standard_normal((120, 3))
    freqs = np.linspace(0.0, FS / 2, 17)
    H = F.frequency_response(freqs, FS)
    for ch in range(3):
        want = sig.lfilter(b[1][ch], a[1][ch], sig.lfilter(b[0][ch], a[0][ch], x[:, ch]))
        np.testing.assert_allclose(F.apply(x)[:, ch], want, rtol=1e-12, atol=1e-13)
        h = np.prod([sig.freqz(b[s][ch], a[s][ch], freqs, fs=FS)[1] for s in range(2)], axis=0)
        np.testing.assert_allclose(H[ch], h, rtol=1e-12, atol=1e-14)
    # a per-channel (b, a) pair: the same per row
    G = milc.Filter([[1.0, 0.5], [0.2, 0.0]], [[2.0, -0.5], [1.0, 0.3]])
    want = sig.lfilter([0.2, 0.0], [1.0, 0.3], x[:, 1])
    np.testing.assert_allclose(G.apply(x[:, :2])[:, 1], want, atol=1e-14)


def test_filter_with_lead_is_the_truncated_noncausal_toeplitz():
    b, a = [0.3, 0.2, -0.1], [1.0, -0.5]
    F = milc.Filter(b, a, lead=2)
    n = 40
    x = rng().standard_normal((n, 1))
    # dense: impulse response of b/a, lag k at k - 2 (IV.1), zero initial and final conditions
    h = sig.lfilter(b, a, np.eye(1, n, 0)[0])
    Jd = ref.toeplitz_dense(h[None, None, :], n, -2)
    np.testing.assert_allclose(F.apply(x), Jd @ x, atol=1e-13)
    w = 2 * np.pi * 37.0 / FS
    _, hz = sig.freqz(b, a, [37.0], fs=FS)
    np.testing.assert_allclose(
        F.frequency_response([37.0], FS)[0, 0], np.exp(2j * w) * hz[0], atol=1e-14
    )


def test_filter_ilc_update_matches_scipy_and_the_dense_formula():
    n = 120
    r = rng()
    f, e = r.standard_normal((2, n, 2))
    Q = milc.design_lowpass(150.0, FS)
    L = milc.design_pd([0.5, 0.8], [1e-3, 2e-3], FS, lead=1)
    out = milc.FilterILC(Q, L).update(f, e)
    bq, aq = sig.butter(2, 150.0, fs=FS)
    expect = np.empty_like(f)
    for ch, (kp, kd) in enumerate([(0.5, 1e-3), (0.8, 2e-3)]):
        # lead 1: e(t + 1), with e = 0 after the end
        le = sig.lfilter([kp + kd * FS, -kd * FS], [1.0], np.r_[e[:, ch], 0.0])[1:]
        expect[:, ch] = forward_backward(bq, aq, f[:, ch] + le)
    np.testing.assert_allclose(out, expect, atol=1e-13)
    # a MIMO BlockToeplitz L (nu = 2 outputs, ny = 3 inputs) and Q = I: f + L e, dense
    m = r.standard_normal((2, 3, 7))
    Lop = milc.BlockToeplitz(m, n, -3)
    e3 = r.standard_normal((n, 3))
    got = milc.FilterILC(None, Lop).update(f, e3)
    want = ref.unlift(ref.lift(f) + ref.toeplitz_dense(m, n, -3) @ ref.lift(e3), 2)
    np.testing.assert_allclose(got, want, atol=1e-12)
    # a static gain
    np.testing.assert_allclose(milc.FilterILC(None, 0.3).update(f, e), f + 0.3 * e)


def test_filter_ilc_bad_inputs():
    ilc = milc.FilterILC(milc.design_lowpass(100.0, FS), milc.design_pd(0.5, 0.0, FS))
    with pytest.raises(ValueError, match="^e"):
        ilc.update(np.zeros((50, 1)), np.zeros((49, 1)))
    with pytest.raises(ValueError, match="^f"):
        ilc.update(np.full((50, 1), np.nan), np.zeros((50, 1)))
    with pytest.raises(TypeError, match="^Q"):
        milc.FilterILC("lowpass", 0.5)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="^L"):
        milc.FilterILC(None, [0.5])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^a"):
        milc.Filter([1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="^lead"):
        milc.Filter([1.0], lead=-1)
    with pytest.raises(ValueError, match="^lead"):
        milc.Filter([1.0], lead=1, zero_phase=True)
    with pytest.raises(TypeError, match="^lead"):
        milc.Filter([1.0], lead=1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^cutoff"):
        milc.design_lowpass(600.0, FS)
    with pytest.raises(ValueError, match="^order"):
        milc.design_lowpass(100.0, FS, order=9)
    with pytest.raises(ValueError, match="^kd"):
        milc.design_pd([1.0, 2.0], [1.0, 2.0, 3.0], FS)
    per_channel = milc.design_pd([1.0, 2.0], 0.0, FS)
    with pytest.raises(ValueError, match="^e"):
        per_channel.apply(np.zeros((10, 3)), "e")


def test_a_signal_without_channels_or_samples_filters_to_itself():
    F = milc.Filter([1.0], [1.0, -0.5])
    assert F.apply(np.zeros((5, 0))).shape == (5, 0)
    assert milc.Filter([1.0], [1.0, -0.5], zero_phase=True).apply(np.zeros((5, 0))).shape == (5, 0)


def test_unstable_filters_are_refused_with_their_poles():
    with pytest.raises(ValueError, match=r"^a: the filter is unstable: pole\(s\) 1\.5 "):
        milc.Filter([1.0], [1.0, -1.5])
    with pytest.raises(ValueError, match=r"^a: the filter is unstable: pole\(s\) 10 "):
        milc.Filter([1.0], [1.0, -10.0], zero_phase=True)
    with pytest.raises(ValueError, match=r"^a: the filter is unstable: pole\(s\) 1 "):
        milc.Filter([1.0], [1.0, -1.0])  # an accumulator: marginal, refused
    with pytest.raises(ValueError, match=r"^a: row 1: the filter is unstable: pole\(s\) "):
        milc.Filter([1.0], [[1.0, -0.5, 0.0], [1.0, 0.0, 1.21]])  # poles ±1.1j on the second row
    with pytest.raises(ValueError, match=r"^sos: the filter is unstable: pole\(s\) 1\.2"):
        milc.Filter.from_sos([[1.0, 0.0, 0.0, 1.0, -1.2, 0.0]])
    assert milc.Filter([1.0], [1.0, -0.999]).a[1] == -0.999  # stable: kept as given


def test_no_update_returns_a_non_finite_value():
    f = np.zeros((20, 1))
    e = np.full((20, 1), 1e300)
    with pytest.raises(ValueError, match=r"^L·e is not finite at channel 0, sample 0 .*L's gain"):
        milc.FilterILC(None, 1e10).update(f, e)
    with pytest.raises(ValueError, match=r"^f \+ L·e is not finite"):
        milc.FilterILC(None, 1.0).update(np.full((20, 1), 1e308), np.full((20, 1), 1e308))
    big_q = milc.Filter([1e200])
    with pytest.raises(ValueError, match=r"^Q\(f \+ L·e\) is not finite .*Q's gain"):
        milc.FilterILC(big_q, 1.0).update(f, np.full((20, 1), 1e200))
    with pytest.raises(ValueError, match=r"^the filtered x is not finite at channel 0, sample 3"):
        milc.Filter([1e10]).apply(np.r_[0.0, 0.0, 0.0, 1e300][:, None])
    J = milc.BlockToeplitz([0.0, 1.0, 0.5], 20)
    with pytest.raises(ValueError, match=r"^β·Wu⁻¹JᵀWe e is not finite"):
        milc.GradientILC(J, beta=1e300).update(f, np.full((20, 1), 1e300))


def test_a_lead_is_bounded_by_the_trial():
    with pytest.raises(
        ValueError, match=r"^lead: expected an integer in \[0, 4611686018427387904\]"
    ):
        milc.Filter([1.0], lead=2**70)
    F = milc.Filter([1.0], lead=5)
    with pytest.raises(ValueError, match=r"^lead: expected a lead shorter than the trial \(5 "):
        F.apply(np.ones((5, 1)))
    np.testing.assert_array_equal(F.apply(np.arange(6.0)[:, None]).ravel(), [5, 0, 0, 0, 0, 0])


def test_design_inverse_inverts_lags_and_mimo_models():
    n = 64
    # a pure delay h(1) = 1: the inverse is the advance, lag -1
    L = milc.design_inverse(milc.BlockToeplitz([0.0, 1.0], n), alpha=1e-12)
    assert (L.ny, L.nu, L.start) == (1, 1, -(n - 1))
    expect = np.zeros(2 * n - 1)
    expect[n - 2] = 1.0
    np.testing.assert_allclose(L.markov[0, 0], expect, atol=1e-9)
    # a coupled 2×2 FIR model: L·J = I on the trial's interior (dense products)
    m = np.zeros((2, 2, 3))
    m[:, :, 0] = [[1.0, 0.3], [0.2, 1.0]]
    m[:, :, 1] = [[0.4, 0.0], [0.1, -0.3]]
    J = milc.BlockToeplitz(m, n)
    Li = milc.design_inverse(J, alpha=1e-12)
    LJ = Li.to_dense() @ J.to_dense()
    inner = np.r_[10:40, n + 10 : n + 40]
    np.testing.assert_allclose(
        LJ[np.ix_(inner, inner)], np.eye(2 * n)[np.ix_(inner, inner)], atol=1e-6
    )
    # regularisation: the gain at a frequency is σ/(σ² + α s²) (SISO)
    Ls = milc.design_inverse(milc.BlockToeplitz([1.0, 0.9], 256), alpha=0.1, gain=0.5)
    h = np.fft.fft(np.roll(Ls.markov[0, 0], -(256 - 1)), 2 * 256 - 1)
    w = 2 * np.pi * np.fft.fftfreq(2 * 256 - 1)
    Jw = 1 + 0.9 * np.exp(-1j * w)
    np.testing.assert_allclose(h, 0.5 * np.conj(Jw) / (np.abs(Jw) ** 2 + 0.1 * 1.9**2), atol=1e-6)
    with pytest.raises(ValueError, match="^alpha"):
        milc.design_inverse(J, alpha=0.0)
    with pytest.raises(ValueError, match="^gain"):
        milc.design_inverse(J, gain=2.0)
    with pytest.raises(TypeError, match="^model"):
        milc.design_inverse(np.eye(3))


# -- GradientILC ------------------------------------------------------------------------------


def test_gradient_ilc_is_the_dense_formula_and_monotonic():
    r = rng()
    n = 30
    m = r.standard_normal((2, 2, 6)) * np.exp(-np.arange(6) / 2.0)
    J = milc.BlockToeplitz(m, n)
    Jd = ref.toeplitz_dense(m, n)
    We = np.array([2.0, 0.5])
    W = ref.weight_matrix(We, n, 2)
    ilc = milc.GradientILC(J, We=We, Wu=1.0)  # the unscaled law (per-channel: test_mixed_units)
    sigma = np.linalg.norm(np.sqrt(W) @ Jd, 2)
    assert abs(ilc.sigma_max - sigma) < 1e-10 * sigma
    assert abs(ilc.beta - 1 / sigma**2) < 1e-10 / sigma**2
    f, e = r.standard_normal((2, n, 2))
    want = ref.lift(f) + ilc.beta * Jd.T @ W @ ref.lift(e)
    np.testing.assert_allclose(ref.lift(ilc.update(f, e)), want, atol=1e-12)
    # monotonic in the We-norm on the repeating task with J0 = J
    sr = r.standard_normal((n, 2))
    fj = np.zeros((n, 2))
    norms = []
    for _ in range(8):
        ej = sr - J.apply(fj)
        norms.append(float(np.sum(We * ej**2)))
        fj = ilc.update(fj, ej)
    assert all(np.diff(norms) <= 0)
    # a given β, and ARPACK for a larger problem against the dense norm
    assert milc.GradientILC(J, beta=0.1).beta == 0.1
    big = milc.BlockToeplitz(m, 300)
    s_big = np.linalg.norm(ref.toeplitz_dense(m, 300), 2)
    assert abs(milc.GradientILC(big, We=1.0, Wu=1.0).sigma_max - s_big) < 1e-8 * s_big


def test_gradient_ilc_bad_inputs():
    J = milc.BlockToeplitz([0.0, 1.0, 0.5], 20)
    with pytest.raises(ValueError, match="^beta"):
        milc.GradientILC(J, beta=-1.0)
    with pytest.raises(TypeError, match="^beta"):
        milc.GradientILC(J, beta="big")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^We"):
        milc.GradientILC(J, We=[1.0, 2.0])
    with pytest.raises(ValueError, match="^We"):
        milc.GradientILC(J, We=-1.0)
    with pytest.raises(TypeError, match="^J"):
        milc.GradientILC(np.eye(20))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^J: the model is zero"):
        milc.GradientILC(milc.BlockToeplitz(np.zeros((2, 2, 3)), 20))
    ilc = milc.GradientILC(J)
    with pytest.raises(ValueError, match="^e"):
        ilc.update(np.zeros((20, 1)), np.zeros((21, 1)))


# -- model-free gradient ----------------------------------------------------------------------


def siso_plant():
    G = control.c2d(control.ss(control.tf([1.0], [2.0, 3.0, 0.0])), 1 / FS, "zoh")
    s = control.tf("s")
    C = control.c2d(control.ss(40.0 * (s / 5 + 1) / (s / 60 + 1) * (1 + 2 / s)), 1 / FS, "tustin")
    return ClosedLoop(G, C)


def mimo_plant(coupling=0.3):
    s = control.tf("s")
    g1 = control.c2d(control.ss(control.tf([1.0], [2.0, 3.0, 0.0])), 1 / FS, "zoh")
    g2 = control.c2d(control.ss(control.tf([1.0], [1.5, 2.0, 0.0])), 1 / FS, "zoh")
    G = control.append(g1, g2)
    coupled = control.ss(
        G.A, G.B @ np.array([[1.0, coupling], [0.7 * coupling, 1.0]]), G.C, G.D, 1 / FS
    )
    Cs = control.c2d(control.ss(40.0 * (s / 5 + 1) / (s / 60 + 1) * (1 + 2 / s)), 1 / FS, "tustin")
    return ClosedLoop(coupled, control.append(Cs, Cs))


def test_model_free_gradient_equals_the_transpose_siso():
    plant = siso_plant()
    n = 300
    r = milc.reference.point_to_point(0.01, 0.1, 0.05, n, FS, names=["q"])
    f = 0.05 * np.sin(np.arange(n) / 13.0)[:, None] + 0.02
    trial = plant.run(r, f)
    J0 = plant.process_sensitivity(n)
    g = milc.model_free_gradient(plant, r, f, trial.e, We=3.0, amplitude=0.1)
    want = J0.apply_transpose(3.0 * trial.e)
    assert np.max(np.abs(g - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))


def test_model_free_gradient_equals_the_transpose_mimo_and_counts_trials():
    plant = mimo_plant()
    n = 200
    t = np.arange(n) / FS
    pos = np.stack([0.01 * np.sin(20 * t), 0.005 * (1 - np.cos(15 * t))], axis=1)
    r = Reference.from_samples(pos, FS)
    f = np.zeros((n, 2))
    trial = plant.run(r, f)
    J0 = plant.process_sensitivity(n)

    runs = []

    class Counting:
        fs, ny, nu = plant.fs, plant.ny, plant.nu

        def run(self, reference, ff):
            runs.append(1)
            return plant.run(reference, ff)

    We = np.array([1.0, 4.0])
    g = milc.model_free_gradient(Counting(), r, f, trial.e, We)
    want = J0.apply_transpose(We * trial.e)
    assert np.max(np.abs(g - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))
    assert len(runs) == 4  # ny·nu experiments for a full J
    # a decoupled plant: its diagonal pattern shares one experiment
    plant_d = mimo_plant(coupling=0.0)
    trial_d = plant_d.run(r, f)
    runs.clear()
    Counting.run = lambda self, reference, ff: runs.append(1) or plant_d.run(reference, ff)
    gd = milc.model_free_gradient(Counting(), r, f, trial_d.e, We, pattern=np.eye(2, dtype=bool))
    assert len(runs) == 1
    want_d = plant_d.process_sensitivity(n).apply_transpose(We * trial_d.e)
    assert np.max(np.abs(gd - want_d)) <= 1e-12 * max(1.0, np.max(np.abs(want_d)))
    with pytest.raises(ValueError, match="^pattern"):
        milc.model_free_gradient(plant, r, f, trial.e, pattern=np.ones((2, 3), dtype=bool))
    with pytest.raises(TypeError, match="^pattern"):
        milc.model_free_gradient(plant, r, f, trial.e, pattern=np.ones((2, 2)))
    with pytest.raises(ValueError, match="^e"):
        milc.model_free_gradient(plant, r, f, trial.e[:, :1])
    with pytest.raises(TypeError, match="^reference"):
        milc.model_free_gradient(plant, pos, f, trial.e)
    with pytest.raises(ValueError, match="^amplitude"):
        milc.model_free_gradient(plant, r, f, trial.e, amplitude=0.0)


# -- robust convergence from a measured FRF ---------------------------------------------------


def siso_frf(sigma_rel=0.01):
    from milc.ident import FRF

    f = np.linspace(1.0, 450.0, 90)
    z = np.exp(-2j * np.pi * f / FS)
    H = (0.1 * z / (1 - 0.9 * z))[None, None]
    return FRF(f, H, np.ones(H.shape), sigma_rel * np.abs(H), FS, f[1] - f[0]), z


def test_robust_convergence_of_filter_ilc_is_the_dense_per_line_formula():
    frf, z = siso_frf()
    Q = milc.design_lowpass(100.0, FS)
    L = milc.design_pd(0.5, 0.0, FS, lead=1)
    out = milc.robust_convergence(frf, milc.FilterILC(Q, L), k=2.0)
    b, a = sig.butter(2, 100.0, fs=FS)
    _, hq = sig.freqz(b, a, frf.freqs, fs=FS)
    q = np.abs(hq) ** 2
    lw = 0.5 / z  # the lead: e^{+jω}
    H = frf.H[0, 0]
    np.testing.assert_allclose(out.nominal, np.abs(q * (1 - lw * H)), atol=1e-12)
    np.testing.assert_allclose(
        out.upper, out.nominal + np.abs(q * lw) * 2.0 * frf.sigma[0, 0], atol=1e-12
    )
    assert out.converges and out.max_upper < 1
    # a gain too large diverges at low frequencies: verdicts say so line by line
    bad = milc.robust_convergence(frf, milc.FilterILC(None, milc.design_pd(25.0, 0.0, FS)))
    assert not bad.converges and "violated" in set(bad.verdict)
    # a wide band turns marginal lines into "uncertain"
    wide, _ = siso_frf(sigma_rel=0.5)
    mid = milc.robust_convergence(wide, milc.FilterILC(Q, L))
    assert "uncertain" in set(mid.verdict)


def test_robust_convergence_of_norm_optimal_ilc_matches_the_lifted_law_for_long_trials():
    frf, z = siso_frf(sigma_rel=0.0)
    n = 400
    J = milc.BlockToeplitz(0.1 * 0.9 ** np.arange(0, 200) * (np.arange(200) >= 0), n, start=1)
    ilc = milc.NormOptimalILC(J, We=1.0, Wf=1e-3, Wdf=1e-2)
    out = milc.robust_convergence(frf, ilc)
    Hm = 0.1 * z / (1 - 0.9 * z)
    M = np.abs(Hm) ** 2 + 1e-3 + 1e-2
    T = (np.abs(Hm) ** 2 + 1e-2) / M - np.conj(Hm) * Hm / M  # J0 = J: T = WΔf / M
    np.testing.assert_allclose(out.nominal, np.abs(T), rtol=1e-6)
    assert out.converges
    with pytest.raises(ValueError, match="^We"):
        milc.robust_convergence(frf, milc.NormOptimalILC(J, We=np.ones((n, 1))))
    with pytest.raises(TypeError, match="^learner"):
        milc.robust_convergence(frf, milc.GradientILC(J))
    with pytest.raises(TypeError, match="^frf"):
        milc.robust_convergence(frf.H, ilc)
