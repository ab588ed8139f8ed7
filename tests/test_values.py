"""Every value checked where it enters: no NaN passed off as an answer, zero excitation is an
error, integers out of range are ValueError, non-integers and complex values TypeError, and
public arrays cannot be made writeable (not even through their ``base``)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import milc
from milc import ident
from milc import reference as R
from milc import wirebonder as wb

# -- silently wrong --------------------------------------------------------------------


def test_spectral_radius_that_is_not_finite_is_an_error():
    plant = wb.WireBonder(fidelity="realistic")
    with pytest.raises(ValueError, match=r"position: the loop linearised at .* is not finite"):
        plant.spectral_radius([0.0, 0.0, 1e300])
    with pytest.raises(ValueError, match="position is not finite at channel 1"):
        plant.spectral_radius([0.0, np.inf, 0.0])
    with pytest.raises(ValueError, match="is not finite"):
        plant.process_sensitivity(10, [0.0, 0.0, 1e300])
    assert 0 < plant.spectral_radius() < 1


def test_zero_excitation_is_an_error():
    with pytest.raises(ValueError, match="amplitude: input 0 has amplitude 0 at 10 Hz"):
        ident.multisine(1000.0, 200, 10.0, 200.0, amplitude=0.0)
    with pytest.raises(ValueError, match="input 1 has amplitude 0"):
        ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, amplitude=[1.0, 0.0])
    # a logged experiment whose excitation is zero: no FRF of 0 with σ = 0
    ms = ident.multisine(1000.0, 100, 10.0, 100.0, periods=2)
    f = np.stack([ms.signal(e) for e in range(ms.n_experiments)])
    data = ident.ExperimentData(f=np.zeros_like(f), y=f.copy(), fs=1000.0, design=ms)
    with pytest.raises(ValueError, match=r"data.f: the excitation of inputs \[0\] is zero"):
        ident.estimate_frf(data)
    est = ident.estimate_frf(ident.ExperimentData(f=f, y=2 * f, fs=1000.0, design=ms))
    np.testing.assert_allclose(est.H, 2.0, rtol=1e-9)
    with pytest.raises(ValueError, match="f: the excitation's cross spectrum is singular"):
        ident.frf_welch(np.zeros((256, 1)), np.ones((256, 1)), 1000.0, nperseg=64)


def test_zippered_design_needs_a_line_per_input():
    with pytest.raises(ValueError, match="needs at least nu = 3 lines, got 1"):
        ident.multisine(1000.0, 200, 10.0, 12.0, nu=3, design="zippered")
    with pytest.raises(ValueError, match="needs at least nu = 3 lines, got 2"):
        ident.Multisine.describe(1000.0, 200, [3, 4], nu=3, periods=2, design="zippered")
    ms = ident.multisine(1000.0, 200, 10.0, 20.0, nu=3, design="zippered")
    assert ms.excited.sum(axis=1).min() >= 1


def test_reference_overflow_is_an_error():
    # the move's polynomial itself overflows
    with pytest.raises(ValueError, match="reference: a move of distance .* is not finite"):
        R.point_to_point([1e308], 0.05, 0.0, 1000, 1e4)
    # finite moves whose derivatives overflow on the grid (d / T^4)
    r = R.point_to_point([1e300], 1e-3, 0.0, 2000, 1e6)
    with pytest.raises(ValueError, match=r"reference: the (vel|acc|jerk|snap) of channel 0"):
        _ = r.snap
    with pytest.raises(ValueError, match="is not finite"):
        r.at([1e-4])
    with pytest.raises(ValueError, match="is not finite"):
        R.point_to_point([1e300], 0.01, 0.0, 1000, 1e4).scaled(1e300)


# -- wrong exception type ---------------------------------------------------------------


def test_integers_out_of_range_are_value_errors_and_non_integers_type_errors():
    J = milc.BlockToeplitz(np.ones(5), 10)
    with pytest.raises(ValueError, match="start: expected an integer in"):
        milc.BlockToeplitz(np.ones(5), 10, 2**63)
    with pytest.raises(ValueError, match="maxiter: expected an integer in"):
        milc.NormOptimalILC(J, 1.0, 1e-3, maxiter=2**70)
    x = np.random.default_rng(0).normal(size=(64, 1))
    with pytest.raises(ValueError, match="nperseg: expected an integer >= 2, got 1"):
        ident.frf_welch(x, x, 1000.0, nperseg=1)
    with pytest.raises(ValueError, match="noverlap: expected an integer in"):
        ident.frf_welch(x, x, 1000.0, nperseg=16, noverlap=16)
    with pytest.raises(ValueError, match="fs: expected a positive"):
        ident.frf_welch(x, x, -1.0, nperseg=16)
    ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2)
    with pytest.raises(TypeError, match="experiment: expected an integer, got float 0.5"):
        ms.period(0.5)
    with pytest.raises(ValueError, match=r"experiment: expected an integer in \[0, 1\]"):
        ms.signal(2)
    with pytest.raises(TypeError, match="transient_periods: expected an integer"):
        ident.Multisine.describe(1000.0, 200, [3, 4], nu=1, periods=2, transient_periods=1.5)
    with pytest.raises(ValueError, match="seed: expected an integer >= 0"):
        ident.multisine(1000.0, 200, 10.0, 200.0, seed=-1)
    z = np.zeros((2, 4, 1))
    history = milc.TrialHistory(np.zeros((3, 2)), ("a", "b"), z, z, z, z[:, 0], z[:, 0], ())
    assert history.named_theta(-3).names == ("a", "b")
    with pytest.raises(ValueError, match=r"j: expected an integer in \[-3, 2\], got 3"):
        history.named_theta(3)
    with pytest.raises(TypeError, match="j: expected an integer"):
        history.named_theta(1.0)


# -- silent truncation or mutation -------------------------------------------------------


def test_complex_values_are_type_errors():
    ref = R.point_to_point([1e-3, 2e-3], 0.01, 0.0, 200, 1e4)
    bb = milc.BasisBuilder(ref)
    with pytest.raises(TypeError, match="expected real values, got complex"):
        bb.add("c", x=np.ones(200) * (1 + 1j))
    with pytest.raises(TypeError, match="expected real values, got complex"):
        bb.add("c", x=lambda r: r.acc[:, 0] * 1j)
    with pytest.raises(TypeError, match=r"constants\['k'\]: expected a real array, got complex"):
        milc.BasisBuilder(ref, constants={"k": np.complex128(1 + 1j)})
    with pytest.raises(TypeError, match="constants"):
        milc.BasisSpec(("x",), (("c", (("x", "k*acc_x"),)),), constants=(("k", 2j),))
    with pytest.raises(TypeError, match="amplitude: expected a real array, got complex"):
        ident.multisine(1000.0, 200, 10.0, 200.0, amplitude=1 + 1j)


def test_non_integer_counts_are_not_truncated():
    freqs = np.linspace(0.0, 500.0, 101)
    H = np.ones((1, 1, 101), dtype=complex)
    with pytest.raises(TypeError, match="n_noncausal: expected an integer, got float 1.7"):
        milc.BlockToeplitz.from_frf(freqs, H, 50, 1000.0, n_noncausal=1.7)
    with pytest.raises(TypeError, match="n_noncausal"):
        ident.impulse_response(freqs, H, 1000.0, n_noncausal=2.0)
    J = milc.BlockToeplitz.from_frf(freqs, H, 50, 1000.0, n_noncausal=2)
    assert J.start == -2


def _cannot_write(a: np.ndarray) -> None:
    """Neither ``a`` nor any array it is a view of can be made writeable."""
    assert not a.flags.writeable
    b = a
    while b is not None:
        if isinstance(b, np.ndarray):
            with pytest.raises(ValueError, match="WRITEABLE"):
                b.flags.writeable = True
        b = getattr(b, "base", None)


def test_public_arrays_cannot_be_made_writeable():
    J = milc.BlockToeplitz(np.arange(1.0, 6.0), 10)
    _cannot_write(J.markov)
    assert np.array_equal(pickle.loads(pickle.dumps(J)).markov, J.markov)
    ref = R.point_to_point([1e-3, 2e-3], 0.01, 0.0, 200, 1e4)
    for a in (ref.pos, ref.vel, ref.stacked()):
        _cannot_write(a)
    basis = milc.BasisBuilder(ref).add("ax", x="acc_x").add("ay", y="acc_y").build()
    _cannot_write(basis.columns)
    ilc = milc.BasisILC(J, np.ones((10, 1)), [1e-3])
    _cannot_write(ilc.We)
    _cannot_write(ilc.Wf)
    theta = milc.Theta([1.0, 2.0], ["a", "b"])
    _cannot_write(theta.values)
    ms = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2)
    for a in (ms.lines, ms.amplitude, ms.phase, ms.mix, ms.excited):
        _cannot_write(a)
    assert ident.Multisine.from_dict(ms.to_dict()).lines.tolist() == ms.lines.tolist()
