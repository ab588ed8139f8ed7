"""Nothing lost, whatever fails: the decision and its feedforward commit together, the files
a campaign writes are the ones it may write, a log is learnt once, hand-edited or huge state
files are refused, and the trial-log readers (CSV, MDF4, TDMS) check what they read."""

from __future__ import annotations

import json
import os
import sys
import zipfile

import numpy as np
import pytest
from click.testing import CliRunner
from test_campaign import FS, N, _new, _ref

import milc
from milc import _store
from milc import io as mio
from milc.cli import main

HEADER = "t,r_x,r_y,y_x,y_y"


def _log(path, r, e, t=None, fmt="%.17g"):
    """A logged trial: t, r, y = r − e as CSV."""
    t = np.arange(N) / FS if t is None else t
    np.savetxt(path, np.c_[t, r.pos, r.pos - e], delimiter=",", header=HEADER, comments="",
               fmt=fmt)  # fmt: skip
    return path


def _learn(*args):
    return CliRunner().invoke(main, ["campaign", "learn", *map(str, args)])


@pytest.fixture
def campaign(tmp_path):
    c, plant = _new(tmp_path)
    plant.noise = 1e-6
    return c, plant, _ref()


def test_a_failed_feedforward_write_records_nothing(campaign, tmp_path, monkeypatch):
    c, plant, r = campaign
    log = _log(tmp_path / "t0.csv", r, plant.error(r, c.feedforward(r)))
    res = _learn(c.path, log, "--out", tmp_path / "missing" / "ff.csv")
    assert res.exit_code == 2 and "does not exist" in res.output
    assert milc.Campaign.open(c.path).history == ()

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(milc._campaign._facade, "prepare_atomic", full)
    with pytest.raises(OSError, match="No space"):
        c.learn(mio.read_trial(log, fs=FS), out=tmp_path / "ff.csv")
    assert milc.Campaign.open(c.path).history == () and not (tmp_path / "ff.csv").exists()


def test_a_kill_between_decision_and_feedforward_is_completed_on_the_next_open(
    campaign, tmp_path, monkeypatch
):
    c, plant, r = campaign
    out = tmp_path / "ff.csv"

    class Killed(BaseException):
        pass

    def killed(prepared):
        raise Killed  # the process dies after the decision is saved, before the rename

    monkeypatch.setattr(milc._campaign._facade, "commit_atomic", killed)
    with pytest.raises(Killed):
        c.learn(plant.error(r, c.feedforward(r)), r, out=out)
    monkeypatch.undo()
    c2 = milc.Campaign.open(c.path)
    assert len(c2.history) == 1 and c2.issued is not None and c2.issued.pending
    assert "pending" in c2.summary() and not out.exists()
    f = c2.issued.f
    trial = type("Log", (), {"e": plant.error(r, f), "f": f, "reference": r})()
    d = c2.learn(trial, out=out)  # completes the write first, then learns the trial run with it
    assert d.action == "learn" and not c2.issued.pending
    np.testing.assert_array_equal(np.loadtxt(out, delimiter=",", skiprows=1)[:, 1:],
                                  c2.feedforward(r))  # fmt: skip


def test_out_may_not_be_the_log_the_state_or_a_special_file(campaign, tmp_path):
    c, plant, r = campaign
    log = _log(tmp_path / "t0.csv", r, plant.error(r, c.feedforward(r)))
    before = log.read_bytes(), c.path.read_bytes()
    for bad in (log, c.path):
        res = _learn(c.path, log, "--out", bad)
        assert res.exit_code == 2 and "which the campaign reads" in res.output, res.output
    assert (log.read_bytes(), c.path.read_bytes()) == before
    fifo = tmp_path / "ff.fifo"
    os.mkfifo(fifo)
    res = _learn(c.path, log, "--out", fifo)
    assert res.exit_code == 2 and "not a regular file" in res.output
    assert fifo.is_fifo() and milc.Campaign.open(c.path).history == ()
    # a symbolic link to the state: written through, the link stays a link
    link = tmp_path / "link.milc"
    link.symlink_to(c.path)
    res = _learn(link, log, "--out", tmp_path / "ff.csv")
    assert res.exit_code == 0, res.output
    assert link.is_symlink() and len(milc.Campaign.open(c.path).history) == 1


def test_a_log_is_learnt_once(campaign, tmp_path):
    c, plant, r = campaign
    log = _log(tmp_path / "t0.csv", r, plant.error(r, c.feedforward(r)))
    out = tmp_path / "ff.csv"
    assert _learn(c.path, log, "--out", out).exit_code == 0
    res = _learn(c.path, log, "--out", out)  # the second of two concurrent learns of one log
    assert res.exit_code == 3 and "already learnt" in res.output
    h = milc.Campaign.open(c.path).history
    assert [d.action for d in h] == ["learn", "refuse"] and h[1].theta_after == h[0].theta_after


def test_a_campaign_recreated_by_another_process_is_reread(campaign, tmp_path):
    c, plant, r = campaign
    old = milc.Campaign.open(c.path)
    old.basis(r)  # cached
    other = {"columns": {"mx": {"x": "acc_x"}, "my": {"y": "acc_y"}}}
    milc.Campaign.create(c.path, c.model, other, fs=FS, overwrite=True)
    d = old.learn(plant.error(r, c.feedforward(r)), r)
    assert old.names == ("mx", "my") and len(d.theta_after) == 2


def test_lock_timeout_must_be_finite(campaign, tmp_path):
    c, plant, r = campaign
    for bad in (float("nan"), float("inf"), -1.0):
        with pytest.raises(ValueError, match="lock_timeout"):
            milc.Campaign.open(c.path, lock_timeout=bad)
    log = _log(tmp_path / "t0.csv", r, plant.error(r, c.feedforward(r)))
    res = _learn(c.path, log, "--out", tmp_path / "ff.csv", "--lock-timeout", "nan")
    assert res.exit_code == 2 and "lock_timeout" in res.output


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda m: m["policy"].__setitem__("best", 999), "policy.best"),
        (lambda m: m.__setitem__("schema", True), "schema True"),
        (lambda m: m["policy"].__setitem__("step", -1), "policy.step"),
        (lambda m: m["guards"].__setitem__("amplitude", "x"), "amplitude"),
        (lambda m: m["history"][0].__setitem__("action", "teleport"), "decision.action"),
        (lambda m: m["history"][0].__setitem__("theta_after", [1.0]), "history"),
        (lambda m: m["model"].__setitem__("n", 0), "model.n"),
    ],
)
def test_hand_edited_states_are_checked_on_open(campaign, edit, match):
    c, plant, r = campaign
    c.learn(plant.error(r, c.feedforward(r)), r)
    m, arrays = _store.read_store(c.path)
    edit(m)
    _store.write_store(c.path, m, arrays)  # with recomputed checksums
    with pytest.raises(milc.CampaignFileError, match=match):
        milc.Campaign.open(c.path)


def test_a_huge_state_file_is_refused_before_it_is_read(tmp_path):
    big = tmp_path / "big.milc"
    with open(big, "wb") as fh:
        fh.truncate(_store.MAX_BYTES + 1)  # sparse: nothing is written
    with pytest.raises(milc.CampaignFileError, match="larger than any milc file"):
        milc.Campaign.open(big)


def test_init_parses_every_basis_term(tmp_path):
    np.savez(tmp_path / "model.npz", markov=0.5 ** np.arange(1, 30), fs=FS, n=N)
    for term, match in (("acc_x +", "acc_x +"), ("sgn(vel_x)", "sgn")):
        (tmp_path / "b.toml").write_text(f'[columns]\nm = {{x = "{term}"}}\n')
        res = CliRunner().invoke(main, ["campaign", "init", str(tmp_path / "s.milc"), "--model",
                                        str(tmp_path / "model.npz"), "--basis",
                                        str(tmp_path / "b.toml")])  # fmt: skip
        assert res.exit_code == 2 and match in res.output, res.output
        assert not (tmp_path / "s.milc").exists()


def test_an_acausal_model_without_its_start_is_refused(tmp_path):
    lags = np.arange(-20, 21)
    h = 0.3 * 0.7 ** np.abs(lags)  # a zero-phase response: half of it at negative lags
    np.savez(tmp_path / "m.npz", markov=h, fs=FS, n=N)
    (tmp_path / "b.toml").write_text('[columns]\nm = {x = "acc_x"}\n')
    args = ["--model", str(tmp_path / "m.npz"), "--basis", str(tmp_path / "b.toml")]
    res = CliRunner().invoke(main, ["campaign", "init", str(tmp_path / "s.milc"), *args])
    assert res.exit_code == 2 and "no 'start' given" in res.output and "start" in res.output
    np.savez(tmp_path / "m.npz", markov=h, fs=FS, n=N, start=-20)
    res = CliRunner().invoke(main, ["campaign", "init", str(tmp_path / "s.milc"), *args])
    assert res.exit_code == 0, res.output
    assert milc.Campaign.open(tmp_path / "s.milc").model.start == -20


def test_huge_errors_are_recorded_or_refused_never_a_json_error(campaign):
    c, plant, r = campaign
    d = c.learn(np.full((N, 2), 1e154), r)
    assert np.isfinite(d.error_norm) and milc.Campaign.open(c.path).history[-1] == d
    d = c.learn(np.full((N, 2), 1e306), r)
    assert d.refused and d.reasons[0].startswith("finite: ‖e‖_We overflows")
    assert milc.Campaign.open(c.path).history[-1] == d


def test_a_clock_drift_below_the_tolerance_is_the_campaigns_rate(campaign, tmp_path):
    c, plant, r = campaign
    e = plant.error(r, c.feedforward(r))
    log = _log(tmp_path / "t0.csv", r, e, t=np.arange(N) / (FS * (1 + 1e-9)))
    assert mio.read_trial(log, fs=FS).fs == FS
    assert _learn(c.path, log, "--out", tmp_path / "ff.csv").exit_code == 0
    log = _log(tmp_path / "t1.csv", r, e, t=np.arange(N) / (FS * (1 + 1e-4)))
    res = _learn(c.path, log, "--out", tmp_path / "ff.csv")
    assert res.exit_code == 2 and "sample rate 1000.1 Hz differs from the expected 1000 Hz" in (
        res.output
    )


def test_a_float32_time_column_is_on_its_grid(tmp_path):
    t = (np.arange(3000) / FS + 2.0).astype(np.float32)  # 2 s in: float32 steps jitter by 1e-4
    np.savez(tmp_path / "t.npz", t=t, r_x=np.zeros(3000), y_x=np.zeros(3000))
    assert mio.read_trial(tmp_path / "t.npz", fs=FS).fs == FS


def test_values_are_checked_finite_after_unit_scaling(tmp_path):
    path = tmp_path / "t.csv"
    np.savetxt(path, np.c_[np.arange(N) / FS, np.zeros(N), np.zeros(N), np.full(N, 1e10)],
               delimiter=",", header="t,r_x,y_x,f_x", comments="")  # fmt: skip
    m = {"time": "t", "axes": {"x": {"r": "r_x", "y": "y_x", "f": "f_x", "f_unit": 1e300}}}
    with pytest.raises(mio.TrialLogError, match="'f_x', sample 0: inf is not finite after scal"):
        mio.read_trial(path, m)


def _columns() -> dict[str, np.ndarray]:
    t = np.arange(N) / FS
    return {"r_x": np.sin(t), "y_x": np.sin(t) - 1e-6 * np.cos(t), "f_x": 0.1 * t}


def test_mdf4_and_tdms_logs_read_as_the_csv_does(tmp_path):
    asammdf = pytest.importorskip("asammdf")
    nptdms = pytest.importorskip("nptdms")
    cols = _columns()
    t = np.arange(N) / FS
    np.savetxt(tmp_path / "t.csv", np.column_stack([t, *cols.values()]), delimiter=",",
               comments="",
               header="t," + ",".join(cols), fmt="%.17g")  # fmt: skip
    want = mio.read_trial(tmp_path / "t.csv")
    mdf = asammdf.MDF(version="4.10")
    mdf.append([asammdf.Signal(v, t, name=k) for k, v in cols.items()])
    mdf.save(tmp_path / "t.mf4", overwrite=True)
    with nptdms.TdmsWriter(tmp_path / "t.tdms") as w:
        w.write_segment([nptdms.ChannelObject("trial", k, v, properties={"wf_increment": 1 / FS})
                         for k, v in cols.items()])  # fmt: skip
    for path in (tmp_path / "t.mf4", tmp_path / "t.tdms"):
        got = mio.read_trial(path, fs=FS)
        assert got.fs == FS and got.axes == ("x",), path
        for k in ("r", "e", "y", "f"):
            np.testing.assert_array_equal(getattr(got, k), getattr(want, k), err_msg=str(path))
    got = mio.read_trial(
        tmp_path / "t.tdms", {"fs": FS, "axes": {"x": {"r": "trial/r_x", "y": "trial/y_x"}}}
    )
    np.testing.assert_array_equal(got.e, want.e)


@pytest.mark.parametrize(("suffix", "extra"), [(".mf4", "mdf"), (".tdms", "tdms"), (".h5", "hdf5")])
def test_a_missing_extra_is_named(tmp_path, monkeypatch, suffix, extra):
    module = mio.OPTIONAL[extra][0]
    monkeypatch.setitem(sys.modules, module, None)  # import fails as when not installed
    (tmp_path / f"t{suffix}").write_bytes(b"\0" * 64)
    with pytest.raises(mio.TrialLogError, match=rf"pip install milc-ilc\[{extra}\]"):
        mio.read_trial(tmp_path / f"t{suffix}")


def test_the_manifest_records_machine_trials_and_the_issued_feedforward(campaign, tmp_path):
    c, plant, r = campaign
    c.learn(plant.error(r, c.feedforward(r)), r, out=tmp_path / "ff.npz")
    with zipfile.ZipFile(c.path) as z:
        m = json.loads(z.read("manifest.json"))
    assert m["schema"] == milc._campaign.SCHEMA and m["history"][0]["trial"] == 0
    assert m["issued"]["out"] == str(tmp_path / "ff.npz") and not m["issued"]["pending"]
