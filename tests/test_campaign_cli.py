"""``milc campaign``: a campaign driven only through files and the command line equals the
in-memory loop; exit codes 0 / 2 / 3 / 4, and a refused feedforward is never written."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

import milc
from milc import _store
from milc import reference as R
from milc import wirebonder as W
from milc.cli import main

N = 800
HEADER = "t,r_x,r_y,r_z,y_x,y_y,y_z,f_x,f_y,f_z"
WE, WF = 1 / np.array([7e-5, 6e-5, 1e-4]) ** 2, 4e-4 / np.array([57.0, 27.0, 0.3]) ** 2


def _task(wb: W.WireBonder, scale: float = 1.0) -> R.Reference:
    z0 = wb.equilibrium_z()
    return R.point_to_point([3e-3 * scale, 4e-3, -2e-3], [0.02, 0.025, 0.01],
                            [0.01, 0.01, 0.02], N, wb.fs, initial=[0, 0, z0])  # fmt: skip


def _log(path, tr) -> None:
    """The controller's log of a trial: t, r, y, f as CSV, every digit kept."""
    np.savetxt(path, np.c_[tr.t, tr.r, tr.y, tr.f], delimiter=",", header=HEADER,
               comments="", fmt="%.17g")  # fmt: skip


def _ff(path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1)[:, 1:]


@pytest.fixture
def files(tmp_path):
    wb = W.WireBonder(fidelity="realistic")
    np.savez(tmp_path / "model.npz", markov=wb.process_sensitivity(N).block_diagonal().markov,
             fs=wb.fs, n=N)  # fmt: skip
    (tmp_path / "basis.toml").write_text('preset = "psi3"\nshift = 1.2\n')
    we, wf = (", ".join(repr(float(v)) for v in w) for w in (WE, WF))
    (tmp_path / "learn.toml").write_text(
        f"We = [{we}]\nWf = [{wf}]\n"
        "[guards]\ngrowth = false\npatience = false\npredicted_growth = false\n"
    )
    return tmp_path


def _init(runner, d, *extra):
    args = ["--model", str(d / "model.npz"), "--basis", str(d / "basis.toml"), *extra]
    res = runner.invoke(main, ["campaign", "init", str(d / "s.milc"), *args])
    assert res.exit_code == 0, res.output
    return d / "s.milc"


def test_cli_campaign_equals_the_in_memory_loop(files):
    runner = CliRunner()
    state = _init(runner, files, "--config", str(files / "learn.toml"))
    wb_cli, wb_mem = W.WireBonder(fidelity="realistic"), W.WireBonder(fidelity="realistic")
    r = _task(wb_cli)
    learner = milc.BasisILC(milc.Campaign.open(state).model, WE, WF)
    psi = W.basis("psi3", R.Reference.from_samples(r.pos, wb_cli.fs), shift=1.2)
    theta = np.zeros(psi.ntheta)
    f = np.zeros((N, 3))
    for k in range(10):
        _log(files / f"trial{k}.csv", wb_cli.run(r, f, trial=k))
        res = runner.invoke(main, ["campaign", "learn", str(state), str(files / f"trial{k}.csv"),
                                   "--out", str(files / "ff.csv")])  # fmt: skip
        assert res.exit_code == 0, res.output
        f = _ff(files / "ff.csv")
        theta = learner.update(theta, wb_mem.run(r, psi.feedforward(theta), trial=k).e, psi)
    c = milc.Campaign.open(state)
    assert len(c.history) == 10 and {d.action for d in c.history} == {"learn"}
    np.testing.assert_allclose(c.theta.values, theta, rtol=0, atol=1e-12)
    first, last = c.history[0].max_error, c.history[-1].max_error
    assert max(last) < 0.05 * min(first)
    res = runner.invoke(main, ["campaign", "status", str(state), "--plot", str(files / "s.png")])
    assert res.exit_code == 0 and "m1+m2+m3" in res.output and "learn" in res.output
    assert (files / "s.png").stat().st_size > 1000
    res = runner.invoke(main, ["campaign", "rollback", str(state), "--to", "trial:2", "--out",
                               str(files / "ff.csv")])  # fmt: skip
    assert res.exit_code == 0 and "the θ machine trial 2 ran with restored" in res.output
    assert milc.Campaign.open(state).theta.values.tolist() == list(c.history[2].theta_before)


def test_cli_exit_codes_and_nothing_written_on_refusal(files):
    runner = CliRunner()
    (files / "learn.toml").write_text("[guards]\namplitude = [60.0, 30.0, 1e-3]\n")
    state = _init(runner, files, "--config", str(files / "learn.toml"))
    wb = W.WireBonder(fidelity="realistic")
    _log(files / "t0.csv", wb.run(_task(wb), np.zeros((N, 3)), trial=0))
    out = files / "ff.csv"

    def learn(log, *extra):
        return runner.invoke(main, ["campaign", "learn", str(state), str(log), "--out",
                                    str(out), *extra])  # fmt: skip

    res = learn(files / "t0.csv")  # the z torque the step needs is beyond 1e-3 N·m
    assert res.exit_code == 3 and "amplitude: f channel 2 (fz)" in res.output
    assert not out.exists() and milc.Campaign.open(state).history[-1].refused
    # NaN in the log: the reader names file, column and sample; bad input, nothing written
    text = (files / "t0.csv").read_text().splitlines()
    row = text[101].split(",")
    row[5] = "nan"
    (files / "nan.csv").write_text("\n".join([*text[:101], ",".join(row), *text[102:]]) + "\n")
    res = learn(files / "nan.csv")
    assert res.exit_code == 2 and "column 'y_y', sample 100" in res.output and not out.exists()
    res = learn(files / "missing.csv")
    assert res.exit_code == 2 and "no such file" in res.output
    (files / "map.toml").write_text('fs = 5000.0\n[axes.x]\nr = "r_x"\ny = "y_x"\n')
    res = learn(files / "t0.csv", "--mapping", str(files / "map.toml"))
    assert res.exit_code == 2 and "differs" in res.output
    with _store.file_lock(state, 1.0):
        res = learn(files / "t0.csv", "--lock-timeout", "0.1")
    assert res.exit_code == 4 and "another process" in res.output and not out.exists()
    res = runner.invoke(main, ["campaign", "init", str(state), "--model", str(files / "model.npz"),
                               "--basis", str(files / "basis.toml")])  # fmt: skip
    assert res.exit_code == 2 and "exists" in res.output
    (files / "bad.milc").write_bytes(state.read_bytes()[:100])
    res = runner.invoke(main, ["campaign", "status", str(files / "bad.milc")])
    assert res.exit_code == 2 and "truncated" in res.output


def test_cli_predicted_divergence_refuses(files):
    runner = CliRunner()
    wb = W.WireBonder(fidelity="realistic")
    theta0 = dict(zip(W.basis_names("psi3"), wb.true_theta("psi3").tolist(), strict=True))
    (files / "learn.toml").write_text(
        "Wf = 1e6\n[theta0]\n" + "".join(f'"{k}" = {v!r}\n' for k, v in theta0.items())
    )
    state = _init(runner, files, "--config", str(files / "learn.toml"))
    r = _task(wb)
    f = milc.Campaign.open(state).feedforward(R.Reference.from_samples(r.pos, wb.fs))
    _log(files / "t0.csv", wb.run(r, f, trial=0))
    res = runner.invoke(main, ["campaign", "learn", str(state), str(files / "t0.csv"), "--out",
                               str(files / "ff.csv")])  # fmt: skip
    assert res.exit_code == 3 and "predicted growth" in res.output
    assert not (files / "ff.csv").exists()


def test_cli_next_reference_gets_the_feedforward_of_the_next_task(files):
    runner = CliRunner()
    state = _init(runner, files)
    wb = W.WireBonder(fidelity="realistic")
    _log(files / "t0.csv", wb.run(_task(wb), np.zeros((N, 3)), trial=0))
    nxt = _task(wb, 1.2)
    np.savetxt(files / "next.csv", np.c_[np.arange(N) / wb.fs, nxt.pos], delimiter=",",
               header="t,r_x,r_y,r_z", comments="", fmt="%.17g")  # fmt: skip
    res = runner.invoke(main, ["campaign", "learn", str(state), str(files / "t0.csv"),
                               "--next-reference", str(files / "next.csv"),
                               "--out", str(files / "ff.npz")])  # fmt: skip
    assert res.exit_code == 0, res.output
    c = milc.Campaign.open(state)
    want = c.feedforward(R.Reference.from_samples(nxt.pos, wb.fs))
    with np.load(files / "ff.npz") as z:
        np.testing.assert_array_equal(np.c_[z["fx"], z["fy"], z["fz"]], want)
        assert float(z["fs"]) == wb.fs


def test_cli_init_from_an_frf_keeps_it(files):
    runner = CliRunner()
    wb = W.WireBonder()
    h = wb.process_sensitivity(N).block_diagonal().markov
    freqs = np.fft.rfftfreq(2 * N, 1 / wb.fs)
    H = np.fft.rfft(h, 2 * N, axis=2)  # the FRF of the loop, on a fine grid
    np.savez(files / "frf.npz", freqs=freqs, H=H, fs=wb.fs, n=N)
    args = ["--model", str(files / "frf.npz"), "--basis", str(files / "basis.toml")]
    res = runner.invoke(main, ["campaign", "init", str(files / "f.milc"), *args])
    assert res.exit_code == 0, res.output
    c = milc.Campaign.open(files / "f.milc")
    want = milc.BlockToeplitz.from_frf(freqs, H, N, wb.fs)
    np.testing.assert_array_equal(c.model.markov, want.markov)
    assert c.model.start == want.start and c.frf is not None
    np.testing.assert_array_equal(c.frf[1], H)


def test_cli_rollback_writes_the_feedforward_the_next_trial_runs(files):
    runner = CliRunner()
    (files / "learn.toml").write_text("[guards]\npredicted_growth = false\n")
    state = _init(runner, files, "--config", str(files / "learn.toml"))
    wb = W.WireBonder(fidelity="realistic")
    r, out = _task(wb), files / "ff.csv"
    f = np.zeros((N, 3))
    for k in range(3):
        _log(files / f"t{k}.csv", wb.run(r, f, trial=k))
        res = runner.invoke(main, ["campaign", "learn", str(state), str(files / f"t{k}.csv"),
                                   "--out", str(out)])  # fmt: skip
        assert res.exit_code == 0, res.output
        f = _ff(out)
    res = runner.invoke(main, ["campaign", "rollback", str(state), "--to", "trial:1", "--out",
                               str(out)])  # fmt: skip
    assert res.exit_code == 0 and f"wrote {out}" in res.output, res.output
    c = milc.Campaign.open(state)
    np.testing.assert_array_equal(c.theta.values, c.history[1].theta_before)
    f = _ff(out)
    np.testing.assert_array_equal(f, c.feedforward(c.next_reference))
    _log(files / "t3.csv", wb.run(r, f, trial=3))  # the machine runs the restored feedforward
    res = runner.invoke(main, ["campaign", "learn", str(state), str(files / "t3.csv"), "--out",
                               str(out)])  # fmt: skip
    assert res.exit_code == 0 and "trial 3 (decision 4): learn" in res.output, res.output
    res = runner.invoke(main, ["campaign", "rollback", str(state), "--to", "2", "--out", str(out)])
    assert res.exit_code == 2 and "trial:K, decision:K, best or start" in res.output


def test_cli_set_changes_the_step_and_guards_and_status_shows_them(files):
    runner = CliRunner()
    state = _init(runner, files)
    res = runner.invoke(main, ["campaign", "set", str(state), "step=0.5", "growth=3",
                               "amplitude=[60, 30, 1]", "model=false"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "step 1 → 0.5, amplitude off → [60, 30, 1], growth 2 → 3, model 0.5 → off" in res.output
    c = milc.Campaign.open(state)
    assert c.step == 0.5 and c.guards.amplitude == (60.0, 30.0, 1.0) and c.guards.model is None
    res = runner.invoke(main, ["campaign", "status", str(state)])
    assert res.exit_code == 0 and res.output.splitlines()[1].startswith("step 0.5")
    res = runner.invoke(main, ["campaign", "set", str(state), "step=2"])
    assert res.exit_code == 2 and "step: expected a step factor in (0, 1]" in res.output
    res = runner.invoke(main, ["campaign", "set", str(state), "growht=3"])
    assert res.exit_code == 2 and "unknown settings ['growht']" in res.output


def test_cli_config_sets_rtol_and_rejects_unknown_keys(files):
    runner = CliRunner()
    (files / "learn.toml").write_text("rtol = 1e-10\nunits = {x = 'm'}\n")
    state = _init(runner, files, "--config", str(files / "learn.toml"))
    assert _store.read_store(state)[0]["learner"]["rtol"] == 1e-10
    assert milc.Campaign.open(state).units == {"x": "m"}
    (files / "bad.toml").write_text("rtoll = 1e-10\n")
    args = ["--model", str(files / "model.npz"), "--basis", str(files / "basis.toml")]
    res = runner.invoke(main, ["campaign", "init", str(files / "b.milc"), *args, "--config",
                               str(files / "bad.toml")])  # fmt: skip
    assert res.exit_code == 2 and "unknown keys ['rtoll']" in res.output


def _learn(runner, state, log, out):
    return runner.invoke(main, ["campaign", "learn", str(state), str(log), "--out", str(out)])


def test_theta_file_follows_every_accepted_decision_and_export_matches_it(files):
    runner = CliRunner()
    state = _init(runner, files, "--config", str(files / "learn.toml"))
    c = milc.Campaign.open(state)
    assert c.theta_path == files / "s.theta.json" and not c.theta_path.exists()
    wb = W.WireBonder(fidelity="realistic")
    r = _task(wb)
    f = np.zeros((N, 3))
    for k in range(2):
        _log(files / f"trial{k}.csv", wb.run(r, f, trial=k))
        assert _learn(runner, state, files / f"trial{k}.csv", files / "ff.csv").exit_code == 0
        f = _ff(files / "ff.csv")
        c = milc.Campaign.open(state)
        got = milc.Theta.from_json(c.theta_path, c.spec)  # refused if the hash differs
        np.testing.assert_array_equal(got.values, c.theta.values)
        assert got.names == c.names
    # a refused trial leaves the θ file as it was (the same log again is refused)
    before = c.theta_path.read_bytes()
    res = _learn(runner, state, files / "trial1.csv", files / "ff2.csv")
    assert res.exit_code != 0 and c.theta_path.read_bytes() == before
    # a rollback rewrites it with the restored θ
    res = runner.invoke(main, ["campaign", "rollback", str(state), "--to", "start", "--out",
                               str(files / "ff0.csv")])  # fmt: skip
    assert res.exit_code == 0, res.output
    c = milc.Campaign.open(state)
    assert np.all(milc.Theta.from_json(c.theta_path, c.spec).values == 0.0)
    # export: the code's default θ and hash are the campaign's, with a θ file beside it
    res = runner.invoke(main, ["campaign", "export", str(state), "--out", str(files / "ctl")])
    assert res.exit_code == 0, res.output
    h = (files / "ctl" / "milc.h").read_text()
    th = milc.Theta.from_json(files / "ctl" / "milc.theta.json", c.spec)
    assert f'"{milc.spec_hash(c.spec)}"' in h and th.names == c.names
    res = runner.invoke(main, ["campaign", "export", str(files / "none.milc"), "--out",
                               str(files / "ctl2")])  # fmt: skip
    assert res.exit_code == 2 and not (files / "ctl2").exists()


def test_a_theta_file_that_cannot_be_written_says_the_decision_stands(files):
    runner = CliRunner()
    state = _init(runner, files, "--config", str(files / "learn.toml"))
    (files / "s.theta.json").mkdir()  # the θ file's place is taken by a folder
    wb = W.WireBonder(fidelity="realistic")
    _log(files / "trial0.csv", wb.run(_task(wb), np.zeros((N, 3)), trial=0))
    res = _learn(runner, state, files / "trial0.csv", files / "ff.csv")
    assert res.exit_code == 2 and "the decision is saved" in res.output
    assert len(milc.Campaign.open(state).history) == 1 and (files / "ff.csv").exists()
