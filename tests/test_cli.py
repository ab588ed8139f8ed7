"""The ``milc`` console script: ``milc demo`` and ``milc reproduce``."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from milc.cli import main


@pytest.fixture
def runner():
    return CliRunner()


def test_demo_runs_and_writes_its_figure(runner, tmp_path):
    out = tmp_path / "demo"
    res = runner.invoke(main, ["demo", "--out", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "max|e_x| µm" in res.output and "(setpoint changed)" in res.output
    assert "m1+m2+m3" in res.output and "kgamma3" in res.output
    fig = out / "demo_convergence.png"
    assert fig.stat().st_size > 1000
    assert str(fig) in res.output and "elapsed:" in res.output
    # ten trials: the table has a row per trial
    rows = [ln for ln in res.output.splitlines() if ln.strip()[:2].strip().isdigit()]
    assert len(rows) >= 10


def test_reproduce_quick_only(runner, tmp_path):
    out = tmp_path / "rep"
    res = runner.invoke(main, ["reproduce", "--quick", "--only", "b1,iv1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "REPRODUCED" in res.output and "elapsed:" in res.output
    assert (out / "report.md").exists() and (out / "b1" / "fig_b1.png").exists()
    assert not (out / "iii2_5").exists()


def test_reproduce_list(runner):
    res = runner.invoke(main, ["reproduce", "--list"])
    assert res.exit_code == 0 and "d1_2" in res.output and "extra_b" in res.output


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[weights]\nwe = 1.0\nunknown_weight = 2.0\n", "weights.unknown_weight"),
        ("[run]\ntrials = 2.5\n", "run.trials"),
        ("[d1]\npoints = 4\n", "d1.points"),
        ("[reference]\nchange = 0.9\n", "reference.change"),
        ("[plant]\nfs = -1.0\n", "fs"),
        ("sede = 1\n", "sede"),
    ],
)
def test_bad_config_names_key_and_file_and_writes_nothing(runner, tmp_path, text, key):
    cfg = tmp_path / "my_config.toml"
    cfg.write_text(text)
    out = tmp_path / "never"
    res = runner.invoke(main, ["reproduce", "--config", str(cfg), "--out", str(out)])
    assert res.exit_code != 0
    assert str(cfg) in res.output and key in res.output, res.output
    assert not out.exists()


def test_bad_only_and_missing_config(runner, tmp_path):
    out = tmp_path / "never"
    res = runner.invoke(main, ["reproduce", "--only", "b1,zz", "--out", str(out)])
    assert res.exit_code != 0 and "zz" in res.output and not out.exists()
    res = runner.invoke(
        main, ["reproduce", "--config", str(tmp_path / "none.toml"), "--out", str(out)]
    )
    assert res.exit_code != 0 and "none.toml" in res.output and not out.exists()
