"""Rational basis functions: the inner iteration against a dense NumPy transcription of its
equations, recovery of a rational feedforward, stability handling, bad inputs."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import milc
from milc import reference as R

FS = 1000.0
ORDERS = {
    "vel": (1, [-0.5, 0.0, 0.5]),
    "acc": (2, [1.0, -2.0, 1.0]),
    "jerk": (3, [-0.5, 1.0, 0.0, -1.0, 0.5]),
    "snap": (4, [1.0, -4.0, 6.0, -4.0, 1.0]),
}


# -- dense reference, written from the equations ---------------------------------------------
def stencil_matrix(order: str, n: int, fs: float) -> np.ndarray:
    """(ξ x)[t] = Σ_l c_l x[t + l] as an n×n banded matrix (central differences)."""
    power, c = ORDERS[order]
    half = len(c) // 2
    D = np.zeros((n, n))
    for i, v in enumerate(c):
        D += v * np.eye(n, k=i - half)
    return D * fs**power


def laurent(theta_a: np.ndarray, orders: list[str], fs: float) -> np.ndarray:
    """α_l, l = -2 … 2, of a(q) = 1 + Σ θ_k ξ_k."""
    alpha = np.zeros(5)
    alpha[2] = 1.0
    for th, o in zip(theta_a, orders, strict=True):
        power, c = ORDERS[o]
        half = len(c) // 2
        alpha[2 - half : 3 + half] += th * np.asarray(c) * fs**power
    return alpha


def impulse(poly: np.ndarray, n: int) -> np.ndarray:
    """h(0..n-1) of 1/poly(q⁻¹) by an inverse FFT on a long grid (poly stable)."""
    m = 1 << 16
    H = 1.0 / np.fft.rfft(poly, m)
    return np.fft.irfft(H, m)[:n]


def inverse_matrix(alpha: np.ndarray, n: int) -> np.ndarray:
    """The stable inverse of a(q) on n samples: causal roots forwards, the others backwards
    (each with zero initial conditions), then the shift q^(2 - #inside)."""
    poly = np.trim_zeros(alpha[::-1], "f")
    roots = np.roots(poly)
    inside, outside = roots[np.abs(roots) < 1], roots[np.abs(roots) >= 1]
    toe = lambda h: sum(h[k] * np.eye(n, k=-k) for k in range(n))  # noqa: E731
    Lc = toe(impulse(np.real(np.poly(inside)), n))
    Ua = toe(impulse(np.real(np.poly(1 / outside)), n)).T if outside.size else np.eye(n)
    gain = np.real(poly[0] * np.prod(-outside))
    s = 2 - inside.size
    return np.eye(n, k=s) @ Ua @ Lc / gain


def dense_update(J, Psi, orders, rows_of, theta, e, We, Wf, Wdf, method, iters):
    """The inner iteration of RationalBasisILC, dense (lifted, channel-major)."""
    n, nu, nb = Psi.shape
    Jd = J.to_dense()
    P = Psi.transpose(1, 0, 2).reshape(n * nu, nb)
    na = len(orders)
    # ξ_k on the lifted feedforward: its stencil on its row's block
    Xi = []
    for o, rs in zip(orders, rows_of, strict=True):
        X = np.zeros((n * nu, n * nu))
        for r in rs:
            X[r * n : (r + 1) * n, r * n : (r + 1) * n] = stencil_matrix(o, n, FS)
        Xi.append(X)

    def Rmat(th_a):
        Rm = np.zeros((n * nu, n * nu))
        for r in range(nu):
            mine = [k for k in range(na) if r in rows_of[k]]
            alpha = laurent(th_a[mine], [orders[k] for k in mine], FS)
            Rm[r * n : (r + 1) * n, r * n : (r + 1) * n] = inverse_matrix(alpha, n)
        return Rm

    lift = lambda x: x.T.reshape(-1)  # noqa: E731
    we, wf, wdf = lift(We), lift(Wf), lift(Wdf)
    Rm = Rmat(theta[nb:])
    fj = Rm @ P @ theta[:nb]
    y = lift(e) + Jd @ fj
    cur = theta.copy()

    def cost(th):
        f = Rmat(th[nb:]) @ P @ th[:nb]
        r = y - Jd @ f
        return r @ (we * r) + f @ (wf * f) + (f - fj) @ (wdf * (f - fj))

    iterates = [cur]
    for _ in range(iters):
        Rm = Rmat(cur[nb:])
        fp = Rm @ P @ cur[:nb]
        F = np.column_stack([Rm @ P] + [-Rm @ X @ fp for X in Xi])
        c = fp - F @ cur
        Phi = np.column_stack([Rm @ Jd @ P] + [-Rm @ X @ y for X in Xi])
        Z = Jd @ F if method == "iv" and np.any(F[:, nb:]) else Phi
        M = Z.T @ (we[:, None] * Phi) + F.T @ ((wf + wdf)[:, None] * F)
        eps0 = y + Phi[:, nb:] @ cur[nb:]  # ε(θ) = y + R(A(θ_a) − A(θ_a⁽ⁱ⁾))y − RJΨθ_b
        rhs = Z.T @ (we * eps0) - F.T @ (wf * c) + F.T @ (wdf * (fj - c))
        cur = np.linalg.solve(M, rhs)
        iterates.append(cur)
    # the update returns the iterate of lowest cost (the inner iteration is no descent method)
    costs = [cost(th) for th in iterates]
    best = int(np.argmin(costs))
    if costs[-1] <= costs[best] * (1 + 1e-9):
        best = len(costs) - 1
    return iterates[best], costs


def coupled_lags(rng, nu, n):
    """A nu×nu J of first-order lags, diagonal 0.4 and coupling 0.05, random poles."""
    markov = np.zeros((nu, nu, 30))
    for i in range(nu):
        for j in range(nu):
            markov[i, j] = (0.4 if i == j else 0.05) * rng.uniform(0.5, 0.9) ** np.arange(30)
    return milc.BlockToeplitz(markov, n)


def smooth(rng, n, k):
    """k smooth random signals of n samples at rest near both ends."""
    t = np.linspace(0, 1, n)
    win = np.sin(np.pi * t) ** 4
    out = np.empty((n, k))
    for j in range(k):
        f = rng.uniform(1, 4, 3)
        out[:, j] = win * sum(np.sin(2 * np.pi * fi * t + rng.uniform(0, 6)) for fi in f)
    return out


@pytest.mark.parametrize("method", ["sk", "iv"])
@pytest.mark.parametrize("nu", [1, 2])
def test_inner_iteration_matches_dense(method, nu):
    rng = np.random.default_rng(7 + nu)
    n, nb = 80, 3
    J = coupled_lags(rng, nu, n)
    Psi = smooth(rng, n, nu * nb).reshape(n, nu, nb)
    names = [f"b{k}" for k in range(nb)]
    basis = milc.Basis(Psi, names)
    rows = ["x", "y"][:nu]
    cols = {"a1": {"x": "vel"}, "a2": {"x": "acc"}}
    orders, rows_of = ["vel", "acc"], [[0], [0]]
    if nu == 2:  # a1 shared by both rows
        cols = {"a1": {"x": "vel", "y": "vel"}, "a2": {"x": "acc"}, "a3": {"y": "acc"}}
        orders.append("acc")
        rows_of = [[0, 1], [0], [1]]
    den = milc.Denominator(cols, rows=rows, fs=FS)
    We = rng.uniform(0.5, 2.0, (n, nu))
    Wf = rng.uniform(0.0, 1e-3, (n, nu))
    Wdf = rng.uniform(0.0, 1e-3, (n, nu))
    learner = milc.RationalBasisILC(J, den, We, Wf, Wdf, method=method, inner_iterations=3, tol=0)
    true = np.concatenate([rng.uniform(0.5, 1.5, nb), [2e-3, 2e-5, 1e-5][: len(orders)]])
    theta = true * np.concatenate([rng.uniform(0.8, 1.2, nb), [0.7, 1.3, 0.8][: len(orders)]])
    e = J.apply(learner.feedforward(true, basis) - learner.feedforward(theta, basis))
    e += 1e-3 * rng.standard_normal(e.shape)
    got = learner.update(theta, e, basis)
    assert learner.report.reflected == 0 and learner.report.iterations == 3
    want, costs = dense_update(J, Psi, orders, rows_of, theta, e, We, Wf, Wdf, method, 3)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=0)
    np.testing.assert_allclose(learner.report.costs, costs, rtol=1e-9)
    assert learner.report.best == (
        len(costs) - 1 if costs[-1] <= min(costs) * (1 + 1e-9) else int(np.argmin(costs))
    )


def test_feedforward_matches_dense_noncausal():
    """A denominator with a root outside the unit circle, applied backwards in time."""
    n = 120
    rng = np.random.default_rng(3)
    psi = smooth(rng, n, 1).reshape(n, 1, 1)
    basis = milc.Basis(psi, ["b"])
    den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=FS)
    J = milc.BlockToeplitz([0.0, 1.0], n)
    learner = milc.RationalBasisILC(J, den, unstable="noncausal")
    th = np.array([1.3, -4e-3, 1e-6])  # a1 < 0: roots outside the unit circle
    alpha = laurent(th[1:], ["vel", "acc"], FS)
    assert np.any(np.abs(np.roots(np.trim_zeros(alpha[::-1], "f"))) > 1)
    want = inverse_matrix(alpha, n) @ (psi[:, 0, 0] * 1.3)
    np.testing.assert_allclose(learner.feedforward(th, basis)[:, 0], want, rtol=0, atol=1e-9)


# -- a rational true feedforward -------------------------------------------------------------
def _axis_problem(n=1200):
    axis = milc.plants.two_mass_axis()
    r = R.point_to_point(0.01, 0.06, 0.05, n, axis.fs)
    return axis, r, axis.numerator_basis(r), axis.process_sensitivity(n)


@pytest.mark.parametrize("method", ["sk", "iv"])
def test_recovers_rational_feedforward_exactly(method):
    """e from a true rational feedforward through the model J: θ recovered (≪ 1 %)."""
    axis, r, basis, J = _axis_problem()
    learner = milc.RationalBasisILC(J, axis.denominator(), We=1e6, Wf=1e-12, method=method)
    true = np.asarray(axis.rational_theta)
    e = J.apply(learner.feedforward(true, basis))
    theta = np.zeros(6)
    for _ in range(2):
        theta = learner.update(theta, e - J.apply(learner.feedforward(theta, basis)), basis)
    # exact up to the finite trial's boundary effects (A commuted with J)
    np.testing.assert_allclose(theta, true, rtol=1e-4)


def test_two_mass_axis_learns_its_inverse():
    """On the simulated loop, the learnt θ is the axis' exact inverse within 1 %, and the
    converged error is far below the polynomial basis'."""
    axis, r, basis, J = _axis_problem()
    e0 = axis.run(r).e
    w = 1.0 / np.max(np.abs(e0)) ** 2
    rational = milc.RationalBasisILC(J, axis.denominator(), We=w, Wf=1e-14)
    h = milc.run_trials(axis, rational, axis.numerator_basis, [r] * 4, progress=False)
    assert h.names == axis.rational_theta.names
    np.testing.assert_allclose(h.theta[-1], np.asarray(axis.rational_theta), rtol=0.01)
    poly = milc.BasisILC(J, We=w, Wf=1e-14)
    hp = milc.run_trials(axis, poly, axis.polynomial_basis, [r] * 4, progress=False)
    assert h.max_abs_error[-1, 0] * 100 < hp.max_abs_error[-1, 0]


def test_sk_is_biased_iv_is_optimal():
    """With an error the rational basis cannot cancel, IV's fixed point is the optimum of the
    cost (found independently by SciPy's least squares), SK's is not stationary."""
    from scipy.optimize import least_squares

    axis, r, basis, J = _axis_problem(600)
    true = np.asarray(axis.rational_theta)
    ln = milc.RationalBasisILC(J, axis.denominator(), We=1.0)
    e0 = J.apply(ln.feedforward(true, basis))
    t = np.linspace(-3, 3, e0.shape[0])[:, None]
    e0 += 0.02 * np.max(np.abs(e0)) * np.sin(40 * (t + 3) / 6) * np.exp(-(t**2))

    def residual(th):
        return (e0 - J.apply(ln.feedforward(th, basis))).ravel()

    def gradient_cosines(th):
        F = ln.jacobian(th, basis).columns
        JF = np.stack([J.apply(F[:, :, k])[:, 0] for k in range(F.shape[2])], axis=1)
        res = residual(th)
        return JF.T @ res / (np.linalg.norm(JF, axis=0) * np.linalg.norm(res))

    fixed = {}
    for method in ("sk", "iv"):
        lm = milc.RationalBasisILC(
            J, axis.denominator(), We=1.0, method=method, inner_iterations=50, tol=1e-13
        )
        fixed[method] = lm.update(true, e0 - J.apply(lm.feedforward(true, basis)), basis)
        assert lm.report.converged and lm.report.reflected == 0
    scale = np.abs(true)
    opt = (
        least_squares(
            lambda z: residual(z * scale),
            true / scale,
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
            x_scale="jac",
        ).x
        * scale
    )
    # θ[2] is weakly determined: the costs agree to rounding, θ along that direction less
    cost = {k: float(np.sum(residual(v) ** 2)) for k, v in (*fixed.items(), ("opt", opt))}
    assert cost["iv"] == pytest.approx(cost["opt"], rel=1e-10)
    np.testing.assert_allclose(fixed["iv"], opt, rtol=1e-4)
    assert np.max(np.abs(gradient_cosines(fixed["iv"]))) < 1e-8
    assert np.max(np.abs(gradient_cosines(fixed["sk"]))) > 1e-3
    assert np.sum(residual(fixed["sk"]) ** 2) > np.sum(residual(fixed["iv"]) ** 2)


# -- stability -------------------------------------------------------------------------------
def _unstable_problem(unstable):
    n = 400
    r = R.point_to_point(0.01, 0.1, 0.05, n, FS)
    basis = milc.BasisBuilder(r).add("b1", x="acc_x").add("b2", x="jerk_x").build()
    den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=FS)
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), n)
    learner = milc.RationalBasisILC(J, den, We=1.0, Wf=1e-14, unstable=unstable)
    true = np.array([2.0, 0.01, -2e-3, 1e-5])  # a1 < 0: unstable poles
    e = J.apply(milc.RationalBasisILC(J, den, unstable="noncausal").feedforward(true, basis))
    return learner, basis, true, e


def test_unstable_denominator_reflected():
    learner, basis, true, e = _unstable_problem("reflect")
    theta = learner.update(np.zeros(4), e, basis)
    rep = learner.report
    assert rep.reflected > 0 and rep.stabilised
    assert all(abs(z) < 1 for z in rep.poles[0])
    # reflecting a1 < 0 gives a1 > 0 here (the vel + acc span holds the reflected pair)
    assert theta[2] > 0


def test_unstable_denominator_noncausal_recovered():
    learner, basis, true, e = _unstable_problem("noncausal")
    theta = learner.update(np.zeros(4), e, basis)
    np.testing.assert_allclose(theta, true, rtol=1e-4)
    assert learner.report.reflected == 0
    assert any(abs(z) > 1 for z in learner.report.poles[0])


def test_update_returns_the_iterate_of_lowest_cost():
    """An inner iteration is not a descent method: on a noisy error the SK iterates' costs
    rise after the first; the update returns the cheapest θ, not the last."""
    rng = np.random.default_rng(0)
    n = 400
    r = R.point_to_point(0.01, 0.1, 0.05, n, FS)
    basis = milc.BasisBuilder(r).add("b1", x="acc_x").add("b2", x="jerk_x").build()
    den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=FS)
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), n)
    true = np.array([2.0, 0.01, rng.uniform(-4e-3, 4e-3), rng.uniform(-2e-5, 2e-5)])
    e = J.apply(milc.RationalBasisILC(J, den, unstable="noncausal").feedforward(true, basis))
    e = e + rng.uniform(0, 0.3) * np.max(np.abs(e)) * rng.standard_normal(e.shape)
    learner = milc.RationalBasisILC(J, den, We=1.0, Wf=1e-14, unstable="noncausal", method="sk")
    theta = learner.update(np.zeros(4), e, basis)
    costs = learner.report.costs
    assert costs[-1] > 1.5 * min(costs)  # the iteration moved away from its best
    f = learner.feedforward(theta, basis)
    cost = float(np.sum((e - J.apply(f)) ** 2) + 1e-14 * np.sum(f**2))  # (II.4), f_j = 0
    assert cost == pytest.approx(min(costs), rel=1e-9)
    assert learner.report.best == int(np.argmin(costs))


# -- analysis, report, protocol --------------------------------------------------------------
def test_analyze_linearised_update():
    axis, r, basis, J = _axis_problem(600)
    learner = milc.RationalBasisILC(J, axis.denominator(), We=1e6, Wf=1e-12)
    a = learner.analyze(axis.rational_theta, basis)
    assert a.converges and a.spectral_radius < 1e-3
    tangent = learner.jacobian(axis.rational_theta, basis)
    assert tangent.names == axis.rational_theta.names
    # the tangent columns by finite differences
    th = np.asarray(axis.rational_theta)
    for k in (0, 4, 5):
        d = np.zeros(6)
        d[k] = 1e-6 * abs(th[k])
        fd = (learner.feedforward(th + d, basis) - learner.feedforward(th - d, basis)) / (2 * d[k])
        col = tangent.columns[:, :, k]
        assert np.max(np.abs(fd - col)) < 1e-5 * np.max(np.abs(col))
    # at θ = 0 the denominator's tangent columns vanish: frozen
    assert learner.analyze(np.zeros(6), basis).frozen


def test_report_and_named_theta():
    learner, basis, true, e = _unstable_problem("noncausal")
    assert learner.report is None
    named = learner.update(milc.Theta(np.zeros(4), ["a2", "a1", "b2", "b1"]), e, basis)
    assert isinstance(named, milc.Theta) and named.names == learner.names(basis)
    rep = learner.report
    assert rep.costs[-1] < 1e-9 * rep.costs[0] and rep.converged
    assert len(rep.costs) == rep.iterations + 1 == len(rep.steps) + 1
    with pytest.raises(AttributeError):
        rep.iterations = 3  # type: ignore[misc]
    clone = pickle.loads(pickle.dumps(learner))
    np.testing.assert_allclose(clone.update(np.zeros(4), e, basis), np.asarray(named))


# -- bad input -------------------------------------------------------------------------------
def test_denominator_bad_input():
    with pytest.raises(ValueError, match="order"):
        milc.Denominator({"a": {"x": "pos"}}, rows=["x"], fs=FS)
    with pytest.raises(ValueError, match="unknown row 'y'"):
        milc.Denominator({"a": {"y": "vel"}}, rows=["x"], fs=FS)
    with pytest.raises(TypeError, match="columns"):
        milc.Denominator([("a", "vel")], rows=["x"], fs=FS)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fs"):
        milc.Denominator({"a": {"x": "vel"}}, rows=["x"], fs=0.0)
    with pytest.raises(ValueError, match="column 'a'"):
        milc.Denominator({"a": {}}, rows=["x"], fs=FS)


def test_learner_bad_input():
    learner, basis, true, e = _unstable_problem("noncausal")
    J, den = learner.J, learner.denominator
    with pytest.raises(ValueError, match="method"):
        milc.RationalBasisILC(J, den, method="gn")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unstable"):
        milc.RationalBasisILC(J, den, unstable="reject")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="inner_iterations"):
        milc.RationalBasisILC(J, den, inner_iterations=0)
    with pytest.raises(TypeError, match="inner_iterations"):
        milc.RationalBasisILC(J, den, inner_iterations=2.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tol"):
        milc.RationalBasisILC(J, den, tol=-1.0)
    with pytest.raises(TypeError, match="denominator"):
        milc.RationalBasisILC(J, {"a": {"x": "vel"}})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rows"):
        milc.RationalBasisILC(milc.BlockToeplitz(np.ones((2, 2, 3)), J.n), den)
    with pytest.raises(ValueError, match="ny = 2, nu = 1"):
        milc.RationalBasisILC(milc.BlockToeplitz(np.ones((2, 1, 3)), J.n), den)
    with pytest.raises(ValueError, match="We"):
        milc.RationalBasisILC(J, den, We=np.ones(3))
    with pytest.raises(ValueError, match="Wf"):
        milc.RationalBasisILC(J, den, Wf=-1.0)
    theta = learner.update(np.zeros(4), e, basis)
    before = learner.report
    with pytest.raises(ValueError, match="e"):
        learner.update(theta, e[:-1], basis)
    with pytest.raises(ValueError, match="e"):
        learner.update(theta, np.where(np.arange(e.size).reshape(e.shape) == 5, np.nan, e), basis)
    with pytest.raises(TypeError, match="basis"):
        learner.update(theta, e, basis.columns)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="basis"):
        learner.update(theta, e[:10], milc.Basis(basis.columns[:10], basis.names))
    with pytest.raises(ValueError, match="theta"):
        learner.update(theta[:3], e, basis)
    with pytest.raises(ValueError, match="a1"):
        learner.update({"b1": 1.0, "b2": 0.0, "a2": 0.0, "x": 0.0}, e, basis)
    with pytest.raises(ValueError, match="also denominator names"):
        learner.update(theta, e, milc.Basis(basis.columns, ["b1", "a1"]))
    reflect = milc.RationalBasisILC(J, den)
    with pytest.raises(ValueError, match="outside the unit circle"):
        reflect.update(true, e, basis)
    assert learner.report is before


def test_unexcited_rows_keep_theta():
    """A numerator column that is zero on the trial keeps its θ."""
    n = 300
    r = R.point_to_point(0.01, 0.1, 0.05, n, FS)
    b = milc.BasisBuilder(r).add("b1", x="acc_x").add("zero", x="0*vel_x").build()
    den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"x": "acc"}}, rows=["x"], fs=FS)
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), n)
    ln = milc.RationalBasisILC(J, den, Wf=1e-14)
    e = J.apply(b.columns[:, :, 0] * 2.0)
    theta = ln.update(np.array([0.0, 7.0, 0.0, 0.0]), e, b)
    assert theta[1] == 7.0 and "zero" in ln.report.frozen


def test_denominator_applies_its_filter_and_its_stable_inverse():
    # A(θ_a) x against the dense central-difference filter; A⁻¹ undoes A away from the
    # trial's edges (a root outside the unit circle: the inverse is anti-causal there)
    den = milc.Denominator({"a1": {"x": "vel"}, "a2": {"y": "acc"}}, ["x", "y"], 1000.0)
    rng = np.random.default_rng(3)
    x = rng.standard_normal((600, 2))
    th = np.array([2e-3, 1e-7])
    ax = den.apply(th, x)
    fs = 1000.0
    vel = np.zeros(600)
    vel[1:-1] = (x[2:, 0] - x[:-2, 0]) * fs / 2
    vel[0], vel[-1] = x[1, 0] * fs / 2, -x[-2, 0] * fs / 2
    np.testing.assert_allclose(ax[:, 0], x[:, 0] + th[0] * vel, rtol=1e-12, atol=1e-12)
    back = den.apply(th, den.apply_inverse(th, x))
    np.testing.assert_allclose(back[100:500], x[100:500], atol=1e-9)
    cols = rng.standard_normal((600, 2, 3))  # a stack of basis columns, filtered each
    np.testing.assert_allclose(den.apply(th, cols)[:, :, 1], den.apply(th, cols[:, :, 1]))
    with pytest.raises(ValueError, match="x"):
        den.apply(th, x[:, :1])
    bad = x.copy()
    bad[7, 1] = np.nan
    with pytest.raises(milc.NonFiniteError):
        den.apply_inverse(th, bad)
