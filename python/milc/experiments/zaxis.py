"""An experiment beyond the paper: a virtual Z axis with dynamics outside Ψ3 (cogging of the
Z motor, ``Params.cogging_on``), the paper's setpoint-change observations of III.7–III.8 on
it, and the basis selection (:func:`milc.select_basis`) that finds the missing terms."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .. import Basis, BasisILC, BasisSpec, TrialHistory, candidate_library, run_trials, select_basis
from ..reference import Reference
from ._common import AXES, Context, Result, fmt, md_table, plot_max_errors, pyplot, um
from .paper import change_verdicts
from .selection import HELD_OUT, TRAIN, feedback_only

#: Greedy steps without an improvement before the selection stops: the sine and the cosine
#: of a periodic force lower the error only together (one alone has the wrong phase), so the
#: search looks further than the default 2 steps past a step that does not help.
PATIENCE = 4


def extra_zaxis(ctx: Context) -> Result:
    """III.7–III.8 with the Z motor's cogging on: Ψ3's Z jump at the setpoint change, then
    the selector on feedback-only trials and Ψ3 with the periodic terms it names."""
    res = Result("extra_zaxis", "Extra: a Z axis with dynamics outside Ψ3 (cogging) and the "
                 "terms the selector finds")  # fmt: skip
    params = ctx.params(cogging_on=True)
    wb = ctx.plant(params=params)
    p = params
    r = ctx.reference(wb)
    refs = [r] * ctx.trials + [ctx.reference(wb, s) for s in ctx.changed_scales()]
    m = ctx.trials
    w = ctx.cfg["weights"]
    We, Wf, _ = ctx.weights(wb, r, w["we"], w["wf"])
    J = ctx.model_J(wb)
    options: dict[str, Any] = {"cross": False, "acc_pos": False, "shift": ctx.shift(wb)}
    lib = candidate_library(AXES, ("fx", "fy", "fz"), periodic={"z": p.cogging_pitch}, **options)
    periodic = set(lib.names) - set(candidate_library(AXES, ("fx", "fy", "fz"), **options).names)
    t0 = time.perf_counter()
    sel = select_basis(J, lib, [feedback_only(ctx, s, params) for s in TRAIN],
                       [feedback_only(ctx, s, params) for s in HELD_OUT], We=We, Wf=Wf,
                       patience=PATIENCE)  # fmt: skip
    cost = time.perf_counter() - t0
    found = tuple(nm for nm in sel.names if nm in periodic)
    psi3 = ctx.basis_for("psi3", wb)
    extra = BasisSpec(rows=lib.rows, columns=tuple(c for c in lib.columns if c[0] in found),
                      constants=lib.constants, shift=lib.shift,
                      channels=lib.channels) if found else None  # fmt: skip

    def learn(bf: Callable[[Reference], Basis]) -> TrialHistory:
        return run_trials(ctx.plant(params=params), BasisILC(J, We, Wf), bf, refs,
                          progress=ctx.progress)  # fmt: skip

    hp = learn(psi3)
    runs = [("Ψ3", hp)]
    if extra is not None:
        spec = extra
        runs.append(("Ψ3 + selected periodic terms",
                     learn(lambda ref: Basis.concat(psi3(ref), spec.evaluate(ref)))))  # fmt: skip
    runs.append(("selected basis", learn(sel.spec.evaluate)))
    off = ctx.basis_study("psi3", refs)["history"]  # the default plant (cogging off)

    def summary(h: TrialHistory) -> tuple[Any, Any, Any]:
        conv = h.max_abs_error[m - 1]
        after = np.max(h.max_abs_error[m:], axis=0)
        return conv, after, after / conv

    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.5, 3.4))
    e0 = hp.max_abs_error[0]
    plot_max_errors(ax1, hp, e0, label="Ψ3 ")
    if extra is not None:
        plot_max_errors(ax1, runs[1][1], e0, style="s:", label="Ψ3+periodic ")
    ax1.axvline(m + 0.5, color="k", lw=0.6, ls="--")
    ax1.legend(fontsize=6, ncol=2)
    zr = np.linspace(np.min(r.pos[:, 2]), np.max(r.pos[:, 2]), 400)
    ax2.plot(zr * 1e3, p.cogging_z * np.sin(2 * np.pi * zr / p.cogging_pitch
                                            + p.cogging_phase), lw=0.9)  # fmt: skip
    ax2.set(xlabel="bond-tip z [mm] over the stroke of the task", ylabel="cogging force [N]")
    ax2.grid(True, lw=0.3)
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_extra_zaxis",
        f"Left: normalised max error per trial with Ψ3 (solid) and Ψ3 plus the periodic terms "
        f"the selector named (dotted) on the plant with the Z motor's cogging "
        f"{p.cogging_z:g} N·sin(2π·z/{p.cogging_pitch * 1e3:g} mm + {p.cogging_phase:g}); the "
        f"setpoint changes from trial {m + 1} on (dashed). Right: the cogging force over the "
        "task's Z stroke.",
    )
    ctx.save_data(res, "extra_zaxis", **{f"max_{k}": h.max_abs_error for k, (_, h) in
                                         enumerate(runs)}, psi3_default_max=off.max_abs_error,
                  scales=np.array(ctx.changed_scales()))  # fmt: skip
    rows = []
    for label, h in [*runs, ("Ψ3, cogging off", off)]:
        c, a, j = summary(h)
        rows.append([label, um(c), um(a), fmt(j)])
    res.tables.append((f"Max error (µm): converged (trial {m}) and worst after the change",
                       md_table(["basis", "converged x/y/z", "after x/y/z", "jump x/y/z"],
                                rows)))  # fmt: skip
    th = dict(zip(sel.theta.names, np.asarray(sel.theta.values).tolist(), strict=True))
    res.tables.append(("Selected terms, in the order chosen",
                       md_table(["term", "θ", "validation error", "reduction", "cond(A)"],
                                [[s.name, fmt(th[s.name], 4), fmt(s.validation_error, 4),
                                  fmt(s.reduction, 3), fmt(s.cond, 3)]
                                 for s in sel.steps if s.kept])))  # fmt: skip

    conv, after, jump = summary(hp)
    _, _, jump_off = summary(off)
    change_verdicts(
        res, hp.max_abs_error, m, len(ctx.changed_scales()), context="with the cogging on, ",
        also=f"; cogging off ×{jump_off[2]:.3g}",
        why_jump="the cogging's pitch and the stroke leave the Ψ3 fit of the repeated task "
        "valid on the changed strokes too",
        why_xy="the cogging depends on Z's own position only: a change of the X and Y "
        "setpoints leaves the Z stroke, and so the fit of the cogging, as it was",
    )  # fmt: skip
    res.verdict(
        "the selector, on feedback-only trials, names the periodic pair sin and cos of "
        "2π·pos_z/pitch on the Z input",
        {r for c, t in lib.columns if c in found for r, _ in t} == {"fz"} and len(found) == 2,
        f"{len(sel.names)} of {sel.candidates} candidates kept, periodic: "
        f"{', '.join(found) or 'none'}; selection took {cost:.2g} s",
        "the feedback-only error of the training trials is dominated by the inertia; the "
        "periodic terms lower the held-out error too little to be kept",
    )
    if extra is not None:
        c2, a2, j2 = summary(runs[1][1])
        res.verdict(
            "with the selected periodic terms added to Ψ3, the Z error after the change is "
            "within 1.5× of its converged error",
            j2[2] <= 1.5,
            f"Z: {um(c2[2])} → {um(a2[2])} (×{j2[2]:.3g}); Ψ3 alone {um(conv[2])} → "
            f"{um(after[2])} (×{jump[2]:.3g})",
            "the learnt amplitude of the periodic terms is fitted along one stroke together "
            "with Ψ3's polynomial; the part of the cogging left to the polynomial does not "
            "extrapolate",
        )
    return res
