"""milc.run_trials on small stand-ins: a lifted linear plant and dense least-squares learners."""

from __future__ import annotations

import numpy as np
import pytest

import milc
from dense import lift, toeplitz_dense, unlift
from milc import reference as R
from milc.wirebonder import basis

FS = 10_000.0
N = 60


def make_J(seed=0):
    rng = np.random.default_rng(seed)
    markov = 0.1 * rng.standard_normal((3, 3, 8))
    markov[np.arange(3), np.arange(3), 0] += 1.0  # well-conditioned, coupled, causal
    return toeplitz_dense(markov, N)


class LiftedPlant:
    """e = S r − J f with S r := J Ψ(r) θ_true, so f = Ψ(r) θ_true is perfect for every r."""

    nu = 3

    def __init__(self, J, theta_true, basis_for):
        self.J, self.theta, self.basis_for = J, theta_true, basis_for
        self.calls = 0

    def run(self, r, f):
        self.calls += 1
        sr = self.J @ self.basis_for(r).lifted() @ self.theta
        e = unlift(sr - self.J @ lift(f), 3)
        return type("Result", (), {"e": e, "y": unlift(self.J @ lift(f), 3), "f": f, "u": f})()


class DenseBasisILC:
    """θ_{j+1} = θ_j + (JΨ)⁺ e_j (We = I, Wf = WΔf = 0): one-step convergence."""

    is_basis_learner = True

    def __init__(self, J):
        self.J = J
        self.seen = []

    def update(self, theta, e, basis):
        self.seen.append(basis)
        jpsi = self.J @ basis.lifted()
        return theta + np.linalg.lstsq(jpsi, lift(e), rcond=None)[0]


class DenseNormOptimal:
    """f_{j+1} = f_j + J⁺ e_j (standard ILC with We = I, Wf = WΔf = 0)."""

    is_basis_learner = False

    def __init__(self, J):
        self.J = J

    def update(self, f, e):
        return f + unlift(np.linalg.lstsq(self.J, lift(e), rcond=None)[0], 3)


def refs(k):
    base = R.point_to_point([0.001, 0.002, -0.0005], 0.004, 0.0005, N, FS)
    return [base.scaled(1.0 + 0.05 * ((-1) ** j) * (j % 2)) for j in range(k)]


def basis_for(r):
    return basis("psi1", r, shift=0.5)


THETA = np.array([2.0, 1.2, 0.01, -0.02, 0.005, 30.0])


def test_basis_learner_history_and_order():
    J = make_J()
    plant = LiftedPlant(J, THETA, basis_for)
    learner = DenseBasisILC(J)
    rs = refs(4)
    h = milc.run_trials(plant, learner, basis_for, rs, progress=False)
    assert isinstance(h, milc.TrialHistory)
    assert h.trials == 4 and plant.calls == 4
    assert h.theta.shape == (5, 6) and h.names == basis_for(rs[0]).names
    assert h.f.shape == h.e.shape == h.y.shape == (4, N, 3)
    assert h.max_abs_error.shape == h.rms_error.shape == (4, 3)
    np.testing.assert_array_equal(h.theta[0], 0.0)
    np.testing.assert_array_equal(h.f[0], 0.0)  # trial 0: feedback only
    # one least-squares step learns the true θ, which extrapolates to the ±5 % references
    for j in range(1, 5):
        np.testing.assert_allclose(h.theta[j], THETA, rtol=1e-8)
    assert np.all(h.max_abs_error[1:] < 1e-10 * h.max_abs_error[0])
    # f_j = Ψ(r_j) θ_j and update(θ_j, e_j, Ψ(r_j))
    for j in range(4):
        np.testing.assert_array_equal(h.f[j], basis_for(rs[j]).feedforward(h.theta[j]))
        assert learner.seen[j] == basis_for(rs[j])
    np.testing.assert_allclose(h.max_abs_error, np.max(np.abs(h.e), axis=1))
    np.testing.assert_allclose(h.rms_error, np.sqrt(np.mean(h.e**2, axis=1)))
    assert h.references == tuple(rs) and h.f_next is None


def test_theta0_and_callable_references():
    J = make_J(1)
    plant = LiftedPlant(J, THETA, basis_for)
    rs = refs(3)
    h = milc.run_trials(
        plant, DenseBasisILC(J), basis_for, lambda j: rs[j], theta0=THETA, trials=3,
        progress=False,
    )  # fmt: skip
    np.testing.assert_allclose(h.theta, np.tile(THETA, (4, 1)), rtol=1e-8)
    assert np.max(h.max_abs_error) < 1e-12


def test_norm_optimal_learner():
    J = make_J(2)
    plant = LiftedPlant(J, THETA, basis_for)
    r = refs(1)[0]
    h = milc.run_trials(plant, DenseNormOptimal(J), None, [r] * 3, progress=False)
    assert h.theta is None and h.names is None
    assert h.f.shape == (3, N, 3) and h.f_next.shape == (N, 3)
    np.testing.assert_array_equal(h.f[0], 0.0)
    assert np.all(h.max_abs_error[1:] < 1e-9 * h.max_abs_error[0])
    np.testing.assert_allclose(h.f[1], basis_for(r).feedforward(THETA), rtol=1e-7, atol=1e-10)


def test_progress_bar_runs(capsys):
    J = make_J()
    plant = LiftedPlant(J, THETA, basis_for)
    h = milc.run_trials(plant, DenseBasisILC(J), basis_for, refs(2), progress=True)
    assert h.trials == 2
    assert "ILC trials" in capsys.readouterr().err


def test_learner_flag_decides_the_protocol():
    J = make_J()

    class Flagged:
        is_basis_learner = False

        def update(self, f, e, *extra):
            return f

    h = milc.run_trials(LiftedPlant(J, THETA, basis_for), Flagged(), None, refs(2), progress=False)
    assert h.theta is None


def test_learner_without_a_protocol_is_a_type_error():
    J = make_J()
    plant = LiftedPlant(J, THETA, basis_for)

    class Undeclared:  # update(theta, e, basis) alone no longer decides
        def update(self, theta, e, basis):
            return theta

    class NotABool(Undeclared):
        is_basis_learner = 1

    for learner in (Undeclared(), NotABool()):
        with pytest.raises(TypeError, match="declares no protocol: set the class attribute "
                           "is_basis_learner = True"):  # fmt: skip
            milc.run_trials(plant, learner, basis_for, refs(1), progress=False)
    assert plant.calls == 0  # refused before the first trial


def test_library_learners_declare_their_protocol():
    jb = milc.BlockToeplitz(np.ones((3, 3, 2)), N)
    den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x", "y", "z"], fs=1e3)
    lim = milc.Limits(amplitude=1.0)
    basis_laws = [
        milc.BasisILC(jb),
        milc.RationalBasisILC(jb, den),
        milc.ConstrainedBasisILC(jb, limits=lim),
    ]
    signal_laws = [
        milc.NormOptimalILC(jb),
        milc.GradientILC(jb),
        milc.FilterILC(None, 0.5),
        milc.ConstrainedNormOptimalILC(jb, limits=lim),
    ]
    for law in basis_laws:
        assert isinstance(law, milc.BasisLearner), type(law).__name__
        assert type(law).is_basis_learner is True
    for law in signal_laws:
        assert isinstance(law, milc.SignalLearner), type(law).__name__
        assert type(law).is_basis_learner is False


def test_bad_inputs():
    J = make_J()
    plant = LiftedPlant(J, THETA, basis_for)
    with pytest.raises(ValueError, match="trials"):
        milc.run_trials(plant, DenseBasisILC(J), basis_for, lambda j: refs(1)[0], progress=False)
    with pytest.raises(ValueError, match="theta0"):
        milc.run_trials(plant, DenseNormOptimal(J), None, refs(1), theta0=THETA, progress=False)
    with pytest.raises(ValueError, match="basis_for"):
        milc.run_trials(plant, DenseBasisILC(J), None, refs(1), progress=False)
    with pytest.raises(ValueError, match="theta0"):
        milc.run_trials(plant, DenseBasisILC(J), basis_for, refs(1), theta0=[1.0], progress=False)
    with pytest.raises(ValueError, match="references"):
        milc.run_trials(plant, DenseBasisILC(J), basis_for, [], progress=False)

    class Odd:
        is_basis_learner = True

        def __init__(self):
            self.update = None

    with pytest.raises(TypeError, match="update"):
        milc.run_trials(plant, Odd(), basis_for, refs(1), progress=False)

    class NaNPlant(LiftedPlant):
        def run(self, r, f):
            res = super().run(r, f)
            res.e[3, 1] = np.nan
            return res

    with pytest.raises(ValueError, match="not finite at channel 1, sample 3"):
        milc.run_trials(NaNPlant(J, THETA, basis_for), DenseBasisILC(J), basis_for, refs(1),
                        progress=False)  # fmt: skip


def test_single_reference_instead_of_list():
    J = make_J()
    plant = LiftedPlant(J, THETA, basis_for)
    with pytest.raises(TypeError, match="references"):
        milc.run_trials(plant, DenseBasisILC(J), basis_for, refs(1)[0], progress=False)
