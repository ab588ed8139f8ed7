"""The paper's experiments on the virtual wire bonder (EQUATIONS.md, "Experiments").

Each function takes a :class:`Context` and returns a :class:`Result` with figures, data and
verdicts computed from the data. Errors are normalised per axis by the feedback-only max
error (trial 1, θ0 = 0), like the paper's figures; the SI values are in the captions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .. import TrialHistory
from .. import wirebonder as W
from ._common import (
    AXES,
    Context,
    Result,
    fmt,
    markdown_text,
    md_table,
    plot_max_errors,
    pyplot,
    theta_table,
    um,
)
from .fleet import d_figures, d_grid, d_verdicts

PRETTY = {"siso": "Ψ_SISO", "psi1": "Ψ1", "psi2": "Ψ2", "psi3": "Ψ3", "psi4": "Ψ4",
          "psi_m": "Ψm", "psi_l": "Ψl"}  # fmt: skip


def converged(h: TrialHistory, k: int = 3) -> NDArray[np.float64]:
    """Converged max error per axis: the mean of the last ``k`` trials' max |e| (noise)."""
    return np.asarray(np.mean(h.max_abs_error[-k:], axis=0))


def b1(ctx: Context) -> Result:
    """App. B, Fig. B.1: rigid simulation, Ψ1, We = 1e10, Wf = 1e-10, WΔf = 0."""
    res = Result("b1", "App. B (Fig. B.1): rigid-body simulation with Ψ1")
    c = ctx.cfg["b1"]
    st = ctx.basis_study("psi1", fidelity="rigid", full_J=True, we=c["we"], wf=c["wf"],
                         trials=c["trials"])  # fmt: skip
    h, wb = st["history"], st["plant"]
    e0, el = h.max_abs_error[0], h.max_abs_error[-1]
    true = wb.true_theta("psi1")
    th = h.theta[-1]
    rel = np.abs(th / true - 1)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    plot_max_errors(ax, h, e0)
    ax.legend(fontsize=8)
    ax.set_title("B.1: rigid plant, Ψ1, We = 1e10, Wf = 1e-10 (normalised)", fontsize=9)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_b1", f"Normalised max errors per trial (Fig. B.1). Trial 1 "
                 f"(feedback only): {um(e0)} (x/y/z); last trial: {um(el)}.")  # fmt: skip
    ctx.save_data(res, "b1", max_abs_error=h.max_abs_error, theta=h.theta, true_theta=true,
                  names=np.array(h.names))  # fmt: skip
    res.tables.append(("Learnt θ after the last trial vs the rigid plant's (Ψ1)",
                       theta_table(h.names, th, true)))  # fmt: skip
    red = e0 / el
    res.verdict("errors vanish (max error down by ≥ 100× on every axis)", np.all(red >= 100),
                f"reduction {fmt(red)}× (x/y/z): {um(e0)} → {um(el)}")  # fmt: skip
    ident = ctx.cfg["run"]["model"] == "identified"
    res.verdict("learnt θ within 1 % of the model", np.all(rel < 0.01),
                f"max deviation {100 * rel.max():.3g} % ({h.names[int(np.argmax(rel))]})",
                "run.model = \"identified\": J carries the FRF identification error, so the "
                "update's fixed point is not the model's θ (the paper's B.1 uses the exact "
                "model)" if ident else "with the exact J0 the fixed point is the model's θ; "
                "look at the weights (b1.we, b1.wf)")  # fmt: skip
    return res


def iii2_5(ctx: Context) -> Result:
    """III.2–III.5: Ψ1 → Ψ2 → Ψ3 → Ψ4 on the realistic plant, block-diagonal J."""
    res = Result("iii2_5", "III.2–III.5 (Figs. III.2–III.5): adding basis functions")
    bases = ctx.cfg["iii2_5"]["bases"]
    studies = {b: ctx.basis_study(b) for b in bases}
    plt = pyplot()
    conv = {}
    rows = []
    e0 = None
    for b, st in studies.items():
        h = st["history"]
        e0 = h.max_abs_error[0]
        conv[b] = converged(h)
        fig, ax = plt.subplots(figsize=(5.5, 3.4))
        plot_max_errors(ax, h, e0)
        ax.legend(fontsize=8)
        ax.set_title(f"{PRETTY[b]}: realistic plant, block-diagonal J, We = I, Wf = 4e-4·I "
                     "(normalised)", fontsize=8)  # fmt: skip
        fig.tight_layout()
        fig_no = {"psi1": "III.2", "psi2": "III.3", "psi3": "III.4", "psi4": "III.5"}.get(b, "")
        ctx.save_fig(res, fig, f"fig_{b}", f"Fig. {fig_no}: normalised max errors with "
                     f"{PRETTY[b]}. Feedback only: {um(e0)}; converged (mean of the last 3 "
                     f"trials): {um(conv[b])}.")  # fmt: skip
        a = st["analysis"]
        rows.append(
            [
                PRETTY[b],
                len(h.names),
                *(f"{v * 1e6:.3g}" for v in conv[b]),
                f"{a.cond:.2e}",
                f"{a.scaled_cond:.2e}",
                f"{a.spectral_radius:.3g}",
            ]
        )
        ctx.save_data(res, b, max_abs_error=h.max_abs_error, theta=h.theta,
                      names=np.array(h.names))  # fmt: skip
    assert e0 is not None
    res.tables.append(("Converged max error (µm) and cond(A) per parametrisation",
                       md_table(["basis", "nθ", "x", "y", "z", "cond(A)", "cond(A), columns "
                                 "scaled", "ρ(Q − L J0 Ψ)"], rows)))  # fmt: skip
    if "psi3" in studies:
        st = studies["psi3"]
        res.tables.append(("Learnt θ with Ψ3 vs the realistic plant's",
                           theta_table(st["history"].names, st["history"].theta[-1],
                                       st["plant"].true_theta("psi3"))))  # fmt: skip
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    x = np.arange(3)
    w = 0.8 / len(conv)
    for k, (b, v) in enumerate(conv.items()):
        ax.bar(x + k * w, v / e0, w, label=PRETTY[b])
    ax.set_yscale("log")
    ax.set_xticks(x + 0.4 - w / 2, AXES)
    ax.set_ylabel("converged max |e| / feedback-only")
    ax.legend(fontsize=8)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_compare", "Converged normalised max error per axis and basis.")
    if {"psi1", "psi3"} <= conv.keys():
        h1 = studies["psi1"]["history"]
        ok = np.all(conv["psi1"] < e0) and np.max(conv["psi1"] / conv["psi3"]) >= 2
        res.verdict("III.2: Ψ1 converges but leaves relatively high errors (≥ 2× Ψ3's on "
                    "some axis)", ok, f"Ψ1 converged {um(conv['psi1'])} from {um(e0)}; "
                    f"Ψ1/Ψ3 = {fmt(conv['psi1'] / conv['psi3'])}; trial 2: "
                    f"{um(h1.max_abs_error[1])}")  # fmt: skip
    if {"psi1", "psi2"} <= conv.keys():
        ratio = conv["psi2"] / conv["psi1"]
        res.verdict("III.3: velocity terms (Ψ2) reduce the error substantially vs Ψ1 "
                    "(no axis worse by > 10 %, some axis ≥ 2× lower)",
                    np.all(ratio <= 1.1) and ratio.min() <= 0.5,
                    f"Ψ2/Ψ1 converged max error {fmt(ratio)} (x/y/z)")  # fmt: skip
    if {"psi2", "psi3"} <= conv.keys():
        rz = conv["psi3"][2] / conv["psi2"][2]
        wb = studies["psi3"]["plant"]
        ref = studies["psi3"]["refs"][0]
        pp = wb.params
        gam = -ref.pos[:, 2] / pp.l
        g0 = gam[0]
        poly = np.abs(pp.k_gamma2 * (gam**2 - g0**2) + pp.k_gamma3 * (gam**3 - g0**3))
        inert = np.abs(wb.true_theta("psi1")[4] * ref.acc[:, 2] / pp.l)
        res.verdict("III.4: the stiffness polynomial (Ψ3) notably lowers the Z error vs Ψ2 "
                    "(≤ 0.7×)", rz <= 0.7,
                    f"Z: {um(conv['psi2'][2])} → {um(conv['psi3'][2])} (×{rz:.3g}); "
                    f"x/y ratio {fmt(conv['psi3'][:2] / conv['psi2'][:2])}",
                    f"on this task the plant's nonlinear pivot torque changes by at most "
                    f"{poly.max():.2g} N·m over the move (γ from {g0:.3g} to {gam[-1]:.3g} rad), "
                    f"against a peak inertial torque of {inert.max():.2g} N·m, and the "
                    "remaining Z error comes from effects outside both bases (flexible mode, "
                    "delay, Coulomb friction)")  # fmt: skip
    if {"psi3", "psi4"} <= conv.keys():
        ratio = conv["psi4"] / conv["psi3"]
        res.verdict("III.5: snap terms (Ψ4) give no significant gain over Ψ3 (no axis "
                    "improves by more than 20 %)", np.all(ratio >= 0.8),
                    f"Ψ4/Ψ3 converged max error {fmt(ratio)} (x/y/z)")  # fmt: skip
    return res


def iii6(ctx: Context) -> Result:
    """III.6: time-domain errors with Ψ3 after convergence, normalised by feedback only."""
    res = Result("iii6", "III.6 (Fig. III.6): time-domain errors with Ψ3 after convergence")
    st = ctx.basis_study("psi3")
    h = st["history"]
    k = min(5, h.trials - 1)  # trial 6 (index 5)
    e0 = h.e[0]
    scale = np.max(np.abs(e0), axis=0)
    t = np.arange(ctx.n) / st["plant"].fs * 1e3
    plt = pyplot()
    fig, grid = plt.subplots(3, 2, figsize=(9, 5.5), sharex=True)
    for c in range(3):
        ax, zoom = grid[c]
        ax.plot(t, e0[:, c] / scale[c], color="0.7", lw=0.8, label="feedback only")
        ax.plot(t, h.e[k][:, c] / scale[c], color=f"C{c}", lw=0.8, label=f"trial {k + 1}")
        ax.set_ylabel(f"e_{AXES[c]} / max|e0|")
        ax.grid(True, lw=0.3)
        zoom.plot(t, h.e[k][:, c] / scale[c], color=f"C{c}", lw=0.8)
        zoom.set_ylabel(f"trial {k + 1} (zoom)")
        zoom.grid(True, lw=0.3)
        sec = zoom.secondary_yaxis(
            "right",
            functions=(lambda v, s=scale[c]: v * s * 1e6, lambda v, s=scale[c]: v / (s * 1e6)),
        )
        sec.set_ylabel("µm")
    grid[0, 0].legend(fontsize=7, loc="upper right")
    grid[2, 0].set_xlabel("time [ms]")
    grid[2, 1].set_xlabel("time [ms]")
    fig.tight_layout()
    peak = np.max(np.abs(h.e[k]), axis=0)
    ctx.save_fig(res, fig, "fig_iii6", f"Errors of trial {k + 1} with Ψ3 (colour) and without "
                 f"feedforward (grey), normalised by the feedback-only max error {um(scale)}; "
                 f"trial {k + 1} peaks: {um(peak)}.")  # fmt: skip
    ctx.save_data(res, "iii6", e_feedback=e0, e_converged=h.e[k], t=t / 1e3)
    ratio = peak / scale
    res.verdict(f"Ψ3 decreases the tracking error significantly (trial {k + 1} ≤ 10 % of "
                "feedback-only on every axis)", np.all(ratio <= 0.1),
                f"max|e_{k + 1}|/max|e_0| = {fmt(ratio)} (x/y/z)")  # fmt: skip
    return res


def iii7_8(ctx: Context) -> Result:
    """III.7–III.8: ±5 % setpoint changes after the repeated trials, Ψ3."""
    res = Result("iii7_8", "III.7–III.8 (Figs. III.7–III.8): changing setpoints with Ψ3")
    refs = ctx.changing_references()
    st = ctx.basis_study("psi3", refs)
    h = st["history"]
    m = ctx.trials
    e0 = h.max_abs_error[0]
    conv = h.max_abs_error[m - 1]
    after = np.max(h.max_abs_error[m:], axis=0)
    plt = pyplot()
    fig, axs = plt.subplots(3, 1, figsize=(6, 5), sharex=True)
    t = np.arange(ctx.n) / st["plant"].fs * 1e3
    for c in range(3):
        base = refs[0].pos[:, c] - refs[0].pos[0, c]
        span = np.max(np.abs(base))
        for j, rr in enumerate(refs[m - 1 :]):
            axs[c].plot(t, (rr.pos[:, c] - rr.pos[0, c]) / span, lw=0.9,
                        label=f"trial {m + j}")  # fmt: skip
        axs[c].set_ylabel(f"r_{AXES[c]} (norm.)")
        axs[c].grid(True, lw=0.3)
    axs[0].legend(fontsize=6, ncol=3)
    axs[2].set_xlabel("time [ms]")
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_iii7", "Fig. III.7: setpoints of the trials from the change on, "
                 "normalised by the move of trial 1 (distances × (1 ± "
                 f"{ctx.cfg['reference']['change']:g}), durations × √ that: same peak "
                 "acceleration).")  # fmt: skip
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    plot_max_errors(ax, h, e0)
    ax.axvline(m + 0.5, color="k", lw=0.6, ls="--")
    ax.legend(fontsize=8)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_iii8", f"Fig. III.8: normalised max errors with Ψ3; the "
                 f"setpoint changes from trial {m + 1} on (dashed). Feedback only {um(e0)}, "
                 f"trial {m}: {um(conv)}, worst after the change: {um(after)}.")  # fmt: skip
    ctx.save_data(res, "iii7_8", max_abs_error=h.max_abs_error, theta=h.theta,
                  scales=np.array(ctx.changed_scales()))  # fmt: skip
    change_verdicts(
        res, h.max_abs_error, m, len(ctx.changed_scales()),
        why_jump="the virtual Z axis has exactly the Ψ3 structure (rigid body, viscous "
        "friction, cubic pivot stiffness) plus effects that Ψ3 misses on the repeated task as "
        "much as on the changed one, so Ψ3 extrapolates on Z too; the paper's machine has Z "
        "dynamics outside Ψ3",
        why_xy="the coupling terms p, q, v, w are in Ψ3 with their exact physical structure, "
        "so the learnt coupling extrapolates to new X/Y setpoints",
    )  # fmt: skip
    return res


def change_verdicts(res: Result, E: NDArray[np.float64], m: int, changed: int, *,
                    context: str = "", why_jump: str = "", why_xy: str = "",
                    also: str = "") -> None:  # fmt: skip
    """The verdicts of III.7–III.8 on the max errors ``E`` (trials, 3) of a run whose
    setpoint changes after trial ``m`` as :meth:`Context.changed_scales` says (``changed``
    trials after it): X and Y stay within 3× of their converged error while Z jumps (≥ 2×,
    more than X and Y); with 4 or more changed trials, the repeated setpoint of trial m + 3
    lowers Z again and the X/Y-only change of trial m + 4 affects Z more than X and Y.
    ``context`` starts each claim, ``also`` is added to the jump's measured numbers."""
    conv = E[m - 1]
    after = np.max(E[m:], axis=0)
    jump = after / conv
    res.verdict(
        f"{context}X and Y errors stay small after the change (≤ 3× their converged error)",
        np.all(jump[:2] <= 3),
        f"worst-after / trial {m} = {fmt(jump)} (x/y/z)",
    )
    res.verdict(f"{context}the Z error jumps after the change (≥ 2×, more than X and Y)",
                jump[2] >= 2 and jump[2] > jump[:2].max(),
                f"Z: {um(conv[2])} → {um(after[2])} (×{jump[2]:.3g}); X/Y ×{fmt(jump[:2])}"
                f"{also}", why_jump)  # fmt: skip
    if changed >= 4:
        # trial m+3 repeats trial m+2's setpoint; trial m+4 changes X and Y only
        z10, z11, z12 = E[m + 1, 2], E[m + 2, 2], E[m + 3, 2]
        res.verdict(f"{context}at trial {m + 3} (setpoint of trial {m + 2} repeated) the Z "
                    "error reduces again", z11 < z10,
                    f"Z: trial {m + 2} {um(z10)}, trial {m + 3} {um(z11)}",
                    f"the Z error did not jump at the change (worst ×{jump[2]:.3g}), so there "
                    "is no jump to recover from; trial-to-trial changes of this size are the "
                    "plant's noise and quantisation")  # fmt: skip
        g = E[m + 3] / E[m + 2]
        res.verdict(
            f"{context}at trial {m + 4} only the X and Y setpoints change, yet Z is affected "
            "more than X and Y (coupling)",
            g[2] > g[:2].max() and g[2] > 1.1,
            f"trial {m + 4} / trial {m + 3}: ×{fmt(g)} (x/y/z); Z {um(z11)} → {um(z12)}",
            why_xy,
        )


def iii9(ctx: Context) -> Result:
    """III.9: standard norm-optimal ILC vs basis ILC (Ψ3) on the repeated task, Y axis."""
    res = Result("iii9", "III.9 (Fig. III.9): standard norm-optimal ILC vs basis ILC, Y axis")
    st = ctx.basis_study("psi3")
    hb = st["history"]
    hs = ctx.norm_optimal_study(st["refs"])
    m = min(hb.trials, hs.trials)
    yb, ys = hb.max_abs_error[:m, 1], hs.max_abs_error[:m, 1]
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8, 3.2))
    k = np.arange(1, m + 1)
    a1.semilogy(k, yb / yb[0], "o-", color="C3", ms=3, label="basis ILC Ψ3")
    a1.semilogy(k, ys / yb[0], "s-", color="C0", ms=3, label="standard ILC")
    a1.set_xlabel("trial")
    a1.set_ylabel("max |e_y| / feedback-only")
    a1.grid(True, which="both", lw=0.3)
    a1.legend(fontsize=8)
    t = np.arange(ctx.n) / st["plant"].fs * 1e3
    a2.plot(t, hb.e[m - 1][:, 1] / yb[0], color="C3", lw=0.8)
    a2.plot(t, hs.e[m - 1][:, 1] / yb[0], color="C0", lw=0.8)
    a2.set_xlabel("time [ms]")
    a2.set_ylabel(f"e_y (trial {m}) / feedback-only max")
    a2.grid(True, lw=0.3)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_iii9", f"Fig. III.9: Y max error per trial (left) and the Y "
                 f"error of trial {m} (right); feedback-only Y max {um(yb[0])}, trial {m}: "
                 f"basis {um(yb[-1])}, standard {um(ys[-1])}. Same normalised weights and "
                 "full J0 for standard ILC.")  # fmt: skip
    ctx.save_data(res, "iii9", basis_max=hb.max_abs_error, standard_max=hs.max_abs_error)
    res.verdict(f"standard norm-optimal ILC reaches a lower Y error than basis ILC by trial {m}",
                ys[-1] < yb[-1], f"trial {m}: standard {um(ys[-1])} vs Ψ3 {um(yb[-1])} "
                f"(×{ys[-1] / yb[-1]:.3g})")  # fmt: skip
    return res


def iv1(ctx: Context) -> Result:
    """IV.1: full vs block-diagonal J with Ψ3."""
    res = Result("iv1", "IV.1 (Fig. IV.1): full vs block-diagonal J with Ψ3")
    bd = ctx.basis_study("psi3")
    fu = ctx.basis_study("psi3", full_J=True)
    hb, hf = bd["history"], fu["history"]
    e0 = hb.max_abs_error[0]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    plot_max_errors(ax, hb, e0, "o-", "block-diag. ")
    plot_max_errors(ax, hf, e0, "x--", "full ")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    cb, cf = converged(hb), converged(hf)
    ctx.save_fig(res, fig, "fig_iv1", f"Fig. IV.1: normalised max errors with Ψ3, block-"
                 f"diagonal (o) and full (x) J. Converged: block-diagonal {um(cb)}, full "
                 f"{um(cf)}; feedback only {um(e0)}.")  # fmt: skip
    ctx.save_data(res, "iv1", block_max=hb.max_abs_error, full_max=hf.max_abs_error)
    ratio = cf / cb
    sb = bd["analysis"].spectral_radius
    sf = fu["analysis"].spectral_radius
    res.verdict("full and block-diagonal J give similar convergence and performance "
                "(converged errors within ±30 %, both converge)",
                np.all(np.abs(ratio - 1) <= 0.3) and sb < 1 and sf < 1,
                f"full/block-diagonal converged max error {fmt(ratio)} (x/y/z); "
                f"ρ(Q − L J0 Ψ) {sb:.3g} (block-diag.) vs {sf:.3g} (full)")  # fmt: skip
    return res


def v2(ctx: Context) -> Result:
    """V.2, Table V.1: proportional accelerations r̈y = c·r̈γ with Ψm and Ψl (currents)."""
    res = Result("v2", "V.2 and Table V.1: persistence of excitation with r̈y = c·r̈γ")
    c = ctx.cfg["v2"]
    wb = ctx.plant(input="current")
    free = ctx.reference(wb)
    rx, ry = free.select(0), free.select(1)
    prop = W.proportional_yz(rx, ry, c["c"], l=wb.params.l, z_initial=wb.equilibrium_z())
    refs = [prop] * c["trials"]
    sm = ctx.basis_study("psi_m", refs, input="current")
    sl = ctx.basis_study("psi_l", refs, input="current")
    s3 = ctx.basis_study("psi3")
    hm, hl, h3 = sm["history"], sl["history"], s3["history"]
    p = wb.params
    th3 = dict(zip(h3.names, h3.theta[-1], strict=True))
    thm = dict(zip(hm.names, hm.theta[-1], strict=True))
    thl = dict(zip(hl.names, hl.theta[-1], strict=True))
    phys = {
        "Mass x": (th3["m1+m2+m3"], thm["m1+m2+m3"], thl["(m1+m2+m3)/Kx"] * p.kx),
        "Mass y": (th3["m2+m3"], thm["m2+m3"], thl["(m2+m3)/Ky"] * p.ky),
        "Inertia z": (th3["I"], thm["I"], thl["I/(a*Kz)"] * p.a * p.kz),
    }
    conds = (s3["analysis"], sm["analysis"], sl["analysis"])
    rows = [[k, "1", f"{v[1] / v[0]:.4g}", f"{v[2] / v[0]:.4g}"] for k, v in phys.items()]
    rows.append(["Condition number of A", *(f"{a.cond:.1e}" for a in conds)])
    rows.append(["cond(A), columns scaled", *(f"{a.scaled_cond:.1e}" for a in conds)])
    res.tables.append(("Table V.1: learnt parameters (each row normalised by the Ψ3 value "
                       "learnt with r̈y ≠ c·r̈γ) and cond(A)",
                       md_table(["parameter", "Ψ3 (r̈y ≠ c·r̈γ)", "Ψm (r̈y = c·r̈γ)",
                                 "Ψl (r̈y = c·r̈γ)"], rows)))  # fmt: skip
    dep = sl["analysis"].dependent
    cols = sorted(sl["history"].names.index(nm) + 1 for g in dep for nm in g)
    res.verdict(
        "with r̈y = c·r̈γ, analyze finds columns 3, 6, 8 and 9 of Ψl nearly dependent (V.5)",
        cols == [3, 6, 8, 9],
        f"nearly dependent groups {dep} = columns "
        f"{cols}; cond(A) columns scaled {sl['analysis'].scaled_cond:.2g}",
    )
    depm = sm["analysis"].dependent
    res.verdict(
        "Ψm keeps A well conditioned when r̈y = c·r̈γ (the paper's argument for Ψm, V.5)",
        not depm,
        f"analyze: nearly dependent {depm or 'none'}, cond(A) "
        f"columns scaled {sm['analysis'].scaled_cond:.2g}",
        "with q ≈ r̈γ and w ≈ r̈y (V.5), Ψm's m3·b32z column ≈ (1/c)·(m2+m3 column) "
        "+ c·(I column), so Ψm loses excitation too — as the paper's own Table V.1 "
        "(Ψm's Y mass ×891) shows",
    )
    groups = markdown_text(f"{dep or 'none'}; of Ψm: {sm['analysis'].dependent or 'none'}")
    res.notes.append(f"Nearly dependent columns of Ψl (analyze): {groups}.")
    plt = pyplot()
    fig, axs = plt.subplots(3, 1, figsize=(6, 5), sharex=True)
    t = np.arange(ctx.n) / wb.fs * 1e3
    for k in range(3):
        base = prop.pos[:, k] - prop.pos[0, k]
        axs[k].plot(t, base / np.max(np.abs(base)), color=f"C{k}")
        axs[k].set_ylabel(f"r_{AXES[k]} (norm.)")
        axs[k].grid(True, lw=0.3)
    axs[2].set_xlabel("time [ms]")
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_v1",
        f"Fig. V.1: references with r̈y = c·r̈γ, c = {c['c']:g} "
        f"(z moves {1e3 * (prop.pos[-1, 2] - prop.pos[0, 2]):.3g} mm), normalised.",
    )
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    e0 = hm.max_abs_error[0]
    plot_max_errors(ax, hm, e0, "o-", "Ψm ")
    plot_max_errors(ax, hl, e0, "x--", "Ψl ")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    cm, cl = converged(hm), converged(hl)
    ctx.save_fig(res, fig, "fig_v2", f"Fig. V.2: normalised max errors with Ψm (o) and Ψl (x), "
                 f"current inputs, r̈y = c·r̈γ. Feedback only {um(e0)}; converged Ψm {um(cm)}, "
                 f"Ψl {um(cl)}.")  # fmt: skip
    ctx.save_data(res, "v2", psi_m_max=hm.max_abs_error, psi_l_max=hl.max_abs_error,
                  theta_m=hm.theta, theta_l=hl.theta,
                  cond=np.array([a.cond for a in conds]),
                  scaled_cond=np.array([a.scaled_cond for a in conds]))  # fmt: skip
    res.verdict(
        "the errors still converge with both Ψm and Ψl (converged ≤ 20 % of "
        "feedback-only on every axis)",
        np.all(cm <= 0.2 * e0) and np.all(cl <= 0.2 * e0),
        f"Ψm {fmt(cm / e0)}, Ψl {fmt(cl / e0)} of feedback-only (x/y/z)",
    )
    rat = cl / cm
    res.verdict(
        "Ψm and Ψl perform similarly (converged errors within a factor 2)",
        np.all((rat >= 0.5) & (rat <= 2)),
        f"Ψl/Ψm {fmt(rat)} (x/y/z)",
    )
    mx = np.array(phys["Mass x"][1:]) / phys["Mass x"][0]
    res.verdict(
        "the X mass is unaffected (within 5 % of Ψ3's)",
        np.all(np.abs(mx - 1) <= 0.05),
        f"Ψm {mx[0]:.4g}, Ψl {mx[1]:.4g} (paper: 1.01, 1.004)",
    )
    yz = np.array([phys[k][1:] for k in ("Mass y", "Inertia z")]) / np.array(
        [[phys[k][0]] for k in ("Mass y", "Inertia z")]
    )
    res.verdict("the learnt Y mass and Z inertia are far off their physical values (ratio "
                "outside [0.5, 2], sign included; "
                "both parametrisations; paper ×891–×6904)", np.all((yz < 0.5) | (yz > 2)),
                f"Y mass Ψm ×{yz[0, 0]:.4g}, Ψl ×{yz[0, 1]:.4g}; Z inertia Ψm ×{yz[1, 0]:.4g}, "
                f"Ψl ×{yz[1, 1]:.4g}")  # fmt: skip
    sc = [a.scaled_cond for a in conds]
    res.verdict(
        "cond(A) grows: Ψ3 (r̈y ≠ c·r̈γ) < Ψm < Ψl (r̈y = c·r̈γ), columns scaled",
        sc[0] < sc[1] < sc[2],
        f"{sc[0]:.1e} < {sc[1]:.1e} < {sc[2]:.1e} (unscaled "
        f"{', '.join(f'{a.cond:.1e}' for a in conds)}; paper 1e5, 6e8, 2e10)",
    )
    return res


def d1_2(ctx: Context) -> Result:
    """App. D, Figs. D.1–D.2: Ky, Kz of the basis (Ψm) off by [−20, 20] %, rigid plant."""
    res = Result("d1_2", "App. D (Figs. D.1–D.2): unknown motor constants in Ψm")
    grid, ey, ez = d_grid(ctx, "rigid", ctx.cfg["d1"]["points"])
    d_figures(ctx, res, grid, ey, ez, "rigid")
    ctx.save_data(res, "d1_2", grid=grid, max_error_y=ey, max_error_z=ez)
    r = ctx.reference(ctx.plant("rigid", "current"))
    d_verdicts(res, grid, ey, ez, np.max(np.abs(r.acc), axis=0))
    return res
