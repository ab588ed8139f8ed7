"""Three experiments beyond the paper: (a) standard ILC does not extrapolate,
(b) block-diagonal J with Wf = 0 on a strongly coupled stage, (c) SISO-structured Ψ vs Ψ1."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .. import BasisILC, SimulationError, run_trials
from ._common import Context, Result, fmt, md_table, plot_max_errors, pyplot, um


def extra_a(ctx: Context) -> Result:
    """(a) Standard norm-optimal ILC on the changing setpoints of III.7: no extrapolation."""
    res = Result("extra_a", "Extra (a): standard norm-optimal ILC on the changing setpoints")
    refs = ctx.changing_references()
    m = ctx.trials
    hs = ctx.norm_optimal_study(refs)
    hb = ctx.basis_study("psi3", refs)["history"]
    e0 = hb.max_abs_error[0]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    plot_max_errors(ax, hb, e0, "o-", "Ψ3 ", axes=(0, 1))
    plot_max_errors(ax, hs, e0, "s--", "standard ", axes=(0, 1))
    ax.axvline(m + 0.5, color="k", lw=0.6, ls="--")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    jb = np.max(hb.max_abs_error[m:], axis=0) / hb.max_abs_error[m - 1]
    js = np.max(hs.max_abs_error[m:], axis=0) / hs.max_abs_error[m - 1]
    ctx.save_fig(
        res,
        fig,
        "fig_extra_a",
        f"X and Y max errors, normalised by feedback only "
        f"({um(e0[:2])}), for basis ILC Ψ3 (o) and standard ILC (s); the setpoint "
        f"changes from trial {m + 1} on. Trial {m}: Ψ3 {um(hb.max_abs_error[m - 1, :2])}"
        f", standard {um(hs.max_abs_error[m - 1, :2])}; first changed trial: Ψ3 "
        f"{um(hb.max_abs_error[m, :2])}, standard {um(hs.max_abs_error[m, :2])}.",
    )
    ctx.save_data(res, "extra_a", standard_max=hs.max_abs_error, basis_max=hb.max_abs_error)
    ch_b, ch_s = hb.max_abs_error[m, :2], hs.max_abs_error[m, :2]
    res.verdict(
        "standard ILC does not extrapolate: its X/Y error jumps ≥ 3× at the change",
        np.all(js[:2] >= 3),
        f"standard worst-after / trial {m} = {fmt(js[:2])} (x/y)",
    )
    res.verdict(
        "basis ILC (Ψ3) extrapolates better: lower X/Y error than standard ILC on the "
        "first changed trial",
        np.all(ch_b < ch_s),
        f"Ψ3 {um(ch_b)} vs standard {um(ch_s)} (x/y); Ψ3 jump ×{fmt(jb[:2])}",
    )
    return res


def extra_b(ctx: Context) -> Result:
    """(b) Block-diagonal J, Wf = 0, strongly coupled stage: analyze predicts divergence.

    The divergence is predicted by ``analyze`` before the first trial; Wf > 0 restores
    convergence."""
    res = Result("extra_b", "Extra (b): block-diagonal J, Wf = 0, strongly coupled stage")
    c = ctx.cfg["extra_b"]
    params = ctx.params(
        m2=c["m2"], m3=c["m3"], b32y=c["b32y"], i3xx=c["i3xx"], mode_cross=c["mode_cross"]
    )
    wb = ctx.plant(params=params)
    r = ctx.reference(wb)
    refs = [r] * c["trials"]
    Jb, J0 = ctx.model_J(wb, False), ctx.J(wb, True)
    bf = ctx.basis_for("psi3", wb)
    out = {}
    wf_on = np.asarray(c["wf"], dtype=float)
    for label, wf in (("Wf = 0", np.zeros(3)), (f"Wf = {fmt(wf_on)}", wf_on)):
        We, Wf, _ = ctx.weights(wb, r, ctx.cfg["weights"]["we"], 1.0)
        Wf = Wf * wf
        We = We * np.array([1.0, 1.0, c["we_z"]])
        learner = BasisILC(Jb, We, Wf, 0.0, unexcited="raise")
        a = learner.analyze(bf(r), true_J=J0)
        plant = ctx.plant(params=params)
        err: NDArray[np.float64] | None
        try:
            h = run_trials(plant, learner, bf, refs, progress=ctx.progress)
            err, failed = h.max_abs_error, ""
        except SimulationError as exc:  # a trial diverged (|e| beyond max_error)
            done = getattr(exc, "history", None)  # the trials before it (run_trials)
            err = None if done is None or not len(done.max_abs_error) else done.max_abs_error
            failed = f"trial {0 if err is None else err.shape[0] + 1}: {str(exc).splitlines()[0]}"
        out[label] = (a, err, failed)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    e0 = None
    for k, (label, (a, err, _)) in enumerate(out.items()):
        if err is None:
            continue
        e0 = err[0] if e0 is None else e0
        t = np.arange(1, err.shape[0] + 1)
        for ch in range(3):
            ax.semilogy(
                t,
                err[:, ch] / e0[ch],
                ["o-", "x--"][k],
                ms=3,
                color=f"C{ch}",
                label=f"{label} {'xyz'[ch]} (ρ = {a.spectral_radius:.3g})",
            )
    ax.set_xlabel("trial")
    ax.set_ylabel("max |e| / feedback-only")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_extra_b",
        f"Ψ3 with block-diagonal J on a strongly coupled "
        f"stage (m2 = {c['m2']:g} kg, m3 = {c['m3']:g} kg, b32y = {c['b32y']:g} m, I3xx = "
        f"{c['i3xx']:g} kg·m², modal cross-coupling {c['mode_cross']:g}; Z error "
        f"weighted {c['we_z']:g}× more); ρ(Q − L J0 Ψ) from analyze before trial 1.",
    )
    (a0, e_0, f0), (a1, e_1, f1) = out.values()
    ctx.save_data(res, "extra_b", rho=np.array([a0.spectral_radius, a1.spectral_radius]),
                  norm=np.array([a0.convergence_norm, a1.convergence_norm]),
                  max_error_wf0=np.zeros(0) if e_0 is None else e_0,
                  max_error_wf=np.zeros(0) if e_1 is None else e_1)  # fmt: skip

    def grows(err: NDArray[np.float64] | None, failed: str) -> bool:
        return err is None or bool(np.any(err[-1] > 2 * np.min(err, axis=0)))

    def settles(err: NDArray[np.float64] | None) -> bool:
        if err is None:
            return False
        half = err[err.shape[0] // 2 :]
        return bool(np.all(err[-1] <= err[0])) and bool(
            np.all(err[-1] <= 1.1 * np.min(half, axis=0))
        )

    res.verdict("analyze predicts divergence before the first trial (Wf = 0: ρ(Q − L J0 Ψ) > 1)",
                a0.spectral_radius > 1, f"ρ = {a0.spectral_radius:.4g}, "
                f"σ̄ = {a0.convergence_norm:.4g}")  # fmt: skip
    res.verdict("with Wf = 0 the trials diverge", grows(e_0, f0) or bool(f0),
                (f0 + "; " if f0 else "") + ("" if e_0 is None else
                f"max error first/min/last {um(e_0[0].max())}, "
                f"{um(np.min(e_0, axis=0).max())}, {um(e_0[-1].max())}"))  # fmt: skip
    res.verdict(f"Wf = {fmt(wf_on)} (normalised, x/y/z) restores convergence (predicted "
                "ρ < 1; no axis ends above its feedback-only error or 10 % above its minimum "
                "over the second half of the trials)",
                a1.spectral_radius < 1 and not f1 and settles(e_1),
                f"ρ = {a1.spectral_radius:.4g}; "
                + (f1 if e_1 is None or f1
                   else f"max error {um(e_1[0])} → {um(e_1[-1])}"))  # fmt: skip
    return res


def extra_c(ctx: Context) -> Result:
    """(c) SISO-structured Ψ vs MIMO Ψ1: redundant parameters and the setpoint change (III.A)."""
    res = Result("extra_c", "Extra (c): SISO-structured Ψ vs MIMO Ψ1 (III.A)")
    refs = ctx.changing_references()
    m = ctx.trials
    ss = ctx.basis_study("siso", refs)
    s1 = ctx.basis_study("psi1", refs)
    hs, h1 = ss["history"], s1["history"]
    th = dict(zip(hs.names, hs.theta[m], strict=True))
    gaps = {p: abs(th[f"{p}[y]"] - th[f"{p}[z]"]) / max(abs(th[f"{p}[y]"]), abs(th[f"{p}[z]"]))
            for p in ("m3*b32y", "m3*b32z")}  # fmt: skip
    e0 = h1.max_abs_error[0]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    plot_max_errors(ax, h1, e0, "o-", "Ψ1 ")
    plot_max_errors(ax, hs, e0, "x--", "SISO ")
    ax.axvline(m + 0.5, color="k", lw=0.6, ls="--")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    c1, cs = h1.max_abs_error[m - 1], hs.max_abs_error[m - 1]
    a1, as_ = np.max(h1.max_abs_error[m:], axis=0), np.max(hs.max_abs_error[m:], axis=0)
    ctx.save_fig(
        res,
        fig,
        "fig_extra_c",
        f"SISO-structured Ψ (nθ = 8, x) vs Ψ1 (nθ = 6, o) on "
        f"the realistic plant; the setpoint changes from trial {m + 1} on. Trial {m}: "
        f"Ψ1 {um(c1)}, SISO {um(cs)}; worst after: Ψ1 {um(a1)}, SISO {um(as_)}.",
    )
    ctx.save_data(res, "extra_c", siso_max=hs.max_abs_error, psi1_max=h1.max_abs_error,
                  siso_theta=hs.theta, psi1_theta=h1.theta)  # fmt: skip
    th1 = dict(zip(h1.names, h1.theta[m], strict=True))
    tru = dict(zip(h1.names, s1["plant"].true_theta("psi1"), strict=True))
    rows = [[f"`{p}`", f"{th[p + '[y]']:.4g}", f"{th[p + '[z]']:.4g}", f"{th1[p]:.4g}",
             f"{tru[p]:.4g}"] for p in ("m3*b32y", "m3*b32z")]  # fmt: skip
    res.tables.append(
        (
            f"SISO-structured θ after trial {m} (shared parameters twice)",
            md_table(["θ", "[y] row", "[z] row", "Ψ1 (shared)", "plant"], rows),
        )
    )
    res.verdict(
        "the SISO structure learns two different values for a parameter it repeats (> 5 % apart)",
        max(gaps.values()) > 0.05,
        ", ".join(f"{k}: {100 * v:.3g} % apart" for k, v in gaps.items()),
    )
    cost_s, cost_1 = (as_ / cs), (a1 / c1)
    res.verdict(
        "the redundant parameters cost at the setpoint change: SISO's Y/Z errors grow "
        "more than Ψ1's",
        np.all(as_[1:] > a1[1:]),
        f"worst after the change: SISO {um(as_[1:])} vs Ψ1 {um(a1[1:])} (y/z); "
        f"growth SISO ×{fmt(cost_s[1:])}, Ψ1 ×{fmt(cost_1[1:])}",
        "on this plant both bases leave errors dominated by what neither models "
        "(friction, flexible modes, delay: Ψ2/Ψ3 remove most of them), which changes "
        "little with a ±5 % setpoint; the extra freedom of the SISO structure even fits "
        "the Z row better",
    )
    res.notes.append(f"SISO uses nθ = {len(hs.names)}, Ψ1 nθ = {len(h1.names)}.")
    return res
