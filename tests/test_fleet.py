"""A fleet's θ as the prior and the health check of the next machine: the prior-weighted
basis update against the dense normal equations (tests/dense.py), milc.FleetPrior's robust
estimate against an independent NumPy one, its file, and ``milc fleet`` / ``campaign init
--prior`` with their exit codes."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import stats
from test_campaign import BASIS, FS, N, _markov
from test_ilc import WEIGHT_KINDS, random_problem, rel, weights

import dense as ref
import milc
from milc.cli import main


def spd(rng, k, scale=1.0):
    b = rng.standard_normal((k, k))
    return scale * (b @ b.T + 0.5 * np.eye(k))


def prior_of(names, mean, cov, order=None):
    """A FleetPrior listing the parameters in ``order`` (a permutation of range(k))."""
    order = np.arange(len(names)) if order is None else np.asarray(order)
    return milc.FleetPrior(
        milc.Theta(np.asarray(mean)[order], [names[i] for i in order]), cov[np.ix_(order, order)]
    )


def lifted_psi(basis):
    return basis._lifted.reshape(len(basis.names), -1).T


# -- the prior-weighted update (core) ----------------------------------------------------


@pytest.mark.parametrize("kind", WEIGHT_KINDS)
@pytest.mark.parametrize("w", [1.0, 25.0, 1e-4])
def test_prior_update_matches_the_dense_normal_equations(kind, w):
    rng = np.random.default_rng(3)
    n = 24
    J, Jd, basis = random_problem(rng, n=n, ntheta=5)
    We, Wf, Wdf = (weights(kind, rng, n, 3) for _ in range(3))
    k = len(basis.names)
    mean, cov = rng.standard_normal(k), spd(rng, k, 0.1)
    prior = prior_of(basis.names, mean, cov, order=[3, 1, 4, 0, 2])
    learner = milc.BasisILC(J, We, Wf, Wdf, unexcited="raise", prior=prior, prior_weight=w)
    theta, e = rng.standard_normal(k), rng.standard_normal((n, 3))
    got = learner.update(theta, e, basis)
    Wm = [ref.weight_matrix(x, n, 3) for x in (We, Wf, Wdf)]
    want = ref.prior_basis_update(Jd, lifted_psi(basis), *Wm, theta, ref.lift(e), mean, cov, w)
    assert rel(got, want) < 1e-9
    # the restricted law is the same update when everything is excited
    free = milc.BasisILC(J, We, Wf, Wdf, prior=prior, prior_weight=w)
    assert rel(free.update(theta, e, basis), want) < 1e-9


def test_prior_holds_the_direction_a_task_does_not_excite():
    rng = np.random.default_rng(5)
    n = 24
    J, Jd, basis = random_problem(rng, n=n, ntheta=4)
    cols = np.array(basis.columns)
    cols[:, :, 3] = 0.0  # column c3 does not move on this task
    basis = milc.Basis(cols, basis.names)
    mean, cov = np.array([1.0, -2.0, 0.5, 4.0]), spd(rng, 4, 0.05)
    prior = prior_of(basis.names, mean, cov)
    e = rng.standard_normal((n, 3))
    with pytest.raises(milc.ExcitationError, match="c3"):
        milc.BasisILC(J, 1.0, unexcited="raise").update(np.zeros(4), e, basis)
    got = milc.BasisILC(J, 1.0, unexcited="raise", prior=prior).update(np.zeros(4), e, basis)
    eye = np.eye(3 * n)
    want = ref.prior_basis_update(
        Jd, lifted_psi(basis), eye, 0 * eye, 0 * eye, np.zeros(4), ref.lift(e), mean, cov, 1.0
    )
    assert rel(got, want) < 1e-9
    # held at the prior's conditional mean given the learnt c0..c2
    S = cov
    cond = mean[3] + S[3, :3] @ np.linalg.solve(S[:3, :3], got[:3] - mean[:3])
    assert got[3] == pytest.approx(cond, rel=1e-9)
    # and the freezing law has nothing to freeze: the prior determines c3
    assert milc.BasisILC(J, 1.0, prior=prior).frozen(basis) == []


@pytest.mark.parametrize("unexcited", ["raise", "freeze"])
def test_prior_analysis_is_the_fixed_point_of_the_affine_law(unexcited):
    rng = np.random.default_rng(11)
    n = 24
    J, Jd, basis = random_problem(rng, n=n, ntheta=4)
    J0d = Jd * 1.1  # the true J0 differs from the model
    J0 = milc.BlockToeplitz(np.array(J.markov) * 1.1, n, J.start)
    mean, cov = rng.standard_normal(4), spd(rng, 4, 0.2)
    prior = prior_of(basis.names, mean, cov, order=[2, 0, 3, 1])
    Wf = 0.01
    learner = milc.BasisILC(J, 1.0, Wf, unexcited=unexcited, prior=prior, prior_weight=3.0)
    sr = rng.standard_normal((n, 3))
    an = learner.analyze(basis, true_J=J0, sr=sr)
    eye = np.eye(3 * n)
    th, einf = ref.prior_steady_state(
        J0d, Jd, lifted_psi(basis), eye, Wf * eye, 0 * eye, ref.lift(sr), mean, cov, 3.0
    )
    assert rel(an.theta_inf, th) < 1e-8
    assert rel(ref.lift(an.e_inf), einf) < 1e-8
    Psi = lifted_psi(basis)
    M = ref.excitation_matrix(Jd, Psi, eye, Wf * eye, 0 * eye) + 3.0 * np.linalg.inv(cov)
    T = np.linalg.solve(M, Psi.T @ Jd.T @ Jd @ Psi - Psi.T @ Jd.T @ J0d @ Psi)
    assert rel(an.convergence_matrix, T) < 1e-8
    assert an.converges == (an.convergence_norm < 1)


def test_learning_starts_from_the_prior_mean_and_pickles():
    rng = np.random.default_rng(2)
    J, _, basis = random_problem(rng, n=24, ntheta=3)
    prior = prior_of(basis.names, [0.5, -1.0, 2.0], spd(rng, 3), order=[2, 1, 0])

    class Zero:
        fs, ny, nu = 1000.0, 3, 3

        def run(self, r, f):
            class T:
                e = np.zeros((24, 3))
                y = np.zeros((24, 3))

            return T()

    ref_ = milc.reference.point_to_point([0.01, 0.02, 0.0], 0.01, 0.01, 24, 1000.0)
    learner = milc.BasisILC(J, 1.0, 1e-3, prior=prior, prior_weight=2.0)
    h = milc.run_trials(Zero(), learner, lambda r: basis, [ref_] * 2, progress=False)
    assert np.array_equal(h.theta[0], [0.5, -1.0, 2.0])
    back = pickle.loads(pickle.dumps(learner))
    assert back.prior == prior and back.prior_weight == 2.0
    e = rng.standard_normal((24, 3))
    assert np.array_equal(back.update(h.theta[0], e, basis), learner.update(h.theta[0], e, basis))


def test_bad_priors_are_named_and_change_nothing():
    rng = np.random.default_rng(4)
    J, _, basis = random_problem(rng, n=24, ntheta=3)
    names = basis.names
    with pytest.raises(TypeError, match="prior: expected a milc.FleetPrior"):
        milc.BasisILC(J, prior={"c0": 1.0})
    good = prior_of(names, np.zeros(3), np.eye(3))
    for w in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="prior_weight"):
            milc.BasisILC(J, prior=good, prior_weight=w)
    other = milc.FleetPrior(milc.Theta(np.zeros(3), ["c0", "c1", "x"]), np.eye(3))
    learner = milc.BasisILC(J, prior=other)
    with pytest.raises(
        ValueError, match=r'missing from the basis \["x"\].*not in the prior \["c2"\]'
    ):
        learner.update(np.zeros(3), np.zeros((24, 3)), basis)
    th = milc.Theta(np.zeros(3), names)
    with pytest.raises(ValueError, match="positive definite"):
        milc.FleetPrior(th, np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="positive definite.*no spread"):
        milc.FleetPrior(th, np.ones((3, 3)))
    with pytest.raises(ValueError, match="not symmetric"):
        milc.FleetPrior(th, np.eye(3) + np.triu(np.ones((3, 3)), 1))
    with pytest.raises(ValueError, match="cov"):
        milc.FleetPrior(th, np.eye(2))
    with pytest.raises(ValueError, match="cov"):
        milc.FleetPrior(th, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="c1"):
        good.check({"c0": 0.0, "c1": np.nan, "c2": 0.0})


# -- FleetPrior: the robust estimate and the check ---------------------------------------


def numpy_estimate(x, lam):
    """The estimator of milc.FleetPrior.from_thetas, written independently with NumPy: median,
    MAD and the shrunk winsorised correlation, then one reweighting step (the machines inside
    the 97.5 % χ² ellipsoid; Wilson–Hilferty's quantile)."""
    k = x.shape[1]
    med = np.median(x, axis=0)
    s = stats.median_abs_deviation(x, axis=0, scale="normal")
    u = np.clip((x - med) / s, -2.5, 2.5)
    R = (1 - lam) * np.corrcoef(u, rowvar=False) + lam * np.eye(k)
    np.fill_diagonal(R, 1.0)
    S0 = R * np.outer(s, s)
    d = x - med
    d2 = np.einsum("ij,ij->i", d, np.linalg.solve(S0, d.T).T)
    a = 2 / (9 * k)
    inl = d2 <= k * (1 - a + stats.norm.ppf(0.975) * np.sqrt(a)) ** 3
    C = np.cov(x[inl], rowvar=False)
    sd = np.sqrt(np.diag(C))
    R = (1 - lam) * C / np.outer(sd, sd) + lam * np.eye(k)
    np.fill_diagonal(R, 1.0)
    return x[inl].mean(axis=0), R * np.outer(sd, sd), inl


@pytest.mark.parametrize("lam", [0.0, 0.2, 1.0])
def test_the_robust_estimate_is_a_reweighted_median_mad_and_shrunk_correlation(lam):
    rng = np.random.default_rng(7)
    cov = np.array([[1.0, 0.8, 0.0], [0.8, 1.0, -0.3], [0.0, -0.3, 2.0]])
    x = rng.multivariate_normal([10.0, -3.0, 0.5], cov * 1e-2, size=41)
    x[:3] *= 5.0  # three faulty machines
    names = ["a", "b", "c"]
    p = milc.FleetPrior.from_thetas([milc.Theta(v, names) for v in x], shrinkage=lam)
    centre, c, inl = numpy_estimate(x, lam)
    assert not inl[:3].any() and inl[3:].sum() >= 35  # the faulty machines are dropped
    assert np.allclose(p.mean.values, centre, rtol=1e-13)
    assert np.allclose(p.cov, c, rtol=1e-11, atol=1e-15)
    assert p.machines == 41 and p.shrinkage == lam
    # the faulty machines do not move the centre (one spread is 0.1-0.14), unlike the mean's
    assert np.all(np.abs(p.mean.values - [10.0, -3.0, 0.5]) < 0.06)
    assert np.abs(x.mean(axis=0) - [10.0, -3.0, 0.5])[0] > 2.0
    # a θ given in another order is matched by name
    rev = [milc.Theta(x[0], names)] + [milc.Theta(v[::-1], names[::-1]) for v in x[1:]]
    again = milc.FleetPrior.from_thetas(rev, shrinkage=lam)
    assert again.names == p.names and np.allclose(again.cov, p.cov, rtol=1e-14)


def test_check_z_scores_mahalanobis_and_its_false_alarm_rate():
    rng = np.random.default_rng(1)
    names = ["m", "kv", "k"]
    cov = np.array([[1.0, 0.5, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 0.5]])
    prior = milc.FleetPrior(milc.Theta([1.0, 2.0, 3.0], names), cov)
    th = milc.Theta([2.0, 2.0, 3.5], names)
    res = prior.check(th, false_alarm=0.05)
    d = np.array([1.0, 0.0, 0.5])
    assert res.distance2 == pytest.approx(d @ np.linalg.solve(cov, d), rel=1e-13)
    assert np.allclose(res.z.values, d / np.sqrt(np.diag(cov)))
    # the two tests share α (Šidák): each at 1 − √(1 − α), |z| at 1 − (1 − a)^(1/3) each
    a = 1 - np.sqrt(0.95)
    assert res.threshold == pytest.approx(stats.chi2.ppf(1 - a, 3), rel=1e-12)
    assert res.z_threshold == pytest.approx(stats.norm.ppf(1 - (1 - (1 - a) ** (1 / 3)) / 2))
    assert res.law == "chi2" and prior.calibration is None
    # the rate of false alarms on draws of the prior itself is at most the one asked for
    draws = rng.multivariate_normal([1.0, 2.0, 3.0], cov, size=4000)
    flagged = np.mean([not prior.check(milc.Theta(v, names), false_alarm=0.05).healthy
                       for v in draws])  # fmt: skip
    assert 0.035 < flagged < 0.058
    bad = prior.check(milc.Theta([1.0, 2.0 + 8 * np.sqrt(2.0), 3.0], names))
    assert not bad.healthy and bad.outliers == ("kv",) and "kv: z = +8" in bad.summary()
    with pytest.raises(ValueError, match="false_alarm"):
        prior.check(th, false_alarm=1.0)
    with pytest.raises(ValueError, match="missing"):
        prior.check(milc.Theta([1.0, 2.0], names[:2]))


def test_scaled_prior_is_the_prior_of_the_scaled_parameters():
    """prior.scaled(s) against NumPy: the centre s⊙θ̄ and covariance diag(s)·Σ·diag(s), with
    the same z and d² for s⊙θ as the prior gives θ, and the fleet's estimate carried over."""
    rng = np.random.default_rng(11)
    names = ["m", "kv", "k", "c"]
    x = rng.multivariate_normal([2.0, 0.3, 50.0, -1.0], spd(rng, 4, 0.01), size=30)
    p = milc.FleetPrior.from_thetas([milc.Theta(v, names) for v in x], spec_hash="0" * 16)
    s = np.array([1.03, 0.5, 2.0, 0.97])
    q = p.scaled(s)
    assert q.names == p.names
    assert np.allclose(q.mean.values, s * p.mean.values, rtol=1e-15, atol=0)
    assert np.allclose(q.cov, p.cov * s[:, None] * s[None, :], rtol=1e-15, atol=0)
    assert (q.machines, q.shrinkage, q.calibration, q.spec_hash) == (
        p.machines, p.shrinkage, p.calibration, p.spec_hash)  # fmt: skip
    assert q.thresholds(0.05) == p.thresholds(0.05)
    th = milc.Theta(x[3] * [1.0, 1.4, 0.9, 1.1], names)
    a, b = p.check(th), q.check(milc.Theta(s * th.values, names))
    assert b.distance2 == pytest.approx(a.distance2, rel=1e-10)
    assert np.allclose(b.z.values, a.z.values, rtol=1e-10) and b.outliers == a.outliers
    # a Theta or a mapping is matched by name; the reciprocal undoes it
    assert p.scaled(milc.Theta(s[::-1], names[::-1])) == q
    assert p.scaled(dict(zip(names, s, strict=True))) == q
    back = q.scaled(1 / s)
    assert np.allclose(back.mean.values, p.mean.values, rtol=1e-14)
    assert np.allclose(back.cov, p.cov, rtol=1e-14)


@pytest.mark.parametrize(
    ("factor", "error", "match"),
    [
        ([1.0, 2.0], ValueError, r"factor: expected shape \(3,\)"),
        ([1.0, 0.0, 1.0], ValueError, "factor: expected values > 0, got 0.0 for 'kv'"),
        ([1.0, 1.0, -2.0], ValueError, "got -2.0 for 'k'"),
        ([1.0, np.nan, 1.0], ValueError, "factor .*kv"),
        ([1.0, np.inf, 1.0], ValueError, "factor .*kv"),
        ({"m": 1.0, "kv": 1.0}, ValueError, r"missing \['k'\]"),
        (["a", "b", "c"], TypeError, "factor"),
    ],
)
def test_scaled_prior_refuses_bad_factors(factor, error, match):
    prior = milc.FleetPrior(milc.Theta([1.0, 2.0, 3.0], ["m", "kv", "k"]), np.eye(3))
    with pytest.raises(error, match=match):
        prior.scaled(factor)


def test_the_calibration_is_the_median_leave_one_out_distance_and_sets_the_threshold():
    rng = np.random.default_rng(4)
    names = ["a", "b", "c"]
    cov = np.array([[1.0, 0.6, 0.0], [0.6, 1.0, 0.2], [0.0, 0.2, 0.5]])
    x = rng.multivariate_normal([1.0, -2.0, 0.5], cov, size=15)
    p = milc.FleetPrior.from_thetas([milc.Theta(v, names) for v in x])
    loo = []
    for i in range(len(x)):
        c, s, _ = numpy_estimate(np.delete(x, i, axis=0), 0.2)
        d = x[i] - c
        loo.append(d @ np.linalg.solve(s, d))
    assert p.calibration == pytest.approx(np.median(loo), rel=1e-10)
    # Hotelling's law for a new machine (F with ν = m − nθ), scaled to the median; Šidák
    k, m, alpha = 3, 15, 0.01
    a = 1 - np.sqrt(1 - alpha)
    scale = np.median(loo) / (k * stats.f.median(k, m - k))
    want = scale * k * stats.f.ppf(1 - a, k, m - k)
    zt = np.sqrt(1 + 1 / m) * stats.t.ppf(1 - (1 - (1 - a) ** (1 / k)) / 2, m - 1)
    res = p.check(milc.Theta(x[0], names), false_alarm=alpha)
    assert res.threshold == pytest.approx(want, rel=1e-10)
    assert res.z_threshold == pytest.approx(zt, rel=1e-10)
    assert res.law == "F (leave-one-out)" and p.thresholds(alpha) == (
        res.threshold, res.z_threshold, res.law)  # fmt: skip
    # too few machines for the F law (m <= nθ) or to leave one out: the χ² law
    few = milc.FleetPrior.from_thetas([milc.Theta(v, names) for v in x[:3]])
    assert few.calibration is None and few.check(milc.Theta(x[0], names)).law == "chi2"
    with pytest.raises(ValueError, match="calibration: expected a finite value > 0"):
        milc.FleetPrior(p.mean, p.cov, machines=15, calibration=-1.0)
    with pytest.raises(ValueError, match="more machines than parameters"):
        milc.FleetPrior(p.mean, p.cov, machines=3, calibration=2.0)
    # one parameter: more machines than it, yet too few to leave one out
    one = milc.Theta([1.0], ["m"])
    with pytest.raises(ValueError, match="and than 3, got machines=3"):
        milc.FleetPrior(one, [[1.0]], machines=3, calibration=2.0)
    assert milc.FleetPrior(one, [[1.0]], machines=4, calibration=2.0).calibration == 2.0
    with pytest.raises(TypeError, match="calibration"):
        milc.FleetPrior(p.mean, p.cov, machines=15, calibration="2")
    with pytest.raises(ValueError, match="false_alarm"):
        p.thresholds(0.0)
    again = pickle.loads(pickle.dumps(p))
    assert again == p and again.calibration == p.calibration


def test_false_alarms_of_healthy_machines_not_in_the_prior_are_the_rate_asked_for():
    # many fleets of 20 machines of one normal law; healthy new machines drawn from it
    rng = np.random.default_rng(3)
    names = ["a", "b", "c", "d"]
    cov = np.array([[1, 0.8, 0, 0], [0.8, 1, 0.3, 0], [0, 0.3, 1, -0.5], [0, 0, -0.5, 1.0]])
    calibrated, known = [], []
    for _ in range(20):
        x = rng.multivariate_normal(np.zeros(4), cov, size=20)
        p = milc.FleetPrior.from_thetas([milc.Theta(v, names) for v in x])
        chi2 = milc.FleetPrior(p.mean, p.cov, machines=20)  # the χ² law: Σ taken as known
        for v in rng.multivariate_normal(np.zeros(4), cov, size=60):
            calibrated.append(not p.check(milc.Theta(v, names), false_alarm=0.05).healthy)
            known.append(not chi2.check(milc.Theta(v, names), false_alarm=0.05).healthy)
    assert 0.025 < np.mean(calibrated) < 0.07
    assert np.mean(known) > np.mean(calibrated) + 0.02  # χ² is too tight for 20 machines


def test_each_fault_kind_is_detected_on_the_identification_move():
    from milc.experiments import fleet_prior as fp
    from milc.experiments import load_config
    from milc.wirebonder import basis_names, population

    cfg = load_config(None)
    rng = np.random.default_rng(0)
    machines = population(46, seed=1)
    names = list(basis_names("psi3"))

    def learnt(prior, params):
        return milc.Theta(fp.prior_machine(cfg, prior, "move", params, rng)["theta"], names)

    prior = milc.FleetPrior.from_thetas([learnt(None, p) for p in machines[:40]])
    new = machines[40:]
    for p in new[:3]:
        assert prior.check(learnt(prior, p), false_alarm=0.05).healthy
    for i, axis in enumerate("xyz"):
        res = prior.check(learnt(prior, fp.with_fault(new[i], fp.FAULTS[0], i)), false_alarm=0.05)
        assert res.outliers[0] == f"kv{axis}", res.summary()
    for i in (3, 4):
        res = prior.check(learnt(prior, fp.with_fault(new[i], fp.FAULTS[2], i)), false_alarm=0.05)
        assert not res.healthy and res.outliers[0].startswith("kgamma"), res.summary()


def test_commissioning_factors_put_theta_per_unit_of_force():
    """The study's θ per unit of force: two machines that differ only in their motor
    constants (±3 %) learn masses m/K 6 % apart, and the same masses once each θ is
    multiplied by its measured factors on the axis its force feeds (Z for the coupling
    terms); a machine learning with the prior rescaled by its own factors starts nearer its
    θ than with the prior unscaled, and that nearer than with the factors inverted."""
    from milc.experiments import fleet_prior as fp
    from milc.experiments import load_config
    from milc.experiments.fleet import worker_context
    from milc.wirebonder import PRESETS, population

    cfg = load_config(None, quick=True)
    ctx = worker_context(cfg)
    nominal = ctx.plant()
    axis = fp.force_axes(ctx, nominal, ctx.reference(nominal))
    rows = {"fx": 0, "fy": 1, "fz": 2}
    for k, col in enumerate(PRESETS["psi3"].columns):
        on = {rows[r] for r, _ in col.terms}
        assert axis[k] == (on.pop() if len(on) == 1 else 2), col.name
    base = population(1, seed=3)[0]
    a = base.replace(kx_mismatch=0.03, ky_mismatch=-0.03, kz_mismatch=0.03)
    b = base.replace(kx_mismatch=-0.03, ky_mismatch=0.03, kz_mismatch=-0.03)
    g = fp.motor_factors([a, b], 0.0, np.random.default_rng(0))
    assert np.array_equal(g, [[1.03, 0.97, 1.03], [0.97, 1.03, 0.97]])
    noisy = fp.motor_factors([a] * 2000, 0.003, np.random.default_rng(0))
    assert np.allclose(np.std(noisy / g[0], axis=0), 0.003, rtol=0.1)
    rng = np.random.default_rng(0)
    th = [fp.prior_machine(cfg, None, "task", p, rng)["theta"] for p in (a, b)]
    force = [t * gi[axis] for t, gi in zip(th, g, strict=True)]
    names = list(PRESETS["psi3"].names)
    masses = [names.index(n) for n in ("m1+m2+m3", "m2+m3", "I")]
    assert np.all(np.abs(th[0][masses] / th[1][masses] - 1) > 0.05)
    assert np.all(np.abs(force[0][masses] / force[1][masses] - 1) < 0.01)
    prior = milc.FleetPrior(milc.Theta(force[1], names), np.diag((0.02 * force[1]) ** 2))
    first = [fp.prior_machine(cfg, prior, "task", (a, s), np.random.default_rng(1))["error"][0]
             for s in (g[0][axis], np.ones(len(names)), 1 / g[0][axis])]  # fmt: skip
    assert np.all(first[0] < first[1]) and np.all(first[1] < first[2]), first


def test_too_few_machines_or_no_spread_are_refused():
    names = ["a", "b"]
    with pytest.raises(ValueError, match="at least 3 machines"):
        milc.FleetPrior.from_thetas([milc.Theta([1.0, 2.0], names)] * 2)
    same = [milc.Theta([1.0, float(i)], names) for i in range(5)]
    with pytest.raises(ValueError, match='"a" has no spread'):
        milc.FleetPrior.from_thetas(same)
    with pytest.raises(ValueError, match="shrinkage"):
        milc.FleetPrior.from_thetas(same, shrinkage=1.5)
    with pytest.raises(ValueError, match="thetas\\[1\\]"):
        milc.FleetPrior.from_thetas([same[0], milc.Theta([1.0], ["a"]), same[2]])


def test_prior_file_round_trip_and_damage(tmp_path):
    rng = np.random.default_rng(0)
    names = ["m", "kv"]
    p = milc.FleetPrior.from_thetas(
        [milc.Theta(v, names) for v in rng.normal([1.0, 0.1], 0.01, (20, 2))],
        spec_hash="0123456789abcdef",
    )
    f = tmp_path / "fleet.prior"
    p.save(f)
    body = json.loads(f.read_text())
    assert body["format"] == "milc-fleet-prior" and body["version"] == 2
    assert body["estimator"]["centre"] == "median" and body["machines"] == 20
    assert body["calibration"]["leave_one_out_median_d2"] == p.calibration
    assert milc.FleetPrior.load(f) == p
    # a version 1 file (no calibration) is read as a prior without one: the χ² law
    v1 = {k: v for k, v in body.items() if k not in ("sha256", "calibration")}
    f.write_text(json.dumps(dict(v1, version=1)))
    old = milc.FleetPrior.load(f)
    assert old.calibration is None and np.array_equal(old.cov, p.cov)
    assert old.check(p.mean).law == "chi2" and p.check(p.mean).law == "F (leave-one-out)"
    f.write_text(json.dumps(dict(v1, version=2, calibration={"leave_one_out_median_d2": -1.0})))
    with pytest.raises(ValueError, match="calibration"):
        milc.FleetPrior.load(f)
    body["mean"][0] = 2.0
    f.write_text(json.dumps(body))
    with pytest.raises(ValueError, match="SHA-256"):
        milc.FleetPrior.load(f)
    body.pop("sha256")
    body["version"] = 3
    f.write_text(json.dumps(body))
    with pytest.raises(ValueError, match="newer"):
        milc.FleetPrior.load(f)
    body["version"] = 1
    body["cov"] = [[1.0, 2.0], [2.0, 1.0]]
    f.write_text(json.dumps(body))
    with pytest.raises(ValueError, match="positive definite"):
        milc.FleetPrior.load(f)
    f.write_text("{")
    with pytest.raises(ValueError, match="not JSON"):
        milc.FleetPrior.load(f)


# -- campaigns and the CLI -----------------------------------------------------------------


def _fleet_files(tmp_path, m=12, seed=0):
    """``m`` campaigns whose θ scatter around [2, 0.3, 1.5] (no trial run yet: θ = θ0)."""
    rng = np.random.default_rng(seed)
    J = milc.BlockToeplitz(_markov(), N)
    paths = []
    for i, th in enumerate(rng.normal([2.0, 0.3, 1.5], [0.02, 0.01, 0.03], (m, 3))):
        p = tmp_path / f"m{i}.milc"
        milc.Campaign.create(p, J, BASIS, fs=FS, We=[1e6, 2e6], Wf=1e-9, theta0=th)
        paths.append(p)
    return J, paths


def test_from_campaigns_checks_the_basis_and_campaigns_learn_with_a_prior(tmp_path):
    J, paths = _fleet_files(tmp_path)
    prior = milc.FleetPrior.from_campaigns(paths)
    spec = milc.Campaign.open(paths[0]).spec
    assert prior.spec_hash == milc.spec_hash(spec) and prior.machines == len(paths)
    other = dict(BASIS, columns={**BASIS["columns"], "kvy": {"y": "vel_y"}})
    odd = tmp_path / "odd.milc"
    milc.Campaign.create(odd, J, other, fs=FS)
    with pytest.raises(ValueError, match="odd.milc: learns the basis with hash"):
        milc.FleetPrior.from_campaigns([*paths[:3], odd])
    with pytest.raises(ValueError, match="a prior of the basis with hash"):
        milc.Campaign.create(tmp_path / "x.milc", J, other, fs=FS, prior=prior)
    c = milc.Campaign.create(tmp_path / "new.milc", J, BASIS, fs=FS, We=[1e6, 2e6], Wf=1e-9,
                             prior=prior, prior_weight=0.5)  # fmt: skip
    assert np.array_equal(c.theta.values, prior.mean.values)
    back = milc.Campaign.open(c.path)
    assert back.prior == prior and back.learner.prior_weight == 0.5


def test_cli_fleet_summarize_check_and_campaign_init_with_a_prior(tmp_path):
    J, paths = _fleet_files(tmp_path)
    runner = CliRunner()
    out = tmp_path / "fleet.prior"
    res = runner.invoke(main, ["fleet", "summarize", *map(str, paths), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "from 12 machines" in res.output and out.exists()
    prior = milc.FleetPrior.load(out)
    res = runner.invoke(main, ["fleet", "check", str(paths[0]), "--prior", str(out)])
    assert res.exit_code == 0 and "healthy" in res.output, res.output
    worn = tmp_path / "worn.milc"
    th = prior.mean.values * [1.0, 3.0, 1.0]  # kvx three times its siblings'
    milc.Campaign.create(worn, J, BASIS, fs=FS, theta0=th)
    res = runner.invoke(main, ["fleet", "check", str(worn), "--prior", str(out)])
    assert res.exit_code == 3, res.output
    assert "outlier" in res.output and "kvx: z = +" in res.output and "mx" not in res.output
    # bad input: exit 2, naming the file
    (tmp_path / "bad.prior").write_text("{}")
    res = runner.invoke(main, ["fleet", "check", str(worn), "--prior", str(tmp_path / "bad.prior")])
    assert res.exit_code == 2 and "bad.prior: not a prior file" in res.output
    res = runner.invoke(main, ["fleet", "summarize", str(paths[0]), "--out", str(out)])
    assert res.exit_code == 2 and "at least 3 machines" in res.output
    # campaign init --prior
    np.savez(tmp_path / "model.npz", markov=_markov(), fs=FS, n=N, start=0)
    toml = "".join(
        f'[columns.{c}]\n{ax} = "{term}"\n'
        for c, row in BASIS["columns"].items()
        for ax, term in row.items()
    )
    (tmp_path / "basis.toml").write_text(toml)
    init = ["campaign", "init", str(tmp_path / "p.milc"), "--model", str(tmp_path / "model.npz"),
            "--basis", str(tmp_path / "basis.toml"), "--prior", str(out)]  # fmt: skip
    res = runner.invoke(main, [*init, "--prior-weight", "2"])
    assert res.exit_code == 0, res.output
    c = milc.Campaign.open(tmp_path / "p.milc")
    assert c.prior == prior and c.learner.prior_weight == 2.0
    assert np.array_equal(c.theta.values, prior.mean.values)
    res = runner.invoke(main, [*init, "--force", "--prior-weight", "-1"])
    assert res.exit_code == 2 and "prior_weight" in res.output


def test_the_studys_binomial_tail_is_the_sum_of_the_terms():
    from math import comb

    from milc.experiments.fleet_prior import at_least

    for k, n, p in ((0, 40, 0.05), (3, 40, 0.05), (40, 40, 0.05), (7, 20, 0.3)):
        ref = sum(comb(n, j) * p**j * (1 - p) ** (n - j) for j in range(k, n + 1))
        assert at_least(k, n, p) == pytest.approx(ref, rel=1e-12, abs=1e-300)


def test_shift_length_is_the_mahalanobis_length_against_the_builds():
    """δᵀΣ⁻¹δ on the sample covariance where it is regular; an exact duplicate column keeps
    it finite for a shift that moves both copies alike and ∞ for one that splits them; a
    column without spread makes any shift on it ∞ and none on it harmless."""
    from milc.experiments.fleet_prior import shift_length

    rng = np.random.default_rng(0)
    x = rng.standard_normal((500, 3)) @ np.array([[1.0, 0.5, 0], [0, 2.0, 0.3], [0, 0, 0.1]])
    d = np.array([0.3, -1.0, 0.05])
    ref = d @ np.linalg.solve(np.cov(x, rowvar=False), d)
    assert shift_length(x, d) == pytest.approx(ref, rel=1e-9)
    dup = np.column_stack([x, x[:, 0]])
    assert shift_length(dup, np.append(d, d[0])) == pytest.approx(ref, rel=1e-9)
    assert shift_length(dup, np.append(d, d[0] + 0.1)) == np.inf
    fixed = np.column_stack([x, np.full(500, 7.0)])
    assert shift_length(fixed, np.append(d, 0.0)) == pytest.approx(ref, rel=1e-9)
    assert shift_length(fixed, np.append(d, 0.01)) == np.inf
    none = np.full((10, 2), 3.0)  # nothing spreads: no shift is 0, any shift ∞
    assert shift_length(none, np.zeros(2)) == 0.0 and shift_length(none, [0.1, 0.0]) == np.inf


def test_the_bond_head_mass_moves_theta_as_a_build_does():
    """In (A.1) m3 enters Ψ3's θ only through m2 + m3, m3·b32y, m3·b32z and I: +10 % on m3
    gives exactly the θ of a healthy build with m2 + 0.1·m3, b32 × 1.1 and I3xx − 0.11·m3·b²,
    so the builds' own θ bound its detection below the carriages' masses'."""
    from milc.experiments import fleet_prior as fp
    from milc.wirebonder import AB383_LIKE, WireBonder, population

    p = population(1, seed=3)[0]
    b2 = p.b32y**2 + p.b32z**2
    same = p.replace(m2=p.m2 + 0.1 * p.m3, b32y=1.1 * p.b32y, b32z=1.1 * p.b32z,
                     i3xx=p.i3xx - 0.11 * p.m3 * b2)  # fmt: skip
    faulty = fp.with_fault(p, fp.FAULTS[1], 2)
    a, b = (WireBonder(q, fidelity="realistic").true_theta("psi3") for q in (faulty, same))
    assert np.allclose(a, b, rtol=1e-12, atol=0)
    assert not np.allclose(a, WireBonder(p, fidelity="realistic").true_theta("psi3"))
    ceil = fp.build_ceilings(AB383_LIKE, 300, 0, 0.05)
    mass = ceil[fp.FAULTS[1]]
    assert set(mass) == {"m1", "m2", "m3"}
    assert mass["m3"][0] < 0.5 * min(mass["m1"][0], mass["m2"][0])
    assert mass["m3"][1] < 0.9 < min(mass["m1"][1], mass["m2"][1])
    assert mass["m3"][1] == pytest.approx(fp.best_detection(mass["m3"][0], 0.05))
    assert all(best > 0.99 for f in (fp.FAULTS[0], fp.FAULTS[2]) for _, best in ceil[f].values())


def _commissioned_files(tmp_path, m=12, seed=1):
    """``m`` campaigns whose θ in common units scatter around [2, 0.3, 1.5], each learnt in
    its own units (θ / its factors on rows x and y) and keeping its factors."""
    rng = np.random.default_rng(seed)
    J = milc.BlockToeplitz(_markov(), N)
    common = rng.normal([2.0, 0.3, 1.5], [0.02, 0.01, 0.03], (m, 3))
    gains = rng.normal(1.0, 0.03, (m, 2))
    paths = []
    for i, (th, (gx, gy)) in enumerate(zip(common, gains, strict=True)):
        p = tmp_path / f"c{i}.milc"
        milc.Campaign.create(p, J, BASIS, fs=FS, We=[1e6, 2e6], Wf=1e-9,
                             theta0=th / [gx, gx, gy], factors={"x": gx, "y": gy})  # fmt: skip
        paths.append(p)
    return J, paths, common


def test_campaigns_with_commissioning_factors_learn_and_are_checked_in_the_fleets_units(
    tmp_path,
):
    """A fleet's campaigns that keep their commissioning factors give the prior of θ ⊙ s;
    a new machine with factors learns with that prior rescaled to it (from θ̄ / s), keeps
    the factors across open, and is checked in the fleet's units (healthy), where its θ as
    learnt, 1.5× off on x, is an outlier; campaigns with and without factors do not mix."""
    J, paths, common = _commissioned_files(tmp_path)
    prior = milc.FleetPrior.from_campaigns(paths)
    want = milc.FleetPrior.from_thetas([milc.Theta(v, ["mx", "kvx", "my"]) for v in common])
    assert np.allclose(prior.mean.values, want.mean.values, rtol=1e-12)
    assert np.allclose(prior.cov, want.cov, rtol=1e-9)
    s = {"x": 1.5, "y": 0.9}
    per_theta = np.array([1.5, 1.5, 0.9])
    new = tmp_path / "new.milc"
    c = milc.Campaign.create(new, J, BASIS, fs=FS, We=[1e6, 2e6], Wf=1e-9, prior=prior,
                             factors=s)  # fmt: skip
    assert np.allclose(c.theta.values, prior.mean.values / per_theta, rtol=1e-14)
    back = milc.Campaign.open(new)
    assert back.prior == prior and back.factors.as_dict() == {"mx": 1.5, "kvx": 1.5, "my": 0.9}
    mine = back.learner.prior
    assert np.allclose(mine.mean.values, prior.mean.values / per_theta, rtol=1e-14)
    assert np.allclose(mine.cov, prior.cov / np.outer(per_theta, per_theta), rtol=1e-12)
    assert np.allclose(back.fleet_theta.values, prior.mean.values, rtol=1e-14)
    head = back.summary().splitlines()
    assert "prior of 12 machines, weight 1" in head
    assert "commissioning factors: mx=1.5, kvx=1.5, my=0.9" in head
    assert prior.check(back.fleet_theta).healthy and not prior.check(back.theta).healthy
    runner = CliRunner()
    out = tmp_path / "fleet.prior"
    prior.save(out)
    res = runner.invoke(main, ["fleet", "check", str(new), "--prior", str(out)])
    assert res.exit_code == 0 and "healthy" in res.output, res.output
    (tmp_path / "plain").mkdir()
    _, plain = _fleet_files(tmp_path / "plain")
    with pytest.raises(ValueError, match=r"m0\.milc: has none, .*c0\.milc has commissioning"):
        milc.FleetPrior.from_campaigns([*paths[:3], plain[0]])


def test_factors_rescale_a_prior_that_lists_theta_in_another_order(tmp_path):
    """The machine's prior is the fleet's rescaled parameter by parameter, by name: a prior
    listing θ in another order than the basis gets each factor on its own parameter."""
    J = milc.BlockToeplitz(_markov(), N)
    names = ["mx", "kvx", "my"]
    prior = prior_of(names, [2.0, 0.3, 1.5], np.diag([0.04, 0.01, 0.09]), order=[2, 0, 1])
    assert list(prior.names) == ["my", "mx", "kvx"]
    s = {"mx": 2.0, "kvx": 10.0, "my": 0.5}
    c = milc.Campaign.create(tmp_path / "p.milc", J, BASIS, fs=FS, prior=prior, factors=s)
    want = {"mx": 1.0, "kvx": 0.03, "my": 3.0}
    assert c.theta.as_dict() == pytest.approx(want, rel=1e-14)
    assert c.fleet_theta.as_dict() == pytest.approx({"mx": 2.0, "kvx": 0.3, "my": 1.5})
    mine = milc.Campaign.open(c.path).learner.prior
    assert mine.mean.as_dict() == pytest.approx(want, rel=1e-14)
    sd = dict(zip(mine.names, np.sqrt(np.diag(mine.cov)), strict=True))
    assert sd == pytest.approx({"mx": 0.1, "kvx": 0.01, "my": 0.6}, rel=1e-12)


@pytest.mark.parametrize(
    ("factors", "error", "match"),
    [
        ({"x": 1.0}, ValueError, r"none for column 'my' \(it drives row 'y'; name it\)"),
        ({"x": 1.0, "y": 1.0, "z": 1.0}, ValueError, "'z' is neither a θ name"),
        ({"x": -1.0, "y": 1.0}, ValueError, r"factors\['x'\]: expected a positive number"),
        ({"x": float("nan"), "y": 1.0}, ValueError, r"factors\['x'\]"),
        ({"x": "1", "y": 1.0}, TypeError, r"factors\['x'\]"),
        ([1.0, 1.0, 1.0], TypeError, "factors: expected a milc.Theta or a mapping"),
    ],
)
def test_bad_commissioning_factors_are_named_and_write_nothing(tmp_path, factors, error, match):
    J = milc.BlockToeplitz(_markov(), N)
    with pytest.raises(error, match=match):
        milc.Campaign.create(tmp_path / "a.milc", J, BASIS, fs=FS, factors=factors)
    assert not (tmp_path / "a.milc").exists()


def test_a_column_on_several_rows_takes_the_factor_named_for_it(tmp_path):
    J = milc.BlockToeplitz(_markov(), N)
    both = {"columns": {"mx": {"x": "acc_x"}, "c": {"x": "acc_y", "y": "acc_x"}}}
    with pytest.raises(ValueError, match=r"none for column 'c' \(it drives rows \['x', 'y'\]"):
        milc.Campaign.create(tmp_path / "a.milc", J, both, fs=FS, factors={"x": 1.1, "y": 1.2})
    c = milc.Campaign.create(tmp_path / "a.milc", J, both, fs=FS, theta0=[1.0, 2.0],
                             factors={"x": 1.1, "y": 1.2, "c": 1.2, "mx": 1.3})  # fmt: skip
    assert c.factors.as_dict() == {"mx": 1.3, "c": 1.2}
    assert c.fleet_theta.as_dict() == pytest.approx({"mx": 1.3, "c": 2.4})


def test_a_schema_4_campaign_reads_without_factors_and_hand_edited_factors_are_checked(tmp_path):
    from milc import _store

    J = milc.BlockToeplitz(_markov(), N)
    p = tmp_path / "a.milc"
    milc.Campaign.create(p, J, BASIS, fs=FS, theta0=[2.0, 0.3, 1.5], factors={"x": 2, "y": 3})
    m, arrays = _store.read_store(p)
    assert m["factors"] == [2.0, 2.0, 3.0]
    old = {k: v for k, v in m.items() if k not in ("factors", "sha256")}
    _store.write_store(p, dict(old, schema=4), arrays)
    c = milc.Campaign.open(p)
    assert c.factors is None and c.fleet_theta == c.theta
    for bad, match in (([2.0, 2.0], "factors: expected 3 numbers"),
                       ([2.0, 0.0, 3.0], r"factors\[1\]: expected a positive"),
                       ([2.0, "x", 3.0], r"factors\[1\]: expected a finite number")):  # fmt: skip
        _store.write_store(p, dict(old, factors=bad), arrays)
        with pytest.raises(milc.CampaignFileError, match=match):
            milc.Campaign.open(p)


def test_cli_campaign_init_keeps_the_factors_file(tmp_path):
    _, paths, _ = _commissioned_files(tmp_path, m=6)
    runner = CliRunner()
    out = tmp_path / "fleet.prior"
    res = runner.invoke(main, ["fleet", "summarize", *map(str, paths), "--out", str(out)])
    assert res.exit_code == 0, res.output
    np.savez(tmp_path / "model.npz", markov=_markov(), fs=FS, n=N, start=0)
    toml = "".join(f'[columns.{c}]\n{ax} = "{term}"\n'
                   for c, row in BASIS["columns"].items() for ax, term in row.items())  # fmt: skip
    (tmp_path / "basis.toml").write_text(toml)
    (tmp_path / "k.toml").write_text("x = 1.25\ny = 0.8\n")
    init = ["campaign", "init", str(tmp_path / "p.milc"), "--model", str(tmp_path / "model.npz"),
            "--basis", str(tmp_path / "basis.toml"), "--prior", str(out)]  # fmt: skip
    res = runner.invoke(main, [*init, "--factors", str(tmp_path / "k.toml")])
    assert res.exit_code == 0, res.output
    c = milc.Campaign.open(tmp_path / "p.milc")
    prior = milc.FleetPrior.load(out)
    assert c.factors.as_dict() == {"mx": 1.25, "kvx": 1.25, "my": 0.8}
    assert np.allclose(c.theta.values, prior.mean.values / [1.25, 1.25, 0.8], rtol=1e-14)
    (tmp_path / "k.toml").write_text("x = 1.25\n")
    res = runner.invoke(main, [*init, "--force", "--factors", str(tmp_path / "k.toml")])
    assert res.exit_code == 2 and "none for column 'my'" in res.output, res.output
    res = runner.invoke(main, [*init, "--force", "--factors", str(tmp_path / "none.toml")])
    assert res.exit_code == 2 and "none.toml" in res.output, res.output
