"""Sweeps beyond the paper, run through :func:`milc.sweep` (serially, on local processes or
on a Dask cluster: ``milc reproduce --workers K`` / ``--executor dask://ADDRESS``).

* App. D's motor-constant grid (Ky, Kz of Ψm off by up to ±20 %), shared with
  :func:`milc.experiments.paper.d1_2`, at 1 % resolution on the rigid and the realistic plant;
* the fleet study: a population of machines (:func:`milc.wirebonder.population`) under three
  policies — the nominal machine's θ copied, each machine learning from that θ, each learning
  from θ = 0.

The point functions build what they need from the configuration in the worker (a
:class:`Context` per process), so a task carries a few kilobytes, never a lifted operator.
"""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .. import BasisILC, run_trials, sweep
from ..wirebonder import SPREAD, Params, WireBonder, population
from ._common import AXES, Context, Result, fmt, md_table, pyplot, um
from ._config import Config

_CONTEXTS: dict[str, Context] = {}
#: A gap of the realistic App. D grid is in the error's valley when its mean error is at most
#: this factor above the lowest.
VALLEY = 1.05


def worker_context(cfg: Config) -> Context:
    """One :class:`Context` per configuration and process: its cache (J, weights, reference)
    is shared by all the points a worker runs."""
    key = f"{cfg.quick}\n{cfg.to_toml()}"
    if key not in _CONTEXTS:
        ctx = Context(cfg, Path(tempfile.gettempdir()))
        ctx.progress = False
        _CONTEXTS[key] = ctx
    return _CONTEXTS[key]


# -- App. D: the motor-constant grid ----------------------------------------------------------


def d_weights(ctx: Context, fidelity: str) -> tuple[float, float]:
    """(we, wf) of the grid: B.1's on the rigid plant (the paper's simulation), the
    [weights] of the experiments on the realistic one."""
    w = ctx.cfg["b1"] if fidelity == "rigid" else ctx.cfg["weights"]
    return float(w["we"]), float(w["wf"])


def d_point(
    cfg: Config, fidelity: str, point: dict[str, float], rng: np.random.Generator
) -> dict[str, float]:
    """Max |e_y|, |e_z| after ``d1.trials`` trials of Ψm (currents) whose Ky, Kz are off by
    ``point["ky"]``, ``point["kz"]`` (relative), the rest as in App. D."""
    ctx = worker_context(cfg)
    wb = ctx.plant(fidelity, "current")
    r = ctx.cached(("d_ref", fidelity), lambda: ctx.reference(wb))
    we, wf = d_weights(ctx, fidelity)
    We, Wf, Wdf = ctx.weights(wb, r, we, wf)
    p = wb.params
    bp = p.replace(ky=p.ky * (1 + point["ky"]), kz=p.kz * (1 + point["kz"]))
    learner = BasisILC(ctx.model_J(wb, True), We, Wf, Wdf, unexcited="raise")
    h = run_trials(
        wb, learner, ctx.basis_for("psi_m", wb, bp), [r] * cfg["d1"]["trials"], progress=False
    )
    return {"y": float(h.max_abs_error[-1, 1]), "z": float(h.max_abs_error[-1, 2])}


def d_grid(ctx: Context, fidelity: str, points: int) -> tuple[NDArray[np.float64], ...]:
    """(grid, max |e_y|, max |e_z|) over the Ky × Kz grid of ``points`` per axis."""
    grid = np.linspace(-ctx.cfg["d1"]["range"], ctx.cfg["d1"]["range"], points)
    res = sweep(
        functools.partial(d_point, ctx.cfg, fidelity),
        {"ky": grid, "kz": grid},
        executor=ctx.executor,
        seed=ctx.seed,
        progress=ctx.progress,
    )
    if res.failures:
        f = res.failures[0]
        raise RuntimeError(
            f"App. D grid ({fidelity}): {len(res.failures)} points failed, "
            f"first {f.point}: {f.error}"
        )
    return grid, res["y"], res["z"]


def d_figures(
    ctx: Context,
    res: Result,
    grid: NDArray[np.float64],
    ey: NDArray[np.float64],
    ez: NDArray[np.float64],
    fidelity: str,
    suffix: str = "",
) -> None:
    """Figs. D.1 (Y) and D.2 (Z): max error over the grid as images."""
    plt = pyplot()
    c = ctx.cfg["d1"]
    we, wf = d_weights(ctx, fidelity)
    for name, E, fig_no in (("y", ey, "D.1"), ("z", ez, "D.2")):
        fig, ax = plt.subplots(figsize=(4.8, 3.8))
        h = 50 * (grid[1] - grid[0])
        lo, hi = grid[0] * 100 - h, grid[-1] * 100 + h
        im = ax.imshow(
            E * 1e6, origin="lower", extent=[lo, hi, lo, hi], cmap="viridis", aspect="auto"
        )
        ax.set_xlabel("Kz error in the basis [%]")
        ax.set_ylabel("Ky error in the basis [%]")
        fig.colorbar(im, ax=ax, label=f"max |e_{name}| after convergence [µm]")
        fig.tight_layout()
        ctx.save_fig(
            res,
            fig,
            f"fig_{fig_no.replace('.', '')}{suffix}",
            f"Fig. {fig_no}: {name.upper()} max error after {c['trials']} trials "
            f"({fidelity} plant, currents, Ψm with mis-set Ky, Kz, {grid.size} × "
            f"{grid.size} grid; We = {we:g}, Wf = {wf:g} normalised).",
        )


def d_by_gap(
    grid: NDArray[np.float64], ey: NDArray[np.float64], ez: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Signed gaps ΔKy − ΔKz of the grid and the mean of max |e_y| + max |e_z| at each."""
    gap = np.round(grid[:, None] - grid[None, :], 9)
    gaps = np.unique(gap)
    tot = ey + ez
    return gaps, np.array([tot[gap == g].mean() for g in gaps])


def d_verdicts(
    res: Result,
    grid: NDArray[np.float64],
    ey: NDArray[np.float64],
    ez: NDArray[np.float64],
    acc_peak: NDArray[np.float64],
) -> None:
    """The three claims of App. D on a grid of the rigid plant."""
    diag = np.diag(ey) + np.diag(ez)
    nominal = diag[grid.size // 2]
    tot = ey + ez
    gap = np.abs(grid[:, None] - grid[None, :])
    res.verdict(
        "equal percentages leave the error unchanged (diagonal ≤ 1.5× nominal + 1 nm)",
        np.all(diag <= 1.5 * nominal + 1e-9),
        f"max |e_y|+|e_z| on the diagonal {um(diag.max())} vs nominal {um(nominal)}",
    )
    gaps = np.unique(np.round(gap, 9))
    means = np.array([tot[np.isclose(gap, g)].mean() for g in gaps])
    shown = gaps if gaps.size <= 9 else gaps[:: max(1, gaps.size // 8)]
    res.verdict(
        "the error grows with the difference of the percentages (mean error increases "
        "with |ΔKy − ΔKz|)",
        np.all(np.diff(means) > 0),
        "mean |e_y|+|e_z| by gap "
        + ", ".join(
            f"{100 * g:.0f} %: {means[np.searchsorted(gaps, g)] * 1e6:.3g} µm" for g in shown
        ),
    )
    emax = max(ey.max(), ez.max())
    res.verdict(
        "the max errors stay small (≤ 0.15 µm over the whole grid, as in the paper)",
        emax <= 0.15e-6,
        f"max over the grid {um(emax)} (Y {um(ey.max())}, Z {um(ez.max())})",
        f"the error of a mismatch scales with the task's accelerations (peaks "
        f"{fmt(acc_peak)} m/s² here, x/y/z); the paper does not give its task, and "
        f"on our plant a {100 * gaps[-1]:.0f} % gap costs {um(means[-1])}",
    )


def extra_d_grid(ctx: Context) -> Result:
    """App. D at 1 % resolution (±20 %, 41 × 41) on the rigid and the realistic plant."""
    res = Result(
        "extra_d_grid",
        "Extra: App. D's motor-constant grid at 1 % on the rigid and the realistic plant",
    )
    points = ctx.cfg["d_grid"]["points"]
    out: dict[str, tuple[NDArray[np.float64], ...]] = {}
    for fid in ("rigid", "realistic"):
        grid, ey, ez = d_grid(ctx, fid, points)
        out[fid] = (grid, ey, ez)
        d_figures(ctx, res, grid, ey, ez, fid, f"_{fid}")
    grid = out["rigid"][0]
    ctx.save_data(
        res,
        "extra_d_grid",
        grid=grid,
        **{f"{f}_max_error_{a}": out[f][k] for f in out for k, a in ((1, "y"), (2, "z"))},
    )
    wb = ctx.plant("rigid", "current")
    d_verdicts(
        res, grid, out["rigid"][1], out["rigid"][2], np.max(np.abs(ctx.reference(wb).acc), axis=0)
    )
    # the realistic plant's own motor constants differ from the nominal ones: the valley of
    # the error follows the plant's Ky/Kz ratio, not equal percentages
    p = ctx.plant().params
    mis = (p.ky_mismatch, p.kz_mismatch) if p.motor_mismatch_on else (0.0, 0.0)
    ratio = (1 + mis[0]) / (1 + mis[1])
    gaps, means = d_by_gap(grid, out["realistic"][1], out["realistic"][2])
    rgaps, rmeans = d_by_gap(grid, out["rigid"][1], out["rigid"][2])
    best = gaps[int(np.argmin(means))]
    # basis ratio (1 + dy)/(1 + dz) equal to the plant's: dy − dz ≈ (ratio − 1)(1 + dz)
    expect = ratio - 1
    step = grid[1] - grid[0]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    ax.semilogy(100 * rgaps, rmeans * 1e6, "o-", ms=3, label="rigid")
    ax.semilogy(100 * gaps, means * 1e6, "s-", ms=3, label="realistic")
    ax.axvline(100 * expect, color="k", lw=0.6, ls="--")
    ax.set_xlabel("ΔKy − ΔKz in the basis [%]")
    ax.set_ylabel("mean max |e_y| + max |e_z| [µm]")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_d_gap",
        f"Mean of max |e_y| + max |e_z| over the grid's "
        f"diagonals, by the gap ΔKy − ΔKz; dashed: the realistic plant's own gap "
        f"({100 * expect:+.2g} %: its Ky, Kz are off by {100 * mis[0]:+.3g} %, "
        f"{100 * mis[1]:+.3g} % from the nominal ones).",
    )
    valley = gaps[means <= VALLEY * means.min()]
    diag = np.diag(out["realistic"][1] + out["realistic"][2])
    res.verdict(
        "on the realistic plant the basis with the plant's own Ky/Kz ratio lies in the valley "
        f"of the error (the gaps whose mean error is within {100 * (VALLEY - 1):.0f} % of the "
        "lowest)",
        valley.min() - step / 2 <= expect <= valley.max() + step / 2,
        f"valley {100 * valley.min():+.3g} % … {100 * valley.max():+.3g} %, plant's gap "
        f"{100 * expect:+.3g} %, lowest at {100 * best:+.3g} % ({um(means.min())}; gap 0: "
        f"{um(means[np.argmin(np.abs(gaps))])}); equal percentages change the error by "
        f"{100 * (diag.max() / diag.min() - 1):.2g} % at most. The valley is wide: near the "
        "plant's ratio the error floor of what Ψm does not model (friction, modes, delay) "
        "dominates",
    )
    lo = np.argmin(np.abs(gaps - expect))
    ends = (means[0] / means[lo], means[-1] / means[lo])
    res.verdict(
        "on the realistic plant too the error grows away from that ratio (both ends of the "
        "gap range ≥ 1.5× the error at the plant's gap)",
        min(ends) >= 1.5,
        f"ends / plant's gap: ×{fmt(ends)}",
    )
    where = "serially" if ctx.executor is None else f"on {ctx.executor}"
    res.notes.append(f"Grids of {points} × {points} points run through `milc.sweep` ({where}).")
    return res


# -- the fleet study ------------------------------------------------------------------------


def fleet_machine(
    cfg: Config, theta_nominal: tuple[float, ...], params: Params, rng: np.random.Generator
) -> dict[str, NDArray[np.float64]]:
    """One machine of the fleet: max |e| per trial and axis (``fleet.trials``, 3) learning
    Ψ3 from the nominal θ (trial 1 applies it unchanged) and from θ = 0 (trial 1 is feedback
    only), with the nominal machine's J, weights, basis shift and task."""
    ctx = worker_context(cfg)
    nominal = ctx.plant()
    r = ctx.cached("fleet_ref", lambda: ctx.reference(nominal))
    w = cfg["weights"]
    We, Wf, Wdf = ctx.weights(nominal, r, w["we"], w["wf"], w["wdf"])
    J = ctx.model_J(nominal, False)
    bf = ctx.basis_for("psi3", nominal)
    seed = int(rng.integers(2**31))  # the machine's measurement noise
    out = {}
    for name, theta0 in (("from_nominal", np.asarray(theta_nominal)), ("from_zero", None)):
        wb = WireBonder(params, fidelity="realistic", seed=seed)
        learner = BasisILC(J, We, Wf, Wdf, unexcited="raise")
        h = run_trials(wb, learner, bf, [r] * cfg["fleet"]["trials"], theta0=theta0, progress=False)
        out[name] = h.max_abs_error
    return out


def _rank_correlation(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Spearman's rank correlation of each column of ``x`` with ``y`` (NaN for a constant
    column)."""
    ry = np.argsort(np.argsort(y)).astype(float)
    out = np.full(x.shape[1], np.nan)
    for j in range(x.shape[1]):
        if np.ptp(x[:, j]) > 0:
            rx = np.argsort(np.argsort(x[:, j])).astype(float)
            out[j] = np.corrcoef(rx, ry)[0, 1]
    return out


def trials_needed(within: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Trials to tolerance per machine: the trials it runs until and including its first
    within the tolerance (``within``: machines × trials), trial 1 the first; ``inf`` if none
    is."""
    first: NDArray[np.float64] = np.argmax(within, axis=1).astype(float) + 1
    first[~within.any(axis=1)] = np.inf
    return first


def extra_fleet(ctx: Context) -> Result:
    """The fleet: does the nominal machine's θ carry over, and how many trials does each
    machine need?"""
    res = Result(
        "extra_fleet", "Extra: the fleet — nominal θ copied, learning from it, learning from θ = 0"
    )
    c = ctx.cfg["fleet"]
    k = c["trials"]
    st = ctx.basis_study("psi3")
    h0 = st["history"]
    theta_nom = tuple(float(v) for v in h0.theta[-1])
    e_nom = np.mean(h0.max_abs_error[-3:], axis=0)
    tol = c["tolerance"] * e_nom
    machines = population(c["machines"], seed=ctx.seed, base=ctx.base_params)
    sw = sweep(
        functools.partial(fleet_machine, ctx.cfg, theta_nom),
        machines,
        executor=ctx.executor,
        seed=ctx.seed,
        progress=ctx.progress,
    )
    ok = sw.ok
    En, Ez = sw["from_nominal"][ok], sw["from_zero"][ok]  # (machines, trials, 3)
    fb, copy = Ez[:, 0], En[:, 0]
    win_n = np.all(En <= tol, axis=2)
    win_z = np.all(Ez <= tol, axis=2)
    need = {
        "copied": np.where(win_n[:, 0], 1.0, np.inf),
        "from nominal θ": trials_needed(win_n),
        "from θ = 0": trials_needed(win_z),
    }
    final = {"copied": copy, "from nominal θ": En[:, -1], "from θ = 0": Ez[:, -1]}
    frac = {p: float(np.mean(np.all(e <= tol, axis=1))) for p, e in final.items()}
    m = int(ok.sum())

    def med(x: NDArray[np.float64]) -> str:
        f = x[np.isfinite(x)]
        return f"{np.median(x):.3g}" if f.size > x.size / 2 else f"> {k}"

    rows = [
        [
            p,
            f"{100 * frac[p]:.1f} %",
            um(np.median(final[p], axis=0)),
            um(np.quantile(final[p], 0.9, axis=0)),
            med(need[p]),
            f"{100 * np.mean(np.isfinite(need[p])):.1f} %",
        ]
        for p in final
    ]
    res.tables.append(
        (
            f"{m} machines, tolerance {c['tolerance']:g} × the nominal machine's converged max "
            f"error = {um(tol)} (x/y/z); errors after trial 1 (copied) or trial {k}",
            md_table(
                [
                    "policy",
                    "within tolerance",
                    "median max |e| (x/y/z)",
                    "90 % quantile",
                    "median trials needed",
                    f"reach it within {k} trials",
                ],
                rows,
            ),
        )
    )
    plt = pyplot()
    fig, axs = plt.subplots(1, 3, figsize=(10, 3.3), sharey=True)
    curves = [
        ("feedback only", fb, "0.6", ":"),
        ("θ copied", copy, "C0", "-"),
        ("from nominal θ, trial 2", En[:, min(1, k - 1)], "C1", "--"),
        (f"from nominal θ, trial {k}", En[:, -1], "C1", "-"),
        (f"from θ = 0, trial {k}", Ez[:, -1], "C2", "-"),
    ]
    q = (np.arange(m) + 1) / m
    for a, ax in enumerate(axs):
        for label, E, col, ls in curves:
            ax.semilogx(np.sort(E[:, a]) * 1e6, q, ls, color=col, label=label)
        ax.axvline(tol[a] * 1e6, color="k", lw=0.6, ls="--")
        ax.set_xlabel(f"max |e_{AXES[a]}| [µm]")
        ax.grid(True, which="both", lw=0.3)
    axs[0].set_ylabel("fraction of the fleet")
    axs[0].legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_fleet_cdf",
        f"Distribution (CDF) of the max error per axis "
        f"over {m} machines with Ψ3 (realistic plants; masses, motor constants, modes, "
        f"friction, pivot stiffness and delay spread as in milc.wirebonder.SPREAD); "
        f"dashed: the tolerance {um(tol)}.",
    )
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    t = np.arange(1, k + 1)
    ax.plot(t, win_n.mean(axis=0), "o-", color="C1", label="from nominal θ")
    ax.plot(t, win_z.mean(axis=0), "s-", color="C2", label="from θ = 0")
    ax.axhline(frac["copied"], color="C0", ls="--", label="θ copied (no learning)")
    ax.set_xlabel("trial")
    ax.set_ylabel("fraction within tolerance")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_fleet_trials",
        f"Fraction of the {m} machines within the tolerance ({um(tol)}) per trial and policy.",
    )
    ctx.save_data(
        res,
        "extra_fleet",
        from_nominal=sw["from_nominal"],
        from_zero=sw["from_zero"],
        ok=ok,
        tolerance=tol,
        theta_nominal=theta_nom,
        names=np.array(h0.names),
        params=np.array([[p.as_dict()[n] for n in SPREAD] for p in machines]),
        param_names=np.array(list(SPREAD)),
    )
    ratio = np.median(copy / fb, axis=0)
    res.verdict(
        "θ learnt on the nominal machine carries over: copied to the fleet it removes "
        "most of the error (median max error ≤ 10 % of feedback-only on every axis)",
        np.all(ratio <= 0.1),
        f"median copied / feedback-only {fmt(ratio)} (x/y/z)",
    )
    res.verdict(
        "copying alone is not enough: learning from the nominal θ brings more "
        f"machines within the tolerance after {k} trials",
        frac["from nominal θ"] > frac["copied"],
        f"within tolerance: copied {100 * frac['copied']:.1f} %, from nominal θ "
        f"{100 * frac['from nominal θ']:.1f} %",
    )
    pars = np.array(
        [[p.as_dict()[n] for n in SPREAD] for p, good in zip(machines, ok, strict=True) if good]
    )
    worst = int(np.argmax(np.max(En[:, -1] / tol, axis=0)))  # the axis that misses most
    rho = _rank_correlation(pars, En[:, -1, worst])
    top = int(np.nanargmax(np.abs(rho)))
    res.verdict(
        f"learning from the nominal θ, ≥ 95 % of the fleet is within the tolerance "
        f"after {k} trials",
        frac["from nominal θ"] >= 0.95,
        f"{100 * frac['from nominal θ']:.1f} % ({m} machines); per axis "
        f"{fmt(100 * np.mean(En[:, -1] <= tol, axis=0))} %",
        f"the converged {AXES[worst].upper()} error of a machine is set by what Ψ3 "
        f"does not model, and that varies across the fleet: its rank correlation "
        f"with `{list(SPREAD)[top]}` is {rho[top]:+.2f} (the strongest of the spread "
        "parameters); a tolerance relative to the nominal machine is too tight for "
        "those machines",
    )
    nn, nz = need["from nominal θ"], need["from θ = 0"]
    res.verdict(
        "starting from the nominal θ needs fewer trials than from θ = 0 (mean over "
        "the fleet, a machine that never reaches the tolerance counted as "
        f"{k + 1} trials)",
        np.mean(np.minimum(nn, k + 1)) < np.mean(np.minimum(nz, k + 1)),
        f"mean trials needed {np.mean(np.minimum(nn, k + 1)):.3g} from nominal θ vs "
        f"{np.mean(np.minimum(nz, k + 1)):.3g} from θ = 0",
    )
    res.verdict(
        "every machine of the fleet runs (no diverging or failed simulation)",
        not sw.failures,
        f"{len(sw.failures)} of {len(machines)} failed"
        + (f", first: {sw.failures[0].error}" if sw.failures else ""),
    )
    res.notes.append(
        f"{len(machines)} machines drawn by `milc.wirebonder.population` (seed "
        f"{ctx.seed}) around the configured plant, each with its own measurement "
        "noise; all use the nominal machine's J (block-diagonal J0), weights and "
        "basis shift, as a machine builder would ship them."
    )
    return res
