"""The learning policy: a pure function of the campaign's state and one measured trial to the
decision and the next state (no files, no clock: the caller gives the time)."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._basis import Basis
from .._ilc import BasisILC
from ..reference import Reference
from ._guards import MODEL_GATE, Guards, applied_mismatch, error_norm
from ._state import Action, Decision, Policy, State

__all__ = ["Observation", "configure", "decide", "restore", "task_digest"]


@dataclass(frozen=True)
class Observation:
    """One measured trial, as :func:`decide` takes it: the error ``e`` (n, ny), its
    ``reference``, the basis on it (``psi``) and on the next trial's reference
    (``psi_next``), the feedforward the machine logged (``f``, (n, nu), or None) and the
    log's resolution of it (absolute, per channel, or None), the machine's trial number
    (None: the one after the last), and the time stamp to record."""

    e: NDArray[np.float64]
    reference: Reference
    psi: Basis
    psi_next: Basis
    f: NDArray[np.float64] | None = None
    f_resolution: NDArray[np.float64] | None = None
    trial: int | None = None
    time: str = ""


def task_digest(reference: Reference) -> str:
    """The digest of a task: the reference's samples, rate and start time."""
    h = hashlib.sha256(np.ascontiguousarray(reference.pos).tobytes())
    h.update(repr((reference.fs, reference.t0)).encode())
    return h.hexdigest()[:16]


def _data_digest(obs: Observation) -> str:
    h = hashlib.sha256(np.ascontiguousarray(obs.e).tobytes())
    h.update(np.ascontiguousarray(obs.reference.pos).tobytes())
    if obs.f is not None:
        h.update(np.ascontiguousarray(obs.f).tobytes())
    return h.hexdigest()[:16]


def _tuple(a: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(a).reshape(-1))


def _trial_number(last: int | None, given: int | None) -> int:
    nxt = 0 if last is None else last + 1
    if given is None:
        return nxt
    if given < nxt:
        raise ValueError(
            f"trial: expected a machine trial number >= {nxt} (the last learnt is {last}), "
            f"got {given}"
        )
    return given


def _append(
    state: State,
    d: Decision,
    policy: Policy,
    previous_e: NDArray[np.float64] | None,
) -> State:
    """The state after decision ``d``: the issued feedforward stays valid while θ does."""
    issued = state.issued if d.theta_after == d.theta_before else None
    return replace(state, history=(*state.history, d), policy=policy, previous_e=previous_e,
                   issued=issued)  # fmt: skip


def decide(state: State, obs: Observation, learner: BasisILC) -> tuple[Decision, State]:
    """The decision on one trial and the campaign's next state (``state`` is not changed).

    The policy, in order (each guard of :class:`Guards` that is not None):

    1. refuse a trial with a non-finite error (or an error norm that overflows), a trial whose
       data equal the last learnt trial's while θ has changed since (a log learnt twice), a
       trial whose logged feedforward is not the one issued for it (``applied``), and a
       trial whose error changed along the change the model predicts from the feedforward
       change by a gain outside ``1 ± model`` (the model does not predict the machine):
       θ kept, the trial not used;
    2. on a new task, frozen learning resumes and the best trial is forgotten;
    3. ``‖e‖_We`` beyond ``growth`` × the best trial's: roll θ back to the θ of the best trial,
       multiply the step factor by ``shrink`` (not below ``min_step``);
    4. every axis's max |e| within ``tolerance``: freeze on this θ; ``patience`` trials
       without a ``min_improvement`` gain: freeze on the best trial's θ;
    5. otherwise the step θ + s·(θ_ILC − θ) (II.13–II.14), with s recovering by 1/``shrink``
       (up to 1) after ``recover`` steps in a row without growth; refused when the model
       forecasts growth beyond ``predicted_growth``;
    6. a θ whose feedforward on the next reference breaks a limit is refused.

    A refusal's reasons say only why it refuses.

    Raises
    ------
    ValueError
        ``obs.trial`` below the next machine trial number.
    """
    g, pol, w = state.guards, state.policy, state.weights["We"]
    k = len(state.history)
    theta = state.theta
    number = _trial_number(pol.last_trial, obs.trial)
    task = task_digest(obs.reference)
    e = obs.e
    base: dict[str, Any] = {"decision": k, "trial": number, "theta_before": _tuple(theta),
                            "time": obs.time, "task": task, "data": _data_digest(obs)}  # fmt: skip
    seen = replace(pol, last_trial=number)

    def refused(
        why: str,
        stats: dict[str, Any],
        policy: Policy = seen,
        previous_e: NDArray[np.float64] | None = state.previous_e,
        model_gain: float | None = None,
    ) -> tuple[Decision, State]:
        d = Decision(action="refuse", reasons=(why,), theta_after=base["theta_before"],
                     step=policy.step, model_gain=model_gain, **stats, **base)  # fmt: skip
        return d, _append(state, d, policy, previous_e)

    bad = np.argwhere(~np.isfinite(e))
    if bad.size:
        t, ch = (int(v) for v in bad[0])
        return refused(f"finite: e channel {ch}, sample {t} is {e[t, ch]}: the trial is not used",
                       {})  # fmt: skip
    peak = np.max(np.abs(e), axis=0)
    unit = np.where(peak > 0, peak, 1.0)  # per-channel scaling: no overflow of e²
    stats: dict[str, Any] = {
        "max_error": _tuple(peak),
        "rms_error": _tuple(unit * np.sqrt(np.mean((e / unit) ** 2, axis=0))),
    }
    norm = error_norm(e, w)
    if not np.isfinite(norm):
        return refused(
            f"finite: ‖e‖_We overflows (max |e| {max(stats['max_error']):.4g}): the trial is "
            "not used",
            stats,
        )
    stats["error_norm"] = norm
    last = next((d for d in reversed(state.history) if d.data), None)
    if last is not None and last.data == base["data"] and last.theta_before != _tuple(theta):
        return refused(
            f"repeat: this trial's data equal trial {last.trial}'s (decision {last.decision}), "
            "already learnt: run a trial with the current θ",
            stats,
        )
    if obs.f is not None and g.applied is not None:
        issued = state.issued
        want = (
            issued.f
            if issued is not None
            and issued.f.shape == obs.f.shape
            and state.history[issued.decision].theta_after == base["theta_before"]
            else obs.psi.feedforward(theta)
        )
        stale = applied_mismatch(want, obs.f, g.applied, state.spec.rows, obs.f_resolution)
        if stale is not None:
            return refused(stale, stats)
    valid = replace(seen, previous=k)  # the trial ran the campaign's θ: the model guard's memory
    judged = _model_gain(state, obs, learner, theta, task)
    if judged is not None and g.model is not None and abs(judged[0] - 1) > g.model:
        gain, why = judged
        return refused(f"{why}, outside 1 ± {g.model:g}", stats, valid, e, gain)
    stats["model_gain"] = None if judged is None else judged[0]
    return _learn(state, obs, learner, valid, e, norm, task, base, stats)


def _model_gain(
    state: State,
    obs: Observation,
    learner: BasisILC,
    theta: NDArray[np.float64],
    task: str,
) -> tuple[float, str] | None:
    """The model guard's figure and its sentence, or None when it cannot judge (no previous
    trial of this task, the same θ, a predicted change below :data:`MODEL_GATE` of the
    previous trial's ‖e‖_We).

    The figure is the machine's gain along the change the model predicts: with
    ``p = −J·Ψ(θ − θ_prev)`` (II.1) and the measured change ``m = e − e_prev``,
    ``g = ⟨m, p⟩_We / ⟨p, p⟩_We`` — 1 when the model is right; noise and disturbances that do
    not repeat enter only through their component along p.
    """
    prev, w = state.policy.previous, state.weights["We"]
    if prev is None or state.previous_e is None or state.history[prev].task != task:
        return None
    d_theta = theta - state.theta_of(prev)
    if not np.any(d_theta):
        return None
    predicted = -learner.J.apply(obs.psi.feedforward(d_theta))
    pred = error_norm(predicted, w)
    if not pred >= MODEL_GATE * (state.history[prev].error_norm or 0.0):
        return None
    measured = obs.e - state.previous_e
    unit = predicted / pred
    gain = float(np.mean(np.sum(np.broadcast_to(w, unit.shape) * measured * unit, axis=1))) / pred
    why = (
        f"model: the model does not predict this machine: from trial {state.history[prev].trial}"
        f" to this one the error changed by {gain:.3g} × the change the model predicts from the "
        f"feedforward change (predicted ‖J·ΨΔθ‖_We = {pred:.4g}, measured ‖Δe‖_We = "
        f"{error_norm(measured, w):.4g})"
    )
    return gain, why


def _learn(
    state: State,
    obs: Observation,
    learner: BasisILC,
    pol: Policy,
    e: NDArray[np.float64],
    norm: float,
    task: str,
    base: dict[str, Any],
    stats: dict[str, Any],
) -> tuple[Decision, State]:
    """Steps 2–6 of :func:`decide` for a trial the guards accept."""
    g, theta = state.guards, state.theta
    notes: list[str] = []
    if task != pol.task:
        if pol.task is not None:
            notes.append("new task" + (": learning resumes" if pol.frozen else ""))
        pol = replace(pol, task=task, frozen=False, best=None, stall=0, good=0)
    best_norm = None if pol.best is None else state.history[pol.best].error_norm
    action: Action
    predicted = None
    measured = pol  # what the trial's measurement changes, kept when the step is refused
    if best_norm is not None and g.growth is not None and norm > g.growth * best_norm:
        assert pol.best is not None
        new = state.theta_of(pol.best)
        step = max(pol.step * g.shrink, g.min_step)
        notes.append(
            f"growth: ‖e‖_We = {norm:.4g} > {g.growth:g} × best {best_norm:.4g} (trial "
            f"{state.history[pol.best].trial}): θ rolled back to trial "
            f"{state.history[pol.best].trial}'s, step {pol.step:g} → {step:g}"
        )
        pol = replace(pol, step=step, good=0)
        action = "rollback"
    else:
        improved = best_norm is None or norm < best_norm * (1 - g.min_improvement)
        best = base["decision"] if best_norm is None or norm < best_norm else pol.best
        # only a trial run with a freshly learnt θ can show progress or the lack of it
        learnt = bool(state.history) and state.history[-1].action == "learn"
        pol = replace(pol, best=best, stall=0 if improved else pol.stall + int(learnt))
        measured = pol
        tol = g.tolerance
        within = tol is not None and all(
            m <= t
            for m, t in zip(stats["max_error"], np.broadcast_to(tol, (e.shape[1],)), strict=True)
        )
        if pol.frozen or within or (g.patience is not None and pol.stall >= g.patience):
            new = theta
            if within and not pol.frozen:
                notes.append(f"tolerance: every axis's max |e| is within {list(tol or ())}")
            elif not pol.frozen:
                assert best is not None
                new = state.theta_of(best) if best != base["decision"] else theta
                notes.append(
                    f"patience: {pol.stall} trials without a {g.min_improvement:.0%} "
                    f"improvement of ‖e‖_We: frozen on the best trial's θ (trial "
                    f"{base['trial'] if best == base['decision'] else state.history[best].trial}"
                    f", ‖e‖_We = {norm if best == base['decision'] else best_norm:.4g})"
                )
            else:
                notes.append("frozen: learning resumes on a new task")
            pol = replace(pol, frozen=True)
            action = "freeze"
        else:
            full = np.asarray(learner.update(theta, e, obs.psi), dtype=np.float64)
            step, good = pol.step, pol.good + 1
            if g.recover is not None and good >= g.recover and step < 1:
                step, good = min(1.0, step / g.shrink), 0
                notes.append(f"step {pol.step:g} → {step:g} after {g.recover} steps without growth")
            new = full if step == 1.0 else theta + step * (full - theta)
            if not np.all(np.isfinite(new)):
                why = "finite: the learnt θ is not finite"
                return _refuse(state, measured, base, stats, why, e)
            predicted = None
            if g.predicted_growth is not None:
                e_pred = e - learner.J.apply(obs.psi.feedforward(new - theta))
                predicted = error_norm(e_pred, state.weights["We"])
                if predicted > g.predicted_growth * norm:
                    why = (
                        f"predicted growth: the model forecasts ‖e‖_We = {predicted:.4g} > "
                        f"{g.predicted_growth:g} × measured {norm:.4g}"
                    )
                    stats = {**stats, "predicted_norm": predicted}
                    return _refuse(state, measured, base, stats, why, e)
            notes.append(
                f"step {step:g}"
                + ("" if predicted is None else f", forecast ‖e‖_We = {predicted:.4g}")
            )
            pol = replace(pol, step=step, good=good)
            action = "learn"
    limit = g.check(obs.psi_next.feedforward(new), state.fs, state.spec.rows)
    if limit is not None:
        return _refuse(state, measured, base, {**stats, "predicted_norm": predicted}, limit, e)
    d = Decision(action=action, reasons=tuple(notes), theta_after=_tuple(new),
                 predicted_norm=predicted, step=pol.step, **stats, **base)  # fmt: skip
    return d, _append(state, d, pol, e)


def _refuse(
    state: State,
    pol: Policy,
    base: dict[str, Any],
    stats: dict[str, Any],
    why: str,
    e: NDArray[np.float64],
) -> tuple[Decision, State]:
    """A step the guards refuse after the trial was measured: θ kept, the measurement's
    policy state (task, best, stall, the model guard's memory) recorded."""
    d = Decision(action="refuse", reasons=(why,), theta_after=base["theta_before"],
                 step=pol.step, **stats, **base)  # fmt: skip
    return d, _append(state, d, pol, e)


def restore(state: State, k: int, where: str, time: str) -> tuple[Decision, State]:
    """The manual rollback to the θ decision ``k``'s trial ran with (``-1``: θ_0): θ pinned
    there, the best trial forgotten (the next trial, run with the pinned θ, sets it), learning
    unfrozen; the step factor is kept."""
    pol = state.policy
    d = Decision(
        decision=len(state.history), trial=None, action="restore",
        reasons=(f"rollback: {where} restored; the next trial sets the best",),
        theta_before=_tuple(state.theta), theta_after=_tuple(state.theta_of(k)),
        step=pol.step, time=time, task=pol.task or "",
    )  # fmt: skip
    new = replace(pol, frozen=False, stall=0, best=None, good=0)
    return d, _append(state, d, new, state.previous_e)


def configure(
    state: State, step: float | None, guards: Guards | None, time: str
) -> tuple[Decision, State]:
    """The operator's settings: the step factor (in (0, 1]) and the guards, recorded as a
    ``"set"`` decision naming each change."""
    pol, g = state.policy, state.guards
    changes: list[str] = []
    if step is not None:
        if isinstance(step, bool) or not isinstance(step, (int, float)) or not 0 < step <= 1:
            raise ValueError(f"step: expected a step factor in (0, 1], got {step!r}")
        if float(step) != pol.step:
            changes.append(f"step {pol.step:g} → {float(step):g}")
        pol = replace(pol, step=float(step), good=0)
    if guards is not None:
        old, new = g.to_dict(), guards.to_dict()
        changes += [f"{k} {_show(old[k])} → {_show(new[k])}" for k in old if old[k] != new[k]]
        g = guards
    d = Decision(
        decision=len(state.history), trial=None, action="set",
        reasons=("set: " + (", ".join(changes) if changes else "nothing changed"),),
        theta_before=_tuple(state.theta), theta_after=_tuple(state.theta), step=pol.step,
        time=time, task=pol.task or "",
    )  # fmt: skip
    return d, replace(_append(state, d, pol, state.previous_e), guards=g)


def _show(v: Any) -> str:
    if v is None:
        return "off"
    if isinstance(v, Sequence) and not isinstance(v, str):
        return "[" + ", ".join(f"{x:g}" for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)
