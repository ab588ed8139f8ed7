"""The paper's task and weights (milc.wirebonder.paper_task, paper_weights), written once."""

from __future__ import annotations

import numpy as np
import pytest

import milc
from milc import reference as R
from milc import wirebonder as W

N = 800


def test_paper_task_is_the_point_to_point_move_of_fig_iii1():
    wb = W.WireBonder(fidelity="rigid")
    r = W.paper_task(wb, N, (1.05, 0.95, 1.0))
    want = R.point_to_point(
        np.array([3e-3, 4e-3, -2e-3]) * [1.05, 0.95, 1.0],
        np.array([0.03, 0.035, 0.012]) * np.sqrt([1.05, 0.95, 1.0]),
        [0.02, 0.03, 0.05],
        N,
        wb.fs,
        initial=[0.0, 0.0, wb.equilibrium_z()],
    )
    np.testing.assert_array_equal(r.pos, want.pos)
    np.testing.assert_array_equal(r.acc, want.acc)


def test_paper_weights_normalise_by_the_feedback_only_error_and_the_rigid_feedforward():
    wb = W.WireBonder(fidelity="realistic", seed=4)
    r = W.paper_task(wb, N)
    e0 = np.max(np.abs(W.WireBonder(fidelity="realistic", seed=4).run(r).e), axis=0)
    f0 = W.basis("psi1", r).feedforward(W.WireBonder(fidelity="rigid").true_theta("psi1"))
    We, Wf, Wdf = W.paper_weights(wb, r, 2.0, 1e-3)
    np.testing.assert_allclose(We, 2.0 / e0**2, rtol=1e-12)
    np.testing.assert_allclose(Wf, 1e-3 / np.max(np.abs(f0), axis=0) ** 2, rtol=1e-12)
    np.testing.assert_array_equal(Wdf, np.zeros(3))
    w = W.paper_weights(wb, r, scales=W.paper_scales(wb, r))
    np.testing.assert_allclose(w.We, W.PAPER_WE / e0**2, rtol=1e-12)
    assert wb.seed == 4  # the plant itself is not run


def test_the_experiments_weights_are_the_paper_weights():
    from milc.experiments import load_config
    from milc.experiments._common import Context

    cfg = load_config(None, quick=True)
    ctx = Context(cfg, out=None)  # type: ignore[arg-type]
    wb = ctx.plant()
    r = ctx.reference(wb)
    np.testing.assert_array_equal(r.pos, W.paper_task(wb, ctx.n).pos)
    got = ctx.weights(wb, r, 1.0, 4e-4)
    for a, b in zip(got, W.paper_weights(wb, r), strict=True):
        np.testing.assert_array_equal(a, b)


def test_learners_declare_their_protocol():
    J = milc.BlockToeplitz(np.ones((1, 1, 2)), 8)
    assert isinstance(milc.BasisILC(J), milc.BasisLearner)
    assert milc.BasisILC.is_basis_learner is True
    for law in (milc.NormOptimalILC(J), milc.GradientILC(J)):
        assert isinstance(law, milc.SignalLearner)
        assert law.is_basis_learner is False


def test_proportional_yz_names_bad_arguments():
    r = R.point_to_point(0.01, 0.01, 0.0, 300, 1e4)
    with pytest.raises(milc.InvalidArgumentError, match="l: expected a positive number"):
        W.proportional_yz(r, r, 1.0, l=0.0)
    with pytest.raises(milc.NonFiniteError, match="c: expected a finite number"):
        W.proportional_yz(r, r, float("nan"))
