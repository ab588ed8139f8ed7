"""Dense NumPy reference implementations, written from the paper's equations.

Independent of milc's code: every function here is a direct transcription of an equation,
with dense lifted matrices, for use as the ground truth in tests.
"""

from __future__ import annotations

import numpy as np


def lift(x: np.ndarray) -> np.ndarray:
    """Channel-major lifting (II.2): [x_0(0..N-1), x_1(0..N-1), ...]."""
    return np.concatenate([x[:, c] for c in range(x.shape[1])])


def unlift(v: np.ndarray, c: int) -> np.ndarray:
    n = v.shape[0] // c
    return np.stack([v[k * n : (k + 1) * n] for k in range(c)], axis=1)


def toeplitz_dense(markov: np.ndarray, n: int, start: int = 0) -> np.ndarray:
    """J from (IV.1)–(IV.2): J[i n + t, j n + s] = h_ij(t - s), h_ij(start + k) = markov[i,j,k]."""
    markov = np.asarray(markov, dtype=float)
    if markov.ndim == 1:
        markov = markov[None, None, :]
    ny, nu, L = markov.shape
    J = np.zeros((ny * n, nu * n))
    for i in range(ny):
        for j in range(nu):
            for t in range(n):
                for s in range(n):
                    k = t - s - start
                    if 0 <= k < L:
                        J[i * n + t, j * n + s] = markov[i, j, k]
    return J


def toeplitz_apply(markov: np.ndarray, n: int, start: int, u: np.ndarray) -> np.ndarray:
    """y_i[t] = sum_j sum_l h_ij(l) u_j[t - l] (IV.1), by explicit convolution sums."""
    markov = np.asarray(markov, dtype=float)
    ny, nu, L = markov.shape
    y = np.zeros((n, ny))
    for i in range(ny):
        for j in range(nu):
            full = np.convolve(markov[i, j], u[:, j])  # full[m] = sum_k h[k] u[m - k]
            # y[t] = sum_k h(start + k) u[t - start - k] = full[t - start]
            for t in range(n):
                m = t - start
                if 0 <= m < full.shape[0]:
                    y[t, i] += full[m]
    return y


# -- learning laws (II.4)–(II.14), analysis (IV.6)–(IV.12), (V.1) ------------------------------


def weight_matrix(w, n: int, c: int) -> np.ndarray:
    """Dense diagonal weight on the lifted space of c channels × n samples.

    ``w`` is a scalar, a per-channel vector (c,) or a per-sample array (n, c).
    """
    w = np.asarray(w, dtype=float)
    if w.ndim == 0:
        d = np.full(n * c, float(w))
    elif w.shape == (c,):
        d = np.repeat(w, n)
    else:
        d = lift(w)
    return np.diag(d)


def excitation_matrix(J, Psi, We, Wf, Wdf) -> np.ndarray:
    """A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ (V.1), all dense."""
    return Psi.T @ (J.T @ We @ J + Wf + Wdf) @ Psi


def basis_gains(J, Psi, We, Wf, Wdf):
    """(Q, L) of (II.14): Q = A⁻¹Ψᵀ(JᵀWeJ + WΔf)Ψ, L = A⁻¹ΨᵀJᵀWe."""
    A = excitation_matrix(J, Psi, We, Wf, Wdf)
    Q = np.linalg.solve(A, Psi.T @ (J.T @ We @ J + Wdf) @ Psi)
    L = np.linalg.solve(A, Psi.T @ J.T @ We)
    return Q, L


def basis_update(J, Psi, We, Wf, Wdf, theta, e_lifted) -> np.ndarray:
    """θ_{j+1} = Qθ_j + L e_j (II.13)–(II.14)."""
    Q, L = basis_gains(J, Psi, We, Wf, Wdf)
    return Q @ theta + L @ e_lifted


def norm_optimal_update(J, We, Wf, Wdf, f_lifted, e_lifted) -> np.ndarray:
    """f_{j+1} = (JᵀWeJ + Wf + WΔf)⁻¹[(JᵀWeJ + WΔf) f_j + JᵀWe e_j] (II.5)–(II.6)."""
    K = J.T @ We @ J + Wf + Wdf
    return np.linalg.solve(K, (J.T @ We @ J + Wdf) @ f_lifted + J.T @ We @ e_lifted)


def norm_optimal_cost(J, we, wf, wdf, f_prev, e_prev, f_next) -> float:
    """cost(f_{j+1}) = ‖e_{j+1}‖²_We + ‖f_{j+1}‖²_Wf + ‖f_{j+1} − f_j‖²_WΔf (II.4) with
    e_{j+1} = e_j − J(f_{j+1} − f_j); ``we``, ``wf``, ``wdf`` the lifted diagonals of the
    weights. In extended precision (a small cost is the difference of large terms)."""
    x = lambda a: np.asarray(a, dtype=np.longdouble)  # noqa: E731
    df = x(f_next) - x(f_prev)
    e = x(e_prev) - x(J) @ df
    return float(np.sum(x(we) * e * e) + np.sum(x(wf) * x(f_next) ** 2) + np.sum(x(wdf) * df * df))


def convergence_matrix(Q, L, J0, Psi) -> np.ndarray:
    """Q − L J0 Ψ (IV.6)."""
    return Q - L @ J0 @ Psi


def steady_state_error(J, Psi, Q, L, sr_lifted) -> np.ndarray:
    """e∞ = (I − JΨ(I − Q + LJΨ)⁻¹L) S r (IV.12), model J in the plant."""
    k = Q.shape[0]
    M = np.linalg.inv(np.eye(k) - Q + L @ J @ Psi)
    return (np.eye(J.shape[0]) - J @ Psi @ M @ L) @ sr_lifted


def steady_state_error_true(J0, Psi, Q, L, sr_lifted) -> np.ndarray:
    """Fixed point of (IV.6) with the true J0: θ∞ = (I − Q + LJ0Ψ)⁻¹ L S r, e∞ = S r − J0Ψθ∞."""
    k = Q.shape[0]
    theta = np.linalg.solve(np.eye(k) - Q + L @ J0 @ Psi, L @ sr_lifted)
    return sr_lifted - J0 @ Psi @ theta


def scaled_convergence_norm(T: np.ndarray, A: np.ndarray) -> float:
    """σ̄ of the convergence matrix in the A-norm, ‖A^½ T A^-½‖₂ (A symmetric positive
    definite): invariant to the units and any reparametrisation of θ."""
    lam, V = np.linalg.eigh(A)
    half = V @ np.diag(np.sqrt(lam)) @ V.T
    return float(np.linalg.norm(half @ T @ np.linalg.inv(half), 2))


def restricted_basis_update(J, Psi, We, Wf, Wdf, theta, e_lifted, rtol):
    """The update with unexcited directions kept: θ + D V_k Λ_k⁻¹ V_kᵀ D (b − Aθ), where
    A_s = D A D = V Λ Vᵀ (D = diag(A)^-½, 1 on zero columns), V_k the eigenvectors with
    λ > rtol·λ_max, b = Ψᵀ(JᵀWeJ + WΔf)Ψθ + ΨᵀJᵀWe e; the θ of zero columns unchanged."""
    A = excitation_matrix(J, Psi, We, Wf, Wdf)
    b = Psi.T @ (J.T @ We @ J + Wdf) @ Psi @ theta + Psi.T @ J.T @ We @ e_lifted
    diag = np.diag(A)
    d = np.where(diag > 0, 1 / np.sqrt(np.where(diag > 0, diag, 1.0)), 1.0)
    lam, V = np.linalg.eigh(d[:, None] * A * d[None, :])
    keep = lam > rtol * lam.max()
    P = (d[:, None] * V[:, keep]) @ np.diag(1 / lam[keep]) @ (V[:, keep].T * d[None, :])
    step = P @ (b - A @ theta)
    step[~np.any(Psi != 0, axis=0)] = 0.0
    return theta + step
