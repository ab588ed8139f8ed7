"""``milc reproduce --quick``: every experiment runs, its verdicts are computed and checked,
and the report builds."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from milc.experiments import EXPERIMENTS, ConfigError, load_config, reproduce, select

pytestmark = pytest.mark.paper

# Claims that do not reproduce on the virtual wire bonder (each verdict says why); every other
# verdict must read "reproduced".
NOT_ON_OUR_PLANT = {
    ("iii2_5", "III.4"),  # the plant's pivot nonlinearity is weak over this task's γ range
    ("iii7_8", "the Z error jumps"),  # the virtual Z axis is exactly the Ψ3 structure
    ("iii7_8", "only the X and Y"),  # the learnt coupling extrapolates
    ("v2", "Ψm keeps A well conditioned"),  # Ψm's columns are nearly dependent too
    ("d1_2", "the max errors stay small"),  # the error scales with the task's accelerations
    ("extra_c", "the redundant parameters cost"),
    ("extra_select", "within 1.5× of Ψ3's"),  # see the verdict's likely reason
    ("extra_select", "converges within 2× of Ψ3's"),
    ("extra_zaxis", "only the X and Y"),  # the cogging depends on Z's position only
    ("extra_d_grid", "the max errors stay small"),  # as d1_2
    # --quick (N = 1000, 4 trials): 78 % on Z, whose converged error grows with the delay;
    # the full run (6 trials) reaches 97 %
    ("extra_fleet", "≥ 95 % of the fleet"),
    # with the paper's weighting the law converges in about one update and the first trial
    # runs the fleet's θ̄, off by the machine's own build: 2 trials at best (the cautious
    # weighting's verdict reproduces)
    ("extra_fleet_prior", "weighting the paper's"),
    # +10 % on the bond head's mass moves θ by less than the fleet's spread (see the verdict)
    ("extra_fleet_prior", "detects ≥ 90 %"),
    # the bonder's modes are a negligible share of Ψ3's residual (friction, ripple dominate),
    # on the quiet plant mostly cross-axis; a free denominator is not identified below them
    ("extra_rational_wb", "on the realistic bonder"),
    ("extra_rational_wb", "without friction, ripple"),
    ("extra_rational_wb", "a learnt denominator"),
}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    cfg = load_config(None, quick=True)
    results = reproduce(cfg, out)
    return out, results


# Decided by noise on our plant (Z does not jump, so "reduces again" compares two trials of the
# same converged level): checked for measured numbers only.
EITHER = {("iii7_8", "reduces again")}


def _expected(name: str, claim: str) -> bool | None:
    if any(name == n and c in claim for n, c in EITHER):
        return None
    return not any(name == n and c in claim for n, c in NOT_ON_OUR_PLANT)


def test_every_experiment_runs_and_writes_figures_and_data(quick_run):
    out, results = quick_run
    assert [r.name for r in results] == list(EXPERIMENTS)
    for r in results:
        assert r.verdicts, r.name
        assert r.figures, r.name
        assert r.data, r.name
        for path, caption in r.figures:
            assert (out / path).stat().st_size > 1000 and caption
        for path in r.data:
            with np.load(out / path) as d:
                assert len(d.files) > 0


def test_fleet_prior_per_unit_of_force_in_quick_mode(quick_run):
    """The study's commissioning: the measured motor-constant factors are the plants' own to
    within the measurement's error, the priors of θ per unit of force scatter less on the
    mass columns than those of θ as learnt (m/K), and trial 1 with the prior rescaled to each
    machine is nearer than with the prior as learnt."""
    from milc.wirebonder import population

    out, _ = quick_run
    cfg = load_config(None, quick=True)
    c = cfg["fleet_prior"]
    machines = population(c["machines"] + c["new"] + c["false_alarm_machines"], seed=cfg["seed"])
    true = np.array([[1 + p.kx_mismatch, 1 + p.ky_mismatch, 1 + p.kz_mismatch] for p in machines])
    with np.load(out / "extra_fleet_prior" / "extra_fleet_prior.npz") as d:
        err = d["motor_factors"] / true - 1
        assert 0.6 * c["commissioning_error"] < np.std(err) < 1.4 * c["commissioning_error"]
        names = list(d["names"])
        cols = [names.index(n) for n in ("m1+m2+m3", "I")]
        for t in ("task", "move"):
            spread = {u: np.sqrt(np.diag(d[f"{t}_{u}_cov"]))[cols]
                         / np.abs(d[f"{t}_{u}_mean"][cols])
                      for u in ("learnt", "commissioned")}  # fmt: skip
            assert np.all(spread["commissioned"] < 0.8 * spread["learnt"]), (t, spread)
        first = {
            u: np.median(d[f"error_paper_{u}"][:, 0], axis=0) for u in ("learnt", "commissioned")
        }
        assert np.all(first["commissioned"] < first["learnt"]), first


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_verdicts_in_quick_mode(quick_run, name):
    _, results = quick_run
    (res,) = [r for r in results if r.name == name]
    for v in res.verdicts:
        assert any(ch.isdigit() for ch in v.measured), v  # measured numbers, not prose
        want = _expected(name, v.claim)
        assert want is None or v.reproduced == want, v
        if not v.reproduced:
            assert "Likely reason" in v.measured, v
    if name == "iii7_8":
        assert len(res.verdicts) == 4  # incl. the repeated and the X/Y-only change (III.8)


def test_report_and_verdicts_csv(quick_run):
    out, results = quick_run
    text = (out / "report.md").read_text(encoding="utf-8")
    for r in results:
        for path, _ in r.figures:
            assert f"]({path})" in text
        assert r.title in text
    assert "Table V.1" in text and "cond(A) per parametrisation" in text
    assert "Learnt θ" in text
    with open(out / "verdicts.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == sum(len(r.verdicts) for r in results)
    assert (out / "config.toml").exists()
    page = (out / "report.html").read_text(encoding="utf-8")
    assert page.count("<img") == sum(len(r.figures) for r in results) and "<table>" in page
    # the effective configuration reads back
    assert load_config(out / "config.toml").as_dict()["run"]["n"] == 1000


def test_runs_are_deterministic(tmp_path):
    cfg = load_config(None, quick=True)
    a = reproduce(cfg, tmp_path / "a", only="b1,iii7_8")
    b = reproduce(cfg, tmp_path / "b", only="b1,iii7_8")
    measured = [[v.measured for r in run for v in r.verdicts] for run in (a, b)]
    assert measured[0] == measured[1]


def test_select_and_config_errors(tmp_path):
    assert select("B.1, iii2-5") == ["b1", "iii2_5"]
    with pytest.raises(ValueError, match="nope"):
        select("b1,nope")
    bad = tmp_path / "bad.toml"
    bad.write_text("[weights]\nwff = 1.0\n")
    with pytest.raises(ConfigError, match=r"bad\.toml.*weights\.wff.*did you mean wf"):
        load_config(bad)
    bad.write_text('[run]\nn = "long"\n')
    with pytest.raises(ConfigError, match=r"bad\.toml: run\.n: expected an integer"):
        load_config(bad)
    bad.write_text("[weights]\nwf = -1.0\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: weights\.wf: expected a finite number >= 0"):
        load_config(bad)
    bad.write_text("[plant]\nm1 = -2.0\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: \[plant\]: .*m1"):
        load_config(bad)
    bad.write_text("[plant]\nmass = 2.0\n")
    with pytest.raises(
        ConfigError, match=r"bad\.toml: \[plant\]: parameter mass: unknown parameter"
    ):
        load_config(bad)
    for key, match in [
        ("commissioning_error = 0.5", "commissioning_error: expected 0 <= x"),
        ("cautious_trials = 1", "cautious_trials: expected an integer >= 2"),
        ("cautious_wdf = -1.0", "cautious_wdf: expected a finite number >= 0"),
        ("false_alarm_machines = -1", "false_alarm_machines: expected an integer >= 0"),
        ("ceiling_builds = 10", "ceiling_builds: expected an integer >= 50"),
    ]:
        bad.write_text(f"[fleet_prior]\n{key}\n")
        with pytest.raises(ConfigError, match=rf"bad\.toml: fleet_prior\.{match}"):
            load_config(bad)
    bad.write_text("[reference]\nstart = [0.0, 0.0, 0.5]\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: reference\.start"):
        load_config(bad)


def test_config_overrides_apply(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text("seed = 3\n[plant]\nbw_z = 300.0\n[d1]\npoints = 5\n")
    cfg = load_config(good, quick=True)
    assert cfg["seed"] == 3 and cfg["d1"]["points"] == 5 and cfg.params().bw_z == 300.0
    assert cfg["run"]["n"] == 1000  # --quick still applies underneath the file


def test_identified_model(tmp_path):
    """run.model = "identified": J from an FRF measured on the plant (App. C)."""
    cfg_file = tmp_path / "ident.toml"
    cfg_file.write_text('[run]\nmodel = "identified"\n')
    (res,) = reproduce(load_config(cfg_file, quick=True), tmp_path / "out", only="iv1")
    assert all(v.reproduced for v in res.verdicts), res.verdicts
    assert "identified from an FRF" in (tmp_path / "out" / "report.md").read_text("utf-8")


def test_basis_for_builds_once_per_reference(tmp_path):
    # the trials of a run on one reference share Ψ (built once, not every trial); another
    # reference gets its own, the same as a fresh build
    from milc.experiments._common import Context
    from milc.wirebonder import basis

    ctx = Context(load_config(None, quick=True), tmp_path)
    wb = ctx.plant()
    r = ctx.reference(wb)
    bf = ctx.basis_for("psi3", wb)
    first = bf(r)
    assert bf(r) is first
    r2 = r.shifted(3.0)
    other = bf(r2)
    assert other is not first and bf(r2) is other
    np.testing.assert_array_equal(
        other.columns, basis("psi3", r2, wb.params, shift=ctx.shift(wb)).columns
    )
    assert bf(r) is not first  # only the last reference is kept
    np.testing.assert_array_equal(bf(r).columns, first.columns)
