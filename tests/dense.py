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


def prior_basis_update(J, Psi, We, Wf, Wdf, theta, e_lifted, mean, cov, w) -> np.ndarray:
    """The minimiser of the basis cost (II.4) with f = Ψθ plus w·(θ − θ̄)ᵀΣ⁻¹(θ − θ̄): the
    normal equations (A + wΣ⁻¹)θ = Ψᵀ(JᵀWeJ + WΔf)Ψθ_j + ΨᵀJᵀWe e_j + wΣ⁻¹θ̄, A of (V.1)."""
    P = np.linalg.inv(cov)
    A = excitation_matrix(J, Psi, We, Wf, Wdf) + w * P
    b = Psi.T @ (J.T @ We @ J + Wdf) @ Psi @ theta + Psi.T @ J.T @ We @ e_lifted + w * P @ mean
    return np.linalg.solve(A, b)


def prior_steady_state(J0, J, Psi, We, Wf, Wdf, sr_lifted, mean, cov, w):
    """(θ∞, e∞) of the prior-weighted law on a repeating task, e = S r − J0 Ψθ: the fixed
    point of θ = M⁻¹[Ψᵀ(JᵀWeJ + WΔf)Ψθ + ΨᵀJᵀWe(S r − J0Ψθ) + wΣ⁻¹θ̄], M = A + wΣ⁻¹."""
    P = np.linalg.inv(cov)
    M = excitation_matrix(J, Psi, We, Wf, Wdf) + w * P
    B = Psi.T @ (J.T @ We @ J + Wdf) @ Psi - Psi.T @ J.T @ We @ J0 @ Psi
    c = Psi.T @ J.T @ We @ sr_lifted + w * P @ mean
    theta = np.linalg.solve(M - B, c)
    return theta, sr_lifted - J0 @ Psi @ theta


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


# -- a discrete closed loop (II.1), sample by sample ------------------------------------------


def closed_loop(G, C, r, f, ts, noise=None, force=None, t0=0.0):
    """One trial of the loop of the plant G = (A_G, B_G, C_G) and the controller
    C = (A_C, B_C, C_C, D_C), per sample k::

        e_k = r_k − C_G x_G,k,   u_k = C_C x_C,k + D_C e_k + f_k + w_k
        x_G,k+1 = A_G x_G,k + B_G u_k,   x_C,k+1 = A_C x_C,k + B_C e_k

    measured y_k = C_G x_G,k + noise_k, w_k = force(t0 + k ts, y_k, (y_k − y_k−1)/ts) (0
    velocity at k = 0); from the steady state at r_0, f_0 + w_0 (w_0 the force there at rest,
    zero velocity). Returns (y, u)."""
    Ag, Bg, Cg = (np.atleast_2d(np.asarray(m, dtype=float)) for m in G)
    Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(m, dtype=float)) for m in C)
    ng, nc = Ag.shape[0], Ac.shape[0]
    n, ny = r.shape
    nu = Bg.shape[1]

    def rest(u0):
        # x_G = A_G x_G + B_G (C_C x_C + D_C (r_0 − C_G x_G) + u0)
        # x_C = A_C x_C + B_C (r_0 − C_G x_G)
        M = np.block(
            [
                [np.eye(ng) - Ag + Bg @ Dc @ Cg, -Bg @ Cc],
                [Bc @ Cg, np.eye(nc) - Ac],
            ]
        )
        x = np.linalg.solve(M, np.concatenate([Bg @ (Dc @ r[0] + u0), Bc @ r[0]]))
        return x[:ng], x[ng:]

    w = np.zeros(nu)
    xg, xc = rest(f[0])
    if force is not None:
        w = np.asarray(force(t0, Cg @ xg, np.zeros(ny)), dtype=float)
        xg, xc = rest(f[0] + w)
    y = np.zeros((n, ny))
    u = np.zeros((n, nu))
    for k in range(n):
        e = r[k] - Cg @ xg
        y[k] = Cg @ xg + (0.0 if noise is None else noise[k])
        if force is not None:
            v = (y[k] - y[k - 1]) / ts if k else np.zeros(ny)
            w = np.asarray(force(t0 + k * ts, y[k], v), dtype=float)
        u[k] = Cc @ xc + Dc @ e + f[k] + w
        xg, xc = Ag @ xg + Bg @ u[k], Ac @ xc + Bc @ e
    return y, u


# -- basis selection (II.13–II.14, V.1) ---------------------------------------------------------


def selection_stack(Jd, psis, fs, es, We, Wf):
    """The whitened least-squares problem of a selection over trials, dense: per trial the
    rows ``[We^½ J Ψ; Wf^½ Ψ]`` and the target ``[We^½ (e + J f); 0]`` (II.13–II.14 with
    WΔf = 0: its normal matrix is A of (V.1)). ``psis`` lifted (N·nu, K) per trial; the Wf
    rows are left out when ``Wf`` is None."""
    G, y = [], []
    for psi, f, e in zip(psis, fs, es, strict=True):
        we = np.sqrt(np.diag(weight_matrix(We, e.shape[0], e.shape[1])))
        G.append(we[:, None] * (Jd @ psi))
        y.append(we * (lift(e) + Jd @ lift(f)))
    if Wf is not None:
        for psi, f in zip(psis, fs, strict=True):
            wf = np.sqrt(np.diag(weight_matrix(Wf, f.shape[0], f.shape[1])))
            G.append(wf[:, None] * psi)
            y.append(np.zeros(psi.shape[0]))
    return np.vstack(G), np.concatenate(y)


def forward_backward_path(G, y, Gv, yv, tol, patience, rtol, max_terms, nu=0.5):
    """The forward–backward greedy path (Zhang 2011) by brute force: each forward step adds
    the column whose least-squares fit of ``y`` leaves the least residual (columns with
    ‖residual after projection‖ <= sqrt(rtol)·‖g_k‖ are dependent and skipped); then, one at
    a time, a column (not the one just added) whose removal raises the squared residual by
    less than ``nu`` times the step's gain leaves. A state S is scored by its validation
    residual over (1 − tol)^|S|; the path ends after the ``patience``-th step in a row that
    lowers neither the residual by more than the fraction ``tol`` nor the best score.
    Returns per step (added, removed, training residual, validation residual of the training
    θ), and the index of the state selected: the one of least score."""

    def fit(S):
        if not S:
            return np.zeros(0), float(y @ y)
        Q, Rf = np.linalg.qr(G[:, S])
        qy = Q.T @ y
        r = y - Q @ qy
        return np.linalg.solve(Rf, qy), float(r @ r)

    K = G.shape[1]
    S: list[int] = []
    steps = []
    stalls = 0
    best, best_at = float(np.linalg.norm(yv)), 0
    gn = np.linalg.norm(G, axis=0)
    for _ in range(2 * K):
        if len(S) >= max_terms:
            break
        _, loss = fit(S)
        Q = np.linalg.qr(G[:, S])[0] if S else np.zeros((G.shape[0], 0))
        cand = [
            k
            for k in range(K)
            if k not in S
            and gn[k] > 0
            and np.linalg.norm(G[:, k] - Q @ (Q.T @ G[:, k])) > np.sqrt(rtol) * gn[k]
        ]
        if not cand or np.sqrt(loss) <= 1e-10 * np.linalg.norm(y):
            break
        losses = [fit(S + [k])[1] for k in cand]
        k = cand[int(np.argmin(losses))]
        delta = loss - min(losses)
        weak = delta < (1 - (1 - tol) ** 2) * loss
        S.append(k)
        removed = []
        while len(S) > 1:
            _, now = fit(S)
            rise = [fit([c for c in S if c != j])[1] - now for j in S[:-1]]
            i = int(np.argmin(rise))
            if rise[i] >= nu * delta:
                break
            removed.append(S.pop(i))
        th, loss = fit(S)
        ve = float(np.linalg.norm(yv - Gv[:, S] @ th))
        steps.append((k, removed, np.sqrt(loss), ve))
        improved = ve / (1 - tol) ** len(S) < best
        if improved:
            best, best_at = ve / (1 - tol) ** len(S), len(steps)
        stalls = stalls + 1 if weak and not improved else 0
        if stalls >= patience:
            break
    return steps, best_at


def welch_h1(f, y, fs, nperseg, window, noverlap):
    """H1 by SciPy's csd per pair of channels, written from its definition: H = S_yf·S_ff⁻ᵀ
    where cond(S_ff) < 1e12, the multiple coherence per output, σ of Bendat & Piersol."""
    from scipy.signal import csd

    nu, ny = f.shape[1], y.shape[1]
    kw = dict(fs=fs, window=window, nperseg=nperseg, noverlap=noverlap, detrend=False)
    freqs = csd(f[:, 0], f[:, 0], **kw)[0]
    Sff = np.array([[csd(f[:, a], f[:, b], **kw)[1] for b in range(nu)] for a in range(nu)])
    Syf = np.array([[csd(f[:, b], y[:, i], **kw)[1] for b in range(nu)] for i in range(ny)])
    Syy = np.array([csd(y[:, i], y[:, i], **kw)[1].real for i in range(ny)])
    H = np.zeros((ny, nu, freqs.size), complex)
    coh = np.zeros((ny, nu, freqs.size))
    ok = np.linalg.cond(np.moveaxis(Sff, 2, 0)) < 1e12
    for k in np.flatnonzero(ok):
        Hk = np.linalg.solve(Sff[:, :, k], Syf[:, :, k].T).T
        H[:, :, k] = Hk
        g = np.einsum("ib,ab,ia->i", Hk, Sff[:, :, k], Hk.conj()).real / Syy[:, k]
        coh[:, :, k] = np.clip(g, 0, 1)[:, None]
    step = nperseg - (nperseg // 2 if noverlap is None else noverlap)
    avg = 1 + (f.shape[0] - nperseg) // step
    sig = np.abs(H) * np.sqrt((1 - coh) / np.maximum(2 * coh * avg, 1e-300))
    sig[:, :, ~ok] = np.inf
    return freqs, H, coh, sig


def multisine_frf(f, y, ms):
    """The FRF of multisine experiments f (nexp, n, nu), y (nexp, n, ny) of the design ``ms``
    at its lines, written from its definition: per line and realisation H_r = Ȳ·Ū⁺ over the
    excited inputs (NumPy's pinv), σ² = Σ_e var(Ȳ_e)·|(Ū⁺)_e|², or the realisations'
    scatter when R >= 2; the coherence |H|²/(|H|² + M·σ²) — before any interpolation."""
    nexp, n, nu = f.shape
    ny = y.shape[2]
    P, T, N = ms.periods, ms.transient_periods, ms.n_period
    lines = ms.lines

    def spectra(x):
        per = x[:, T * N :, :].reshape(nexp, P, N, x.shape[2])
        return np.transpose(np.fft.rfft(per, axis=2)[:, :, lines, :], (1, 3, 0, 2))

    U, Y = spectra(f), spectra(y)
    Um, Ym = U.mean(axis=0), Y.mean(axis=0)
    varY = Y.var(axis=0, ddof=1).real / P
    R, nmix, nl = ms.realisations, ms.mix.shape[0], lines.size
    Hr = np.zeros((R, ny, nu, nl), dtype=complex)
    var = np.zeros((ny, nu, nl))
    for r in range(R):
        ex = slice(r * nmix, (r + 1) * nmix)
        for k in range(nl):
            on = ms.excited[:, k]
            pinv = np.linalg.pinv(Um[on, ex, k])
            Hr[r][:, on, k] = Ym[:, ex, k] @ pinv
            var[:, on, k] += varY[:, ex, k] @ (np.abs(pinv) ** 2)
    H = Hr.mean(axis=0)
    if R >= 2:
        sig, m = np.sqrt(np.sum(np.abs(Hr - H) ** 2, axis=0) / (R - 1) / R), R
    else:
        sig, m = np.sqrt(var), P
    h2 = np.abs(H) ** 2
    return H, sig, np.clip(h2 / np.maximum(h2 + m * sig**2, 1e-300), 0, 1)
