"""Beyond the paper (d): V.2's ill-conditioned task learnt with the unexcited directions kept
(``unexcited="freeze"``) against the paper's law, and what each does at a setpoint change."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from .. import ExcitationWarning, SimulationError, TrialHistory
from .. import reference as R
from .. import wirebonder as W
from ._common import Context, Result, fmt, md_table, plot_max_errors, pyplot, um
from .paper import PRETTY

LAWS = ("raise", "freeze")
BASES = ("psi_m", "psi_l")


def _run(ctx: Context, name: str, refs: list[R.Reference], law: str) -> tuple[TrialHistory, bool]:
    """The basis study, and whether the plant diverged (the history then stops there)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExcitationWarning)
            st = ctx.basis_study(name, refs, input="current", unexcited=law)
        return st["history"], False
    except SimulationError as exc:
        return exc.history, True  # type: ignore[attr-defined]


def _theta_at(h: TrialHistory, j: int) -> dict[str, float]:
    assert h.theta is not None and h.names is not None
    return dict(zip(h.names, h.theta[j], strict=True))


def _physical(ctx: Context, name: str, theta: dict[str, float]) -> tuple[float, float]:
    """The Y mass and Z inertia learnt, in the plant's units (Ψl's through the motor
    constants)."""
    p = ctx.base_params
    if name == "psi_l":
        return theta["(m2+m3)/Ky"] * p.ky, theta["I/(a*Kz)"] * p.a * p.kz
    return theta["m2+m3"], theta["I"]


def extra_d(ctx: Context) -> Result:
    """(d) V.2's r̈y = c·r̈γ task with unexcited directions kept, and a setpoint change."""
    res = Result("extra_d", "Extra (d): V.2's ill-conditioned task with the unexcited "
                 "directions kept (unexcited=\"freeze\")")  # fmt: skip
    c = ctx.cfg["v2"]
    after = ctx.cfg["extra_d"]["trials_after"]
    wb = ctx.plant(input="current")
    free = ctx.reference(wb)
    prop = W.proportional_yz(free.select(0), free.select(1), c["c"], l=wb.params.l,
                             z_initial=wb.equilibrium_z())  # fmt: skip
    m = c["trials"]
    refs = [prop] * m + [free] * after
    # the physical Y mass and Z inertia the plant has (in force units)
    phys = wb.physical_parameters()
    true_y, true_z = phys["my"], phys["inertia"]
    runs: dict[tuple[str, str], tuple[TrialHistory, bool]] = {}
    rows = []
    for law in LAWS:
        for name in BASES:
            h, diverged = _run(ctx, name, refs, law)
            runs[(law, name)] = (h, diverged)
            my, iz = _physical(ctx, name, _theta_at(h, m))
            change = "diverged" if h.trials <= m else um(h.max_abs_error[m])
            last = "diverged" if diverged else um(h.max_abs_error[-1])
            rows.append([f"{PRETTY[name]}, {law}", f"{my / true_y:.3g}", f"{iz / true_z:.3g}",
                         um(h.max_abs_error[m - 1]), change, last])  # fmt: skip
    res.tables.append((
        f"Learnt after {m} trials of r̈y = c·r̈γ (ratios to the plant's physical values), and "
        f"the max error at the last of them, at the change to the task with r̈y ≠ c·r̈γ and "
        f"{after - 1} trials later",
        md_table(["basis, unexcited", "Y mass ×", "Z inertia ×", "converged", "at the change",
                  "last"], rows),
    ))  # fmt: skip
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    e0 = runs[("raise", "psi_m")][0].max_abs_error[0]
    line = {"raise": "--", "freeze": "-"}
    marker = {"psi_m": "o", "psi_l": "s"}
    for (law, name), (h, _) in runs.items():
        plot_max_errors(ax, h, e0, marker[name] + line[law], f"{PRETTY[name]} {law} ", axes=(1, 2))
    ax.axvline(m + 0.5, color="k", lw=0.6, ls="--")
    ax.legend(fontsize=6, ncol=2)
    ax.set_title("V.2's task, then r̈y ≠ c·r̈γ: paper's law (dashed) vs unexcited kept "
                 "(solid); Ψm o, Ψl □", fontsize=8)  # fmt: skip
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_extra_d", "Normalised max errors of Y and Z per trial; the "
                 "dashed line is the change from r̈y = c·r̈γ to a task that excites every "
                 "direction. Runs that diverged stop there.")  # fmt: skip
    ctx.save_data(res, "extra_d", **{
        f"{law}_{name}_max": h.max_abs_error for (law, name), (h, _) in runs.items()
    })  # fmt: skip

    def ratios(law: str) -> np.ndarray[Any, Any]:
        out = []
        for name in BASES:
            h = runs[(law, name)][0]
            my, iz = _physical(ctx, name, _theta_at(h, m))
            out.append([my / true_y, iz / true_z])
        return np.array(out)

    kept, paper = ratios("freeze"), ratios("raise")
    res.verdict(
        "with the unexcited directions kept, the Y mass and Z inertia stay within a factor 3 "
        "of the plant's (Ψm and Ψl)",
        np.all((kept > 1 / 3) & (kept < 3)),
        f"Y mass ×{fmt(kept[:, 0])}, Z inertia ×{fmt(kept[:, 1])} (Ψm/Ψl); with the paper's "
        f"law ×{fmt(paper[:, 0])} and ×{fmt(paper[:, 1])}",
    )
    conv = {k: h.max_abs_error[m - 1] for k, (h, _) in runs.items()}
    same = all(np.all(conv[("freeze", n)] <= 2 * conv[("raise", n)]) for n in BASES)
    res.verdict(
        "on the r̈y = c·r̈γ task itself the errors converge as well (within 2× of the paper's "
        "law on every axis)",
        same,
        "; ".join(f"{PRETTY[n]}: {um(conv[('freeze', n)])} vs {um(conv[('raise', n)])}"
                  for n in BASES),
    )  # fmt: skip

    def at_change(law: str, name: str) -> float:
        h, _ = runs[(law, name)]
        return float(np.max(h.max_abs_error[m])) if h.trials > m else np.inf

    better = all(at_change("freeze", n) < at_change("raise", n) for n in BASES)
    res.verdict(
        "at the setpoint change the max error is lower with the unexcited directions kept "
        "(Ψm and Ψl)",
        better,
        "; ".join(
            f"{PRETTY[n]}: {um(at_change('freeze', n))} vs "
            f"{'diverged' if not np.isfinite(at_change('raise', n)) else um(at_change('raise', n))}"
            for n in BASES
        ),
    )
    recovered = []
    for n in BASES:
        h, diverged = runs[("freeze", n)]
        recovered.append(
            not diverged and bool(np.all(h.max_abs_error[-1] <= 10 * conv[("freeze", n)]))
        )
    res.verdict(
        f"kept, the errors recover within {after - 1} trials of the change (within 10× of the "
        "converged error on every axis)",
        all(recovered),
        "; ".join(f"{PRETTY[n]}: last {um(runs[('freeze', n)][0].max_abs_error[-1])}"
                  for n in BASES),
    )  # fmt: skip
    return res
