"""Filter-based ILC over a finite trial: every Q milc designs is non-expansive, the verdict of
``robust_convergence`` judges the lifted law that runs, and the guide's laws do not grow over
2000 trials. Dense references are built from SciPy impulse responses and ``tests/dense.py``."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

import dense as ref
import milc
from milc.plants import ClosedLoop

FS = 1000.0


def lifted(apply, n, c=1):
    """The dense lifted matrix (channel-major) of a linear map on signals (n, c)."""
    out = np.empty((n * c, n * c))
    for k in range(n * c):
        v = np.zeros(n * c)
        v[k] = 1.0
        out[:, k] = ref.lift(apply(ref.unlift(v, c)))
    return out


def causal_toeplitz(b, a, n):
    """The lower-triangular Toeplitz section of the causal filter b/a (IV.1), from its impulse
    response."""
    h = sig.lfilter(b, a, np.eye(1, n, 0)[0])
    return ref.toeplitz_dense(h[None, None, :], n, 0)


def power_norm(apply, x0, steps=400):
    """A lower bound on ||Q||₂ by power iteration on QᵀQ = Q² (Q symmetric), from x0."""
    x = x0 / np.linalg.norm(x0)
    s = 0.0
    for _ in range(steps):
        y = apply(x)
        s = max(s, float(np.linalg.norm(y)))
        x = apply(y)
        nx = np.linalg.norm(x)
        if nx == 0:
            break
        x = x / nx
    return s


# -- every designed Q is non-expansive over a finite trial ------------------------------------


@pytest.mark.parametrize("order", [1, 2, 4, 8])
@pytest.mark.parametrize("cutoff", [0.05, 3.0, 60.0, 200.0, 499.0])
def test_designed_lowpass_is_non_expansive_over_any_trial(order, cutoff):
    for zero_phase in (True, False):
        Q = milc.design_lowpass(cutoff, FS, order, zero_phase=zero_phase)
        for n in (1, 2, 7, 60):
            norm = np.linalg.norm(lifted(Q.apply, n), 2)
            assert norm <= 1 + 1e-12, (order, cutoff, zero_phase, n, norm)
        # a long trial: power iteration from signals concentrated at either end
        n = 1500
        for where in (0, n - 1):
            x0 = np.zeros((n, 1))
            x0[where] = 1.0
            if zero_phase:
                s = power_norm(Q.apply, x0, steps=60)
            else:  # Q is not symmetric: QᵀQ via the time reversal (PQP = Qᵀ, Toeplitz)
                s = power_norm(lambda v, Q=Q: Q.apply(Q.apply(v)[::-1])[::-1], x0, steps=60)
                s = np.sqrt(s)
            assert s <= 1 + 1e-12, (order, cutoff, zero_phase, where, s)


def test_zero_phase_lowpass_is_the_forward_backward_filter_with_zero_conditions():
    """Lifted Q = TᵀT, T the causal Butterworth's lower-triangular Toeplitz section."""
    n = 80
    b, a = sig.butter(3, 70.0, fs=FS)
    T = causal_toeplitz(b, a, n)
    Q = milc.design_lowpass(70.0, FS, 3)
    Qd = lifted(Q.apply, n)
    np.testing.assert_allclose(Qd, T.T @ T, atol=1e-13)
    assert np.linalg.norm(Qd, 2) <= 1.0
    # per channel, any channel count, and the frequency response stays |B|²
    x = np.random.default_rng(3).standard_normal((n, 3))
    np.testing.assert_allclose(Q.apply(x), ref.unlift(np.kron(np.eye(3), T.T @ T) @ ref.lift(x), 3))
    _, h = sig.freqz(b, a, [10.0, 70.0, 300.0], fs=FS)
    np.testing.assert_allclose(Q.frequency_response([10.0, 70.0, 300.0], FS)[0], np.abs(h) ** 2)


def test_the_issue_reproducer_no_longer_amplifies():
    Q = milc.design_lowpass(60.0, FS)
    x = np.zeros((200, 1))
    x[-1] = 1.0
    norms = []
    for _ in range(300):
        x = Q.apply(x)
        norms.append(np.linalg.norm(x))
    assert all(np.diff(norms) <= 1e-15) and norms[-1] < 1.0


def test_a_user_zero_phase_filter_is_the_forward_backward_filter_too():
    b, a = [0.2, 0.3], [1.0, -0.5]
    F = milc.Filter(b, a, zero_phase=True)
    n = 40
    T = causal_toeplitz(b, a, n)
    np.testing.assert_allclose(lifted(F.apply, n), T.T @ T, atol=1e-13)
    # from second-order sections, one row per channel
    sos = np.stack([sig.butter(4, fc, fs=FS, output="sos") for fc in (30.0, 120.0)])
    G = milc.Filter.from_sos(sos, zero_phase=True)
    x = np.random.default_rng(4).standard_normal((n, 2))
    for ch, fc in enumerate((30.0, 120.0)):
        bb, aa = sig.butter(4, fc, fs=FS)
        Tc = causal_toeplitz(bb, aa, n)
        np.testing.assert_allclose(G.apply(x)[:, ch], Tc.T @ Tc @ x[:, ch], atol=1e-12)


# -- the guide's laws and a 60 Hz low-pass case over 2000 trials ------------------------------


def guide_case():
    fs, n = 1000.0, 300
    plant = ClosedLoop(sig.dlti([0.02], [1, -0.98], dt=1 / fs), sig.dlti([5.0], [1], dt=1 / fs))
    r = milc.reference.point_to_point(0.01, 0.1, 0.05, n, fs, names=["q"])
    return plant, r, plant.process_sensitivity(n)


def guide_frf(J, n, fs=FS, rel=0.01):
    """J's response on the 2n-point grid, DC included (its inverse FFT is J's Markov
    parameters exactly), with a σ of ``rel``·|H| per line."""
    freqs = np.fft.rfftfreq(2 * n, 1 / fs)
    H = np.fft.rfft(J.markov, 2 * n, axis=2)
    return milc.ident.FRF(freqs, H, np.ones(H.shape), rel * np.abs(H), fs, freqs[1])


def laws(J):
    Q50 = milc.design_lowpass(50.0, FS)
    return {
        "guide PD": milc.FilterILC(Q50, milc.design_pd(2.0, 0.0, FS, lead=1)),
        "guide inverse": milc.FilterILC(Q50, milc.design_inverse(J, alpha=1e-4)),
        "60 Hz PD": milc.FilterILC(
            milc.design_lowpass(60.0, FS), milc.design_pd(2.0, 0.0, FS, lead=1)
        ),
        "60 Hz PD, order 4": milc.FilterILC(
            milc.design_lowpass(60.0, FS, 4), milc.design_pd(1.5, 1e-3, FS, lead=1)
        ),
        "gradient": milc.GradientILC(J),
    }


@pytest.mark.parametrize("name", list(laws(guide_case()[2])))
def test_2000_trials_of_the_guide_laws_do_not_grow(name):
    plant, r, J = guide_case()
    n = J.n
    sr = plant.run(r, np.zeros((n, 1))).e
    f = 0.01 * np.sin(np.arange(n) / 7.0)[:, None]
    np.testing.assert_allclose(plant.run(r, f).e, sr - J.apply(f), atol=1e-12)  # LTI: e = Sr − J0 f
    learner = laws(J)[name]
    f = np.zeros((n, 1))
    errs, steps = [], []
    for _ in range(2000):
        e = sr - J.apply(f)
        errs.append(np.linalg.norm(e))
        g = learner.update(f, e)
        steps.append(np.linalg.norm(g - f))
        f = g
    errs_a, steps_a = np.array(errs), np.array(steps)
    # the trial-to-trial map is a contraction: every step is no longer than the one before
    assert np.all(steps_a[1:] <= steps_a[:-1] * (1 + 1e-9) + 1e-12 * steps_a[0]), name
    # no growth: the error settles (e∞ is not the transient minimum, but close to it)
    assert errs_a[-1] <= errs_a[1000] * (1 + 1e-9) + 1e-12 * errs_a[0], name
    assert errs_a[-1] <= 1.05 * np.min(errs_a) and np.max(errs_a) <= errs_a[0], name


# -- the verdict judges the lifted law over the trial -----------------------------------------


def pd_dense(kp, kd, lead, n):
    """L = z^lead (kp + kd·fs(1 − z⁻¹)) over the trial (IV.1): lags −lead, 1 − lead."""
    return ref.toeplitz_dense(np.array([kp + kd * FS, -kd * FS])[None, None], n, -lead)


def test_robust_convergence_reports_the_lifted_norm_of_the_law_that_runs():
    plant, r, J = guide_case()
    n = J.n
    frf = guide_frf(J, n)
    for cutoff in (50.0, 60.0):
        ilc = milc.FilterILC(milc.design_lowpass(cutoff, FS), milc.design_pd(2.0, 0.0, FS, lead=1))
        rob = milc.robust_convergence(frf, ilc, n=n)
        b, a = sig.butter(2, cutoff, fs=FS)
        Tq = causal_toeplitz(b, a, n)
        Qd, Ld = Tq.T @ Tq, pd_dense(2.0, 0.0, 1, n)
        want = np.linalg.norm(Qd @ (np.eye(n) - Ld @ J.to_dense()), 2)
        assert rob.n == n
        assert abs(rob.lifted - want) <= 1e-9 * want, (cutoff, rob.lifted, want)
        assert abs(ilc.lifted_norm(J) - want) <= 1e-9 * want
        band = 3.0 * np.max(np.sqrt(np.sum(frf.sigma**2, axis=(0, 1))))
        assert abs(rob.lifted_upper - (want + np.linalg.norm(Qd @ Ld, 2) * band)) <= 1e-9 * want
        assert rob.lifted_upper < 1 and rob.converges
        assert set(rob.verdict) == {"guaranteed"}


def test_a_law_whose_lines_converge_but_whose_trial_does_not_is_not_guaranteed():
    """PD with a derivative and a lead of the plant's delay: every line contracts (0.67), but
    over the trial the last sample of f reaches no error (an eigenvalue 1) and the map
    stretches the end of the trial by 1.55: f − f∞ grows in the next trial."""
    n = 64
    J = milc.BlockToeplitz(np.r_[0.0, 0.5 * 0.5 ** np.arange(40)], n)
    ilc = milc.FilterILC(None, milc.design_pd(1.0, 0.002, FS, lead=1))
    rob = milc.robust_convergence(guide_frf(J, n, rel=0.0), ilc, n=n)
    T = np.eye(n) - pd_dense(1.0, 0.002, 1, n) @ J.to_dense()
    want = np.linalg.norm(T, 2)
    assert abs(rob.lifted - want) <= 1e-9 * want and want > 1.5
    assert rob.max_upper < 0.7  # the lines pass ...
    assert not rob.converges and set(rob.verdict) == {"uncertain"}  # ... the trial does not
    _, _, Vt = np.linalg.svd(T)
    assert np.linalg.norm(T @ Vt[0]) > 1.5  # the growth is real


def test_robust_convergence_refuses_non_finite_frf_data():
    _, _, J = guide_case()
    frf = guide_frf(J, J.n)
    ilc = laws(J)["guide PD"]
    bad = milc.ident.FRF(
        frf.freqs,
        frf.H,
        frf.coherence,
        np.where(np.arange(frf.freqs.size) == 5, np.nan, frf.sigma),
        frf.fs,
        frf.df,
    )
    with pytest.raises(ValueError, match=r"^frf\.sigma"):
        milc.robust_convergence(bad, ilc)
    H = frf.H.copy()
    H[0, 0, 3] = np.inf
    with pytest.raises(ValueError, match=r"^frf\.H"):
        milc.robust_convergence(
            milc.ident.FRF(frf.freqs, H, frf.coherence, frf.sigma, frf.fs, frf.df), ilc
        )
    neg = milc.ident.FRF(frf.freqs, frf.H, frf.coherence, -frf.sigma, frf.fs, frf.df)
    with pytest.raises(ValueError, match=r"^frf\.sigma"):
        milc.robust_convergence(neg, ilc)


# -- the lifted norm is the core's, matrix-free, and equals the dense construction -------------


def dense_map(apply, n, c_in):
    """The dense lifted matrix of a linear map of signals (n, c_in), one unit vector at a
    time (the construction the core's matrix-free norm replaces)."""
    cols = []
    for k in range(n * c_in):
        v = np.zeros(n * c_in)
        v[k] = 1.0
        cols.append(ref.lift(apply(ref.unlift(v, c_in))))
    return np.stack(cols, axis=1)


def mimo_laws(n):
    """Filter ILC laws on a 2×2 loop: per-channel and shared filters, leads, zero-phase and
    causal Q, a non-causal MIMO L."""
    rng = np.random.default_rng(3)
    b, a = sig.butter(2, [40.0, 90.0], btype="bandpass", fs=FS)
    per_channel = milc.Filter(np.stack([b, 0.5 * b]), np.stack([a, a]))
    markov = 0.2 * rng.standard_normal((2, 2, 6))
    l_mimo = milc.BlockToeplitz(markov, n, -2)
    q_sos = milc.Filter.from_sos(sig.butter(4, 60.0, fs=FS, output="sos"), zero_phase=True)
    return {
        "zero-phase Q, PD L with lead": milc.FilterILC(
            milc.design_lowpass(80.0, FS), milc.design_pd(0.6, 1e-4, FS, lead=1)
        ),
        "per-channel causal Q, gain L": milc.FilterILC(per_channel, 0.4),
        "sos Q, MIMO non-causal L": milc.FilterILC(q_sos, l_mimo),
        "no Q, lead filter L": milc.FilterILC(None, milc.Filter([0.3, 0.2], lead=2)),
    }


@pytest.mark.parametrize("n", [7, 90])
def test_lifted_norm_matches_the_dense_construction(n):
    rng = np.random.default_rng(n)
    J0 = milc.BlockToeplitz(0.3 * rng.standard_normal((2, 2, 9)), n)
    for name, ilc in mimo_laws(n).items():
        Q, L = ilc.Q, ilc.L

        def q(x, Q=Q):
            return x if Q is None else Q.apply(x)

        D = dense_map(lambda d, L=L, q=q: q(d - L.apply(J0.apply(d))), n, 2)
        want = np.linalg.norm(D, 2)
        assert abs(ilc.lifted_norm(J0) - want) <= 1e-9 * want, (name, n)
        G = dense_map(lambda e, L=L, q=q: q(L.apply(e)), n, 2)
        gain = np.linalg.norm(G, 2)
        lifted, g = ilc._norms(J0)
        assert abs(lifted - want) <= 1e-9 * want and abs(g - gain) <= 1e-9 * gain, (name, n)


def test_gradient_step_bound_matches_the_dense_svd():
    rng = np.random.default_rng(1)
    n = 150  # n·nu = 450: beyond the former dense path
    J = milc.BlockToeplitz(0.5 ** np.arange(12)[None, None, :] * rng.standard_normal((3, 3, 1)), n)
    We, Wu = np.array([1.0, 4.0, 0.25]), np.array([2.0, 1.0, 0.5])
    g = milc.GradientILC(J, We=We, Wu=Wu)
    D = np.sqrt(np.repeat(We, n))[:, None] * J.to_dense() / np.sqrt(np.repeat(Wu, n))[None, :]
    want = np.linalg.norm(D, 2)
    assert abs(g.sigma_max - want) <= 1e-9 * want


@pytest.mark.parametrize("scale", [1e100, 1e200, 1e-170])
def test_gradient_step_bound_of_huge_and_tiny_models(scale):
    """σ̄ is measured at any scale (not taken for zero when its square leaves the float range);
    a step 1/σ̄² that is not a float is an error naming J, not a silent zero or infinity."""
    J = milc.BlockToeplitz(np.array([scale, scale]), 20)
    unit = milc.GradientILC(milc.BlockToeplitz(np.array([1.0, 1.0]), 20)).sigma_max
    if scale == 1e100:
        ilc = milc.GradientILC(J)
        assert abs(ilc.sigma_max / (unit * scale) - 1) < 1e-12
        return
    with pytest.raises(milc.InvalidArgumentError, match="leaves the float range") as exc:
        milc.GradientILC(J)
    assert exc.value.argument == "J"
    assert abs(milc.GradientILC(J, beta=1.0).sigma_max / (unit * scale) - 1) < 1e-12
