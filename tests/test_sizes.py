"""Every public entry point that takes a size or an integer, called with extreme integers:
a documented exception (ValueError, TypeError, MemoryError stating the bytes before
allocating) or a quick result, never a panic, an abort, a hang or an OverflowError."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from guard import outcome

import milc
from milc import ident, plants
from milc import reference as R
from milc import wirebonder as wb

EXTREME = [2**31, 2**40, 2**62, 2**63, 2**64, -1]

_SYS = scipy.signal.dlti([1.0], [1.0, -0.5], dt=1e-3)
_REF = R.Reference.ramp([0.0], [1.0], 50, 1000.0)
_REF3 = R.point_to_point(
    [1e-3, 1e-3, 0.0],
    0.01,
    0.005,
    200,
    10_000.0,
    initial=[0.0, 0.0, wb.WireBonder().equilibrium_z()],
)
_MS = ident.multisine(1000.0, 200, 10.0, 200.0, nu=2, periods=3)
_FREQS = np.linspace(0.0, 500.0, 101)
_H = np.ones((1, 1, 101), dtype=complex)


def _closed_loop() -> plants.ClosedLoop:
    g = scipy.signal.dlti([0.1], [1.0, -0.9], dt=1e-3)
    return plants.ClosedLoop(g, scipy.signal.dlti([1.0], [1.0], dt=1e-3))


#: name -> a call taking the extreme integer
ENTRY_POINTS = {
    "BlockToeplitz(n)": lambda k: milc.BlockToeplitz(np.ones((1, 1, 20)), k),
    "BlockToeplitz(n) MIMO": lambda k: milc.BlockToeplitz(np.ones((3, 3, 20)), k),
    "BlockToeplitz(n, fft)": lambda k: milc.BlockToeplitz(np.ones(20), k, method="fft"),
    "BlockToeplitz(start)": lambda k: milc.BlockToeplitz(np.ones(20), 10, k).apply(
        np.ones((10, 1))
    ),
    "BlockToeplitz(-start)": lambda k: milc.BlockToeplitz(np.ones(20), 10, -k).nonzero_blocks,
    "BlockToeplitz.from_lti(n)": lambda k: milc.BlockToeplitz.from_lti(_SYS, k),
    "BlockToeplitz.from_frf(n)": lambda k: milc.BlockToeplitz.from_frf(_FREQS, _H, k, 1000.0),
    "BlockToeplitz.from_frf(n_noncausal)": lambda k: milc.BlockToeplitz.from_frf(
        _FREQS, _H, 50, 1000.0, n_noncausal=k
    ),
    "markov_parameters(n)": lambda k: milc.markov_parameters(_SYS, k),
    "unlift(c)": lambda k: milc.unlift(np.ones(4), k),
    "NormOptimalILC(maxiter)": lambda k: milc.NormOptimalILC(
        milc.BlockToeplitz(np.ones(5), 10), 1.0, 1e-3, maxiter=k
    ),
    "Reference.constant(n).pos": lambda k: R.Reference.constant([0.0], k, 1000.0).pos,
    "Reference.ramp(n).pos": lambda k: R.Reference.ramp([0.0], [1.0], k, 1000.0).pos,
    "Reference.with_grid(n).vel": lambda k: _REF.with_grid(k).vel,
    "Reference.from_samples(degree)": lambda k: R.Reference.from_samples(
        np.linspace(0, 1, 50)[:, None], 1000.0, degree=k
    ),
    "Reference.select": lambda k: _REF.select(k),
    "point_to_point(n)": lambda k: R.point_to_point([1.0], 0.01, 0.0, k, 1000.0).acc,
    "snap_limited(n)": lambda k: R.snap_limited([1e-3], 0.1, 10.0, 1e4, 1e7, 0.0, k, 1e4).snap,
    "multisine(n_period)": lambda k: ident.multisine(1000.0, k, 10.0, 200.0),
    "multisine(nu)": lambda k: ident.multisine(1000.0, 200, 10.0, 200.0, nu=k),
    "multisine(periods)": lambda k: ident.multisine(1000.0, 200, 10.0, 200.0, periods=k),
    "multisine(transient_periods)": lambda k: ident.multisine(
        1000.0, 200, 10.0, 200.0, transient_periods=k
    ),
    "multisine(step)": lambda k: ident.multisine(1000.0, 200, 10.0, 200.0, step=k),
    "multisine(realisations)": lambda k: ident.multisine(1000.0, 200, 10.0, 200.0, realisations=k),
    "multisine(seed)": lambda k: ident.multisine(1000.0, 200, 10.0, 200.0, seed=k),
    "Multisine.period(experiment)": lambda k: _MS.period(k),
    "Multisine.signal(experiment)": lambda k: _MS.signal(k),
    "Multisine.describe(n_period)": lambda k: ident.Multisine.describe(
        1000.0, k, [3, 4], nu=1, periods=2
    ),
    "Multisine.describe(periods)": lambda k: ident.Multisine.describe(
        1000.0, 200, [3, 4], nu=1, periods=k
    ),
    "Multisine.describe(realisations)": lambda k: ident.Multisine.describe(
        1000.0, 200, [3, 4], nu=2, periods=2, realisations=k
    ),
    "scan(n)": lambda k: ident.scan(k, 1000.0, [0.01], [0.0]).pos,
    "frf_welch(nperseg)": lambda k: ident.frf_welch(
        np.ones((64, 1)), np.ones((64, 1)), 1e3, nperseg=k
    ),
    "frf_welch(noverlap)": lambda k: ident.frf_welch(
        np.random.default_rng(0).normal(size=(64, 1)),
        np.ones((64, 1)),
        1e3,
        nperseg=16,
        noverlap=k,
    ),
    "impulse_response(length)": lambda k: ident.impulse_response(_FREQS, _H, 1000.0, length=k),
    "impulse_response(n_noncausal)": lambda k: ident.impulse_response(
        _FREQS, _H, 1000.0, n_noncausal=k
    ),
    "WireBonder(seed)": lambda k: wb.WireBonder(seed=k),
    "WireBonder.run(trial)": lambda k: wb.WireBonder().run(_REF3, trial=k).e.shape,
    "WireBonder.process_sensitivity(n)": lambda k: wb.WireBonder().process_sensitivity(k),
    "Params(substeps)": lambda k: wb.AB383_LIKE.replace(substeps=k),
    "ClosedLoop(seed)": lambda k: plants.ClosedLoop(
        scipy.signal.dlti([0.1], [1.0, -0.9], dt=1e-3),
        scipy.signal.dlti([1.0], [1.0], dt=1e-3),
        seed=k,
    ),
    "ClosedLoop.process_sensitivity(n)": lambda k: _closed_loop().process_sensitivity(k),
}


#: a valid value for each entry point (default 1): the call works, so the extreme values
#: test the integer, not a mistake in the call
VALID = {
    "Reference.select": 0,
    "snap_limited(n)": 1000,
    "point_to_point(n)": 100,
    "impulse_response(length)": 100,
    "multisine(n_period)": 200,
    "Multisine.describe(n_period)": 200,
    "Reference.from_samples(degree)": 3,
    "frf_welch(nperseg)": 16,
}


@pytest.mark.parametrize("name", list(ENTRY_POINTS))
def test_extreme_integers_give_documented_errors(name):
    call = ENTRY_POINTS[name]
    assert not isinstance(outcome(call, VALID.get(name, 1)), Exception), name
    for k in EXTREME:
        got = outcome(call, k)
        if isinstance(got, MemoryError):
            # the core's budget, before allocating: the message states the bytes needed
            assert "of memory" in str(got), (name, k, got)
        if isinstance(got, (ValueError, TypeError, MemoryError)):
            assert str(got), (name, k)


def test_sizes_beyond_the_budget_state_bytes():
    with pytest.raises(MemoryError, match=r"needs 32\.0 GiB of memory"):
        milc.BlockToeplitz(np.ones((1, 1, 20)), 2**31)
    with pytest.raises(MemoryError, match="process_sensitivity: needs"):
        wb.WireBonder().process_sensitivity(10**9)
    with pytest.raises(ValueError, match="too large to index"):
        milc.BlockToeplitz(np.ones((1, 1, 20)), 2**62)
    with pytest.raises(ValueError, match="expected an integer in"):
        milc.BlockToeplitz(np.ones(20), 10, 2**63)
    with pytest.raises(MemoryError, match="multisine: needs"):
        ident.multisine(1000.0, 2**40, 10.0, 200.0)
    with pytest.raises(MemoryError, match="reference grid: needs"):
        _ = ident.scan(2**40, 1000.0, [0.01], [0.0]).pos
    with pytest.raises(MemoryError, match="needs"):
        milc._milc.check_size("x", [2**70, 3])
    milc._milc.check_size("x", [3, 4])


def test_lags_far_outside_the_trial_are_zero_blocks():
    # start and n far apart: index arithmetic in i128, the blocks are simply out of range
    for start in (2**62, -(2**62), 2**63 - 1, -(2**63)):
        J = milc.BlockToeplitz(np.ones(20), 10, start)
        assert J.nonzero_blocks == 0
        np.testing.assert_array_equal(J.apply(np.ones((10, 1))), np.zeros((10, 1)))
