"""Two experiments beyond the paper with rational basis functions on a collocated two-mass
axis (:func:`milc.plants.two_mass_axis`): rational vs polynomial basis, repeated and
changed setpoints; the fixed points of the SK and IV inner iterations against the true
optimum."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import BasisILC, RationalBasisILC, run_trials
from .. import reference as R
from ..plants import TwoMassAxis, two_mass_axis
from ._common import Context, Result, fmt, md_table, pyplot, theta_table

#: sizes: (trial length in samples, repeated trials); the move: distance (m), duration (s)
#: and start (s) at the default 2 kHz; the changed setpoints scale the duration.
SIZES = {False: (1600, 8), True: (800, 4)}
MOVE = (0.01, 0.06, 0.05)
CHANGES = (0.8, 1.2)


def _setup(ctx: Context, **plant: Any) -> tuple[TwoMassAxis, int, int]:
    n, trials = SIZES[bool(ctx.cfg.quick)]
    return two_mass_axis(seed=ctx.seed, **plant), n, trials


def _move(axis: TwoMassAxis, n: int, duration_scale: float = 1.0) -> R.Reference:
    d, T, t0 = MOVE
    return R.point_to_point(d, T * duration_scale, t0, n, axis.fs)


def extra_rational(ctx: Context) -> Result:
    """Rational vs polynomial basis on the two-mass axis: converged error, learnt
    parameters vs the exact inverse, and the error at ±20 % faster/slower moves."""
    res = Result("extra_rational", "Extra: rational vs polynomial basis on a two-mass axis")
    axis, n, m = _setup(ctx)
    task = _move(axis, n)
    refs = [task] * m + [_move(axis, n, s) for s in CHANGES]
    J = axis.process_sensitivity(n)
    e0 = np.max(np.abs(axis.run(task).e))
    We, Wf = 1.0 / e0**2, 1e-14
    rational = RationalBasisILC(J, axis.denominator(), We, Wf, method="iv")
    hr = run_trials(axis, rational, axis.numerator_basis, refs, progress=ctx.progress)
    poly = BasisILC(J, We, Wf)
    hp = run_trials(axis, poly, axis.polynomial_basis, refs, progress=ctx.progress)
    assert hr.theta is not None and hp.theta is not None
    er, ep = hr.max_abs_error[:, 0], hp.max_abs_error[:, 0]
    true = np.asarray(axis.rational_theta)
    learnt = hr.theta[m]
    dev = np.abs(learnt / true - 1)
    freqs = np.linspace(1.0, 3 * axis.params["f_antiresonance"], 300)
    s = 2j * np.pi * freqs
    th_p = hp.theta[m]
    fr_poly = sum(th_p[k] * s ** (k + 1) for k in range(4))
    th = learnt
    fr_rat = sum(th[k] * s ** (k + 1) for k in range(4)) / (1 + th[4] * s + th[5] * s**2)
    fr_true = axis.inverse_response(freqs)

    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.0, 3.4))
    k = np.arange(1, len(refs) + 1)
    ax1.semilogy(k, ep * 1e6, "s--", ms=3, label="polynomial (vel … snap)")
    ax1.semilogy(k, er * 1e6, "o-", ms=3, label="rational (IV)")
    ax1.axvline(m + 0.5, color="k", lw=0.6, ls="--")
    ax1.set(xlabel="trial", ylabel="max |e| (µm)")
    ax1.grid(True, which="both", lw=0.3)
    ax1.legend(fontsize=7)
    ax2.loglog(freqs, np.abs(fr_true), "k-", lw=2, alpha=0.4, label="exact G⁻¹")
    ax2.loglog(freqs, np.abs(fr_rat), "C1--", label="rational, learnt")
    ax2.loglog(freqs, np.abs(fr_poly), "C0:", label="polynomial, learnt")
    ax2.set(xlabel="frequency (Hz)", ylabel="|F| (N/m)")
    ax2.grid(True, which="both", lw=0.3)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    p = axis.params
    ctx.save_fig(
        res,
        fig,
        "fig_extra_rational",
        f"Left: max error per trial on the two-mass axis (anti-resonance "
        f"{p['f_antiresonance']:g} Hz, resonance {p['f_resonance']:.3g} Hz, encoder on the "
        f"motor; feedback only {e0 * 1e6:.3g} µm); trials {m + 1}–{m + 2}: the move "
        f"{CHANGES[0]:g}× and {CHANGES[1]:g}× as long. Right: the learnt feedforward filters "
        "against the exact inverse.",
    )
    ctx.save_data(
        res,
        "extra_rational",
        rational_max=hr.max_abs_error,
        polynomial_max=hp.max_abs_error,
        rational_theta=hr.theta,
        polynomial_theta=hp.theta,
        true_theta=true,
        freqs=freqs,
        fr_true=fr_true,
        fr_rational=fr_rat,
        fr_polynomial=fr_poly,
    )
    res.tables.append(
        (
            f"Rational θ after trial {m} vs the exact inverse G⁻¹ = B/A",
            theta_table(hr.names or (), learnt, true),
        )
    )
    rows = [
        [
            f"converged (trial {m})",
            f"{ep[m - 1] * 1e6:.4g}",
            f"{er[m - 1] * 1e6:.4g}",
            fmt(ep[m - 1] / er[m - 1]),
        ]
    ]
    for j, sc in enumerate(CHANGES):
        rows.append(
            [
                f"move {sc:g}× as long",
                f"{ep[m + j] * 1e6:.4g}",
                f"{er[m + j] * 1e6:.4g}",
                fmt(ep[m + j] / er[m + j]),
            ]
        )
    res.tables.append(
        ("Max error (µm)", md_table(["trial", "polynomial", "rational", "ratio"], rows))
    )
    conv = ep[m - 1] / er[m - 1]
    res.verdict(
        "the rational basis converges to a max error ≥ 10× below the polynomial one's",
        conv >= 10,
        f"polynomial {ep[m - 1] * 1e6:.3g} µm, rational {er[m - 1] * 1e6:.3g} µm (×{conv:.3g})",
    )
    res.verdict(
        "the learnt rational θ is the exact inverse within 1 %",
        np.all(dev < 0.01),
        "largest deviation " + f"{100 * dev.max():.3g} % ({(hr.names or ())[int(np.argmax(dev))]})",
    )
    jr = er[m:] / er[m - 1]
    jp = ep[m:] / ep[m - 1]
    res.verdict(
        "at the ±20 % changed moves the rational error stays ≥ 10× below the "
        "polynomial one's (it extrapolates)",
        np.all(ep[m:] >= 10 * er[m:]),
        f"changed moves: polynomial {fmt(ep[m:] * 1e6)} µm (×{fmt(jp)} its converged), "
        f"rational {fmt(er[m:] * 1e6)} µm (×{fmt(jr)})",
    )
    return res


def _fixed_points(
    axis: TwoMassAxis, n: int
) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any], NDArray[np.float64], Any]:
    from scipy.optimize import least_squares

    task = _move(axis, n)
    J = axis.process_sensitivity(n)
    basis = axis.numerator_basis(task)
    e0 = axis.run(task).e
    scale_e = float(np.max(np.abs(e0)))
    out: dict[str, NDArray[np.float64]] = {}
    reports: dict[str, Any] = {}
    for method in ("sk", "iv"):
        ln = RationalBasisILC(
            J, axis.denominator(), 1.0 / scale_e**2, method=method, inner_iterations=200, tol=1e-12
        )
        out[method] = np.asarray(ln.update(np.zeros(6), e0, basis))
        reports[method] = ln.report
    true = np.abs(np.asarray(axis.rational_theta))

    def residual(z: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(((e0 - J.apply(ln.feedforward(z * true, basis))) / scale_e).ravel())

    best = None
    for start in out.values():  # the optimum from both fixed points: keep the lower cost
        sol = least_squares(
            residual, start / true, xtol=1e-15, ftol=1e-15, gtol=1e-15, x_scale="jac"
        )
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    return out, reports, best.x * true, residual


def extra_sk_iv(ctx: Context) -> Result:
    """SK vs IV: the fixed point of each inner iteration against the true optimum of the
    cost, on trial data the rational basis cannot cancel (Coulomb friction, noise)."""
    res = Result("extra_sk_iv", "Extra: SK vs IV fixed points on the two-mass axis")
    axis, n, _ = _setup(ctx, coulomb=0.3, noise_std=5e-8)
    fixed, reports, opt, residual = _fixed_points(axis, n)

    def cost(th: NDArray[np.float64]) -> float:
        return float(np.sum(residual(th / np.abs(np.asarray(axis.rational_theta))) ** 2))

    c_opt = cost(opt)
    names = axis.rational_theta.names
    rel = {m: np.abs(fixed[m] / opt - 1) for m in fixed}
    extra = {m: cost(fixed[m]) / c_opt - 1 for m in fixed}
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.0, 3.4))
    x = np.arange(len(names))
    for j, m in enumerate(("sk", "iv")):
        ax1.bar(x + (j - 0.5) * 0.38, np.maximum(rel[m], 1e-16), 0.38, label=m.upper())
        ax2.semilogy(
            np.arange(len(reports[m].costs)),
            np.asarray(reports[m].costs) / c_opt - 1 + 1e-16,
            "o-",
            ms=3,
            label=m.upper(),
        )
    ax1.set_yscale("log")
    ax1.set_xticks(x, names)
    ax1.set(ylabel="|θ / θ_opt − 1|")
    ax1.legend(fontsize=7)
    ax2.set(xlabel="inner iteration", ylabel="cost / optimum − 1")
    ax2.grid(True, which="both", lw=0.3)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_extra_sk_iv",
        "Left: distance of each method's fixed point from the optimum of the cost (found by "
        "SciPy's least squares from both fixed points), per parameter. Right: the cost over "
        "the inner iterations of one update from θ = 0 (RationalReport.costs). Data: a "
        "feedback-only trial of the two-mass axis with 0.3 N Coulomb friction and 50 nm "
        "encoder noise.",
    )
    ctx.save_data(
        res,
        "extra_sk_iv",
        sk=fixed["sk"],
        iv=fixed["iv"],
        optimum=opt,
        sk_costs=np.asarray(reports["sk"].costs),
        iv_costs=np.asarray(reports["iv"].costs),
        optimum_cost=c_opt,
    )
    rows = [
        [
            f"`{nm}`",
            f"{opt[k]:.6g}",
            f"{fixed['sk'][k]:.6g}",
            f"{rel['sk'][k]:.2e}",
            f"{fixed['iv'][k]:.6g}",
            f"{rel['iv'][k]:.2e}",
        ]
        for k, nm in enumerate(names)
    ]
    res.tables.append(
        (
            "Fixed points vs the optimum",
            md_table(["θ", "optimum", "SK", "SK rel. dev.", "IV", "IV rel. dev."], rows),
        )
    )
    res.verdict(
        "IV's fixed point is the optimum of the cost (parameters within 1e-6, cost "
        "within 1e-9 relative)",
        rel["iv"].max() < 1e-6 and abs(extra["iv"]) < 1e-9,
        f"IV: max rel. deviation {rel['iv'].max():.2e}, cost +{extra['iv']:.2e}; "
        f"{reports['iv'].iterations} inner iterations",
    )
    res.verdict(
        "SK's fixed point is biased: its cost is above the optimum and its parameters "
        "differ (> 1e-5 relative)",
        extra["sk"] > 1e-9 and rel["sk"].max() > 1e-5,
        f"SK: max rel. deviation {rel['sk'].max():.2e}, cost +{extra['sk']:.2e}; "
        f"{reports['sk'].iterations} inner iterations",
    )
    return res
