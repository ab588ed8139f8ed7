"""The fleet's θ as the prior and the health check of the next machine, run through
:func:`milc.sweep` (serially, on local processes or on a Dask cluster).

A first fleet of machines (:func:`milc.wirebonder.population`) learns Ψ3 from θ = 0; the
robust :class:`milc.FleetPrior` of what they learnt is the prior of a second fleet, which
learns once from θ = 0 and once with the prior (``BasisILC(..., prior=prior)``, starting
from θ̄). The prior's check then judges the second fleet's learnt θ as built and with one
injected fault each: viscous and Coulomb friction ×2 on one axis, one mass +10 %, the pivot
stiffness −30 %.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import BasisILC, FleetPrior, Theta, run_trials, sweep
from ..wirebonder import Params, WireBonder, population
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


def prior_machine(
    cfg: Any, prior: FleetPrior | None, params: Params, rng: np.random.Generator
) -> dict[str, NDArray[np.float64]]:
    """One machine learning Ψ3 for ``fleet_prior.trials`` trials, from θ = 0 (``prior`` None)
    or with the prior (starting from its mean), with the nominal machine's J, weights, basis
    shift and task: max |e| per trial and axis, and the θ learnt."""
    ctx = worker_context(cfg)
    nominal = ctx.plant()
    r = ctx.cached("fleet_ref", lambda: ctx.reference(nominal))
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


def _run(ctx: Context, prior: FleetPrior | None, machines: list[Params], seed: int) -> Any:
    sw = sweep(
        functools.partial(prior_machine, ctx.cfg, prior),
        machines,
        executor=ctx.executor,
        seed=seed,
        progress=ctx.progress,
    )
    if sw.failures:
        f = sw.failures[0]
        raise RuntimeError(f"fleet prior: {len(sw.failures)} machines failed, first: {f.error}")
    return sw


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
    # 1. the first fleet learns from θ = 0; its robust estimate is the prior
    sw1 = _run(ctx, None, first, ctx.seed)
    prior = FleetPrior.from_thetas([Theta(t, names) for t in sw1["theta"]],
                                   shrinkage=c["shrinkage"])  # fmt: skip
    E1 = sw1["error"]  # (machines, trials, 3)
    converged = np.median(np.min(E1, axis=1), axis=0)
    tol = c["tolerance"] * converged
    # 2. the new fleet from θ = 0 and with the prior; the faulty copies with the prior
    sw0 = _run(ctx, None, new, ctx.seed + 1)
    swp = _run(ctx, prior, new, ctx.seed + 1)  # same noise seeds as from θ = 0
    faulty = {f: [with_fault(p, f, i) for i, p in enumerate(new)] for f in FAULTS}
    swf = {f: _run(ctx, prior, ms, ctx.seed + 2 + j) for j, (f, ms) in enumerate(faulty.items())}
    # commissioning trials: those run before the first one within the tolerance on every
    # axis (0: the first trial is; ∞: none of the k is)
    first0 = trials_needed(np.all(sw0["error"] <= tol, axis=2))
    firstp = trials_needed(np.all(swp["error"] <= tol, axis=2))
    need0, needp = first0 - 1, firstp - 1

    def d2(thetas: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.array([prior.check(Theta(t, names), false_alarm=alpha).distance2
                         for t in thetas])  # fmt: skip

    def flagged(thetas: NDArray[np.float64]) -> NDArray[np.bool_]:
        return np.array([not prior.check(Theta(t, names), false_alarm=alpha).healthy
                         for t in thetas])  # fmt: skip

    healthy_d2, healthy_flag = d2(swp["theta"]), flagged(swp["theta"])
    fault_d2 = {f: d2(s["theta"]) for f, s in swf.items()}
    fault_flag = {f: flagged(s["theta"]) for f, s in swf.items()}
    fa = float(healthy_flag.mean())
    thr = prior.check(prior.mean, false_alarm=alpha).threshold
    det = {f: float(v.mean()) for f, v in fault_flag.items()}
    # which parameters the check names for each fault (the most frequent first)
    named: dict[str, str] = {}
    for f, s in swf.items():
        counts: dict[str, int] = {}
        for t in s["theta"]:
            for n in prior.check(Theta(t, names), false_alarm=alpha).outliers[:1]:
                counts[n] = counts.get(n, 0) + 1
        top = sorted(counts.items(), key=lambda kv: -kv[1])[:3]
        named[f] = ", ".join(f"{n} ({v})" for n, v in top) or "–"

    def med(x: NDArray[np.float64]) -> float:
        return float(np.median(x))

    rows = [
        [label, f"{med(n):.3g}", f"{np.mean(np.minimum(n, k)):.3g}", f"{med(f):.3g}",
         f"{100 * np.mean(np.isfinite(n)):.0f} %", um(np.median(s["error"][:, 0], axis=0)),
         um(np.median(s["error"][:, -1], axis=0))]
        for label, n, f, s in (("from θ = 0", need0, first0, sw0),
                               ("with the prior", needp, firstp, swp))
    ]  # fmt: skip
    res.tables.append((
        f"{m_new} new machines, tolerance {c['tolerance']:g} × the first fleet's median "
        f"converged max error = {um(tol)} (x/y/z). Trials to tolerance: the trials a machine "
        f"runs before its first one within the tolerance on every axis (∞: none of {k}; the "
        f"mean counts ∞ as {k}); first within: that trial's number",
        md_table(["start", "median trials to tolerance", "mean", "median first within",
                  f"within in {k}", "median max |e| of trial 1", f"of trial {k}"], rows),
    ))  # fmt: skip

    def by_site(f: str) -> str:
        sites = np.array([fault_site(f, i) for i in range(m_new)])
        return ", ".join(f"{u} {100 * fault_flag[f][sites == u].mean():.0f} %"
                         for u in dict.fromkeys(sites))  # fmt: skip

    hrows = [["healthy (false alarm)", f"{100 * fa:.1f} %", "–", f"{med(healthy_d2):.3g}", "–"]]
    hrows += [[f, f"{100 * det[f]:.1f} %", by_site(f), f"{med(fault_d2[f]):.3g}", named[f]]
              for f in FAULTS]  # fmt: skip
    res.tables.append((
        f"The check of the θ each new machine learnt with the prior against the prior "
        f"(false-alarm rate {alpha:g}: χ² threshold {thr:.3g} "
        f"on d², nθ = {len(names)}); one fault per machine, {m_new} machines each",
        md_table(["machines", "flagged", "by site", "median d²", "parameter named first (count)"],
                 hrows),  # fmt: skip
    ))  # fmt: skip
    # the operating curve: the rate a healthy machine exceeds a threshold vs the detection
    allf = np.concatenate([fault_d2[f] for f in FAULTS])
    grid = np.sort(np.concatenate([healthy_d2, allf]))
    roc_fa = np.array([np.mean(healthy_d2 > g) for g in grid])
    roc_det = np.array([np.mean(allf > g) for g in grid])
    ok5 = roc_fa <= 0.05
    best5 = float(roc_det[ok5].max()) if ok5.any() else 0.0

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    top = k
    bins = np.arange(-0.5, top + 1.5)
    ax.hist([np.minimum(need0, top), np.minimum(needp, top)], bins=bins,
            label=["from θ = 0", "with the fleet's prior"], color=["C2", "C1"])  # fmt: skip
    ax.set_xlabel(f"trials before every axis is within tolerance ({top}: not within {k})")
    ax.set_ylabel("machines")
    ax.legend(fontsize=8)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_fleet_prior_trials",
                 f"Trials to tolerance ({um(tol)}) of {m_new} new machines, from θ = 0 and "
                 f"with the prior of {m} machines (Ψ3, realistic plants).")  # fmt: skip
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    lo = max(min(healthy_d2.min(), allf.min()) * 0.8, 1e-2)
    hb = np.geomspace(lo, max(healthy_d2.max(), allf.max()) * 1.2, 40)
    ax.hist([healthy_d2, *[fault_d2[f] for f in FAULTS]], bins=hb, histtype="step",
            label=["healthy", *FAULTS], color=["k", "C0", "C1", "C3"])  # fmt: skip
    ax.axvline(thr, color="k", ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("squared Mahalanobis distance d² to the fleet's prior")
    ax.set_ylabel("machines")
    ax.legend(fontsize=7)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_fleet_prior_check",
                 f"d² of the learnt θ of {m_new} healthy new machines and of the same machines "
                 f"with one fault each; dashed: the χ² threshold at a false-alarm rate of "
                 f"{alpha:g}.")  # fmt: skip
    ctx.save_data(
        res, "extra_fleet_prior", first_error=E1, first_theta=sw1["theta"],
        zero_error=sw0["error"], prior_error=swp["error"], prior_theta=swp["theta"],
        tolerance=tol, names=np.array(names), prior_mean=prior.mean.values, prior_cov=prior.cov,
        trials_zero=need0, trials_prior=needp, healthy_d2=healthy_d2,
        **{f"fault{j}_d2": fault_d2[f] for j, f in enumerate(FAULTS)},
        **{f"fault{j}_theta": swf[f]["theta"] for j, f in enumerate(FAULTS)},
    )  # fmt: skip
    res.verdict(
        "the fleet's prior halves the median trials to tolerance (vs θ = 0)",
        med(needp) <= 0.5 * med(need0),
        f"median {med(needp):.3g} trials with the prior vs {med(need0):.3g} from θ = 0 "
        f"(mean {np.mean(np.minimum(needp, k)):.3g} vs {np.mean(np.minimum(need0, k)):.3g}, "
        f"a machine never within counted as {k}); first trial within: median "
        f"{med(firstp):.3g} vs {med(first0):.3g}",
    )  # fmt: skip
    res.verdict(
        f"the check flags at most 5 % of healthy new machines (false-alarm rate {alpha:g})",
        fa <= 0.05,
        f"{100 * fa:.1f} % of {m_new} flagged",
        "the covariance is estimated from few machines: the χ² threshold assumes it known",
    )
    res.verdict(
        "the check detects ≥ 90 % of each injected fault at that rate",
        all(v >= 0.9 for v in det.values()),
        ", ".join(f"{f}: {100 * v:.0f} % ({by_site(f)})" for f, v in det.items())
        + f"; at any threshold with ≤ 5 % false alarms on these machines at most "
        f"{100 * best5:.0f} % of all faults",
        "a fault is found only where it moves θ by several times the fleet's spread of the "
        "learnt θ: θ = m/K mixes a mass with its motor constant (3 % spread), so +10 % on a "
        "mass that is a small part of its axis' moving mass stays within the spread; Z's "
        "friction and the pivot polynomial are nearly dependent on this task's short stroke, "
        "and their learnt values scatter along that direction (σ/|θ̄| near 100 %) by more "
        "than the fault moves them",
    )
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
        f"the prior: median, 1.4826·MAD, correlation of the scores winsorised at ±2.5 shrunk "
        f"by λ = {c['shrinkage']:g} toward the identity; prior_weight = {c['prior_weight']:g}; "
        f"every machine learns with the nominal machine's J, weights and basis shift, the "
        f"faulty ones with the prior. Sweeps through `milc.sweep` ({where}). Median "
        f"converged max error of the first fleet {um(converged)}; spread of the prior "
        f"(σ/|θ̄|) {fmt(100 * prior.std.values / np.abs(prior.mean.values), 2)} %."
    )
    return res
