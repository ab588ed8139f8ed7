"""Beyond the paper: the learning laws engineers already use, side by side with basis ILC, on
the realistic wire bonder, the paper's task and its ±5 % setpoint changes (III.7–III.8)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import (
    ConstrainedBasisILC,
    FilterILC,
    GradientILC,
    Limits,
    NormOptimalILC,
    TrialHistory,
    design_inverse,
    design_lowpass,
    design_pd,
    run_trials,
)
from ._common import Context, Result, fmt, md_table, pyplot


def _pd_gains(J: Any, Q: Any, fs: float, lead: int) -> Any:
    """Per axis, the P gain (with the lead) that converges fastest below fs/20 on the model
    while max_ω |Q(1 − γ e^{jω·lead} Ĵ_cc)| < 1 holds on every line up to fs/2."""
    freqs = np.linspace(1.0, fs / 2, 800)
    H = np.diagonal(J.frequency_response(freqs, fs), axis1=1, axis2=2)  # (nf, nu)
    q = np.abs(Q.frequency_response(freqs, fs)[0])
    adv = np.exp(2j * np.pi * freqs * lead / fs)
    low = freqs <= fs / 20
    gains = []
    for c in range(H.shape[1]):
        best, speed = 0.0, np.inf
        for g in np.geomspace(1e-3, 10.0, 60) / np.max(np.abs(H[:, c])):
            t = np.abs(1 - g * adv * H[:, c])
            if np.max(q * t) < 1 and np.median(t[low]) < speed:
                best, speed = float(g), float(np.median(t[low]))
        gains.append(best)
    return np.array(gains)


def _trials_to_converge(worst: Any, m: int) -> int:
    """First trial (1-based) whose worst normalised error is within 20 % of trial m's."""
    target = 1.2 * worst[m - 1]
    return int(np.argmax(worst[:m] <= target)) + 1


def extra_e(ctx: Context) -> Result:
    """(e) PD-type, inverse-model filter ILC, gradient, norm-optimal, basis Ψ3 and constrained
    basis ILC on the same task, before and after the setpoint changes."""
    res = Result("extra_e", "Extra (e): filter, gradient, norm-optimal, basis and constrained ILC")
    refs = ctx.changing_references()
    m = ctx.trials
    wb0 = ctx.plant()
    fs = wb0.fs
    w = ctx.cfg["weights"]
    We, Wf, Wdf = ctx.weights(wb0, refs[0], w["we"], w["wf"], w["wdf"])
    J = ctx.model_J(wb0, True)
    lead = max(1, int(round(ctx.shift(wb0))))
    Q = design_lowpass(fs / 20, fs)
    kp = _pd_gains(J, Q, fs, lead)
    laws: dict[str, Any] = {
        "PD-type": FilterILC(Q, design_pd(kp, 0.0, fs, lead=lead)),
        "inverse model": FilterILC(Q, design_inverse(J, alpha=1e-4)),
        "gradient": GradientILC(J, We=We),
        "norm-optimal": NormOptimalILC(J, We, Wf, Wdf, tol=1e-8, maxiter=2000),
    }
    hist: dict[str, TrialHistory] = {}
    for name, learner in laws.items():
        hist[name] = run_trials(ctx.plant(), learner, None, refs, progress=ctx.progress)
    psi3 = ctx.basis_study("psi3", refs)
    hist["basis Ψ3"] = psi3["history"]
    # a force (≡ current: F = K·I) limit below the peak the unconstrained Ψ3 feedforward needs
    peak = np.max(np.abs(psi3["history"].f), axis=(0, 1))
    limit = 0.85 * peak
    Jb = ctx.model_J(wb0, False)
    cons = ConstrainedBasisILC(Jb, We, Wf, Wdf, limits=Limits(amplitude=limit), unexcited="raise")
    bases = [psi3["basis_for"](r) for r in refs] + [psi3["basis_for"](refs[-1])]

    class NextTask:
        """The constrained law, limiting f on the next trial's basis (the schedule is known)."""

        is_basis_learner = True

        def __init__(self) -> None:
            self.j = 0

        def update(self, theta: Any, e: Any, basis: Any) -> Any:
            self.j += 1
            return cons.update(theta, e, basis, bases[self.j])

    hist["constrained Ψ3"] = run_trials(
        ctx.plant(), NextTask(), psi3["basis_for"], refs, progress=ctx.progress
    )
    e0 = hist["norm-optimal"].max_abs_error[0]
    rows: list[list[Any]] = []
    worst_of: dict[str, Any] = {}
    for name, h in hist.items():
        norm = h.max_abs_error / e0
        worst = np.max(norm, axis=1)
        worst_of[name] = worst
        f_peak = np.max(np.abs(h.f), axis=(0, 1))
        viol = int(np.sum(np.any(np.abs(h.f) > limit * (1 + 1e-9), axis=(1, 2))))
        after = np.max(norm[m:, :2])
        rows.append(
            [
                name,
                fmt(worst[m - 1]),
                _trials_to_converge(worst, m),
                fmt(after),
                fmt(np.max(f_peak / limit)),
                viol,
            ]
        )
        res_key = name.replace(" ", "_").replace("Ψ", "psi").replace("-", "_")
        ctx.save_data(res, f"extra_e_{res_key}", max_abs_error=h.max_abs_error, f_peak=f_peak)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for name, worst in worst_of.items():
        ax.semilogy(np.arange(1, worst.size + 1), worst, "o-", ms=3, label=name)
    ax.axvline(m + 0.5, color="k", lw=0.6, ls="--")
    ax.set_xlabel("trial")
    ax.set_ylabel("worst-axis max error / feedback only")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_extra_e",
        "Worst-axis max error per trial, normalised by feedback only, for each law; the "
        f"setpoint changes ±5 % from trial {m + 1} on (dashed line).",
    )
    res.tables.append(
        (
            "Per law: converged error, speed, extrapolation and the force limit",
            md_table(
                [
                    "law",
                    f"error at trial {m}",
                    "trials to within 20 %",
                    "worst X/Y error after the change",
                    "peak |f| / limit",
                    "trials over the limit",
                ],  # fmt: skip
                rows,
            ),
        )
    )
    w_ = {k: v[m - 1] for k, v in worst_of.items()}
    res.verdict(
        "the model-based laws that solve for the whole trial (norm-optimal, basis Ψ3) reach "
        "below 5 % of the feedback-only error on the repeated task, while PD-type ILC stays "
        "above 50 % within the same trials",
        max(w_["norm-optimal"], w_["basis Ψ3"]) < 0.05 and w_["PD-type"] > 0.5,
        ", ".join(f"{k} {fmt(v)}" for k, v in w_.items()),
    )
    res.verdict(
        "scaled per channel (N and N·m inputs, m outputs), gradient and inverse-model ILC "
        "learn every axis: below 10 % of the feedback-only error on the repeated task",
        max(w_["gradient"], w_["inverse model"]) < 0.1,
        f"gradient {fmt(w_['gradient'])}, inverse model {fmt(w_['inverse model'])}",
    )
    res.notes.append(
        "PD-type: the P gain per axis is the fastest one for which |Q(1 − γ·e^{jω·lead}·Ĵ)| < 1 "
        "holds on every line up to fs/2 (the robust monotonic-convergence condition on the "
        "model); under the stage's PID feedback J0 ≈ 1/C has a phase near +90° at low "
        "frequencies, so only a tiny gain satisfies it and the law learns little. Gradient ILC: "
        "the step β·Wu⁻¹ with Wu derived from J's per-channel gains (the force and torque "
        "inputs differ by decades), β = 1/σ̄(We^½JWu^{-½})²; directions with small σ_i still "
        "converge at the rate σ_i²/σ̄². The inverse-model law (regularised per channel) is "
        "limited by Q (cutoff fs/20). "
        "Constrained Ψ3: the force limit (85 % of the unconstrained Ψ3 peak per axis, a current "
        "limit through F = K·I) is imposed on the next trial's basis."
    )
    res.verdict(
        "model-based norm-optimal ILC beats PD-type ILC on the repeated task",
        w_["norm-optimal"] < w_["PD-type"],
        f"norm-optimal {fmt(w_['norm-optimal'])} vs PD-type {fmt(w_['PD-type'])}",
    )
    after_of = {r[0]: float(r[3]) for r in rows}
    res.verdict(
        "basis ILC extrapolates: after the ±5 % changes its worst X/Y error is the smallest of "
        "the unconstrained laws",
        after_of["basis Ψ3"] <= min(v for k, v in after_of.items() if k != "constrained Ψ3"),
        ", ".join(f"{k} {fmt(v)}" for k, v in after_of.items()),
    )
    over = {r[0]: r[5] for r in rows}
    res.verdict(
        "the constrained basis update respects the force limit in every trial, which the "
        "unconstrained Ψ3 update exceeds",
        over["constrained Ψ3"] == 0 and over["basis Ψ3"] > 0,
        f"trials over the limit: constrained {over['constrained Ψ3']}, unconstrained "
        f"{over['basis Ψ3']} (limit 85 % of the unconstrained peak per axis)",
    )
    return res
