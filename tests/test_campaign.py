"""milc.Campaign: persistence, guards and their decisions, against a dense reference of
(II.13)–(II.14); damaged files; crashes (SIGKILL) during learn; concurrent learners."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mutations import mutate

import milc
from dense import basis_update, lift, toeplitz_dense, weight_matrix
from milc import _store
from milc import reference as R

N, FS = 200, 1000.0
BASIS = {"columns": {"mx": {"x": "acc_x"}, "kvx": {"x": "vel_x"}, "my": {"y": "acc_y"}}}
TRUE = np.array([2.0, 0.3, 1.5])


def _markov() -> np.ndarray:
    h = np.zeros((2, 2, 30))
    h[0, 0] = 0.5 ** np.arange(1, 31)
    h[1, 1] = 0.6 ** np.arange(1, 31)
    h[0, 1] = 0.05 * 0.4 ** np.arange(1, 31)
    return h


def _ref(scale: float = 1.0) -> R.Reference:
    return R.point_to_point([0.01 * scale, 0.02], 0.05, 0.02, N, FS, names=["x", "y"])


class Plant:
    """e = S r − J0 f with S r = J0 Ψ θ_true: learning θ_true cancels the error."""

    def __init__(self, J: milc.BlockToeplitz, spec: milc.BasisSpec, noise: float = 0.0):
        self.J, self.spec, self.noise = J, spec, noise
        self.rng = np.random.default_rng(0)

    def error(self, r: R.Reference, f: np.ndarray) -> np.ndarray:
        e = self.J.apply(self.spec.evaluate(r).feedforward(TRUE) - f)
        return e + self.noise * self.rng.standard_normal(e.shape)


def _new(tmp_path, name="c.milc", **kw):
    J = milc.BlockToeplitz(_markov(), N)
    kw.setdefault("We", [1e6, 2e6])
    kw.setdefault("Wf", 1e-9)
    c = milc.Campaign.create(tmp_path / name, J, BASIS, fs=FS, **kw)
    return c, Plant(J, c.spec)


def test_learn_is_the_dense_update_and_persists(tmp_path):
    c, plant = _new(tmp_path)
    plant.noise = 1e-5
    r = _ref()
    Jd = toeplitz_dense(_markov(), N)
    Psi = c.spec.evaluate(r).lifted()
    We, Wf = weight_matrix([1e6, 2e6], N, 2), weight_matrix(1e-9, N, 2)
    theta = np.zeros(3)
    for _ in range(3):
        e = plant.error(r, c.feedforward(r))
        d = c.learn(e, r)
        want = basis_update(Jd, Psi, We, Wf, 0 * Wf, theta, lift(e))
        np.testing.assert_allclose(c.theta.values, want, rtol=1e-9, atol=1e-12)
        theta = want
        assert d.action == "learn" and d.theta_before != d.theta_after
    c2 = milc.Campaign.open(c.path)
    assert c2.theta == c.theta and c2.history == c.history
    assert c2.names == ("mx", "kvx", "my") and c2.fs == FS and c2.n == N
    np.testing.assert_array_equal(c2.model.markov, _markov())
    np.testing.assert_allclose(c2.theta.values, TRUE, rtol=1e-3)


def test_file_format_is_readable_without_milc(tmp_path):
    c, plant = _new(tmp_path)
    c.learn(plant.error(_ref(), c.feedforward(_ref())), _ref())
    with zipfile.ZipFile(c.path) as z:
        m = json.loads(z.read("manifest.json"))
        import io

        theta = np.load(io.BytesIO(z.read("theta.npy")))
    assert m["format"] == "milc-campaign" and m["schema"] == milc._campaign.SCHEMA
    assert m["names"] == ["mx", "kvx", "my"] and len(m["history"]) == 1
    assert theta.shape == (2, 3) and m["guards"]["growth"] == 2.0
    assert set(m["checksums"]) == {"markov.npy", "theta.npy", "We.npy", "Wf.npy", "Wdf.npy",
                                   "previous_e.npy"}  # fmt: skip


def test_create_refuses_to_overwrite_and_checks_arguments(tmp_path):
    c, _ = _new(tmp_path)
    with pytest.raises(FileExistsError):
        _new(tmp_path)
    with pytest.raises(TypeError, match="model"):
        milc.Campaign.create(tmp_path / "x.milc", np.ones(3), BASIS, fs=FS)
    with pytest.raises(ValueError, match="fs"):
        milc.Campaign.create(tmp_path / "x.milc", c.model, BASIS, fs=-1.0)
    with pytest.raises(ValueError, match="guards.amplitude"):
        _new(tmp_path, "y.milc", guards={"amplitude": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match="unknown settings"):
        _new(tmp_path, "y.milc", guards={"amplitud": 1.0})
    with pytest.raises(ValueError, match="shrink"):
        milc.Guards(shrink=1.5)
    with pytest.raises(TypeError, match="patience"):
        milc.Guards(patience=1.5)
    with pytest.raises(ValueError, match="e: expected shape"):
        c.learn(np.zeros((N, 3)), _ref())
    with pytest.raises(ValueError, match="samples"):
        c.learn(np.zeros((N, 2)), R.point_to_point([0.01, 0.02], 0.05, 0.0, N + 1, FS))
    with pytest.raises(ValueError, match="sample rate"):
        c.learn(np.zeros((N, 2)), R.point_to_point([0.01, 0.02], 0.05, 0.0, N, 2 * FS))
    assert c.history == () and milc.Campaign.open(c.path).history == ()


def test_preset_basis_and_theta0(tmp_path):
    wb = milc.wirebonder.WireBonder()
    J = wb.process_sensitivity(300).block_diagonal()
    names = milc.wirebonder.basis_names("psi1")
    theta0 = dict.fromkeys(names, 0.0) | {"I": 1e-4}
    c = milc.Campaign.create(tmp_path / "wb.milc", J, "psi1", fs=wb.fs, theta0=theta0)
    c = milc.Campaign.open(c.path)
    assert c.preset == "psi1" and c.names == names and c.theta["I"] == 1e-4
    with pytest.raises(ValueError, match="missing"):
        milc.Campaign.create(tmp_path / "x.milc", J, "psi1", fs=wb.fs, theta0={"I": 1.0})


def test_nonfinite_trial_is_refused_and_recorded(tmp_path):
    c, plant = _new(tmp_path)
    r = _ref()
    e = plant.error(r, c.feedforward(r))
    e[17, 1] = np.nan
    d = c.learn(e, r)
    assert d.refused and "channel 1, sample 17" in d.reasons[0]
    assert np.array_equal(c.theta.values, np.zeros(3))
    assert milc.Campaign.open(c.path).history[-1].action == "refuse"


def test_a_trial_run_with_another_feedforward_is_refused(tmp_path):
    c, plant = _new(tmp_path)
    plant.noise = 1e-5
    r = _ref()
    c.learn(plant.error(r, c.feedforward(r)), r)
    f = c.feedforward(r)
    stale = np.zeros_like(f)  # the machine ran the previous (zero) feedforward file
    trial = type("Log", (), {"e": plant.error(r, stale), "f": stale, "reference": r})()
    d = c.learn(trial)
    assert d.refused and d.reasons[0].startswith("applied: the trial's f channel 0 (x)")
    assert d.theta_after == d.theta_before
    trial.f, trial.e = f * (1 + 1e-9), plant.error(r, f)  # logged with rounding: accepted
    assert c.learn(trial).action == "learn"


def test_amplitude_and_slew_limits_refuse_the_step(tmp_path):
    c, plant = _new(tmp_path, guards={"amplitude": [1e3, 1e-6]})
    r = _ref()
    d = c.learn(plant.error(r, c.feedforward(r)), r)
    assert d.refused and d.reasons[-1].startswith("amplitude: f channel 1 (y)")
    assert np.array_equal(c.theta.values, np.zeros(3))
    with pytest.raises(milc.GuardError, match="amplitude"):
        c.feedforward(r, theta=TRUE)
    c2, plant2 = _new(tmp_path, "s.milc", guards={"slew": 1e-3})
    d = c2.learn(plant2.error(r, c2.feedforward(r)), r)
    assert d.refused and d.reasons[-1].startswith("slew: f channel 0 (x)")


def test_predicted_growth_refuses(tmp_path):
    # θ0 at the truth and a heavy Wf: the law pulls θ towards 0, the model forecasts growth
    c, plant = _new(tmp_path, theta0=TRUE, Wf=1e3)
    r = _ref()
    d = c.learn(plant.error(r, c.feedforward(r)) + 1e-6, r)
    assert d.refused and d.reasons[0].startswith("predicted growth")
    assert d.predicted_norm is not None and d.error_norm is not None
    assert d.predicted_norm > 1.05 * d.error_norm
    assert np.array_equal(c.theta.values, TRUE)


def test_measured_growth_rolls_back_and_halves_the_step(tmp_path):
    c, plant = _new(tmp_path)
    r = _ref()
    c.learn(plant.error(r, c.feedforward(r)), r)  # trial 0: best so far
    good = c.theta.values.copy()
    c.learn(plant.error(r, c.feedforward(r)), r)  # trial 1: much better, now the best
    bad = plant.error(r, c.feedforward(r)) + 1.0  # a trial far worse than the best
    d = c.learn(bad, r)
    assert d.action == "rollback" and "rolled back to trial 1" in d.reasons[0]
    assert np.array_equal(c.theta.values, good) and c.step == 0.5
    theta = c.theta.values.copy()
    e = plant.error(r, c.feedforward(r))
    full = c.learner.update(theta, e, c.basis(r))
    c.learn(e, r)
    np.testing.assert_allclose(c.theta.values, theta + 0.5 * (full - theta), rtol=1e-14)
    assert milc.Campaign.open(c.path).step == 0.5


def test_freeze_within_tolerance_and_resume_on_a_new_task(tmp_path):
    c, plant = _new(tmp_path, guards={"tolerance": 1e-9, "patience": None})
    r = _ref()
    for _ in range(4):
        d = c.learn(plant.error(r, c.feedforward(r)), r)
    first = next(h for h in c.history if h.action == "freeze")
    assert d.action == "freeze" and c.frozen and first.reasons[0].startswith("tolerance")
    d = c.learn(plant.error(r, c.feedforward(r)), r)
    assert d.action == "freeze" and d.theta_after == d.theta_before
    r2 = _ref(1.3)
    d = c.learn(plant.error(r2, c.feedforward(r2)) + 1e-7, r2)
    assert d.reasons[0] == "new task: learning resumes" and d.action == "learn"


def test_freeze_when_not_improving(tmp_path):
    c, plant = _new(tmp_path, guards={"patience": 2})
    plant.noise = 1e-4  # the error floor: no progress after the first steps
    r = _ref()
    actions = [c.learn(plant.error(r, c.feedforward(r)), r).action for _ in range(6)]
    assert actions[-1] == "freeze" and actions[0] == "learn"
    assert "patience" in c.history[actions.index("freeze")].reasons[0]


def test_rollback_restores(tmp_path):
    c, plant = _new(tmp_path)
    r = _ref()
    thetas = []
    for _ in range(3):
        thetas.append(c.theta.values.copy())
        c.learn(plant.error(r, c.feedforward(r)), r)
    d = c.rollback(1)
    assert d.action == "restore" and np.array_equal(c.theta.values, thetas[1])
    assert np.array_equal(milc.Campaign.open(c.path).theta.values, thetas[1])
    with pytest.raises(ValueError, match="k: expected a decision"):
        c.rollback(9)
    with pytest.raises(TypeError):
        c.rollback("1")  # type: ignore[arg-type]
    c.rollback()  # the best trial's
    assert np.array_equal(c.theta.values, thetas[c.best or 0])


# -- damaged and old files ------------------------------------------------------------------
def test_truncated_and_bit_flipped_files_give_a_clear_error(tmp_path):
    c, plant = _new(tmp_path)
    c.learn(plant.error(_ref(), c.feedforward(_ref())), _ref())
    raw = c.path.read_bytes()
    bad = tmp_path / "bad.milc"
    rng = np.random.default_rng(1)
    cuts = [0, 1, 10, len(raw) // 2, len(raw) - 1, *rng.integers(0, len(raw), 10)]
    flips = rng.integers(0, len(raw), 60)
    cases = [raw[:k] for k in cuts]
    cases += [raw[:k] + bytes([raw[k] ^ (1 << int(k % 8))]) + raw[k + 1 :] for k in flips]
    for data in cases:
        bad.write_bytes(data)
        try:
            milc.Campaign.open(bad)
        except milc.CampaignFileError as exc:
            assert str(bad) in str(exc)
        # a flip in a part of the archive nothing reads (e.g. a timestamp) may go unnoticed:
        # then the campaign is the original one
        else:
            assert milc.Campaign.open(bad).history == c.history
    with pytest.raises(milc.CampaignFileError, match="no such file"):
        milc.Campaign.open(tmp_path / "missing.milc")


def test_a_failed_write_changes_nothing(tmp_path, monkeypatch):
    c, plant = _new(tmp_path)
    r = _ref()
    before = c.path.read_bytes()

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(milc._campaign._facade, "write_store", full_disk)
    with pytest.raises(OSError, match="No space"):
        c.learn(plant.error(r, c.feedforward(r)), r)
    assert c.history == () and c.path.read_bytes() == before


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(data=st.data())
def test_campaign_reader_fuzzed(tmp_path, data):
    """Any cut, flip or splice of a campaign file: the campaign, or a CampaignFileError."""
    path = tmp_path / "f.milc"
    if not _FUZZ_SOURCE:
        c, plant = _new(tmp_path, "src.milc")
        c.learn(plant.error(_ref(), c.feedforward(_ref())), _ref())
        _FUZZ_SOURCE.append((c.path.read_bytes(), c.history))
    raw, history = _FUZZ_SOURCE[0]
    mutated = mutate(raw, data)
    path.write_bytes(mutated)
    try:
        opened = milc.Campaign.open(path)
    except milc.CampaignFileError as exc:
        assert str(path) in str(exc)
    else:
        assert opened.history == history


_FUZZ_SOURCE: list[tuple[bytes, tuple[milc.Decision, ...]]] = []


def _write_schema_1(path, markov, spec, names, thetas, history):
    """A campaign as schema 1 wrote it: no guards and no policy state."""
    manifest = {
        "format": "milc-campaign", "schema": 1, "milc_version": "0.0.1", "created": "",
        "model": {"kind": "markov", "n": N, "start": 0, "fs": FS},
        "learner": {"unexcited": "freeze", "rtol": 1e-8},
        "basis": {"preset": None, "spec": spec.to_dict()}, "names": list(names),
        "units": {}, "history": history,
    }  # fmt: skip
    arrays = {"markov": markov, "theta": thetas, "We": np.array([1e6, 2e6]),
              "Wf": np.array(1e-9), "Wdf": np.array(0.0)}  # fmt: skip
    _store.write_store(path, manifest, arrays)


def test_schema_1_is_migrated(tmp_path):
    c, plant = _new(tmp_path)
    r = _ref()
    c.learn(plant.error(r, c.feedforward(r)), r)
    h = c.history[0].to_dict()
    for k in ("step", "task", "predicted_norm"):
        del h[k]
    thetas = np.array([np.zeros(3), c.history[0].theta_after])
    old = tmp_path / "old.milc"
    _write_schema_1(old, _markov(), c.spec, c.names, thetas, [h])
    c1 = milc.Campaign.open(old)
    assert c1.guards == milc.Guards() and c1.step == 1.0 and not c1.frozen
    assert c1.theta == c.theta and c1.history[0].action == "learn"
    c1.learn(plant.error(r, c1.feedforward(r)), r)  # learns on and writes schema 2
    with zipfile.ZipFile(old) as z:
        assert json.loads(z.read("manifest.json"))["schema"] == milc._campaign.SCHEMA
    future = tmp_path / "future.milc"
    m, a = _store.read_store(c.path)
    m["schema"] = 99
    _store.write_store(future, m, a)
    with pytest.raises(milc.CampaignFileError, match="schema 99"):
        milc.Campaign.open(future)


# -- crashes and concurrency ---------------------------------------------------------------
def test_sigkill_during_learn_leaves_a_campaign_that_opens(tmp_path):
    c, plant = _new(tmp_path)
    r = _ref()
    e = plant.error(r, c.feedforward(r))
    np.save(tmp_path / "e.npy", e)
    kills, seen = 25, set()
    rng = np.random.default_rng(2)
    before = 0
    # the kills are spread over a few open + learn cycles as long as they take on this machine
    # now (under load they take longer: fixed delays would all land before the first write);
    # while kills find no new decision the spread doubles, to 64 cycles (a forked child under
    # load is slower than the probe), and the kills go on until they landed at three points or 80
    probe = tmp_path / "probe" / c.path.name
    probe.parent.mkdir()
    shutil.copy(c.path, probe)
    t0 = time.perf_counter()
    milc.Campaign.open(probe).learn(e, r)
    cycle = time.perf_counter() - t0
    spread, stalled = 4 * cycle, 0
    for k in range(80):
        if k >= kills and len(seen) >= 3:
            break
        with warnings.catch_warnings():  # Python >= 3.12 warns on fork with threads alive:
            warnings.simplefilter("ignore", DeprecationWarning)  # the child only learns, then
            pid = os.fork()  # is killed; a deadlock there would end the same way
        if pid == 0:  # pragma: no cover - the child learns until it is killed
            try:
                cc = milc.Campaign.open(c.path)
                while True:
                    cc.learn(e, r)
            finally:
                os._exit(1)
        time.sleep(float(rng.uniform(0.0, spread)))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        now = milc.Campaign.open(c.path)  # old or new state, never broken
        assert len(now.history) >= before
        stalled = stalled + 1 if len(now.history) == before else 0
        if stalled >= 3:
            spread, stalled = min(2 * spread, 64 * cycle), 0
        before = len(now.history)
        seen.add(before)
    assert len(seen) >= 3  # the kills landed at different points of the campaign
    final = milc.Campaign.open(c.path)
    final.learn(e, r)  # and it learns on, cleaning up a killed writer's temporary file
    assert not list(tmp_path.glob(".c.milc.*.tmp"))


_LEARN = textwrap.dedent(
    """
    import sys, numpy as np, milc
    r = milc.reference.point_to_point([0.01, 0.02], 0.05, 0.02, {N}, {FS}, names=["x", "y"])
    c = milc.Campaign.open(sys.argv[1], lock_timeout=float(sys.argv[2]))
    try:
        d = c.learn(np.load(sys.argv[3]), r)
    except TimeoutError as exc:
        print(exc, file=sys.stderr)
        sys.exit(4)
    print(d.action)
    """
).format(N=N, FS=FS)


def test_concurrent_learns_wait_or_fail_cleanly(tmp_path):
    c, plant = _new(tmp_path)
    r = _ref()
    np.save(tmp_path / "e.npy", plant.error(r, c.feedforward(r)))
    args = [sys.executable, "-c", _LEARN, str(c.path)]
    with _store.file_lock(c.path, 1.0):  # another learner holds the campaign
        busy = subprocess.run([*args, "0.3", str(tmp_path / "e.npy")], capture_output=True,
                              text=True, timeout=60)  # fmt: skip
    assert busy.returncode == 4 and "another process is learning" in busy.stderr
    assert milc.Campaign.open(c.path).history == ()
    procs = [subprocess.Popen([*args, "30", str(tmp_path / "e.npy")], stdout=subprocess.PIPE,
                              text=True) for _ in range(2)]  # fmt: skip
    outs = [p.communicate(timeout=60)[0].strip() for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    h = milc.Campaign.open(c.path).history
    assert len(h) == 2 and sorted(outs) == sorted(d.action for d in h)
    assert h[1].theta_before == h[0].theta_after  # the second learnt on the first's state


# -- the in-memory loop ---------------------------------------------------------------------
def test_campaign_on_the_wire_bonder_equals_the_in_memory_loop(tmp_path):
    wb = milc.wirebonder.WireBonder(fidelity="realistic")
    n = 800
    r = R.point_to_point([3e-3, 4e-3, -2e-3], [0.02, 0.025, 0.01], [0.01, 0.01, 0.02], n,
                         wb.fs, initial=[0, 0, wb.equilibrium_z()])  # fmt: skip
    J = wb.process_sensitivity(n).block_diagonal()
    We, Wf, _ = milc.wirebonder.paper_weights(wb, r)
    off = {"growth": None, "patience": None, "predicted_growth": None}
    c = milc.Campaign.create(tmp_path / "wb.milc", J, {"preset": "psi3", "shift": 0.5 + wb.delay},
                             fs=wb.fs, We=We, Wf=Wf, guards=off)  # fmt: skip
    learner = milc.BasisILC(J, We, Wf)
    ref = R.Reference.from_samples(r.pos, wb.fs)
    psi = milc.wirebonder.basis("psi3", ref, shift=0.5 + wb.delay)
    theta = np.zeros(psi.ntheta)
    plant_a, plant_b = (milc.wirebonder.WireBonder(fidelity="realistic") for _ in range(2))
    for _ in range(10):
        e_a = plant_a.run(r, psi.feedforward(theta)).e
        theta = learner.update(theta, e_a, psi)
        c = milc.Campaign.open(c.path)  # as a fresh process would
        trial = plant_b.run(r, c.feedforward(ref))
        assert c.learn(trial).action == "learn"
    np.testing.assert_allclose(milc.Campaign.open(c.path).theta.values, theta, rtol=0, atol=1e-12)


def test_the_guides_name_the_current_schema():
    """The campaign guide's and the fleet guide's schema number is the one milc writes, and
    every older schema has its migration."""
    import re
    from pathlib import Path

    docs = Path(__file__).resolve().parents[1] / "docs" / "guide"
    text = " ".join((docs / "campaigns.md").read_text(encoding="utf-8").split())
    shown = re.findall(r"the schema version \((\d+)\)", text)
    assert shown == [str(milc._campaign.SCHEMA)], shown
    fleet = " ".join((docs / "fleet.md").read_text(encoding="utf-8").split())
    assert re.findall(r"campaign file, schema (\d+)", fleet) == [str(milc._campaign.SCHEMA)]
    assert sorted(milc._campaign.MIGRATIONS) == list(range(1, milc._campaign.SCHEMA))
    for k in range(1, milc._campaign.SCHEMA):
        assert f"schema {k} " in text, k
