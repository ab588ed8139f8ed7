"""An experiment beyond the paper: the basis chosen from trial data (:func:`milc.select_basis`)
on the realistic virtual wire bonder, against Ψ3, through the ±5 % setpoint changes of
III.7–III.8."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .. import BasisILC, candidate_library, run_trials, select_basis
from ..reference import Reference
from ..wirebonder import Params
from ._common import AXES, Context, Result, fmt, md_table, plot_max_errors, pyplot, um

#: Setpoint scales (x, y, z) of the training and the held-out trials of the selection: other
#: distances than the task and its changes of III.7, so every trial after the change is new
#: to the selected basis as to Ψ3.
TRAIN = ((1.0, 1.0, 1.0), (0.85, 1.15, 0.85))
HELD_OUT = ((1.15, 0.85, 1.15), (0.9, 0.9, 1.1))
#: The terms of Ψ3 (III.12) written over the reference: the masses, viscous friction, the
#: rocker's inertia and the cubic pivot polynomial in pos_z (γ = −z/l).
PSI3_TERMS = ("fx:acc_x", "fx:vel_x", "fy:acc_y", "fy:vel_y", "fz:acc_z", "fz:vel_z", "fz:1",
              "fz:pos_z", "fz:pos_z^2", "fz:pos_z^3")  # fmt: skip


def feedback_only(ctx: Context, scale: Sequence[float], params: Params | None = None
                  ) -> tuple[Reference, NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
    """``(reference, f, e)`` of a trial with f = 0 on a fresh realistic plant (``params``, or
    the configuration's) at the task's setpoint scaled by ``scale``."""
    wb = ctx.plant(params=params)
    ref = ctx.reference(wb, scale)
    zero = np.zeros((ctx.n, 3))
    return ref, zero, wb.run(ref, zero).e


def extra_select(ctx: Context) -> Result:
    """Basis selection from feedback-only trials, then learning with the selected basis
    and with Ψ3 through the setpoint changes of III.7–III.8."""
    res = Result("extra_select", "Extra: a basis selected from trial data vs Ψ3")
    wb = ctx.plant()
    r = ctx.reference(wb)
    refs = [r] * ctx.trials + [ctx.reference(wb, s) for s in ctx.changed_scales()]
    w = ctx.cfg["weights"]
    We, Wf, _ = ctx.weights(wb, r, w["we"], w["wf"])
    J = ctx.model_J(wb)
    lib = candidate_library(
        AXES, ("fx", "fy", "fz"), cross=False, acc_pos=False, shift=ctx.shift(wb)
    )
    train = [feedback_only(ctx, s) for s in TRAIN]
    held = [feedback_only(ctx, s) for s in HELD_OUT]
    t0 = time.perf_counter()
    sel = select_basis(J, lib, train, held, We=We, Wf=Wf)
    cost = time.perf_counter() - t0

    learner = BasisILC(J, We, Wf)
    hs = run_trials(ctx.plant(), learner, sel.spec.evaluate, refs, progress=ctx.progress)
    hp = ctx.basis_study("psi3", refs)["history"]
    m = ctx.trials
    Es, Ep = hs.max_abs_error, hp.max_abs_error
    conv_s, conv_p = Es[m - 1], Ep[m - 1]
    after_s, after_p = np.max(Es[m:], axis=0), np.max(Ep[m:], axis=0)
    jump_s, jump_p = after_s / conv_s, after_p / conv_p

    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.5, 3.4))
    steps = list(sel.steps)
    ax1.semilogy(range(len(steps) + 1), [sel.baseline] + [s.validation_error for s in steps],
                 "o-", ms=3)  # fmt: skip
    kept = sum(s.kept for s in steps)  # the steps that lead to the selected basis
    ax1.axvline(kept + 0.5, color="k", lw=0.6, ls="--")
    ax1.set_xticks(range(len(steps) + 1), ["—"] + [s.name for s in steps], rotation=70,
                   fontsize=6)  # fmt: skip
    ax1.set(ylabel="validation error (weighted)")
    ax1.grid(True, which="both", lw=0.3)
    e0 = Es[0]
    plot_max_errors(ax2, hs, e0, label="selected ")
    plot_max_errors(ax2, hp, e0, style="s:", label="Ψ3 ")
    ax2.axvline(m + 0.5, color="k", lw=0.6, ls="--")
    ax2.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_extra_select",
        f"Left: the forward steps of the selection ({sel.candidates} candidates, trials at "
        f"scales {list(TRAIN)}, held out {list(HELD_OUT)}), validation error after each; "
        f"the first {kept} lead to the selected basis (dashed). Right: normalised max error "
        f"per trial with the "
        f"selected basis (solid) and Ψ3 (dotted); the setpoint changes from trial {m + 1} on.",
    )
    ctx.save_data(res, "extra_select", selected_max=Es, psi3_max=Ep,
                  validation=np.array([s.validation_error for s in steps]),
                  baseline=sel.baseline)  # fmt: skip
    th = dict(zip(sel.theta.names, np.asarray(sel.theta.values).tolist(), strict=True))
    entered = {s.name: s for s in steps if s.kept}  # the step that added each kept column
    rows = [[nm, fmt(th[nm], 4), fmt(entered[nm].validation_error, 4),
             fmt(entered[nm].reduction, 3), fmt(entered[nm].cond, 3),
             len(entered[nm].dependent)] for nm in sel.names]  # fmt: skip
    res.tables.append(("Selected terms, in the order chosen",
                       md_table(["term", "θ", "validation error", "reduction", "cond(A)",
                                 "dependent skipped"], rows)))  # fmt: skip
    res.tables.append(("Max error (µm): converged (trial "
                       f"{m}) and worst after the change",
                       md_table(["basis", "converged x/y/z", "after x/y/z", "jump x/y/z"],
                                [["selected", um(conv_s), um(after_s), fmt(jump_s)],
                                 ["Ψ3", um(conv_p), um(after_p), fmt(jump_p)]])))  # fmt: skip
    found = [t for t in PSI3_TERMS if t in sel.names]
    masses = all(f"f{a}:acc_{a}" in sel.names for a in AXES)
    res.verdict(
        "the selection keeps the three rigid-body masses (Ψ3's inertia columns)",
        masses,
        f"{len(sel.names)} of {sel.candidates} candidates kept: {', '.join(sel.names)}; of "
        f"Ψ3's terms: {', '.join(found) or 'none'}; selection took {cost:.2g} s",
    )
    res.verdict(
        "after the change, the selected basis keeps every axis within 3× of its converged error",
        bool(np.all(jump_s <= 3)),
        f"worst-after / trial {m} = {fmt(jump_s)} (x/y/z); Ψ3: {fmt(jump_p)}",
        "the selected basis fits the repeated task closer than Ψ3 (its converged error is "
        "lower), with terms the held-out setpoints did not rule out",
    )
    res.verdict(
        "after the change, the selected basis's worst error is within 1.5× of Ψ3's on every axis",
        bool(np.all(after_s <= 1.5 * after_p)),
        f"worst after the change: selected {um(after_s)}, Ψ3 {um(after_p)}",
        "the training and held-out setpoints leave terms that the changed setpoints move "
        "differently (a proxy of the pivot polynomial in another axis' position, high "
        "derivatives) undecided; more and more varied trials help",
    )
    res.verdict(
        "the selected basis converges within 2× of Ψ3's max error on every axis",
        bool(np.all(conv_s <= 2 * conv_p)),
        f"trial {m}: selected {um(conv_s)}, Ψ3 {um(conv_p)}",
        "over the two training strokes the pivot polynomial's powers are nearly collinear: "
        "pos_z and pos_z^3 do not both stay (when the second enters, the first adds less "
        "than half of what the second gained, and leaves), and the pivot's viscous friction "
        "never enters; Z converges to what one power leaves of the pivot force",
    )
    return res
