"""Unexcited directions are kept (unexcited="freeze"), θ travels with its names."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import milc
from dense import lift, restricted_basis_update, toeplitz_dense
from milc import reference as R
from milc import wirebonder as W


def problem(rng, n=24, ntheta=5):
    markov = rng.standard_normal((3, 3, 10)) * np.exp(-np.arange(10) / 3)
    J = milc.BlockToeplitz(markov, n, -2)
    cols = rng.standard_normal((n, 3, ntheta))
    return J, toeplitz_dense(markov, n, -2), cols


def test_zero_and_dependent_columns_are_kept_and_the_rest_is_the_restricted_solution():
    rng = np.random.default_rng(3)
    n = 24
    J, Jd, cols = problem(rng, n)
    cols[:, :, 3] = 0.0  # an idle column
    cols[:, :, 4] = -2.0 * cols[:, :, 1]  # dependent on column 1
    basis = milc.Basis(cols, ["a", "b", "c", "idle", "minus2b"])
    ilc = milc.BasisILC(J, We=1.0, Wf=0.0)
    assert ilc.frozen(basis) == [["idle"], ["b", "minus2b"]]
    theta = rng.standard_normal(5)
    e = rng.standard_normal((n, 3))
    with pytest.warns(milc.ExcitationWarning, match=r'\["idle"\].*identically zero'):
        got = ilc.update(theta, e, basis)
    assert got[3] == theta[3]
    eye = np.eye(3 * n)
    want = restricted_basis_update(Jd, basis.lifted(), eye, 0 * eye, 0 * eye, theta, lift(e), 1e-8)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)))
    # once per learner and set of directions: no second warning
    again = ilc.update(got, e, basis)
    assert np.all(np.isfinite(again))
    # the paper's law refuses, and says which remedy applies to which cause
    strict = milc.BasisILC(J, We=1.0, Wf=0.0, unexcited="raise")
    with pytest.raises(milc.ExcitationError) as exc:
        strict.update(theta, e, basis)
    msg = str(exc.value)
    assert '["idle"] are identically zero' in msg and "a larger Wf does not help" in msg
    assert '[["b", "minus2b"]]' in msg and "add Wf > 0" in msg
    assert exc.value.groups == [["b", "minus2b"], ["idle"]]


def test_with_every_direction_excited_freeze_is_the_papers_law():
    rng = np.random.default_rng(5)
    J, _, cols = problem(rng)
    basis = milc.Basis(cols, list("abcde"))
    theta = rng.standard_normal(5)
    e = rng.standard_normal((24, 3))
    free = milc.BasisILC(J, We=1.0, Wf=0.1)
    strict = milc.BasisILC(J, We=1.0, Wf=0.1, unexcited="raise")
    assert free.frozen(basis) == []
    np.testing.assert_array_equal(free.update(theta, e, basis), strict.update(theta, e, basis))
    with pytest.raises(ValueError, match=r'unexcited: expected one of \["freeze", "raise"\]'):
        milc.BasisILC(J, unexcited="keep")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rtol"):
        milc.BasisILC(J, rtol=2.0)
    # the option survives pickling
    assert pickle.loads(pickle.dumps(strict)).unexcited == "raise"


def test_analyze_reports_the_frozen_directions_and_the_rest_converges():
    rng = np.random.default_rng(7)
    J, _, cols = problem(rng)
    cols[:, :, 2] = 0.0
    basis = milc.Basis(cols, list("abcde"))
    an = milc.BasisILC(J, We=1.0, Wf=1e-3).analyze(basis)
    assert an.frozen == [["c"]]
    assert an.converges and an.spectral_radius < 1e-6  # J0 = J: the excited part in one trial
    # the convergence matrix acts as the identity on the frozen column
    np.testing.assert_array_equal(an.convergence_matrix[2], np.eye(5)[2])
    raw = milc.BasisILC(J, We=1.0, Wf=1e-3, unexcited="raise").analyze(basis)
    assert raw.frozen == [] and not raw.positive_definite


def test_a_single_axis_task_learns_the_moving_axis_and_keeps_the_idle_ones():
    wb = W.WireBonder(W.AB383_LIKE.replace(noise_on=False, quantization_on=False), "realistic")
    n = 2000
    r = R.point_to_point([3e-3, 0.0, 0.0], 0.03, 0.02, n, wb.fs,
                         initial=[0.0, 0.0, wb.equilibrium_z()])  # fmt: skip
    J = wb.process_sensitivity(n).block_diagonal()
    learner = milc.BasisILC(J, We=1e8, Wf=1e-6)
    psi = lambda ref: W.basis("psi2", ref, shift=0.5 + wb.delay)  # noqa: E731
    names = W.basis_names("psi2")
    # the idle axes' θ as a nominal machine would have them, the moving axis' unknown
    nominal = dict(zip(names, W.WireBonder().true_theta("psi2"), strict=True))
    theta0 = milc.Theta.from_mapping({k: 0.0 if k in ("m1+m2+m3", "kvx") else v
                                      for k, v in nominal.items()})  # fmt: skip
    with pytest.warns(milc.ExcitationWarning):
        h = milc.run_trials(wb, learner, psi, [r] * 4, theta0=theta0, progress=False)
    idle = [k for k, nm in enumerate(h.names) if nm in ("m2+m3", "kvy")]
    for k in idle:
        assert np.all(h.theta[:, k] == theta0.values[k])
    assert h.max_abs_error[-1, 0] < h.max_abs_error[0, 0] / 20
    assert isinstance(h.named_theta(), milc.Theta) and h.named_theta().names == h.names


def test_named_theta_is_matched_by_name():
    rng = np.random.default_rng(9)
    J, _, cols = problem(rng)
    basis = milc.Basis(cols, list("abcde"))
    ilc = milc.BasisILC(J, We=1.0, Wf=0.1)
    theta = rng.standard_normal(5)
    e = rng.standard_normal((24, 3))
    want = ilc.update(theta, e, basis)
    shuffled = milc.Theta(theta[::-1], list("edcba"))
    got = ilc.update(shuffled, e, basis)
    assert isinstance(got, milc.Theta) and got.names == basis.names
    np.testing.assert_array_equal(np.asarray(got), want)
    as_dict = ilc.update(dict(zip("abcde", theta, strict=True)), e, basis)
    np.testing.assert_array_equal(np.asarray(as_dict), want)
    with pytest.raises(ValueError, match=r"missing \['e'\], unexpected \['x'\]"):
        ilc.update(milc.Theta(theta, list("abcdx")), e, basis)
    np.testing.assert_allclose(basis.feedforward(shuffled), basis.feedforward(theta))
    # Theta itself
    th = milc.Theta([1.0, 2.0], ["p", "q"])
    assert th["q"] == 2.0 and th.as_dict() == {"p": 1.0, "q": 2.0}
    assert pickle.loads(pickle.dumps(th)) == th
    with pytest.raises(ValueError, match="distinct"):
        milc.Theta([1.0, 2.0], ["p", "p"])
    with pytest.raises(ValueError, match=r'values is not finite at index 1 \("q"\)'):
        milc.Theta([1.0, np.nan], ["p", "q"])
    with pytest.raises(ValueError):
        np.asarray(th).setflags(write=True)
