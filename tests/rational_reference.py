"""The rational update as milc computed it in NumPy before the inner iteration moved into
the core (``milc_core::rational``): root finding with ``np.roots``, reflection, step halving,
the normal equations and their singularity threshold. A reference the core's update is
compared with (``tests/test_rational_core.py``); it reads a ``milc.RationalBasisILC``'s
settings and weights."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from milc import _milc
from milc._rational import LAG, _apply_inverse, _RowInverse

BEST_RTOL = 1e-9


def _row_inverse(alpha: NDArray[np.float64]) -> _RowInverse:
    """Factor q^LAG a(q) = p·Π(q − z_i) and split the roots at the unit circle (roots with
    |z| < 1 causal, the others anti-causal). Cached: the inner iteration asks again."""
    return _row_inverse_of(np.asarray(alpha, dtype=np.float64).tobytes())


@functools.lru_cache(maxsize=64)
def _row_inverse_of(key: bytes) -> _RowInverse:
    alpha = np.frombuffer(key, dtype=np.float64)
    poly = alpha[::-1]  # coefficient of z^m is alpha[m], highest first
    nz = np.flatnonzero(poly)
    poly = poly[nz[0] :]
    roots = np.roots(poly) if poly.size > 1 else np.zeros(0, dtype=complex)
    inside = roots[np.abs(roots) < 1.0]
    outside = roots[np.abs(roots) >= 1.0]
    gain = float(np.real(poly[0] * np.prod(-outside)))
    return _RowInverse(
        causal=np.real(np.poly(inside)) if inside.size else np.ones(1),
        anticausal=np.real(np.poly(1.0 / outside)) if outside.size else np.ones(1),
        gain=gain,
        shift=LAG - inside.size,
        roots=roots.astype(np.complex128),
    )


def _reflected_alpha(alpha: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """The row's coefficients with the roots outside the unit circle reflected inside
    (z → 1/z̄), scaled to a(1) = 1; and how many roots moved."""
    poly = alpha[::-1]
    lead = np.flatnonzero(poly)[0]
    roots = np.array(_row_inverse(alpha).roots)
    out_mask = np.abs(roots) >= 1.0
    if not np.any(out_mask):
        return alpha, 0
    roots[out_mask] = 1.0 / np.conj(roots[out_mask]) * (1.0 - 1e-9)
    new = np.real(np.poly(roots))
    new *= np.sum(alpha) / np.sum(new)
    full = np.zeros_like(poly)
    full[lead:] = new
    return full[::-1], int(np.count_nonzero(out_mask))


def _inverse(self, theta_a):
    return [_row_inverse(a) for a in self._den.coefficients(theta_a)]


def _jpsi(self, basis):
    cols = basis.columns
    return np.stack([self._J.apply(cols[:, :, k]) for k in range(basis.ntheta)], axis=2)


def _cost(self, e, f, fj):
    We, Wf, Wdf = self._weights[1]
    return float(np.sum(We * e**2) + np.sum(Wf * f**2) + np.sum(Wdf * (f - fj) ** 2))


def update(self, theta, e, basis):
    """(θ_{j+1}, the report's fields) of ``self``, a RationalBasisILC, from θ_j and the
    trial's error e_j (n, ny) on ``basis``."""
    self._check_basis(basis)
    th, _ = self._theta(theta, basis)
    e_arr = np.asarray(e, dtype=np.float64)
    _milc.check_signal("e", e_arr, self._J.n, self._J.ny)
    nb, na = basis.ntheta, len(self._den.names)
    names = self.names(basis)
    inv = _inverse(self, th[nb:])
    if any(np.any(np.abs(ri.roots) >= 1.0) for ri in inv) and self._unstable == "reflect":
        raise ValueError(
            "theta: the denominator has roots outside the unit circle (|z| >= 1); with "
            "unstable='reflect' the applied feedforward must come from a stable one"
        )
    We, Wf, Wdf = self._weights[1]
    psi = np.asarray(basis.columns)
    fj = _apply_inverse(inv, psi @ th[:nb])
    y = e_arr + self._J.apply(fj)
    jpsi = _jpsi(self, basis)
    # equilibrated numerator (as in BasisILC, exact): column k of Ψ (and of JΨ) times
    # 2^-x_k, max |Ψ_k| in [0.5, 1); θ_b is then 2^x_k θ_b,k; f, e, θ_a do not change
    xb = _exponents(psi.reshape(-1, nb))
    psi = np.ldexp(psi, -xb)
    jpsi = np.ldexp(jpsi, -xb)
    to_eq = np.concatenate([xb, np.zeros(na, dtype=xb.dtype)])
    dy = [self._den.derivative(k, y)[:, :, None] for k in range(na)]  # ξ_k y
    # what R filters every inner iteration, in one pass: [Ψ, JΨ, ξ_k y]
    stack = np.concatenate([psi, jpsi, *dy], axis=2)
    # the weights by one power of two (the update does not depend on their common scale)
    w_exp = _weight_exponent(
        [float(np.max(We)), float(np.max(Wf + Wdf))],
        [float(np.max(np.abs(stack[:, :, nb:]), initial=0.0)), 1.0],
    )
    we_l = np.ldexp(We.reshape(-1), -w_exp)
    wf_l, wdf_l = np.ldexp(Wf.reshape(-1), -w_exp), np.ldexp(Wdf.reshape(-1), -w_exp)
    wsum_l = wf_l + wdf_l
    f_terms = bool(np.any(wsum_l))
    # J RΨ = R JΨ exactly when both are causal and R acts alike on every channel
    commutes = self._J.start >= 0 and self._J.nu == 1
    costs = [_cost(self, e_arr, fj, fj)]
    steps: list[float] = []
    used: list[str] = []
    messages: list[str] = []
    reflected = 0
    moved = np.zeros(nb + na, dtype=bool)
    converged = False
    cur = np.ldexp(th, to_eq)
    iterates = [(cur, inv)]
    filt = _apply_inverse(inv, stack)
    for _ in range(self._inner):
        rpsi, rjpsi, rdy = filt[:, :, :nb], filt[:, :, nb : 2 * nb], filt[:, :, 2 * nb :]
        f_p = rpsi @ cur[:nb]
        xi_f = [self._den.derivative(k, f_p)[:, :, None] for k in range(na)]
        fa = -_apply_inverse(inv, np.concatenate(xi_f, axis=2)) if na else rpsi[:, :, :0]
        F = np.concatenate([rpsi, fa], axis=2)  # ∂f/∂θ at θ⁽ⁱ⁾
        c = f_p - F @ cur  # f(θ) ≈ Fθ + c
        # the SK error model ε(θ) = y + R(A(θ_a) − A(θ_a⁽ⁱ⁾))y − RJΨθ_b = ε0 − Φθ with
        # Φ = [R JΨ, −R ξ_k y] (A commuted with J)
        phi = np.concatenate([rjpsi, -rdy], axis=2)
        eps0 = y + phi[:, :, nb:] @ cur[nb:]
        step_method = self._method
        Z = phi
        if step_method == "iv":
            # instruments Z = JF
            za = np.stack([self._J.apply(fa[:, :, k]) for k in range(na)], axis=2)
            if na and not np.any(za):
                step_method = "sk"
            else:
                zb = (
                    rjpsi
                    if commutes and _causal(inv)
                    else np.stack([self._J.apply(rpsi[:, :, k]) for k in range(nb)], axis=2)
                )
                Z = np.concatenate([zb, za], axis=2)
        used.append(step_method)
        Zl = Z.reshape(-1, nb + na)
        Fl = F.reshape(-1, nb + na)
        M = Zl.T @ (we_l[:, None] * phi.reshape(-1, nb + na))
        rhs = Zl.T @ (we_l * eps0.reshape(-1))
        if f_terms:
            M += Fl.T @ (wsum_l[:, None] * Fl)
            cl = c.reshape(-1)
            rhs += Fl.T @ (wdf_l * (fj.reshape(-1) - cl) - wf_l * cl)
        new, active, scale = _solve(M, rhs, cur, names)
        moved |= active
        # keep the denominator stable
        new, n_ref, msg = _stabilise(self, new, cur, nb)
        reflected += n_ref
        if msg:
            messages.append(msg)
        inv = _inverse(self, new[nb:])
        d = (new - cur) / scale
        step = float(np.linalg.norm(d) / max(np.linalg.norm(new / scale), 1e-300))
        steps.append(step)
        cur = new
        filt = _apply_inverse(inv, stack)
        f_new = filt[:, :, :nb] @ cur[:nb]
        jf = (
            filt[:, :, nb : 2 * nb] @ cur[:nb]
            if commutes and _causal(inv)
            else (self._J.apply(f_new))
        )
        costs.append(_cost(self, y - jf, f_new, fj))
        iterates.append((cur, inv))
        if step <= self._tol:
            converged = True
            break
    # the iterate of lowest cost (an inner iteration is not a descent method); the last
    # one unless an earlier one is lower by more than rounding
    best = int(np.argmin(costs))
    if costs[-1] <= costs[best] * (1 + BEST_RTOL):
        best = len(costs) - 1
    cur, inv = iterates[best]
    out = np.ldexp(cur, -to_eq)
    if not np.all(np.isfinite(out)):
        k = int(np.flatnonzero(~np.isfinite(out))[0])
        raise ValueError(
            f"the updated θ[{k}] ({names[k]!r}) overflows float64: the error (max |e| = "
            f"{float(np.max(np.abs(e_arr))):.3g}) asks for a feedforward the units cannot "
            "represent"
        )
    report = dict(
        method=self._method,
        iterations=len(steps),
        converged=converged,
        steps=tuple(steps),
        costs=tuple(costs),
        steps_used=tuple(used),
        reflected=reflected,
        stabilised=tuple(messages),
        poles=tuple(tuple(complex(z) for z in ri.roots) for ri in inv),
        frozen=tuple(nm for nm, m in zip(names, moved, strict=True) if not m),
        best=best,
    )
    return out, report


def _stabilise(self, new, prev, nb):
    """θ with a denominator whose roots are inside the unit circle (``"reflect"``)."""
    if self._unstable != "reflect" or new.size == nb:
        return new, 0, ""
    alpha = self._den.coefficients(new[nb:])
    count = 0
    target = alpha.copy()
    for r in range(alpha.shape[0]):
        target[r], k = _reflected_alpha(alpha[r])
        count += k
    if not count:
        return new, 0, ""
    # refit θ_a: α − δ0 − fixed = Σ_k θ_a,k stencil_k, all rows at once
    st = self._den._stencil.reshape(len(self._den.names), -1).T
    goal = target - self._den._base
    fit = np.linalg.lstsq(st, goal.reshape(-1), rcond=None)[0]
    out = new.copy()
    out[nb:] = fit
    if _stable(self._den.coefficients(fit)):
        return out, count, f"reflected {count} denominator root(s) inside the unit circle"
    # outside the span: shorten the step from the previous (stable) θ_a
    t = 1.0
    for _ in range(60):
        t *= 0.5
        out[nb:] = prev[nb:] + t * (new[nb:] - prev[nb:])
        if _stable(self._den.coefficients(out[nb:])):
            break
    else:  # pragma: no cover - prev is stable, so a small enough step is
        out[nb:] = prev[nb:]
    return (
        out,
        count,
        (
            f"{count} denominator root(s) outside the unit circle; the reflected polynomial "
            f"is outside the denominator's span, the step was shortened to {t:.3g}"
        ),
    )


def _exponents(columns: NDArray[np.float64]) -> NDArray[np.int64]:
    """Per column of ``columns`` (rows, k) the exponent x of frexp: max |column| / 2^x in
    [0.5, 1) (0 for a zero column), bounded like the core's."""
    peak = np.max(np.abs(columns), axis=0, initial=0.0)
    out: NDArray[np.int64] = np.clip(np.frexp(peak)[1], -1000, 1000).astype(np.int64)
    return out


def _weight_exponent(weights: Sequence[float], gains: Sequence[float]) -> int:
    """The exponent p of one power of two that brings the largest weight·gain² near 1."""
    terms = [
        int(np.frexp(w)[1]) + 2 * int(np.frexp(g)[1])
        for w, g in zip(weights, gains, strict=True)
        if w > 0 and g > 0
    ]
    return int(np.clip(max(terms, default=0), -1000, 1000))


def _causal(inv: Sequence[_RowInverse]) -> bool:
    """Whether A⁻¹ is causal on every row (no anti-causal factor, no advance)."""
    return all(ri.anticausal.size == 1 and ri.shift <= 0 for ri in inv)


def _stable(alpha: NDArray[np.float64]) -> bool:
    return all(np.all(np.abs(_row_inverse(a).roots) < 1.0) for a in alpha)


def _solve(
    M: NDArray[np.float64],
    rhs: NDArray[np.float64],
    cur: NDArray[np.float64],
    names: Sequence[str],
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """θ from the scaled normal equations; columns with a zero diagonal keep their value.
    Returns (θ, the moved columns, the column scaling D)."""
    diag = np.abs(np.diag(M))
    active = diag > 1e-300 * max(float(diag.max(initial=0.0)), 1e-300)
    active &= diag > 0
    scale = np.ones_like(diag)
    scale[active] = 1.0 / np.sqrt(diag[active])
    out = cur.copy()
    if not np.any(active):
        return out, active, scale
    idx = np.flatnonzero(active)
    Ms = M[np.ix_(idx, idx)] * scale[idx][:, None] * scale[idx][None, :]
    r = rhs[idx] - M[np.ix_(idx, np.flatnonzero(~active))] @ cur[~active]
    cond = np.linalg.cond(Ms)
    if not cond < 1e14:
        raise _milc.ExcitationError(
            f"the rational update is singular (scaled condition number {cond:.3g}) in the "
            f"columns {[names[int(k)] for k in idx]}: the trial does not excite them independently"
        )
    out[idx] = scale[idx] * np.linalg.solve(Ms, scale[idx] * r)
    return out, active, scale
