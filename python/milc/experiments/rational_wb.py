"""Beyond the paper: Ψ3 extended with a rational part for the wire bonder's flexible modes.

Each axis of the realistic plant has one flexible mode between actuator and sensor
(``mode_x``, ``mode_y``, ``mode_z``, damping ``mode_zeta``, participation ``mode_rho``):
the sensor reads q + η with η̈ + 2ζωη̇ + ω²η = ρq̈, so per axis::

    y/q = ((1+ρ)s² + 2ζωs + ω²) / (s² + 2ζωs + ω²)

and the exact inverse is the rigid one times N/A, N = 1 + (2ζ/ω)s + s²/ω²,
A = 1 + (2ζ/ω)s + ((1+ρ)/ω²)s²: poles at the anti-resonance ω/√(1+ρ) (G has zeros there).
Below the modes N/A = 1 − (ρ/ω²)s² + O(s³): on a slow task the rational part is a snap term.

The variants: Ψ3; Ψ3 on the plant without modes (what any model of the modes could reach);
Ψ4 (Ψ3 + snap, the polynomial counterpart); Ψ3 filtered by the model's N/A (fixed poles, θ as
Ψ3's); Ψ4 + jerk over a learnt A (:class:`milc.RationalBasisILC`, IV), all of A or only its
damping with the frequencies held at the model's (``Denominator(fixed=...)``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .. import (
    Basis,
    BasisILC,
    Denominator,
    ExcitationError,
    RationalBasisILC,
    TrialHistory,
    run_trials,
)
from .. import reference as R
from ..wirebonder import Params, basis_spec
from ._common import AXES, Context, Result, fmt, md_table, pyplot

#: Rows of the wire bonder's bases and the plant parameter of each row's mode.
ROWS = ("fx", "fy", "fz")
MODES = ("mode_x", "mode_y", "mode_z")
#: The effects switched off on the "quiet" plants (what dominates Ψ3's residual otherwise).
QUIET = {
    "friction_coulomb_on": False,
    "ripple_on": False,
    "motor_mismatch_on": False,
    "quantization_on": False,
    "noise_on": False,
}
#: Conditions: key → (title, plant overrides, normalised Wf or None for [weights].wf).
CONDITIONS: dict[str, tuple[str, dict[str, bool], float | None]] = {
    "realistic": ("realistic plant", {}, None),
    "quiet": ("no Coulomb friction, ripple, motor-constant errors, quantisation, noise", QUIET,
              None),
    "own": ("as quiet, no cross-axis modal coupling, Wf = 1e-8", {**QUIET,
            "cross_coupling_on": False}, 1e-8),
}  # fmt: skip
#: Variants: key → label ("no_modes" is Ψ3 on the condition's plant without modes).
VARIANTS = {
    "psi3": "Ψ3",
    "no_modes": "Ψ3, plant without modes",
    "snap": "Ψ3 + snap (Ψ4)",
    "modal": "Ψ3 · N/A of the model (fixed poles)",
    "learnt": "Ψ3 + jerk + snap over a learnt A (IV)",
    "damping": "as learnt, A's frequencies held at the model's",
}
#: Energy share of the reference's acceleration that defines the task's band.
BAND_SHARE = 0.999


def modal_coefficients(p: Params) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """θ of N and of A per row, [2ζ/ω, 1/ω²] and [2ζ/ω, (1+ρ)/ω²] (row-major, 6 each)."""
    num, den = [], []
    for mode in MODES:
        w = 2 * np.pi * float(getattr(p, mode))
        num += [2 * p.mode_zeta / w, 1 / w**2]
        den += [2 * p.mode_zeta / w, (1 + p.mode_rho) / w**2]
    return np.asarray(num), np.asarray(den)


def mode_denominator(fs: float, frequencies: Params | None = None) -> Denominator:
    """A = 1 + a1·d/dt + a2·d²/dt² on each row ``fx, fy, fz``: θ_a = [a1_fx, a2_fx, …]; with
    ``frequencies`` a2 = (1+ρ)/ω² is held at that model's and θ_a = [a1_fx, a1_fy, a1_fz]
    (the damping)."""
    if frequencies is None:
        return Denominator(
            {f"a{k}_{r}": {r: o} for r in ROWS for k, o in ((1, "vel"), (2, "acc"))}, ROWS, fs
        )
    a2 = modal_coefficients(frequencies)[1][1::2]
    fixed = {r: {"acc": float(v)} for r, v in zip(ROWS, a2, strict=True)}
    return Denominator({f"a1_{r}": {r: "vel"} for r in ROWS}, ROWS, fs, fixed=fixed)


def modal_filter(p: Params, fs: float) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """x (n, 3, …) ↦ A⁻¹N x per row, N and A of the model's modes (central differences,
    A⁻¹ causal: the model's anti-resonances are stable)."""
    den = mode_denominator(fs)
    th_n, th_a = modal_coefficients(p)
    return lambda x: den.apply_inverse(th_a, den.apply(th_n, x))


def _band(ref: R.Reference, fs: float) -> NDArray[np.float64]:
    """Per axis the frequency (Hz) below which BAND_SHARE of r̈'s energy lies."""
    spec = np.abs(np.fft.rfft(ref.acc - ref.acc.mean(axis=0), axis=0)) ** 2
    freqs = np.fft.rfftfreq(ref.n, 1 / fs)
    cum = np.cumsum(spec, axis=0) / np.sum(spec, axis=0)
    return np.asarray([freqs[np.searchsorted(cum[:, c], BAND_SHARE)] for c in range(3)])


def _runs(
    ctx: Context, p: Params, wf: float | None, refs: Sequence[R.Reference]
) -> tuple[dict[str, TrialHistory], str]:
    """The variants on the plant with parameters ``p`` and normalised Wf ``wf``, and what
    stopped a learnt denominator ("" if nothing): θ0 = 0, but A starts at the model's."""
    out = {k: ctx.basis_study(b, refs, params=q, wf=wf)["history"] for k, b, q in (
        ("psi3", "psi3", p), ("no_modes", "psi3", p.replace(flexible_on=False)),
        ("snap", "psi4", p))}  # fmt: skip
    wb = ctx.plant(params=p)
    w = ctx.cfg["weights"]
    W = ctx.weights(wb, refs[0], w["we"], w["wf"] if wf is None else wf, w["wdf"])
    J = ctx.model_J(wb)
    psi3 = ctx.basis_for("psi3", wb)
    filt = modal_filter(p, wb.fs)

    def modal(ref: R.Reference) -> Basis:
        b = psi3(ref)
        return Basis(filt(np.asarray(b.columns)), b.names)

    out["modal"] = run_trials(wb, BasisILC(J, *W), modal, refs, progress=ctx.progress)
    spec = basis_spec("psi4", p, ctx.shift(wb))
    jerk = tuple((f"jerk_{a}", ((r, f"jerk_{a}"),)) for a, r in zip(AXES, ROWS, strict=True))
    spec = dataclasses.replace(spec, columns=spec.columns + jerk)
    nb = len(spec.columns)
    a0 = modal_coefficients(p)[1]
    stops = []
    for key, den, theta_a in (("learnt", mode_denominator(wb.fs), a0),
                              ("damping", mode_denominator(wb.fs, p), a0[::2])):  # fmt: skip
        learner = RationalBasisILC(J, den, *W, method="iv")
        try:
            out[key] = run_trials(ctx.plant(params=p), learner, spec.evaluate, refs,
                                  theta0=np.concatenate([np.zeros(nb), theta_a]),
                                  progress=ctx.progress)  # fmt: skip
        except ExcitationError as exc:
            h = exc.history  # type: ignore[attr-defined]
            stops.append(f"{VARIANTS[key]}: update {h.trials} singular "
                         f"({str(exc).split(' in the columns')[0]})")  # fmt: skip
            pad = np.full((len(refs) - h.trials, 3), np.nan)
            out[key] = dataclasses.replace(h, max_abs_error=np.concatenate([h.max_abs_error, pad]))
    return out, "; ".join(stops)


def _modal_ratio(p: Params, freqs: NDArray[np.float64]) -> NDArray[np.complex128]:
    """N/A of each axis' mode at ``freqs`` (Hz, one per axis), continuous time."""
    fm = np.asarray([float(getattr(p, k)) for k in MODES])
    s, w, z = 2j * np.pi * freqs, 2 * np.pi * fm, p.mode_zeta
    return np.asarray(
        (1 + 2 * z / w * s + s**2 / w**2) / (1 + 2 * z / w * s + (1 + p.mode_rho) * s**2 / w**2)
    )


def extra_rational_wb(ctx: Context) -> Result:
    """Ψ3 vs Ψ3 with a rational part for the flexible modes on the realistic wire bonder,
    repeated task and the paper's ±5 % changes; then with what hides the modes switched off."""
    res = Result("extra_rational_wb", "Extra: a rational part for the wire bonder's flexible "
                 "modes")  # fmt: skip
    wb0 = ctx.plant()
    r = ctx.reference(wb0)
    refs = [r] * ctx.trials + [ctx.reference(wb0, s) for s in ctx.changed_scales()]
    m = ctx.trials
    runs, stops = {}, {}
    for k, (_, over, wf) in CONDITIONS.items():
        runs[k], stops[k] = _runs(ctx, ctx.params(**over), wf, refs)
    conv = {k: {v: h.max_abs_error[m - 1] for v, h in rs.items()} for k, rs in runs.items()}
    after = {k: {v: np.max(h.max_abs_error[m:], axis=0) for v, h in rs.items()}
             for k, rs in runs.items()}  # fmt: skip

    p = ctx.base_params
    band = _band(r, wb0.fs)
    fm = np.asarray([float(getattr(p, k)) for k in MODES])
    far = fm / np.sqrt(1 + p.mode_rho)
    dev = np.abs(_modal_ratio(p, band) - 1)
    res.tables.append(("The modes against the task's band (model: sensor = q + η, "
                       "η̈ + 2ζωη̇ + ω²η = ρq̈; G⁻¹ = rigid inverse · N/A)", md_table(
        ["axis", "mode (Hz)", "anti-resonance: pole of G⁻¹ (Hz)",
         f"{100 * BAND_SHARE:g} % of r̈'s energy below (Hz)", "|N/A − 1| there"],
        [[a, f"{fm[c]:.4g}", f"{far[c]:.4g}", f"{band[c]:.4g}", f"{dev[c]:.2e}"]
         for c, a in enumerate(AXES)])))  # fmt: skip

    def nm(x: float) -> str:
        return "singular" if np.isnan(x) else f"{x * 1e9:.4g}"

    for k, (title, _, _) in CONDITIONS.items():
        rows = [[VARIANTS[v], *(nm(x) for x in conv[k][v]), *(nm(x) for x in after[k][v])]
                for v in VARIANTS]  # fmt: skip
        res.tables.append((f"Max error (nm), {title}: trial {m} (converged) and the worst after "
                           "the ±5 % changes", md_table(
            ["variant", *(f"{a}, trial {m}" for a in AXES), *(f"{a}, changed" for a in AXES)],
            rows)))  # fmt: skip
        if stops[k]:
            res.notes.append(f"{title}: {stops[k]}.")

    plt = pyplot()
    fig, axs = plt.subplots(1, len(CONDITIONS), figsize=(11.0, 3.6))
    x = np.arange(3)
    wd = 0.8 / len(VARIANTS)
    for ax, (k, _cond) in zip(axs, CONDITIONS.items(), strict=True):
        for j, v in enumerate(VARIANTS):
            ax.bar(x + j * wd, conv[k][v] * 1e9, wd, label=VARIANTS[v], color=f"C{j}")
            ax.plot(x + j * wd, after[k][v] * 1e9, "k_", ms=7)
        ax.set_yscale("log")
        ax.set_xticks(x + 0.4 - wd / 2, AXES)
        ax.set_title(k, fontsize=9)
        ax.grid(True, axis="y", which="both", lw=0.3)
    axs[0].set_ylabel(f"max |e| (nm): trial {m}, — changed")
    axs[-1].legend(fontsize=6)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_extra_rational_wb", f"Converged max error (trial {m}, bars) and "
                 "the worst after the paper's ±5 % setpoint changes (black ticks) per axis and "
                 "variant (a missing bar: the update was singular). " + "; ".join(
                     f"{k}: {t}" for k, (t, _, _) in CONDITIONS.items()) + ".")  # fmt: skip
    ctx.save_data(res, "extra_rational_wb", band=band, mode=fm, antiresonance=far,
                  **{f"{k}_{v}_max": h.max_abs_error for k, rs in runs.items()
                     for v, h in rs.items()})  # fmt: skip

    def gain(k: str, v: str, of: str = "psi3") -> tuple[NDArray[np.float64], ...]:
        return tuple(np.asarray(d[k][v] / d[k][of]) for d in (conv, after))

    share = {k: 1 - conv[k]["no_modes"] / conv[k]["psi3"] for k in CONDITIONS}
    g, ga = gain("realistic", "modal")
    res.verdict(
        "on the realistic bonder, the rational part (the model's N/A) lowers Ψ3's converged "
        "max error (≥ 20 % on some axis, none worse by > 10 %) and keeps that after the "
        "±5 % changes",
        g.min() <= 0.8 and g.max() <= 1.1 and ga.max() <= 1.1,
        f"N/A / Ψ3: trial {m} ×{fmt(g)}, changed ×{fmt(ga)} (x/y/z)",
        f"the modes' share of Ψ3's converged error (Ψ3 on the plant without modes) is "
        f"{fmt(100 * share['realistic'], 2)} % (x/y/z): Coulomb friction, ripple and the "
        "motor-constant errors dominate it; the anti-resonances "
        f"({fmt(far, 3)} Hz) lie far above the task's band ({fmt(band, 3)} Hz, "
        f"|N/A − 1| ≤ {dev.max():.1e} there)",
    )
    g, ga = gain("quiet", "modal")
    own = 1 - conv["own"]["no_modes"] / conv["own"]["psi3"]
    res.verdict(
        "without friction, ripple, motor-constant errors, quantisation and noise, the model's "
        "N/A lowers Ψ3's converged max error (≥ 20 % on some axis, none worse by > 10 %)",
        g.min() <= 0.8 and g.max() <= 1.1,
        f"N/A / Ψ3: trial {m} ×{fmt(g)}, changed ×{fmt(ga)}; the modes' share of Ψ3's error "
        f"{fmt(100 * share['quiet'], 2)} % (x/y/z)",
        "each axis' mode is also driven by the other axes' accelerations (mode_cross), a part "
        "no per-axis rational part holds; without that coupling and with Wf = 1e-8 the own "
        f"modes' share is {fmt(100 * own, 2)} % "
        f"({fmt((conv['own']['psi3'] - conv['own']['no_modes']) * 1e9)} nm), against the "
        f"{fmt(conv['quiet']['no_modes'] * 1e9)} nm Ψ3 leaves with the paper's Wf on the quiet "
        "plant without modes",
    )  # fmt: skip
    g, ga = gain("own", "modal", "no_modes")
    res.verdict(
        "with the own modes alone beyond Ψ3, the model's N/A brings Ψ3 to the plant without "
        "modes (within 1.5× on every axis, repeated and changed setpoints)",
        g.max() <= 1.5 and ga.max() <= 1.5,
        f"N/A / plant without modes: trial {m} ×{fmt(g)}, changed ×{fmt(ga)}; Ψ3 alone "
        f"×{fmt(conv['own']['psi3'] / conv['own']['no_modes'])} (x/y/z)",
    )
    g, ga = gain("own", "snap", "modal")
    res.verdict(
        "there its polynomial counterpart, Ψ3 + snap (Ψ4), does as well (within 1.5× of N/A on "
        "every axis): below the modes N/A = 1 − (ρ/ω²)s² + O(s³)",
        g.max() <= 1.5 and ga.max() <= 1.5,
        f"Ψ4 / N/A: trial {m} ×{fmt(g)}, changed ×{fmt(ga)} (x/y/z)",
    )
    gl = conv["own"]["learnt"] / conv["own"]["modal"]
    gd = conv["own"]["damping"] / conv["own"]["modal"]
    th, thd = runs["own"]["learnt"].theta, runs["own"]["damping"].theta
    assert th is not None and thd is not None
    a2 = th[-1][-5::2]  # the a2 of each row: the learnt poles' frequency 1/(2π√a2)
    poles = np.where(a2 > 0, 1 / (2 * np.pi * np.sqrt(np.abs(a2))), np.nan)
    a2_model = modal_coefficients(p)[1][1::2]
    zeta = thd[-1][-3:] / (2 * np.sqrt(a2_model))  # A = 1 + 2ζ_p s/ω_p + s²/ω_p²

    def tried(v: str, g: NDArray[np.float64]) -> str:
        return f"{VARIANTS[v]} / N/A ×{fmt(g)}"

    res.verdict(
        "a learnt denominator (IV, started at the model's: all of A, or only its damping with "
        "the frequencies held) matches the model's N/A there (within 1.5× on every axis)",
        bool(np.all(gl <= 1.5) or np.all(gd <= 1.5)),
        f"trial {m}: {tried('learnt', gl)}; {tried('damping', gd)}"
        + (f" ({stops['own']})" if stops["own"] else "")
        + "; on the realistic plant learnt A / Ψ3 "
        f"×{fmt(conv['realistic']['learnt'] / conv['realistic']['psi3'])} at trial {m}, "
        f"×{fmt(after['realistic']['learnt'] / after['realistic']['psi3'])} after the "
        "changes (x/y/z)",
        "the task's band ends hundreds of Hz below the anti-resonances, where the data see "
        "only the low-order expansion of N/A, so A trades against the numerator's jerk and "
        f"snap columns: the learnt poles are at {fmt(poles)} Hz (x/y/z; nan: real roots), "
        f"the model's at {fmt(far)} Hz; with the frequencies held the learnt damping is "
        f"ζ = {fmt(zeta)}, the model's {p.mode_zeta / np.sqrt(1 + p.mode_rho):.3g}",
    )  # fmt: skip
    return res
