"""The campaign's policy on the machine floor: a rollback's feedforward is issued and pinned,
the step factor recovers and can be set, machine trials are numbered apart from decisions,
a model that does not predict the machine is refused, a refusal says only why, a patience
freeze returns to the best θ, the applied guard compares at the log's precision."""

from __future__ import annotations

import numpy as np
import pytest
from test_campaign import BASIS, FS, N, Plant, _markov, _new, _ref

import milc


class Log:
    """A trial as a machine logs it: its error, setpoint and the feedforward it applied."""

    def __init__(self, e, r, f=None):
        self.e, self.reference, self.f = e, r, f


def _ff(path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1)[:, 1:]


def test_rollback_writes_its_feedforward_and_the_next_trial_runs_it(tmp_path):
    c, plant = _new(tmp_path)
    plant.noise = 1e-6
    r, out = _ref(), tmp_path / "ff.csv"
    f = np.zeros((N, 2))
    thetas = []
    for _ in range(3):
        thetas.append(c.theta.values.copy())
        d = c.learn(Log(plant.error(r, f), r, f), out=out)
        assert d.action == "learn" and d.out == str(out)
        f = _ff(out)
    np.testing.assert_array_equal(f, c.feedforward(r))
    d = c.rollback(trial=1, out=out, reference=r)  # the θ trial 1 ran with, its feedforward
    assert d.action == "restore" and d.out == str(out)
    np.testing.assert_array_equal(c.theta.values, thetas[1])
    f = _ff(out)
    np.testing.assert_array_equal(f, c.spec.evaluate(r).feedforward(thetas[1]))
    assert c.issued is not None and c.issued.decision == d.decision and not c.issued.pending
    d = c.learn(Log(plant.error(r, f), r, f), out=out)  # the machine ran the restored f
    assert d.action == "learn", d.reasons


def test_a_rollback_pins_theta_the_next_trial_sets_the_best(tmp_path):
    c, plant = _new(tmp_path)
    r = _ref()
    for _ in range(3):
        c.learn(plant.error(r, c.feedforward(r)), r)
    assert c.history[-1].error_norm < 1e-3 * c.history[0].error_norm
    c.rollback(0)  # back to θ_0: its error is far beyond growth × the best
    assert c.best is None
    d = c.learn(plant.error(r, c.feedforward(r)), r)
    assert d.action == "learn" and c.step == 1.0  # not rolled back again, step kept
    assert c.best == d.decision


def test_the_step_recovers_after_good_trials_and_can_be_set(tmp_path):
    c, plant = _new(tmp_path, guards={"recover": 2})
    plant.noise = 1e-7
    r = _ref()
    c.learn(plant.error(r, c.feedforward(r)), r)
    c.learn(plant.error(r, c.feedforward(r)), r)
    d = c.learn(plant.error(r, c.feedforward(r)) + 1.0, r)  # a knock: measured growth
    assert d.action == "rollback" and c.step == 0.5
    steps = [c.learn(plant.error(r, c.feedforward(r)), r).step for _ in range(2)]
    assert steps == [0.5, 1.0] and "step 0.5 → 1 after 2 steps" in c.history[-1].reasons[0]
    d = c.set(step=0.25, growth=3.0, model=None)
    assert d.action == "set" and d.trial is None and d.theta_after == d.theta_before
    assert d.reasons == ("set: step 1 → 0.25, growth 2 → 3, model 0.5 → off",)
    c2 = milc.Campaign.open(c.path)
    assert c2.step == 0.25 and c2.guards.growth == 3.0 and c2.guards.model is None
    assert "step 0.25" in c2.summary().splitlines()[1]
    with pytest.raises(ValueError, match="step: expected a step factor in"):
        c2.set(step=0.0)
    with pytest.raises(ValueError, match="unknown settings"):
        c2.set(grwth=3)
    assert len(milc.Campaign.open(c.path).history) == len(c2.history)


def test_machine_trials_are_numbered_apart_from_decisions(tmp_path):
    c, plant = _new(tmp_path)
    plant.noise = 1e-6  # errors above rounding: the forecast guard judges a machine, not rounding
    r = _ref()
    c.learn(plant.error(r, c.feedforward(r)), r)  # trial 0
    c.learn(plant.error(r, c.feedforward(r)), r)  # trial 1
    e = plant.error(r, c.feedforward(r))
    e[3, 0] = np.nan
    c.learn(e, r)  # trial 2: refused, still a machine trial
    c.rollback(trial=0)  # a decision, no trial
    c.set(step=1.0)  # a decision, no trial
    c.learn(plant.error(r, c.feedforward(r)), r, number=7)  # the machine says it ran trial 7
    h = c.history
    assert [d.decision for d in h] == [0, 1, 2, 3, 4, 5]
    assert [d.trial for d in h] == [0, 1, 2, None, None, 7]
    assert [d.action for d in h] == ["learn", "learn", "refuse", "restore", "set", "learn"]
    assert h[3].theta_after == h[0].theta_before
    with pytest.raises(ValueError, match="trial: expected a machine trial number >= 8"):
        c.learn(plant.error(r, c.feedforward(r)), r, number=7)
    with pytest.raises(ValueError, match="no machine trial 5"):
        c.rollback(trial=5)
    rows = c.summary().splitlines()
    assert rows[2].split()[:2] == ["dec", "trial"] and rows[6].split()[:3] == ["3", "-", "restore"]


def test_a_model_that_does_not_predict_the_machine_is_refused(tmp_path):
    J0 = milc.BlockToeplitz(_markov(), N)
    wrong = milc.BlockToeplitz(-0.5 * _markov(), N)  # the sign of a loop wired the other way
    c = milc.Campaign.create(tmp_path / "w.milc", wrong, BASIS, fs=FS, We=[1e6, 2e6], Wf=1e-9,
                             guards={"predicted_growth": None, "growth": None})  # fmt: skip
    plant = Plant(J0, c.spec, noise=1e-7)
    r = _ref()
    assert c.learn(plant.error(r, c.feedforward(r)), r).action == "learn"
    d = c.learn(plant.error(r, c.feedforward(r)), r)
    assert d.refused and d.reasons[0].startswith("model: the model does not predict this machine")
    assert d.model_gain is not None and d.model_gain < 0  # the machine moved the other way
    assert f"{d.model_gain:.3g} × the change the model predicts" in d.reasons[0]
    assert np.array_equal(c.theta.values, np.array(d.theta_before))
    # the right model, with noise, over many trials: never refused
    c2, plant2 = _new(tmp_path, "ok.milc")
    plant2.noise = 3e-6
    actions = [c2.learn(plant2.error(r, c2.feedforward(r)), r) for _ in range(8)]
    judged = [d.model_gain for d in actions if d.model_gain is not None]
    assert {d.action for d in actions} <= {"learn", "freeze"} and judged
    assert all(abs(g - 1) < 0.05 for g in judged), judged


def test_a_refusal_says_only_why_it_refuses(tmp_path):
    c, plant = _new(tmp_path, guards={"tolerance": 1e-9, "patience": None})
    r = _ref()
    for _ in range(4):
        d = c.learn(plant.error(r, c.feedforward(r)), r)
    assert d.action == "freeze" and c.frozen
    peak = float(np.max(np.abs(c.feedforward(r)[:, 1])))
    c.set(amplitude=[1e9, peak / 2])
    d = c.learn(plant.error(r, c.spec.evaluate(r).feedforward(c.theta)), r)
    assert d.refused and len(d.reasons) == 1 and d.reasons[0].startswith("amplitude: f channel 1")


def test_a_patience_freeze_returns_to_the_best_trials_theta(tmp_path):
    # the model's gain is 2.2 × too small: every step overshoots, the error grows after trial 1
    J0 = milc.BlockToeplitz(_markov(), N)
    model = milc.BlockToeplitz(_markov() / 2.2, N)
    off = {"growth": None, "predicted_growth": None, "model": None, "patience": 2}
    c = milc.Campaign.create(tmp_path / "p.milc", model, BASIS, fs=FS, We=[1e6, 2e6], Wf=1e-9,
                             guards=off)  # fmt: skip
    plant = Plant(J0, c.spec)
    r = _ref()
    for _ in range(6):
        d = c.learn(plant.error(r, c.feedforward(r)), r)
        if d.action == "freeze":
            break
    assert d.action == "freeze" and d.reasons[0].startswith("patience")
    best = c.history[c.best]
    assert d.error_norm > 1.2 * best.error_norm
    np.testing.assert_array_equal(c.theta.values, best.theta_before)
    assert f"trial {best.trial}" in d.reasons[0]
    e = plant.error(r, c.feedforward(r))  # the machine runs the frozen best θ: its error
    assert milc.Campaign.open(c.path).learn(e, r).error_norm == pytest.approx(best.error_norm)


def test_the_applied_guard_compares_with_the_issued_feedforward_at_the_logs_precision(tmp_path):
    c, plant = _new(tmp_path)
    plant.noise = 1e-6
    r, out = _ref(), tmp_path / "ff.csv"
    f = np.zeros((N, 2))
    c.learn(Log(plant.error(r, f), r, f), out=out)
    f = _ff(out)
    r8 = milc.reference.Reference.from_samples(  # the machine logs r with 8 digits
        np.array([[float(f"{v:.8g}") for v in row] for row in r.pos]), FS, names=["x", "y"]
    )
    f6 = np.array([[float(f"{v:.6g}") for v in row] for row in f])  # and f with 6
    log = Log(plant.error(r, f), r8, f6)
    log.f_resolution = 0.5 * 10.0 ** (np.floor(np.log10(np.max(np.abs(f6), axis=0))) - 5)
    assert c.learn(log, out=out).action == "learn"
    stale = Log(plant.error(r, f), r8, f6 * (1 + 1e-4))  # a feedforward the campaign did not issue
    d = c.learn(stale, out=out)
    assert d.refused and d.reasons[0].startswith("applied: the trial's f channel 0 (x)")


def test_a_planar_stage_campaign_rides_out_a_knock(tmp_path):
    """The 3-axis planar stage (x, y in m, rz in rad; friction, a notched mode, a delay) with
    its exact J0: learning, a 60 N knock on X (rollback, step halved), the step recovering,
    the model guard never refusing; the feedforward files written beside the state."""
    from milc import families

    st = families.planar_stage(noise_std=(2e-8, 2e-8, 1e-7))
    n = 1500
    r, plant = st.reference(n), st.plant(seed=1)
    terms = {"m": "acc_{}", "c": "vel_{}", "fc": "sign(vel_{})"}  # mass, viscous, Coulomb
    rows = {"x": "fx", "y": "fy", "rz": "fz"}
    basis = {"columns": {k + a: {rows[a]: t.format(a)} for a in st.names
                         for k, t in terms.items()}}  # fmt: skip
    units = dict(zip(st.names, st.output_units, strict=True))
    e0 = plant.run(r, np.zeros((n, 3))).e
    c = milc.Campaign.create(tmp_path / "stage.milc", st.process_sensitivity(n), basis,
                             fs=st.fs, We=1 / np.max(np.abs(e0), axis=0) ** 2, Wf=1e-9,
                             units=units, guards={"amplitude": [250.0, 100.0, 5.0]})  # fmt: skip
    out = tmp_path / "stage.milc.ff.npz"  # beside the state, its name a prefix of this one's
    f = np.zeros((n, 3))
    for k in range(8):
        knock = np.zeros((n, 3))
        knock[300:350, 0] = 60.0 if k == 4 else 0.0
        d = c.learn(Log(plant.run(r, f + knock).e, r, f), out=out)
        assert not d.refused, d.reasons
        with np.load(out) as z:
            f = np.c_[z["fx"], z["fy"], z["fz"]]
    actions = [d.action for d in c.history]
    assert actions == ["learn"] * 4 + ["rollback"] + ["learn"] * 3
    gains = [d.model_gain for d in c.history if d.model_gain is not None]
    assert len(gains) >= 2 and all(abs(g - 1) < 0.1 for g in gains), gains
    assert c.step == 1.0 and "step 0.5 → 1" in c.history[-1].reasons[0]
    first, last = np.array(c.history[0].max_error), np.array(c.history[-1].max_error)
    assert np.all(last < 0.05 * first), (first, last)


def test_the_campaign_does_not_import_the_wire_bonder():
    from test_layout import _imports, _modules

    mods = _modules()
    ours = {k: p for k, p in mods.items() if k.startswith(("milc._campaign", "milc._campaign_cli"))}
    assert "milc._campaign._policy" in ours
    for name, path in ours.items():
        assert not any(m.startswith("milc.wirebonder") for m in _imports(name, path, set(mods))), (
            name
        )
