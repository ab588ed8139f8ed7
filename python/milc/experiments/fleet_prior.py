"""The fleet's θ as the prior and the health check of the next machine, run through
:func:`milc.sweep` (serially, on local processes or on a Dask cluster).

A first fleet of machines (:func:`milc.wirebonder.population`) learns Ψ3 from θ = 0, on the
task and on the health check's identification move (the task with a long Z stroke); the
robust :class:`milc.FleetPrior` of what they learnt on each is the prior of a second fleet.
It learns the task once from θ = 0 and once with the prior (trials to tolerance), and the
move with the move's prior, as built and with one injected fault each (viscous and Coulomb
friction ×2 on one axis, one mass +10 %, the pivot stiffness −30 %): the check's false
alarms and detections, on the move's θ and, for comparison, on the task's.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import BasisILC, FleetPrior, Theta, run_trials, sweep
from .. import reference as R
from ..wirebonder import Params, WireBonder, paper_task, population
from ._common import AXES, Context, Result, fmt, md_table, pyplot, um
from .fleet import trials_needed, worker_context

#: The injected faults, each a function of the machine's parameters and its index (which
#: axis or mass it hits cycles over the machines).
FAULTS = ("friction ×2", "mass +10 %", "pivot stiffness −30 %")


def fault_site(fault: str, k: int) -> str:
    """Where ``fault`` hits machine ``k``: the axis of the friction, the mass, or the pivot."""
    if fault == FAULTS[0]:
        return AXES[k % 3]
    if fault == FAULTS[1]:
        return f"m{k % 3 + 1}"
    return "pivot"


def with_fault(p: Params, fault: str, k: int) -> Params:
    """Machine ``p`` with ``fault``: friction (viscous and Coulomb) ×2 on axis ``k mod 3``,
    mass ``m1``/``m2``/``m3`` (``k mod 3``) +10 %, or the pivot stiffness polynomial −30 %."""
    d = p.as_dict()
    if fault == FAULTS[0]:
        a = AXES[k % 3]
        return p.replace(**{f"kv{a}": 2 * d[f"kv{a}"], f"fc{a}": 2 * d[f"fc{a}"]})
    if fault == FAULTS[1]:
        m = f"m{k % 3 + 1}"
        return p.replace(**{m: 1.1 * d[m]})
    if fault == FAULTS[2]:
        return p.replace(**{g: 0.7 * d[g] for g in ("k_gamma", "k_gamma2", "k_gamma3")})
    raise ValueError(f"fault: expected one of {FAULTS}, got {fault!r}")


def check_move(ctx: Context, wb: WireBonder) -> R.Reference:
    """The health check's identification move: the task with Z's distance
    ``fleet_prior.check_z_stroke`` times longer over ``fleet_prior.check_z_duration``."""
    c, rc = ctx.cfg["fleet_prior"], ctx.cfg["reference"]
    dist, dur = list(rc["distance"]), list(rc["duration"])
    dist[2] *= c["check_z_stroke"]
    dur[2] = c["check_z_duration"]
    return paper_task(wb, ctx.n, distance=dist, duration=dur, start=rc["start"],
                      profile=rc["profile"])  # fmt: skip


#: The two tasks a machine learns: the production task and the check's identification move.
TASKS = ("task", "move")


def prior_machine(
    cfg: Any, prior: FleetPrior | None, task: str, params: Params, rng: np.random.Generator
) -> dict[str, NDArray[np.float64]]:
    """One machine learning Ψ3 for ``fleet_prior.trials`` trials of ``task`` (one of
    :data:`TASKS`), from θ = 0 (``prior`` None) or with the prior (starting from its mean),
    with the nominal machine's J, weights, basis shift: max |e| per trial and axis, and the
    θ learnt."""
    ctx = worker_context(cfg)
    nominal = ctx.plant()
    if task == TASKS[0]:
        r = ctx.cached("fleet_ref", lambda: ctx.reference(nominal))
    else:
        r = ctx.cached("fleet_check_move", lambda: check_move(ctx, nominal))
    w = cfg["weights"]
    We, Wf, Wdf = ctx.weights(nominal, r, w["we"], w["wf"], w["wdf"])
    c = cfg["fleet_prior"]
    learner = BasisILC(
        ctx.model_J(nominal, False), We, Wf, Wdf, unexcited="raise", prior=prior,
        prior_weight=c["prior_weight"],
    )  # fmt: skip
    wb = WireBonder(params, fidelity="realistic", seed=int(rng.integers(2**31)))
    h = run_trials(wb, learner, ctx.basis_for("psi3", nominal), [r] * c["trials"],
                   progress=False)  # fmt: skip
    assert h.theta is not None
    return {"error": h.max_abs_error, "theta": h.theta[-1]}


def _run(ctx: Context, prior: FleetPrior | None, task: str, machines: list[Params],
         seed: int) -> Any:  # fmt: skip
    sw = sweep(
        functools.partial(prior_machine, ctx.cfg, prior, task),
        machines,
        executor=ctx.executor,
        seed=seed,
        progress=ctx.progress,
    )
    if sw.failures:
        f = sw.failures[0]
        raise RuntimeError(f"fleet prior: {len(sw.failures)} machines failed, first: {f.error}")
    return sw


def best_detection(ncp: float, alpha: float) -> float:
    """The detection rate of the best test of a known shift, at the false-alarm rate
    ``alpha``, for a shift whose squared Mahalanobis length is ``ncp``: Φ(√ncp − Φ⁻¹(1 − α))
    (the one-sided test along the shift; no test on θ alone does better)."""
    from scipy import stats

    return float(stats.norm.cdf(np.sqrt(ncp) - stats.norm.isf(alpha)))


def extra_fleet_prior(ctx: Context) -> Result:
    """The fleet's θ as the prior of the next machine (trials to tolerance) and its health
    check (false alarms on healthy machines, detection of injected faults)."""
    res = Result(
        "extra_fleet_prior",
        "Extra: a fleet's θ as the prior and the health check of the next machine",
    )
    c = ctx.cfg["fleet_prior"]
    m, m_new, k = c["machines"], c["new"], c["trials"]
    alpha = c["false_alarm"]
    everyone = population(m + m_new, seed=ctx.seed, base=ctx.base_params)
    first, new = everyone[:m], everyone[m:]
    names = ctx.basis_study("psi3")["history"].names
    faulty = {f: [with_fault(p, f, i) for i, p in enumerate(new)] for f in FAULTS}
    # 1. the first fleet learns from θ = 0, the task and the move; their robust estimates
    #    are the priors (of learning the task, of the check on the move)
    sw1 = {t: _run(ctx, None, t, first, ctx.seed) for t in TASKS}
    priors = {t: FleetPrior.from_thetas([Theta(v, names) for v in sw1[t]["theta"]],
                                        shrinkage=c["shrinkage"]) for t in TASKS}  # fmt: skip
    prior = priors["task"]
    E1 = sw1["task"]["error"]  # (machines, trials, 3)
    converged = np.median(np.min(E1, axis=1), axis=0)
    tol = c["tolerance"] * converged
    # 2. the new fleet learns the task from θ = 0 and with the prior (same noise seeds);
    #    healthy and faulty copies learn each task with its prior
    sw0 = _run(ctx, None, "task", new, ctx.seed + 1)
    healthy = {t: _run(ctx, priors[t], t, new, ctx.seed + 1) for t in TASKS}
    swp = healthy["task"]
    swf = {t: {f: _run(ctx, priors[t], t, ms, ctx.seed + 2 + j)
               for j, (f, ms) in enumerate(faulty.items())} for t in TASKS}  # fmt: skip
    # trials to tolerance: trial 1 the first, until and including the first within the
    # tolerance on every axis (∞: none of the k is)
    need0 = trials_needed(np.all(sw0["error"] <= tol, axis=2))
    needp = trials_needed(np.all(swp["error"] <= tol, axis=2))

    def checks(t: str, thetas: NDArray[np.float64]) -> list[Any]:
        return [priors[t].check(Theta(v, names), false_alarm=alpha) for v in thetas]

    hc = {t: checks(t, healthy[t]["theta"]) for t in TASKS}
    fc = {t: {f: checks(t, s["theta"]) for f, s in swf[t].items()} for t in TASKS}
    fa = {t: float(np.mean([not r.healthy for r in hc[t]])) for t in TASKS}
    det = {t: {f: float(np.mean([not r.healthy for r in v])) for f, v in fc[t].items()}
           for t in TASKS}  # fmt: skip
    thr = {t: priors[t].thresholds(alpha) for t in TASKS}

    # the fleet's own machines, each checked against the prior of the others: a second
    # false-alarm estimate on machines its prior was not built from
    def left_out(t: str) -> list[Any]:
        x = [Theta(v, names) for v in sw1[t]["theta"]]
        return [FleetPrior.from_thetas(x[:i] + x[i + 1:], shrinkage=c["shrinkage"])
                .check(x[i], false_alarm=alpha) for i in range(m)]  # fmt: skip

    lc = {t: left_out(t) for t in TASKS}
    loo = {t: np.array([r.distance2 for r in lc[t]]) for t in TASKS}
    loo_fa = {t: float(np.mean([not r.healthy for r in lc[t]])) for t in TASKS}
    sites = np.array([[fault_site(f, i) for i in range(m_new)] for f in FAULTS])

    def by_site(t: str, j: int) -> str:
        f = FAULTS[j]
        flags = np.array([not r.healthy for r in fc[t][f]])
        return ", ".join(f"{u} {100 * flags[sites[j] == u].mean():.0f} %"
                         for u in dict.fromkeys(sites[j]))  # fmt: skip

    def ceiling(t: str, j: int) -> str:
        """Per site: the fault's mean shift of θ as a squared Mahalanobis length, and the
        best detection any test on θ could reach at α."""
        f = FAULTS[j]
        shift = np.asarray(swf[t][f]["theta"]) - np.asarray(healthy[t]["theta"])
        out = []
        for u in dict.fromkeys(sites[j]):
            dm = shift[sites[j] == u].mean(axis=0)
            ncp = float(dm @ np.linalg.solve(priors[t].cov, dm))
            out.append(f"{u} {ncp:.3g} ({100 * best_detection(ncp, alpha):.0f} %)")
        return ", ".join(out)

    def med(x: Any) -> float:
        return float(np.median(x))

    def d2s(rs: list[Any]) -> NDArray[np.float64]:
        return np.array([r.distance2 for r in rs])

    rows = [
        [label, f"{med(n):.3g}", f"{np.mean(np.minimum(n, k)):.3g}",
         f"{100 * np.mean(n == 1):.0f} %", f"{100 * np.mean(np.isfinite(n)):.0f} %",
         um(np.median(s["error"][:, 0], axis=0)), um(np.median(s["error"][:, -1], axis=0))]
        for label, n, s in (("from θ = 0", need0, sw0), ("with the prior", needp, swp))
    ]  # fmt: skip
    res.tables.append((
        f"{m_new} new machines, tolerance {c['tolerance']:g} × the first fleet's median "
        f"converged max error = {um(tol)} (x/y/z). Trials to tolerance: the trials a machine "
        f"runs until and including its first within the tolerance on every axis, trial 1 the "
        f"first (∞: none of {k}; the mean counts ∞ as {k})",
        md_table(["start", "median trials to tolerance", "mean", "within at trial 1",
                  f"within in {k}", "median max |e| of trial 1", f"of trial {k}"], rows),
    ))  # fmt: skip
    label = {"task": "the task", "move": "the identification move"}
    hrows = []
    for t in TASKS:
        hrows.append([label[t], "healthy (false alarm)", f"{100 * fa[t]:.1f} %", "–",
                      f"{med(d2s(hc[t])):.3g}", "–"])  # fmt: skip
        hrows += [[label[t], f, f"{100 * det[t][f]:.1f} %", by_site(t, j),
                   f"{med(d2s(fc[t][f])):.3g}", ceiling(t, j)]
                  for j, f in enumerate(FAULTS)]  # fmt: skip
    res.tables.append((
        f"The check at a false-alarm rate of {alpha:g} of the θ each new machine learnt with "
        f"the prior of its task (nθ = {len(names)}; the limit on d²: "
        + ", ".join(f"{label[t]} {thr[t][0]:.3g}" for t in TASKS)
        + f", law {thr['move'][2]}; on each |z|: {thr['move'][1]:.3g}); one fault per machine, "
        f"{m_new} machines each. Ceiling: per site, the fault's mean shift of θ as a squared "
        f"Mahalanobis length δᵀΣ⁻¹δ, and (in brackets) the detection the best test of that "
        f"known shift reaches at {alpha:g}",
        md_table(["θ learnt on", "machines", "flagged", "by site", "median d²",
                  "ceiling: δᵀΣ⁻¹δ (best detection)"], hrows),
    ))  # fmt: skip
    res.notes.append(
        "False alarms on the first fleet's own machines, each against the prior of the "
        f"others (leave-one-out): {label['task']} {100 * loo_fa['task']:.1f} %, "
        f"{label['move']} {100 * loo_fa['move']:.1f} % of {m}."
    )

    # the operating curve: the rate at which healthy machines exceed a limit on d² against
    # the detection of each fault, for the move's θ (solid) and the task's (dashed)
    def roc(t: str, f: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        h, x = d2s(hc[t]), d2s(fc[t][f])
        grid = np.concatenate([[0.0], np.sort(np.concatenate([h, x])), [np.inf]])
        return (np.array([np.mean(h > g) for g in grid]),
                np.array([np.mean(x > g) for g in grid]))  # fmt: skip

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    bins = np.arange(0.5, k + 2.5)
    ax.hist([np.minimum(need0, k + 1), np.minimum(needp, k + 1)], bins=bins,
            label=["from θ = 0", "with the fleet's prior"], color=["C2", "C1"])  # fmt: skip
    ax.set_xlabel(f"trials to tolerance, every axis ({k + 1}: not within in {k})")
    ax.set_ylabel("machines")
    ax.legend(fontsize=8)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_fleet_prior_trials",
                 f"Trials to tolerance ({um(tol)}) of {m_new} new machines, from θ = 0 and "
                 f"with the prior of {m} machines (Ψ3, realistic plants).")  # fmt: skip
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    hm = d2s(hc["move"])
    allf = [d2s(fc["move"][f]) for f in FAULTS]
    lo = max(min(hm.min(), *(v.min() for v in allf)) * 0.8, 1e-2)
    hb = np.geomspace(lo, max(hm.max(), *(v.max() for v in allf)) * 1.2, 40)
    ax.hist([hm, *allf], bins=hb, histtype="step", label=["healthy", *FAULTS],
            color=["k", "C0", "C1", "C3"])  # fmt: skip
    ax.axvline(thr["move"][0], color="k", ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("squared Mahalanobis distance d² to the fleet's prior")
    ax.set_ylabel("machines")
    ax.legend(fontsize=7)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_fleet_prior_check",
                 f"d² of the θ {m_new} healthy new machines learnt on the identification move, "
                 f"and of the same machines with one fault each; dashed: the limit at a "
                 f"false-alarm rate of {alpha:g}.")  # fmt: skip
    fig, ax = plt.subplots(figsize=(5.0, 3.6))
    for j, f in enumerate(FAULTS):
        for t, ls in (("move", "-"), ("task", "--")):
            x, y = roc(t, f)
            ax.step(x, y, where="post", ls=ls, color=f"C{(0, 1, 3)[j]}",
                    label=f"{f} ({label[t]})")  # fmt: skip
    ax.axvline(0.05, color="k", lw=0.6, ls=":")
    ax.axhline(0.9, color="k", lw=0.6, ls=":")
    ax.set_xlabel("false alarms (healthy new machines above the limit)")
    ax.set_ylabel("detection")
    ax.legend(fontsize=6)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_fleet_prior_roc",
                 "Detection against false alarms as the limit on d² moves: θ learnt on the "
                 "identification move (solid) and on the task (dashed).")  # fmt: skip
    ctx.save_data(
        res, "extra_fleet_prior", first_error=E1, first_theta=sw1["task"]["theta"],
        first_move_theta=sw1["move"]["theta"], zero_error=sw0["error"], prior_error=swp["error"],
        prior_theta=swp["theta"], move_theta=healthy["move"]["theta"], tolerance=tol,
        names=np.array(names), prior_mean=prior.mean.values, prior_cov=prior.cov,
        move_mean=priors["move"].mean.values, move_cov=priors["move"].cov,
        trials_zero=need0, trials_prior=needp, healthy_d2=d2s(hc["task"]),
        move_healthy_d2=hm, loo_d2=loo["task"], move_loo_d2=loo["move"],
        **{f"fault{j}_d2": d2s(fc["task"][f]) for j, f in enumerate(FAULTS)},
        **{f"fault{j}_theta": swf["task"][f]["theta"] for j, f in enumerate(FAULTS)},
        **{f"move_fault{j}_d2": d2s(fc["move"][f]) for j, f in enumerate(FAULTS)},
        **{f"move_fault{j}_theta": swf["move"][f]["theta"] for j, f in enumerate(FAULTS)},
        **{f"move_fault{j}_error": swf["move"][f]["error"] for j, f in enumerate(FAULTS)},
        **{f"fault{j}_error": swf["task"][f]["error"] for j, f in enumerate(FAULTS)},
        **{f"{t}_healthy_flagged": [not r.healthy for r in hc[t]] for t in TASKS},
        **{f"{t}_loo_flagged": [not r.healthy for r in lc[t]] for t in TASKS},
        **{f"{t}_fault{j}_flagged": [not r.healthy for r in fc[t][f]]
           for t in TASKS for j, f in enumerate(FAULTS)},
        fault_sites=sites, false_alarm=alpha,
    )  # fmt: skip
    res.verdict(
        "the fleet's prior halves the median trials to tolerance (vs θ = 0)",
        med(needp) <= 0.5 * med(need0),
        f"median {med(needp):.3g} trials with the prior vs {med(need0):.3g} from θ = 0 "
        f"(mean {np.mean(np.minimum(needp, k)):.3g} vs {np.mean(np.minimum(need0, k)):.3g}, "
        f"a machine never within counted as {k}); within at trial 1: "
        f"{100 * np.mean(needp == 1):.0f} % with the prior",
        "the first trial runs the fleet's θ̄, and a new machine differs from it by its own "
        "build (m/K 3 %, friction 15 %): its trial-1 error is above the tolerance on most "
        "machines, so the first trial within is the second at best",
    )  # fmt: skip
    res.verdict(
        f"the check flags at most 5 % of healthy new machines (false-alarm rate {alpha:g})",
        fa["move"] <= 0.05,
        f"{100 * fa['move']:.1f} % of {m_new} new machines flagged (the fleet's own, "
        f"leave-one-out: {100 * loo_fa['move']:.1f} % of {m})",
    )
    res.verdict(
        "the check detects ≥ 90 % of each injected fault at that rate",
        all(v >= 0.9 for v in det["move"].values()),
        ", ".join(f"{f}: {100 * det['move'][f]:.0f} % ({by_site('move', j)})"
                  for j, f in enumerate(FAULTS))
        + "; on the task's θ: " + ", ".join(f"{f} {100 * det['task'][f]:.0f} %" for f in FAULTS),
        "θ = m/K: a mass is learnt with its motor constant, which scatters 3 % between "
        "machines, so +10 % on a mass that is a part of its axis' moving mass moves θ by "
        "about its spread; no test on θ reaches 90 % there (the ceiling column)",
    )  # fmt: skip
    res.verdict(
        "with the prior the converged error is no worse than from θ = 0 (median max error "
        f"of trial {k} within 10 %)",
        np.all(np.median(swp["error"][:, -1], axis=0)
               <= 1.1 * np.median(sw0["error"][:, -1], axis=0)),
        f"trial {k}: {um(np.median(swp['error'][:, -1], axis=0))} with the prior vs "
        f"{um(np.median(sw0['error'][:, -1], axis=0))} from θ = 0",
    )  # fmt: skip
    where = "serially" if ctx.executor is None else f"on {ctx.executor}"
    res.notes.append(
        f"{m} + {m_new} machines drawn by `milc.wirebonder.population` (seed {ctx.seed}); "
        f"the priors: median, 1.4826·MAD, correlation of the scores winsorised at ±2.5 shrunk "
        f"by λ = {c['shrinkage']:g} toward the identity, reweighted; prior_weight = "
        f"{c['prior_weight']:g}; every machine learns with the nominal machine's J, weights "
        f"and basis shift. The identification move: Z's stroke × {c['check_z_stroke']:g} over "
        f"{1e3 * c['check_z_duration']:g} ms. Sweeps through `milc.sweep` ({where}). Median "
        f"converged max error of the first fleet {um(converged)}; spread of the task's prior "
        f"(σ/|θ̄|) {fmt(100 * prior.std.values / np.abs(prior.mean.values), 2)} %."
    )
    return res
