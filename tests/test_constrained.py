"""Constrained norm-optimal and basis ILC: limits, KKT conditions and the unconstrained case
against dense transcriptions of (II.4)–(II.14)."""

from __future__ import annotations

import numpy as np
import pytest

import dense as ref
import milc

FS = 1000.0


def diff_rows(n: int, nu: int) -> np.ndarray:
    """D with (D f)[c n + t] = f_c(t) − f_c(t−1) for t >= 1, 0 at t = 0 (lifted)."""
    D = np.zeros((n * nu, n * nu))
    for c in range(nu):
        for t in range(1, n):
            D[c * n + t, c * n + t] = 1.0
            D[c * n + t, c * n + t - 1] = -1.0
    return D


def check_kkt(H, x, x_star, Psi, info, amp, step, n, nu):
    """Feasibility to 1e-9, stationarity, signs, complementarity of min ½xᵀHx − (Hx*)ᵀx."""
    f = Psi @ x
    df = diff_rows(n, nu) @ f
    amp_l = np.repeat(amp, n)
    step_l = np.repeat(step, n)
    assert np.all(np.abs(f) <= amp_l + 1e-9)
    assert np.all(np.abs(df) <= step_l + 1e-9)
    va = ref.lift(info.amplitude_multipliers)
    vr = ref.lift(info.rate_multipliers)
    grad = H @ x - H @ x_star + Psi.T @ (va + diff_rows(n, nu).T @ vr)
    assert np.linalg.norm(grad) <= 1e-8 * np.linalg.norm(H @ x_star)
    scale = max(np.max(np.abs(va)), np.max(np.abs(vr)), 1e-300)
    for v, g, lim in ((va, f, amp_l), (vr, df, step_l)):
        on = np.abs(v) > 1e-10 * scale
        # multipliers only at active limits, pushing away from the limit's side
        assert np.all(np.abs(np.abs(g[on]) - lim[on]) <= 1e-9 * lim[on])
        assert np.all(v[on] * np.sign(g[on]) > 0)
    assert info.active == int(np.sum(np.abs(va) > 0) + np.sum(np.abs(vr) > 0))


def basis_problem(rng, n=60):
    m = rng.standard_normal((2, 2, 8)) * np.exp(-np.arange(8) / 2.0)
    m[:, :, 0] = 0.0
    J = milc.BlockToeplitz(m, n)
    t = np.linspace(0, 1, n)
    cols = np.zeros((n, 2, 4))
    cols[:, 0, 0] = np.sin(2 * np.pi * t)
    cols[:, 0, 1] = t**2
    cols[:, 1, 2] = np.cos(3 * np.pi * t)
    cols[:, 1, 3] = np.sin(2 * np.pi * t) * t
    cols[:, 0, 3] = 0.2 * t
    basis = milc.Basis(cols, ["a", "b", "c", "d"])
    return J, ref.toeplitz_dense(m, n), basis


def test_constrained_basis_ilc_satisfies_the_limits_and_the_kkt_conditions():
    rng = np.random.default_rng(3)
    n = 60
    J, Jd, basis = basis_problem(rng, n)
    Psi = basis.lifted()
    Wf = 1e-4
    theta_true = np.array([2.0, -1.0, 1.5, 0.8])
    e = J.apply(basis.feedforward(theta_true)) + 0.01 * rng.standard_normal((n, 2))
    A = Psi.T @ (Jd.T @ Jd + Wf * np.eye(2 * n)) @ Psi  # (V.1)
    theta_star = np.linalg.solve(A, Psi.T @ Jd.T @ ref.lift(e))  # (II.13), θ_j = 0
    f_star = ref.unlift(Psi @ theta_star, 2)
    amp = np.array([0.7 * np.max(np.abs(f_star[:, 0])), np.inf])
    step = np.array([np.inf, 0.6 * np.max(np.abs(np.diff(f_star[:, 1])))])
    limits = milc.Limits(amplitude=amp, rate=step * FS, fs=FS)
    ilc = milc.ConstrainedBasisILC(J, Wf=Wf, limits=limits, unexcited="raise")
    theta = ilc.update(np.zeros(4), e, basis)
    assert ilc.info is not None and ilc.info.active > 0
    assert ilc.info.method == "polished"
    check_kkt(A, theta, theta_star, Psi, ilc.info, amp, step, n, 2)
    # no limit binds: exactly BasisILC's update
    wide = milc.ConstrainedBasisILC(J, Wf=Wf, limits=milc.Limits(amplitude=1e9), unexcited="raise")
    free = wide.update(np.zeros(4), e, basis)
    assert wide.info is not None and wide.info.method == "unconstrained"
    np.testing.assert_array_equal(
        free, milc.BasisILC(J, Wf=Wf, unexcited="raise").update(np.zeros(4), e, basis)
    )
    # a named θ in, a named θ out
    named = ilc.update(milc.Theta(np.zeros(4), basis.names), e, basis)
    assert isinstance(named, milc.Theta)
    np.testing.assert_allclose(np.asarray(named), theta, atol=1e-12)


def test_constrained_norm_optimal_ilc_satisfies_the_limits_and_the_kkt_conditions():
    rng = np.random.default_rng(4)
    n = 80
    m = 0.6 ** np.arange(1, 20)
    J = milc.BlockToeplitz(m, n)
    Jd = ref.toeplitz_dense(m, n)
    We, Wf, Wdf = 3.0, 1e-3, 1e-2
    f0 = 0.1 * rng.standard_normal((n, 1))
    e = np.sin(np.linspace(0, 9, n))[:, None] + 0.05 * rng.standard_normal((n, 1))
    K = We * Jd.T @ Jd + (Wf + Wdf) * np.eye(n)
    f_star = np.linalg.solve(K, (We * Jd.T @ Jd + Wdf * np.eye(n)) @ f0[:, 0] + We * Jd.T @ e[:, 0])
    amp = np.array([0.5 * np.max(np.abs(f_star))])
    step = np.array([0.5 * np.max(np.abs(np.diff(f_star)))])
    ilc = milc.ConstrainedNormOptimalILC(
        J, We, Wf, Wdf, limits=milc.Limits(amplitude=amp, rate=step * FS, fs=FS)
    )
    f = ilc.update(f0, e)
    assert ilc.info is not None and ilc.info.active > 0
    check_kkt(K, f[:, 0], f_star, np.eye(n), ilc.info, amp, step, n, 1)
    wide = milc.ConstrainedNormOptimalILC(J, We, Wf, Wdf, limits=milc.Limits(amplitude=1e9))
    free = wide.update(f0, e)
    assert wide.info is not None and wide.info.method == "unconstrained"
    np.testing.assert_array_equal(
        free, milc.NormOptimalILC(J, We, Wf, Wdf, method="dense").update(f0, e)
    )


def test_constrained_bad_inputs():
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 10), 30)
    with pytest.raises(ValueError, match="^fs"):
        milc.Limits(rate=1.0)
    with pytest.raises(ValueError, match="^amplitude"):
        milc.ConstrainedNormOptimalILC(J, limits=milc.Limits(amplitude=[1.0, 2.0]))
    ilc = milc.ConstrainedNormOptimalILC(J, Wf=1e-3, limits=milc.Limits(amplitude=-1.0))
    with pytest.raises(ValueError, match="^amplitude: expected limits > 0"):
        ilc.update(np.zeros((30, 1)), np.ones((30, 1)))
    with pytest.raises(TypeError, match="^limits"):
        milc.ConstrainedNormOptimalILC(J, limits=1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^e"):
        milc.ConstrainedNormOptimalILC(J, Wf=1e-3, limits=milc.Limits(1.0)).update(
            np.zeros((30, 1)), np.ones((29, 1))
        )


def test_constrained_basis_ilc_keeps_a_column_the_task_does_not_move():
    from milc import reference as R

    r = R.point_to_point([0.01, 0.0], 0.05, 0.01, 200, FS)  # Y does not move: acc_y = 0
    basis = (
        milc.BasisBuilder(r).add("m", x="acc_x").add("my", y="acc_y").add("kv", x="vel_x").build()
    )
    h = 0.5 ** np.arange(1, 30)
    z = np.zeros_like(h)
    J = milc.BlockToeplitz(np.array([[h, z], [z, h]]), 200)
    e = J.apply(basis.feedforward([2.0, 0.0, 0.1]))
    peak = np.max(np.abs(basis.feedforward([2.0, 0.0, 0.1])))
    ilc = milc.ConstrainedBasisILC(J, Wf=1e-9, limits=milc.Limits(amplitude=peak / 2))
    with pytest.warns(milc.ExcitationWarning):
        theta = ilc.update(np.array([0.0, 0.7, 0.0]), e, basis)
    assert theta[1] == pytest.approx(0.7, abs=1e-12)  # kept, as the unconstrained law keeps it
    assert np.max(np.abs(basis.feedforward(theta))) <= peak / 2 + 1e-9
    assert ilc.info is not None and ilc.info.active > 0


@pytest.mark.parametrize("spread", [1e-4, 1e4])
def test_constrained_basis_ilc_with_columns_many_decades_apart(spread):
    # a basis whose parameters differ by decades (masses beside friction and stiffness terms,
    # as in Ψ3): the QP handed to the interior-point solver must be scaled per variable, or
    # it stops early and the answer is not the optimum
    rng = np.random.default_rng(5)
    n = 60
    J, Jd, basis = basis_problem(rng, n)
    scales = np.array([1.0, spread, 1.0 / spread**0.5, spread**0.5])
    cols = basis.lifted().reshape(2, n, 4).transpose(1, 0, 2) * scales
    basis = milc.Basis(np.ascontiguousarray(cols), list(basis.names))
    Psi = basis.lifted()
    Wf = 1e-8
    theta_true = np.array([2.0, -1.0, 1.5, 0.8]) / scales
    e = J.apply(basis.feedforward(theta_true)) + 0.01 * rng.standard_normal((n, 2))
    A = Psi.T @ (Jd.T @ Jd + Wf * np.eye(2 * n)) @ Psi  # (V.1)
    theta_star = np.linalg.solve(A, Psi.T @ Jd.T @ ref.lift(e))  # (II.13), θ_j = 0
    f_star = ref.unlift(Psi @ theta_star, 2)
    amp = 0.8 * np.max(np.abs(f_star), axis=0)
    step = np.array([np.inf, np.inf])
    ilc = milc.ConstrainedBasisILC(J, Wf=Wf, limits=milc.Limits(amplitude=amp), unexcited="raise")
    theta = ilc.update(np.zeros(4), e, basis)
    assert ilc.info is not None and ilc.info.method == "polished" and ilc.info.active > 0
    # the KKT conditions in the variables x_j / d_j, d = diag(A)^-½, where the dense
    # check's float64 arithmetic does not lose the small parameters to the large ones
    d = 1.0 / np.sqrt(np.diag(A))
    As = A * d[:, None] * d[None, :]
    check_kkt(As, theta / d, theta_star / d, Psi * d, ilc.info, amp, step, n, 2)


def test_lifted_products_match_the_dense_operator():
    """JΨ of a lifted basis in one call of the core (the predicted-error rows of the
    constrained basis law) equals the dense lifted J times Ψ, MIMO and non-causal."""
    from milc._constrained import _lifted_products

    rng = np.random.default_rng(5)
    n, k = 40, 3
    J = milc.BlockToeplitz(rng.standard_normal((3, 2, 7)), n, start=-2)
    psi = rng.standard_normal((2 * n, k))
    np.testing.assert_allclose(_lifted_products(J, psi), J.to_dense() @ psi, rtol=1e-12,
                               atol=1e-12)  # fmt: skip
