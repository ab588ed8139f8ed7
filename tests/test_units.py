"""Basis laws do not depend on the units of the columns or the scale of the weights.

A column given in other units (kg against N·s³/m: its values scaled by s) must give θ scaled
by 1/s exactly, to rounding, over 1e±150 and beyond; a result float64 cannot hold is an error
naming its cause, never a silent NaN. The unscaled problem is checked against the dense
reference (tests/dense.py) in test_ilc.py; here each scaled problem against the unscaled one.
"""

from __future__ import annotations

import numpy as np
import pytest

import dense as ref
import milc
from milc import reference as R

RTOL = 1e-12
SCALES = [1e-150, 1e-60, 1e60, 1e150, 1e160]


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def problem(n=60):
    """A 2-output, 2-input J with coupling and a 4-column basis, well conditioned."""
    rng = np.random.default_rng(3)
    k = np.arange(12)
    markov = 0.6**k * np.array([[1.0, 0.2], [0.3, 0.8]])[:, :, None]
    J = milc.BlockToeplitz(markov, n, -2)
    t = np.linspace(0, 1, n)
    cols = np.stack(
        [np.sin(2 * np.pi * (j + 1) * t + p) for j, p in enumerate(rng.uniform(0, 3, 8))], axis=1
    ).reshape(n, 2, 4)
    basis = milc.Basis(cols, ["m", "kv", "c", "b"])
    theta = rng.uniform(0.5, 2.0, 4)
    e = J.apply(basis.feedforward(theta)) + 0.05 * rng.standard_normal((n, 2))
    return J, basis, theta, e


def scaled(basis, s):
    return milc.Basis(basis.columns * s, basis.names)


def scale_vectors():
    """Per-column scales: one column at each scale, and columns decades apart at once."""
    out = [np.array([1.0, s, 1.0, 1.0]) for s in SCALES]
    out.append(np.array([1e150, 1e-150, 1.0, 1e100]))
    return out


@pytest.mark.parametrize("unexcited", ["freeze", "raise"])
@pytest.mark.parametrize("s", scale_vectors(), ids=lambda s: f"{s.max():.0e}/{s.min():.0e}")
def test_update_and_gains_scale_back_exactly(s, unexcited):
    J, basis, theta, e = problem()
    w = {"We": [1.0, 2.0], "Wf": 1e-3, "Wdf": 0.1}
    th0 = 0.3 * theta
    want = milc.BasisILC(J, **w, unexcited=unexcited).update(th0, e, basis)
    learner = milc.BasisILC(J, **w, unexcited=unexcited)
    got = learner.update(th0 / s, e, scaled(basis, s))  # no ExcitationWarning (an error here)
    assert np.all(np.isfinite(got))
    assert rel(got * s, want) <= RTOL
    # Q, L in θ's units: θ' = D⁻¹θ gives Q' = D⁻¹QD, L' = D⁻¹L
    Q, L = milc.BasisILC(J, **w).gains(basis)
    Qs, Ls = learner.gains(scaled(basis, s))
    assert rel(Qs * s[:, None] / s[None, :], Q) <= RTOL
    assert rel(Ls * s[:, None], L) <= RTOL


@pytest.mark.parametrize("s", scale_vectors(), ids=lambda s: f"{s.max():.0e}/{s.min():.0e}")
def test_analysis_scales_back_exactly(s):
    J, basis, theta, e = problem()
    J0 = milc.BlockToeplitz(J.markov * 1.1, J.n, J.start)
    learner = milc.BasisILC(J, We=1.0, Wf=1e-3)
    for true_J in (None, J0):
        a = learner.analyze(basis, true_J, sr=e)
        b = milc.BasisILC(J, We=1.0, Wf=1e-3).analyze(scaled(basis, s), true_J, sr=e)
        for name in ("convergence_norm", "spectral_radius", "scaled_cond"):
            assert getattr(b, name) == pytest.approx(getattr(a, name), rel=1e-10), name
        assert b.converges == a.converges and b.rank == a.rank
        assert rel(b.singular_values, a.singular_values) <= 1e-10
        assert rel(b.convergence_matrix * s[:, None] / s[None, :], a.convergence_matrix) <= 1e-10
        assert rel(b.theta_inf * s, a.theta_inf) <= RTOL
        assert rel(b.e_inf, a.e_inf) <= RTOL
        # cond is the unscaled A's: it grows with the square of the columns' scale ratio,
        # finite while it fits float64, +inf beyond
        ratio = s.max() / s.min()
        assert b.cond > 0.01 * ratio**2 if ratio <= 1e150 else b.cond == np.inf


def test_unscaled_condition_number_follows_the_units():
    """cond is A's in the units given (Table V.1): a column scaled by 1e3 raises it ~1e6."""
    J, basis, _, _ = problem()
    s = np.array([1.0, 1e3, 1.0, 1.0])
    a = milc.BasisILC(J).analyze(basis)
    b = milc.BasisILC(J).analyze(scaled(basis, s))
    Psi = scaled(basis, s).lifted()
    Jd = J.to_dense()
    A = ref.excitation_matrix(Jd, Psi, np.eye(Jd.shape[0]), 0 * np.eye(Psi.shape[0]), 0)
    assert b.cond == pytest.approx(np.linalg.cond(A), rel=1e-6)
    assert b.cond > 1e4 * a.cond
    assert b.scaled_cond == pytest.approx(a.scaled_cond, rel=1e-10)


@pytest.mark.parametrize("factor", [1e-300, 1e-150, 1e150, 1e300])
def test_update_does_not_depend_on_the_weights_scale(factor):
    J, basis, theta, e = problem()
    w = {"We": np.array([1.0, 2.0]), "Wf": 1e-3, "Wdf": 0.1}
    want = milc.BasisILC(J, **w).update(theta, e, basis)
    got = milc.BasisILC(J, **{k: v * factor for k, v in w.items()}).update(theta, e, basis)
    assert rel(got, want) <= RTOL


def test_huge_error_weight_with_a_large_column():
    """We = 1e300 with a column in units 1e6 apart: the answer of We = 1, not NaN."""
    J, basis, theta, e = problem()
    s = np.array([1.0, 1e6, 1.0, 1.0])
    want = milc.BasisILC(J, We=1.0).update(np.zeros(4), e, basis)
    got = milc.BasisILC(J, We=1e300).update(np.zeros(4), e, scaled(basis, s))
    assert rel(got * s, want) <= RTOL
    an = milc.BasisILC(J, We=1e300).analyze(scaled(basis, s), sr=e)
    assert an.converges and an.positive_definite and np.isfinite(an.convergence_norm)


def test_overflow_is_an_error_naming_the_cause():
    J, basis, theta, e = problem()
    s = np.array([1.0, 1e-300, 1.0, 1.0])
    learner = milc.BasisILC(J)
    # θ for a 1e-300 column is ~1e300; an error 1e10 larger asks for θ beyond float64
    with pytest.raises(ValueError, match=r'θ\[1\] \("kv"\) overflows float64'):
        learner.update(np.zeros(4), 1e10 * e, scaled(basis, s))
    with pytest.raises(ValueError, match=r'theta: θ\[1\] \("kv"\).*overflows'):
        milc.BasisILC(J).update(
            np.array([0, 1e300, 0, 0]), e, scaled(basis, np.array([1, 1e10, 1, 1]))
        )
    with pytest.raises(ValueError, match=r"feedforward: Ψθ overflows float64 .* column 'kv'"):
        scaled(basis, np.array([1.0, 1e10, 1.0, 1.0])).feedforward([0, 1e300, 0, 0])


@pytest.mark.parametrize("s", [1e-150, 1e150, 1e160])
def test_feedforward_scales_back(s):
    J, basis, theta, e = problem()
    sv = np.array([1.0, s, 1.0, 1.0])
    assert rel(scaled(basis, sv).feedforward(theta / sv), basis.feedforward(theta)) <= 1e-15


@pytest.mark.parametrize("s", [1e-150, 1e150, 1e160])
def test_constrained_basis_ilc_scales_back(s):
    J, basis, theta, e = problem()
    peak = float(np.max(np.abs(basis.feedforward(theta))))
    lim = milc.Limits(amplitude=0.5 * peak)
    sv = np.array([1.0, s, 1.0, 1.0])
    a = milc.ConstrainedBasisILC(J, Wf=1e-3, limits=lim)
    want = a.update(np.zeros(4), e, basis)
    b = milc.ConstrainedBasisILC(J, Wf=1e-3, limits=lim)
    got = b.update(np.zeros(4), e, scaled(basis, sv))
    assert a.info.method == b.info.method != "unconstrained"
    assert rel(got * sv, want) <= 1e-10
    assert rel(b.info.amplitude_multipliers, a.info.amplitude_multipliers) <= 1e-8


@pytest.mark.parametrize("s", [1e-150, 1e150, 1e160])
def test_rational_basis_ilc_scales_back(s):
    r = R.point_to_point(0.01, 0.1, 0.02, 400, 1000.0)
    basis = milc.BasisBuilder(r).add("b1", x="acc_x").add("b2", x="jerk_x").build()
    den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=1e3)
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), 400)
    true = np.array([2.0, 0.01, 2e-3, 1e-5])
    want_l = milc.RationalBasisILC(J, den, We=1.0, Wf=1e-14)
    e0 = J.apply(want_l.feedforward(true, basis))
    want = want_l.update(np.zeros(4), e0, basis)
    sv = np.array([1.0, s])
    for we in (1.0, 1e300):
        got = milc.RationalBasisILC(J, den, We=we, Wf=1e-14 * we).update(
            np.zeros(4), e0, scaled(basis, sv)
        )
        assert rel(got[:2] * sv, want[:2]) <= 1e-10
        assert rel(got[2:], want[2:]) <= 1e-10
