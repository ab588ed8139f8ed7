"""The fleet's θ as the prior and the health check of the next machine, run through
:func:`milc.sweep` (serially, on local processes or on a Dask cluster).

A first fleet of machines (:func:`milc.wirebonder.population`) learns Ψ3 from θ = 0, on the
task and on the health check's identification move (the task with a long Z stroke); the
robust :class:`milc.FleetPrior` of what they learnt on each, as learnt (θ = m/K) and per unit
of force (each θ times the motor-constant factor of its axis measured at commissioning), is
the prior of a second fleet, rescaled to each machine (:meth:`milc.FleetPrior.scaled`). It
learns the task from θ = 0 and with each prior, under the paper's weighting and a cautious
one (trials to tolerance), and the move with the move's priors, as built and with one
injected fault each (viscous and Coulomb friction ×2 on one axis, one mass +10 %, the pivot
stiffness −30 %): the check's false alarms and detections, on the move's θ and, for
comparison, on the task's. What any check on θ could find at best bounds each detection
twice: on the learnt θ against the fleet's prior, and on the builds' exact θ (what a perfect
identification would learn, on any move) against the spread of many builds.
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
#: The two weightings of the same law (Ψ3, the paper's We and Wf): the paper's WΔf, with
#: which the law converges in about one update, and ``fleet_prior.cautious_wdf``, a WΔf that
#: slows learning (as the paper's robust weightings do).
LAWS = ("paper", "cautious")
#: The units of the θ a prior is built from and a machine is checked in: as learnt (θ = m/K,
#: the plant's motor constants in it), or per unit of force (θ times the motor-constant
#: factors measured at commissioning).
UNITS = ("learnt", "commissioned")


def prior_machine(
    cfg: Any,
    prior: FleetPrior | None,
    task: str,
    point: Params | tuple[Params, NDArray[np.float64]],
    rng: np.random.Generator,
    law: str = LAWS[0],
) -> dict[str, NDArray[np.float64]]:
    """One machine learning Ψ3 on ``task`` (one of :data:`TASKS`) with the weighting ``law``
    (one of :data:`LAWS`; ``fleet_prior.trials`` or ``fleet_prior.cautious_trials`` trials),
    from θ = 0 (``prior`` None) or with the prior (starting from its mean), with the nominal
    machine's J, weights, basis shift: max |e| per trial and axis, and the θ learnt.

    ``point`` is the machine's parameters, or them and the factors ``s`` per θ component
    that turn its θ into the prior's units: it then learns with ``prior.scaled(1 / s)``."""
    params, factor = point if isinstance(point, tuple) else (point, None)
    if prior is not None and factor is not None:
        prior = prior.scaled(1 / factor)
    ctx = worker_context(cfg)
    nominal = ctx.plant()
    if task == TASKS[0]:
        r = ctx.cached("fleet_ref", lambda: ctx.reference(nominal))
    else:
        r = ctx.cached("fleet_check_move", lambda: check_move(ctx, nominal))
    w, c = cfg["weights"], cfg["fleet_prior"]
    wdf, trials = (w["wdf"], c["trials"]) if law == LAWS[0] else (c["cautious_wdf"],
                                                                  c["cautious_trials"])  # fmt: skip
    We, Wf, Wdf = ctx.weights(nominal, r, w["we"], w["wf"], wdf)
    learner = BasisILC(
        ctx.model_J(nominal, False), We, Wf, Wdf, unexcited="raise", prior=prior,
        prior_weight=c["prior_weight"],
    )  # fmt: skip
    wb = WireBonder(params, fidelity="realistic", seed=int(rng.integers(2**31)))
    h = run_trials(wb, learner, ctx.basis_for("psi3", nominal), [r] * trials, progress=False)
    assert h.theta is not None
    return {"error": h.max_abs_error, "theta": h.theta[-1]}


def _run(ctx: Context, prior: FleetPrior | None, task: str, points: list[Any], seed: int,
         law: str = LAWS[0]) -> Any:  # fmt: skip
    sw = sweep(
        functools.partial(prior_machine, ctx.cfg, prior, task, law=law),
        points,
        executor=ctx.executor,
        seed=seed,
        progress=ctx.progress,
    )
    if sw.failures:
        f = sw.failures[0]
        raise RuntimeError(f"fleet prior: {len(sw.failures)} machines failed, first: {f.error}")
    return sw


def motor_factors(machines: list[Params], error: float, rng: np.random.Generator
                  ) -> NDArray[np.float64]:  # fmt: skip
    """The motor-constant factors K/K_nominal of each machine's X, Y, Z axes as measured at
    commissioning (a known-force test at end of line): the plant's ``1 + k*_mismatch`` times
    ``1 + error·z``, z standard normal, one per machine and axis."""
    true = np.array([[1 + p.kx_mismatch, 1 + p.ky_mismatch, 1 + p.kz_mismatch]
                     if p.motor_mismatch_on else [1.0, 1.0, 1.0] for p in machines])  # fmt: skip
    out: NDArray[np.float64] = true * (1 + error * rng.standard_normal(true.shape))
    return out


def force_axes(ctx: Context, wb: WireBonder, r: R.Reference) -> NDArray[np.intp]:
    """Per Ψ3 column, the axis whose force it feeds: the input row through which the
    column's force reaches the weighted error most, ``argmax_r ‖We^½·J·(Ψ_k on row r)‖``
    on ``wb`` (a column on one row: that row; the coupling terms m3·b32y, m3·b32z feed both
    Y and Z)."""
    w = ctx.cfg["weights"]
    We = np.asarray(ctx.weights(wb, r, w["we"], w["wf"], w["wdf"]).We)
    J = ctx.model_J(wb, False)
    cols = np.asarray(ctx.basis_for("psi3", wb)(r).columns)  # (N, nu, nθ)
    energy = np.zeros((cols.shape[2], cols.shape[1]))
    for k in range(cols.shape[2]):
        for row in range(cols.shape[1]):
            u = np.zeros(cols.shape[:2])
            u[:, row] = cols[:, row, k]
            energy[k, row] = float(np.sum(We * J.apply(u) ** 2))
    axes: NDArray[np.intp] = np.argmax(energy, axis=1)
    return axes


def best_detection(ncp: float, alpha: float) -> float:
    """The detection rate of the best test of a known shift, at the false-alarm rate
    ``alpha``, for a shift whose squared Mahalanobis length is ``ncp``: Φ(√ncp − Φ⁻¹(1 − α))
    (the one-sided test along the shift; no test on θ alone does better)."""
    from scipy import stats

    return float(stats.norm.cdf(np.sqrt(ncp) - stats.norm.isf(alpha)))


def shift_length(builds: NDArray[np.float64], shift: NDArray[np.float64]) -> float:
    """The squared Mahalanobis length δᵀΣ⁺δ of a shift ``shift`` (nθ,) of θ against the
    spread Σ of ``builds`` (machines, nθ): on the standardised parameters, through the
    pseudo-inverse of their correlation (exactly dependent parameters, e.g. one physical
    quantity in two columns, leave it singular). ∞ where the shift moves a parameter the
    builds do not spread, or leaves the directions they spread in."""
    x = np.asarray(builds, dtype=float)
    d = np.asarray(shift, dtype=float)
    sd = x.std(axis=0, ddof=1)
    fixed = sd <= 1e-12 * np.abs(x).max(axis=0)
    if np.any(np.abs(d[fixed]) > 1e-12 * np.abs(x[:, fixed]).max(axis=0, initial=0.0)):
        return float("inf")
    if np.all(fixed):
        return 0.0
    u = d[~fixed] / sd[~fixed]
    corr = np.atleast_2d(np.corrcoef(x[:, ~fixed], rowvar=False))
    w, v = np.linalg.eigh(corr)
    keep = w > 1e-10 * w.max()
    c = v[:, keep].T @ u
    if np.linalg.norm(v[:, ~keep].T @ u) > 1e-6 * np.linalg.norm(u):
        return float("inf")
    return float(np.sum(c**2 / w[keep]))


def build_ceilings(base: Params, n: int, seed: int, alpha: float, basis: str = "psi3"
                   ) -> dict[str, dict[str, tuple[float, float]]]:  # fmt: skip
    """Per fault of :data:`FAULTS` and site: the fault's mean shift of the builds' own θ
    (the plant's parameters in ``basis``, :meth:`WireBonder.true_theta`: what a perfect
    identification would learn) as a squared Mahalanobis length against the spread of ``n``
    builds of the population (:func:`shift_length`), and the best detection of that known
    shift at ``alpha`` (:func:`best_detection`): the most any check on θ could reach,
    whatever move θ is learnt on."""
    builds = population(n, seed=seed, base=base)
    exact = np.array([WireBonder(p, fidelity="realistic").true_theta(basis) for p in builds])
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for f in FAULTS:
        shifts: dict[str, list[NDArray[np.float64]]] = {}
        for k, p in enumerate(builds):
            moved = WireBonder(with_fault(p, f, k), fidelity="realistic").true_theta(basis)
            shifts.setdefault(fault_site(f, k), []).append(moved - exact[k])
        out[f] = {}
        for s, v in shifts.items():
            ncp = shift_length(exact, np.mean(v, axis=0))
            out[f][s] = (ncp, best_detection(ncp, alpha))
    return out


def at_least(k: int, n: int, p: float) -> float:
    """P(X ≥ k) for X binomial(n, p): how likely a check whose false-alarm rate is p flags
    k or more of n healthy machines."""
    from scipy import stats

    return float(stats.binom.sf(k - 1, n, p))


def extra_fleet_prior(ctx: Context) -> Result:
    """The fleet's θ as the prior of the next machine (trials to tolerance, under the paper's
    weighting and a cautious one) and its health check (false alarms on healthy machines,
    detection of injected faults), with θ as learnt and per unit of force (the motor
    constants measured at commissioning)."""
    res = Result(
        "extra_fleet_prior",
        "Extra: a fleet's θ as the prior and the health check of the next machine",
    )
    c = ctx.cfg["fleet_prior"]
    m, m_new, m_fa = c["machines"], c["new"], c["false_alarm_machines"]
    alpha = c["false_alarm"]
    kmax = {LAWS[0]: c["trials"], LAWS[1]: c["cautious_trials"]}
    # the first fleet, the new machines, and more healthy new machines that only estimate the
    # check's false-alarm rate (on 40 alone a rate of 5 % and one of 7.5 % look alike)
    everyone = population(m + m_new + m_fa, seed=ctx.seed, base=ctx.base_params)
    first, new, more = everyone[:m], everyone[m : m + m_new], everyone[m + m_new :]
    n_healthy = m_new + m_fa
    names = ctx.basis_study("psi3")["history"].names
    faulty = {f: [with_fault(p, f, i) for i, p in enumerate(new)] for f in FAULTS}
    # the motor constants measured at commissioning (their own seed: the end-of-line test's
    # errors), and per task the axis whose force each θ component feeds
    gain = motor_factors(everyone, c["commissioning_error"], np.random.default_rng(ctx.seed + 100))
    nominal = ctx.plant()
    refs = {"task": ctx.reference(nominal), "move": check_move(ctx, nominal)}
    axis = {t: force_axes(ctx, nominal, refs[t]) for t in TASKS}
    # per task and units, the factors that turn each machine's θ into the prior's units
    keys = [(t, u) for t in TASKS for u in UNITS]
    scale = {(t, u): np.ones((len(everyone), len(names))) if u == UNITS[0]
             else gain[:, axis[t]] for t, u in keys}  # fmt: skip
    # 1. the first fleet learns from θ = 0, the task and the move; the robust estimates of
    #    their θ, as learnt and per unit of force, are the priors
    sw1 = {t: _run(ctx, None, t, first, ctx.seed) for t in TASKS}

    def fleet_thetas(t: str, u: str) -> list[Theta]:
        return [Theta(v, names) for v in np.asarray(sw1[t]["theta"]) * scale[t, u][:m]]

    priors = {(t, u): FleetPrior.from_thetas(fleet_thetas(t, u), shrinkage=c["shrinkage"])
              for t, u in keys}  # fmt: skip
    E1 = sw1["task"]["error"]  # (machines, trials, 3)
    converged = np.median(np.min(E1, axis=1), axis=0)
    tol = c["tolerance"] * converged

    # 2. the new fleet learns the task from θ = 0 and with each prior (rescaled to the
    #    machine), under both weightings (same noise seeds); healthy and faulty copies learn
    #    each task with its priors under the paper's
    def points(t: str, u: str, ms: list[Params], start: int = m) -> list[Any]:
        return list(zip(ms, scale[t, u][start : start + len(ms)], strict=True))

    zero = {law: _run(ctx, None, "task", new, ctx.seed + 1, law) for law in LAWS}
    healthy = {(t, u): _run(ctx, priors[t, u], t, points(t, u, new), ctx.seed + 1)
               for t, u in keys}  # fmt: skip
    cautious = {u: _run(ctx, priors["task", u], "task", points("task", u, new), ctx.seed + 1,
                        LAWS[1]) for u in UNITS}  # fmt: skip
    extra = {(t, u): _run(ctx, priors[t, u], t, points(t, u, more, m + m_new), ctx.seed + 9)
             for t, u in keys if more}  # fmt: skip
    swf = {(t, u): {f: _run(ctx, priors[t, u], t, points(t, u, ms), ctx.seed + 2 + j)
                    for j, (f, ms) in enumerate(faulty.items())}
           for t, u in keys}  # fmt: skip
    # trials to tolerance: trial 1 the first, until and including the first within the
    # tolerance on every axis (∞: none of the k is); per weighting, from θ = 0 and with each
    # prior
    starts = ("zero", *UNITS)
    runs = {(LAWS[0], "zero"): zero[LAWS[0]], (LAWS[1], "zero"): zero[LAWS[1]],
            **{(LAWS[0], u): healthy["task", u] for u in UNITS},
            **{(LAWS[1], u): cautious[u] for u in UNITS}}  # fmt: skip
    need = {key: trials_needed(np.all(s["error"] <= tol, axis=2)) for key, s in runs.items()}

    def checks(t: str, u: str, thetas: Any) -> list[Any]:
        """The checks of machines m, m + 1, … (the new ones, then the more)."""
        x = np.asarray(thetas)
        x = x * scale[t, u][m : m + len(x)]
        return [priors[t, u].check(Theta(v, names), false_alarm=alpha) for v in x]

    def healthy_thetas(key: tuple[str, str]) -> Any:
        rows = [np.asarray(healthy[key]["theta"])]
        if key in extra:
            rows.append(np.asarray(extra[key]["theta"]))
        return np.concatenate(rows)

    hc = {key: checks(*key, healthy_thetas(key)) for key in keys}
    fc = {key: {f: checks(*key, s["theta"]) for f, s in swf[key].items()} for key in keys}
    fa = {key: float(np.mean([not r.healthy for r in hc[key]])) for key in keys}
    det = {key: {f: float(np.mean([not r.healthy for r in v])) for f, v in fc[key].items()}
           for key in keys}  # fmt: skip
    thr = {key: priors[key].thresholds(alpha) for key in keys}

    # the fleet's own machines, each checked against the prior of the others: a second
    # false-alarm estimate on machines its prior was not built from
    def left_out(t: str, u: str) -> list[Any]:
        x = fleet_thetas(t, u)
        return [FleetPrior.from_thetas(x[:i] + x[i + 1:], shrinkage=c["shrinkage"])
                .check(x[i], false_alarm=alpha) for i in range(m)]  # fmt: skip

    lc = {key: left_out(*key) for key in keys}
    loo = {key: np.array([r.distance2 for r in lc[key]]) for key in keys}
    loo_fa = {key: float(np.mean([not r.healthy for r in lc[key]])) for key in keys}
    sites = np.array([[fault_site(f, i) for i in range(m_new)] for f in FAULTS])

    # what a perfect identification would show: each fault's shift of the builds' own θ
    # against the spread of many builds (the population's, per unit of force)
    exact = build_ceilings(ctx.base_params, c["ceiling_builds"], ctx.seed + 300, alpha)

    @functools.cache  # the table, the verdicts and their reasons ask for the same ones
    def ceilings(key: tuple[str, str], j: int) -> dict[str, tuple[float, float, float]]:
        """Per site: the fault's mean shift of θ (in the prior's units) as a squared
        Mahalanobis length, the best detection any test on θ could reach at α, and the
        check's detection."""
        shift = (np.asarray(swf[key][FAULTS[j]]["theta"])
                 - np.asarray(healthy[key]["theta"])) * scale[key][m : m + m_new]  # fmt: skip
        flags = np.array([not r.healthy for r in fc[key][FAULTS[j]]])
        out = {}
        for s in dict.fromkeys(sites[j]):
            dm = shift[sites[j] == s].mean(axis=0)
            ncp = float(dm @ np.linalg.solve(priors[key].cov, dm))
            out[s] = (ncp, best_detection(ncp, alpha), float(flags[sites[j] == s].mean()))
        return out

    def by_site(key: tuple[str, str], j: int) -> str:
        return ", ".join(f"{s} {100 * d:.0f} %" for s, (_, _, d) in ceilings(key, j).items())

    def ceiling(key: tuple[str, str], j: int) -> str:
        return ", ".join(f"{s} {ncp:.3g} ({100 * best:.0f} %)"
                         for s, (ncp, best, _) in ceilings(key, j).items())  # fmt: skip

    def exact_ceiling(key: tuple[str, str], j: int) -> str:
        if key[1] != UNITS[1]:
            return "–"
        return ", ".join(f"{s} {ncp:.3g} ({100 * best:.0f} %)"
                         for s, (ncp, best) in exact[FAULTS[j]].items())  # fmt: skip

    def med(x: Any) -> float:
        return float(np.median(x))

    def mean_k(key: tuple[str, str]) -> float:
        return float(np.mean(np.minimum(need[key], kmax[key[0]])))

    def within1(key: tuple[str, str]) -> float:
        return 100 * float(np.mean(need[key] == 1))

    def d2s(rs: list[Any]) -> NDArray[np.float64]:
        return np.array([r.distance2 for r in rs])

    law_label = {LAWS[0]: f"the paper's (WΔf = {ctx.cfg['weights']['wdf']:g})",
                 LAWS[1]: f"cautious (WΔf = {c['cautious_wdf']:g})"}  # fmt: skip
    start_label = {"zero": "from θ = 0", UNITS[0]: "with the prior of θ as learnt",
                   UNITS[1]: "with the prior per unit of force (commissioned)"}  # fmt: skip
    rows = [
        [law_label[law], start_label[s], f"{med(need[law, s]):.3g}", f"{mean_k((law, s)):.3g}",
         f"{within1((law, s)):.0f} %", f"{100 * np.mean(np.isfinite(need[law, s])):.0f} %",
         um(np.median(runs[law, s]["error"][:, 0], axis=0)),
         um(np.median(runs[law, s]["error"][:, -1], axis=0))]
        for law in LAWS for s in starts
    ]  # fmt: skip
    res.tables.append((
        f"{m_new} new machines, tolerance {c['tolerance']:g} × the first fleet's median "
        f"converged max error = {um(tol)} (x/y/z). Trials to tolerance: the trials a machine "
        f"runs until and including its first within the tolerance on every axis, trial 1 the "
        f"first (∞: none of the k trials, {kmax[LAWS[0]]} with the paper's weighting and "
        f"{kmax[LAWS[1]]} with the cautious one; the mean counts ∞ as k)",
        md_table(["weighting", "start", "median trials to tolerance", "mean",
                  "within at trial 1", "within in k", "median max |e| of trial 1",
                  "of trial k"], rows),
    ))  # fmt: skip
    label = {"task": "the task", "move": "the identification move"}
    unit_label = {UNITS[0]: "as learnt (m/K)", UNITS[1]: "per unit of force"}
    hrows = []
    for key in keys:
        t, u = key
        hrows.append([label[t], unit_label[u], "healthy (false alarm)", f"{100 * fa[key]:.1f} %",
                      "–", f"{med(d2s(hc[key])):.3g}", "–", "–"])  # fmt: skip
        hrows += [[label[t], unit_label[u], f, f"{100 * det[key][f]:.1f} %", by_site(key, j),
                   f"{med(d2s(fc[key][f])):.3g}", ceiling(key, j), exact_ceiling(key, j)]
                  for j, f in enumerate(FAULTS)]  # fmt: skip
    res.tables.append((
        f"The check at a false-alarm rate of {alpha:g} of the θ each new machine learnt with "
        f"the prior of its task, in that prior's units (nθ = {len(names)}; the limit on d²: "
        + ", ".join(f"{label[t]} {unit_label[u]} {thr[t, u][0]:.3g}" for t, u in keys)
        + f", law {thr['move', UNITS[1]][2]}; on each |z|: {thr['move', UNITS[1]][1]:.3g}); "
        f"one fault per machine, {m_new} machines each. Ceiling: per site, the fault's mean "
        f"shift of θ as a squared Mahalanobis length δᵀΣ⁻¹δ, and (in brackets) the detection "
        f"the best test of that known shift reaches at {alpha:g}; on the builds' exact θ: "
        f"the same for the fault's shift of each build's own θ (what a perfect identification "
        f"learns, on any move) against the spread of {c['ceiling_builds']} builds",
        md_table(["θ learnt on", "units", "machines", "flagged", "by site", "median d²",
                  "ceiling: δᵀΣ⁻¹δ (best detection)", "on the builds' exact θ"], hrows),
    ))  # fmt: skip
    res.notes.append(
        "False alarms on the first fleet's own machines, each against the prior of the "
        "others (leave-one-out): "
        + ", ".join(f"{label[t]} {unit_label[u]} {100 * loo_fa[t, u]:.1f} %" for t, u in keys)
        + f" of {m}."
    )

    # the operating curve: the rate at which healthy machines exceed a limit on d² against
    # the detection of each fault, for the move's θ per unit of force (solid) and as learnt
    # (dashed)
    def roc(key: tuple[str, str], f: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        h, x = d2s(hc[key]), d2s(fc[key][f])
        grid = np.concatenate([[0.0], np.sort(np.concatenate([h, x])), [np.inf]])
        return (np.array([np.mean(h > g) for g in grid]),
                np.array([np.mean(x > g) for g in grid]))  # fmt: skip

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.4))
    for ax, law in zip(axes, LAWS, strict=True):
        k = kmax[law]
        ax.hist([np.minimum(need[law, s], k + 1) for s in starts], bins=np.arange(0.5, k + 2.5),
                label=["from θ = 0", "prior, θ as learnt", "prior per unit of force"],
                color=["C2", "C1", "C0"])  # fmt: skip
        ax.set_xticks(range(1, k + 2))
        ax.set_title(f"weighting: {law_label[law]}", fontsize=9)
        ax.set_xlabel(f"trials to tolerance, every axis ({k + 1}: not within in {k})")
        ax.set_ylabel("machines")
        ax.legend(fontsize=7)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_fleet_prior_trials",
                 f"Trials to tolerance ({um(tol)}) of {m_new} new machines, from θ = 0 and "
                 f"with the prior of {m} machines (θ as learnt; per unit of force, the motor "
                 f"constants measured at commissioning), under the paper's weighting and a "
                 f"cautious one (Ψ3, realistic plants).")  # fmt: skip
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    mc = ("move", UNITS[1])
    hm = d2s(hc[mc])
    allf = [d2s(fc[mc][f]) for f in FAULTS]
    lo = max(min(hm.min(), *(v.min() for v in allf)) * 0.8, 1e-2)
    hb = np.geomspace(lo, max(hm.max(), *(v.max() for v in allf)) * 1.2, 40)
    ax.hist([hm, *allf], bins=hb, histtype="step", label=["healthy", *FAULTS],
            color=["k", "C0", "C1", "C3"])  # fmt: skip
    ax.axvline(thr[mc][0], color="k", ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("squared Mahalanobis distance d² to the fleet's prior")
    ax.set_ylabel("machines")
    ax.legend(fontsize=7)
    fig.tight_layout()
    ctx.save_fig(res, fig, "fig_fleet_prior_check",
                 f"d² of the θ per unit of force {n_healthy} healthy new machines learnt on the "
                 f"identification move, and of the same machines with one fault each; dashed: "
                 f"the limit at a false-alarm rate of {alpha:g}.")  # fmt: skip
    fig, ax = plt.subplots(figsize=(5.0, 3.6))
    for j, f in enumerate(FAULTS):
        for u, ls in ((UNITS[1], "-"), (UNITS[0], "--")):
            x, y = roc(("move", u), f)
            ax.step(x, y, where="post", ls=ls, color=f"C{(0, 1, 3)[j]}",
                    label=f"{f} ({unit_label[u]})")  # fmt: skip
    ax.axvline(0.05, color="k", lw=0.6, ls=":")
    ax.axhline(0.9, color="k", lw=0.6, ls=":")
    ax.set_xlabel("false alarms (healthy new machines above the limit)")
    ax.set_ylabel("detection")
    ax.legend(fontsize=6)
    fig.tight_layout()
    ctx.save_fig(
        res,
        fig,
        "fig_fleet_prior_roc",
        "Detection against false alarms as the limit on d² moves, θ learnt on the "
        "identification move: per unit of force (solid) and as learnt (dashed).",
    )
    ctx.save_data(
        res, "extra_fleet_prior", first_error=E1, first_theta=sw1["task"]["theta"],
        first_move_theta=sw1["move"]["theta"], tolerance=tol, names=np.array(names),
        motor_factors=gain, trials_k=np.array([kmax[law] for law in LAWS]),
        **{f"{t}_axis": axis[t] for t in TASKS},
        **{f"trials_{law}_{s}": need[law, s] for law in LAWS for s in starts},
        **{f"error_{law}_{s}": runs[law, s]["error"] for law in LAWS for s in starts},
        **{f"{t}_{u}_mean": priors[t, u].mean.values for t, u in keys},
        **{f"{t}_{u}_cov": priors[t, u].cov for t, u in keys},
        **{f"{t}_{u}_theta": healthy[t, u]["theta"] for t, u in keys},
        **{f"{t}_{u}_healthy_d2": d2s(hc[t, u]) for t, u in keys},
        **{f"{t}_{u}_loo_d2": loo[t, u] for t, u in keys},
        **{f"{t}_{u}_healthy_flagged": [not r.healthy for r in hc[t, u]] for t, u in keys},
        **{f"{t}_{u}_loo_flagged": [not r.healthy for r in lc[t, u]] for t, u in keys},
        **{f"{t}_{u}_fault{j}_{what}": v for t, u in keys for j, f in enumerate(FAULTS)
           for what, v in (("theta", swf[t, u][f]["theta"]), ("error", swf[t, u][f]["error"]),
                           ("d2", d2s(fc[t, u][f])),
                           ("flagged", [not r.healthy for r in fc[t, u][f]]))},
        fault_sites=sites, false_alarm=alpha,
        exact_ceiling_sites=np.array([f"{j}:{s}" for j, f in enumerate(FAULTS) for s in exact[f]]),
        exact_ceiling=np.array([exact[f][s] for f in FAULTS for s in exact[f]]),
    )  # fmt: skip
    for law in LAWS:
        z, pl, pc = need[law, "zero"], need[law, UNITS[0]], need[law, UNITS[1]]
        trial1 = np.median(runs[law, UNITS[1]]["error"][:, 0], axis=0)
        res.verdict(
            f"the fleet's prior halves the median trials to tolerance (vs θ = 0), weighting "
            f"{law_label[law]}",
            med(pc) <= 0.5 * med(z),
            f"median {med(pc):.3g} trials with the prior per unit of force, {med(pl):.3g} with "
            f"the prior of θ as learnt, vs {med(z):.3g} from θ = 0 (mean "
            f"{mean_k((law, UNITS[1])):.3g}, {mean_k((law, UNITS[0])):.3g} vs "
            f"{mean_k((law, 'zero')):.3g}, a machine never within counted as {kmax[law]}); "
            f"within at trial 1: {within1((law, UNITS[1])):.0f} % per unit of force, "
            f"{within1((law, UNITS[0])):.0f} % as learnt",
            f"from θ = 0 this weighting needs {med(z):.3g} trials; with the prior the first "
            f"trial within is the second at best unless trial 1 (the prior's θ̄ rescaled to "
            f"the machine) is within the tolerance: its median max error is {um(trial1)} "
            f"against {um(tol)}, within on {within1((law, UNITS[1])):.0f} % of the machines",
        )  # fmt: skip
    mc, ml = ("move", UNITS[1]), ("move", UNITS[0])
    # the healthy machines flagged, each on its largest |z|: how far its build (the plant's
    # own θ, true_theta) lies from the first fleet's builds on that parameter, in their
    # standard deviations, against the largest the first fleet's own builds reach
    built = np.array([WireBonder(p, fidelity="realistic").true_theta("psi3") for p in everyone])
    sd = built[:m].std(axis=0, ddof=1)  # 0 for a parameter the population does not spread
    z_built = (built - built[:m].mean(axis=0)) / np.where(sd > 0, sd, np.nan)
    flagged = [(i, names.index(r.outliers[0])) for i, r in enumerate(hc[mc]) if not r.healthy]
    res.verdict(
        f"the check flags at most 5 % of healthy new machines (false-alarm rate {alpha:g})",
        fa[mc] <= 0.05,
        f"{100 * fa[mc]:.1f} % of {n_healthy} healthy new machines flagged per unit of force, "
        f"{100 * fa[ml]:.1f} % as learnt (the fleet's own, leave-one-out: "
        f"{100 * loo_fa[mc]:.1f} % and {100 * loo_fa[ml]:.1f} % of {m})",
        f"{len(flagged)} of {n_healthy} is a sample: a check flagging exactly {alpha:g} of healthy "
        f"machines flags {len(flagged)} or more of {n_healthy} with probability "
        f"{at_least(len(flagged), n_healthy, alpha):.2g} (binomial). Each healthy machine flagged, "
        "on its largest |z|, and where its build lies on that parameter in standard "
        "deviations of the first fleet's builds (the farthest of those builds in brackets; "
        f"the |z| limit {thr[mc][1]:.3g}): "
        + ", ".join(f"{names[k]} {z_built[m + i, k]:+.2g} (±{np.abs(z_built[:m, k]).max():.2g})"
                    for i, k in flagged),
    )  # fmt: skip

    def detections(key: tuple[str, str]) -> str:
        return ", ".join(f"{f}: {100 * det[key][f]:.0f} % ({by_site(key, j)})"
                         for j, f in enumerate(FAULTS))  # fmt: skip

    missed = [(f, s, v) for j, f in enumerate(FAULTS)
              for s, v in ceilings(mc, j).items() if v[2] < 0.9]  # fmt: skip
    built_cap = [f"{f} at {s} (δᵀΣ⁻¹δ {exact[f][s][0]:.3g}, {100 * exact[f][s][1]:.0f} %)"
                 for f, s, _ in missed if exact[f][s][1] < 0.9]  # fmt: skip
    capped = [f"{f} at {s} ({100 * best:.0f} %)" for f, s, (_, best, _) in missed
              if best < 0.9 and exact[f][s][1] >= 0.9]  # fmt: skip
    below = [f"{f} at {s} ({100 * d:.0f} % of {100 * best:.0f} %)"
             for f, s, (_, best, d) in missed if best >= 0.9]  # fmt: skip
    why = []
    if built_cap:
        why.append(
            "a fault that moves even the builds' exact θ per unit of force (what a "
            "perfect identification learns, on any move) by too little against the "
            "builds' spread for any test on θ to find 90 %: " + ", ".join(built_cap)
        )
    if capped:
        why.append("a fault that moves the learnt θ per unit of force by too little against "
                   "the fleet's spread for any test on θ to find 90 % (the best test of the "
                   "known shift in brackets; on the builds' exact θ it could: a move that "
                   "identifies θ better would help): " + ", ".join(capped))  # fmt: skip
    if below:
        why.append("the check tests every direction at once (d² and each |z|), so it finds "
                   "fewer than the best test of a known shift (detection of that best): "
                   + ", ".join(below))  # fmt: skip
    res.verdict(
        "the check detects ≥ 90 % of each injected fault at that rate",
        all(v >= 0.9 for v in det[mc].values()),
        f"per unit of force: {detections(mc)}; as learnt (θ = m/K): "
        + ", ".join(f"{f} {100 * det[ml][f]:.0f} %" for f in FAULTS)
        + "; on the task's θ per unit of force: "
        + ", ".join(f"{f} {100 * det['task', UNITS[1]][f]:.0f} %" for f in FAULTS),
        "; ".join(why),
    )  # fmt: skip
    last = {s: np.median(runs[LAWS[0], s]["error"][:, -1], axis=0) for s in starts}
    res.verdict(
        "with the prior the converged error is no worse than from θ = 0 (median max error "
        f"of trial {kmax[LAWS[0]]} within 10 %)",
        bool(np.all(last[UNITS[1]] <= 1.1 * last["zero"])),
        f"trial {kmax[LAWS[0]]}: {um(last[UNITS[1]])} with the prior per unit of force, "
        f"{um(last[UNITS[0]])} as learnt, vs {um(last['zero'])} from θ = 0",
    )  # fmt: skip

    def rel_spread(u: str) -> str:
        p = priors["task", u]
        return fmt(100 * p.std.values / np.abs(p.mean.values), 2)

    where = "serially" if ctx.executor is None else f"on {ctx.executor}"

    def feeds(t: str) -> str:
        return ", ".join(f"{n} {AXES[a]}" for n, a in zip(names, axis[t], strict=True))

    same = np.array_equal(axis["task"], axis["move"])
    fed = (f"on both tasks: {feeds('task')}" if same
           else "; ".join(f"{label[t]}: {feeds(t)}" for t in TASKS))  # fmt: skip
    res.notes.append(
        f"{m} + {m_new} machines drawn by `milc.wirebonder.population` (seed {ctx.seed}), "
        f"and {m_fa} more healthy new machines that learn with the priors only to estimate "
        f"the false-alarm rate (on {n_healthy} healthy new machines); "
        f"the priors: median, 1.4826·MAD, correlation of the scores winsorised at ±2.5 shrunk "
        f"by λ = {c['shrinkage']:g} toward the identity, reweighted; prior_weight = "
        f"{c['prior_weight']:g}; every machine learns with the nominal machine's J, weights "
        f"and basis shift. The identification move: Z's stroke × {c['check_z_stroke']:g} over "
        f"{1e3 * c['check_z_duration']:g} ms. Commissioning measures each axis' motor "
        f"constant with a relative error of σ = {c['commissioning_error']:g}; θ per unit of "
        f"force is each θ times the measured factor K̂/K_nominal of the axis whose force it "
        f"feeds (most, through the nominal machine's J, {fed}); a new machine learns with "
        f"the prior rescaled to it (`FleetPrior.scaled(1 / s)`). Sweeps through `milc.sweep` "
        f"({where}). Median converged max error of the first fleet {um(converged)}; spread "
        f"of the task's prior (σ/|θ̄|) as learnt {rel_spread(UNITS[0])} %, per unit of force "
        f"{rel_spread(UNITS[1])} %."
    )  # fmt: skip
    return res
