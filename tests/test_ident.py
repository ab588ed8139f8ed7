"""milc.ident: multisine design, FRF estimation, impulse response and J from an FRF."""

from __future__ import annotations

import control
import numpy as np
import pytest

import dense as ref
import milc
from milc import ident

FS = 1000.0


def system_2x2():
    """A coupled, stable 2×2 discrete-time system (python-control)."""
    dt = 1 / FS
    g = [
        [
            control.c2d(control.tf([400.0], [1, 28, 400]), dt),
            control.c2d(control.tf([60.0], [1, 40, 900]), dt),
        ],
        [
            control.c2d(control.tf([-30.0], [1, 30, 600]), dt),
            control.c2d(control.tf([900.0], [1, 42, 900]), dt),
        ],
    ]
    num = [[g[i][j].num_list[0][0] for j in range(2)] for i in range(2)]
    den = [[g[i][j].den_list[0][0] for j in range(2)] for i in range(2)]
    return control.tf(num, den, dt)


class LinearPlant:
    """y = T r + J0 f + seeded white noise: the stand-in of a machine for the estimator
    (``tracking`` T, a system from r to y, or None for T = 0)."""

    def __init__(self, sys, noise=0.0, seed=0, tracking=None):
        self.sys, self.noise, self.fs, self.tracking = sys, noise, FS, tracking
        self.ny, self.nu = sys.noutputs, sys.ninputs
        self.rng = np.random.default_rng(seed)

    def run(self, reference, f):
        assert isinstance(reference, milc.reference.Reference)  # the one plant protocol
        n = f.shape[0]
        J = milc.BlockToeplitz.from_lti(self.sys, n)
        y = J.apply(f) + self.noise * self.rng.standard_normal((n, self.sys.noutputs))
        if self.tracking is not None:
            y += milc.BlockToeplitz.from_lti(self.tracking, n).apply(reference.pos)

        class R:
            pass

        r = R()
        r.y, r.f = y, f
        return r


def true_frf(sys, freqs):
    resp = control.frequency_response(sys, 2 * np.pi * freqs)
    return np.asarray(resp.complex).reshape(sys.noutputs, sys.ninputs, -1)


@pytest.mark.parametrize("design", ["orthogonal", "one_at_a_time", "zippered"])
def test_noise_free_multisine_recovers_the_frf(design):
    sys = system_2x2()
    ms = ident.multisine(
        FS, 500, 2.0, 400.0, nu=2, periods=3, transient_periods=4, design=design, seed=1
    )
    data = ident.run_experiment(LinearPlant(sys), ms)
    frf = ident.estimate_frf(data)
    H0 = true_frf(sys, frf.freqs)
    if design == "zippered":
        # interpolated between each input's own lines: accurate where the FRF is smooth
        err = np.abs(frf.H - H0) / np.abs(H0).max()
        assert np.median(err) < 1e-2
    else:
        np.testing.assert_allclose(frf.H, H0, atol=1e-9 * np.abs(H0).max())
        assert np.all(frf.coherence > 1 - 1e-9)


@pytest.mark.parametrize(
    ("design", "realisations"), [("orthogonal", 1), ("one_at_a_time", 3), ("orthogonal", 2)]
)
def test_multisine_estimate_is_its_definition(design, realisations):
    """The core's period and realisation averages against NumPy's rfft, var and pinv per
    line (tests/dense.py), on noisy data: H, σ and the coherence to 1e-10."""
    sys = system_2x2()
    ms = ident.multisine(FS, 200, 5.0, 400.0, nu=2, periods=4, transient_periods=1,
                         design=design, realisations=realisations, seed=2)  # fmt: skip
    data = ident.run_experiment(LinearPlant(sys, noise=1e-2, seed=3), ms)
    frf = ident.estimate_frf(data)
    H, sig, coh = ref.multisine_frf(data.f, data.y, ms)
    np.testing.assert_allclose(frf.H, H, rtol=1e-10, atol=1e-13 * np.abs(H).max())
    np.testing.assert_allclose(frf.sigma, sig, rtol=1e-9, atol=1e-13 * np.abs(H).max())
    np.testing.assert_allclose(frf.coherence, coh, rtol=1e-9, atol=1e-12)


def test_an_excitation_that_leaves_an_input_unexcited_is_named_at_its_line():
    import dataclasses

    sys = system_2x2()
    ms = ident.multisine(FS, 200, 5.0, 400.0, nu=2, periods=3, design="orthogonal", seed=2)
    data = ident.run_experiment(LinearPlant(sys), ms)
    f = data.f.copy()
    f[:, :, 1] = f[:, :, 0]  # both inputs driven alike: dependent at every line
    bad = dataclasses.replace(data, f=f)
    with pytest.raises(ValueError, match=r"^data\.f: the excitation of inputs \[0, 1\] is zero "
                       r"or dependent at 5 Hz \(realisation 0\)"):  # fmt: skip
        ident.estimate_frf(bad)
    # experiments or inputs other than the design's
    for f in (np.concatenate([data.f, data.f]), data.f[:1], data.f[..., :1]):
        y = np.concatenate([data.y, data.y])[: f.shape[0]]
        with pytest.raises(ValueError, match=r"^data\.f: expected 2 experiments of 2 inputs"):
            ident.estimate_frf(dataclasses.replace(data, f=f, y=y))


def test_noisy_frf_matches_python_control_within_the_noise_bound():
    sys = system_2x2()
    ms = ident.multisine(FS, 1000, 1.0, 450.0, nu=2, periods=8, design="orthogonal", seed=3)
    data = ident.run_experiment(LinearPlant(sys, noise=2e-3, seed=5), ms)
    frf = ident.estimate_frf(data)
    H0 = true_frf(sys, frf.freqs)
    z = np.abs(frf.H - H0) / frf.sigma
    # |complex Gaussian| / σ exceeds 4 with probability e^-16: none of ~1800 lines should
    assert np.max(z) < 4.5, np.max(z)
    assert 0.3 < np.median(z) < 2.0  # the noise estimate is neither too small nor too large
    coh = frf.coherence
    assert coh.min() >= 0 and coh.max() <= 1


def test_welch_h1_matches_python_control_for_random_excitation():
    sys = system_2x2()
    n = 200_000
    rng = np.random.default_rng(2)
    f = rng.standard_normal((n, 2))
    still = milc.reference.Reference.constant([0.0, 0.0], f.shape[0], FS)
    res = LinearPlant(sys, noise=1e-3, seed=7).run(still, f)
    frf = ident.frf_welch(f, res.y, FS, nperseg=2048)
    band = (frf.freqs > 1) & (frf.freqs < 400)
    H0 = true_frf(sys, frf.freqs[band])
    err = np.abs(frf.H[:, :, band] - H0)
    # within the H1 random-error bound (4σ) plus the Hann window's leakage bias
    bound = 4 * frf.sigma[:, :, band] + 0.02 * np.abs(H0).max()
    assert np.mean(err <= bound) > 0.99
    low = (frf.freqs > 1) & (frf.freqs < 40)  # where the response is well above the noise
    assert frf.coherence[:, :, low].min() > 0.95


@pytest.mark.parametrize(
    ("nperseg", "window", "noverlap"),
    [(256, "hann", None), (200, ("tukey", 0.25), 150), (64, "boxcar", 0), (129, "hamming", 7)],
)
def test_welch_h1_is_the_cross_spectra_of_scipys_csd(nperseg, window, noverlap):
    """The core's Welch H1 against SciPy's csd per pair (2 inputs, 3 outputs), on the same
    grid to 1e-10: H, coherence and σ; a line where one input carries no power is
    undetermined in both."""
    rng = np.random.default_rng(5)
    n = 3000
    f = rng.standard_normal((n, 2))
    y = np.column_stack([np.convolve(f[:, 0], [0.5, 0.3], "full")[:n] - f[:, 1],
                         0.2 * f[:, 1], rng.standard_normal(n) + f[:, 0]])  # fmt: skip
    frf = ident.frf_welch(f, y, FS, nperseg=nperseg, window=window, noverlap=noverlap)
    freqs, H, coh, sig = ref.welch_h1(f, y, FS, nperseg, window, noverlap)
    np.testing.assert_allclose(frf.freqs, freqs, rtol=1e-14)
    np.testing.assert_allclose(frf.H, H, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(frf.coherence, coh, rtol=1e-10, atol=1e-12)
    # σ ∝ √(1 − γ²): where an output is H times the input exactly (γ² = 1 to rounding) it is
    # rounding's square root in both
    np.testing.assert_allclose(frf.sigma, sig, rtol=1e-8, atol=1e-6 * np.abs(H).max())
    # one input a pure tone on a line: the other lines' S_ff is singular
    tone = np.column_stack([f[:, 0], np.cos(2 * np.pi * 8 * np.arange(n) / 64)])
    frf = ident.frf_welch(tone, y, FS, nperseg=64, window="boxcar", noverlap=0)
    _, H, _, sig = ref.welch_h1(tone, y, FS, 64, "boxcar", 0)
    assert np.array_equal(np.isinf(frf.sigma), np.isinf(sig)) and np.isinf(sig).any()
    np.testing.assert_allclose(frf.H, H, rtol=1e-9, atol=1e-12)


def test_impulse_response_of_exact_frf_and_from_frf_operator():
    sys = system_2x2()
    m = 2000
    freqs = np.arange(m // 2 + 1) * FS / m
    H = true_frf(sys, freqs)
    markov, start = ident.impulse_response(freqs, H, FS, f_max=FS / 2 * 0.999, taper=0.0)
    h_true = milc.markov_parameters(sys, 400)
    np.testing.assert_allclose(
        markov[:, :, -start : -start + 400], h_true, atol=1e-6 * np.abs(h_true).max()
    )
    # band-limited (default fs/4, tapered): the in-band response of J matches the true one
    n = 1500
    J = milc.BlockToeplitz.from_frf(freqs, H, n, FS)
    J0 = milc.BlockToeplitz.from_lti(sys, n)
    t = np.arange(n) / FS
    u = np.zeros((n, 2))
    u[:, 0] = np.sin(2 * np.pi * 20 * t) * np.hanning(n)
    u[:, 1] = np.sin(2 * np.pi * 55 * t + 1) * np.hanning(n)
    y, y0 = J.apply(u), J0.apply(u)
    assert np.max(np.abs(y - y0)) < 2e-3 * np.max(np.abs(y0))
    assert J.start < 0  # non-causal lags are kept
    Jd = milc.BlockToeplitz.from_frf(freqs, H, n, FS, block_diagonal=True)
    assert Jd.nonzero_blocks == 2


def test_time_limitedness_warning():
    # a lightly damped pole on a coarse grid: the response has not decayed in the window
    sys = control.c2d(control.tf([1.0], [1, 0.5, 2e4]), 1 / FS)
    m = 200
    freqs = np.arange(m // 2 + 1) * FS / m
    H = true_frf(sys, freqs)
    with pytest.warns(ident.TimeLimitWarning, match="not decayed"):
        ident.impulse_response(freqs, H, FS)


def test_a_moving_reference_is_removed_by_the_baseline_run():
    # y = T r + J0 f with r a ramp: its response is not periodic and swamps the lines unless
    # a run without excitation is subtracted (baseline=None does so for a moving reference)
    sys = system_2x2()
    ms = ident.multisine(FS, 500, 2.0, 400.0, nu=2, periods=3, transient_periods=4, seed=1)
    tracking = control.tf(
        [[[0.5], [0.0]], [[0.0], [0.5]]], [[[1, -0.5], [1]], [[1], [1, -0.5]]], 1 / FS
    )
    ref = ident.scan(ms.n, FS, [0.3, -0.2], [0.0, 1.0])
    assert isinstance(ref, milc.reference.Reference) and ref.pos.shape == (ms.n, 2)
    pos = ref.pos
    np.testing.assert_allclose(pos[ms.n // 2 - 1 : ms.n // 2 + 1].mean(axis=0), [0.0, 1.0])
    np.testing.assert_allclose(np.diff(pos, axis=0), np.tile([0.3, -0.2], (ms.n - 1, 1)) / FS)
    np.testing.assert_allclose(ref.vel[:-1], np.tile([0.3, -0.2], (ms.n - 1, 1)))
    plant = LinearPlant(sys, tracking=tracking)
    H0 = true_frf(sys, ms.freqs)
    data = ident.run_experiment(plant, ms, ref)
    assert data.baseline is not None and data.baseline.shape == data.y.shape
    frf = ident.estimate_frf(data)
    np.testing.assert_allclose(frf.H, H0, atol=1e-9 * np.abs(H0).max())
    raw = ident.estimate_frf(ident.run_experiment(plant, ms, ref, baseline=False))
    assert np.max(np.abs(raw.H - H0) / np.abs(H0)) > 0.5
    # a constant reference needs no baseline: none is run
    held = ident.run_experiment(plant, ms, np.tile([0.2, 0.1], (ms.n, 1)))
    assert held.baseline is None
    # sampled positions work too (through Reference.from_samples): the same FRF
    sampled = ident.estimate_frf(ident.run_experiment(plant, ms, pos))
    np.testing.assert_allclose(sampled.H, H0, atol=1e-8 * np.abs(H0).max())
    bad = pos.copy()
    bad[5, 1] = np.inf
    with pytest.raises(ValueError, match="reference is not finite at channel 1, sample 5"):
        ident.run_experiment(plant, ms, bad)
    with pytest.raises(ValueError, match="velocity and center"):
        ident.scan(10, FS, [1.0, 2.0], [0.0])
    with pytest.raises(ValueError, match="fs"):
        ident.scan(10, -1.0, [1.0], [0.0])
    with pytest.raises(ValueError, match="velocity is not finite"):
        ident.scan(10, FS, [np.nan], [0.0])


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="f_max: .* Nyquist"):
        ident.multisine(FS, 100, 1.0, 600.0)
    with pytest.raises(ValueError, match="design"):
        ident.multisine(FS, 100, 10.0, 100.0, design="random")
    with pytest.raises(ValueError, match="f_min, f_max: no line"):
        ident.multisine(FS, 10, 1.0, 2.0)
    ms = ident.multisine(FS, 100, 10.0, 100.0, periods=1)
    data = ident.run_experiment(LinearPlant(control.tf([1.0], [1, -0.5], 1 / FS)), ms)
    with pytest.raises(ValueError, match="periods: at least 2"):
        ident.estimate_frf(data)
    freqs = np.arange(51) * 10.0
    H = np.ones((1, 1, 51), dtype=complex)
    with pytest.raises(ValueError, match="f_max"):
        ident.impulse_response(freqs, H, FS, f_max=600.0)
    with pytest.raises(ValueError, match="freqs: expected shape"):
        ident.impulse_response(freqs[:-1], H, FS)
    with pytest.raises(ValueError, match="freqs: the grid is not uniform"):
        ident.impulse_response(
            np.r_[0.0, np.sort(np.random.default_rng(0).uniform(1, 500, 50))], H, FS
        )
    with pytest.raises(ValueError, match="above fs/2"):
        ident.impulse_response(np.arange(51) * 20.0, H, FS)
    Hn = H.copy()
    Hn[0, 0, 3] = np.nan
    with pytest.raises(ValueError, match=r"H is not finite at \[0, 0, 3\]"):
        ident.impulse_response(freqs, Hn, FS)
    with pytest.raises(ValueError, match="f, y"):
        ident.frf_welch(np.ones((100, 1)), np.ones((90, 1)), FS)


def test_plots_render(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    sys = system_2x2()
    ms = ident.multisine(FS, 1000, 1.0, 400.0, nu=2, periods=3, transient_periods=2, seed=1)
    frf = ident.estimate_frf(ident.run_experiment(LinearPlant(sys, noise=1e-5), ms))
    fig = ident.plot_frf(frf, path=str(tmp_path / "frf.png"))
    markov, start = ident.impulse_response(frf.freqs_full, frf.on_grid(), FS)
    fig2 = ident.plot_impulse(markov, start, FS, path=str(tmp_path / "imp.png"))
    assert (tmp_path / "frf.png").stat().st_size > 1000
    assert (tmp_path / "imp.png").stat().st_size > 1000
    import matplotlib.pyplot as plt

    plt.close(fig)
    plt.close(fig2)


def test_estimate_frf_from_logged_arrays_and_a_described_design():
    sys = system_2x2()
    ms = ident.multisine(FS, 500, 2.0, 400.0, nu=2, periods=3, realisations=2, seed=4)
    data = ident.run_experiment(LinearPlant(sys, noise=1e-4, seed=1), ms)
    want = ident.estimate_frf(data)
    # what a log keeps: f, y, the sample rate and the design's description
    described = ident.Multisine.describe(FS, 500, ms.lines, nu=2, periods=3, realisations=2)
    logged = ident.ExperimentData(f=np.array(data.f), y=np.array(data.y), fs=FS, design=described)
    got = ident.estimate_frf(logged)
    np.testing.assert_allclose(got.H, want.H, rtol=1e-12)
    np.testing.assert_allclose(got.sigma, want.sigma, rtol=1e-9)
    # and a design persisted as plain data
    import json

    again = ident.Multisine.from_dict(json.loads(json.dumps(ms.to_dict())))
    np.testing.assert_array_equal(again.signal(3), ms.signal(3))
    with pytest.raises(ValueError, match="lines"):
        ident.Multisine.describe(FS, 500, [0, 3], nu=2, periods=3)
