"""The core's rational update (``milc_core::rational`` behind ``RationalBasisILC.update``)
against the NumPy iteration it replaced (``tests/rational_reference.py``): θ, costs, steps,
methods, reflections, poles and the frozen columns, on the rational tests' problems and on a
generated stage; and the core's root finding against ``np.roots``."""

from __future__ import annotations

import numpy as np
import pytest
import rational_reference as ref
from test_rational import coupled_lags, smooth

import milc
from milc import _milc, families
from milc import reference as R

FS = 1000.0


def assert_same_update(learner, theta, e, basis, rtol=1e-9):
    """The core's update equals the reference's: θ and the report."""
    want, rep = ref.update(learner, theta, e, basis)
    got = learner.update(theta, e, basis)
    scale = np.max(np.abs(want)) * 1e-13
    np.testing.assert_allclose(got, want, rtol=rtol, atol=scale)
    got_rep = learner.report
    assert got_rep.steps_used == rep["steps_used"]
    assert got_rep.iterations == rep["iterations"] and got_rep.best == rep["best"]
    assert got_rep.converged == rep["converged"]
    assert got_rep.reflected == rep["reflected"]
    assert got_rep.stabilised == rep["stabilised"]
    assert got_rep.frozen == rep["frozen"]
    # a cost far below the first is a difference of nearby numbers: its rounding is about
    # eps·sqrt(cost_0·cost_i)
    costs, want_costs = np.array(got_rep.costs), np.array(rep["costs"])
    atol = 1e-13 * np.sqrt(want_costs[0] * want_costs)
    assert np.all(np.abs(costs - want_costs) <= rtol * np.abs(want_costs) + atol)
    for row, want_row in zip(got_rep.poles, rep["poles"], strict=True):
        np.testing.assert_allclose(np.sort_complex(np.array(row)), np.sort_complex(
            np.array(want_row)), rtol=1e-9, atol=1e-12)  # fmt: skip
    return got


@pytest.mark.parametrize("method", ["sk", "iv"])
@pytest.mark.parametrize("nu", [1, 2])
def test_matches_reference_weighted_mimo(method, nu):
    rng = np.random.default_rng(17 + nu)
    n, nb = 80, 3
    J = coupled_lags(rng, nu, n)
    basis = milc.Basis(smooth(rng, n, nu * nb).reshape(n, nu, nb), [f"b{k}" for k in range(nb)])
    cols = {"a1": {"x": "vel"}, "a2": {"x": "acc"}}
    if nu == 2:
        cols = {"a1": {"x": "vel", "y": "vel"}, "a2": {"x": "acc"}, "a3": {"y": "acc"}}
    den = milc.Denominator(cols, rows=["x", "y"][:nu], fs=FS)
    na = len(cols)
    W = [
        rng.uniform(0.5, 2.0, (n, nu)),
        rng.uniform(0, 1e-3, (n, nu)),
        rng.uniform(0, 1e-3, (n, nu)),
    ]
    learner = milc.RationalBasisILC(J, den, *W, method=method, inner_iterations=4, tol=0)
    true = np.concatenate([rng.uniform(0.5, 1.5, nb), [2e-3, 2e-5, 1e-5][:na]])
    theta = true * rng.uniform(0.7, 1.3, nb + na)
    e = J.apply(learner.feedforward(true, basis) - learner.feedforward(theta, basis))
    e += 1e-3 * rng.standard_normal(e.shape)
    assert_same_update(learner, theta, e, basis)


@pytest.mark.parametrize("method", ["sk", "iv"])
def test_matches_reference_two_mass_axis(method):
    axis = milc.plants.two_mass_axis()
    n = 600
    r = R.point_to_point(0.01, 0.06, 0.05, n, axis.fs)
    basis, J = axis.numerator_basis(r), axis.process_sensitivity(n)
    learner = milc.RationalBasisILC(J, axis.denominator(), We=1e6, Wf=1e-12, method=method)
    true = np.asarray(axis.rational_theta)
    e = J.apply(learner.feedforward(true, basis))
    theta = assert_same_update(learner, np.zeros(6), e, basis)
    e2 = e - J.apply(learner.feedforward(theta, basis))
    assert_same_update(learner, theta, e2, basis)


def _unstable_case(unstable, fixed=None):
    n = 400
    r = R.point_to_point(0.01, 0.1, 0.05, n, FS)
    basis = milc.BasisBuilder(r).add("b1", x="acc_x").add("b2", x="jerk_x").build()
    cols = {"a1": {"x": "vel"}} if fixed else {"a1": {"x": "vel"}, "a2": {"x": "acc"}}
    den = milc.Denominator(cols, rows=["x"], fs=FS, fixed=fixed)
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), n)
    true = np.array([2.0, 0.01, -2e-3] + ([] if fixed else [1e-5]))
    e = J.apply(milc.RationalBasisILC(J, den, unstable="noncausal").feedforward(true, basis))
    return milc.RationalBasisILC(J, den, We=1.0, Wf=1e-14, unstable=unstable), basis, e


@pytest.mark.parametrize("unstable", ["reflect", "noncausal"])
def test_matches_reference_unstable(unstable):
    learner, basis, e = _unstable_case(unstable)
    assert_same_update(learner, np.zeros(4), e, basis)
    assert (learner.report.reflected > 0) == (unstable == "reflect")


def test_matches_reference_reflecting_with_a_fixed_term():
    """Only a1 learnt (the acc term fixed): the reflected polynomial refitted in its span."""
    learner, basis, e = _unstable_case("reflect", fixed={"x": {"acc": 1e-5}})
    assert_same_update(learner, np.zeros(3), e, basis)
    assert learner.report.reflected > 0


def test_matches_reference_on_a_noisy_error_sk():
    """The returned iterate is the cheapest, not the last."""
    rng = np.random.default_rng(0)
    learner, basis, e = _unstable_case("noncausal")
    learner = milc.RationalBasisILC(learner.J, learner.denominator, We=1.0, Wf=1e-14,
                                    unstable="noncausal", method="sk")  # fmt: skip
    e = e + 0.2 * np.max(np.abs(e)) * rng.standard_normal(e.shape)
    assert_same_update(learner, np.zeros(4), e, basis)


@pytest.mark.parametrize("member", [0, 1])
def test_matches_reference_on_a_generated_stage(member):
    """A two-axis stage of the family (coupled J, a denominator per axis, a shared one)."""
    stage = [families.planar_stage(), *families.family(1, seed=5)][member]
    n = 500
    r = stage.reference(n)
    rows = list(stage.names)
    b = milc.BasisBuilder(r)
    for row in rows:
        b.add(f"acc_{row}", **{row: f"acc_{row}"}).add(f"jerk_{row}", **{row: f"jerk_{row}"})
    basis = b.build()
    J = stage.process_sensitivity(n)
    cols = {f"a1_{row}": {row: "vel"} for row in rows}
    cols["a2"] = {row: "acc" for row in rows}
    den = milc.Denominator(cols, rows=rows, fs=stage.fs)
    e = stage.plant(friction=False).run(r).e
    for method in ("sk", "iv"):
        learner = milc.RationalBasisILC(J, den, We=1e6, Wf=1e-12, Wdf=1e-12, method=method)
        theta = assert_same_update(learner, np.zeros(basis.ntheta + len(cols)), e, basis)
        e2 = e - J.apply(learner.feedforward(theta, basis))
        assert_same_update(learner, theta, e2, basis)


def test_singular_update_raises_like_the_reference():
    n = 200
    rng = np.random.default_rng(2)
    col = smooth(rng, n, 1)
    basis = milc.Basis(np.stack([col, 2.0 * col], axis=2), ["b1", "b2"])  # dependent
    den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=FS)
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 20), n)
    learner = milc.RationalBasisILC(J, den, method="sk")
    e = J.apply(col)
    with pytest.raises(milc.ExcitationError) as want:
        ref.update(learner, np.zeros(3), e, basis)
    with pytest.raises(milc.ExcitationError) as got:
        learner.update(np.zeros(3), e, basis)
    head = "the rational update is singular (scaled condition number"
    assert str(got.value).startswith(head) and str(want.value).startswith(head)
    tail = "in the columns ['b1', 'b2', 'a1']: the trial does not excite them independently"
    assert str(got.value).endswith(tail) and str(want.value).endswith(tail)
    assert learner.report is None


@pytest.mark.parametrize("seed", range(6))
def test_row_inverse_roots_match_numpy(seed):
    """The core's roots of q²a(q) (the companion matrix) against ``np.roots``, with leading
    and trailing zero coefficients."""
    rng = np.random.default_rng(seed)
    alpha = rng.standard_normal(5)
    alpha[: seed % 3] = 0.0  # roots at 0
    if seed >= 3:
        alpha[4] = 0.0  # a lower degree
    gain, causal, anticausal, shift, roots = _milc.row_inverse(alpha)
    want = ref._row_inverse(alpha)
    np.testing.assert_allclose(np.sort_complex(roots), np.sort_complex(want.roots), atol=1e-12)
    np.testing.assert_allclose(causal, want.causal, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(anticausal, want.anticausal, rtol=1e-12, atol=1e-12)
    assert gain == pytest.approx(want.gain, rel=1e-12) and shift == want.shift


def test_bridge_bad_input():
    with pytest.raises(ValueError, match=r"alpha: expected shape \(5,\)"):
        _milc.row_inverse(np.zeros(4))
    with pytest.raises(ValueError, match="alpha is not finite"):
        _milc.row_inverse(np.array([0.0, 1.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"alpha: expected shape \(2, 5\)"):
        _milc.denominator_fir(np.zeros((1, 5)), np.zeros((10, 2, 1)))
    J = milc.BlockToeplitz([1.0, 0.5], 10)
    with pytest.raises(ValueError, match=r"x: expected shape \(n, nu, m\) = \(10, 1, m\)"):
        J._op.apply_stack(np.zeros((9, 1, 2)))
