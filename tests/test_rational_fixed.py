"""A denominator with fixed terms (``milc.Denominator(..., fixed=...)``): its coefficients
against the stencils, the learnt part recovered with the fixed part held, bad input."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import milc
from milc import reference as R

FS = 1000.0


def test_coefficients_add_the_fixed_terms():
    den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x", "y"], fs=FS,
                           fixed={"x": {"acc": 2e-6}, "y": {"snap": 1e-12}})  # fmt: skip
    alpha = den.coefficients([1e-3])
    want_x = np.array([0.0, -0.5, 0.0, 0.5, 0.0]) * 1e-3 * FS
    want_x += np.array([0.0, 1.0, -2.0, 1.0, 0.0]) * 2e-6 * FS**2
    want_x[2] += 1.0
    want_y = np.array([1.0, -4.0, 6.0, -4.0, 1.0]) * 1e-12 * FS**4
    want_y[2] += 1.0
    np.testing.assert_allclose(alpha, [want_x, want_y], rtol=1e-14, atol=1e-15)
    assert den.fixed == {"x": {"acc": 2e-6}, "y": {"snap": 1e-12}}
    assert pickle.loads(pickle.dumps(den)) == den
    assert den != milc.Denominator({"a1": {"x": "vel"}}, rows=["x", "y"], fs=FS)
    assert "fixed=" in repr(den)


@pytest.mark.parametrize("method", ["sk", "iv"])
def test_learns_the_damping_with_the_frequency_fixed(method):
    """A true rational feedforward B/A with A = 1 + a1 s + a2 s²: a2 held, a1 and B learnt."""
    n = 400
    r = R.point_to_point(0.01, 0.1, 0.02, n, FS)
    basis = milc.BasisBuilder(r).add("b1", x="acc_x").add("b2", x="jerk_x").build()
    a1, a2 = 2e-3, 1e-5
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), n)
    full = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=FS)
    e0 = J.apply(milc.RationalBasisILC(J, full, We=1.0).feedforward([2.0, 0.01, a1, a2], basis))
    den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=FS, fixed={"x": {"acc": a2}})
    learner = milc.RationalBasisILC(J, den, We=1.0, Wf=1e-14, method=method,
                                    inner_iterations=20)  # fmt: skip
    theta = learner.update(np.zeros(3), e0, basis)
    np.testing.assert_allclose(theta, [2.0, 0.01, a1], rtol=1e-6)


def test_reflected_roots_keep_the_fixed_terms():
    """A learnt term that puts a root outside the circle is refitted with the fixed part held:
    the result is stable and its fixed coefficient unchanged."""
    den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=FS, fixed={"x": {"acc": 1e-5}})
    n = 300
    r = R.point_to_point(0.01, 0.1, 0.02, n, FS)
    basis = milc.BasisBuilder(r).add("b1", x="acc_x").build()
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), n)
    learner = milc.RationalBasisILC(J, den, We=1.0, Wf=1e-14, inner_iterations=3)
    # an error that asks for a negative damping (a root outside the unit circle)
    bad = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=FS)
    e0 = J.apply(milc.RationalBasisILC(J, bad, We=1.0, unstable="noncausal").feedforward(
        [1.0, -3e-3, 1e-5], basis))  # fmt: skip
    theta = learner.update(np.zeros(2), e0, basis)
    alpha = den.coefficients(theta[1:])
    roots = np.roots(np.trim_zeros(alpha[0][::-1], "f"))
    assert np.all(np.abs(roots) < 1)
    assert all(abs(z) < 1 for z in learner.report.poles[0])
    assert learner.report.reflected > 0
    # the roots mirrored at the circle with a2 held: the damping changes sign (the first
    # reflected iterate has the lowest cost of the three and is the one returned)
    assert learner.report.best == 1
    assert learner.report.costs[1] == min(learner.report.costs)
    np.testing.assert_allclose(theta[1], 3e-3, rtol=2e-2)


def test_fixed_bad_input():
    cols = {"a1": {"x": "vel"}}
    with pytest.raises(TypeError, match="fixed: expected a mapping"):
        milc.Denominator(cols, rows=["x"], fs=FS, fixed=[("x", "acc")])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fixed: unknown row 'y'"):
        milc.Denominator(cols, rows=["x"], fs=FS, fixed={"y": {"acc": 1.0}})
    with pytest.raises(TypeError, match="fixed, row 'x': expected a mapping"):
        milc.Denominator(cols, rows=["x"], fs=FS, fixed={"x": 1.0})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="fixed, row 'x': expected an order"):
        milc.Denominator(cols, rows=["x"], fs=FS, fixed={"x": {"pos": 1.0}})
    with pytest.raises(ValueError, match="order 'vel': the term is also learnt"):
        milc.Denominator(cols, rows=["x"], fs=FS, fixed={"x": {"vel": 1.0}})
    with pytest.raises(ValueError, match="order 'acc': expected a finite number"):
        milc.Denominator(cols, rows=["x"], fs=FS, fixed={"x": {"acc": float("nan")}})
    with pytest.raises(TypeError, match="order 'acc': expected a real number, got bool"):
        milc.Denominator(cols, rows=["x"], fs=FS, fixed={"x": {"acc": True}})  # type: ignore[dict-item]
