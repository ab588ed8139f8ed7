"""``milc reproduce`` and ``milc demo`` on bad settings: every plant, reference and weight is
constructed before anything runs, errors are one line naming the key and the file (or the
experiment) and exit non-zero, and a failed run leaves no half-written output."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from milc import experiments
from milc.cli import main
from milc.experiments import Result


@pytest.fixture
def runner():
    return CliRunner()


def _fails(runner, args, code=2):
    res = runner.invoke(main, args)
    assert res.exit_code == code, (res.exit_code, res.output, res.exception)
    assert isinstance(res.exception, SystemExit), repr(res.exception)
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1, res.output
    return lines[0]


@pytest.mark.parametrize(
    ("toml", "words"),
    [
        ("[plant]\nm1 = 1000.0\n", ["[plant]", "unstable"]),
        ("[reference]\ndistance = [3e3, 0.004, -0.002]\n", ["reference.distance", "diverged"]),
        ("[reference]\ndistance = [0.0, 0.004, -0.002]\n", ["reference.distance[0]", "axis x"]),
        ("[weights]\nwe = 1e308\n", ["weights.we", "not finite"]),
    ],
)
def test_settings_that_cannot_run_fail_before_anything_is_written(runner, tmp_path, toml, words):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    out = tmp_path / "out"
    line = _fails(
        runner,
        ["reproduce", "--quick", "--only", "b1,iii2_5", "--config", str(cfg), "--out", str(out)],
    )
    assert line.startswith("milc reproduce: error: ") and str(cfg) in line, line
    for w in words:
        assert w in line, line
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_selection_and_files(runner, tmp_path):
    line = _fails(runner, ["reproduce", "--only", ",", "--out", str(tmp_path / "o")])
    assert "--only: ',' names no experiment" in line
    cfg = tmp_path / "latin1.toml"
    cfg.write_bytes(b"seed = 1 # caf\xe9\n")
    line = _fails(runner, ["reproduce", "--config", str(cfg), "--out", str(tmp_path / "o")])
    assert str(cfg) in line and "not UTF-8" in line
    blocker = tmp_path / "file"
    blocker.write_text("")
    line = _fails(runner, ["reproduce", "--quick", "--only", "iv1", "--out", str(blocker / "out")])
    assert "--out: cannot create" in line
    res = runner.invoke(main, ["reproduce", "--quick", "--only", "iv1", "--out", str(blocker)])
    assert res.exit_code == 2 and "is a file" in res.output  # click's own check
    assert not (tmp_path / "o").exists()


def test_demo_seed_out_of_range_is_a_usage_error(runner, tmp_path):
    res = runner.invoke(main, ["demo", "--seed", str(2**64), "--out", str(tmp_path / "d")])
    assert res.exit_code == 2 and "--seed" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "d").exists()


def test_a_failed_run_leaves_the_previous_output_untouched(runner, tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md").write_text("previous")

    def writes_then_fails(ctx):
        (ctx.out / "iv1").mkdir()
        (ctx.out / "iv1" / "partial.npz").write_bytes(b"")
        raise FloatingPointError("something\nwent wrong")

    monkeypatch.setitem(experiments.EXPERIMENTS, "iv1", writes_then_fails)
    line = _fails(runner, ["reproduce", "--quick", "--only", "iv1", "--out", str(out)], code=1)
    assert "[iv1] failed: FloatingPointError: something" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert [p.name for p in out.iterdir()] == ["report.md"]
    assert (out / "report.md").read_text() == "previous"

    def works(ctx):
        res = Result("iv1", "ok")
        res.verdict("a claim", True, "measured")
        return res

    monkeypatch.setitem(experiments.EXPERIMENTS, "iv1", works)
    res = runner.invoke(main, ["reproduce", "--quick", "--only", "iv1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "previous" not in (out / "report.md").read_text()
    assert (out / "verdicts.csv").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
