"""Learning laws (II.4–II.14) and their analysis (IV.6–IV.12, V.1) against tests/reference.py."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import dense as ref
import milc

RTOL = 1e-9


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def random_markov(rng, ny=3, nu=3, L=15, coupling=0.3):
    """A decaying random 3×3 response (non-causal part when used with start < 0)."""
    k = np.arange(L)
    m = rng.standard_normal((ny, nu, L)) * np.exp(-np.abs(k - L // 3) / 3.0)
    for i in range(ny):
        for j in range(nu):
            if i != j:
                m[i, j] *= coupling
    return m


def random_problem(rng, n=24, ntheta=5, start=-5, L=15):
    markov = random_markov(rng, L=L)
    J = milc.BlockToeplitz(markov, n, start)
    Jd = ref.toeplitz_dense(markov, n, start)
    cols = rng.standard_normal((n, 3, ntheta))
    basis = milc.Basis(cols, [f"c{k}" for k in range(ntheta)])
    return J, Jd, basis


def weights(kind, rng, n, c, scale=1.0):
    if kind == "scalar":
        return scale * 0.7
    if kind == "channel":
        return scale * rng.uniform(0.2, 2.0, c)
    return scale * rng.uniform(0.2, 2.0, (n, c))


WEIGHT_KINDS = ["scalar", "channel", "sample"]


@pytest.mark.parametrize("kind", WEIGHT_KINDS)
@pytest.mark.parametrize("seed", [0, 1])
def test_basis_update_and_gains_match_reference(kind, seed):
    rng = np.random.default_rng(seed)
    n = 24
    J, Jd, basis = random_problem(rng, n=n)
    We = weights(kind, rng, n, 3)
    Wf = weights(kind, rng, n, 3, 1e-2)
    Wdf = weights(kind, rng, n, 3, 0.3)
    ilc = milc.BasisILC(J, We=We, Wf=Wf, Wdf=Wdf)
    theta = rng.standard_normal(basis.ntheta)
    e = rng.standard_normal((n, 3))
    Wem, Wfm, Wdfm = (ref.weight_matrix(w, n, 3) for w in (We, Wf, Wdf))
    Psi = basis.lifted()
    want = ref.basis_update(Jd, Psi, Wem, Wfm, Wdfm, theta, ref.lift(e))
    got = ilc.update(theta, e, basis)
    assert rel(got, want) <= RTOL
    Q, L = ilc.gains(basis)
    Qr, Lr = ref.basis_gains(Jd, Psi, Wem, Wfm, Wdfm)
    assert Q.shape == (5, 5) and L.shape == (5, n * 3)
    assert rel(Q, Qr) <= RTOL and rel(L, Lr) <= RTOL


@pytest.mark.parametrize("kind", WEIGHT_KINDS)
def test_analysis_matches_reference(kind):
    rng = np.random.default_rng(7)
    n = 20
    J, Jd, basis = random_problem(rng, n=n)
    markov0 = J.markov * (1 + 0.2 * rng.standard_normal(J.markov.shape))
    J0 = milc.BlockToeplitz(markov0, n, J.start)
    J0d = ref.toeplitz_dense(markov0, n, J.start)
    We, Wf, Wdf = weights(kind, rng, n, 3), weights(kind, rng, n, 3, 0.05), weights(kind, rng, n, 3)
    ilc = milc.BasisILC(J, We, Wf, Wdf)
    Wem, Wfm, Wdfm = (ref.weight_matrix(w, n, 3) for w in (We, Wf, Wdf))
    Psi = basis.lifted()
    Q, L = ref.basis_gains(Jd, Psi, Wem, Wfm, Wdfm)
    sr = rng.standard_normal((n, 3))
    for true_J, true_d in ((None, Jd), (J0, J0d)):
        an = ilc.analyze(basis, true_J=true_J, sr=sr)
        T = ref.convergence_matrix(Q, L, true_d, Psi)
        A = ref.excitation_matrix(Jd, Psi, Wem, Wfm, Wdfm)
        assert rel(an.convergence_matrix, T) <= RTOL
        norm = ref.scaled_convergence_norm(T, A)
        assert an.convergence_norm == pytest.approx(norm, rel=RTOL)
        assert an.spectral_radius == pytest.approx(max(abs(np.linalg.eigvals(T))), rel=1e-8)
        assert an.converges == (norm < 1)
        sv = np.linalg.svd(A, compute_uv=False)
        d = 1 / np.sqrt(np.diag(A))  # the equilibrated A_s = D A D has a unit diagonal
        sv_s = np.linalg.svd(d[:, None] * A * d, compute_uv=False)
        assert rel(an.singular_values, sv_s) <= RTOL
        assert an.scaled_cond == pytest.approx(sv_s[0] / sv_s[-1], rel=1e-8)
        assert an.cond == pytest.approx(sv[0] / sv[-1], rel=1e-8)
        assert an.positive_definite and an.rank == basis.ntheta and an.dependent == []
        e_true = ref.steady_state_error_true(true_d, Psi, Q, L, ref.lift(sr))
        assert an.e_inf.shape == (n, 3)
        assert rel(ref.lift(an.e_inf), e_true) <= RTOL
    # with J0 = J the fixed point is (IV.12)
    an = ilc.analyze(basis, sr=sr)
    assert rel(ref.lift(an.e_inf), ref.steady_state_error(Jd, Psi, Q, L, ref.lift(sr))) <= RTOL
    assert ilc.analyze(basis).e_inf is None


def test_exact_model_without_wf_converges_in_one_update():
    rng = np.random.default_rng(3)
    n = 40
    J, _, basis = random_problem(rng, n=n)
    ilc = milc.BasisILC(J, We=1.0)
    theta_star = rng.standard_normal(basis.ntheta)
    sr = J.apply(basis.feedforward(theta_star))  # the task is exactly representable
    theta0 = np.zeros(basis.ntheta)
    e0 = sr - J.apply(basis.feedforward(theta0))
    theta1 = ilc.update(theta0, e0, basis)
    assert rel(theta1, theta_star) <= 1e-10
    e1 = sr - J.apply(basis.feedforward(theta1))
    assert np.linalg.norm(e1) <= 1e-10 * np.linalg.norm(e0)
    an = ilc.analyze(basis, sr=sr)
    assert an.convergence_norm <= 1e-12
    assert np.linalg.norm(an.e_inf) <= 1e-10 * np.linalg.norm(sr)


def test_wdf_contraction_is_the_spectrum_of_inv_a_psi_wdf_psi():
    rng = np.random.default_rng(4)
    n = 30
    J, Jd, basis = random_problem(rng, n=n)
    Wdf = 0.5
    ilc = milc.BasisILC(J, We=1.0, Wf=0.0, Wdf=Wdf)
    an = ilc.analyze(basis)
    Psi = basis.lifted()
    A = ref.excitation_matrix(Jd, Psi, np.eye(3 * n), 0 * np.eye(3 * n), Wdf * np.eye(3 * n))
    M = np.linalg.solve(A, Wdf * Psi.T @ Psi)
    want = np.sort(np.linalg.eigvals(M).real)
    got = np.sort(np.linalg.eigvals(an.convergence_matrix).real)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert 0 < an.spectral_radius < 1 and an.converges


def coupled_problem(n=200):
    """Equal damped diagonal loops with strong skew coupling between x and y (paper IV-A)."""
    k = np.arange(60)
    d = 0.05 * np.exp(-k / 12.0) * np.sin(0.2 * k + 0.3)
    markov = np.zeros((3, 3, k.size))
    for i in range(3):
        markov[i, i] = d
    markov[0, 1] = 2.0 * d
    markov[1, 0] = -2.0 * d
    J0 = milc.BlockToeplitz(markov, n)
    t = np.linspace(0, 1, n)
    s = np.sin(2 * np.pi * t) ** 3
    cols = np.zeros((n, 3, 3))
    cols[:, 0, 0] = s
    cols[:, 1, 1] = s
    cols[:, 2, 2] = np.cos(3 * np.pi * t) * t
    return J0, milc.Basis(cols, ["x", "y", "z"])


def test_block_diagonal_model_of_a_coupled_plant_needs_wf():
    J0, basis = coupled_problem()
    J = J0.block_diagonal()
    an0 = milc.BasisILC(J, We=1.0, Wf=0.0).analyze(basis, true_J=J0)
    assert an0.convergence_norm > 1 and not an0.converges
    assert an0.positive_definite  # the model alone promises convergence (IV.11)...
    assert milc.BasisILC(J, We=1.0).analyze(basis).converges  # ...for J0 = J only
    jpsi = np.stack([J.apply(basis.columns[:, :, k]).ravel() for k in range(3)], axis=1)
    scale = np.mean(np.sum(jpsi**2, 0) / np.sum(basis.lifted() ** 2, 0))
    an1 = milc.BasisILC(J, We=1.0, Wf=3.0 * scale).analyze(basis, true_J=J0)
    assert an1.convergence_norm < 1 and an1.converges


def test_proportional_and_zero_columns_are_reported_by_name():
    rng = np.random.default_rng(5)
    n = 30
    J, _, basis = random_problem(rng, n=n, ntheta=4)
    cols = np.array(basis.columns)
    cols[:, :, 2] = -2.5 * cols[:, :, 0]
    cols[:, :, 3] = 0.0
    b = milc.Basis(cols, ["m1", "m2", "m3b", "kz"])
    ilc = milc.BasisILC(J, unexcited="raise")  # the paper's law
    with pytest.raises(milc.ExcitationError) as exc:
        ilc.update(np.zeros(4), np.ones((n, 3)), b)
    assert isinstance(exc.value, np.linalg.LinAlgError)
    assert exc.value.groups == [["m1", "m3b"], ["kz"]]
    assert "m3b" in str(exc.value) and "kz" in str(exc.value)
    with pytest.raises(milc.ExcitationError):
        ilc.gains(b)
    an = ilc.analyze(b)
    assert an.rank == 2 and not an.positive_definite
    assert an.dependent == [["m1", "m3b"], ["kz"]]
    assert an.method == "qr-svd"
    # nearly proportional: solvable, yet reported as nearly dependent
    cols = np.array(basis.columns)
    cols[:, :, 2] = cols[:, :, 0] + 1e-6 * rng.standard_normal((n, 3))
    b2 = milc.Basis(cols, ["a", "b", "c", "d"])
    an2 = ilc.analyze(b2)
    assert an2.positive_definite and an2.rank == 4
    assert an2.dependent == [["a", "c"]]
    assert an2.cond > 1e8
    theta = ilc.update(np.zeros(4), rng.standard_normal((n, 3)), b2)
    assert np.all(np.isfinite(theta))


def test_ill_conditioned_fallback_matches_reference():
    rng = np.random.default_rng(11)
    n = 30
    J, Jd, basis = random_problem(rng, n=n, ntheta=4)
    cols = np.array(basis.columns)
    cols[:, :, 3] = cols[:, :, 1] + 1e-5 * rng.standard_normal((n, 3))
    b = milc.Basis(cols, list("abcd"))
    ilc = milc.BasisILC(J, We=1.0, Wf=1e-9, unexcited="raise")
    an = ilc.analyze(b)
    assert an.method == "qr-svd" and an.positive_definite
    e = rng.standard_normal((n, 3))
    theta = rng.standard_normal(4)
    # cond(A) ~ 4e10: forming Q and L (the dense reference's route) loses ~1e-5, so the
    # reference is the update's least-squares form, solved by SVD on the stack, whose
    # condition number is only the square root of A's: θ⁺ minimises
    # ‖JΨθ⁺ − (JΨθ + e)‖² + Wf‖Ψθ⁺‖² (II.13 with We = I, WΔf = 0)
    P = b.lifted()
    JP = Jd @ P
    stack = np.vstack([JP, np.sqrt(1e-9) * P])
    rhs = np.concatenate([JP @ theta + ref.lift(e), np.zeros(P.shape[0])])
    want = np.linalg.lstsq(stack, rhs, rcond=None)[0]
    assert rel(ilc.update(theta, e, b), want) <= 1e-7


@pytest.mark.parametrize("method", ["dense", "cg", "auto"])
@pytest.mark.parametrize("kind", WEIGHT_KINDS)
def test_norm_optimal_matches_reference(method, kind):
    rng = np.random.default_rng(8)
    n = 30
    J, Jd, _ = random_problem(rng, n=n)
    We, Wf, Wdf = weights(kind, rng, n, 3), weights(kind, rng, n, 3, 1e-3), weights(kind, rng, n, 3)
    nilc = milc.NormOptimalILC(J, We, Wf, Wdf, method=method, tol=1e-13)
    assert nilc.info is None
    f = rng.standard_normal((n, 3))
    e = rng.standard_normal((n, 3))
    got = nilc.update(f, e)
    Wem, Wfm, Wdfm = (ref.weight_matrix(w, n, 3) for w in (We, Wf, Wdf))
    want = ref.unlift(ref.norm_optimal_update(Jd, Wem, Wfm, Wdfm, ref.lift(f), ref.lift(e)), 3)
    assert got.shape == (n, 3)
    assert rel(got, want) <= RTOL
    info = nilc.info
    assert info.method == ("dense" if method != "cg" else "cg")
    assert info.converged and info.residual <= 1e-12
    assert (info.iterations > 0) == (info.method == "cg")


def test_cg_and_dense_agree_on_a_larger_problem_and_iterations_are_few():
    rng = np.random.default_rng(9)
    n = 400
    k = np.arange(120)
    markov = np.zeros((3, 3, k.size))
    for i in range(3):
        for j in range(3):
            g = 1.0 if i == j else 0.1
            markov[i, j] = g * np.exp(-k / (15 + 5 * i)) * np.sin(0.15 * k + i + j)
    J = milc.BlockToeplitz(markov, n)
    smax = np.linalg.norm(J.to_dense(), 2)
    f = rng.standard_normal((n, 3))
    e = rng.standard_normal((n, 3))
    kw = dict(We=1.0, Wf=1e-6 * smax**2, Wdf=0.0, tol=1e-12)
    dense = milc.NormOptimalILC(J, method="dense", **kw)
    cg = milc.NormOptimalILC(J, method="cg", **kw)
    assert cg.resolved_method == "cg"
    fd, fc = dense.update(f, e), cg.update(f, e)
    assert rel(fc, fd) <= 1e-9
    assert cg.info.iterations < 300


def test_bad_inputs_raise_and_change_nothing():
    rng = np.random.default_rng(10)
    n = 16
    J, _, basis = random_problem(rng, n=n, ntheta=3)
    ilc = milc.BasisILC(J)
    e = rng.standard_normal((n, 3))
    theta = np.zeros(3)
    good = ilc.update(theta, e, basis)
    bad = e.copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match=r"e is not finite at channel 2, sample 7"):
        ilc.update(theta, bad, basis)
    with pytest.raises(ValueError, match=r'theta is not finite at index 1 \("c1"\)'):
        ilc.update(np.array([0.0, np.inf, 0.0]), e, basis)
    with pytest.raises(ValueError, match=r"theta: expected shape \(3,\)"):
        ilc.update(np.zeros(4), e, basis)
    with pytest.raises(ValueError, match=r"e: expected shape"):
        ilc.update(theta, e[:, :2], basis)
    other = milc.Basis(rng.standard_normal((n + 1, 3, 3)), ["a", "b", "c"])
    with pytest.raises(ValueError, match="basis"):
        ilc.update(theta, np.zeros((n, 3)), other)
    with pytest.raises(ValueError, match="sr"):
        ilc.analyze(basis, sr=np.full((n, 3), np.inf))
    with pytest.raises(ValueError, match="true_J"):
        ilc.analyze(basis, true_J=milc.BlockToeplitz(J.markov, n + 1, J.start))
    np.testing.assert_array_equal(ilc.update(theta, e, basis), good)
    for name in ("We", "Wf", "Wdf"):
        with pytest.raises(ValueError, match=rf"{name}: weights must be finite and >= 0"):
            milc.BasisILC(J, **{name: -1.0})
        with pytest.raises(ValueError, match=rf"{name}: weights must be finite and >= 0"):
            milc.NormOptimalILC(J, **{name: np.full((n, 3), np.nan)})
        with pytest.raises(ValueError, match=rf"{name}: expected a scalar"):
            milc.BasisILC(J, **{name: np.ones(4)})
    with pytest.raises(ValueError, match=r"Wf: .* negative value -2 at channel 1, sample 3"):
        w = np.ones((n, 3))
        w[3, 1] = -2.0
        milc.BasisILC(J, Wf=w)
    with pytest.raises(TypeError, match="J"):
        milc.BasisILC(np.eye(3))
    nilc = milc.NormOptimalILC(J, Wf=1e-3)
    f = rng.standard_normal((n, 3))
    nilc.update(f, e)
    info = nilc.info
    badf = f.copy()
    badf[2, 0] = -np.inf
    with pytest.raises(ValueError, match=r"f is not finite at channel 0, sample 2"):
        nilc.update(badf, e)
    with pytest.raises(ValueError, match=r"e is not finite at channel 2, sample 7"):
        nilc.update(f, bad)
    assert nilc.info is info
    with pytest.raises(ValueError, match="method"):
        milc.NormOptimalILC(J, method="lu")
    with pytest.raises(ValueError, match="tol"):
        milc.NormOptimalILC(J, tol=0.0)
    with pytest.raises(ValueError, match="maxiter"):
        milc.NormOptimalILC(J, maxiter=0)


def test_singular_standard_problem_raises_excitation_error():
    markov = np.zeros((1, 1, 3))
    markov[0, 0, 2] = 1.0  # a pure two-sample delay: the last two inputs do nothing
    J = milc.BlockToeplitz(markov, 10)
    with pytest.raises(milc.ExcitationError):
        milc.NormOptimalILC(J, method="dense").update(np.zeros((10, 1)), np.ones((10, 1)))


def test_objects_pickle_and_give_identical_results():
    rng = np.random.default_rng(12)
    n = 20
    J, _, basis = random_problem(rng, n=n)
    ilc = milc.BasisILC(J, We=np.ones((n, 3)), Wf=[0.1, 0.2, 0.3], Wdf=0.5)
    e = rng.standard_normal((n, 3))
    theta = rng.standard_normal(basis.ntheta)
    a = ilc.update(theta, e, basis)
    ilc2 = pickle.loads(pickle.dumps(ilc))
    np.testing.assert_array_equal(ilc2.update(theta, e, basis), a)
    nilc = milc.NormOptimalILC(J, Wf=1e-3, method="cg", tol=1e-11, maxiter=500)
    f = nilc.update(np.zeros((n, 3)), e)
    nilc2 = pickle.loads(pickle.dumps(nilc))
    np.testing.assert_array_equal(nilc2.update(np.zeros((n, 3)), e), f)
    an = ilc.analyze(basis)
    assert pickle.loads(pickle.dumps(an)).convergence_norm == an.convergence_norm


def test_cache_is_reused_for_the_same_basis_and_refreshed_for_a_new_one():
    rng = np.random.default_rng(13)
    n = 20
    J, Jd, basis = random_problem(rng, n=n)
    ilc = milc.BasisILC(J)
    e = rng.standard_normal((n, 3))
    th = np.zeros(basis.ntheta)
    ilc.update(th, e, basis)
    first = ilc._cache[1]
    ilc.update(th, e, milc.Basis(np.array(basis.columns), basis.names))  # equal basis
    assert ilc._cache[1] is first
    new = milc.Basis(rng.standard_normal((n, 3, basis.ntheta)), basis.names)
    got = ilc.update(th, e, new)
    eye = np.eye(3 * n)
    want = ref.basis_update(Jd, new.lifted(), eye, 0 * eye, 0 * eye, th, ref.lift(e))
    assert rel(got, want) <= RTOL


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(3, 20),
    start=st.integers(-8, 2),
    ntheta=st.integers(1, 4),
    wf=st.floats(0.0, 1.0),
    wdf=st.floats(0.0, 1.0),
)
def test_property_basis_update_matches_reference(seed, n, start, ntheta, wf, wdf):
    rng = np.random.default_rng(seed)
    markov = random_markov(rng, L=10)
    J = milc.BlockToeplitz(markov, n, start)
    Jd = ref.toeplitz_dense(markov, n, start)
    basis = milc.Basis(rng.standard_normal((n, 3, ntheta)), [str(k) for k in range(ntheta)])
    theta = rng.standard_normal(ntheta)
    e = rng.standard_normal((n, 3))
    eye = np.eye(3 * n)
    Psi = basis.lifted()
    A = ref.excitation_matrix(Jd, Psi, eye, wf * eye, wdf * eye)
    if np.linalg.cond(A) > 1e6:  # the reference itself is not accurate to 1e-9 there
        return
    got = milc.BasisILC(J, 1.0, wf, wdf).update(theta, e, basis)
    want = ref.basis_update(Jd, Psi, eye, wf * eye, wdf * eye, theta, ref.lift(e))
    assert rel(got, want) <= RTOL


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 16),
    start=st.integers(-6, 2),
    wf=st.floats(1e-3, 1.0),
    wdf=st.floats(0.0, 1.0),
    method=st.sampled_from(["dense", "cg"]),
)
def test_property_norm_optimal_matches_reference(seed, n, start, wf, wdf, method):
    # start >= n leaves no lag of the trial: J = 0, covered by the next test (there the update
    # is 0 up to round-off in |f_j|, and a relative error against 0 is meaningless)
    assume(start < n)
    rng = np.random.default_rng(seed)
    markov = random_markov(rng, L=8)
    J = milc.BlockToeplitz(markov, n, start)
    Jd = ref.toeplitz_dense(markov, n, start)
    f = rng.standard_normal((n, 3))
    e = rng.standard_normal((n, 3))
    eye = np.eye(3 * n)
    K = Jd.T @ Jd + (wf + wdf) * eye
    if np.linalg.cond(K) > 1e6:
        return
    got = milc.NormOptimalILC(J, 1.0, wf, wdf, method=method, tol=1e-13).update(f, e)
    want = ref.norm_optimal_update(Jd, eye, wf * eye, wdf * eye, ref.lift(f), ref.lift(e))
    assert rel(ref.lift(got), want) <= RTOL


@pytest.mark.parametrize("method", ["dense", "cg"])
def test_norm_optimal_with_a_zero_operator(method):
    """No Markov parameter inside the trial's lag range: J = 0, so (II.6) gives
    f_{j+1} = WΔf f_j / (Wf + WΔf) whatever the error."""
    n, wf, wdf = 2, 0.5, 0.25
    J = milc.BlockToeplitz(np.ones((3, 3, 8)), n, start=2)
    assert J.nonzero_blocks == 0
    rng = np.random.default_rng(1)
    f, e = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    got = milc.NormOptimalILC(J, 1.0, wf, wdf, method=method, tol=1e-13).update(f, e)
    np.testing.assert_allclose(got, f * wdf / (wf + wdf), rtol=0, atol=1e-15 * np.abs(f).max())
    got0 = milc.NormOptimalILC(J, 1.0, wf, 0.0, method=method, tol=1e-13).update(f, e)
    assert np.abs(got0).max() <= 1e-15 * np.abs(f).max()


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(4, 16), ntheta=st.integers(1, 4))
def test_property_convergence_matrix_matches_reference(seed, n, ntheta):
    rng = np.random.default_rng(seed)
    markov = random_markov(rng, L=8)
    markov0 = markov * (1 + 0.3 * rng.standard_normal(markov.shape))
    J, J0 = milc.BlockToeplitz(markov, n, -2), milc.BlockToeplitz(markov0, n, -2)
    Jd, J0d = ref.toeplitz_dense(markov, n, -2), ref.toeplitz_dense(markov0, n, -2)
    basis = milc.Basis(rng.standard_normal((n, 3, ntheta)), [str(k) for k in range(ntheta)])
    eye = np.eye(3 * n)
    Psi = basis.lifted()
    A = ref.excitation_matrix(Jd, Psi, eye, 0.1 * eye, 0.2 * eye)
    if np.linalg.cond(A) > 1e6:
        return
    Q, L = ref.basis_gains(Jd, Psi, eye, 0.1 * eye, 0.2 * eye)
    an = milc.BasisILC(J, 1.0, 0.1, 0.2).analyze(basis, true_J=J0)
    T = ref.convergence_matrix(Q, L, J0d, Psi)
    assert rel(an.convergence_matrix, T) <= RTOL
    assert an.convergence_norm == pytest.approx(ref.scaled_convergence_norm(T, A), rel=1e-9)
